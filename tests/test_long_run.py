"""A million steps: no underflow, no NaN, beliefs still sum to 1, the true model wins."""

import numpy as np
import pytest
from scipy.signal import lfilter

import ctxfilter as cf


def test_million_steps_stay_exact():
    T = 1_000_000
    rng = np.random.default_rng(2026)
    dom = cf.Box([-50.0, -50.0], [50.0, 50.0])
    sig = 0.1
    noise = cf.TruncatedGaussian(np.eye(2) * sig ** 2, 40.0)   # wide bound: no model is ever ruled out
    a_true, a_alt = 0.9, 0.902                                  # a near twin: ~6 sd away after 1e6 steps
    models = [cf.LinearPhaseModel(np.eye(2) * a, np.zeros(2), noise, dom) for a in (a_true, a_alt, 0.5)]
    bank = cf.ModelBank(models)
    w = noise.sample(T, rng)
    zs = np.column_stack([lfilter([1.0], [1.0, -a_true], w[:, i]) for i in range(2)])
    f = cf.ContextFilter(bank)
    res = f.run(zs, 0, return_mu=False)
    assert np.isfinite(res.log_likelihood)
    # the fast path sums telescoping log-normalisers; the per-step path sums a million
    # per-step values: the same total, and the same final beliefs, to rounding
    g = cf.ContextFilter(bank)
    slow = g.run(zs, 0, return_mu=True)
    assert np.all(np.isfinite(slow.log_likelihoods))
    assert res.log_likelihood == pytest.approx(slow.log_likelihood, rel=1e-12)
    assert f.log_likelihood == pytest.approx(slow.log_likelihoods[-1], rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(f.log_mu, g.log_mu, rtol=1e-12)
    np.testing.assert_allclose(slow.mu.sum(axis=1), 1.0, atol=1e-12)
    assert res.context_sets[int(res.context_ids[-1])] == {0, 1, 2}
    mu = f.mu
    assert not np.isnan(mu).any()
    assert mu.sum() == pytest.approx(1.0, abs=1e-12)
    assert mu[0] > 0.999 and 0.0 < mu[1] < 1e-3      # the true model ahead, the near twin alive
    assert mu[2] == 0.0 or mu[2] < 1e-300   # a = 0.5 is hopeless: underflows in exp, but stays in K
    assert 2 in f.context               # membership is decided by the log belief, not by exp
    assert np.isfinite(f.log_mu).all()

    # no drift: the recursive log beliefs equal the batch sum of transition log-densities
    from scipy.special import logsumexp

    total = bank.transition_loglik(zs).sum(axis=0)
    want = total - logsumexp(total)
    # (to 1e-13 of the accumulated log-likelihood: the rounding of a million additions)
    np.testing.assert_allclose(f.log_mu, want, rtol=1e-9, atol=1e-13 * np.abs(total).max())
