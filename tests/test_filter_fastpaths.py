"""The per-call fast paths of issue 12 give what the general paths give.

``run()``'s lazily normalised ``final_log_mu``, its one-lookup policy check and
trajectory check, ``update()``'s bound kernel arguments (rebound after every state
change), and the kernels' writable arrays behind ``bank.packed``'s read-only views.
"""

import pickle

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter import filter as F
from ctxfilter._packing import kernel_arrays
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def system():
    return figure1()


def test_final_log_mu_on_demand_is_the_batch_value_and_survives_later_updates(system):
    bank = system.bank
    trial = system.sample_trial(policy=0, rng=3)
    zs = np.asarray(trial.observations)
    f = cf.ContextFilter(bank)
    for mu in (True, False):
        res = f.run(zs, 0, return_mu=mu)
        assert "final_log_mu" not in res.__dict__            # not computed until asked for
        batch = cf.filter_batch(bank, [zs], 0, return_mu=mu)[0]
        got = res.final_log_mu.copy()
        np.testing.assert_array_equal(got, batch.final_log_mu)
        assert not res.final_log_mu.flags.writeable
        assert set(np.flatnonzero(np.isfinite(got)).tolist()) == set(res.contexts()[-1])
        np.testing.assert_allclose(np.exp(got[np.isfinite(got)]).sum(), 1.0, rtol=1e-12)
        for z in zs[:5]:                                      # the filter's state moves on; the result does not
            f.update(z)
        np.testing.assert_array_equal(res.final_log_mu, got)
    explicit = F.FilterResult(0, np.zeros(1, dtype=np.int64), {}, None, np.zeros(0, dtype=np.int64),
                              np.zeros(0, dtype=np.int64), None, 0.0, final_log_mu=np.array([0.0]))
    np.testing.assert_array_equal(explicit.final_log_mu, [0.0])
    assert F.FilterResult(0, np.zeros(1, dtype=np.int64), {}, None, np.zeros(0, dtype=np.int64),
                          np.zeros(0, dtype=np.int64), None, 0.0).final_log_mu is None
    back = pickle.loads(pickle.dumps(res))
    np.testing.assert_array_equal(back.final_log_mu, res.final_log_mu)


def test_policy_and_trajectory_checks_of_the_fast_path(system):
    bank = system.bank
    zs = np.asarray(system.sample_trial(policy=1, rng=4).observations)
    f = cf.ContextFilter(bank)
    want = f.run(zs, 1)
    for policy in (np.int64(1), np.int32(1)):                 # not a plain int: the full check, same result
        got = f.run(zs, policy)
        assert got.policy == 1 and got.context_ids.tolist() == want.context_ids.tolist()
    with pytest.raises(cf.ParameterTypeError, match="'policy'"):
        f.run(zs, True)
    with pytest.raises(cf.ValidationError, match="policies"):
        f.run(zs, 5)
    for variant in (zs.astype(">f8"), np.asfortranarray(zs), zs.tolist(), np.require(zs, requirements="W")[::1]):
        got = f.run(variant, 1)
        assert got.context_ids.tolist() == want.context_ids.tolist()
        assert got.log_likelihood == want.log_likelihood
    ro = zs.copy()
    ro.setflags(write=False)
    assert f.run(ro, 1).log_likelihood == want.log_likelihood
    bad = zs.copy()
    bad[2, 0] = np.inf
    with pytest.raises(cf.ValidationError, match="observation 2"):
        f.run(bad, 1)
    with pytest.raises(cf.ParameterTypeError, match="'return_mu'"):
        f.run(zs, 1, return_mu=1)


def test_update_after_a_raising_step_and_after_run_uses_the_new_state(system):
    bank = system.bank
    zs = np.asarray(system.sample_trial(policy=0, rng=5).observations)
    f = cf.ContextFilter(bank, on_empty="raise")
    f.reset(0, zs[0])
    for z in zs[1:4]:
        f.update(z)
    before = f.log_mu.copy()
    with pytest.raises(cf.EmptyContextError):
        f.update(zs[3] + 50.0)                                # rules out every model
    np.testing.assert_array_equal(f.log_mu, before)           # restored ...
    ref = cf.ContextFilter(bank, on_empty="raise")
    ref.reset(0, zs[0])
    for z in zs[1:4]:
        ref.update(z)
    for z in zs[4:]:                                          # ... and the next steps run on the restored arrays
        f.update(z)
        ref.update(z)
        np.testing.assert_array_equal(f.log_mu, ref.log_mu)
        assert f.log_likelihood == ref.log_likelihood and f.context == ref.context
    g = cf.ContextFilter(bank)
    g.reset(0, zs[0])
    g.update(zs[1])
    res = g.run(zs[:6], 0)                                    # run() replaces the state: update() must follow it
    g.update(zs[6])
    h = cf.ContextFilter(bank)
    h.reset(0, zs[0])
    for z in zs[1:7]:
        h.update(z)
    np.testing.assert_array_equal(g.log_mu, h.log_mu)
    assert res.context_sets[res.context_ids[-1]] == frozenset(np.flatnonzero(np.isfinite(res.final_log_mu)).tolist())


def test_packed_arrays_are_read_only_views_of_the_kernels_writable_ones(system):
    for bank in (system.bank, cf.ModelBank([cf.MarkovModel([[0.5, 0.5], [1.0, 0.0]], [0, 1])])):
        pk = bank.packed
        kp = kernel_arrays(pk)
        for name in ("P", "flags", "logT", "dom", "log_prior", "pmasks"):
            a, k = getattr(pk, name), getattr(kp, name)
            assert not a.flags.writeable and k.flags.writeable, name
            assert k is a.base and (a.size == 0 or np.shares_memory(a, k)) and np.array_equal(a, k), name
            with pytest.raises(ValueError):
                a[...] = 0
        # arrays that arrive read-only without a writable base (unpickled on a worker): copied
        far = pickle.loads(pickle.dumps(pk))
        for name in ("P", "logT"):
            getattr(far, name).setflags(write=False)
        kf = kernel_arrays(far)
        assert all(getattr(kf, name).flags.writeable for name in ("P", "flags", "logT", "dom", "log_prior", "pmasks"))
        np.testing.assert_array_equal(kf.P, pk.P)
