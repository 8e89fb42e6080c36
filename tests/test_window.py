"""The windowed context (``filter_batch(..., window=W)``) against a brute-force reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import window_run_exact, windowed_context
from strategies import banks, trajectory

import ctxfilter as cf
from ctxfilter import _window
from ctxfilter.systems import figure1

EPS = np.finfo(float).eps
# banks with and without step-scaled noise (LinearPhaseModel(step_scale=κ): the window path scores
# transitions with the filter's stage-1 kernel, linear_loglik, which applies it)
any_banks = st.booleans().flatmap(lambda scaled: banks(scaled=scaled))


@settings(max_examples=40, deadline=None)
@given(bank=any_banks, seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 30), window=st.integers(1, 6),
       return_mu=st.booleans())
def test_windowed_context_matches_brute_force(bank, seed, T, window, return_mu):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_jump=0.3, policy=policy)
    got = cf.filter_batch(bank, [zs], policy, window=window, return_mu=return_mu)[0]
    sets, logs, jlens = windowed_context(bank, zs, policy, window)
    assert got.contexts() == sets
    # the final log beliefs: finite exactly on the final set, and normalised
    assert frozenset(np.flatnonzero(np.isfinite(got.final_log_mu)).tolist()) == sets[-1]
    if sets[-1]:
        np.testing.assert_allclose(np.exp(got.final_log_mu).sum(), 1.0, rtol=1e-12)
        np.testing.assert_allclose(got.final_log_mu[sorted(sets[-1])], logs[-1][sorted(sets[-1])], rtol=1e-9,
                                   atol=1e-9)
    if return_mu:
        want = np.exp(logs)
        np.testing.assert_allclose(got.mu, want, rtol=1e-9, atol=1e-12)
        assert np.array_equal(got.mu > 0, want > 0)
    else:
        assert got.mu is None and got.log_likelihoods is None
    # a restart is an observed step whose window had to shrink
    observed = [t for t, j in enumerate(jlens) if j is not None]
    want_rs = [t for i, t in enumerate(observed) if jlens[t] < min(window, i)]
    assert got.restarts.tolist() == want_rs


@settings(max_examples=20, deadline=None)
@given(bank=banks(), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 25))
def test_a_window_longer_than_the_trajectory_is_the_since_reset_context_while_the_set_never_empties(bank, seed, T):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=0.0, p_jump=0.0, policy=policy)
    since = cf.ContextFilter(bank, on_empty="keep").run(zs, policy)
    if any(len(c) == 0 for c in since.contexts()):
        return
    win = cf.filter_batch(bank, [zs], policy, window=T + 5)[0]
    assert win.contexts() == since.contexts()
    np.testing.assert_allclose(win.mu, since.mu, rtol=1e-9, atol=1e-12)
    assert win.restarts.size == 0


def test_window_one_forgets_what_happened_before():
    system = figure1()
    trial = system.sample_trial(policy=0, rng=3)
    zs = trial.observations
    one = cf.filter_batch(system.bank, [zs], 0, window=1)[0]
    ll = system.bank.transition_loglik(zs)
    pol = set(system.bank.indices(0).tolist())
    checked = 0
    for t in range(1, len(zs)):
        explain = frozenset(k for k in pol if np.isfinite(ll[t - 1, k]))
        if explain:
            assert one.contexts()[t] == explain
            checked += 1
    assert checked > 0
    # every model consistent since the reset is consistent with the last transition
    since = cf.ContextFilter(system.bank).run(zs, 0)
    assert all(a <= b for a, b in zip(since.contexts(), one.contexts()))


def test_window_must_be_a_positive_integer():
    system = figure1()
    zs = system.sample_trial(policy=0, rng=1).observations
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(cf.CtxfilterError, match="window"):
            cf.filter_batch(system.bank, [zs], 0, window=bad)


# ----------------------------------------------------------------------------- the streaming windowed filter

def _stream(f, zs, policy):
    """reset + update through a trajectory: per step the set, log beliefs, log-likelihood, changed, restarted."""
    out = []
    for t, z in enumerate(zs):
        f.reset(policy, z) if t == 0 else f.update(z)
        out.append((f.context, f.log_mu.copy(), f.log_likelihood, f.changed, f.restarted, f.context_id, f.mu.copy()))
    return out


@settings(max_examples=40, deadline=None)
@given(bank=any_banks, seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 60),
       window=st.one_of(st.integers(1, 6), st.integers(17, 40), st.just(10 ** 12)),
       p_missing=st.sampled_from([0.0, 0.2]))
def test_streaming_windowed_filter_equals_filter_batch_and_brute_force(bank, seed, T, window, p_missing):
    """``ContextFilter(bank, window=W)``, fed one observation at a time, gives ``filter_batch(window=W)``'s
    sets, ids, beliefs, log-likelihoods and restarts and the brute-force reference's sets and beliefs —
    windows longer than the trajectory (the ring of the last W transitions grows with the points seen,
    so W = 10**12 costs no memory), missing observations and shrunk windows (restarts) included."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=p_missing, p_jump=0.3, policy=policy)
    registry = cf.ContextRegistry()
    want = cf.filter_batch(bank, [zs], policy, window=window, registry=registry)[0]
    f = cf.ContextFilter(bank, window=window, registry=registry)
    got = _stream(f, zs, policy)
    sets, logs, _ = windowed_context(bank, zs, policy, window)
    assert [g[0] for g in got] == want.contexts() == sets
    assert [g[5] for g in got] == want.context_ids.tolist()
    # the same kernel operations in the same order: the same bits as the batch
    # (review 10 #8: the batch took numpy's exp, the streaming filter the kernels')
    np.testing.assert_array_equal(np.array([g[6] for g in got]), want.mu)
    np.testing.assert_allclose(np.exp(np.array([g[1] for g in got])), np.exp(logs), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.array([g[2] for g in got]), want.log_likelihoods)   # the reset's 0 too
    assert [t for t, g in enumerate(got) if g[4]] == want.restarts.tolist()
    changed = [t for t, g in enumerate(got) if g[3] and t > 0]
    assert changed == want.change_points.tolist()
    # run() gives filter_batch's result and leaves the filter where the updates left it
    g = cf.ContextFilter(bank, window=window, registry=registry)
    res = g.run(zs, policy, return_mu=bool(seed % 2))
    assert res.context_ids.tolist() == want.context_ids.tolist()
    assert np.array_equal(g.log_mu, f.log_mu) and g.context == f.context
    assert (g.log_likelihood, g.changed, g.restarted) == (got[-1][2], got[-1][3], got[-1][4]) or T == 1
    # both continue alike
    z_next = trajectory(bank, rng, 2, p_missing=0.0, p_jump=0.3, policy=policy)[1]
    f.update(z_next)
    g.update(z_next)
    assert np.array_equal(g.log_mu, f.log_mu) and g.log_likelihood == f.log_likelihood


def test_windowed_filter_default_is_the_since_reset_filter():
    system = figure1()
    zs = system.sample_trial(policy=0, rng=5).observations
    plain = cf.ContextFilter(system.bank)
    assert plain.window is None
    a = plain.run(zs, 0)
    b = cf.ContextFilter(system.bank, window=None).run(zs, 0)
    assert a.context_ids.tolist() == b.context_ids.tolist()
    np.testing.assert_array_equal(a.mu, b.mu)


def test_windowed_filter_on_empty_raise_refuses_an_observation_no_domain_holds_and_changes_nothing():
    system = figure1()
    bank = system.bank
    zs = system.sample_trial(policy=0, rng=3).observations
    far = np.full(bank.dim, 1e6)
    f = cf.ContextFilter(bank, on_empty="raise", window=2)
    with pytest.raises(cf.EmptyContextError):
        f.reset(0, far)
    assert f.policy is None
    f.reset(0, zs[0])
    f.update(zs[1])
    before = (f.context, f.log_mu.copy(), f.log_likelihood)
    with pytest.raises(cf.EmptyContextError):
        f.update(far)
    assert f.context == before[0] and np.array_equal(f.log_mu, before[1])
    with pytest.raises(cf.EmptyContextError):
        f.reset(0, far)    # a refused reset changes nothing either
    assert f.context == before[0] and np.array_equal(f.log_mu, before[1]) and f.policy == 0
    f.update(zs[2])        # continues as if the refused observations had never come
    g = cf.ContextFilter(bank, window=2)
    g.run(np.asarray(zs[:3]), 0)
    assert np.array_equal(f.log_mu, g.log_mu)
    with pytest.raises(cf.EmptyContextError) as exc:
        f.run(np.vstack([zs[:4], far[None, :]]), 0)
    assert exc.value.step == 4
    assert np.array_equal(f.log_mu, g.log_mu)
    # under "reset" the same observation empties the set, and the next one starts over from the domains
    h = cf.ContextFilter(bank, window=2)
    h.reset(0, zs[0])
    h.update(far)
    assert h.context == frozenset() and h.log_likelihood == -np.inf
    h.update(zs[1])
    assert h.restarted and h.context == frozenset(k for k in bank.indices(0).tolist()
                                                   if bank.models[k].domain.contains(zs[1]))


def test_windowed_filter_refuses_options_it_cannot_honour():
    system = figure1()
    for kw in ({"on_empty": "keep"}, {"on_empty": "skip"}, {"carry": 0.5}):
        with pytest.raises(cf.ValidationError, match="window"):
            cf.ContextFilter(system.bank, window=3, **kw)
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(cf.CtxfilterError, match="window"):
            cf.ContextFilter(system.bank, window=bad)


# ----------------------------------------------------------------------------- O(n) steps, exact-sum twin

def _stage1(bank, zs):
    """The kernel's inputs for the observed points of ``zs``: L, D, log prior."""
    zs = np.asarray(zs, dtype=float)
    seen = zs[~np.isnan(zs.reshape(len(zs), -1)).any(axis=1)]
    if bank.kind == "markov":
        seen = seen.astype(int)
    return bank.transition_loglik(seen), bank.domain_membership(seen), np.array(bank.packed.log_prior)


def _check_against_exact(got_log_b, L, D, log_prior, pmask, window):
    """The kernel's log beliefs vs the exact-sum twin: same sets, errors of a few units of eps of the row's
    largest un-normalised log belief (a drifting running sum would err by eps times the run's whole sum)."""
    want, v, jlen, _ = window_run_exact(L, D, log_prior, pmask, window)
    assert np.array_equal(np.isfinite(got_log_b), np.isfinite(want))
    fin = np.isfinite(want)
    scale = np.max(np.where(np.isfinite(v), np.abs(v), 0.0), axis=1) + np.max(np.abs(log_prior[np.isfinite(log_prior)])) + 1
    err = np.where(fin, np.abs(got_log_b - np.where(fin, want, 0.0)), 0.0).max(axis=1) / (EPS * scale)
    return float(err.max(initial=0.0)), jlen


@settings(max_examples=40, deadline=None)
@given(bank=any_banks, seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40),
       window=st.one_of(st.integers(1, 6), st.integers(17, 45), st.just(10 ** 12)))
def test_window_kernel_equals_its_exact_sum_twin_and_the_twin_the_brute_force_reference(bank, seed, T, window):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = trajectory(bank, rng, T, p_missing=0.0, p_jump=0.3, policy=policy)
    L, D, lp = _stage1(bank, zs)
    pmask = np.array([m.policy == policy for m in bank.models])
    got = cf.filter_batch(bank, [zs], policy, window=window)[0]
    want, _, jlen, ll = window_run_exact(L, D, lp, pmask, window)
    # the twin is the brute-force reference
    sets, logs, jlens = windowed_context(bank, zs, policy, window)
    assert [frozenset(np.flatnonzero(np.isfinite(r)).tolist()) for r in want] == sets
    assert jlen.tolist() == jlens
    np.testing.assert_allclose(np.exp(want), np.exp(logs), rtol=1e-9, atol=1e-12)
    # the kernel is the twin: sets, windows, beliefs to a few eps, log-likelihoods
    lb = np.empty((T, len(bank)))
    jl = np.empty(T, dtype=np.int64)
    kll = np.empty(T)
    run = np.zeros(len(bank), dtype=np.int64)
    ring = np.zeros((_window.ring_rows(window, T), 2, len(bank)))
    _window.window_run(L, D, lp, pmask, window, lb, jl, kll, run, ring)
    err, _ = _check_against_exact(lb, L, D, lp, pmask, window)
    assert err <= 16
    assert jl.tolist() == jlen.tolist()
    np.testing.assert_allclose(kll, ll, rtol=1e-12, atol=1e-12)
    assert np.array_equal(np.isfinite(lb), got.mu > 0)


def _long_case(T, seed):
    """A long 1-D trajectory of 4 models with runs of all lengths: two wide models that explain every
    transition between two jumps (runs of 0.55 T: their running sums grow to ~0.3 T), two narrow ones (one
    step-scaled) that lose and regain the data as the regime switches every 500 points; the jumps (at 0.2 T
    and 0.75 T, outside every domain) empty the set."""
    rng = np.random.default_rng(seed)
    models = [cf.LinearPhaseModel([[0.9]], [0.0], cf.TruncatedGaussian([[1.0]], 50.0), cf.Box([-1e3], [1e3])),
              cf.LinearPhaseModel([[0.8]], [0.1], cf.TruncatedGaussian([[2.0]], 50.0), cf.Box([-1e3], [1e3])),
              cf.LinearPhaseModel([[0.9]], [0.0], cf.BoxTruncatedGaussian([0.05], [0.15]), cf.Box([-50.0], [50.0])),
              cf.LinearPhaseModel([[0.5]], [0.0], cf.UniformNoise([0.1]), cf.Box([-50.0], [50.0]), step_scale=0.5)]
    bank = cf.ModelBank(models, priors=[0.1, 0.2, 0.3, 0.4])
    z = np.zeros((T, 1))
    a = 0.9
    for t in range(1, T):
        if t % 500 == 0:
            a = 0.5 if a == 0.9 else 0.9
        z[t] = a * z[t - 1] + rng.uniform(-0.05, 0.05)
        if t in (T // 5, 3 * T // 4):
            z[t] = 1e4          # outside every domain: the set empties, the next point starts over
    return bank, z


@pytest.mark.parametrize("window", [50, 10 ** 12])
def test_long_trajectories_do_not_drift_and_stream_run_and_batch_agree_bit_for_bit(window):
    """T = 20,000: the kernel's beliefs stay within 16 eps (of the row's scale) of exact sums — measured worst
    case: a few eps (benchmarks/window_cost.py) — while the wide models' running sums reach ~10^4; streaming
    update(), run() and filter_batch give the same bits."""
    T = 20_000
    bank, z = _long_case(T, seed=7)
    pmask = np.ones(len(bank), dtype=bool)
    res = cf.filter_batch(bank, [z], 0, window=window)[0]
    assert res.restarts.size > 5                # the window shrank (and the set emptied) on the way
    L, D, lp = _stage1(bank, z)
    f = cf.ContextFilter(bank, window=window)
    stream = np.empty((T, len(bank)))
    mu = np.empty((T, len(bank)))
    ll = np.empty(T)
    for t in range(T):
        f.reset(0, z[t]) if t == 0 else f.update(z[t])
        stream[t] = f.log_mu
        mu[t] = f.mu
        ll[t] = f.log_likelihood
    err, _ = _check_against_exact(stream, L, D, lp, pmask, window)
    assert err <= 16
    np.testing.assert_array_equal(mu, res.mu)
    np.testing.assert_array_equal(ll, res.log_likelihoods)
    g = cf.ContextFilter(bank, window=window)
    r2 = g.run(z, 0)
    np.testing.assert_array_equal(r2.mu, res.mu)
    assert np.array_equal(g.log_mu, f.log_mu) and g.log_likelihood == f.log_likelihood
    for zn in ([0.01], [0.02], [1e4], [0.0]):   # and they go on alike (the ring full, or still growing)
        f.update(zn)
        g.update(zn)
        assert np.array_equal(g.log_mu, f.log_mu) and g.log_likelihood == f.log_likelihood
    assert g._win.ring.shape[0] <= min(window + 1, 2 * T)


@settings(max_examples=25, deadline=None)
@given(bank=any_banks, seed=st.integers(0, 2 ** 32 - 1),
       window=st.one_of(st.integers(1, 6), st.integers(17, 40), st.just(10 ** 12)))
def test_streaming_with_resets_is_filter_batch_on_each_segment_and_run_continues_from_any_state(bank, seed, window):
    """Resets in the middle of a stream (the ring kept, its rows stale) and run() on a filter that has a state:
    each segment gives filter_batch's bits on that segment."""
    rng = np.random.default_rng(seed)
    f = cf.ContextFilter(bank, window=window)
    g = cf.ContextFilter(bank, window=window)
    for _seg in range(3):
        policy = int(rng.choice(bank.policies))
        T = int(rng.integers(1, 45))
        zs = trajectory(bank, rng, T, p_missing=0.1, p_jump=0.3, policy=policy)
        want = cf.filter_batch(bank, [zs], policy, window=window)[0]
        got = _stream(f, zs, policy)
        np.testing.assert_array_equal(np.array([x[6] for x in got]), want.mu)
        np.testing.assert_array_equal(np.array([x[2] for x in got]), want.log_likelihoods)
        res = g.run(zs, policy)
        np.testing.assert_array_equal(res.mu, want.mu)
        assert np.array_equal(g.log_mu, f.log_mu) and g.context == f.context
        assert (g.changed, g.restarted, g.log_likelihood) == (f.changed, f.restarted, f.log_likelihood) or T == 1


class _CountingRing:
    """An array stand-in that counts element reads and writes (for the kernels' pure-Python versions)."""

    def __init__(self, a):
        self.a = a
        self.shape = a.shape
        self.reads = self.writes = 0

    def __getitem__(self, i):
        self.reads += 1
        return self.a[i]

    def __setitem__(self, i, v):
        self.writes += 1
        self.a[i] = v


@pytest.mark.parametrize("window", [3, 10 ** 12])
def test_a_window_step_reads_and_writes_o_n_ring_elements_whatever_the_points_seen(window):
    """Work count, not wall-clock: the step (window_step's Python version, the same code numba compiles) reads
    at most 4 ring elements per model (the previous running sum's hi, lo; the window start's hi, lo) and the
    commit writes 2 — at point 300 as at point 3 (a step that re-summed the window would read ~t n)."""
    rng = np.random.default_rng(1)
    n, T = 3, 300
    L = rng.normal(size=(T - 1, n))
    L[rng.uniform(size=L.shape) < 0.02] = -np.inf     # runs break now and then
    D = np.ones((T, n), dtype=bool)
    lp = np.log(np.full(n, 1.0 / n))
    pmask = np.ones(n, dtype=bool)
    step, commit = _window.window_step.py_func, _window.window_commit.py_func
    ring = _CountingRing(np.zeros((_window.ring_rows(window, T), 2, n)))
    run = np.zeros(n, dtype=np.int64)
    run_new = np.zeros(n, dtype=np.int64)
    row = np.zeros((2, n))
    lb = np.zeros((T, n))
    worst = 0
    for t in range(T):
        ring.reads = ring.writes = 0
        step(np.zeros(n) if t == 0 else L[t - 1], D[t], lp, pmask, window, t, run, ring, lb[max(t - 1, 0)], lb[t],
             run_new, row)
        commit(t, run, ring, run_new, row)
        worst = max(worst, ring.reads + ring.writes)
        assert ring.reads <= 4 * n and ring.writes <= 2 * n
    assert worst >= 4                                 # (the counter counts)
    err, _ = _check_against_exact(lb, L, D, lp, pmask, window)
    assert err <= 16                                  # and the Python version computes the same beliefs


def test_streaming_updates_never_copy_the_ring_and_run_never_replays(monkeypatch):
    """Streaming: the ring is the same array from update to update except when it doubles, so the rows copied
    stay below twice the points seen (a copy per update would copy ~t^2 / 2); memory is min(W + 1, 2 t) rows.
    run(): the final state is the kernel's own — WindowState.observe is never called (a replay would)."""
    bank, z = _long_case(3000, seed=3)
    for window in (10, 10 ** 12):
        f = cf.ContextFilter(bank, window=window)
        f.reset(0, z[0])
        regrown = 0
        for t in range(1, len(z)):
            before = f._win.ring
            f.update(z[t])
            if f._win.ring is not before:
                regrown += 1
                assert f._win.ring.shape[0] == min(window + 1, 2 * before.shape[0])
        assert f._win.grown_rows <= 2 * len(z) and regrown <= np.log2(len(z))
        assert f._win.ring.shape[0] <= min(window + 1, 2 * len(z))
        calls = []
        real = _window.WindowState.observe
        monkeypatch.setattr(_window.WindowState, "observe", lambda self, *a: calls.append(1) or real(self, *a))
        g = cf.ContextFilter(bank, window=window)
        g.run(z, 0)
        assert calls == [] and np.array_equal(g.log_mu, f.log_mu)
        assert g._win.ring.shape[0] == min(window + 1, len(z))
        g.update(z[5])
        f.update(z[5])
        assert len(calls) == 2 and np.array_equal(g.log_mu, f.log_mu)
        monkeypatch.undo()


def test_a_running_sum_beyond_float64s_range_rules_the_model_out_instead_of_giving_nan():
    """Log-densities near -1e308 per step: model 0's running sum overflows after two steps (its window's sum
    would too, with W = 10**12); the kernel rules it out (-inf), the other model keeps a normalised belief."""
    T, n = 6, 2
    L = np.zeros((T - 1, n))
    L[:, 0] = -1e308
    L[:, 1] = -1.0
    D = np.ones((T, n), dtype=bool)
    lp = np.log([0.5, 0.5])
    lb = np.empty((T, n))
    jl = np.empty(T, dtype=np.int64)
    ll = np.empty(T)
    _window.window_run(L, D, lp, np.ones(n, dtype=bool), 10 ** 12, lb, jl, ll, np.zeros(n, dtype=np.int64),
                       np.zeros((T, 2, n)))
    assert not np.isnan(lb).any() and not np.isnan(ll).any()
    assert np.all(lb[3:, 0] == -np.inf) and np.all(lb[1:, 1] == 0.0)
