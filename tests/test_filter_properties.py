"""Properties of the context filter that hold for every bank and trajectory."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.systems import figure1
from strategies import banks, trajectory


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40))
def test_context_never_grows_between_resets(bank, seed, T):
    rng = np.random.default_rng(seed)
    p = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=p)
    res = cf.ContextFilter(bank, on_empty="keep").run(zs, p)
    sets = res.contexts()
    for a, b in zip(sets, sets[1:]):
        assert b <= a
    res = cf.ContextFilter(bank, on_empty="reset").run(zs, p)
    sets = res.contexts()
    restarts = set(res.restarts.tolist())
    for t in range(1, T):
        if t not in restarts:
            assert sets[t] <= sets[t - 1]
    # every set holds models of the policy only
    for s in sets:
        assert all(bank.models[k].policy == p for k in s)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40),
       on_empty=st.sampled_from(["reset", "keep"]))
def test_mu_is_a_distribution_on_the_context_set(bank, seed, T, on_empty):
    rng = np.random.default_rng(seed)
    p = int(rng.choice(bank.policies))
    res = cf.ContextFilter(bank, on_empty=on_empty).run(trajectory(bank, rng, T, policy=p), p)
    assert not np.isnan(res.mu).any()
    for t, s in enumerate(res.contexts()):
        outside = np.ones(len(bank), bool)
        outside[list(s)] = False
        assert np.all(res.mu[t, outside] == 0.0)     # exactly zero, not 1e-300
        if s:
            assert res.mu[t].sum() == pytest.approx(1.0, abs=1e-12)
        else:
            assert res.mu[t].sum() == 0.0


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 30))
def test_permuting_the_bank_permutes_the_answer(bank, seed, T):
    rng = np.random.default_rng(seed)
    p = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=p)
    order = rng.permutation(len(bank))
    a = cf.ContextFilter(bank).run(zs, p)
    b = cf.ContextFilter(bank.permuted(order)).run(zs, p)
    for sa, sb in zip(a.contexts(), b.contexts()):
        assert {int(order[k]) for k in sb} == sa
    np.testing.assert_allclose(b.mu, a.mu[:, order], rtol=1e-12, atol=1e-300)
    assert np.array_equal(b.mu == 0, a.mu[:, order] == 0)
    np.testing.assert_array_equal(a.change_points, b.change_points)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 30))
def test_duplicated_models_add_their_priors(bank, seed, T):
    rng = np.random.default_rng(seed)
    p = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, policy=p)
    k = int(rng.integers(len(bank)))
    pri = np.asarray(bank.priors, float)
    split = float(rng.uniform(0.1, 0.9))
    dup = cf.ModelBank(list(bank.models) + [bank.models[k]],
                       np.concatenate([pri, [pri[k] * (1 - split)]]) * np.r_[np.ones(len(bank)), 1.0])
    pri2 = np.asarray(dup.priors).copy()
    pri2[k] = pri[k] * split
    dup = cf.ModelBank(dup.models, pri2)
    a = cf.ContextFilter(bank).run(zs, p)
    b = cf.ContextFilter(dup).run(zs, p)
    merged = b.mu[:, :-1].copy()
    merged[:, k] += b.mu[:, -1]
    np.testing.assert_allclose(merged, a.mu, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(b.log_likelihoods, a.log_likelihoods, rtol=1e-9, atol=1e-9)


def test_observation_outside_domain_removes_model():
    def box(lo, hi):
        return cf.Box([lo], [hi])
    noise = cf.UniformNoise([10.0])
    m0 = cf.LinearPhaseModel([[1.0]], [0.0], noise, box(-1.0, 1.0), label="narrow")
    m1 = cf.LinearPhaseModel([[1.0]], [0.0], noise, box(-5.0, 5.0), label="wide")
    f = cf.ContextFilter(cf.ModelBank([m0, m1]))
    f.reset(0, [0.0])
    assert f.context == {0, 1}
    f.update([2.0])
    assert f.context == {1} and f.changed and f.mu[0] == 0.0 and f.mu[1] == 1.0
    f.update([0.0])           # back inside m0's domain: m0 stays out until the next reset
    assert f.context == {1} and not f.changed
    f.reset(0, [0.0])
    assert f.context == {0, 1}


def test_missing_observation_changes_nothing():
    system = figure1()
    tr = system.sample_trial(0, 4)
    f = cf.ContextFilter(system.bank)
    f.reset(0, tr.observations[0])
    f.update(tr.observations[1])
    mu, ctx = f.mu.copy(), f.context
    f.update(None)
    assert f.context == ctx and np.array_equal(f.mu, mu) and not f.changed and f.log_likelihood == 0.0
    f.update([np.nan, 0.3])
    assert f.context == ctx and np.array_equal(f.mu, mu)
    # a gap: the next transition is scored from the last observation seen
    zs = tr.observations.copy()
    zs[2] = np.nan
    res = cf.ContextFilter(system.bank).run(zs, 0)
    assert res.log_likelihoods[2] == 0.0
    k = tr.annotations["model"]
    m = system.bank.models[k]
    f2 = cf.ContextFilter(system.bank)
    f2.reset(0, zs[0])
    f2.update(zs[1])
    f2.update(None)
    f2.update(zs[3])
    np.testing.assert_array_equal(f2.mu, res.mu[3])
    survivors = {j for j in res.contexts()[1] if np.isfinite(system.bank.models[j].logpdf(zs[1], zs[3]))}
    if survivors:
        assert res.contexts()[3] == survivors
    else:   # one model step across the gap explains nothing: a restart (on_empty="reset")
        assert 3 in res.restarts.tolist()
    assert np.isfinite(m.logpdf(zs[1], zs[3])) == (k in survivors)


def test_on_empty_modes():
    noise = cf.UniformNoise([0.1])
    m0 = cf.LinearPhaseModel([[1.0]], [0.0], noise, cf.Box([-1.0], [1.0]))
    m1 = cf.LinearPhaseModel([[1.0]], [0.5], noise, cf.Box([-1.0], [1.0]))
    bank = cf.ModelBank([m0, m1])
    zs = np.array([[0.0], [0.0], [0.9], [0.9], [5.0], [0.2]])
    r = cf.ContextFilter(bank, on_empty="reset").run(zs, 0)
    assert r.contexts() == [{0, 1}, {0}, {0, 1}, {0}, set(), {0, 1}]
    np.testing.assert_array_equal(r.restarts, [2, 4, 5])
    assert r.log_likelihoods[2] == -np.inf and r.log_likelihoods[4] == -np.inf
    k = cf.ContextFilter(bank, on_empty="keep").run(zs, 0)
    assert k.contexts() == [{0, 1}, {0}, set(), set(), set(), set()]
    assert np.all(k.mu[2:] == 0.0) and k.restarts.size == 0
    f = cf.ContextFilter(bank, on_empty="raise")
    with pytest.raises(cf.EmptyContextError) as info:
        f.run(zs, 0)
    assert info.value.step == 2
    f.reset(0, [0.0])
    f.update([0.0])
    before = f.mu.copy()
    with pytest.raises(cf.EmptyContextError, match="ruled out every model"):
        f.update([0.9])
    assert np.array_equal(f.mu, before) and f.context == {0}    # state as before
    # ... all of it, the previous observation included: the next update is as if 0.9 never came
    fresh = cf.ContextFilter(bank, on_empty="raise")
    fresh.reset(0, [0.0])
    fresh.update([0.0])
    f.update([0.05])
    fresh.update([0.05])
    assert np.array_equal(f.mu, fresh.mu) and f.log_likelihood == fresh.log_likelihood
    with pytest.raises(cf.EmptyContextError, match="No model of policy 0"):
        f.reset(0, [7.0])
    with pytest.raises(cf.ValidationError, match="'on_empty'"):
        cf.ContextFilter(bank, on_empty="ignore")


def test_zero_prior_model_never_in_context():
    noise = cf.UniformNoise([1.0])
    dom = cf.Box([-2.0], [2.0])
    bank = cf.ModelBank([cf.LinearPhaseModel([[1.0]], [0.0], noise, dom),
                         cf.LinearPhaseModel([[1.0]], [0.0], noise, dom)], priors=[0.0, 2.0])
    r = cf.ContextFilter(bank).run(np.zeros((5, 1)), 0)
    assert all(s == {1} for s in r.contexts())
    assert np.all(r.mu[:, 0] == 0.0)


def test_one_model_bank_and_single_observation():
    bank = cf.ModelBank([cf.MarkovModel([[0.5, 0.5], [1.0, 0.0]], [0, 1])])
    r = cf.ContextFilter(bank).run([0], 0)
    assert r.contexts() == [{0}] and r.mu.tolist() == [[1.0]] and r.change_points.size == 0
    r = cf.ContextFilter(bank).run([0, 1, 1], 0)
    # 1 -> 1 has probability 0: the set empties and restarts (on_empty="reset") from symbol 1
    assert r.contexts() == [{0}, {0}, {0}] and r.restarts.tolist() == [2]
    assert r.log_likelihoods[2] == -np.inf
    assert r.log_likelihoods[1] == pytest.approx(np.log(0.5))


def test_update_loop_equals_run_and_filter_continues():
    system = figure1()
    rng = np.random.default_rng(8)
    tr = system.sample_trial(1, rng)
    reg = cf.ContextRegistry()
    f = cf.ContextFilter(system.bank, registry=reg)
    res = f.run(tr.observations[:5], 1)
    g = cf.ContextFilter(system.bank, registry=reg)
    g.reset(1, tr.observations[0])
    for z in tr.observations[1:5]:
        g.update(z)
    np.testing.assert_array_equal(f.mu, g.mu)
    assert f.context_id == g.context_id and f.changed == g.changed
    assert f.context == res.context_sets[int(res.context_ids[-1])]
    for z in tr.observations[5:]:
        f.update(z)
        g.update(z)
    np.testing.assert_array_equal(f.mu, g.mu)


def test_predict_mixture():
    noise = cf.TruncatedGaussian(np.eye(1) * 0.04, 3.0)
    dom = cf.Box([-10.0], [10.0])
    m0 = cf.LinearPhaseModel([[0.5]], [0.0], noise, dom)
    m1 = cf.LinearPhaseModel([[0.5]], [1.0], noise, dom)
    f = cf.ContextFilter(cf.ModelBank([m0, m1], priors=[1, 3]))
    f.reset(0, [2.0])
    pred = f.predict()
    assert pred.mean[0] == pytest.approx(0.25 * 1.0 + 0.75 * 2.0)
    var = noise.cov[0, 0] + 0.25 * 0.75 * 1.0
    assert pred.cov[0, 0] == pytest.approx(var)
    assert noise.cov[0, 0] < 0.04       # truncation shrinks the variance
    mk = cf.ModelBank([cf.MarkovModel([[0.5, 0.5], [1.0, 0.0]], [0, 1]),
                       cf.MarkovModel([[0.0, 1.0], [1.0, 0.0]], [0, 1])])
    g = cf.ContextFilter(mk)
    g.reset(0, 0)
    np.testing.assert_allclose(g.predict().mean, [0.25, 0.75])


def test_context_ids_are_shared_through_a_registry():
    system = figure1()
    trials = system.sample_trials(0, 20, 1)
    reg = cf.ContextRegistry()
    res = cf.filter_batch(system.bank, [t.observations for t in trials], 0, registry=reg)
    ids = {}
    for r in res:
        for i, s in r.context_sets.items():
            assert reg[i] == (0, s)
            ids.setdefault(s, i)
            assert ids[s] == i
    assert len(reg) == len(ids)


@pytest.mark.parametrize("d", [2, 3])
def test_empty_set_retries_the_restart_in_run(d):
    # regression: run()'s phase-plane fast path must not treat an empty set as "unchanged"
    from reference import ReferenceFilter

    model = cf.LinearPhaseModel(0.5 * np.eye(d), np.zeros(d), cf.TruncatedGaussian(0.01 * np.eye(d), 3.0),
                                cf.Box(-np.ones(d), np.ones(d)))
    bank = cf.ModelBank([model])
    zs = np.zeros((8, d))
    zs[1, 0] = 0.01      # explained
    zs[2, 0] = 0.9       # inside the domain, far outside the noise: ruled out, restart succeeds
    zs[3, 0] = 5.0       # outside the domain: ruled out, restart fails, set stays empty
    zs[4, 0] = 6.0       # still outside: restart retried, fails
    zs[5, 0] = 0.2       # back inside: the retried restart succeeds
    zs[6, 0] = 0.1
    zs[7, 0] = 0.05
    res = cf.ContextFilter(bank, on_empty="reset").run(zs, 0)
    sets, mus, lls, rs = ReferenceFilter(bank, "reset").run(list(zs), 0)
    assert res.contexts() == sets
    assert [len(s) for s in sets] == [1, 1, 1, 0, 0, 1, 1, 1]
    np.testing.assert_array_equal(np.flatnonzero(rs), res.restarts)
    np.testing.assert_allclose(res.mu, mus, rtol=1e-12, atol=0)
    step = cf.ContextFilter(bank, on_empty="reset")
    step.reset(0, zs[0])
    for t in range(1, 8):
        step.update(zs[t])
        assert step.context == sets[t]


def test_flags_after_missing_observations_and_one_step_runs():
    # regressions found in review: `restarted` must fall back to False on a missing
    # observation, and run() on one observation reports `changed` as reset() does
    from reference import ReferenceFilter

    bank = cf.ModelBank([cf.LinearPhaseModel(np.eye(1), [0.0], cf.UniformNoise([0.1]), cf.Box([-1.0], [1.0]))])
    f = cf.ContextFilter(bank)
    ref = ReferenceFilter(bank, "reset")
    f.reset(0, [0.0])
    ref.reset(0, [0.0])
    f.update([0.9])
    ref.update([0.9])
    assert f.restarted and ref.restarted
    f.update(None)
    ref.update(None)
    assert f.restarted is False and ref.restarted is False and f.changed is False
    g = cf.ContextFilter(bank)
    g.run([[0.0], [0.9], [np.nan]], 0)
    assert g.restarted is False
    h = cf.ContextFilter(bank)
    h.run([[0.0]], 0)
    assert h.changed                       # first context
    h.run([[0.5]], 0)
    assert not h.changed                   # the same set again, as reset() would say
    r = cf.ContextFilter(bank)
    r.reset(0, [0.0])
    r.reset(0, [0.5])
    assert r.changed == h.changed
