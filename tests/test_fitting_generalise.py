"""Fitted banks that generalise: held-out coverage, purity, agglomerative merging, fits from noisy data."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.fitting import holdout_coverage, jackknife_inflate, purity
from ctxfilter.systems import figure1, switched4d


@pytest.fixture(scope="module")
def trials4d():
    return switched4d().sample_trials(0, 80, np.random.default_rng(100))


@pytest.fixture(scope="module")
def test4d():
    return switched4d().sample_trials(0, 80, np.random.default_rng(7))


def _accuracy(bank, trials, train, obs_noise=None, noisy=None):
    maj = [np.bincount([train[i].annotations["model"] for i in src]).argmax() for src in bank.sources]
    f = cf.ContextFilter(bank, obs_noise=obs_noise)
    zs = noisy if noisy is not None else [t.observations for t in trials]
    return np.mean([maj[int(np.argmax(f.run(z, 0).mu[-1]))] == t.annotations["model"] for z, t in zip(zs, trials)])


def test_heldout_coverage_of_a_fitted_4d_bank(trials4d, test4d):
    """Agglomerative merging + jackknife domains: pure models, held-out trials covered, accuracy near the true bank."""
    bank, rep = cf.fit_bank(trials4d, greedy=False, jackknife=True, report=True, labels="model", folds=4)
    assert rep.folds == 4 and rep.n_heldout == len(trials4d)
    assert rep.transition_coverage >= 0.99
    assert rep.start_coverage >= 0.85 and rep.trial_coverage >= 0.85
    assert rep.accuracy >= 0.9
    assert len(rep.purity) == len(bank) and np.mean(rep.purity) >= 0.9
    assert _accuracy(bank, test4d, trials4d) >= 0.95
    # the default fit (greedy pass 1, inflate 0.05) covers far fewer held-out start points: what the options are for
    rep0 = holdout_coverage(trials4d, folds=4, labels="model")
    assert rep0.start_coverage < rep.start_coverage
    # pooled leave-one-out margins (jackknife="policy"): the same models, domains at least as large, and at least
    # as many held-out start points covered
    bank_p, rep_p = cf.fit_bank(trials4d, greedy=False, jackknife="policy", report=True, labels="model", folds=4)
    assert bank_p.sources == bank.sources
    assert rep_p.start_coverage >= rep.start_coverage and rep_p.start_coverage >= 0.9
    assert rep_p.transition_coverage >= rep.transition_coverage
    for mp, mg in zip(bank_p.models, bank.models):
        assert np.all(mp.domain.h >= mg.domain.h - 1e-12)
    assert _accuracy(bank_p, test4d, trials4d) >= 0.95


def test_purity_and_labels(trials4d):
    bank = cf.fit_bank(trials4d, merge=False)
    assert purity(bank, trials4d, "model") == [1.0] * len(bank)
    with pytest.raises(cf.ValidationError, match="labels"):
        purity(bank, trials4d, [0, 1])
    with pytest.raises(cf.ValidationError, match="annotation"):
        purity(bank, trials4d, "colour")


def test_jackknife_inflate():
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([[0.0, 0.0], [1.2, 1.0]])
    # leaving b out, a's box misses b's x = 1.2 by 0.2; the diagonal of all points is |(1.2, 1)|
    assert jackknife_inflate([a, b], "box") == pytest.approx(0.2 / np.hypot(1.2, 1.0))
    assert jackknife_inflate([a], "box") is None


def test_fit_with_obs_noise_is_not_inflated_twice():
    """Bounds fitted from noisy trials with obs_noise are deflated: the effective bound is close to the one fitted
    from the same noisy trials without it, not the sum of both; every noisy training transition stays explained."""
    system = figure1()
    rng = np.random.default_rng(4)
    obs = cf.BoxTruncatedGaussian([0.0075] * 2, [0.0225] * 2)
    trials = []
    for t in system.sample_trials(0, 30, rng):
        trials.append(cf.Trial(t.observations + obs.sample(t.observations.shape[0], rng), 0, t.annotations))
    plain = cf.fit_bank(trials, noise="box", domain="box")
    deflated = cf.fit_bank(trials, noise="box", domain="box", obs_noise=obs)
    assert len(plain) == len(deflated)
    eff = cf.effective_bank(deflated, obs)
    for mp, md, me in zip(plain.models, deflated.models, eff.models):
        assert np.all(md.noise.half_width < mp.noise.half_width)              # the process noise alone
        assert np.all(me.noise.half_width < 1.5 * mp.noise.half_width)         # not h_fit + h_obs-propagated again
    for k, src in enumerate(deflated.sources):
        for i in src:
            assert np.all(np.isfinite(eff.models[k].logpdf(trials[i].observations[:-1], trials[i].observations[1:])))


def _box_system_trials(seed, n):
    """n trials of two 2-D modes (different fixed points), each trial a random start and 15 noisy steps."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k = i % 2
        e = np.array([0.0, 0.0]) if k == 0 else np.array([3.0, 1.0])
        A = np.array([[0.8, 0.1], [-0.1, 0.7]]) if k == 0 else np.array([[0.6, -0.2], [0.2, 0.75]])
        y = [e + rng.uniform(-1, 1, 2)]
        for _ in range(15):
            y.append(e + A @ (y[-1] - e) + rng.normal(0, 0.02, 2))
        out.append(cf.Trial(np.array(y), 0, {"model": k}))
    return out


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(4, 12))
def test_jackknife_policy_pools_the_margins(seed, n):
    """jackknife="policy" against its definition: every model's box is its points' box pushed out by
    max(inflate, the largest jackknife_inflate over the policy's groups of >= 2 trials) × its own diagonal; the
    groups are those of jackknife=True, whose boxes it contains."""
    trials = _box_system_trials(seed, n)
    kw = dict(domain="box", greedy=False)
    per_group = cf.fit_bank(trials, jackknife=True, **kw)
    pooled = cf.fit_bank(trials, jackknife="policy", **kw)
    assert pooled.sources == per_group.sources
    margins = [jackknife_inflate([trials[i].observations for i in src], "box") for src in pooled.sources]
    margins = [m for m in margins if m is not None]
    want = max([0.05] + margins)
    for mdl, src, mg in zip(pooled.models, pooled.sources, per_group.models):
        pts = np.vstack([trials[i].observations for i in src])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = want * float(np.linalg.norm(hi - lo))
        np.testing.assert_allclose(mdl.domain.lo, lo - pad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(mdl.domain.hi, hi + pad, rtol=0, atol=1e-12)
        assert np.all(mdl.domain.lo <= mg.domain.lo + 1e-12) and np.all(mdl.domain.hi >= mg.domain.hi - 1e-12)


def test_jackknife_option_is_checked(trials4d):
    with pytest.raises(cf.ValidationError, match="'jackknife'.*'policy'"):
        cf.fit_bank(trials4d[:4], jackknife="pooled")
    with pytest.raises(cf.ParameterTypeError, match="jackknife"):
        cf.fit_bank(trials4d[:4], jackknife=1)


def test_holdout_accuracy_does_not_credit_an_empty_final_context():
    """Review 10 #14: argmax of an all-zero final mu is model 0, whose label was credited."""
    rng = np.random.default_rng(1)

    def tr(glitch=None):
        y = [rng.uniform(-1, 1, 2)]
        for _ in range(30):
            y.append(0.9 * y[-1] + rng.normal(0, 0.05, 2))
        Y = np.array(y)
        if glitch is not None:
            Y[-1] = glitch            # outside every other trial's domain: the held-out final context is empty
        return cf.Trial(Y, 0, {"lab": "a"})

    trials = [tr(), tr([50.0, 50.0]), tr([-50.0, 50.0]), tr(), tr([50.0, -50.0]), tr([-50.0, -50.0])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", cf.errors.OutlierWarning)
        rep = cf.holdout_coverage(trials, folds=2, seed=0, labels="lab")
    assert rep.accuracy <= rep.trial_coverage + 1e-12 and rep.accuracy < 0.5
