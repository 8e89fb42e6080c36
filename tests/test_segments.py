"""Segmented fits (``fit_bank(max_segments=...)``) and attractor-respecting merges (``fixed_point_tol``)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

import ctxfilter as cf
from ctxfilter.fitting import fixed_point, fixed_points_agree, segment_trial


def _trial(rng, A, b, y0, scales, policy=0):
    """A trial of y' = A y + b + w with noise standard deviation scales[t] at step t."""
    y = np.asarray(y0, dtype=float)
    out = [y.copy()]
    for s in scales:
        y = A @ y + b + rng.normal(scale=s, size=y.shape)
        out.append(y.copy())
    return cf.Trial(np.array(out), policy=policy)


def _lr_reference(Y0, Y1, tau):
    """2 × (Gaussian log-likelihood of separate ML fits − that of one), with scipy's density."""
    def ll(a, b):
        X = np.hstack([Y0[a:b], np.ones((b - a, 1))])
        theta = np.linalg.lstsq(X, Y1[a:b], rcond=None)[0]
        R = Y1[a:b] - X @ theta
        cov = R.T @ R / (b - a)
        return float(np.sum(stats.multivariate_normal(np.zeros(R.shape[1]), cov).logpdf(R)))
    N = Y0.shape[0]
    return 2.0 * (ll(0, tau) + ll(tau, N) - ll(0, N))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), n1=st.integers(8, 30), n2=st.integers(8, 30),
       ratio=st.sampled_from([1.0, 30.0]))
def test_the_cut_is_the_largest_likelihood_ratio_and_each_segment_is_bounded_by_its_own_residuals(seed, n1, n2,
                                                                                                     ratio):
    rng = np.random.default_rng(seed)
    A = np.array([[0.8, 0.1], [-0.2, 0.5]])
    b = np.array([0.1, -0.05])
    trial = _trial(rng, A, b, [1.0, 0.5], [0.05 * ratio] * n1 + [0.05] * n2)
    Y0, Y1 = trial.observations[:-1], trial.observations[1:]
    N = Y0.shape[0]
    bounds = segment_trial(trial, max_segments=2, split_alpha=1e-3)
    lam = {tau: _lr_reference(Y0, Y1, tau) for tau in range(5, N - 5 + 1)}
    best = max(lam, key=lam.get)
    threshold = stats.chi2.isf(1e-3, 3 * 2 + 3)
    if lam[best] > threshold:
        assert bounds == [0, best, N]
    else:
        assert bounds == [0, N]
    if ratio == 30.0 and min(n1, n2) >= 12:
        assert len(bounds) == 3 and abs(bounds[1] - n1) <= 3      # the change of noise scale is found
    bank = cf.fit_bank([trial], max_segments=2, merge=False)
    assert len(bank) == len(bounds) - 1 and all(src == (0,) for src in bank.sources)
    for m, a, c in zip(bank.models, bounds[:-1], bounds[1:]):
        # NumPy twin of the segment's bound: 1.5 × its own largest Mahalanobis residual
        X = np.hstack([Y0[a:c], np.ones((c - a, 1))])
        theta = np.linalg.lstsq(X, Y1[a:c], rcond=None)[0]
        R = Y1[a:c] - X @ theta
        cov = R.T @ R / (c - a)
        maha = np.sqrt(np.max(np.einsum("ij,jk,ik->i", R, np.linalg.inv(cov), R)))
        np.testing.assert_allclose(m.noise.cov_matrix, cov, rtol=1e-9, atol=1e-15)
        assert m.noise.radius == pytest.approx(1.5 * maha, rel=1e-9)
        assert np.all(np.isfinite(m.logpdf(Y0[a:c], Y1[a:c])))         # a segment explains itself


def test_segments_of_a_converging_trial_get_bounds_of_their_own_scale():
    rng = np.random.default_rng(5)
    A = np.array([[0.7, 0.0], [-0.3, 0.0]])      # (eps, d eps)-like: d eps' = eps' - eps
    b = np.zeros(2)
    trials = []
    for i in range(3):
        scales = [0.2] * 10 + [0.002] * 30
        trials.append(_trial(rng, A, b, [1.0 + 0.1 * i, 0.0], scales))
    one = cf.fit_bank(trials, merge=False)
    seg = cf.fit_bank(trials, merge=False, max_segments=2)
    assert len(one) == 3 and len(seg) == 6
    def extent(m):
        return m.noise.radius * np.sqrt(np.linalg.eigvalsh(m.noise.cov_matrix).max())
    big = [extent(m) for m in one.models]
    small = sorted(extent(m) for m in seg.models)[:3]
    assert max(small) < 0.1 * min(big)     # the converged segments are not bounded by the early steps


def test_max_segments_one_is_the_one_model_per_trial_fit():
    rng = np.random.default_rng(2)
    A = np.array([[0.9, 0.05], [0.0, 0.6]])
    trials = [_trial(rng, A, np.array([0.05, 0.0]), rng.uniform(-1, 1, 2), [0.03] * 25) for _ in range(5)]
    a, b = cf.fit_bank(trials), cf.fit_bank(trials, max_segments=1, fixed_point_tol=None)
    assert a.sources == b.sources and np.array_equal(a.priors, b.priors)
    for x, y in zip(a.models, b.models):
        assert np.array_equal(x.A, y.A) and np.array_equal(x.b, y.b)
        assert np.array_equal(x.noise.cov_matrix, y.noise.cov_matrix) and x.noise.radius == y.noise.radius


def test_fixed_point_and_its_agreement():
    assert fixed_point(np.eye(2), [1.0, 0.0]) is None
    np.testing.assert_allclose(fixed_point([[0.5, 0.0], [0.0, 0.5]], [0.5, 1.0]), [1.0, 2.0])
    assert fixed_points_agree(None, None, 0.1)
    assert not fixed_points_agree(None, np.zeros(2), 0.1) and not fixed_points_agree(np.zeros(2), None, 0.1)
    assert fixed_points_agree([0.0, 0.0], [0.06, 0.08], 0.1) and not fixed_points_agree([0.0, 0.0], [0.0, 0.11], 0.1)


def _pair(rng, targets, n=12, noise=0.05):
    """Trials of y' = 0.6 y + 0.4 c (fixed point c), one per target c, from different starts."""
    A = 0.6 * np.eye(2)
    out = []
    for c in targets:
        c = np.asarray(c, dtype=float)
        out.append(_trial(rng, A, 0.4 * c, c + rng.uniform(-1, 1, 2), [noise] * n))
    return out


def test_same_parameters_different_fixed_points_are_not_merged():
    rng = np.random.default_rng(11)
    trials = _pair(rng, [[0.0, 0.0], [0.3, 0.0]])
    assert len(cf.fit_bank(trials)) == 1          # the equivalence test alone cannot tell them apart
    fps = [fixed_point(m.A, m.b) for m in cf.fit_bank(trials, merge=False).models]
    gap = float(np.linalg.norm(fps[0] - fps[1]))
    assert gap > 0.1
    kept = cf.fit_bank(trials, fixed_point_tol=0.1)
    assert len(kept) == 2 and sorted(kept.sources) == [(0,), (1,)]
    assert len(cf.fit_bank(trials, fixed_point_tol=gap * 1.01)) == 1   # within the tolerance they merge


def test_same_fixed_point_still_merges_under_the_rule():
    rng = np.random.default_rng(4)
    trials = _pair(rng, [[0.2, -0.1], [0.2, -0.1], [0.2, -0.1]], n=30, noise=0.01)
    assert len(cf.fit_bank(trials, fixed_point_tol=0.05)) == 1


def test_fit_bank_rejects_bad_segment_options():
    rng = np.random.default_rng(0)
    trials = _pair(rng, [[0.0, 0.0]])
    for kw in ({"max_segments": 0}, {"split_alpha": 1.5}, {"fixed_point_tol": -1.0}, {"max_segments": 1.5}):
        with pytest.raises(cf.CtxfilterError):
            cf.fit_bank(trials, **kw)
