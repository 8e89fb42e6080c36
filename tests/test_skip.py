"""on_empty="skip" (outliers) and restarts that carry evidence, against the NumPy reference twin."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reference import ReferenceSkipFilter
from strategies import banks, trajectory

import ctxfilter as cf
from ctxfilter.systems import figure1

OPTIONS = st.sampled_from([("skip", 0, 0.0), ("skip", 1, 0.0), ("skip", 2, 0.0), ("skip", 3, 0.4),
                           ("skip", 2, 0.9), ("reset", 0, 0.5)])


def _check_against_reference(bank, zs, policy, on_empty, max_skips, carry):
    ref = ReferenceSkipFilter(bank, on_empty, max_skips, carry)
    sets, mus, lls, rs, sk = ref.run(list(zs), policy)
    flt = cf.ContextFilter(bank, on_empty=on_empty, max_skips=max_skips, carry=carry)
    res = flt.run(zs, policy)
    assert res.contexts() == sets
    assert np.array_equal(res.mu == 0, mus == 0)
    np.testing.assert_allclose(res.mu, mus, rtol=1e-9, atol=1e-300)
    np.testing.assert_array_equal(np.isfinite(res.log_likelihoods), np.isfinite(lls))
    fin = np.isfinite(lls)
    np.testing.assert_allclose(res.log_likelihoods[fin], lls[fin], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(res.restarts, np.flatnonzero(rs))
    np.testing.assert_array_equal(res.skipped, np.flatnonzero(sk))
    assert flt.skipped == bool(sk[-1]) and flt.restarted == bool(rs[-1])
    # return_mu=False: the same sets and flags (this kernel has no lazy normalisation)
    fast = cf.ContextFilter(bank, on_empty=on_empty, max_skips=max_skips, carry=carry).run(zs, policy,
                                                                                          return_mu=False)
    assert fast.contexts() == sets
    np.testing.assert_array_equal(fast.skipped, res.skipped)
    return res, (sets, mus, lls, rs, sk)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40), opts=OPTIONS,
       p_jump=st.sampled_from([0.05, 0.2, 0.5]))
def test_run_matches_reference(bank, seed, T, opts, p_jump):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=p_jump, policy=policy)
    _check_against_reference(bank, zs, policy, *opts)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 25), opts=OPTIONS)
def test_step_by_step_matches_reference(bank, seed, T, opts):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=0.3, policy=policy)
    ref = ReferenceSkipFilter(bank, *opts)
    flt = cf.ContextFilter(bank, on_empty=opts[0], max_skips=opts[1], carry=opts[2])
    for t, z in enumerate(zs):
        zz = None if np.any(np.isnan(z)) else (int(z) if bank.kind == "markov" else z)
        if t == 0:
            lik = ref.reset(policy, zz)
            flt.reset(policy, zz)
        else:
            lik = ref.update(zz)
            flt.update(zz)
        assert flt.context == ref.context
        np.testing.assert_allclose(flt.mu, ref.mu, rtol=1e-9, atol=1e-300)
        assert (flt.skipped, flt.restarted) == (ref.skipped, ref.restarted)
        if np.isfinite(lik):
            assert flt.log_likelihood == pytest.approx(lik, rel=1e-9, abs=1e-9)
        else:
            assert flt.log_likelihood == -np.inf
        if flt.context and (t > 0 or zz is not None) and bank.kind == "linear" and ref.prev is not None:
            flt.predict()          # runs with the k-step models after skips


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), n_traj=st.integers(1, 5), opts=OPTIONS,
       return_mu=st.booleans())
def test_filter_batch_matches_run(bank, seed, n_traj, opts, return_mu):
    rng = np.random.default_rng(seed)
    pols = [int(rng.choice(bank.policies)) for _ in range(n_traj)]
    trajs = [trajectory(bank, rng, int(rng.integers(1, 30)), p_jump=0.3, policy=p) for p in pols]
    reg = cf.ContextRegistry()
    kw = dict(on_empty=opts[0], max_skips=opts[1], carry=opts[2])
    batch = cf.filter_batch(bank, trajs, pols, return_mu=return_mu, registry=reg, **kw)
    flt = cf.ContextFilter(bank, registry=reg, **kw)
    for z, p, got in zip(trajs, pols, batch):
        want = flt.run(z, p, return_mu=return_mu)
        np.testing.assert_array_equal(got.context_ids, want.context_ids)
        np.testing.assert_array_equal(got.restarts, want.restarts)
        np.testing.assert_array_equal(got.skipped, want.skipped)
        if return_mu:
            np.testing.assert_array_equal(got.mu, want.mu)


@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40))
def test_skip_zero_is_reset(bank, seed, T):
    """max_skips=0 restarts at once: the same sets, restarts and beliefs as on_empty="reset"."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=0.3, policy=policy)
    a = cf.ContextFilter(bank, on_empty="skip", max_skips=0).run(zs, policy)
    b = cf.ContextFilter(bank, on_empty="reset").run(zs, policy)
    assert a.contexts() == b.contexts()
    np.testing.assert_array_equal(a.restarts, b.restarts)
    assert a.skipped.size == 0
    np.testing.assert_allclose(a.mu, b.mu, rtol=1e-12, atol=1e-300)


def _outlier_path(system, rng, mode, sigma, obs_noise=None, n_clean=20, n_after=10, size=4.0):
    """A path of ``mode`` (no early stop), observation ``n_clean`` moved ``size × sigma`` in every coordinate."""
    mdl = system.bank.models[mode]
    while True:
        y = mdl.sample(mdl.domain.sample(rng=rng), n_clean + n_after, rng)
        if y.shape[0] == n_clean + n_after + 1:
            break
    z = y if obs_noise is None else y + obs_noise.sample(y.shape[0], rng)
    z[n_clean] += size * sigma * np.sign(rng.uniform(-1, 1, size=z.shape[1]))
    return z


@pytest.mark.parametrize("noisy", [False, True])
def test_one_outlier_keeps_the_evidence(noisy):
    """One observation 4σ off (bound 3σ) after 20 clean ones: under "skip" the true model keeps a belief >= 0.9."""
    system = figure1()
    rng = np.random.default_rng(11)
    obs = cf.BoxTruncatedGaussian([0.0075] * 2, [0.0225] * 2) if noisy else None
    sigma = 0.0075 if noisy else 0.015
    worst = 1.0
    for i in range(18):
        mode = i % 9
        z = _outlier_path(system, rng, mode, sigma, obs)
        policy = int(system.bank.policy_of[mode])
        res = cf.ContextFilter(system.bank, on_empty="skip", obs_noise=obs).run(z, policy)
        assert res.restarts.size == 0
        assert mode in res.contexts()[-1]
        worst = min(worst, float(res.mu[-1, mode]), float(res.mu[21, mode]))
    assert worst >= 0.9


def test_restart_after_max_skips_and_carry():
    """A real switch (not an outlier): after max_skips skips the filter restarts; carry keeps the evidence."""
    system = figure1(max_steps=30)
    rng = np.random.default_rng(3)
    a = system.sample_trial(0, rng, mode=0, max_steps=15).observations
    b = system.sample_trial(0, rng, mode=2, max_steps=15).observations
    z = np.vstack([a, b])
    res = cf.ContextFilter(system.bank, on_empty="skip", max_skips=2).run(z, 0)
    assert res.restarts.size >= 1
    assert res.skipped.size >= 1
    assert np.argmax(res.mu[-1]) == 2
    carried = cf.ContextFilter(system.bank, on_empty="skip", max_skips=2, carry=0.5).run(z, 0)
    assert carried.contexts()[:int(res.restarts[0])] == res.contexts()[:int(res.restarts[0])]
    r = int(carried.restarts[0])
    assert carried.contexts()[r] == res.contexts()[r]          # the set after a restart does not depend on carry
    assert carried.mu[r, 0] > res.mu[r, 0]                     # the evidence for mode 0 is carried


def test_options_are_validated():
    bank = figure1().bank
    with pytest.raises(cf.ValidationError, match="on_empty"):
        cf.ContextFilter(bank, on_empty="ignore")
    with pytest.raises(cf.ValidationError, match="max_skips"):
        cf.ContextFilter(bank, on_empty="skip", max_skips=-1)
    with pytest.raises(cf.ValidationError, match="carry"):
        cf.ContextFilter(bank, on_empty="skip", carry=1.0)
    with pytest.raises(cf.ValidationError, match="carry"):
        cf.ContextFilter(bank, on_empty="keep", carry=0.5)
    with pytest.raises(cf.ParameterTypeError, match="carry"):
        cf.ContextFilter(bank, on_empty="skip", carry="a lot")
    with pytest.raises(cf.ValidationError, match="carry"):
        cf.filter_batch(bank, [np.zeros((3, 2))], 0, on_empty="raise", carry=0.1)


def test_skip_symbol_paths_do_not_underflow():
    """A k-step path of probability 1e-400 across a skipped outlier is possible: accepted, with its
    exact log-likelihood (it used to be built as P^k in linear space: 0, so the symbol was skipped)."""
    for eps in (1e-200, 1e-160):
        P = np.zeros((4, 4))
        P[0, 1], P[0, 3], P[1, 2], P[1, 3] = eps, 1 - eps, eps, 1 - eps
        P[2, 2] = P[3, 3] = 1.0
        r = cf.ContextFilter(cf.ModelBank([cf.MarkovModel(P, [0, 1, 2, 3])]), on_empty="skip").run([0, 0, 2], 0)
        assert r.skipped.tolist() == [1]
        np.testing.assert_allclose(r.log_likelihoods[2], 2 * np.log(eps), rtol=1e-15)


def test_predict_after_skip_on_a_large_alphabet():
    """predict() after a skip propagates the sparse rows (no dense S x S matrix)."""
    from scipy import sparse
    S = 5000
    P = sparse.coo_array(([.5, .5, 1, 1], ([0, 0, 1, 4999], [1, 4999, 0, 0])), shape=(S, S))
    f = cf.ContextFilter(cf.ModelBank([cf.MarkovModel(P, [0, 1, 4999])]), on_empty="skip")
    f.reset(0, 0)
    f.update(1)
    f.update(1)                                   # 1 -> 1 is impossible: skipped
    assert f.skipped
    p = f.predict().mean                          # two steps after 1: 1 -> 0 -> {1, 4999}
    assert np.flatnonzero(p).tolist() == [1, 4999] and p[1] == p[4999] == 0.5


def test_max_skips_is_bounded():
    b = cf.ModelBank([cf.LinearPhaseModel([[.5]], [0.], cf.UniformNoise([1.]), cf.Box([-10.], [10.]))])
    with pytest.raises(cf.ValidationError, match="'max_skips' parameter of ContextFilter must be <= 64"):
        cf.ContextFilter(b, on_empty="skip", max_skips=1000)
    assert cf.filter_batch(b, [[[0.0], None, [0.1]]], 0)[0].contexts() == [frozenset({0})] * 3


def test_carry_restart_with_priors_near_the_float_limit():
    """Review 10 #1: the policy's prior sum overflowed to inf, so a carried restart ruled out every
    model without belief before it (context {0} instead of {0, 1})."""
    ms = [cf.LinearPhaseModel([[1.0]], [0.0], cf.UniformNoise([0.1]), cf.Box([-1.0], [1.0])),
          cf.LinearPhaseModel([[1.0]], [0.5], cf.UniformNoise([0.1]), cf.Box([-1.0], [1.0]))]
    z = np.array([[0.0], [0.0], [0.9], [0.9]])        # step 2 empties the set: a restart
    unit = cf.ContextFilter(cf.ModelBank(ms, [1.0, 1.0]), on_empty="reset", carry=0.5).run(z, 0)
    for kw in (dict(on_empty="reset", carry=0.5), dict(on_empty="skip", max_skips=0, carry=0.5)):
        bank = cf.ModelBank(ms, [1e308, 1e308])
        res = cf.ContextFilter(bank, **kw).run(z, 0)
        assert [sorted(c) for c in res.contexts()] == [sorted(c) for c in unit.contexts()]
        assert sorted(res.contexts()[2]) == [0, 1]
        np.testing.assert_allclose(res.mu, unit.mu, rtol=1e-12, atol=0)
        batch = cf.filter_batch(bank, [z], 0, **kw)[0]
        np.testing.assert_array_equal(batch.mu, res.mu)
        _check_against_reference(bank, z, 0, kw["on_empty"], kw.get("max_skips", 0), 0.5)


def test_skip_with_an_unstable_model_names_max_skips():
    """Review 10 #3: A^k of an unstable model overflowed inside the k-step banks — a RuntimeWarning, then an
    error about a 'std' the user never gave.  Now: a ValidationError naming the model and max_skips."""
    for noise in (cf.UniformNoise([0.1]), cf.TruncatedGaussian([[0.01]], 3.0)):
        bank = cf.ModelBank([cf.LinearPhaseModel([[1e6]], [0.0], noise, cf.Box([-1.0], [1.0])),
                             cf.LinearPhaseModel([[0.5]], [0.0], noise, cf.Box([-1.0], [1.0]))])
        with pytest.raises(cf.ValidationError, match=r"model 0 .*max_skips"):
            cf.ContextFilter(bank, on_empty="skip", max_skips=64)
        res = cf.ContextFilter(bank, on_empty="skip", max_skips=2).run(np.array([[0.1], [0.05], [0.9], [0.0125]]), 0)
        assert [sorted(c) for c in res.contexts()] == [[0, 1], [1], [1], [1]]


def test_markov_k_step_tables_are_the_successive_products():
    """Review 10 #4: the k-step symbol tables were each recomputed from scratch (O(max_skips²) products);
    each is now the previous one times one step — the same bits as the direct products."""
    from ctxfilter import filter as F
    rng = np.random.default_rng(3)
    P = rng.random((6, 6, 2))
    P[rng.random(P.shape) < 0.4] = 0.0
    P[:, 0, :] += 1e-3
    P /= P.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        logT = np.log(P)
    powers = F._markov_steps(logT, 5)
    assert len(powers) == 4
    for j, got in enumerate(powers):
        for k in range(2):
            acc = logT[:, :, k]
            for _ in range(j + 1):
                acc = F._log_matmul(acc, logT[:, :, k])
            np.testing.assert_array_equal(got[:, :, k], acc)
    assert F._markov_steps(logT, 1) == []


def test_k_step_tables_are_released_with_their_bank():
    """Review 10 #16: an lru_cache kept up to 16 banks' k-step tables alive for the life of the process."""
    import gc
    import weakref
    from ctxfilter import filter as F
    P = np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.3, 0.0, 0.7]])
    bank = cf.ModelBank([cf.MarkovModel(P, [0, 1, 2]), cf.MarkovModel(P.T / P.T.sum(1, keepdims=True), [0, 1, 2])])
    a = F._step_banks(bank, None, 3)
    b = F._step_banks(bank, None, 3)
    assert a[1] is b[1] and a[0][0] is bank            # cached, and the bank comes back as itself
    res = cf.ContextFilter(bank, on_empty="skip", max_skips=3).run([0, 1, 2, 0], 0)
    assert res.contexts()[0] == frozenset({0, 1})
    ref = weakref.ref(bank)
    del a, b, bank, res
    gc.collect()
    assert ref() is None
