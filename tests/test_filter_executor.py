"""filter_batch(executor=...): the same results as the local call, on any concurrent.futures executor."""

import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import ctxfilter as cf


def _bank_and_data(seed=0):
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.2], [-0.2, 0.9]])
    models = []
    for k in range(6):
        lo = -5.0 + (k % 3)
        models.append(cf.LinearPhaseModel(A + 0.02 * k * np.eye(2), [0.1 * k, -0.05 * k],
                                          cf.TruncatedGaussian(0.02 * np.eye(2), 3.0), cf.Box([lo, lo], [5.0, 5.0]),
                                          policy=k % 2))
    bank = cf.ModelBank(models)
    trajs = []
    for i in range(23):
        T = int(rng.integers(1, 30))
        z = np.cumsum(0.2 * rng.standard_normal((T, 2)), axis=0)
        if i % 5 == 3 and T > 2:
            z[T // 2] = np.nan                     # a missing observation: the per-trajectory path
        trajs.append(z)
    pols = [i % 2 for i in range(len(trajs))]
    return bank, trajs, pols


def _same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g.policy == w.policy
        assert np.array_equal(g.context_ids, w.context_ids)
        assert g.context_sets == w.context_sets
        assert np.array_equal(g.change_points, w.change_points)
        assert np.array_equal(g.restarts, w.restarts)
        assert g.log_likelihood == w.log_likelihood or (np.isinf(g.log_likelihood) and np.isinf(w.log_likelihood))
        if w.mu is None:
            assert g.mu is None and g.log_likelihoods is None
        else:
            assert np.array_equal(g.mu, w.mu)
            assert np.array_equal(g.log_likelihoods, w.log_likelihoods)


@pytest.mark.parametrize("return_mu", [True, False])
@pytest.mark.parametrize("chunk_size", [None, 1, 4, 100])
def test_thread_executor_gives_the_local_results(return_mu, chunk_size):
    bank, trajs, pols = _bank_and_data()
    want_reg, got_reg = cf.ContextRegistry(), cf.ContextRegistry()
    want = cf.filter_batch(bank, trajs, pols, return_mu=return_mu, registry=want_reg)
    with ThreadPoolExecutor(2) as ex:
        got = cf.filter_batch(bank, trajs, pols, return_mu=return_mu, registry=got_reg, executor=ex,
                              chunk_size=chunk_size)
    _same(got, want)
    assert list(got_reg) == list(want_reg)          # ids from one registry, in the same order
    assert all(r.registry is got_reg for r in got)


def test_symbol_bank_on_an_executor():
    P = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]])
    bank = cf.ModelBank([cf.MarkovModel(P, [True, True, True]), cf.MarkovModel(P.T, [True, True, True]),
                         cf.MarkovModel(np.full((3, 3), 1 / 3), [True, True, True])])
    rng = np.random.default_rng(3)
    trajs = [rng.integers(0, 3, size=int(rng.integers(1, 15))).tolist() for _ in range(9)]
    want = cf.filter_batch(bank, trajs, 0)
    with ThreadPoolExecutor(2) as ex:
        _same(cf.filter_batch(bank, trajs, 0, executor=ex, chunk_size=2), want)


def test_executor_errors():
    bank, trajs, pols = _bank_and_data()
    with pytest.raises(cf.ParameterTypeError, match="'executor'"):
        cf.filter_batch(bank, trajs, pols, executor=object())
    with ThreadPoolExecutor(1) as ex:
        with pytest.raises(cf.ValidationError, match="'chunk_size'"):
            cf.filter_batch(bank, trajs, pols, executor=ex, chunk_size=0)
        with pytest.raises(cf.ParameterTypeError, match="'chunk_size'"):
            cf.filter_batch(bank, trajs, pols, executor=ex, chunk_size=1.5)
        bad = list(trajs)
        bad[4] = np.full((3, 2), np.inf)
        with pytest.raises(cf.ValidationError, match=r"trajectories\[4\]"):
            cf.filter_batch(bank, bad, pols, executor=ex)
        flt = cf.ContextFilter(bank, on_empty="raise")
        far = [np.array([[0.0, 0.0], [0.0, 0.0], [4.9, -4.9]])]
        with pytest.raises(cf.EmptyContextError):
            flt.run(far[0], 0)
        with pytest.raises(cf.EmptyContextError, match="trajectory 0"):
            cf.filter_batch(bank, far, 0, on_empty="raise", executor=ex)


def test_same_results_on_a_local_dask_cluster():
    distributed = pytest.importorskip("distributed")
    bank, trajs, pols = _bank_and_data(seed=5)
    want_reg, got_reg = cf.ContextRegistry(), cf.ContextRegistry()
    want = cf.filter_batch(bank, trajs, pols, registry=want_reg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")    # dask's own start-up chatter (ports, deprecations): not ours
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            got = cf.filter_batch(bank, trajs, pols, registry=got_reg, executor=client.get_executor(), chunk_size=5)
            got_default = cf.filter_batch(bank, trajs, pols, return_mu=False, executor=client.get_executor())
            # repeated calls on the same bank (found in review: content-hashed scatter keys were
            # released by one call while the next still needed them -> CancelledError)
            again = [cf.filter_batch(bank, trajs, pols, executor=client.get_executor(), chunk_size=1)
                     for _ in range(4)]
    _same(got, want)
    for g in again:
        _same(g, want)
    assert list(got_reg) == list(want_reg)
    _same(got_default, cf.filter_batch(bank, trajs, pols, return_mu=False))


def test_a_forking_process_pool_is_refused():
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    bank, trajs, pols = _bank_and_data()
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as ex:
        with pytest.raises(cf.ValidationError, match="fork.*spawn"):
            cf.filter_batch(bank, trajs, pols, executor=ex)


def test_one_column_array_is_one_trajectory_not_a_batch():
    bank = cf.ModelBank([cf.LinearPhaseModel([[0.5]], [0.0], cf.UniformNoise([1.0]), cf.Box([-5.0], [5.0]))])
    with pytest.raises(cf.ValidationError, match=r"shape \(4, 1\).*Wrap it in a list"):
        cf.filter_batch(bank, np.zeros((4, 1)), 0)
    got = cf.filter_batch(bank, [np.zeros((4, 1))], 0)
    assert len(got) == 1 and len(got[0]) == 4
