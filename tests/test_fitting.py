"""Model derivation: recovery on the synthetic system, merging, degenerate trials, symbols."""

from collections import Counter

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def system():
    return figure1()


@pytest.fixture(scope="module")
def sampled(system):
    return cf.sample_behavior(system, None, 150, seed=11, progress=False)


@pytest.fixture(scope="module")
def fitted(sampled):
    return cf.fit_bank(sampled, on_degenerate="skip")


def test_merge_finds_the_true_modes(system, sampled, fitted):
    assert len(fitted) == len(system.bank)
    assert sorted(len(fitted.indices(p)) for p in (0, 1)) == [4, 5]
    majority = []
    for k in range(len(fitted)):
        modes = Counter(sampled[i].annotations["model"] for i in fitted.sources[k])
        mode, count = modes.most_common(1)[0]
        # a short trial can lack the power to be told apart: allow a rare misassignment
        assert count >= 0.95 * len(fitted.sources[k]), f"model {k} mixes modes {modes}"
        majority.append(mode)
        assert fitted.priors[k] == len(fitted.sources[k])
    assert sorted(majority) == list(range(len(system.bank)))     # one fitted model per true mode


def test_priors_match_the_share_of_trials(system, sampled, fitted):
    for p in (0, 1):
        idx = fitted.indices(p)
        used = sum(fitted.priors[k] for k in idx)
        true_share = system.bank.priors[system.bank.indices(p)] / system.bank.priors[system.bank.indices(p)].sum()
        for k in idx:
            mode = Counter(sampled[i].annotations["model"] for i in fitted.sources[k]).most_common(1)[0][0]
            want = true_share[list(system.bank.indices(p)).index(mode)]
            got = fitted.priors[k] / used
            sd = np.sqrt(want * (1 - want) / used)
            assert abs(got - want) < 4 * sd


def test_recovers_A_and_b_within_the_sampling_error(system, sampled, fitted):
    """|θ̂ - θ| <= 6 standard errors, the SE from the least-squares covariance σ² (XᵀX)⁻¹.

    Checked on every fitted model whose trials all come from one mode (all but a rare
    misassigned short trial, see test_merge_finds_the_true_modes).
    """
    checked = 0
    for k in range(len(fitted)):
        modes = {sampled[i].annotations["model"] for i in fitted.sources[k]}
        if len(modes) != 1:
            continue
        true = system.bank.models[modes.pop()]
        X, Y = [], []
        for i in fitted.sources[k]:
            o = sampled[i].observations
            X.append(np.hstack([o[:-1], np.ones((len(o) - 1, 1))]))
            Y.append(o[1:])
        X, Y = np.vstack(X), np.vstack(Y)
        est = np.vstack([fitted.models[k].A.T, fitted.models[k].b])
        theta = np.vstack([true.A.T, true.b])
        resid = Y - X @ est
        dof = X.shape[0] - X.shape[1]
        XtXi = np.linalg.inv(X.T @ X)
        for j in range(2):
            se = np.sqrt(np.sum(resid[:, j] ** 2) / dof * np.diag(XtXi))
            assert np.all(np.abs(est[:, j] - theta[:, j]) <= 6 * se + 1e-12), (k, j, est[:, j], theta[:, j], se)
        checked += 1
    assert checked >= len(fitted) - 1


def test_fitted_bank_explains_held_out_trials_better_with_more_data(system):
    held = cf.sample_behavior(system, None, 60, seed=99, progress=False)
    small = cf.fit_bank(cf.sample_behavior(system, None, 6, seed=5, progress=False), on_degenerate="skip")
    large = cf.fit_bank(cf.sample_behavior(system, None, 120, seed=5, progress=False), on_degenerate="skip")
    a, b = cf.explained_fraction(small, held), cf.explained_fraction(large, held)
    assert b.trials > a.trials and b.observations > a.observations
    assert b.trials > 0.7


def test_merge_is_order_invariant(sampled):
    sub = sampled[np.r_[0:40, 150:190]]
    a = cf.fit_bank(sub, on_degenerate="skip")
    perm = np.random.default_rng(0).permutation(len(sub))
    b = cf.fit_bank(sub[perm], on_degenerate="skip")
    groups_a = {frozenset(id(sub[i]) for i in src) for src in a.sources}
    groups_b = {frozenset(id(sub[perm][i]) for i in src) for src in b.sources}
    assert groups_a == groups_b
    assert [m.A.tolist() for m in a.models] == [m.A.tolist() for m in b.models]


def test_no_merge_keeps_one_model_per_trial(sampled):
    sub = sampled[:12]
    bank = cf.fit_bank(sub, merge=False, on_degenerate="skip")
    assert all(len(s) == 1 for s in bank.sources)
    assert np.all(bank.priors == 1)


def _known_model(seed):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi)
    rho = rng.uniform(0.5, 0.95)
    A = rho * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = rng.uniform(-0.2, 0.2, size=2)
    noise = cf.TruncatedGaussian(np.diag(rng.uniform(0.01, 0.05, size=2) ** 2), rng.uniform(1.5, 3.5))
    return cf.LinearPhaseModel(A, b, noise, cf.Box([-5.0, -5.0], [5.0, 5.0]))


@settings(max_examples=40)
@given(seed=st.integers(0, 2 ** 32 - 1), T=st.integers(8, 80), domain=st.sampled_from(["hull", "box"]),
       noise=st.sampled_from(["ellipsoid", "box"]))
def test_a_fitted_trial_never_rules_its_own_model_out(seed, T, domain, noise):
    true = _known_model(seed)
    obs = true.sample(np.random.default_rng(seed).uniform(-1, 1, size=2), T, seed).copy()
    gaps = np.random.default_rng(seed + 1).uniform(size=len(obs)) < 0.1
    gaps[0] = False
    obs[gaps] = np.nan                          # missing observations: the filter bridges them
    trial = cf.Trial(obs, 0)
    try:
        model = cf.fit_model(trial, domain=domain, noise=noise)
    except cf.DegenerateTrialError:
        assume(False)
    seen = obs[~np.isnan(obs).any(axis=1)]
    assert np.all(np.isfinite(model.logpdf(seen[:-1], seen[1:])))
    res = cf.ContextFilter(cf.ModelBank([model]), on_empty="keep").run(obs, 0)
    assert all(s == {0} for s in res.contexts())


@settings(max_examples=15)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_merging_is_invariant_to_trial_order_property(seed):
    rng = np.random.default_rng(seed)
    models = [_known_model(seed + i) for i in range(2)]
    trials = [cf.Trial(models[i % 2].sample(rng.uniform(-1, 1, size=2), int(rng.integers(10, 30)), rng), 0)
              for i in range(8)]
    a = cf.fit_bank(trials, on_degenerate="skip")
    perm = rng.permutation(8)
    b = cf.fit_bank([trials[i] for i in perm], on_degenerate="skip")
    ga = {frozenset(id(trials[i]) for i in s) for s in a.sources}
    gb = {frozenset(id(trials[perm[i]]) for i in s) for s in b.sources}
    assert ga == gb


def test_degenerate_trials():
    with pytest.raises(cf.DegenerateTrialError, match="at least 5 transitions"):
        cf.fit_model(cf.Trial(np.random.default_rng(0).normal(size=(4, 2)), 0))
    with pytest.raises(cf.DegenerateTrialError, match="do not span"):
        cf.fit_model(cf.Trial(np.ones((20, 2)), 0))
    line = np.column_stack([np.linspace(0, 1, 20), np.linspace(0, 1, 20) * 2])
    with pytest.raises(cf.DegenerateTrialError, match="do not span"):
        cf.fit_model(cf.Trial(line, 0))
    # noise-free linear dynamics: exact fit, no noise to bound
    A = np.array([[0.9, 0.2], [-0.2, 0.9]])
    y = [np.array([1.0, 0.0])]
    for _ in range(20):
        y.append(A @ y[-1])
    with pytest.raises(cf.DegenerateTrialError, match="min_std"):
        cf.fit_model(cf.Trial(np.array(y), 0))
    m = cf.fit_model(cf.Trial(np.array(y), 0), min_std=1e-3)
    np.testing.assert_allclose(m.A, A, atol=1e-9)
    with pytest.raises(cf.DegenerateTrialError):
        cf.fit_bank([cf.Trial(np.ones((20, 2)), 0)])
    with pytest.raises(cf.DegenerateTrialError, match="no trial could be fitted"):
        cf.fit_bank([cf.Trial(np.ones((20, 2)), 0)], on_degenerate="skip")
    with pytest.raises(cf.ValidationError, match="radius_margin"):
        cf.fit_model(cf.Trial(np.random.default_rng(0).normal(size=(30, 2)), 0), radius_margin=0.5)


def test_markov_fit_keeps_the_zero_structure():
    t = cf.Trial([0, 1, 0, 1, 2, 2, 0, 1, 3], 0)
    m = cf.fit_model(t, n_symbols=5)
    assert m.domain == {0, 1, 2, 3}
    np.testing.assert_allclose(m.P[0], [0, 1, 0, 0, 0])
    np.testing.assert_allclose(m.P[1], [1 / 3, 0, 1 / 3, 1 / 3, 0])
    np.testing.assert_allclose(m.P[3], 0.0)          # visited only at the end: terminal
    s = cf.fit_model(t, n_symbols=5, smoothing=1.0)
    assert np.array_equal(s.P > 0, m.P > 0)           # smoothing reweights, never resurrects
    np.testing.assert_allclose(s.P[2], [2 / 4, 0, 2 / 4, 0, 0])
    bank = cf.ModelBank([m])
    r = cf.ContextFilter(bank, on_empty="keep").run([0, 1, 3, 0], 0)
    assert r.contexts()[2] == {0} and r.contexts()[3] == set()   # leaving a terminal symbol rules out
    with pytest.raises(cf.DegenerateTrialError, match="no transition"):
        cf.fit_model(cf.Trial([2], 0), n_symbols=3)
    # a gap is bridged, as the filter bridges it: the trial explains itself
    gappy = cf.Trial(np.array([0, 1, 2, np.nan, 1, 2, 0, 1, 2, 0.0]), 0)
    g = cf.fit_model(gappy, n_symbols=3)
    assert g.P[2, 1] > 0
    assert cf.explained_fraction(cf.ModelBank([g]), [gappy]).trials == 1.0
    with pytest.raises(cf.DegenerateTrialError, match="all missing"):
        cf.fit_model(cf.Trial(np.array([np.nan, np.nan]), 0), n_symbols=3)
    with pytest.raises(cf.ValidationError, match="'domain'"):
        cf.fit_model(gappy, n_symbols=3, domain="sphere")


def test_markov_merge_test():
    rng = np.random.default_rng(0)
    P1 = np.array([[0.1, 0.9], [0.9, 0.1]])
    P2 = np.array([[0.9, 0.1], [0.1, 0.9]])
    m1, m2 = cf.MarkovModel(P1, [0, 1]), cf.MarkovModel(P2, [0, 1])
    trials = [cf.Trial(m.sample(0, 200, rng), 0) for m in (m1, m1, m2, m2, m1)]
    bank = cf.fit_bank(trials)
    assert sorted(map(sorted, bank.sources)) == [[0, 1, 4], [2, 3]]
    assert cf.equivalence_pvalue(trials[0], trials[1]) > 1e-3 > cf.equivalence_pvalue(trials[0], trials[2])


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(report="no"), cf.ParameterTypeError, "'report' parameter of fit_bank"),
    (dict(report=np.array([1.0, 2.0])), cf.ParameterTypeError, "'report' parameter of fit_bank"),
    (dict(domain=np.array([1.0, 2.0])), cf.ValidationError, "'domain' parameter of fit_bank"),
    (dict(noise=np.array([1.0])), cf.ValidationError, "'noise' parameter of fit_bank"),
    (dict(min_std=1e200), cf.ValidationError, "'min_std' parameter of fit_bank must be at most 1e150"),
    (dict(report=True, seed=-1), cf.ValidationError, "'seed' parameter of fit_bank must be >= 0"),
    (dict(report=True, seed=1.5), cf.ParameterTypeError, "'seed' parameter of fit_bank"),
])
def test_fit_bank_option_errors_are_clear(kwargs, err, match):
    """Review findings: these used to be raw ValueError / OverflowError / TypeError or read by truthiness."""
    rng = np.random.default_rng(0)
    trials = [cf.Trial(np.cumsum(rng.normal(size=(20, 2)), axis=0) * 0.1, 0) for _ in range(3)]
    with pytest.raises(err, match=match):
        cf.fit_bank(trials, **kwargs)


def test_fit_bank_input_and_alphabet_errors_are_clear():
    for bad in (None, 5, "trials"):
        with pytest.raises(cf.ParameterTypeError, match="'trials' parameter of fit_bank must be a TrialSet"):
            cf.fit_bank(bad)
    with pytest.raises(cf.ValidationError, match=r"'n_symbols' and 'dwell' parameters of fit_bank.*composite"):
        cf.fit_bank([cf.Trial([0, 1, 0, 1], 0)], n_symbols=2 ** 30, dwell=4)
    with pytest.raises(cf.ValidationError, match="'rng' parameter of UniformNoise.sample must be a non-negative"):
        cf.UniformNoise([1.0]).sample(2, rng=-1)
    trial = cf.Trial(np.cumsum(np.random.default_rng(1).normal(size=(20, 2)), axis=0), 0)
    with pytest.raises(cf.ValidationError, match="'domain' parameter of fit_model"):
        cf.fit_model(trial, domain=np.array([1.0, 2.0]))
    with pytest.raises(cf.ValidationError, match="'min_std' parameter of fit_model"):
        cf.fit_model(trial, min_std=1e200)


def test_fit_is_equivariant_under_a_change_of_units():
    """Review 10 #2: trials in small units (1e-6) were refused as 'noise-free' by an absolute threshold, and
    at 1e-20 / 1e20 the constant column fell below lstsq's rcond ('do not span the phase space')."""
    rng = np.random.default_rng(0)

    def trial(pol):
        y = [rng.uniform(-1, 1, 2)]
        for _ in range(19):
            y.append(0.5 * y[-1] + rng.normal(0, 0.05, 2))
        return np.array(y), pol

    raw = [trial(0), trial(0), trial(1)]
    ref = cf.fit_bank([cf.Trial(y, policy=p) for y, p in raw])
    for s in (1e-100, 1e-20, 1e-12, 1e-6, 1e-3, 1e3, 1e20, 1e150):
        bank = cf.fit_bank([cf.Trial(y * s, policy=p) for y, p in raw])
        assert len(bank) == len(ref)
        for m, r in zip(bank.models, ref.models):
            np.testing.assert_allclose(m.A, r.A, rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(m.b / s, r.b, rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(m.noise.cov / s ** 2, r.noise.cov, rtol=1e-6)
    with pytest.raises(cf.DegenerateTrialError, match="smaller units"):
        cf.fit_bank([cf.Trial(y * 1e200, policy=p) for y, p in raw])
    with pytest.raises(cf.DegenerateTrialError, match="noise-free"):       # truly noise-free data still refused
        A = np.array([[0.9, -0.2], [0.2, 0.9]])
        y = [np.array([1.0, 2.0])]
        for _ in range(19):
            y.append(A @ y[-1] + [0.1, 0.0])
        cf.fit_model(cf.Trial(np.array(y), policy=0))


def test_public_fitting_helpers_check_their_input():
    """Review 10 #7: raw numpy errors, a silent NaN and a wrong domain kind read as 'hull'."""
    from ctxfilter.fitting import deflate_for_obs_noise, fixed_point, fixed_points_agree, jackknife_inflate
    with pytest.raises(cf.ValidationError, match="'A'.*finite"):
        fixed_point([[np.nan]], [1.0])
    with pytest.raises(cf.ValidationError, match="'b'.*shape"):
        fixed_point(0.5 * np.eye(3), [1.0, 0.0])
    with pytest.raises(cf.ValidationError, match="square"):
        fixed_point(np.ones((2, 3)), [1.0, 0.0])
    np.testing.assert_allclose(fixed_point([[0.5]], [1.0]), [2.0])
    with pytest.raises(cf.ValidationError, match="one dimension"):
        fixed_points_agree([0, 0], [0, 0, 0], 1)
    with pytest.raises(cf.ValidationError, match="'tol'"):
        fixed_points_agree([0, 0], [0, 0], -1)
    with pytest.raises(cf.ValidationError, match="'domain'"):
        jackknife_inflate([np.zeros((3, 2)), np.ones((3, 2))], domain="ellipse")
    # missing points (NaN rows) are not points: the same margin as without them
    a, b = np.array([[0.0, 0.0], [1.0, 0.5], [0.2, 1.0]]), np.array([[0.5, 0.5], [1.5, 0.2], [0.1, 0.3]])
    with_nan = np.vstack([a, [np.nan, np.nan]])
    assert jackknife_inflate([with_nan, b]) == jackknife_inflate([a, b])
    assert jackknife_inflate([np.full((3, 2), np.nan), b]) is None
    m = cf.LinearPhaseModel(0.5 * np.eye(2), [0, 0], cf.UniformNoise([0.1, 0.1]), cf.Box([-1, -1], [1, 1]))
    with pytest.raises(cf.ValidationError, match="'obs_noise'"):
        deflate_for_obs_noise(m, np.zeros((5, 2)), np.zeros((5, 2)), None)
    with pytest.raises(cf.ValidationError, match="'Y1'"):
        deflate_for_obs_noise(m, np.zeros((5, 2)), np.zeros((4, 2)), cf.UniformNoise([0.1, 0.1]))
    rng = np.random.default_rng(0)
    with pytest.raises(cf.ValidationError, match="one kind"):
        cf.equivalence_pvalue(cf.Trial(rng.normal(size=(30, 2)), 0), cf.Trial([0, 1, 0, 1], 0))
