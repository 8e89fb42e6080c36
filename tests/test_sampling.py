"""Behavior sampling: same seed, same TrialSet on every executor; gym envs; coverage; phase."""

import warnings
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def system():
    return figure1()


def test_same_seed_same_trials_in_process_and_on_pools(system):
    a = cf.sample_behavior(system, None, 12, seed=4, progress=False)
    assert len(a) == 24 and a.policies == (0, 1)
    with ThreadPoolExecutor(2) as ex:
        b = cf.sample_behavior(system, None, 12, seed=4, executor=ex, progress=False, chunk_size=5)
    with ProcessPoolExecutor(2) as ex:
        c = cf.sample_behavior(system, None, 12, seed=4, executor=ex, progress=False)
    assert a == b == c
    assert a != cf.sample_behavior(system, None, 12, seed=5, progress=False)
    # batches with first_trial give exactly the trials of one big call
    # a controller's trials do not depend on which other controllers are sampled with it
    assert cf.sample_behavior(system, [1], 12, seed=4, progress=False) == a.by_policy(1)
    assert cf.sample_behavior(system, [1, 0], 12, seed=4, progress=False).by_policy(0) == a.by_policy(0)
    with pytest.raises(cf.ValidationError, match="repeat"):
        cf.sample_behavior(system, [0, 0], 2, seed=4, progress=False)
    first = cf.sample_behavior(system, [0], 6, seed=4, progress=False)
    second = cf.sample_behavior(system, [0], 6, seed=4, progress=False, first_trial=6)
    assert first + second == a.by_policy(0)


def test_same_trials_on_a_local_dask_cluster(system):
    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")    # dask's own start-up chatter (ports, deprecations): not ours
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            got = cf.sample_behavior(system, None, 8, seed=21, executor=client.get_executor(), progress=False)
    assert got == cf.sample_behavior(system, None, 8, seed=21, progress=False)


def _cartpole():
    import gymnasium as gym

    return gym.make("CartPole-v1")


def push_towards(obs):
    return int(obs[2] > 0)


def pd_controller(obs):
    return int(obs[2] + 0.5 * obs[3] > 0)


def _pole_phase(obs):
    return np.array([obs[2], obs[3]])   # (ε, ε̇) = (pole angle, angular rate)


def test_gymnasium_env_sampling():
    ctrls = {0: push_towards, 1: pd_controller}
    a = cf.sample_behavior(_cartpole, ctrls, 3, seed=7, phase=_pole_phase, max_steps=60, progress=False)
    assert len(a) == 6 and a.policies == (0, 1)
    for t in a:
        assert t.observations.shape[1] == 2
        assert t.annotations["steps"] == len(t) - 1 <= 60
        assert t.annotations["reward"] == t.annotations["steps"]
    with ProcessPoolExecutor(2) as ex:
        b = cf.sample_behavior(_cartpole, ctrls, 3, seed=7, phase=_pole_phase, max_steps=60, executor=ex,
                               progress=False)
    assert a == b
    c = cf.sample_behavior("CartPole-v1", ctrls, 3, seed=7, phase=_pole_phase, max_steps=60, progress=False)
    assert a == c
    with pytest.raises(cf.ParameterTypeError, match="callables"):
        cf.sample_behavior(_cartpole, {0: "left"}, 1, seed=0, progress=False)
    with pytest.raises(cf.ValidationError, match="required"):
        cf.sample_behavior(_cartpole, None, 1, seed=0, progress=False)


def test_sampling_bad_input(system):
    with pytest.raises(cf.ParameterTypeError, match="'seed'"):
        cf.sample_behavior(system, None, 2, seed=None, progress=False)
    with pytest.raises(cf.ValidationError, match="policies"):
        cf.sample_behavior(system, [5], 2, seed=0, progress=False)
    with pytest.raises(cf.ParameterTypeError, match="'executor'"):
        cf.sample_behavior(system, None, 2, seed=0, executor=object(), progress=False)


def test_explained_fraction_hand_example():
    noise = cf.UniformNoise([0.1])
    bank = cf.ModelBank([cf.LinearPhaseModel([[1.0]], [0.0], noise, cf.Box([-1.0], [1.0]))])
    trials = [cf.Trial(np.array([[0.0], [0.05], [0.1]]), 0),          # explained
              cf.Trial(np.array([[0.0], [0.05], [0.5], [0.5]]), 0),   # empties at observation 2
              cf.Trial(np.array([[0.0], [0.0]]), 3)]                  # unknown controller
    cov = cf.explained_fraction(bank, trials)
    np.testing.assert_allclose(cov.per_trial, [1.0, 0.5, 0.0])
    assert cov.trials == pytest.approx(1 / 3)
    assert cov.observations == pytest.approx((3 + 2) / 9)


def test_sample_until_reports_and_improves(system):
    bank, trials, report = cf.sample_until(system, target=0.999, batch_size=8, max_trials=80, seed=2,
                                           progress=False)
    rows = report.batches
    assert rows[0]["explained_trials"] is None and rows[0]["new_models"] == rows[0]["n_models"]
    assert len(trials) == rows[-1]["n_trials"] <= 80
    assert rows[-1]["explained_observations"] > rows[1]["explained_observations"]
    assert all(0 <= r["new_models"] <= r["n_models"] for r in rows)
    # the last batch's new models are exactly those fitted from its trials alone
    first_new = rows[-1]["n_trials"] - 16
    assert rows[-1]["new_models"] == sum(1 for src in bank.sources if min(src) >= first_new)
    assert "explained trials" in report.table()


def test_phase_estimator_recovers_the_rate():
    t = np.arange(200.0)
    eps = np.exp(-t / 30.0)
    rate = -eps / 30.0
    rng = np.random.default_rng(0)
    z = eps + rng.normal(0.0, 0.005, size=t.size)
    z[[20, 21, 50]] = np.nan
    pe = cf.PhaseEstimator(measurement_std=0.005, process_var=1e-7)
    y = pe.estimate(z)
    ys, covs = pe.estimate(z, smooth=True, return_cov=True)
    assert y.shape == (200, 2) and covs.shape == (200, 2, 2)
    naive = np.diff(z)[29:]                       # finite differences of the raw measurements
    naive_err = np.nanmean(np.abs(naive - rate[30:]))
    assert np.mean(np.abs(y[30:, 1] - rate[30:])) < 0.2 * naive_err
    assert np.mean(np.abs(ys[30:, 1] - rate[30:])) <= np.mean(np.abs(y[30:, 1] - rate[30:]))
    assert np.mean(np.abs(y[30:, 0] - eps[30:])) < 0.005
    with pytest.raises(cf.ValidationError, match="no measurement"):
        pe.estimate([np.nan, np.nan])
    with pytest.raises(cf.ValidationError, match="'measurement_std'"):
        cf.PhaseEstimator(0.0)
