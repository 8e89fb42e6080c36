"""Bounded noise: densities against scipy.stats to 1e-12, supports, sampling, moments."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

import ctxfilter as cf


@pytest.mark.parametrize("d", [1, 2, 3, 5])
@pytest.mark.parametrize("radius", [0.3, 1.0, 2.5, 6.0, 12.0])
def test_truncated_gaussian_matches_scipy(d, radius):
    rng = np.random.default_rng(d * 100 + int(radius * 10))
    M = rng.normal(size=(d, d))
    cov = M @ M.T + 0.5 * np.eye(d)
    noise = cf.TruncatedGaussian(cov, radius)
    w = noise.sample(200, rng)
    want = stats.multivariate_normal(np.zeros(d), cov).logpdf(w) - stats.chi2.logcdf(radius ** 2, d)
    np.testing.assert_allclose(noise.logpdf(w), np.atleast_1d(want), rtol=1e-12, atol=1e-12)
    # the normalising mass is exactly the chi-square CDF
    assert noise.log_mass == pytest.approx(stats.chi2.logcdf(radius ** 2, d), rel=1e-12, abs=1e-14)


def test_truncated_gaussian_1d_is_truncnorm():
    noise = cf.TruncatedGaussian([[0.25]], 1.7)
    w = np.linspace(-0.5 * 1.7, 0.5 * 1.7, 41)[:, None]
    want = stats.truncnorm.logpdf(w[:, 0] / 0.5, -1.7, 1.7) - np.log(0.5)
    np.testing.assert_allclose(noise.logpdf(w), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("a", [0.05, 0.5, 1.0, 3.0, 9.0, 40.0])
def test_box_truncated_gaussian_matches_truncnorm(a):
    std = np.array([0.3, 1.2])
    noise = cf.BoxTruncatedGaussian(std, a * std)
    rng = np.random.default_rng(7)
    w = noise.sample(300, rng)
    want = np.sum(stats.truncnorm.logpdf(w / std, -a, a) - np.log(std), axis=1)
    np.testing.assert_allclose(noise.logpdf(w), want, rtol=1e-12, atol=1e-12)


def test_uniform_matches_scipy():
    h = np.array([0.2, 1.5, 3.0])
    noise = cf.UniformNoise(h)
    w = np.random.default_rng(1).uniform(-h, h, size=(50, 3))
    want = np.sum(stats.uniform.logpdf(w, -h, 2 * h), axis=1)
    np.testing.assert_allclose(noise.logpdf(w), want, rtol=1e-12, atol=1e-12)


def test_supports_are_closed_and_exact():
    u = cf.UniformNoise([0.5, 0.25])
    assert np.isfinite(u.logpdf([0.5, -0.25]))
    assert u.logpdf([np.nextafter(0.5, 1), 0.0]) == -np.inf
    b = cf.BoxTruncatedGaussian([1.0], [0.75])
    assert np.isfinite(b.logpdf([0.75])) and b.logpdf([np.nextafter(0.75, 1)]) == -np.inf
    g = cf.TruncatedGaussian(np.eye(2), 2.0)
    assert np.isfinite(g.logpdf([2.0, 0.0]))
    assert g.logpdf([np.nextafter(2.0, 3), 0.0]) == -np.inf
    assert g.contains([0.0, 2.0]) and not g.contains([1.5, 1.5])


@pytest.mark.parametrize("noise", [
    cf.TruncatedGaussian([[1.0, 0.3], [0.3, 0.5]], 1.5),
    cf.BoxTruncatedGaussian([0.5, 1.0], [0.4, 2.0]),
    cf.UniformNoise([0.1, 2.0]),
], ids=["ellipsoid", "box", "uniform"])
def test_samples_lie_in_support_and_match_moments(noise):
    rng = np.random.default_rng(3)
    w = noise.sample(40000, rng)
    assert w.shape == (40000, 2)
    assert np.all(noise.contains(w))
    np.testing.assert_allclose(w.mean(axis=0), 0.0, atol=0.02)
    np.testing.assert_allclose(np.cov(w.T), noise.cov, rtol=0.05, atol=0.003)


def test_truncated_gaussian_radius_distribution():
    noise = cf.TruncatedGaussian(np.diag([4.0, 1.0, 0.25]), 2.0)
    w = noise.sample(5000, np.random.default_rng(11))
    q = np.sum((w / np.sqrt([4.0, 1.0, 0.25])) ** 2, axis=1)
    # q ~ chi2_3 truncated at 4
    F = stats.chi2(3).cdf
    res = stats.kstest(q, lambda x: F(x) / F(4.0))
    assert res.pvalue > 1e-3


def test_same_seed_same_samples():
    noise = cf.TruncatedGaussian(np.eye(2), 1.0)
    np.testing.assert_array_equal(noise.sample(10, 5), noise.sample(10, np.random.default_rng(5)))


@given(r=st.floats(0.05, 30.0), d=st.integers(1, 6))
def test_log_mass_accurate_in_both_tails(r, d):
    noise = cf.TruncatedGaussian(np.eye(d), r)
    assert noise.log_mass == pytest.approx(stats.chi2.logcdf(r * r, d), rel=1e-10, abs=1e-14)


def test_noise_bad_input():
    with pytest.raises(cf.ValidationError, match="'cov' parameter of TruncatedGaussian must be symmetric positive definite"):
        cf.TruncatedGaussian([[1.0, 2.0], [2.0, 1.0]], 1.0)
    with pytest.raises(cf.ValidationError, match="'cov'.*symmetric"):
        cf.TruncatedGaussian([[1.0, 0.5], [0.0, 1.0]], 1.0)
    with pytest.raises(cf.ValidationError, match="'radius'"):
        cf.TruncatedGaussian(np.eye(2), -1.0)
    with pytest.raises(cf.ParameterTypeError, match="'cov'"):
        cf.TruncatedGaussian("abc", 1.0)
    with pytest.raises(cf.ValidationError, match="'cov'.*finite"):
        cf.TruncatedGaussian([[np.nan, 0], [0, 1]], 1.0)
    with pytest.raises(cf.ValidationError, match="'std'"):
        cf.BoxTruncatedGaussian([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(cf.ValidationError, match="same shape"):
        cf.BoxTruncatedGaussian([1.0, 1.0], [1.0])
    with pytest.raises(cf.ValidationError, match="'half_width'"):
        cf.UniformNoise([0.0])
    with pytest.raises(cf.ValidationError, match=r"shape \(2,\) or \(N, 2\)"):
        cf.UniformNoise([1.0, 1.0]).logpdf([1.0, 2.0, 3.0])
    with pytest.raises(cf.ParameterTypeError, match="Generator"):
        cf.UniformNoise([1.0]).sample(3, rng="seed")


def _box_var_exact(a: float, h: float) -> float:
    """Var of N(0, σ²) truncated to [−h, h], a = h/σ, from the power series in exact rationals."""
    from fractions import Fraction
    u = Fraction(a) ** 2
    num = den = Fraction(0)
    c = Fraction(1)
    for k in range(80):
        num += c / (2 * k + 3)
        den += c / (2 * k + 1)
        c = c * (-u / 2) / (k + 1)
    return float(Fraction(h) ** 2 * num / den)


@given(st.floats(1e-300, 4.0), st.floats(1e-6, 1e6))
def test_box_truncated_gaussian_cov_keeps_every_bit(a, std):
    """The covariance where the closed form cancels (small h/σ: it used to go negative): within
    a few ulps of the exact value, never negative, tending to the uniform h²/3."""
    h = a * std
    if not h > 1e-150:                  # h²/3 itself below the normal floats: 0 is the right rounding
        return
    noise = cf.BoxTruncatedGaussian([std], [h])
    got = noise.cov[0, 0]
    want = _box_var_exact(a, h) if a < 1.0 else stats.truncnorm(-a, a, scale=std).var()
    assert got > 0
    np.testing.assert_allclose(got, want, rtol=1e-13 if a < 1.0 else 1e-11)


@pytest.mark.parametrize("d", [1, 2, 5])
@pytest.mark.parametrize("radius", [1e-100, 1e-30, 1e-8])
def test_truncated_gaussian_tiny_radius_keeps_its_mass(d, radius):
    """The deep lower tail of the chi-square CDF in log space (the mass of radius 1e-100 in d = 5 is
    about 1e-502: it used to be refused, and the covariance of d = 2 came out exactly 0)."""
    g = cf.TruncatedGaussian(np.eye(d), radius)
    # small radius: the truncated normal is nearly uniform on the ball, E[w_i²] = r²/(d + 2) (1 − O(r²))
    np.testing.assert_allclose(np.diag(g.cov), radius ** 2 / (d + 2), rtol=1e-12)
    w = np.zeros(d)
    # log density at 0: −log(volume of the ball of radius r) (1 + O(r²))
    from scipy.special import gammaln
    log_vol = d / 2 * np.log(np.pi) + d * np.log(radius) - gammaln(d / 2 + 1)
    np.testing.assert_allclose(g.logpdf(w), -log_vol, rtol=1e-12)


def test_noise_scales_whose_squares_are_not_normal_floats_are_refused():
    """Review 10 #11: UniformNoise([1e308]) had log_norm -inf (ruled out everywhere), BoxTruncatedGaussian
    ([1e-300], [1e300]) a NaN covariance, and several raised raw RuntimeWarnings at construction."""
    for make, name in ((lambda: cf.UniformNoise([1e308]), "half_width"),
                       (lambda: cf.UniformNoise([1e-320]), "half_width"),
                       (lambda: cf.BoxTruncatedGaussian([1e-300], [1e300]), "std"),
                       (lambda: cf.BoxTruncatedGaussian([1.0], [1e200]), "half_width"),
                       (lambda: cf.BoxTruncatedGaussian([1e-320], [1e-320]), "std"),
                       (lambda: cf.TruncatedGaussian([[1e308]], 1e3), "cov"),
                       (lambda: cf.TruncatedGaussian([[1e-320]], 2.0), "cov"),
                       (lambda: cf.BoxTruncatedGaussian([1e-80], [1e80]), "half_width")):    # review 12 #4
        with pytest.raises(cf.ValidationError, match=f"'{name}'"):
            make()
    # the edges of the range are fine, with finite constants and covariances
    for w in (cf.UniformNoise([1e150]), cf.UniformNoise([1e-150]), cf.BoxTruncatedGaussian([1e-75], [1e75]),
              cf.TruncatedGaussian([[1e300]], 3.0), cf.TruncatedGaussian([[1e-300]], 3.0)):
        assert np.isfinite(w.log_norm) and np.isfinite(w.cov).all()
    np.testing.assert_allclose(cf.BoxTruncatedGaussian([1e-75], [1e75]).cov, [[1e-150]], rtol=1e-12)
    box = cf.BoxTruncatedGaussian([1e-75], [1e75])
    assert box.contains([0.5e75]) and np.isfinite(box.logpdf([0.5e75]))


def _old_cov_decision(cov):
    """Before the bound shortcut: Cholesky, then every eigenvalue in [1e-300, 1e300] (eigvalsh each time)."""
    with np.errstate(all="ignore"):
        sym = 0.5 * (cov + cov.T)
        try:
            L = np.linalg.cholesky(sym)
        except np.linalg.LinAlgError:
            return False, None
        if not (np.all(np.diag(L) > 0) and np.all(np.isfinite(L))):
            return False, None
        ev = np.linalg.eigvalsh(sym)
    return bool(ev.min() >= 1e-300 and ev.max() <= 1e300), ev


@given(d=st.integers(1, 3), logs=st.lists(st.floats(-320.0, 320.0), min_size=3, max_size=3),
       seed=st.integers(0, 2 ** 16))
def test_truncated_gaussian_cov_range_decided_as_by_eigenvalues(d, logs, seed):
    """The constructor computes eigenvalues only near the limits (trace and ||L^-1||_F bound them); it
    accepts and refuses exactly what testing every eigenvalue does."""
    Q = np.linalg.qr(np.random.default_rng(seed).normal(size=(d, d)))[0]
    with np.errstate(all="ignore"):
        cov = (Q * np.power(10.0, np.array(logs[:d]))) @ Q.T
    if not np.all(np.isfinite(cov)):
        return
    ok, ev = _old_cov_decision(cov)
    if ev is not None:       # within rounding of a limit, or of a singular matrix, either answer is right
        near = np.abs(np.log10(np.abs(ev) + 1e-320)) - 300.0
        if np.any(np.abs(near) < 1e-6) or not ev.min() > 1e-10 * ev.max():
            return
    try:
        cf.TruncatedGaussian(cov, 3.0)
        got = True
    except cf.ValidationError as exc:
        assert "'cov'" in str(exc)
        got = False
    assert got == ok


def test_ragged_and_complex_parameters_are_refused_by_name():
    """Review 12 #15/#16: ragged values raised NumPy's ValueError (an np.ndim / np.atleast_1d before the
    check), and complex arrays a ComplexWarning before the clear error."""
    ragged = [[0.1, 0.2], [0.3]]
    nz, dom = cf.UniformNoise([1.0, 1.0]), cf.Box([-1.0, -1.0], [1.0, 1.0])
    for make, name in ((lambda: cf.UniformNoise(ragged), "half_width"),
                       (lambda: cf.BoxTruncatedGaussian(ragged, [1.0, 1.0]), "std"),
                       (lambda: cf.BoxTruncatedGaussian([1.0, 1.0], ragged), "half_width"),
                       (lambda: cf.TruncatedGaussian(ragged, 2.0), "cov"),
                       (lambda: cf.LinearPhaseModel(ragged, [0.0, 0.0], nz, dom), "A"),
                       (lambda: cf.LinearPhaseModel(np.eye(2), ragged, nz, dom), "b"),
                       (lambda: cf.Box(np.array([1 + 1j, 0]), [2.0, 2.0]), "lo"),
                       (lambda: cf.UniformNoise([np.complex128(1 + 1j)]), "half_width")):
        with pytest.raises(cf.ParameterTypeError, match=f"'{name}'"):
            make()
    # scalars still stand for 1-D values
    assert cf.TruncatedGaussian(0.5, 2.0).dim == 1 and cf.UniformNoise(0.5).dim == 1
    assert cf.LinearPhaseModel(0.5, 0.1, cf.UniformNoise(1.0), cf.Box([-1.0], [1.0])).dim == 1
