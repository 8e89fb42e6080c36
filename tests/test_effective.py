"""Effective banks (observation noise, k-step transitions): the outer bounds against brute-force sampling."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import random_domain, random_noise

import ctxfilter as cf
from ctxfilter.effective import SLACK, effective_bank, effective_model, effective_noise, enlarge_domain
from ctxfilter.systems import figure1


def extreme_noise(noise, rng, count):
    """Draws concentrated on the support's boundary (box corners, ellipsoid rim), plus ordinary ones."""
    d = noise.dim
    out = noise.sample(count, rng)
    half = count // 2
    if isinstance(noise, cf.TruncatedGaussian):
        u = rng.standard_normal((half, d))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rim = (u * noise.radius) @ noise._L.T
        rim = rim[noise.contains(rim)]
        out[:rim.shape[0]] = rim
    else:
        out[:half] = rng.choice([-1.0, 1.0], size=(half, d)) * noise.half_width
    return out


def _matrix(rng, d):
    return rng.uniform(-1.2, 1.2, size=(d, d)) / np.sqrt(d)


@given(seed=st.integers(0, 2 ** 32 - 1), d=st.integers(1, 4), steps=st.integers(1, 3), with_obs=st.booleans())
def test_no_sampled_residual_falls_outside(seed, d, steps, with_obs):
    """z_{t+k} − A^k z_t − b_k = Σ A^j w + v' − A^k v, simulated, always inside the effective bound."""
    rng = np.random.default_rng(seed)
    A, b = _matrix(rng, d), rng.uniform(-1, 1, size=d)
    noise = random_noise(rng, d)
    obs = random_noise(rng, d) if with_obs or steps == 1 else None
    model = cf.LinearPhaseModel(A, b, noise, cf.Box(np.full(d, -np.inf), np.full(d, np.inf)))
    eff = effective_model(model, obs, steps)
    N = 400
    y0 = rng.uniform(-3, 3, size=(N, d))
    y = y0.copy()
    for _ in range(steps):
        y = y @ A.T + b + extreme_noise(noise, rng, N)
    z0, z1 = y0, y
    if obs is not None:
        z0 = y0 + extreme_noise(obs, rng, N)
        z1 = y + extreme_noise(obs, rng, N)
    lp = eff.logpdf(z0, z1)
    assert np.all(np.isfinite(lp)), f"{np.sum(~np.isfinite(lp))} of {N} residuals outside {eff.noise}"


@given(seed=st.integers(0, 2 ** 32 - 1), d=st.integers(1, 3))
def test_enlarged_domain_holds_every_observation(seed, d):
    rng = np.random.default_rng(seed)
    dom = random_domain(rng, d)
    obs = random_noise(rng, d)
    big = enlarge_domain(dom, obs)
    y = dom.sample(300, rng)
    if isinstance(dom, cf.Box):
        y[:100] = np.where(rng.uniform(size=(100, d)) < 0.5, dom.lo, dom.hi)   # corners
    z = y + extreme_noise(obs, rng, y.shape[0])
    assert np.all(big.contains(z))
    assert np.all(big.contains(y))


@given(seed=st.integers(0, 2 ** 32 - 1), d=st.integers(1, 4))
def test_box_bound_is_the_tight_box(seed, d):
    """Box noise and box observation noise, one step: half-widths h_w + h_v + |A| h_v, attained at corners."""
    rng = np.random.default_rng(seed)
    A = _matrix(rng, d)
    hw, hv = rng.uniform(0.05, 1.0, size=d), rng.uniform(0.05, 1.0, size=d)
    eff = effective_noise(cf.UniformNoise(hw), A, cf.UniformNoise(hv))
    want = hw + hv + np.abs(A) @ hv
    np.testing.assert_allclose(eff.half_width, want * (1 + SLACK), rtol=1e-14)
    # the bound is attained: w = h_w, v' = h_v, v = -sign(A) h_v in each coordinate (one at a time)
    for i in range(d):
        r = hw[i] + hv[i] + np.abs(A[i]) @ hv
        assert r <= eff.half_width[i] <= r * (1 + 2 * SLACK)


def test_covariance_is_exact():
    """The effective density has the residual's covariance (box family: its diagonal)."""
    rng = np.random.default_rng(5)
    A = _matrix(rng, 2)
    w = cf.TruncatedGaussian(np.array([[0.02, 0.005], [0.005, 0.01]]), 2.5)
    v = cf.BoxTruncatedGaussian([0.05, 0.08], [0.1, 0.2])
    eff = effective_noise(w, A, v, steps=2)
    want = w.cov + A @ w.cov @ A.T + v.cov + (A @ A) @ v.cov @ (A @ A).T
    np.testing.assert_allclose(eff.cov_matrix, want, rtol=1e-12)
    N = 200_000
    r = w.sample(N, rng) @ A.T + w.sample(N, rng) + v.sample(N, rng) - v.sample(N, rng) @ (A @ A).T
    np.testing.assert_allclose(np.cov(r.T), want, rtol=0.03, atol=1e-5)


def test_identity_without_obs_noise():
    bank = figure1().bank
    assert effective_bank(bank) is bank
    assert effective_model(bank.models[0]) is bank.models[0]
    assert effective_noise(bank.models[0].noise, bank.models[0].A) is bank.models[0].noise
    two = effective_bank(bank, None, 2)
    np.testing.assert_allclose(two.models[3].A, bank.models[3].A @ bank.models[3].A)
    assert two.models[3].domain is bank.models[3].domain
    assert two.labels == bank.labels and np.array_equal(two.priors, bank.priors)


def test_obs_noise_is_validated():
    bank = figure1().bank
    with pytest.raises(cf.ParameterTypeError, match="obs_noise"):
        cf.ContextFilter(bank, obs_noise=0.1)
    with pytest.raises(cf.ValidationError, match="dimension 2"):
        cf.ContextFilter(bank, obs_noise=cf.UniformNoise([0.1, 0.1, 0.1]))
    with pytest.raises(cf.ValidationError, match="bounded"):
        cf.ContextFilter(bank, obs_noise=cf.TruncatedGaussian(np.eye(2), np.inf))
    sym = cf.ModelBank([cf.MarkovModel([[0.5, 0.5], [0.5, 0.5]], [0, 1])])
    with pytest.raises(cf.ValidationError, match="continuous"):
        cf.ContextFilter(sym, obs_noise=cf.UniformNoise([0.1]))


def test_true_model_never_ruled_out_under_obs_noise():
    """With the observation noise known, no noisy trial of figure 1 ever empties the set or loses its mode."""
    system = figure1()
    rng = np.random.default_rng(2)
    obs = cf.BoxTruncatedGaussian([0.0075, 0.0075], [0.0225, 0.0225])
    f = cf.ContextFilter(system.bank, obs_noise=obs)
    for i in range(60):
        tr = system.sample_trial(i % 2, rng)
        z = tr.observations + obs.sample(tr.observations.shape[0], rng)
        res = f.run(z, tr.policy)
        assert res.restarts.size == 0
        assert all(tr.annotations["model"] in c for c in res.contexts())


def test_overflowing_observation_noise_is_named():
    """Review 10 #9: a huge obs_noise overflowed the residual's bound and the error blamed A^k and max_skips."""
    import ctxfilter as cf
    bank = cf.ModelBank([cf.LinearPhaseModel([[1e5, 0.0], [0.0, 1e5]], [0.0, 0.0], cf.UniformNoise([0.1, 0.1]),
                                             cf.Box([-1.0, -1.0], [1.0, 1.0]))])
    big = cf.TruncatedGaussian(np.eye(2) * 1e300, 3.0)      # A C_v A^T overflows
    with pytest.raises(cf.ValidationError, match="observation noise") as err:
        cf.ContextFilter(bank, obs_noise=big)
    assert "max_skips" not in str(err.value) and type(err.value) is cf.ValidationError
