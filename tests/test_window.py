"""The windowed context (``filter_batch(..., window=W)``) against a brute-force reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import windowed_context
from strategies import banks, trajectory

import ctxfilter as cf
from ctxfilter.systems import figure1


@settings(max_examples=40, deadline=None)
@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 30), window=st.integers(1, 6),
       return_mu=st.booleans())
def test_windowed_context_matches_brute_force(bank, seed, T, window, return_mu):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=0.3, policy=policy)
    got = cf.filter_batch(bank, [zs], policy, window=window, return_mu=return_mu)[0]
    sets, logs, jlens = windowed_context(bank, zs, policy, window)
    assert got.contexts() == sets
    # the final log beliefs: finite exactly on the final set, and normalised
    assert frozenset(np.flatnonzero(np.isfinite(got.final_log_mu)).tolist()) == sets[-1]
    if sets[-1]:
        np.testing.assert_allclose(np.exp(got.final_log_mu).sum(), 1.0, rtol=1e-12)
        np.testing.assert_allclose(got.final_log_mu[sorted(sets[-1])], logs[-1][sorted(sets[-1])], rtol=1e-9,
                                   atol=1e-9)
    if return_mu:
        want = np.exp(logs)
        np.testing.assert_allclose(got.mu, want, rtol=1e-9, atol=1e-12)
        assert np.array_equal(got.mu > 0, want > 0)
    else:
        assert got.mu is None and got.log_likelihoods is None
    # a restart is an observed step whose window had to shrink
    observed = [t for t, j in enumerate(jlens) if j is not None]
    want_rs = [t for i, t in enumerate(observed) if jlens[t] < min(window, i)]
    assert got.restarts.tolist() == want_rs


@settings(max_examples=20, deadline=None)
@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 25))
def test_a_window_longer_than_the_trajectory_is_the_since_reset_context_while_the_set_never_empties(bank, seed, T):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=0.0, p_jump=0.0, policy=policy)
    since = cf.ContextFilter(bank, on_empty="keep").run(zs, policy)
    if any(len(c) == 0 for c in since.contexts()):
        return
    win = cf.filter_batch(bank, [zs], policy, window=T + 5)[0]
    assert win.contexts() == since.contexts()
    np.testing.assert_allclose(win.mu, since.mu, rtol=1e-9, atol=1e-12)
    assert win.restarts.size == 0


def test_window_one_forgets_what_happened_before():
    system = figure1()
    trial = system.sample_trial(policy=0, rng=3)
    zs = trial.observations
    one = cf.filter_batch(system.bank, [zs], 0, window=1)[0]
    ll = system.bank.transition_loglik(zs)
    pol = set(system.bank.indices(0).tolist())
    checked = 0
    for t in range(1, len(zs)):
        explain = frozenset(k for k in pol if np.isfinite(ll[t - 1, k]))
        if explain:
            assert one.contexts()[t] == explain
            checked += 1
    assert checked > 0
    # every model consistent since the reset is consistent with the last transition
    since = cf.ContextFilter(system.bank).run(zs, 0)
    assert all(a <= b for a, b in zip(since.contexts(), one.contexts()))


def test_window_must_be_a_positive_integer():
    system = figure1()
    zs = system.sample_trial(policy=0, rng=1).observations
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(cf.CtxfilterError, match="window"):
            cf.filter_batch(system.bank, [zs], 0, window=bad)


# ----------------------------------------------------------------------------- the streaming windowed filter

def _stream(f, zs, policy):
    """reset + update through a trajectory: per step the set, log beliefs, log-likelihood, changed, restarted."""
    out = []
    for t, z in enumerate(zs):
        f.reset(policy, z) if t == 0 else f.update(z)
        out.append((f.context, f.log_mu.copy(), f.log_likelihood, f.changed, f.restarted, f.context_id, f.mu.copy()))
    return out


@settings(max_examples=40, deadline=None)
@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 60),
       window=st.one_of(st.integers(1, 6), st.integers(17, 40), st.just(10 ** 12)),
       p_missing=st.sampled_from([0.0, 0.2]))
def test_streaming_windowed_filter_equals_filter_batch_and_brute_force(bank, seed, T, window, p_missing):
    """``ContextFilter(bank, window=W)``, fed one observation at a time, gives ``filter_batch(window=W)``'s
    sets, ids, beliefs, log-likelihoods and restarts and the brute-force reference's sets and beliefs —
    windows longer than the trajectory (the ring of the last W transitions grows with the points seen,
    so W = 10**12 costs no memory), missing observations and shrunk windows (restarts) included."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=p_missing, p_jump=0.3, policy=policy)
    registry = cf.ContextRegistry()
    want = cf.filter_batch(bank, [zs], policy, window=window, registry=registry)[0]
    f = cf.ContextFilter(bank, window=window, registry=registry)
    got = _stream(f, zs, policy)
    sets, logs, _ = windowed_context(bank, zs, policy, window)
    assert [g[0] for g in got] == want.contexts() == sets
    assert [g[5] for g in got] == want.context_ids.tolist()
    # the same kernel operations in the same order: the same bits as the batch
    # (review 10 #8: the batch took numpy's exp, the streaming filter the kernels')
    np.testing.assert_array_equal(np.array([g[6] for g in got]), want.mu)
    np.testing.assert_allclose(np.exp(np.array([g[1] for g in got])), np.exp(logs), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.array([g[2] for g in got]), want.log_likelihoods)   # the reset's 0 too
    assert [t for t, g in enumerate(got) if g[4]] == want.restarts.tolist()
    changed = [t for t, g in enumerate(got) if g[3] and t > 0]
    assert changed == want.change_points.tolist()
    # run() gives filter_batch's result and leaves the filter where the updates left it
    g = cf.ContextFilter(bank, window=window, registry=registry)
    res = g.run(zs, policy, return_mu=bool(seed % 2))
    assert res.context_ids.tolist() == want.context_ids.tolist()
    assert np.array_equal(g.log_mu, f.log_mu) and g.context == f.context
    assert (g.log_likelihood, g.changed, g.restarted) == (got[-1][2], got[-1][3], got[-1][4]) or T == 1
    # both continue alike
    z_next = trajectory(bank, rng, 2, p_missing=0.0, p_jump=0.3, policy=policy)[1]
    f.update(z_next)
    g.update(z_next)
    assert np.array_equal(g.log_mu, f.log_mu) and g.log_likelihood == f.log_likelihood


def test_windowed_filter_default_is_the_since_reset_filter():
    system = figure1()
    zs = system.sample_trial(policy=0, rng=5).observations
    plain = cf.ContextFilter(system.bank)
    assert plain.window is None
    a = plain.run(zs, 0)
    b = cf.ContextFilter(system.bank, window=None).run(zs, 0)
    assert a.context_ids.tolist() == b.context_ids.tolist()
    np.testing.assert_array_equal(a.mu, b.mu)


def test_windowed_filter_on_empty_raise_refuses_an_observation_no_domain_holds_and_changes_nothing():
    system = figure1()
    bank = system.bank
    zs = system.sample_trial(policy=0, rng=3).observations
    far = np.full(bank.dim, 1e6)
    f = cf.ContextFilter(bank, on_empty="raise", window=2)
    with pytest.raises(cf.EmptyContextError):
        f.reset(0, far)
    assert f.policy is None
    f.reset(0, zs[0])
    f.update(zs[1])
    before = (f.context, f.log_mu.copy(), f.log_likelihood)
    with pytest.raises(cf.EmptyContextError):
        f.update(far)
    assert f.context == before[0] and np.array_equal(f.log_mu, before[1])
    with pytest.raises(cf.EmptyContextError):
        f.reset(0, far)    # a refused reset changes nothing either
    assert f.context == before[0] and np.array_equal(f.log_mu, before[1]) and f.policy == 0
    f.update(zs[2])        # continues as if the refused observations had never come
    g = cf.ContextFilter(bank, window=2)
    g.run(np.asarray(zs[:3]), 0)
    assert np.array_equal(f.log_mu, g.log_mu)
    with pytest.raises(cf.EmptyContextError) as exc:
        f.run(np.vstack([zs[:4], far[None, :]]), 0)
    assert exc.value.step == 4
    assert np.array_equal(f.log_mu, g.log_mu)
    # under "reset" the same observation empties the set, and the next one starts over from the domains
    h = cf.ContextFilter(bank, window=2)
    h.reset(0, zs[0])
    h.update(far)
    assert h.context == frozenset() and h.log_likelihood == -np.inf
    h.update(zs[1])
    assert h.restarted and h.context == frozenset(k for k in bank.indices(0).tolist()
                                                   if bank.models[k].domain.contains(zs[1]))


def test_windowed_filter_refuses_options_it_cannot_honour():
    system = figure1()
    for kw in ({"on_empty": "keep"}, {"on_empty": "skip"}, {"carry": 0.5}):
        with pytest.raises(cf.ValidationError, match="window"):
            cf.ContextFilter(system.bank, window=3, **kw)
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(cf.CtxfilterError, match="window"):
            cf.ContextFilter(system.bank, window=bad)
