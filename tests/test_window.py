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
