"""The jitted filter against the plain NumPy reference, on random banks and trajectories."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from reference import ReferenceFilter, transition_logpdf
from strategies import banks, trajectory


def _zeros_agree(flt, want_zero, edge=1e-6):
    """Is ``flt.mu`` 0 exactly where ``want_zero`` says?  A belief within ``edge`` of the
    underflow threshold of exp (log ≈ -745.13) is not judged: two paths that round
    differently may put it on either side (docs/design.md)."""
    lm = np.asarray(flt.log_mu)
    near = np.abs(lm - np.log(np.nextafter(0.0, 1.0))) < edge
    return np.array_equal((flt.mu == 0)[~near], np.asarray(want_zero)[~near])


def _compare(bank, zs, policy, on_empty):
    ref = ReferenceFilter(bank, on_empty)
    flt = cf.ContextFilter(bank, on_empty=on_empty)
    try:
        sets, mus, lls, rs = ref.run(list(zs), policy)
    except cf.EmptyContextError:
        with pytest.raises(cf.EmptyContextError):
            flt.run(zs, policy)
        return None
    res = flt.run(zs, policy)
    assert res.contexts() == sets
    assert np.array_equal(res.mu == 0, mus == 0), "exact zeros must agree"
    np.testing.assert_allclose(res.mu, mus, rtol=1e-9, atol=1e-300)
    np.testing.assert_array_equal(np.isfinite(res.log_likelihoods), np.isfinite(lls))
    fin = np.isfinite(lls)
    np.testing.assert_allclose(res.log_likelihoods[fin], lls[fin], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(np.flatnonzero(rs), res.restarts)
    # the fast path (no beliefs per step, lazy normalisation): same sets, total and final state
    fast_flt = cf.ContextFilter(bank, on_empty=on_empty)
    fast = fast_flt.run(zs, policy, return_mu=False)
    assert fast.mu is None and fast.log_likelihoods is None
    assert fast.contexts() == sets
    np.testing.assert_array_equal(fast.restarts, res.restarts)
    total = float(np.sum(lls))
    if np.isfinite(total):
        assert fast.log_likelihood == pytest.approx(total, rel=1e-9, abs=1e-9)
    else:
        assert fast.log_likelihood == total
    assert _zeros_agree(fast_flt, mus[-1] == 0)
    np.testing.assert_allclose(fast_flt.mu, mus[-1], rtol=1e-9, atol=1e-300)
    assert fast_flt.log_likelihood == pytest.approx(flt.log_likelihood, rel=1e-9, abs=1e-9) \
        or fast_flt.log_likelihood == flt.log_likelihood == -np.inf
    assert (fast_flt.changed, fast_flt.restarted) == (flt.changed, flt.restarted)
    return res


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40),
       on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_run_matches_reference(bank, seed, T, on_empty):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=policy)
    _compare(bank, zs, policy, on_empty)


@given(bank=banks(kind="linear", dim=2, max_models=12), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 300),
       p_missing=st.sampled_from([0.0, 0.02, 0.2]), p_jump=st.sampled_from([0.0, 0.01, 0.1]),
       on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_fast_path_matches_per_step_path(bank, seed, T, p_missing, p_jump, on_empty):
    """Phase-plane runs long enough for the lazily normalised blocks of run(return_mu=False)."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=p_missing, p_jump=p_jump, policy=policy)
    slow_f = cf.ContextFilter(bank, on_empty=on_empty)
    fast_f = cf.ContextFilter(bank, on_empty=on_empty)
    try:
        slow = slow_f.run(zs, policy, return_mu=True)
    except cf.EmptyContextError as e:
        with pytest.raises(cf.EmptyContextError) as got:
            fast_f.run(zs, policy, return_mu=False)
        assert got.value.step == e.step
        return
    fast = fast_f.run(zs, policy, return_mu=False)
    np.testing.assert_array_equal(fast.context_ids, slow.context_ids)
    np.testing.assert_array_equal(fast.restarts, slow.restarts)
    assert fast.log_likelihood == pytest.approx(slow.log_likelihood, rel=1e-12, abs=1e-12) \
        or fast.log_likelihood == slow.log_likelihood == -np.inf
    assert fast_f.log_likelihood == pytest.approx(slow_f.log_likelihood, rel=1e-12, abs=1e-12) \
        or fast_f.log_likelihood == slow_f.log_likelihood == -np.inf
    assert _zeros_agree(fast_f, slow_f.mu == 0)
    np.testing.assert_allclose(fast_f.mu, slow_f.mu, rtol=1e-12, atol=1e-300)
    assert (fast_f.changed, fast_f.restarted, fast_f.context) == (slow_f.changed, slow_f.restarted, slow_f.context)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 25),
       on_empty=st.sampled_from(["reset", "keep"]))
def test_step_by_step_matches_reference(bank, seed, T, on_empty):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=policy)
    ref = ReferenceFilter(bank, on_empty)
    flt = cf.ContextFilter(bank, on_empty=on_empty)
    prev = None
    for t, z in enumerate(zs):
        zz = None if np.any(np.isnan(z)) else z
        if bank.kind == "markov" and zz is not None:
            zz = int(zz)
        if t == 0:
            lik = ref.reset(policy, zz)
            flt.reset(policy, zz)
        else:
            lik = ref.update(zz)
            flt.update(zz)
        assert flt.context == ref.context
        np.testing.assert_allclose(flt.mu, ref.mu, rtol=1e-9, atol=1e-300)
        assert np.all(flt.mu[list(set(range(len(bank))) - flt.context)] == 0.0)
        if np.isfinite(lik):
            assert flt.log_likelihood == pytest.approx(lik, rel=1e-9, abs=1e-9)
        else:
            assert flt.log_likelihood == -np.inf
        assert flt.changed == (t == 0 or prev != flt.context)
        prev = flt.context


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), n_traj=st.integers(1, 6),
       on_empty=st.sampled_from(["reset", "keep"]), return_mu=st.booleans())
def test_filter_batch_matches_run(bank, seed, n_traj, on_empty, return_mu):
    rng = np.random.default_rng(seed)
    pols = [int(rng.choice(bank.policies)) for _ in range(n_traj)]
    trajs = [trajectory(bank, rng, int(rng.integers(1, 30)), policy=p) for p in pols]
    reg = cf.ContextRegistry()
    batch = cf.filter_batch(bank, trajs, pols, on_empty=on_empty, return_mu=return_mu, registry=reg)
    flt = cf.ContextFilter(bank, on_empty=on_empty, registry=reg)
    for z, p, got in zip(trajs, pols, batch):
        want = flt.run(z, p, return_mu=return_mu)
        np.testing.assert_array_equal(got.context_ids, want.context_ids)
        assert got.context_sets == want.context_sets
        if return_mu:
            np.testing.assert_array_equal(got.log_likelihoods, want.log_likelihoods)
        else:
            assert got.log_likelihoods is None and want.log_likelihoods is None
        assert got.log_likelihood == want.log_likelihood or np.isnan(want.log_likelihood)
        np.testing.assert_array_equal(got.change_points, want.change_points)
        np.testing.assert_array_equal(got.restarts, want.restarts)
        if return_mu:
            np.testing.assert_array_equal(got.mu, want.mu)
        else:
            assert got.mu is None


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 30))
def test_transition_loglik_matches_reference(bank, seed, T):
    rng = np.random.default_rng(seed)
    zs = trajectory(bank, rng, T, p_missing=0.0, policy=0)
    got = bank.transition_loglik(zs)
    for t in range(T - 1):
        for k, mdl in enumerate(bank.models):
            y0, y1 = (int(zs[t]), int(zs[t + 1])) if bank.kind == "markov" else (zs[t], zs[t + 1])
            want = transition_logpdf(mdl, y0, y1)
            from reference import in_domain
            if not in_domain(mdl, y0):
                want = -np.inf
            if np.isfinite(want):
                assert got[t, k] == pytest.approx(want, rel=1e-12, abs=1e-12)
            else:
                assert got[t, k] == -np.inf
            # the model object agrees with the bank exactly
            assert mdl.logpdf(y0, y1) == got[t, k]


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), n_traj=st.integers(1, 5))
def test_filter_batch_raises_like_run(bank, seed, n_traj):
    rng = np.random.default_rng(seed)
    pols = [int(rng.choice(bank.policies)) for _ in range(n_traj)]
    trajs = [trajectory(bank, rng, int(rng.integers(1, 25)), policy=p) for p in pols]
    expected = None
    for i, (z, p) in enumerate(zip(trajs, pols)):
        try:
            cf.ContextFilter(bank, on_empty="raise").run(z, p)
        except cf.EmptyContextError as exc:
            expected = (i, exc.step)
            break
    if expected is None:
        assert len(cf.filter_batch(bank, trajs, pols, on_empty="raise")) == n_traj
    else:
        with pytest.raises(cf.EmptyContextError, match=f"trajectory {expected[0]} ") as info:
            cf.filter_batch(bank, trajs, pols, on_empty="raise")
        assert info.value.step == expected[1]
