"""Robust (trimmed) noise bounds: ``fit_model`` / ``fit_bank(bound="quantile", bound_quantile=q)``."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.fitting import trimmed_fit

ROT = 0.85 * np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])


def _trial(seed, T=60, A=ROT, b=(0.1, -0.05), std=0.01, jump=None, at=5):
    """``y' = A y + b + w``; ``jump`` (a number) added to the step into observation ``at``."""
    rng = np.random.default_rng(seed)
    y = [rng.uniform(-1.0, 1.0, 2)]
    for t in range(T):
        nxt = A @ y[-1] + np.asarray(b) + rng.normal(0.0, std, 2)
        if jump is not None and t + 1 == at:
            nxt = nxt + jump
        y.append(nxt)
    return cf.Trial(np.array(y), policy=0)


def _reference(Y0, Y1, q, min_std, steps=10, method="linear"):
    """Plain NumPy twin of the trimmed fit: C-steps with explicit inverses (``method``: how the radius is read)."""
    N, d = Y0.shape
    X = np.hstack([Y0, np.ones((N, 1))])
    theta = np.linalg.lstsq(X, Y1, rcond=None)[0]
    inl = np.ones(N, dtype=bool)

    def cov_of(R):
        return R.T @ R / R.shape[0] + min_std ** 2 * np.eye(d)

    def radii(R, C):
        return np.sqrt(np.einsum("ti,ij,tj->t", R, np.linalg.inv(C), R))

    R = Y1 - X @ theta
    C = cov_of(R)
    for step in range(steps):
        rho = radii(R, C)
        new = rho <= np.quantile(rho, q)
        if step > 0 and np.array_equal(new, inl):
            break
        inl = new
        if inl.sum() >= 2 * d + 1 and np.linalg.matrix_rank(X[inl]) == d + 1:
            theta = np.linalg.lstsq(X[inl], Y1[inl], rcond=None)[0]
        R = Y1 - X @ theta
        C = cov_of(R[inl])
    rho = radii(R, C)
    if method == "lower":           # the order statistic rho_(floor(q (N - 1))), by a plain sort
        radius = float(np.sort(rho)[int(np.floor(q * (N - 1) + 1e-12))])
    else:
        radius = float(np.quantile(rho, q))
    return theta[:d].T, theta[d], C, rho <= np.quantile(rho, q), radius


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), q=st.sampled_from([0.5, 0.7, 0.8, 0.9, 0.95, 1.0]),
       T=st.integers(12, 80), jump=st.floats(0.0, 50.0))
def test_trimmed_fit_matches_a_numpy_twin(seed, q, T, jump):
    tr = _trial(seed, T=T, jump=np.array([jump, -jump]), at=1 + seed % (T - 1))
    y = tr.observations
    A, b, C, inl, rad = trimmed_fit(y[:-1], y[1:], q, min_std=1e-4)
    rA, rb, rC, rinl, rrad = _reference(y[:-1], y[1:], q, 1e-4)
    np.testing.assert_allclose(A, rA, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(b, rb, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(C, rC, rtol=1e-7, atol=1e-14)
    assert np.array_equal(inl, rinl)
    assert rad == pytest.approx(rrad, rel=1e-7)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), q=st.sampled_from([0.6, 0.8, 0.9]), T=st.integers(15, 80),
       noise=st.sampled_from(["ellipsoid", "box"]))
def test_the_quantile_bound_against_numpy(seed, q, T, noise):
    """The model's bound is radius_margin x the q-quantile of its residuals' radii (per coordinate for boxes)."""
    tr = _trial(seed, T=T, jump=np.array([3.0, 2.0]), at=2)
    y = tr.observations
    m = cf.fit_model(tr, bound="quantile", bound_quantile=q, min_std=1e-4, noise=noise, radius_margin=1.5)
    A, b, C, inl, rad = _reference(y[:-1], y[1:], q, 1e-4)
    np.testing.assert_allclose(m.A, A, rtol=1e-7, atol=1e-9)
    R = y[1:] - (y[:-1] @ A.T + b)
    if noise == "ellipsoid":
        np.testing.assert_allclose(m.noise.cov_matrix, C, rtol=1e-7, atol=1e-14)
        assert m.noise.radius == pytest.approx(1.5 * max(rad, 1e-3), rel=1e-6)
        own = inl
    else:
        top = np.quantile(np.abs(R), q, axis=0)
        np.testing.assert_allclose(m.noise.half_width, 1.5 * np.maximum(top, 1e-3 * np.sqrt(np.diag(C))),
                                   rtol=1e-6)
        own = np.all(np.abs(R) <= top, axis=1)
    # it explains every transition within the quantile (ellipsoid: at least ceil(q N) - 1 of them)
    lp = m.logpdf(y[:-1], y[1:])
    assert np.all(np.isfinite(lp[own]))
    if noise == "ellipsoid":
        assert np.isfinite(lp).sum() >= int(np.ceil(q * (y.shape[0] - 1))) - 1


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), T=st.integers(12, 60), domain=st.sampled_from(["hull", "box"]),
       noise=st.sampled_from(["ellipsoid", "box"]))
def test_quantile_one_is_the_present_fit(seed, T, domain, noise):
    tr = _trial(seed, T=T, jump=np.array([1.0, 0.5]), at=3)
    a = cf.fit_model(tr, domain=domain, noise=noise, min_std=1e-4)
    b = cf.fit_model(tr, domain=domain, noise=noise, min_std=1e-4, bound="quantile", bound_quantile=1.0)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.b, b.b)
    assert a.noise == b.noise
    assert a.domain == b.domain


def test_default_is_bound_max_bit_for_bit():
    trials = [_trial(s, jump=np.array([2.0, 2.0]) if s % 2 else None) for s in range(6)]
    a = cf.fit_bank(trials, min_std=1e-4)
    b = cf.fit_bank(trials, min_std=1e-4, bound="max")
    assert len(a) == len(b) and a.sources == b.sources
    for ma, mb in zip(a.models, b.models):
        assert np.array_equal(ma.A, mb.A) and ma.noise == mb.noise and ma.domain == mb.domain


def test_one_huge_step_does_not_set_the_bound():
    """A trial with one step 1,000 noise sds off: the max bound reaches it, the quantile bound stays tight."""
    tr = _trial(3, T=80, std=0.01, jump=np.array([10.0, -10.0]), at=40)
    wide = cf.fit_model(tr)
    tight = cf.fit_model(tr, bound="quantile", bound_quantile=0.9)

    def extent(m):
        return m.noise.radius * np.sqrt(np.linalg.eigvalsh(m.noise.cov_matrix).max())

    assert extent(wide) > 5.0                 # the jump's residual is inside the max bound
    assert extent(tight) < 0.1                # ~ 1.5 x the 90 % radius of the 0.01-sd noise
    np.testing.assert_allclose(tight.A, ROT, atol=0.02)
    y = tr.observations
    lp = tight.logpdf(y[:-1], y[1:])
    outside = np.flatnonzero(~np.isfinite(lp))
    assert 39 in outside                      # the jump (the step into observation 40)
    assert outside.size <= int(np.ceil(0.1 * 80)) + 1


def test_the_merge_test_runs_on_the_inliers():
    """Two trials of one mode, one with a huge step: the variance test of the present fit keeps them apart;
    the trimmed test merges them.  Two trials of different modes stay apart either way."""
    same = [_trial(11, T=60), _trial(12, T=60, jump=np.array([5.0, 5.0]), at=30)]
    assert len(cf.fit_bank(same)) == 2
    merged = cf.fit_bank(same, bound="quantile", bound_quantile=0.9)
    assert len(merged) == 1 and tuple(merged.sources) == ((0, 1),)
    other = [_trial(11, T=60), _trial(13, T=60, A=0.3 * np.eye(2), b=(0.6, 0.2), jump=np.array([5.0, 5.0]),
                                      at=30)]
    assert len(cf.fit_bank(other, bound="quantile", bound_quantile=0.9)) == 2


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(bound="median"), cf.ValidationError, "'bound' parameter of fit_model must be 'max' or 'quantile'"),
    (dict(bound="quantile"), cf.ValidationError, "must be given with bound='quantile'"),
    (dict(bound="quantile", bound_quantile=0.0), cf.ValidationError, r"must be in \(0, 1\]; got 0.0"),
    (dict(bound="quantile", bound_quantile=1.5), cf.ValidationError, r"must be in \(0, 1\]; got 1.5"),
    (dict(bound="quantile", bound_quantile=float("nan")), cf.ValidationError, r"must be in \(0, 1\]"),
    (dict(bound="quantile", bound_quantile="0.5"), cf.ParameterTypeError, "must be a number"),
    (dict(bound="quantile", bound_quantile=True), cf.ParameterTypeError, "must be a number"),
    (dict(bound_quantile=0.9), cf.ValidationError, "applies to bound='quantile'"),
    (dict(bound="quantile", bound_quantile=0.9, noise_scale="step"), cf.ValidationError,
     "not combined with noise_scale='step'"),
])
def test_bad_bound_options_are_clear(kwargs, err, match):
    tr = _trial(0)
    with pytest.raises(err, match=match):
        cf.fit_model(tr, **kwargs)
    with pytest.raises(err, match=match.replace("fit_model", "fit_bank")):
        cf.fit_bank([tr], **kwargs)


def test_quantile_bound_refuses_symbols_and_obs_noise():
    sym = cf.Trial(np.array([0, 1, 0, 1, 1, 0, 1, 0]), policy=0)
    with pytest.raises(cf.ValidationError, match="continuous trials only"):
        cf.fit_model(sym, bound="quantile", bound_quantile=0.9)
    with pytest.raises(cf.ValidationError, match="not combined with obs_noise"):
        cf.fit_bank([_trial(0)], bound="quantile", bound_quantile=0.9,
                    obs_noise=cf.UniformNoise([0.001, 0.001]))


def test_trimmed_fit_checks_its_input():
    y = _trial(0).observations
    with pytest.raises(cf.ValidationError, match=r"'q' parameter of trimmed_fit must be in \(0, 1\]"):
        trimmed_fit(y[:-1], y[1:], 0.0)
    with pytest.raises(cf.ValidationError, match="Y1"):
        trimmed_fit(y[:-1], y[2:], 0.9)
    with pytest.raises(cf.ValidationError, match="rank"):
        trimmed_fit(np.ones((10, 2)), np.ones((10, 2)), 0.9)


def _review13_case(seed):
    """Random trimmed-fit inputs as review 13 drew them (seeds 0, 1039 and 1544 are its reproducers)."""
    rng = np.random.default_rng(seed)
    d = int(rng.integers(1, 4))
    N = int(rng.choice([d + 1, d + 2, 2 * d + 1, 2 * d + 2, 10, 30, 200]))
    q = float(rng.choice([0.01, 0.1, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0, float(rng.uniform(0.01, 1))]))
    min_std = float(rng.choice([0.0, 0.0, 1e-3, 0.1]))
    A = rng.uniform(-0.9, 0.9, size=(d, d))
    b = rng.uniform(-1, 1, size=d)
    Y0 = rng.normal(size=(N, d))
    if rng.uniform() < 0.2:
        Y0 = np.round(Y0, 1)
    W = rng.normal(scale=0.05, size=(N, d))
    kind = rng.integers(4)
    if kind == 1:
        W[rng.uniform(size=N) < 0.1] *= 100
    elif kind == 2 and d > 1:
        W[:, 1] = W[:, 0]
    elif kind == 3:
        W = np.round(W, 2)
    return Y0, Y0 @ A.T + b + W, q, min_std


def test_singular_inlier_covariances_get_a_named_error_not_linalgerror():
    """Review 13 #3: eigvalsh reported a tiny positive eigenvalue, Cholesky then failed: a raw LinAlgError from
    trimmed_fit (collinear residuals) and from fit_model / fit_bank (a small bound_quantile, min_std = 0)."""
    for seed in [0, 1544, *range(2000, 2400)]:
        Y0, Y1, q, ms = _review13_case(seed)
        try:
            trimmed_fit(Y0, Y1, q, min_std=ms)
        except cf.CtxfilterError:
            pass
        z = np.vstack([Y0[:1], Y1])
        try:
            cf.fit_model(cf.Trial(z, policy=0), bound="quantile", bound_quantile=q, min_std=ms)
        except cf.CtxfilterError:
            pass


def test_trimmed_fit_input_errors_name_its_own_parameters():
    """Review 13 #4."""
    rng = np.random.default_rng(3)
    y0 = rng.normal(size=(30, 2))
    y1 = 0.5 * y0 + rng.normal(0.0, 0.1, (30, 2))
    with pytest.raises(cf.ValidationError, match="'q' parameter of trimmed_fit"):
        trimmed_fit(y0, y1, 1.5)
    with pytest.raises(cf.ParameterTypeError, match="'q' parameter of trimmed_fit"):
        trimmed_fit(y0, y1, "0.5")
    with pytest.raises(cf.ValidationError, match="'min_std' parameter of trimmed_fit must be at most 1e150"):
        trimmed_fit(y0, y1, 0.5, min_std=1e160)
    for n in (0, 3, 4):           # fewer than 2 d + 1 = 5 transitions (an interpolating fit below)
        with pytest.raises(cf.ValidationError, match="at least 5 transitions"):
            trimmed_fit(y0[:n], y1[:n], 0.5)
    trimmed_fit(y0[:5], y1[:5], 1.0)
    with pytest.raises(cf.ValidationError, match="overflows float64"):
        trimmed_fit(1e200 * y0, 1e200 * y1, 0.5, min_std=1.0)


def test_unconverged_concentration_steps_return_the_set_they_fitted():
    """Review 13 #5: out of steps, trimmed_fit returned (A, b, cov) of one inlier set and the next set as
    'inliers'; fit_model then built its covariance from that next set (not trimmed_fit's model)."""
    from ctxfilter import fitting as F

    Y0, Y1, q, ms = _review13_case(1039)
    z = np.vstack([Y0[:1], Y1])                     # a trial whose transitions converge only at step 24
    Y0, Y1 = z[:-1], z[1:]
    A, b, cov, inl, radius = trimmed_fit(Y0, Y1, q, min_std=ms)
    X = np.hstack([Y0, np.ones((len(Y0), 1))])
    theta = np.linalg.lstsq(X[inl], Y1[inl], rcond=None)[0]
    np.testing.assert_allclose(np.vstack([A.T, b]), theta, rtol=0, atol=1e-12)
    R = Y1[inl] - X[inl] @ theta
    np.testing.assert_allclose(cov, R.T @ R / inl.sum() + ms ** 2 * np.eye(len(b)), rtol=1e-12)
    m = cf.fit_model(cf.Trial(z, policy=0), bound="quantile", bound_quantile=q, min_std=ms)
    np.testing.assert_array_equal(m.noise.cov_matrix, cov)
    assert F.TRIM_STEPS == 10


# ----------------------------------------------------------------------------- quantile_method="lower" (§13)

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), q=st.sampled_from([0.5, 0.7, 0.8, 0.9, 0.95, 1.0]),
       T=st.integers(6, 60), jump=st.floats(0.0, 50.0))
def test_lower_quantile_matches_a_numpy_twin_and_keeps_the_fit(seed, q, T, jump):
    """trimmed_fit(method="lower"): the NumPy twin's order statistic; A, b, Σ and the inliers of the linear rule."""
    tr = _trial(seed, T=T, jump=np.array([jump, -jump]), at=1 + seed % (T - 1))
    y = tr.observations
    A, b, C, inl, rad = trimmed_fit(y[:-1], y[1:], q, min_std=1e-4, method="lower")
    rA, rb, rC, rinl, rrad = _reference(y[:-1], y[1:], q, 1e-4, method="lower")
    np.testing.assert_allclose(A, rA, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(C, rC, rtol=1e-7, atol=1e-14)
    assert np.array_equal(inl, rinl)
    assert rad == pytest.approx(rrad, rel=1e-7)
    lA, lb, lC, linl, lrad = trimmed_fit(y[:-1], y[1:], q, min_std=1e-4)
    assert np.array_equal(A, lA) and np.array_equal(b, lb) and np.array_equal(C, lC) and np.array_equal(inl, linl)
    assert rad <= lrad


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), q=st.sampled_from([0.5, 0.75, 0.9]), T=st.integers(6, 40),
       noise=st.sampled_from(["ellipsoid", "box"]))
def test_lower_quantile_bound_of_fit_model_against_numpy(seed, q, T, noise):
    tr = _trial(seed, T=T, jump=np.array([3.0, 2.0]), at=2)
    y = tr.observations
    m = cf.fit_model(tr, bound="quantile", bound_quantile=q, quantile_method="lower", min_std=1e-4, noise=noise)
    A, b, C, inl, rad = _reference(y[:-1], y[1:], q, 1e-4, method="lower")
    np.testing.assert_allclose(m.A, A, rtol=1e-7, atol=1e-9)
    if noise == "ellipsoid":
        assert m.noise.radius == pytest.approx(1.5 * max(rad, 1e-3), rel=1e-6)
    else:
        R = y[1:] - (y[:-1] @ A.T + b)
        top = np.sort(np.abs(R), axis=0)[int(np.floor(q * (T - 1) + 1e-12))]
        np.testing.assert_allclose(m.noise.half_width, 1.5 * np.maximum(top, 1e-3 * np.sqrt(np.diag(C))),
                                   rtol=1e-6)
        own = np.all(np.abs(R) <= top, axis=1)
        assert np.all(np.isfinite(m.logpdf(y[:-1], y[1:])[own]))       # within the per-coordinate order statistics
    if noise == "ellipsoid":          # its own j + 1 smallest radii (one fewer at rounding)
        assert np.isfinite(m.logpdf(y[:-1], y[1:])).sum() >= int(np.floor(q * (T - 1)))


def test_lower_quantile_keeps_the_largest_step_out_of_a_short_trials_bound():
    """§10.1's case: 8 transitions, q = 0.9 — the linear rule interpolates towards the largest radius,
    the lower rule is the second largest."""
    tr = _trial(5, T=8, std=0.01, jump=np.array([2.0, -2.0]), at=4)
    y = tr.observations
    *_, rad_lin = trimmed_fit(y[:-1], y[1:], 0.9, min_std=1e-4)
    A, b, C, inl, rad_low = trimmed_fit(y[:-1], y[1:], 0.9, min_std=1e-4, method="lower")
    R = y[1:] - (y[:-1] @ A.T + b)
    rho = np.sort(np.sqrt(np.einsum("ti,ij,tj->t", R, np.linalg.inv(C), R)))
    assert rho[-1] > 2 * rho[-2]                              # one step far off the others
    assert rad_low == pytest.approx(rho[-2], rel=1e-9)        # floor(0.9 * 7) = 6: the second largest
    assert rad_lin == pytest.approx(rho[-2] + 0.3 * (rho[-1] - rho[-2]), rel=1e-9) and rad_lin > rad_low
    m = cf.fit_model(tr, bound="quantile", bound_quantile=0.9, quantile_method="lower", min_std=1e-4)
    assert not np.isfinite(m.logpdf(y[3:4], y[4:5])).all()   # the big step is outside its own model's bound


def test_lower_quantile_bank_merges_as_the_linear_one():
    trials = [_trial(s, T=30, jump=np.array([2.0, 2.0]) if s % 2 else None, at=3 + s) for s in range(6)]
    a = cf.fit_bank(trials, min_std=1e-4, bound="quantile", bound_quantile=0.75)
    b = cf.fit_bank(trials, min_std=1e-4, bound="quantile", bound_quantile=0.75, quantile_method="lower")
    assert a.sources == b.sources
    for ma, mb in zip(a.models, b.models):
        assert np.array_equal(ma.A, mb.A) and mb.noise.radius <= ma.noise.radius


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(bound="quantile", bound_quantile=0.9, quantile_method="nearest"), cf.ValidationError,
     r"'quantile_method' parameter of fit_model must be one of \('linear', 'lower'\); got 'nearest'"),
    (dict(bound="quantile", bound_quantile=0.9, quantile_method=1), cf.ValidationError,
     "'quantile_method' parameter of fit_model must be one of"),
    (dict(quantile_method="lower"), cf.ValidationError,
     "'quantile_method' parameter of fit_model applies to bound='quantile'"),
])
def test_bad_quantile_method_is_clear(kwargs, err, match):
    tr = _trial(0)
    with pytest.raises(err, match=match):
        cf.fit_model(tr, **kwargs)
    with pytest.raises(err, match=match.replace("fit_model", "fit_bank")):
        cf.fit_bank([tr], **kwargs)
    y = tr.observations
    with pytest.raises(cf.ValidationError, match="'method' parameter of trimmed_fit must be one of"):
        trimmed_fit(y[:-1], y[1:], 0.9, method="higher")
