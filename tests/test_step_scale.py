"""Step-scaled (heteroscedastic) bounded noise: LinearPhaseModel(step_scale=κ), fit_*(noise_scale="step").

The density and the bound against scipy and the NumPy twin (tests/reference.py), every filter
path on random scaled banks of every dimension against the twin, κ = 0 bit for bit as before,
the file format, the fit's recovery of a known κ, and the errors.
"""

import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import in_domain, linear_scale, transition_logpdf, windowed_context
from scipy import integrate, stats
from strategies import banks, random_domain, random_noise, trajectory
from test_filter_dims import _check as check_dims
from test_filter_reference import _compare
from test_skip import _check_against_reference

import ctxfilter as cf
from ctxfilter import _kernels as K
from ctxfilter.effective import effective_model
from ctxfilter.fitting import fit_step_scale


def _model(d=2, kap=1.5, noise=None, seed=0, A=None, b=None):
    rng = np.random.default_rng(seed)
    A = 0.7 * np.eye(d) if A is None else A
    b = np.full(d, 0.3) if b is None else b
    noise = noise or cf.TruncatedGaussian(np.eye(d) * 0.04, 2.5)
    return cf.LinearPhaseModel(A, b, noise, cf.Box(np.full(d, -50.0), np.full(d, 50.0)),
                               step_scale=kap, label=f"m{rng.integers(100)}")


# ----------------------------------------------------------------------------- density and bound

@settings(max_examples=15, deadline=None)
@given(kap=st.floats(0.05, 5.0), y=st.floats(-5.0, 5.0), kind=st.sampled_from(["ellipsoid", "box", "uniform"]))
def test_density_normalises_in_one_dimension_and_matches_scipy(kap, y, kind):
    noise = {"ellipsoid": cf.TruncatedGaussian([[0.09]], 2.0),
             "box": cf.BoxTruncatedGaussian([0.3], [0.5]),
             "uniform": cf.UniformNoise([0.4])}[kind]
    m = cf.LinearPhaseModel([[0.6]], [0.2], noise, cf.Box([-100.0], [100.0]), step_scale=kap)
    mean = 0.6 * y + 0.2
    s = 1.0 + kap * abs(mean - y)
    assert m.noise_scale([y]) == pytest.approx(s, rel=1e-14)
    half = {"ellipsoid": 2.0 * 0.3, "box": 0.5, "uniform": 0.4}[kind] * s
    # the density is scipy's truncated law of u = w / s, divided by s
    for w in np.linspace(-0.99 * half, 0.99 * half, 7):
        u = w / s
        want = {"ellipsoid": stats.truncnorm.logpdf(u / 0.3, -2.0, 2.0) - np.log(0.3),
                "box": stats.truncnorm.logpdf(u / 0.3, -0.5 / 0.3, 0.5 / 0.3) - np.log(0.3),
                "uniform": stats.uniform.logpdf(u, -0.4, 0.8)}[kind] - np.log(s)
        assert m.logpdf([y], [mean + w]) == pytest.approx(want, rel=1e-10, abs=1e-10)
    # it integrates to 1 over y' and is -inf just outside the scaled bound
    total, _ = integrate.quad(lambda z: np.exp(m.logpdf([y], [z])), mean - half, mean + half, limit=200)
    assert total == pytest.approx(1.0, rel=1e-6)
    assert m.logpdf([y], [mean + 1.001 * half]) == -np.inf
    assert np.isfinite(m.logpdf([y], [mean + 0.999 * half]))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), kap=st.floats(0.1, 3.0))
def test_density_normalises_in_two_dimensions(seed, kap):
    rng = np.random.default_rng(seed)
    std = rng.uniform(0.1, 0.4, 2)
    noise = cf.BoxTruncatedGaussian(std, std * rng.uniform(0.8, 2.0, 2))
    m = _model(2, kap, noise, A=rng.uniform(-0.5, 0.9, (2, 2)))
    y = rng.uniform(-3, 3, 2)
    mean, s = m.mean_next(y), m.noise_scale(y)
    h = noise.half_width * s
    total, _ = integrate.dblquad(lambda z1, z0: np.exp(m.logpdf(y, [z0, z1])), mean[0] - h[0], mean[0] + h[0],
                                 mean[1] - h[1], mean[1] + h[1], epsabs=1e-10, epsrel=1e-8)
    assert total == pytest.approx(1.0, rel=1e-5)


@settings(max_examples=30, deadline=None)
@given(d=st.sampled_from([1, 2, 3, 4]), seed=st.integers(0, 2 ** 32 - 1), kap=st.floats(0.0, 4.0))
def test_membership_and_density_equal_the_numpy_twin(d, seed, kap):
    """Points inside and outside the scaled bound, and one ulp either side of them: membership as the twin's."""
    rng = np.random.default_rng(seed)
    m = cf.LinearPhaseModel(rng.uniform(-0.9, 0.9, (d, d)) / np.sqrt(d), rng.uniform(-0.3, 0.3, d),
                            random_noise(rng, d), cf.Box(np.full(d, -1e3), np.full(d, 1e3)), step_scale=kap)
    for _ in range(20):
        y0 = rng.uniform(-3, 3, d)
        u = m.noise.sample(rng=rng) * rng.uniform(0.5, 2.0)      # inside the bound, or out of it
        y1 = m.mean_next(y0) + linear_scale(m, y0) * u
        for z in (y1, np.nextafter(y1, np.inf), np.nextafter(y1, -np.inf)):
            got, want = m.logpdf(y0, z), transition_logpdf(m, y0, z)
            assert np.isfinite(got) == np.isfinite(want)
            if np.isfinite(want):
                assert got == pytest.approx(want, rel=1e-11, abs=1e-11)


# ----------------------------------------------------------------------------- kernels against the twin

@settings(max_examples=40, deadline=None)
@given(data=st.data(), d=st.sampled_from([1, 2, 3, 4]), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 30))
def test_transition_loglik_of_scaled_banks_equals_the_twin(data, d, seed, T):
    bank = data.draw(banks(kind="linear", dim=d, scaled=True))
    rng = np.random.default_rng(seed)
    zs = trajectory(bank, rng, T, p_missing=0.0, policy=0)
    got = bank.transition_loglik(zs)
    for t in range(T - 1):
        for k, mdl in enumerate(bank.models):
            want = transition_logpdf(mdl, zs[t], zs[t + 1]) if in_domain(mdl, zs[t]) else -np.inf
            assert np.isfinite(got[t, k]) == np.isfinite(want)
            if np.isfinite(want):
                assert got[t, k] == pytest.approx(want, rel=1e-11, abs=1e-11)
            assert mdl.logpdf(zs[t], zs[t + 1]) == got[t, k]


@settings(max_examples=40, deadline=None)
@given(data=st.data(), d=st.sampled_from([1, 2, 3, 4]), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40),
       on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_run_and_update_on_scaled_banks_match_the_twin(data, d, seed, T, on_empty):
    """run() (the fused phase-plane loop for d = 2), update() and the lazy path against the twin."""
    bank = data.draw(banks(kind="linear", dim=d, scaled=True))
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=policy)
    _compare(bank, zs, policy, on_empty)
    check_dims(bank, zs, policy, on_empty)


@settings(max_examples=25, deadline=None)
@given(data=st.data(), d=st.sampled_from([1, 2, 3]), seed=st.integers(0, 2 ** 32 - 1), n_traj=st.integers(1, 5),
       on_empty=st.sampled_from(["reset", "keep"]))
def test_filter_batch_on_scaled_banks_matches_run(data, d, seed, n_traj, on_empty):
    bank = data.draw(banks(kind="linear", dim=d, scaled=True))
    rng = np.random.default_rng(seed)
    pols = [int(rng.choice(bank.policies)) for _ in range(n_traj)]
    trajs = [trajectory(bank, rng, int(rng.integers(1, 30)), policy=p) for p in pols]
    batch = cf.filter_batch(bank, trajs, pols, on_empty=on_empty)
    flt = cf.ContextFilter(bank, on_empty=on_empty)
    for z, p, got in zip(trajs, pols, batch):
        want = flt.run(z, p)
        assert got.context_sets == want.context_sets
        np.testing.assert_array_equal(got.mu, want.mu)
        np.testing.assert_array_equal(got.restarts, want.restarts)


@settings(max_examples=25, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 25), window=st.integers(1, 5))
def test_windowed_context_on_scaled_banks_matches_brute_force(data, seed, T, window):
    bank = data.draw(banks(kind="linear", scaled=True))
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=0.3, policy=policy)
    got = cf.filter_batch(bank, [zs], policy, window=window)[0]
    sets, logs, _ = windowed_context(bank, zs, policy, window)
    assert got.contexts() == sets
    np.testing.assert_allclose(got.mu, np.exp(logs), rtol=1e-9, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 25),
       opts=st.sampled_from([("skip", 0, 0.0), ("skip", 0, 0.5), ("reset", 0, 0.5)]))
def test_skip_and_carry_without_multi_step_models_run_on_scaled_banks(data, seed, T, opts):
    """on_empty='skip' with max_skips=0 (its only form for step-scaled noise) and restarts that carry
    evidence, against the reference."""
    bank = data.draw(banks(kind="linear", scaled=True))
    rng = np.random.default_rng(seed)
    zs = trajectory(bank, rng, T, policy=0)
    _check_against_reference(bank, zs, 0, *opts)


def test_predict_scales_each_models_covariance_by_the_square_of_its_scale():
    m = _model(2, 2.0)
    bank = cf.ModelBank([m])
    f = cf.ContextFilter(bank)
    y = np.array([4.0, -1.0])
    f.reset(0, y)
    f.update(m.mean_next(y))
    z = m.mean_next(y)
    s = m.noise_scale(z)
    pred = f.predict()
    np.testing.assert_allclose(pred.mean, m.mean_next(z))
    np.testing.assert_allclose(pred.cov, m.noise.cov * s ** 2, rtol=1e-12)
    assert s > 1.5
    # review 12 #2: a scale whose square overflows is refused by name, not a raw OverflowError or a NaN
    big = cf.LinearPhaseModel(0.5 * np.eye(2), np.zeros(2), cf.BoxTruncatedGaussian([0.1, 0.1], [0.2, 0.2]),
                              cf.Box([-1e200, -1e200], [1e200, 1e200]), step_scale=1e150)
    f = cf.ContextFilter(cf.ModelBank([big]))
    y = np.array([1e6, 0.0])
    f.reset(0, y)
    f.update(big.mean_next(y))
    with pytest.raises(cf.ValidationError, match="predicted covariance is not representable"):
        f.predict()


# ----------------------------------------------------------------------------- κ = 0: today's arithmetic

@settings(max_examples=20, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 40))
def test_zero_slope_is_todays_model_bit_for_bit(data, seed, T):
    bank = data.draw(banks(kind="linear"))
    assert all(m.step_scale == 0.0 for m in bank.models)
    assert bank.packed.flags[K.F_NOISE_SCALE] == 0
    start, size = K.layout(bank.dim, bank.packed.m)["kap"]
    assert np.all(bank.packed.P[start:start + size] == 0.0)
    rng = np.random.default_rng(seed)
    zs = trajectory(bank, rng, T, p_missing=0.0, policy=0)
    # a scaled model added to the bank switches the scaled arithmetic on: the unscaled models' numbers stay the same bits
    extra = cf.LinearPhaseModel(np.eye(bank.dim) * 0.5, np.zeros(bank.dim), cf.UniformNoise(np.ones(bank.dim)),
                                cf.Box(np.full(bank.dim, -1.0), np.full(bank.dim, 1.0)), policy=0, step_scale=1.0)
    mixed = cf.ModelBank(list(bank.models) + [extra])
    assert mixed.packed.flags[K.F_NOISE_SCALE] == 1
    n = len(bank)
    np.testing.assert_array_equal(mixed.transition_loglik(zs)[:, :n], bank.transition_loglik(zs))


def test_fit_with_constant_noise_scale_is_the_default_fit():
    trials = [_simulated_trial(s, 0.0) for s in range(4)]
    a = cf.fit_bank(trials)
    b = cf.fit_bank(trials, noise_scale="constant")
    assert a.models == b.models
    assert all(m.step_scale == 0.0 for m in a.models)


# ----------------------------------------------------------------------------- files

def test_scaled_bank_round_trips_as_version_4_and_unscaled_files_stay_version_1(tmp_path):
    bank = cf.ModelBank([_model(2, 1.25), _model(2, 0.0, seed=1)])
    path = tmp_path / "scaled.npz"
    bank.save(path)
    back = cf.ModelBank.load(path)
    assert back.models == bank.models
    assert [m.step_scale for m in back.models] == [1.25, 0.0]
    with zipfile.ZipFile(path) as z:
        meta = json.loads(np.load(z.open("__meta__.npy")).tobytes())
    assert meta["version"] == 4
    plain = tmp_path / "plain.npz"
    cf.ModelBank([_model(2, 0.0)]).save(plain)
    with zipfile.ZipFile(plain) as z:
        meta = json.loads(np.load(z.open("__meta__.npy")).tobytes())
    assert meta["version"] == 1 and not any("step_scale" in a for a in meta["arrays"])
    assert cf.ModelBank.load(plain).models[0].step_scale == 0.0


# ----------------------------------------------------------------------------- fitting

def _simulated_trial(seed, kap, T=80, policy=0, rate=0.85):
    """y' = A y + b + (1 + κ ‖(A − I) y + b‖) u, u ~ N(0, 0.01² I)."""
    rng = np.random.default_rng(seed)
    A = np.array([[rate, 0.1], [-0.1, rate]])
    b = np.array([0.2, -0.1])
    y = rng.uniform(-6, 6, 2)
    out = [y]
    for _ in range(T):
        g = (A - np.eye(2)) @ y + b
        y = A @ y + b + (1.0 + kap * np.linalg.norm(g)) * rng.normal(0.0, 0.01, 2)
        out.append(y)
    return cf.Trial(np.array(out), policy=policy)


@pytest.mark.parametrize("kap", [0.5, 3.0, 10.0])
def test_fit_recovers_a_known_slope(kap):
    bank = cf.fit_bank([_simulated_trial(s, kap) for s in range(12)], noise_scale="step")
    assert len(bank) == 1                      # one mode: the scaled equivalence test merges its trials
    m = bank.models[0]
    assert m.step_scale == pytest.approx(kap, rel=0.25)
    assert np.sqrt(np.diag(m.noise.cov_matrix)) == pytest.approx([0.01, 0.01], rel=0.2)
    # every trial explains itself
    for s in range(12):
        y = _simulated_trial(s, kap).observations
        assert np.all(np.isfinite(m.logpdf(y[:-1], y[1:])))


def test_fit_finds_no_slope_in_additive_noise_and_the_step_scaled_bound_is_tighter_near_the_attractor():
    m = cf.fit_model(_simulated_trial(0, 0.0, T=400), noise_scale="step")
    assert m.step_scale < 0.05
    trial = _simulated_trial(1, 5.0, T=60)
    ms = cf.fit_model(trial, noise_scale="step")
    mc = cf.fit_model(trial)
    fp = cf.fitting.fixed_point(ms.A, ms.b)
    # at the fixed point the scaled bound (radius × std at s = 1) is far narrower than the constant one
    narrow = ms.noise.radius * np.sqrt(np.max(np.linalg.eigvalsh(ms.noise.cov_matrix))) * ms.noise_scale(fp)
    wide = mc.noise.radius * np.sqrt(np.max(np.linalg.eigvalsh(mc.noise.cov_matrix)))
    assert narrow < 0.5 * wide


def test_fit_step_scale_on_known_residuals():
    rng = np.random.default_rng(3)
    ell = rng.uniform(0.0, 5.0, 4000)
    r = (1.0 + 4.0 * ell)[:, None] * rng.normal(0.0, 0.02, (4000, 3))
    assert fit_step_scale(r, ell) == pytest.approx(4.0, rel=0.1)
    assert fit_step_scale(r, np.zeros(4000)) == 0.0


def test_scaled_merge_test_keeps_different_slopes_apart():
    # slow convergence: many large steps, where the two noise models differ
    low = [_simulated_trial(s, 0.0, T=150, rate=0.96) for s in range(4)]
    high = [_simulated_trial(10 + s, 20.0, T=150, rate=0.96) for s in range(4)]
    bank = cf.fit_bank(low + high, noise_scale="step")
    assert len(bank) >= 2
    slopes = sorted(m.step_scale for m in bank.models)
    assert slopes[0] < 1.0 < 5.0 < slopes[-1]


# ----------------------------------------------------------------------------- errors

def test_bad_slopes_and_options_are_refused_by_name():
    d = 2
    nz, dom = cf.UniformNoise(np.ones(d)), cf.Box(-np.ones(d), np.ones(d))
    for bad in (-0.1, np.inf, np.nan, 1e151, 1e308):        # review 12 #2: above 1e150, s^2 overflows
        with pytest.raises(cf.ValidationError, match="'step_scale'"):
            cf.LinearPhaseModel(np.eye(d), np.zeros(d), nz, dom, step_scale=bad)
    with pytest.raises(cf.ParameterTypeError, match="'step_scale'"):
        cf.LinearPhaseModel(np.eye(d), np.zeros(d), nz, dom, step_scale="1")
    trial = _simulated_trial(0, 1.0)
    with pytest.raises(cf.ValidationError, match="'noise_scale'"):
        cf.fit_model(trial, noise_scale="steps")
    with pytest.raises(cf.ValidationError, match="'noise_scale'"):
        cf.fit_bank([trial], noise_scale=1)
    with pytest.raises(cf.ValidationError, match="'obs_noise'"):
        cf.fit_bank([trial], noise_scale="step", obs_noise=cf.UniformNoise([0.01, 0.01]))
    with pytest.raises(cf.ValidationError, match="'step_lengths'"):
        fit_step_scale(np.zeros((3, 2)), [-1.0, 0.0, 0.0])
    bank = cf.ModelBank([_model(2, 1.0)])
    with pytest.raises(cf.ValidationError, match="'obs_noise'"):
        cf.ContextFilter(bank, obs_noise=cf.UniformNoise([0.01, 0.01]))
    with pytest.raises(cf.ValidationError, match="'max_skips'"):
        cf.ContextFilter(bank, on_empty="skip")
    with pytest.raises(cf.ValidationError, match="'max_skips'"):
        cf.filter_batch(bank, [np.zeros((3, 2))], 0, on_empty="skip", max_skips=1)
    with pytest.raises(cf.ValidationError, match="'obs_noise'"):
        cf.filter_batch(bank, [np.zeros((3, 2))], 0, obs_noise=cf.UniformNoise([0.01, 0.01]))
    with pytest.raises(cf.ValidationError, match="step-scaled"):
        effective_model(bank.models[0], steps=2)
    cf.ContextFilter(bank, on_empty="skip", max_skips=0)      # the form that is defined


def test_sampling_follows_the_scaled_noise():
    m = _model(2, 3.0, cf.UniformNoise([0.05, 0.05]))
    ys = m.sample([8.0, -8.0], 40, rng=0)
    assert np.all(np.isfinite(m.logpdf(ys[:-1], ys[1:])))
    # the first steps are large, so their residuals exceed the unscaled bound
    r = ys[1:] - m.mean_next(ys[:-1])
    assert np.max(np.abs(r[:3])) > 0.05
    assert str(m).count("scaled by") == 1 and "step_scale=3.0" in repr(m)
    assert m.with_policy(1).step_scale == 3.0
    assert random_domain is not None


def test_effective_twins_and_deflation_refuse_scaled_models():
    """Review 10 #21: effective_bank and deflate_for_obs_noise dropped step_scale silently (a constant-noise
    twin that rules out transitions the scaled model explains); fit_bank(noise_scale='step') took symbols."""
    from ctxfilter.fitting import deflate_for_obs_noise
    m = cf.LinearPhaseModel(0.5 * np.eye(2), [0.0, 0.0], cf.UniformNoise([0.1, 0.1]), cf.Box([-1, -1], [1, 1]),
                            step_scale=2.0)
    v = cf.UniformNoise([0.01, 0.01])
    with pytest.raises(cf.ValidationError, match="'bank'.*step-scaled"):
        cf.effective_bank(cf.ModelBank([m]), v)
    with pytest.raises(cf.ValidationError, match="'bank'.*step-scaled"):
        cf.effective_bank(cf.ModelBank([m]), None, 3)
    with pytest.raises(cf.ValidationError, match="step-scaled"):
        deflate_for_obs_noise(m, np.zeros((5, 2)), np.zeros((5, 2)), v)
    with pytest.raises(cf.ValidationError, match="'noise_scale'.*continuous"):
        cf.fit_bank([cf.Trial([0, 1, 0, 1, 1, 0], 0)], noise_scale="step")


def test_fit_bank_refuses_trials_of_two_dimensions():
    """Review 10 #17: a raw ValueError from the merge test, or an error about 'models'/'obs_noise'."""
    rng = np.random.default_rng(0)
    ts = [cf.Trial(rng.normal(size=(30, 2)), 0), cf.Trial(rng.normal(size=(30, 3)), 0)]
    for kw in ({}, dict(merge=False), dict(obs_noise=cf.UniformNoise([0.1, 0.1]))):
        with pytest.raises(cf.ValidationError, match="one dimension"):
            cf.fit_bank(ts, **kw)


def test_a_zero_slope_model_in_a_scaled_bank_survives_a_huge_predicted_step():
    """Review 12 #1: past |g| = 1.3e154 the squared step is inf and 1 + 0 * inf = NaN ruled a kappa = 0
    model out in any bank holding a scaled model; it is today's model there as well.  (A scaled model's s
    overflows there: coordinates beyond 1e154 are outside what step-scaled noise represents.)"""
    noise, dom = cf.UniformNoise([1.0]), cf.Box([-1e200], [1e200])
    plain = cf.LinearPhaseModel([[0.0]], [0.0], noise, dom)
    scaled = cf.LinearPhaseModel([[0.0]], [0.0], noise, dom, step_scale=1.0)
    Y = np.array([[1e160], [0.5]])
    alone = cf.ModelBank([plain]).transition_loglik(Y)[0, 0]
    mixed = cf.ModelBank([plain, scaled]).transition_loglik(Y)[0, 0]
    assert alone == mixed == np.log(0.5)
    for run in (lambda b: cf.ContextFilter(b, on_empty="keep").run(Y, 0),
                lambda b: cf.filter_batch(b, [Y], 0, on_empty="keep")[0]):
        assert 0 in run(cf.ModelBank([plain, scaled])).contexts()[-1]
    f = cf.ContextFilter(cf.ModelBank([plain, scaled]), on_empty="keep")
    f.reset(0, Y[0])
    f.update(Y[1])
    assert 0 in f.context
    assert scaled.noise_scale(Y[0]) == np.inf           # no RuntimeWarning (an error under pytest)


def test_fit_step_scale_and_fit_model_refuse_what_they_cannot_use():
    """Review 12 #3, #11, #16: fit_model ignored noise_scale on a symbol trial; fit_step_scale raised a raw
    OverflowError for min_std = 1e160 and NumPy's ValueError for ragged step lengths, and gave a wrong
    slope with RuntimeWarnings where squares leave the float range; inflate = 1e308 overflowed a domain."""
    rng = np.random.default_rng(0)
    ell = np.linspace(0.0, 1.0, 50)
    R = (1.0 + 2.0 * ell)[:, None] * rng.normal(size=(50, 2))
    with pytest.raises(cf.ValidationError, match="'noise_scale' parameter of fit_model applies to continuous"):
        cf.fit_model(cf.Trial(np.array([0, 1, 2, 0, 1, 2, 0, 1]), policy=0), noise_scale="step")
    with pytest.raises(cf.ValidationError, match="'min_std' parameter of fit_step_scale must be at most 1e150"):
        fit_step_scale(R, ell, min_std=1e160)
    with pytest.raises(cf.ParameterTypeError, match="'step_lengths'"):
        fit_step_scale(R[:2], [[0.1, 0.2], [0.3]])
    for args, name in (((R * 1e155, ell), "residuals"), ((R * 1e-160, ell), "residuals"),
                       ((R, ell * 1e-320), "step_lengths"), ((R, ell * 1e160), "step_lengths")):
        with pytest.raises(cf.ValidationError, match=f"'{name}' parameter of fit_step_scale"):
            fit_step_scale(*args)
    assert fit_step_scale(R, ell) > 0 and fit_step_scale(R, np.zeros(50)) == 0.0
    trial = _simulated_trial(0, 1.0)
    for fit in (lambda: cf.fit_model(trial, inflate=1e308), lambda: cf.fit_bank([trial], inflate=1e308)):
        with pytest.raises(cf.ValidationError, match="'inflate'"):
            fit()
    with pytest.raises(cf.ParameterTypeError, match="'trials' parameter of fit_bank"):
        cf.fit_bank(np.array(5.0))
