"""Fitted banks that generalise: held-out coverage, purity, agglomerative merging, fits from noisy data."""

import numpy as np
import pytest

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
