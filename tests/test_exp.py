"""The kernels' own exp (used for beliefs and the Bayes normaliser) against libm."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ctxfilter import ContextFilter, _jit
from ctxfilter import _kernels as K
from ctxfilter.filter import _stack_rows


def _beliefs(x):
    out = np.empty((1, len(x)))
    K.beliefs(np.asarray(x, dtype=float), out)
    return out[0]


@given(st.lists(st.one_of(st.floats(-760.0, 709.0), st.just(-np.inf), st.floats(-746.0, -700.0)),
                min_size=1, max_size=70))
def test_exp_within_one_ulp_of_libm(xs):
    got = _beliefs(xs)
    want = np.array([math.exp(v) if v > -np.inf else 0.0 for v in xs])
    assert np.array_equal(got == 0.0, want == 0.0)          # exact zeros agree
    nz = want > 0
    ulps = np.abs(got[nz] - want[nz]) / np.spacing(want[nz])
    assert np.all(ulps <= 1.0), (np.asarray(xs)[nz][ulps > 1.0], ulps.max())


def test_exp_dense_grid_and_special_points():
    x = np.concatenate([-np.linspace(0.0, 745.2, 200001), np.linspace(0.0, 709.0, 20001),
                        [-0.0, -1e-300, -708.0, np.nextafter(-708.0, 0), np.nextafter(-708.0, -1), -745.13, -746.0]])
    got = _beliefs(x)
    want = np.array([math.exp(v) for v in x])
    nz = want > 0
    assert np.array_equal(got == 0.0, want == 0.0)
    assert np.max(np.abs(got[nz] - want[nz]) / np.spacing(want[nz])) <= 1.0
    assert _beliefs([0.0])[0] == 1.0


def test_normaliser_sums_in_fixed_lanes():
    rng = np.random.default_rng(3)
    for n in (1, 3, 4, 5, 17, 64, 257):
        lb = rng.uniform(-30, 0, n)
        lb[rng.random(n) < 0.2] = -np.inf
        lb[0] = 0.0
        work = np.empty(K.work_shape(2, n))
        a = lb.copy()
        lse = K.normalise(a, work)[1]
        want = math.log(math.fsum(math.exp(v) for v in lb if v > -np.inf))
        assert abs(lse - want) <= 4 * np.spacing(max(abs(want), 1.0))
        assert np.array_equal(np.isfinite(a), np.isfinite(lb))
        assert abs(math.fsum(math.exp(v) for v in a if v > -np.inf) - 1.0) < 1e-14


@given(st.lists(st.one_of(st.floats(-1e6, 1e6), st.just(0.0), st.just(-0.0), st.just(-np.inf)), min_size=1,
                max_size=400), st.integers(0, 3))
def test_reduceat_sum_is_numpys_reduceat_bit_for_bit(xs, scale):
    """run()'s total log likelihood, summed in the kernel (reduceat_sum), is what np.add.reduceat gives."""
    a = np.asarray(xs, dtype=float) * 10.0 ** (-3 * scale)
    want = np.add.reduceat(a, np.zeros(1, dtype=np.int64))[0]
    got = K.reduceat_sum(a)
    assert (got == want and math.copysign(1.0, got) == math.copysign(1.0, want)) or (np.isnan(got) and np.isnan(want))


def test_reduceat_sum_long_arrays():
    rng = np.random.default_rng(5)
    for n in (1, 7, 8, 9, 127, 128, 129, 8191, 8193, 100003, 1_000_001, *range(130, 1200, 7)):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n)
        assert K.reduceat_sum(a) == np.add.reduceat(a, np.zeros(1, dtype=np.int64))[0], n


@_jit.njit
def _pairwise_on(a, S):
    """_pairwise_sum of ``a`` as run_plane / run_skip_dense call it: on scratch of exactly ``3 S`` and ``S`` entries,
    filled with sentinels first (returned, to see which rows it wrote)."""
    istack = np.full(3 * S, -7, dtype=np.int64)
    left = np.full(S, 0.25)
    got = a[0] + K._pairwise_sum(a, np.int64(1), a.shape[0] - 1, istack, left)
    return got, istack, left


@functools.cache
def _deepest_level(m):
    """The deepest stack row _pairwise_sum reaches for m entries (its split rule, written out in Python)."""
    if m <= 128:
        return 0
    h = m // 2
    h -= h % 8
    return 1 + max(_deepest_level(h), _deepest_level(m - h))


@given(st.integers(1, 10 ** 12))
def test_pairwise_stack_is_enough_and_what_run_allocates(m):
    """Review 15 #3: run()'s few-argument kernels size the summation's stack by pairwise_stack(T), not 64 rows.
    It is enough for any length (deeper than the deepest row the split reaches) and is what run() allocates
    (``filter._stack_rows``, review 18 #1)."""
    assert K.pairwise_stack(m) == m.bit_length() + 4 == _stack_rows(m)
    if m < 10 ** 7:
        assert _deepest_level(m) < K.pairwise_stack(m)
    else:                         # the split's sizes at a level differ by at most 8: the largest path bounds it
        k, big = 0, m
        while big > 128:
            h = big // 2
            big, k = big - (h - h % 8), k + 1
        assert k < K.pairwise_stack(m)


def test_pairwise_sum_on_the_small_stack_is_numpys_bit_for_bit():
    """On exactly the scratch the kernels give it: NumPy's sum bit for bit, and no row written past the deepest
    level the split reaches (review 18 #3: a stack one row short loses blocks at lengths such as 300 and 700
    without writing past the scratch — the rows written are what shows it)."""
    rng = np.random.default_rng(11)
    for n in (2, 8, 9, 128, 129, 130, 257, 300, 501, 700, 982, 1000, 1019, 1944, 1981, 4097, 65537, 300001,
              *range(131, 2000, 37)):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n)
        S = _stack_rows(n + 1)               # (run() sums T - 1 = n per-step values of a T = n + 1 trajectory)
        got, istack, left = _pairwise_on(a, S)
        assert got == np.add.reduceat(a, np.zeros(1, dtype=np.int64))[0], n
        deepest = _deepest_level(n - 1)
        assert deepest < S
        rows = istack.reshape(3, S)
        assert np.all(rows[:, deepest + 1:] == -7) and np.all(left[deepest + 1:] == 0.25), n
        if deepest:
            assert np.any(rows[1, deepest] != -7), n       # the deepest row is reached: the count is exact


def test_few_argument_kernels_refuse_buffers_short_of_their_layout():
    """Review 18 #1: run_plane and run_skip_dense read the stack rows from the buffers they are given and refuse
    (ValueError, before writing) buffers one row short of pairwise_stack(T) — numba checks no bounds."""
    from ctxfilter.systems import figure1

    bank = figure1().bank
    flt = ContextFilter(bank)
    Z = np.ascontiguousarray(figure1().sample_trial(policy=0, rng=3).observations)
    T = Z.shape[0]
    n, nw, dz, _ = flt._dense_head
    pmask = flt._pmask_rows[flt._policy_rows[0]]
    S = _stack_rows(T)
    run_plane = K.run_plane
    for short_f, short_i in ((0, 3), (1, 0)):
        fbuf = np.full(5 * n + dz + T + S - short_f, np.nan)
        ibuf = np.full(3 * T + 1 + 3 * S - short_i, -1, dtype=np.int64)
        with pytest.raises(ValueError, match="smaller than its layout"):
            run_plane(*flt._plane_head, pmask, Z, True, np.empty((T, n)), fbuf, ibuf, np.empty(T * nw + nw, np.uint64))
        assert np.all(np.isnan(fbuf)) and np.all(ibuf == -1)
    sk = ContextFilter(bank, on_empty="skip")
    _, nw2, dz2, icfg, fcfg, Pk = sk._skip_head
    dense = K.skip_kernels_for(*sk._skip_kind)[0]
    for short_f, short_i in ((1, 0), (0, 1)):
        fbuf = np.full((dz2 + 6) * n + dz2 + T + S - short_f, np.nan)
        ibuf = np.full(4 * T + 1 + 3 * S + (2 * T + n + 7) // 8 - short_i, -1, dtype=np.int64)
        with pytest.raises(ValueError, match="smaller than its layout"):
            dense(icfg, fcfg, Pk, pmask, Z, True, np.empty((T, n)), fbuf, ibuf, np.empty(T * nw2 + nw2, np.uint64))
        assert np.all(np.isnan(fbuf)) and np.all(ibuf == -1)


@_jit.njit
def _normalise_rows_of(log_b, rows, t, record, normalise, dead):
    mx = K._max4(log_b) if normalise else 0.0
    return K._normalise_rows(log_b, mx, rows, t, record, normalise, dead)


@given(st.lists(st.one_of(st.floats(-800.0, 0.0), st.just(-np.inf), st.floats(-746.0, -700.0), st.just(0.0),
                          st.just(-0.0)), min_size=1, max_size=70), st.integers(0, 2), st.floats(-30.0, 30.0))
def test_normalise_rows_is_finish_then_record_mu_bit_for_bit(xs, t, shift):
    """run_plane's one normalisation (_normalise_rows: two vectorised passes and a fixup pass only when a belief
    may be subnormal) is finish then _record_mu (run_one's), bit for bit, in each of its three uses; and the NumPy
    reference (exp(log_b - logsumexp)) within rounding."""
    lb = np.asarray(xs, dtype=float) + shift
    if not np.any(lb > -np.inf):
        lb[0] = shift
    a = lb.copy()
    lse = K.normalise(a, np.empty(K.work_shape(2, len(a))))[1]      # finish(a, _max4(a), work)
    mu = _beliefs(a)                                                 # _record_mu
    dead = int(np.sum(lb == -np.inf)) if t != 1 else 0               # the fixup's bound on ruled-out models: exact or 0
    for record in (True, False):
        b = lb.copy()
        rows = np.full((3, len(b)), 7.0)
        got = _normalise_rows_of(b, rows, t, record, True, dead)
        assert got == lse and b.tobytes() == a.tobytes()
        if record:
            assert rows[t].tobytes() == mu.tobytes()
        assert np.all(rows[[r for r in range(3) if r != t]] == 7.0)
    c = a.copy()                                                     # record only (normalise=False): _record_mu
    rows = np.empty((3, len(c)))
    assert _normalise_rows_of(c, rows, t, True, False, dead) == 0.0
    assert c.tobytes() == a.tobytes() and rows[t].tobytes() == mu.tobytes()
    fin = lb[lb > -np.inf]                                           # the NumPy reference
    ref_lse = fin.max() + math.log(math.fsum(np.exp(fin - fin.max())))
    assert abs(lse - ref_lse) <= 8 * np.spacing(max(abs(ref_lse), 1.0))
    ref = np.where(lb > -np.inf, np.exp(lb - ref_lse), 0.0)
    assert np.allclose(mu, ref, rtol=1e-12, atol=1e-300)
