"""on_empty="skip" / carry: the fast path (``run_skip_dense``, ``_skip_dense_core``) gives the general path's results.

``ContextFilter.run`` on a phase-space trajectory with nothing missing and ``filter_batch``'s
skip chunks go through one loop of their own (double-buffered beliefs, the fused update of the
``(run + 1)``-step models, run_plane's normalisation leaf).  Every result field, the final state
and the kernel's raw outputs must be those of the general kernel (``run_skip``) bit for bit, on
random banks of every kind of domain and noise, with and without observation noise, with
outliers injected (skips at the start, runs of skips up to ``max_skips`` and past it: restarts,
restarts carrying evidence, empty sets); and agree with the NumPy reference twin
(``ReferenceSkipFilter``).  Trajectories with missing rows take the general path (run()) or
mix the two paths in one batch.
"""

import copy

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import banks, random_linear_model, trajectory
from test_skip import _check_against_reference

import ctxfilter as cf
from ctxfilter import _kernels as K
from ctxfilter.filter import MAX_SKIPS
from ctxfilter.systems import figure1, switched4d

# (on_empty, max_skips, carry)
OPTIONS = st.sampled_from([("skip", 0, 0.0), ("skip", 1, 0.0), ("skip", 2, 0.0), ("skip", 3, 0.4),
                           ("skip", 5, 0.9), ("skip", MAX_SKIPS, 0.0), ("reset", 0, 0.5)])


def _fields(res):
    return (res.policy, res.context_ids.tolist(), res.context_sets, None if res.mu is None else res.mu.tobytes(),
            res.change_points.tolist(), res.restarts.tolist(),
            None if res.log_likelihoods is None else res.log_likelihoods.tobytes(),
            np.float64(res.log_likelihood).tobytes(), res.final_log_mu.tobytes(), res.skipped.tolist(),
            res.context_ids.dtype, res.restarts.dtype, res.skipped.dtype, res.change_points.dtype)


def _state(f):
    return (f._log_b.tobytes(), f._zprev.tobytes(), f._words.tobytes(), f._has_prev, f._sstate.tolist(), f.policy,
            f.changed, f.restarted, f.skipped, np.float64(f.log_likelihood).tobytes(), f.context)


def _with_outliers(bank, rng, T, policy, p_out):
    """A trajectory of the policy (no gaps) with runs of 1 .. 4 far-away points put in (at step 1 too)."""
    zs = trajectory(bank, rng, T, p_missing=0.0, p_jump=0.1, policy=policy)
    t = 1 if rng.uniform() < 0.5 else int(rng.integers(1, T + 1))
    while t < T:
        if rng.uniform() < p_out:
            k = int(rng.integers(1, 5))
            zs[t:t + k] = rng.uniform(-30.0, 30.0, size=zs[t:t + k].shape)
            t += k
        t += int(rng.integers(1, 6))
    return zs


def _filters(bank, opts, obs_noise, **kw):
    on_empty, max_skips, carry = opts
    try:
        return [cf.ContextFilter(bank, on_empty=on_empty, max_skips=max_skips, carry=carry, obs_noise=obs_noise, **kw)
                for _ in range(2)]
    except cf.ValidationError:       # an unstable model (k-step bound overflows) or step-scaled noise with skips
        assume(False)


def _general(f, zs, policy, return_mu):
    return f.run(zs.tolist(), policy, return_mu=return_mu)     # a list: the general path (V.observations, run_skip)


def _same_as_general(bank, zs, policy, opts, obs_noise=None):
    fast, general = _filters(bank, opts, obs_noise)
    general.registry = fast.registry
    for mu in (True, False):
        want = _general(general, zs, policy, mu)
        got = fast.run(zs, policy, return_mu=mu)
        assert _fields(got) == _fields(want)
        assert _state(fast) == _state(general)
        for z in (zs[-1] + 0.01, np.full(zs.shape[1], 1e3), zs[-1]):      # update() continues from the same state
            fast.update(z)
            general.update(z)
            assert _state(fast) == _state(general)
    return got


def _noise(bank, rng):
    if rng.uniform() < 0.4:
        return None
    return cf.BoxTruncatedGaussian(np.full(bank.dim, 0.02), np.full(bank.dim, 0.06)) if rng.uniform() < 0.5 \
        else cf.UniformNoise(np.full(bank.dim, 0.05))


@given(bank=banks(kind="linear"), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40), opts=OPTIONS,
       p_out=st.sampled_from([0.0, 0.2, 0.6]))
def test_run_fast_path_is_the_general_path(bank, seed, T, opts, p_out):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = _with_outliers(bank, rng, T, policy, p_out)
    _same_as_general(bank, zs, policy, opts, _noise(bank, rng))


@given(bank=banks(kind="linear", dim=2), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 60), opts=OPTIONS,
       p_out=st.sampled_from([0.2, 0.6]))
def test_run_fast_path_on_the_phase_plane(bank, seed, T, opts, p_out):
    """d = 2: the written-out pass (polytope and ellipsoid domains after it)."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = _with_outliers(bank, rng, T, policy, p_out)
    _same_as_general(bank, zs, policy, opts, _noise(bank, rng))


@given(bank=banks(kind="linear", dim=2, scaled=True), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 40),
       carry=st.sampled_from([0.0, 0.5]))
def test_run_fast_path_with_step_scaled_noise(bank, seed, T, carry):
    """Step-scaled noise (max_skips 0): the d = 2 fast path's other pass (_linear_update_2d)."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = _with_outliers(bank, rng, T, policy, 0.3)
    _same_as_general(bank, zs, policy, ("skip", 0, carry))


def _raw_kernels(flt, zs, row, return_mu):
    """run_skip_dense's and run_skip's raw outputs on the same inputs (the kernels themselves)."""
    T, n, nw, dz = zs.shape[0], flt._n, flt._nw, flt._zprev.shape[0]
    pk = flt._pk
    pmask = pk.pmasks[row]
    S = K.pairwise_stack(T)
    fbuf = np.full((dz + 6) * n + dz + T + S, np.nan)
    ibuf = np.full(4 * T + 1 + 3 * S + (2 * T + n + 7) // 8, -7, dtype=np.int64)
    ubuf = np.zeros(T * nw + nw, dtype=np.uint64)
    mu = np.full((T, n), np.nan) if return_mu else np.empty((0, n))
    dense = K.skip_kernels_for(*flt._skip_kind)[0]
    icfg = np.concatenate([flt._cfg, flt._flags, [flt.max_skips]]).astype(np.int64)
    fcfg = np.concatenate([[float(flt.carry)], pk.log_prior])
    st_, at, nseg, hp, nr, total, ns, run, changed, rs_last, sk_last, ll_last = dense(icfg, fcfg, flt._Pk, pmask, zs,
                                                                                      return_mu, mu, fbuf, ibuf, ubuf)
    o = (dz + 5) * n + dz + T + S
    assert fbuf[o:o + n].tobytes() == fbuf[:n].tobytes()        # the filter's copy of the final beliefs
    seg = ibuf[:T]
    assert changed == (T > 1 and seg[-1] != seg[-2])
    assert (rs_last, sk_last) == (nr > 0 and ibuf[T + nr - 1] == T - 1, ns > 0 and ibuf[3 * T + ns] == T - 1)
    assert np.float64(ll_last).tobytes() == fbuf[n + dz + T - 1:n + dz + T].tobytes()
    got = dict(status=st_, nseg=nseg, has_prev=hp, run=run, log_b=fbuf[:n].tobytes(), zprev=fbuf[n:n + dz].tobytes(),
               ll=fbuf[n + dz:n + dz + T].tobytes(), seg=ibuf[:T].tolist(), restarts=ibuf[T:T + nr].tolist(),
               skipped=ibuf[3 * T + 1:3 * T + 1 + ns].tolist(), masks=ubuf[:nseg * nw].tobytes(),
               words=ubuf[T * nw:].tobytes(), mu=mu.tobytes(), total=np.float64(total).tobytes())
    log_b = np.empty(n)
    zprev = np.zeros(dz)
    words = np.zeros(nw, dtype=np.uint64)
    mu2 = np.full((T, n), np.nan) if return_mu else np.empty((0, n))
    seg = np.empty(T, dtype=np.int64)
    masks = np.empty((T, nw), dtype=np.uint64)
    ll = np.empty(T)
    rs = np.empty(T, dtype=np.bool_)
    sk = np.empty(T, dtype=np.bool_)
    sstate = np.array([0, flt.max_skips], dtype=np.int64)
    st2, _, nseg2, hp2 = K.run_skip(flt._cfg, flt._Pk, flt._flags, flt._logTk, pk.dom, pk.log_prior, pmask, zs,
                                    np.zeros(1, dtype=np.int64), np.zeros(T, dtype=np.bool_), log_b, zprev,
                                    np.zeros(1, dtype=np.int64), words, sstate, float(flt.carry), return_mu, mu2, seg,
                                    masks, ll, rs, sk)
    want = dict(status=st2, nseg=nseg2, has_prev=hp2, run=sstate[K.S_RUN], log_b=log_b.tobytes(),
                zprev=zprev.tobytes(), ll=ll.tobytes(), seg=seg.tolist(), restarts=np.flatnonzero(rs).tolist(),
                skipped=np.flatnonzero(sk).tolist(), masks=masks[:nseg2].tobytes(), words=words.tobytes(),
                mu=mu2.tobytes(), total=np.float64(np.add.reduceat(ll, [0])[0]).tobytes())
    return got, want


@given(bank=banks(kind="linear"), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 50), opts=OPTIONS,
       return_mu=st.booleans())
def test_kernel_against_the_general_kernel(bank, seed, T, opts, return_mu):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = _with_outliers(bank, rng, T, policy, 0.4)
    flt = _filters(bank, opts, _noise(bank, rng))[0]
    got, want = _raw_kernels(flt, zs, bank.policy_row(policy), return_mu)
    assert got == want


@given(bank=banks(kind="linear", dim=2), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 40),
       opts=OPTIONS.filter(lambda o: o[1] < MAX_SKIPS))
def test_fast_path_against_the_reference_twin(bank, seed, T, opts):
    """The NumPy twin (no observation noise): sets, beliefs, log-likelihoods, restarts and skips."""
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = _with_outliers(bank, rng, T, policy, 0.4)
    _filters(bank, opts, None)           # (a bank the options refuse is not a case: assume(False))
    _check_against_reference(bank, zs, policy, *opts)     # test_skip's comparison (a float64 array: the fast path)


@given(bank=banks(kind="linear"), seed=st.integers(0, 2 ** 32 - 1), n_traj=st.integers(1, 6), opts=OPTIONS,
       return_mu=st.booleans(), p_missing=st.sampled_from([0.0, 0.0, 0.15]))
def test_filter_batch_is_the_general_path(bank, seed, n_traj, opts, return_mu, p_missing):
    """filter_batch's skip chunks (the fast core, or run_skip for a trajectory with gaps) against run()'s general path."""
    rng = np.random.default_rng(seed)
    pols = [int(rng.choice(bank.policies)) for _ in range(n_traj)]
    trajs = []
    for p in pols:
        z = _with_outliers(bank, rng, int(rng.integers(1, 30)), p, 0.4)
        z[rng.uniform(size=z.shape[0]) < p_missing] = np.nan
        trajs.append(z)
    obs = _noise(bank, rng)
    general = _filters(bank, opts, obs)[0]
    on_empty, max_skips, carry = opts
    batch = cf.filter_batch(bank, trajs, pols, return_mu=return_mu, registry=general.registry, on_empty=on_empty,
                            max_skips=max_skips, carry=carry, obs_noise=obs, n_threads=1)
    for z, p, got in zip(trajs, pols, batch):
        want = _general(general, z, p, return_mu)
        assert _fields(got) == _fields(want)


def test_nan_rows_and_symbol_banks_take_the_general_path():
    """A trajectory with a missing row (or given as a list): run_skip; a read-only one: copied, the fast path; a symbol
    bank: its own kernel."""
    system = figure1()
    bank = system.bank
    rng = np.random.default_rng(5)
    zs = system.sample_trials(0, 1, rng)[0].observations.copy()
    zs[3] = np.nan
    zs[6] = [40.0, -40.0]
    a, b = _filters(bank, ("skip", 2, 0.3), None)
    want = _general(b, zs, 0, True)
    assert _fields(a.run(zs, 0)) == _fields(want) and _fields(a.run(zs.tolist(), 0)) == _fields(want)
    assert 6 in want.skipped.tolist()
    zs[3] = zs[2] + 0.001
    want = _general(b, zs, 0, True)
    ro = zs.copy()
    ro.setflags(write=False)
    for z in (ro, np.asfortranarray(zs), zs):
        assert _fields(a.run(z, 0)) == _fields(want)
    sym = cf.ModelBank([cf.MarkovModel(np.array([[0.9, 0.1], [0.2, 0.8]]), [0, 1], policy=0)])
    f = cf.ContextFilter(sym, on_empty="skip")
    assert f._skip_head is None
    res = f.run(np.array([0, 1, 1, 0]), 0)
    assert res.skipped.size == 0 and len(res) == 4


@pytest.mark.parametrize("make", [figure1, switched4d])
def test_benchmark_systems_with_observation_noise(make):
    """The systems of the speed benchmark (d = 2 and d = 4, a fused copy), with the benchmark's observation noise."""
    system = make()
    bank = system.bank
    rng = np.random.default_rng(11)
    policy = int(bank.policies[0])
    obs = cf.BoxTruncatedGaussian(np.full(bank.dim, 0.01), np.full(bank.dim, 0.03))
    skipped = restarted = 0
    for trial in system.sample_trials(policy, 12, rng):
        zs = trial.observations + obs.sample(len(trial), rng)
        zs[rng.integers(1, len(zs))] += 1.0                 # one outlier: skipped
        u = int(rng.integers(1, max(len(zs) - 3, 2)))
        zs[u:u + 3] += 0.5                                   # three in a row: past max_skips, a restart
        for opts in (("skip", 2, 0.0), ("skip", 1, 0.5)):
            res = _same_as_general(bank, zs, policy, opts, obs)
            skipped += res.skipped.size
            restarted += res.restarts.size
    assert skipped > 0 and restarted > 0           # both rare paths were taken


def test_filter_options_are_read_only_after_construction():
    """Session 13 merge review: the skip fast path reads carry / max_skips from its tables built at
    construction, and raising max_skips on a made filter let the general kernel index past its step banks;
    the options are read-only, with a message that says what to do."""
    bank = figure1().bank
    f = cf.ContextFilter(bank, on_empty="skip", max_skips=1, carry=0.3)
    assert (f.on_empty, f.max_skips, f.carry, f.obs_noise, f.window) == ("skip", 1, 0.3, None, None)
    for name, value in (("max_skips", 5), ("carry", 0.9), ("on_empty", "keep"), ("obs_noise", None), ("window", 2)):
        with pytest.raises(AttributeError, match=rf"ContextFilter.{name} is fixed .* ContextFilter\(\.\.\., {name}="):
            setattr(f, name, value)
    assert (f.max_skips, f.carry) == (1, 0.3)
    g = copy.deepcopy(f)
    assert (g.on_empty, g.max_skips, g.carry) == ("skip", 1, 0.3)
    assert cf.ContextFilter(bank).max_skips == 0


def _safe_same(bank, zs, policy, opts, obs):
    """_same_as_general outside hypothesis: False for an option set the filter refuses."""
    try:
        _filters(bank, opts, obs)
    except Exception as e:                                   # (assume(False) outside @given, or a refusal)
        if isinstance(e, AssertionError):
            raise
        return False
    _same_as_general(bank, zs, policy, opts, obs)
    return True


@pytest.mark.parametrize("d,n", [(5, 8), (6, 8), (2, 66), (3, 66)])
def test_review17_2_fused_copies_multiword_masks_and_ellipsoid_obs_noise(d, n):
    """Review 17 #2: the d = 5 / 6 fused copies, banks of >= 64 models (masks of several words) and ellipsoid
    observation noise (outer-ellipsoid effective models) against the general path."""
    rng = np.random.default_rng(100 + d * n)
    bank = cf.ModelBank([random_linear_model(rng, d, k % 2) for k in range(n)])
    ran = 0
    for obs in (None, cf.TruncatedGaussian(4e-4 * np.eye(d), 3.0), cf.UniformNoise(np.full(d, 0.05))):
        for opts in (("skip", 2, 0.0), ("skip", 1, 0.5), ("reset", 0, 0.5)):
            zs = _with_outliers(bank, rng, 40, 0, 0.3)
            ran += _safe_same(bank, zs, 0, opts, obs)
    assert ran >= 6


def test_review17_2_filter_batch_with_two_threads_and_beliefs_through_the_subnormal_band():
    """Review 17 #2: filter_batch's parallel loop with two threads, and 2,500-step runs whose recorded
    beliefs pass through the subnormal band (log mu in [-745, -708]), with skips and restarts between."""
    d = 2
    A = 0.7 * np.eye(d)
    dom = cf.Box(np.full(d, -8.0), np.full(d, 8.0))
    noise = cf.TruncatedGaussian(0.04 * np.eye(d), 6.0 * np.sqrt(d) + 2.0)
    bank = cf.ModelBank([cf.LinearPhaseModel(A, np.full(d, 0.25 * k), noise, dom, policy=0) for k in range(3)])
    rng = np.random.default_rng(7)
    trajs = []
    for T in (2500, 2500, 30, 1):
        Z = np.empty((T, d))
        y = np.zeros(d)
        for t in range(T):
            Z[t] = y
            y = A @ y + rng.uniform(-0.5, 0.5, size=d)
        if T > 2:
            Z[1] = 50.0
        for t in range(300, T, 350):
            Z[t:t + (1 + (t // 350) % 2)] = 60.0
        trajs.append(Z)
    subnormal = 0
    for opts, obs in ((("skip", 2, 0.0), None), (("skip", 1, 0.3), cf.TruncatedGaussian(1e-4 * np.eye(d), 2.0)),
                      (("reset", 0, 0.4), None)):
        on_empty, max_skips, carry = opts
        general = _filters(bank, opts, obs)[0]
        batch = cf.filter_batch(bank, trajs, 0, registry=general.registry, on_empty=on_empty, max_skips=max_skips,
                                carry=carry, obs_noise=obs, n_threads=2)
        for z, got in zip(trajs, batch):
            want = _general(general, z, 0, True)
            assert _fields(got) == _fields(want)
            subnormal += int(((want.mu > 0) & (want.mu < 2.3e-308)).sum())
        _same_as_general(bank, trajs[0], 0, opts, obs)
    assert subnormal > 0                                     # the band was reached
