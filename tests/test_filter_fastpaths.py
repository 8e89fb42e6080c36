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


def _result_fields(res):
    return (res.policy, res.context_ids.tolist(), res.context_sets, None if res.mu is None else res.mu.tobytes(),
            res.change_points.tolist(), res.restarts.tolist(),
            None if res.log_likelihoods is None else res.log_likelihoods.tobytes(), res.log_likelihood,
            res.final_log_mu.tobytes(), res.skipped.tolist())


def _state(f):
    return (f.log_mu.tobytes(), f.context, f.policy, f.changed, f.restarted, f.skipped, f.log_likelihood)


def _wide_bank(n):
    """``n`` continuous models (more than 64: context sets of several words), some ruled out on the way."""
    A = np.array([[0.9, 0.1], [-0.1, 0.9]])
    return cf.ModelBank([cf.LinearPhaseModel(A, [0.02 * k, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 3.0 + k % 5),
                                             cf.Box([-5, -5], [5, 5])) for k in range(n)])


@pytest.mark.parametrize("on_empty", ["reset", "keep", "raise"])
def test_run_dense_path_is_the_general_path_bit_for_bit(system, on_empty):
    """run() on a float64 (T, d) array (run_dense: few arguments, values checked in the kernel, outputs in
    three buffers, ids cached per filter) gives the general path's result and final state, and update()
    continues from the same state; non-finite values fall back to the general path (NaN rows missing,
    inf refused with the message), nothing changed before."""
    rng = np.random.default_rng(11)
    for bank, policies in ((system.bank, (0, 1)), (_wide_bank(70), (0,))):
        fast = cf.ContextFilter(bank, on_empty=on_empty)
        slow = cf.ContextFilter(bank, on_empty=on_empty, registry=fast.registry)
        for i in range(40):
            policy = policies[i % len(policies)]
            if bank is system.bank:
                zs = np.asarray(system.sample_trial(policy=policy, rng=int(rng.integers(1 << 30))).observations)
                zs = zs + 0.01 * rng.standard_normal(zs.shape) * (i % 3)      # noise: restarts and empty sets
            else:
                zs = np.cumsum(0.05 * rng.standard_normal((int(rng.integers(1, 30)), 2)), axis=0)
            zs = np.ascontiguousarray(zs[: int(rng.integers(1, zs.shape[0] + 1))])
            if i % 7 == 3 and zs.shape[0] > 2:
                zs[1] = np.nan                                                   # missing: the general path
            for mu in (True, False):
                try:
                    want = slow.run(zs.tolist(), policy, return_mu=mu)          # a list: the general path
                except cf.EmptyContextError as exc:
                    with pytest.raises(cf.EmptyContextError, match=f"Observation {exc.step} "):
                        fast.run(zs, policy, return_mu=mu)
                    assert _state(fast) == _state(slow)
                    continue
                got = fast.run(zs, policy, return_mu=mu)
                assert _state(fast) == _state(slow)
                if not i % 4:                  # the state moves on; the result (final_log_mu not asked for yet) does not
                    z = zs[-1] + 0.001
                    for f in (fast, slow):
                        try:
                            f.update(z)
                        except cf.EmptyContextError:
                            pass
                assert _result_fields(got) == _result_fields(want)
            z = zs[-1] + 0.001
            outcome = []
            for f in (fast, slow):
                try:
                    f.update(z)
                    outcome.append(None)
                except cf.EmptyContextError as exc:
                    outcome.append(str(exc))
            assert outcome[0] == outcome[1] and _state(fast) == _state(slow)
        bad = zs.copy()
        bad[-1, 1] = -np.inf
        before = _state(fast)
        with pytest.raises(cf.ValidationError, match=f"observation {bad.shape[0] - 1} "):
            fast.run(bad, policies[0])
        assert _state(fast) == before
        fast.registry = cf.ContextRegistry()                   # a new registry: the id cache starts over
        slow.registry = fast.registry
        assert _outcome(fast, zs, policies[0]) == _outcome(slow, zs.tolist(), policies[0])


def _outcome(f, zs, policy):
    try:
        return _result_fields(f.run(zs, policy))
    except cf.EmptyContextError as exc:
        return str(exc)


@pytest.mark.parametrize("on_empty", ["reset", "keep", "raise"])
def test_update_dense_path_is_the_general_path_bit_for_bit(system, on_empty):
    """update() on a float64 (d,) array (step_dense: the state in the kernel's buffers, the values checked in
    the kernel) gives what update() on a list gives, step for step — through resets, runs, missing and
    refused observations and (under "raise") emptying ones, which leave the state as it was."""
    rng = np.random.default_rng(12)
    for bank, policies in ((system.bank, (0, 1)), (_wide_bank(70), (0,))):
        fast = cf.ContextFilter(bank, on_empty=on_empty)
        slow = cf.ContextFilter(bank, on_empty=on_empty, registry=fast.registry)
        for i in range(12):
            policy = policies[i % len(policies)]
            if bank is system.bank:
                zs = np.asarray(system.sample_trial(policy=policy, rng=int(rng.integers(1 << 30))).observations)
                zs = zs + 0.02 * rng.standard_normal(zs.shape) * (i % 3)
            else:
                zs = np.cumsum(0.05 * rng.standard_normal((25, 2)), axis=0)
            if i % 2:
                outcomes = [_outcome(fast, zs[:3], policy), _outcome(slow, zs[:3].tolist(), policy)]
                assert outcomes[0] == outcomes[1]
            else:
                for f in (fast, slow):
                    try:
                        f.reset(policy, zs[0])
                    except cf.EmptyContextError:
                        pass
            assert _state(fast) == _state(slow)
            for t, z in enumerate(zs[1:]):
                z = z.copy()
                if t % 9 == 4:
                    z[0] = np.nan                                   # missing
                if t % 11 == 6:
                    z = z + 30.0                                    # rules out every model
                got = []
                for f, arg in ((fast, z), (slow, z.tolist())):
                    try:
                        f.update(arg)
                        got.append(None)
                    except cf.EmptyContextError as exc:
                        got.append(str(exc).replace("array(", "").replace(")", ""))
                assert _state(fast) == _state(slow), (i, t)
                if on_empty == "raise":
                    assert (got[0] is None) == (got[1] is None)
            before = _state(fast)
            with pytest.raises(cf.ValidationError, match="finite"):
                fast.update(np.array([np.inf, 0.0]))
            assert _state(fast) == before
            np.testing.assert_array_equal(fast.mu, slow.mu)
            assert fast.context_id == slow.context_id


def test_a_pickled_or_deep_copied_filter_continues_as_the_original():
    """The state arrays are views of update()'s kernel buffers; a copy rebinds them (no stale buffers)."""
    import copy

    bank = _wide_bank(70)                                     # beliefs that move at every step
    zs = np.cumsum(0.05 * np.random.default_rng(8).standard_normal((30, 2)), axis=0)
    for how in (lambda f: pickle.loads(pickle.dumps(f)), copy.deepcopy):
        f = cf.ContextFilter(bank)
        f.reset(0, zs[0])
        for z in zs[1:4]:
            f.update(z)                                       # state bound into step_dense's buffers
        g = how(f)
        for z in zs[4:]:
            f.update(z)
            g.update(z)
            assert _state(f) == _state(g)
        h = how(f)
        res_f, res_h = f.run(zs[:5], 0), h.run(zs[:5], 0)
        f.update(zs[5])
        h.update(zs[5])
        assert _state(f) == _state(h) and res_f.log_likelihood == res_h.log_likelihood


def test_a_shallow_copy_is_independent_in_every_mode():
    """Review 12 #6: copy.copy of a windowed, skipping or carrying filter shared the window's ring and the
    skip state with the original (written in place by update): the copy's updates changed the original."""
    import copy

    system = figure1()
    z = system.sample_trial(policy=0, rng=11).observations
    other = system.sample_trial(policy=0, rng=12).observations
    for kw in ({}, {"window": 2}, {"on_empty": "skip"}, {"carry": 0.5}):
        f = cf.ContextFilter(system.bank, **kw)
        f.reset(0, z[0])
        f.update(z[1])
        g = copy.copy(f)
        assert g.bank is f.bank and g.registry is f.registry            # shared, as a copy's should be
        ref_g = cf.ContextFilter(system.bank, registry=f.registry, **kw)
        ref_g.reset(0, z[0])
        ref_g.update(z[1])
        for x in other[:8]:
            g.update(x)
            ref_g.update(x)
            assert _state(g) == _state(ref_g), kw
        f.update(z[2])
        ref = cf.ContextFilter(system.bank, registry=f.registry, **kw)
        ref.reset(0, z[0])
        ref.update(z[1])
        ref.update(z[2])
        assert _state(f) == _state(ref), kw


def test_read_only_observations_compile_no_second_specialisation():
    """Review 10 #22: update()/reset() with a read-only row (np.frombuffer, a memory map, a row of a
    result) compiled every step kernel a second time — a 7 s pause the first time."""
    from ctxfilter import _kernels as KK
    bank = figure1().bank
    R = np.array([[0.8, 0.0], [0.7, -0.05], [0.6, -0.08], [0.5, -0.1]])
    for kw in ({}, dict(on_empty="skip")):           # warm-up with writable rows: every kernel these paths reach
        f = cf.ContextFilter(bank, **kw)
        f.reset(0, R[0].copy())
        f.update(R[1].copy())
        f.run(R.copy(), 0)
    dispatchers = [getattr(KK, n) for n in dir(KK) if hasattr(getattr(KK, n), "signatures")]
    before = [len(d.signatures) for d in dispatchers]
    ro = R.copy()
    ro.setflags(write=False)
    for kw in ({}, dict(on_empty="skip")):
        f = cf.ContextFilter(bank, **kw)
        f.reset(0, ro[0])
        f.update(ro[1])
        f.update(ro[2])
        f.run(ro, 0)
    assert [len(d.signatures) for d in dispatchers] == before
