"""update()'s one-call path (issue 12, round 5) gives what the general step kernel gives, bit for bit.

``update()`` calls ``step_dense`` through its compiled entry point (``K.step_entry``), with
the bank's arrays and the filter's state in two byte buffers that the kernel carves into
arrays (``K.carve``), and on the phase plane it runs run_one's fused pass.  Every state
after every update must be the one ``K.step`` (the general kernel, on separate arrays)
gives from the same state; every input the entry point must not take (wrong dtype, shape,
strides, alignment, values) goes the general way with its message.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter import _kernels as K
from ctxfilter._jit import load, njit
from ctxfilter._packing import bank_bytes
from ctxfilter.systems import figure1
from strategies import banks, trajectory


class _Twin:
    """The filter's recursion through the general kernel ``K.step`` on arrays of its own."""

    def __init__(self, f):
        pk = f._pk
        self.pk, self.cfg = pk, f._cfg.copy()
        n = f._n
        self.log_b, self.zprev, self.sprev = f._log_b.copy(), f._zprev.copy(), f._sprev.copy()
        self.words, self.pmask, self.has_prev = f._words.copy(), f._pmask.copy(), f._has_prev
        self.work, self.ll, self.dom_ok = np.empty(K.scratch_shape(pk.d, n)), np.empty(n), np.empty(n, dtype=bool)

    def step(self, z):
        pk = self.pk
        saved = (self.log_b.copy(), self.zprev.copy(), self.sprev.copy(), self.words.copy())
        st_, lik, rs, ch = K.step(self.cfg, pk.P, pk.flags, pk.logT, pk.dom, pk.log_prior, self.pmask, self.log_b,
                                  self.zprev, self.sprev, self.has_prev, np.array(z, dtype=float), 0, self.work,
                                  self.ll, self.dom_ok, self.words)
        if st_ == K.STATUS_EMPTY:
            self.log_b[:], self.zprev[:], self.sprev[:], self.words[:] = saved
            return "empty"
        self.has_prev = True
        return (self.log_b.tobytes(), float(lik), bool(rs), bool(ch))


def _state(f):
    return (f.log_mu.tobytes(), f.log_likelihood, f.restarted, f.changed)


def _drive(bank, zs, policy, on_empty):
    f = cf.ContextFilter(bank, on_empty=on_empty)
    try:
        f.reset(policy, zs[0])
    except cf.EmptyContextError:
        return
    twin = _Twin(f)
    for z in zs[1:]:
        if np.any(np.isnan(z)):
            f.update(z)                                  # missing: nothing changes
            continue
        want = twin.step(z)
        try:
            f.update(z)
        except cf.EmptyContextError:
            assert want == "empty"
            continue
        assert want != "empty"
        got = _state(f)
        assert got[0] == want[0] and got[1:] == want[1:]
        assert type(f.log_likelihood) is float and type(f.changed) is bool and type(f.restarted) is bool
        assert f.context == frozenset(np.flatnonzero(np.isfinite(twin.log_b)).tolist())


@settings(max_examples=40, deadline=None)
@given(bank=banks(kind="linear", dim=2, max_models=12), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(2, 60),
       p_jump=st.sampled_from([0.0, 0.05, 0.3]), on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_update_on_the_plane_is_the_general_step_bit_for_bit(bank, seed, T, p_jump, on_empty):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    _drive(bank, trajectory(bank, rng, T, p_missing=0.1, p_jump=p_jump, policy=policy), policy, on_empty)


@settings(max_examples=15, deadline=None)
@given(bank=banks(kind="linear", max_models=8, scaled=True), seed=st.integers(0, 2 ** 32 - 1),
       on_empty=st.sampled_from(["reset", "keep"]))
def test_update_in_other_dimensions_and_with_step_scaled_noise(bank, seed, on_empty):
    rng = np.random.default_rng(seed)
    _drive(bank, trajectory(bank, rng, 30, p_missing=0.1, p_jump=0.1, policy=0), 0, on_empty)


def test_update_on_a_bank_of_several_mask_words_and_polytope_domains():
    rng = np.random.default_rng(5)
    A = np.array([[0.9, 0.1], [-0.1, 0.9]])
    models = []
    for k in range(70):
        dom = cf.Box([-5, -5], [5, 5]) if k % 3 else cf.Polytope(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0],
                                                                            [0.0, -1.0]]), np.full(4, 4.0))
        models.append(cf.LinearPhaseModel(A, [0.02 * k, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 3.0 + k % 5),
                                          dom))
    bank = cf.ModelBank(models)
    zs = np.cumsum(0.05 * rng.standard_normal((80, 2)), axis=0)
    zs[30] += 3.0                                         # rules some out, a restart under "reset"
    for on_empty in ("reset", "keep", "raise"):
        _drive(bank, zs, 0, on_empty)


def _odd_arrays(z):
    """``z`` as arrays the compiled call must not take: each goes the general way (a copy) or is refused."""
    ro = z.copy()
    ro.setflags(write=False)
    strided = np.repeat(z, 2)[::2]
    raw = np.zeros(8 * z.size + 1, dtype=np.uint8)
    unaligned = raw[1:].view(np.float64)
    unaligned[:] = z
    fortran = np.asfortranarray(np.stack([z, z]))[0]
    return {"read-only": ro, "strided": strided, "unaligned": unaligned, "row of a Fortran array": fortran,
            "float32": z.astype(np.float32), "int": np.round(z).astype(np.int64), "list": z.tolist()}


def test_inputs_the_compiled_call_must_not_take_go_the_general_way():
    system = figure1()
    zs = np.asarray(system.sample_trial(policy=0, rng=7).observations)
    for name in _odd_arrays(zs[1]):
        f, g = cf.ContextFilter(system.bank), cf.ContextFilter(system.bank)
        f.reset(0, zs[0])
        g.reset(0, zs[0])
        for z in zs[1:]:
            arg = _odd_arrays(z)[name]
            if name == "unaligned":
                assert not arg.flags.aligned
            if name == "strided":
                assert not arg.flags.c_contiguous
            f.update(arg)
            g.update(np.array(arg, dtype=np.float64))     # the same values, as a fresh float64 array
            assert _state(f) == _state(g), name
    f = cf.ContextFilter(system.bank)
    f.reset(0, zs[0])
    f.update(zs[1])
    f.update(zs[2])
    assert f._fast is not None and f._fast[0] is K.step_entry()
    before = _state(f)
    for bad, msg in ((np.zeros(3), r"shape \(2,\)"), (np.zeros((1, 2)), r"shape \(2,\)"), (np.zeros(1), r"shape"),
                     (np.array([np.inf, 0.0]), "finite"), (np.array([0.0, -np.inf]), "finite")):
        with pytest.raises(cf.ValidationError, match=msg):
            f.update(bad)
        assert _state(f) == before
    f.update(np.array([np.nan, 0.0]))                     # missing: nothing changes
    assert f.log_mu.tobytes() == before[0] and f.changed is False and f.log_likelihood == 0.0


def test_step_entry_is_the_compiled_overload_or_the_dispatcher(monkeypatch):
    load()
    system = figure1()
    f = cf.ContextFilter(system.bank)
    zs = np.asarray(system.sample_trial(policy=0, rng=2).observations)
    f.reset(0, zs[0])
    want = []
    for z in zs[1:]:
        f.update(z)                      # the compiled entry point from the second call on
        want.append(_state(f))
    assert f._fast is not None and f._fast[0] is K.step_entry()
    entry = K.step_entry()
    assert entry is not K.step_dense and callable(entry)
    # numba's internals not as expected: the dispatcher, and every update() through it (review 14 #2: the
    # updates ran after the patch was undone before, so the fallback was never exercised)
    monkeypatch.setattr(K, "_STEP_ENTRY", [])
    wrapper = _NoOverloads(K.step_dense)
    monkeypatch.setattr(K, "step_dense", wrapper)
    assert K.step_entry() is wrapper
    g = cf.ContextFilter(system.bank)
    g.reset(0, zs[0])
    for z, w in zip(zs[1:], want):
        g.update(z)
        assert _state(g) == w
    assert g._fast is None and wrapper.calls == len(zs) - 1


class _NoOverloads:
    def __init__(self, disp):
        self._disp = disp
        self.calls = 0

    def __call__(self, *args):
        self.calls += 1
        return self._disp(*args)


def test_carve_is_the_checked_view():
    load()

    @njit(cache=False)
    def carved(buf, off):
        a = K.carve(buf, off, (3, 4), np.float64)
        b = K.carve(buf, off + 96, 5, np.int64)
        c = K.carve(buf, off + 136, (2, 3), np.bool_)
        a[1, 2] += 1.0
        return a.copy(), b.copy(), c.copy(), a.strides, c.shape

    buf = np.zeros(8 + 96 + 40 + 8, dtype=np.uint8)
    rng = np.random.default_rng(0)
    buf[8:8 + 96].view(np.float64)[:] = rng.standard_normal(12)
    buf[104:144].view(np.int64)[:] = rng.integers(-9, 9, 5)
    buf[144:150] = [1, 0, 1, 1, 0, 0]
    want_a = buf[8:104].view(np.float64).reshape(3, 4).copy()
    a, b, c, strides, shape = carved(buf, 8)
    want_a[1, 2] += 1.0
    np.testing.assert_array_equal(a, want_a)
    np.testing.assert_array_equal(buf[8:104].view(np.float64).reshape(3, 4), want_a)   # the buffer's memory
    np.testing.assert_array_equal(b, buf[104:144].view(np.int64))
    np.testing.assert_array_equal(c, buf[144:150].view(np.bool_).reshape(2, 3))
    assert strides == (32, 8) and shape == (2, 3)


def test_bank_bytes_hold_the_packed_arrays():
    for bank in (figure1().bank, cf.ModelBank([cf.MarkovModel(np.full((3, 3), 1 / 3), {0, 1, 2})] * 2)):
        pk = bank.packed
        kb = bank_bytes(pk.P, pk.logT, pk.dom)
        head = kb[:8 * K.N_BHEAD].view(np.int64)
        assert tuple(head[:7]) == pk.P.shape + pk.logT.shape + pk.dom.shape
        o = 8 * K.N_BHEAD
        np.testing.assert_array_equal(kb[o:o + 8 * pk.P.size].view(np.float64).reshape(pk.P.shape), pk.P)
        o += 8 * pk.P.size
        np.testing.assert_array_equal(kb[o:o + 8 * pk.logT.size].view(np.float64).reshape(pk.logT.shape), pk.logT)
        o += 8 * pk.logT.size
        np.testing.assert_array_equal(kb[o:o + pk.dom.size].view(np.bool_).reshape(pk.dom.shape), pk.dom)


def _run_fields(r):
    return (r.policy, r.context_ids.tobytes(), list(r.context_sets.items()), r.mu.tobytes(), r.change_points.tolist(),
            r.restarts.tolist(), r.log_likelihoods.tobytes(), r.log_likelihood, r.final_log_mu.tobytes())


def test_run_through_the_entry_point_and_cached_mask_sequences():
    """run()'s phase-plane kernel through its compiled entry point, and the (ids, sets) of a run's sequence of
    context sets cached per filter: the general path's results, a fresh sets dict per result, and every
    trajectory the compiled call must not take (read-only, unaligned, Fortran-ordered) the general way."""
    system = figure1()
    rng = np.random.default_rng(4)
    trials = [t.observations + rng.normal(0.0, 0.05, t.observations.shape) for t in system.sample_trials(0, 12, rng)]
    f = cf.ContextFilter(system.bank)
    g = cf.ContextFilter(system.bank, registry=f.registry)
    seen = []
    for _ in range(2):                                     # the second pass hits the cache
        for z in trials:
            got, want = f.run(z, 0), g.run(z.tolist(), 0)
            assert _run_fields(got) == _run_fields(want)
            assert all(got.context_sets is not s for s in seen)
            seen.append(got.context_sets)
            assert _state(f) == _state(g)
    seen[0].clear()                                        # a caller's change to one result's dict stays there
    assert f.run(trials[0], 0).context_sets == seen[len(trials)]
    z = trials[1]
    ro = z.copy()
    ro.setflags(write=False)
    raw = np.zeros(z.size * 8 + 1, dtype=np.uint8)
    unaligned = raw[1:].view(np.float64).reshape(z.shape)
    unaligned[:] = z
    for odd in (ro, unaligned, np.asfortranarray(z)):
        assert _run_fields(f.run(odd, 0)) == _run_fields(g.run(z.tolist(), 0))


def test_a_one_dimensional_observation_of_any_stride_is_filtered_not_dropped():
    """Review 14 #1: numpy calls a (1,) array of any stride C-contiguous; the kernel refused a stride other
    than 8 and the general path handed it the same array again, so update() returned having done nothing
    (the rows of ``y[:, None]``, of a Fortran-ordered (T, 1) trajectory, ``z[::-1]``)."""
    models = [cf.LinearPhaseModel([[0.9]], [0.1 * k], cf.TruncatedGaussian(0.01 * np.eye(1), 3.0),
                                  cf.Box([-10.0], [10.0])) for k in range(2)]
    bank = cf.ModelBank(models)
    rng = np.random.default_rng(5)
    y = np.empty(50)
    y[0] = 0.0
    for t in range(1, 50):
        y[t] = 0.9 * y[t - 1] + 0.1 + 0.005 * rng.standard_normal()
    def stream(traj):
        f = cf.ContextFilter(bank)
        f.reset(0, traj[0])
        lls = []
        for z in traj[1:]:
            f.update(z)
            lls.append(f.log_likelihood)
        return f.log_mu, lls

    want_mu, want_ll = stream(np.ascontiguousarray(y[:, None]).copy())
    ran = cf.ContextFilter(bank).run(y[:, None], 0)
    np.testing.assert_allclose(want_mu, ran.final_log_mu, rtol=1e-9, atol=1e-12)    # (run() normalises lazily)
    np.testing.assert_array_equal(want_ll, ran.log_likelihoods[1:])
    for traj in (y[:, None], np.asfortranarray(y[:, None]), np.repeat(y, 2)[::2, None], y[::-1, None][::-1]):
        mu, ll = stream(traj)
        np.testing.assert_array_equal(mu, want_mu)
        np.testing.assert_array_equal(ll, want_ll)
