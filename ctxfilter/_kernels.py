"""Numba kernels of the context filter (private).

Two stages, as in the design notes of the package:

* **stage 1** turns a bank and an observation pair into per-model transition
  log-densities, ``-inf`` meaning "this model cannot have produced the transition"
  (outside the domain or outside the bounded noise): :func:`linear_loglik`,
  :func:`domain_all`;
* **stage 2** is set membership + Bayes in log space over those numbers:
  :func:`step`'s update pass, :func:`finish` (normalise), :func:`restart`.

Every model is evaluated at every step, dead ones too: the loops over models have no
branch in their body, so LLVM compiles them to SIMD code, and a select costs less than a
mispredicted skip.  Every load and store in those loops is unconditional (``v = a[k]``,
then ``v if ok else -inf``; never ``a[k] = a[k] if ok else -inf``, which LLVM turns into
a conditional store): conditional ones compile to masked vector loads and stores, which
on this machine cost a fifth of the phase-plane loop's time.  Membership is decided by the per-model checks alone, in the order
of floating-point operations of the NumPy twins in the tests, so it agrees with them bit
for bit; ``fastmath`` is off.  The Bayes normalisation uses a branch-free ``exp`` of its
own (:func:`_exp_parts`, within one ulp of libm's) and sums with four running
partial sums in a fixed order — deterministic on any machine, within 1e-15 of the
in-order sum.  The kernels see packed arrays only (layout in :func:`layout`) and write
into arrays given by the caller.

Continuous parameters: ``P`` of shape ``(R, n)``, one row per scalar parameter
(:func:`layout`), one column per model — so a parameter of all models is contiguous.

Compile time: numba compiles every callee a kernel reaches (in any branch) when the kernel
is first called, links each callee's code into its caller and optimises and generates the
whole again — each level of calls costs its subtree once more.  So the phase plane's
common case, a first ``run()``, has a kernel of its own, :func:`run_plane`, that reaches
only its hot loop and a few small leaves; the general kernels (:func:`run_one`,
:func:`step`, the symbol path, missing observations, step-scaled noise, other dimensions)
compile when a trajectory or a bank first needs them.
"""

from __future__ import annotations

from decimal import Decimal, localcontext
from typing import Any

import numpy as np

import threading

from ._jit import Lazy, bits_of, borrowed, clone, compiled_entry, float_of, njit, prange

# kinds of bank
KIND_LINEAR = 0
KIND_MARKOV = 1

# on_empty codes
EMPTY_RESET = 0
EMPTY_KEEP = 1
EMPTY_RAISE = 2
EMPTY_SKIP = 3    # outliers: see step_skip (its own kernels; the three above never reach them)

# status codes returned by the kernels
STATUS_OK = 0
STATUS_EMPTY = 1
STATUS_NONFINITE = 2   # run_dense: an observation is not finite (the caller takes the general path)
STATUS_OTHER = 3       # step_dense: the point is not a C-contiguous, aligned (d,) array (the general path)

# flag indices (which checks the bank needs at all)
F_NOISE_ELL = 0   # some model has an ellipsoidal noise bound
F_NOISE_BOX = 1   # some model has a box noise bound
F_DOM_BOX = 2     # some model has a box domain
F_DOM_ELL = 3     # some model has an ellipsoid domain
F_NOISE_SCALE = 4  # some model's noise scales with its predicted step (step_scale > 0)
N_FLAGS = 5

# cfg indices (the small integers every step needs, in one array: fewer arguments to unbox)
C_KIND = 0
C_D = 1
C_M = 2
C_ON_EMPTY = 3
N_CFG = 4

# kernels only ever called by other kernels: no wrapper for Python callers (numba would generate and
# compile the unboxing of every argument; a first run() compiles less), nor for C callers
_LEAF = dict(no_cpython_wrapper=True, no_cfunc_wrapper=True)

# below this, exp() is exactly 0.0 in double precision (exp(-745.14) rounds to 0):
# skipping the call changes no bit and avoids libm's slow path for tiny results
EXP_CUTOFF = -746.0


def layout(d: int, m: int) -> dict[str, Any]:
    """Row offsets of the continuous parameter matrix for dimension ``d`` and ``m`` facets.

    ``{name: (first row, number of rows)}`` per parameter block, and ``"_rows"``: the total.
    """
    off: dict[str, Any] = {}
    pos = 0
    for name, size in (("A", d * d), ("b", d), ("Linv", d * d), ("r2", 1), ("nh", d), ("logc", 1),
                       ("lo", d), ("hi", d), ("ec", d), ("eL", d * d), ("H", m * d), ("h", m), ("kap", 1)):
        off[name] = (pos, size)
        pos += size
    off["_rows"] = pos
    return off


# the rows of the phase plane's parameters (d = 2; polytope rows ``h`` at ``_P2_H + 2 m``): constants
_P2 = layout(2, 0)
_P2_A, _P2_B, _P2_LINV, _P2_R2, _P2_NH, _P2_LOGC, _P2_LO, _P2_HI, _P2_EC, _P2_EL, _P2_H = (
    _P2[key][0] for key in ("A", "b", "Linv", "r2", "nh", "logc", "lo", "hi", "ec", "eL", "H"))


@njit(inline="always")
def _offsets(d, m):
    oA = 0
    ob = oA + d * d
    oL = ob + d
    orr = oL + d * d
    onh = orr + 1
    oc = onh + d
    olo = oc + 1
    ohi = olo + d
    oec = ohi + d
    oeL = oec + d
    oH = oeL + d * d
    oh = oH + m * d
    return oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh


@njit(inline="always")
def _kap_offset(d, m):
    """Row of the step-scale slope ``κ`` (after every block of :func:`_offsets`)."""
    return 3 * d * d + 5 * d + 2 + m * d + m


# ----------------------------------------------------------------------------- stage 1
#
# Parameter-major layout: ``P[row, k]``, so each loop below walks over the models with
# unit stride and no branch in its body; LLVM turns it into SIMD code.  A failed check
# is a select to ``-inf`` (or ``False``), never an early exit.  The order of the
# floating-point operations of each model is the order of the NumPy twins (membership
# is decided bit for bit alike); only the loop over models is vectorised.

@njit(inline="always")
def _domain_into(P, d, m, flags, y, ok):
    """``ok[k] &=`` does model k's (closed) domain hold ``y``?  NaN never does."""
    n = ok.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    if flags[F_DOM_BOX] != 0:
        for i in range(d):
            yi = y[i]
            for k in range(n):
                ok[k] = ok[k] & (P[olo + i, k] <= yi) & (yi <= P[ohi + i, k])
    _domain_extra(P, d, m, flags, y, ok)


@njit(inline="always")
def _domain_extra(P, d, m, flags, y, ok):
    """The polytope and ellipsoid part of :func:`_domain_into`."""
    n = ok.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    for r in range(m):
        for k in range(n):
            acc = 0.0
            for i in range(d):
                acc = acc + P[oH + r * d + i, k] * y[i]
            ok[k] = ok[k] & (acc <= P[oh + r, k])
    if flags[F_DOM_ELL] != 0:
        for k in range(n):
            q = 0.0
            for i in range(d):
                z = 0.0
                for j in range(i + 1):            # eL is lower triangular
                    z = z + P[oeL + i * d + j, k] * (y[j] - P[oec + j, k])
                q = q + z * z
            ok[k] = ok[k] & (q <= 1.0)


@njit
def domain_all(P, d, m, flags, y, out):
    """``out[k]`` = does model k's (closed) domain hold ``y``?  NaN never does."""
    for k in range(out.shape[0]):
        out[k] = True
    _domain_into(P, d, m, flags, y, out)


@njit(inline="always")
def _combine(log_b, ll):
    """Stage 2's pass: ``log_b += ll`` (``ll`` never NaN); return (alive before, alive after)."""
    before = np.int64(0)      # (np.int64: a literal 0 would type the callers' calls with
    after = np.int64(0)       # Literal[int](0) first, and compile those specialisations too)
    for k in range(log_b.shape[0]):
        lb = log_b[k]
        v = lb + ll[k]                          # -inf (ruled out, or dead already) stays -inf
        before += 1 if lb > -np.inf else 0
        after += 1 if v > -np.inf else 0
        log_b[k] = v
    return before, after


@njit(inline="always")
def _worse(a, b):
    return a if a > b else b


@njit(inline="always")
def _scaled_update_2d(P, m, y00, y01, y10, y11, log_b):
    """:func:`_linear_update_2d`'s pass for a bank with step-scaled noise (``flags[F_NOISE_SCALE]``).

    The residual ``w`` is divided by ``s = 1 + κ ‖A y + b − y‖`` before the bound and the
    density, and ``2 log s`` is subtracted (the density of ``w = s u``), in
    :func:`linear_loglik`'s order of operations.  Banks without scaled models never come
    here (their pass is the one above, unchanged).
    """
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(2, m)
    ok_ = _kap_offset(2, m)
    for k in range(n):
        m0 = (P[ob, k] + P[oA, k] * y00) + P[oA + 1, k] * y01
        m1 = (P[ob + 1, k] + P[oA + 2, k] * y00) + P[oA + 3, k] * y01
        g0 = m0 - y00
        g1 = m1 - y01
        kap = P[ok_, k]
        sc = 1.0 + kap * np.sqrt(g0 * g0 + g1 * g1) if kap > 0.0 else 1.0    # (kappa = 0: 1 even if |g|^2 is inf)
        w0 = (y10 - m0) / sc
        w1 = (y11 - m1) / sc
        z0 = P[oL, k] * w0
        z1 = P[oL + 2, k] * w0 + P[oL + 3, k] * w1
        q = z0 * z0 + z1 * z1
        e = _worse(_worse(_worse(P[olo, k] - y10, y10 - P[ohi, k]), _worse(P[olo + 1, k] - y11, y11 - P[ohi + 1, k])),
                   _worse(_worse(abs(w0) - P[onh, k], abs(w1) - P[onh + 1, k]), q - P[orr, k]))
        v = log_b[k] + ((P[oc, k] - 0.5 * q) - 2.0 * np.log(sc))
        v = v if e <= 0.0 else -np.inf
        v = v if v > -np.inf else -np.inf      # NaN (absurd inputs) is impossible
        log_b[k] = v


@njit(inline="always")
def _plane_extra(P, m, flags, y10, y11, log_b, after):
    """Polytope and ellipsoid domains of ``(y10, y11)`` after :func:`run_plane`'s pass: ``log_b[k] = -inf`` outside.

    :func:`_domain_extra`'s tests for d = 2, operation for operation, on scalars (no row view);
    returns the models alive (``after`` when the bank has neither kind of domain).
    """
    if m == 0 and flags[F_DOM_ELL] == 0:
        return after
    n = log_b.shape[0]
    for r in range(m):
        for k in range(n):
            acc = 0.0
            acc = acc + P[_P2_H + 2 * r, k] * y10
            acc = acc + P[_P2_H + 2 * r + 1, k] * y11
            v = log_b[k]
            log_b[k] = v if acc <= P[_P2_H + 2 * m + r, k] else -np.inf
    if flags[F_DOM_ELL] != 0:
        for k in range(n):
            z0 = 0.0 + P[_P2_EL, k] * (y10 - P[_P2_EC, k])
            z1 = (0.0 + P[_P2_EL + 2, k] * (y10 - P[_P2_EC, k])) + P[_P2_EL + 3, k] * (y11 - P[_P2_EC + 1, k])
            q = (0.0 + z0 * z0) + z1 * z1
            v = log_b[k]
            log_b[k] = v if q <= 1.0 else -np.inf
    alive = np.int64(0)
    for k in range(n):
        alive += 1 if log_b[k] > -np.inf else 0
    return alive


@njit(**_LEAF)
def _restart_plane(P, m, flags, log_prior, pmask, y10, y11, log_b, scratch):
    """:func:`restart` from the models of ``pmask`` whose (closed) domain holds ``(y10, y11)``: the count.

    :func:`domain_all`'s tests for d = 2 (:func:`_domain_into`'s, operation for operation, on
    scalars), then the priors normalised.  A leaf of :func:`run_plane`: its reset and its
    restarts on an empty set.
    """
    n = log_b.shape[0]
    box = flags[F_DOM_BOX] != 0
    ell = flags[F_DOM_ELL] != 0
    alive = np.int64(0)
    for k in range(n):
        ok = (not box) | ((P[_P2_LO, k] <= y10) & (y10 <= P[_P2_HI, k]) & (P[_P2_LO + 1, k] <= y11)
                          & (y11 <= P[_P2_HI + 1, k]))
        for r in range(m):
            acc = 0.0
            acc = acc + P[_P2_H + 2 * r, k] * y10
            acc = acc + P[_P2_H + 2 * r + 1, k] * y11
            ok = ok & (acc <= P[_P2_H + 2 * m + r, k])
        z0 = 0.0 + P[_P2_EL, k] * (y10 - P[_P2_EC, k])
        z1 = (0.0 + P[_P2_EL + 2, k] * (y10 - P[_P2_EC, k])) + P[_P2_EL + 3, k] * (y11 - P[_P2_EC + 1, k])
        q = (0.0 + z0 * z0) + z1 * z1
        ok = ok & ((not ell) | (q <= 1.0))
        v = log_prior[k]
        v = v if pmask[k] & ok else -np.inf
        alive += 1 if v > -np.inf else 0
        log_b[k] = v
    if alive > 0:
        _normalise_rows(log_b, _max4(log_b), scratch, np.int64(0), np.bool_(False), np.bool_(True), np.int64(0))
    return alive


@njit(inline="always")
def _linear_update_2d(P, m, flags, y0, Y, t, log_b, ok):
    """Stages 1 and 2 in one pass for the phase plane (d = 2), the common case.

    ``log_b[k] += log p_k(Y[t] | y0)``, the density exactly as :func:`linear_loglik`
    computes it; returns the number of models alive after.  (``Y[t]`` is read by
    element: a row view would cost two atomic reference-count updates per step.)  Box domains and noise
    bounds are tested for every model (the packing gives the models without them
    infinite bounds) as one "largest excess" ``max(lo - y, y - hi, |w| - h, q - r²) <= 0``
    — the sign of a difference of doubles is exact, so this is the same test as the
    comparisons, with fewer instructions; polytope and ellipsoid domains, rarer, in
    passes of their own after.  (``fma`` would not help: on this machine's cores fused
    multiply-adds share the two multiply pipes, the bottleneck.)
    """
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(2, m)
    y00 = y0[0]
    y01 = y0[1]
    y10 = Y[t, 0]
    y11 = Y[t, 1]
    after = np.int64(0)      # (not a literal: see _combine)
    if flags[F_NOISE_SCALE] != 0:
        _scaled_update_2d(P, m, y00, y01, y10, y11, log_b)
        after = np.int64(0)
        for k in range(n):
            after += 1 if log_b[k] > -np.inf else 0
    nu = 0 if flags[F_NOISE_SCALE] != 0 else n       # the unscaled pass (below) runs for unscaled banks only
    for k in range(nu):
        w0 = y10 - ((P[ob, k] + P[oA, k] * y00) + P[oA + 1, k] * y01)
        w1 = y11 - ((P[ob + 1, k] + P[oA + 2, k] * y00) + P[oA + 3, k] * y01)
        # linear_loglik's sums start from 0.0; leaving the "0.0 +" out changes no bit of q
        # (it only turns a -0.0 into +0.0, and squares are +0.0 either way)
        z0 = P[oL, k] * w0
        z1 = P[oL + 2, k] * w0 + P[oL + 3, k] * w1
        q = z0 * z0 + z1 * z1
        e = _worse(_worse(_worse(P[olo, k] - y10, y10 - P[ohi, k]), _worse(P[olo + 1, k] - y11, y11 - P[ohi + 1, k])),
                   _worse(_worse(abs(w0) - P[onh, k], abs(w1) - P[onh + 1, k]), q - P[orr, k]))
        # every load unconditional (a conditional one compiles to a slow masked load);
        # a NaN q (from overflowing inputs) fails "e <= 0" like any other failed check
        v = log_b[k] + (P[oc, k] - 0.5 * q)
        v = v if e <= 0.0 else -np.inf
        after += 1 if v > -np.inf else 0
        log_b[k] = v
    if m > 0 or flags[F_DOM_ELL] != 0:
        # polytope / ellipsoid domains: a pass of their own, after (rare; keeps the loop above branch-free)
        for k in range(n):
            ok[k] = True
        _domain_extra(P, 2, m, flags, Y[t], ok)
        after = np.int64(0)
        for k in range(n):
            v = log_b[k]
            v = v if ok[k] else -np.inf
            after += 1 if v > -np.inf else 0
            log_b[k] = v
    return after


@njit
def linear_loglik(P, d, m, flags, y0, y1, out, work, ok):
    """Stage 1, continuous: ``out[k] = log p_k(y1 | y0)`` for every model k.

    ``-inf`` when ``y1`` is outside model k's domain or the residual
    ``w = y1 - A_k y0 - b_k`` outside its noise support (NaN from absurd inputs counts
    as impossible).  ``y0``'s own domain is not checked (the filter checked it when it
    arrived).  ``work`` is :func:`work_shape` float scratch, ``ok`` ``(n,)`` bool scratch.
    Arrays are indexed in two dimensions, never sliced into rows: a row view costs
    reference counting, more than a small bank's arithmetic.
    """
    n = out.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    nbox = flags[F_NOISE_BOX] != 0
    nell = flags[F_NOISE_ELL] != 0
    nsc = flags[F_NOISE_SCALE] != 0
    for k in range(n):
        ok[k] = True
    _domain_into(P, d, m, flags, y1, ok)
    if nsc:
        for k in range(n):
            work[d, k] = 0.0
    # residual w_i = y1_i - (b_i + sum_j A_ij y0_j), one coordinate at a time
    for i in range(d):
        for k in range(n):
            work[i, k] = P[ob + i, k]
        for j in range(d):
            yj = y0[j]
            for k in range(n):
                work[i, k] = work[i, k] + P[oA + i * d + j, k] * yj
        if nsc:
            # squared length of the predicted step (A y0 + b) - y0, in row d
            y0i = y0[i]
            for k in range(n):
                g = work[i, k] - y0i
                work[d, k] = work[d, k] + g * g
        yi = y1[i]
        for k in range(n):
            work[i, k] = yi - work[i, k]
    if nsc:
        # step-scaled noise: u = w / s with s = 1 + kappa |step|; out[k] holds d log s until the end
        okap = _kap_offset(d, m)
        for k in range(n):
            kap = P[okap, k]
            sc = 1.0 + kap * np.sqrt(work[d, k]) if kap > 0.0 else 1.0     # (kappa = 0: 1 even if |g|^2 is inf)
            for i in range(d):
                work[i, k] = work[i, k] / sc
            out[k] = d * np.log(sc)
    # q = |Linv w|^2 (Linv lower triangular; zero for uniform noise) in row d
    for k in range(n):
        work[d, k] = 0.0
    for i in range(d):
        for k in range(n):
            work[d + 1, k] = 0.0
        for j in range(i + 1):
            for k in range(n):
                work[d + 1, k] = work[d + 1, k] + P[oL + i * d + j, k] * work[j, k]
        for k in range(n):
            work[d, k] = work[d, k] + work[d + 1, k] * work[d + 1, k]
    if nbox:
        for i in range(d):
            for k in range(n):
                ok[k] = ok[k] & (abs(work[i, k]) <= P[onh + i, k])
    if nsc:
        for k in range(n):
            q = work[d, k]
            v = (P[oc, k] - 0.5 * q) - out[k]
            good = ok[k] & (v > -np.inf) & ((not nell) | (q <= P[orr, k]))
            out[k] = v if good else -np.inf
        return
    for k in range(n):
        q = work[d, k]
        v = P[oc, k] - 0.5 * q
        good = ok[k] & (v > -np.inf) & ((not nell) | (q <= P[orr, k]))
        out[k] = v if good else -np.inf


@njit(inline="always")
def _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok):
    """:func:`step`'s stages 1 and 2 for any ``d`` (:func:`linear_loglik`, then :func:`_combine`): models alive after."""
    linear_loglik(P, d, m, flags, y0, y1, ll, work, ok)
    before, after = _combine(log_b, ll)
    return after


# ----------------------------------------------------------------------------- fused passes for d = 3 ... 6
#
# One loop over the models per step: residual, Mahalanobis form through the packed
# Cholesky inverse (lower triangular), the box domain and noise tests and the update of
# ``log_b``, unrolled for one dimension, with no scratch row written and read back.  The
# arithmetic is :func:`linear_loglik`'s, operation for operation (so the densities are the
# same bits: the sums of its rows start from 0.0, which changes at most the sign of a zero
# that is only ever squared), and a failed test is a select to ``-inf``.  Banks with
# step-scaled noise take the generic passes (:func:`_linear_update_nd`).  The code below
# is generated by :func:`fused_source` (``tests/test_fused_nd.py`` checks that it is up to
# date); :func:`kernels_for` compiles a dimension's ``run_one`` / ``run_batch`` with it only
# when that dimension is first used, so a first run at d = 2 compiles none of it.

FUSED_DIMS = (3, 4, 5, 6)


def fused_source(d: int) -> str:
    """Source of the fused pass ``_linear_update_d{d}`` (the generated block of this module)."""
    lines = [
        "@njit",
        f"def _linear_update_d{d}(P, d, m, flags, y0, y1, log_b, ll, work, ok):",
        f'    """:func:`_linear_update_nd` for d = {d} in one pass (generated by :func:`fused_source`)."""',
        "    if flags[F_NOISE_SCALE] != 0:",
        "        return _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok)",
        "    n = log_b.shape[0]",
        f"    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets({d}, m)",
        "    any_dbox = flags[F_DOM_BOX] != 0",
        "    any_nbox = flags[F_NOISE_BOX] != 0",
        "    any_nell = flags[F_NOISE_ELL] != 0",
    ]
    lines += [f"    x{i} = y0[{i}]" for i in range(d)]
    lines += [f"    u{i} = y1[{i}]" for i in range(d)]
    lines += ["    after = np.int64(0)      # (not a literal: see _combine)", "    for k in range(n):"]
    for i in range(d):
        lines.append(f"        w{i} = P[ob + {i}, k] + P[oA + {i * d}, k] * x0")
        lines += [f"        w{i} = w{i} + P[oA + {i * d + j}, k] * x{j}" for j in range(1, d)]
        lines.append(f"        w{i} = u{i} - w{i}")
    for i in range(d):
        lines.append(f"        z{i} = " + " + ".join(f"P[oL + {i * d + j}, k] * w{j}" for j in range(i + 1)))
    lines.append("        q = z0 * z0")
    lines += [f"        q = q + z{i} * z{i}" for i in range(1, d)]
    lines.append("        v = P[oc, k] - 0.5 * q")
    lines.append("        inb = (P[olo, k] <= u0) & (u0 <= P[ohi, k])")
    lines += [f"        inb = inb & (P[olo + {i}, k] <= u{i}) & (u{i} <= P[ohi + {i}, k])" for i in range(1, d)]
    lines.append("        inn = abs(w0) <= P[onh, k]")
    lines += [f"        inn = inn & (abs(w{i}) <= P[onh + {i}, k])" for i in range(1, d)]
    lines += [
        "        good = ((not any_dbox) | inb) & ((not any_nbox) | inn) & ((not any_nell) | (q <= P[orr, k]))",
        "        good = good & (v > -np.inf)",
        "        r = log_b[k] + (v if good else -np.inf)",
        "        after += 1 if r > -np.inf else 0",
        "        log_b[k] = r",
        "    if m > 0 or flags[F_DOM_ELL] != 0:",
        f"        after = _domain_pass(P, {d}, m, flags, y1, log_b, ok)",
        "    return after",
    ]
    return "\n".join(lines) + "\n"


@njit
def _domain_pass(P, d, m, flags, y, log_b, ok):
    """Polytope and ellipsoid domains of ``y`` after a fused pass: ``log_b[k] = -inf`` outside; models alive."""
    n = log_b.shape[0]
    for k in range(n):
        ok[k] = True
    _domain_extra(P, d, m, flags, y, ok)
    after = np.int64(0)
    for k in range(n):
        v = log_b[k]
        v = v if ok[k] else -np.inf
        after += 1 if v > -np.inf else 0
        log_b[k] = v
    return after


# --- generated by fused_source(d) for d in FUSED_DIMS: do not edit by hand


@njit
def _linear_update_d3(P, d, m, flags, y0, y1, log_b, ll, work, ok):
    """:func:`_linear_update_nd` for d = 3 in one pass (generated by :func:`fused_source`)."""
    if flags[F_NOISE_SCALE] != 0:
        return _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok)
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(3, m)
    any_dbox = flags[F_DOM_BOX] != 0
    any_nbox = flags[F_NOISE_BOX] != 0
    any_nell = flags[F_NOISE_ELL] != 0
    x0 = y0[0]
    x1 = y0[1]
    x2 = y0[2]
    u0 = y1[0]
    u1 = y1[1]
    u2 = y1[2]
    after = np.int64(0)      # (not a literal: see _combine)
    for k in range(n):
        w0 = P[ob + 0, k] + P[oA + 0, k] * x0
        w0 = w0 + P[oA + 1, k] * x1
        w0 = w0 + P[oA + 2, k] * x2
        w0 = u0 - w0
        w1 = P[ob + 1, k] + P[oA + 3, k] * x0
        w1 = w1 + P[oA + 4, k] * x1
        w1 = w1 + P[oA + 5, k] * x2
        w1 = u1 - w1
        w2 = P[ob + 2, k] + P[oA + 6, k] * x0
        w2 = w2 + P[oA + 7, k] * x1
        w2 = w2 + P[oA + 8, k] * x2
        w2 = u2 - w2
        z0 = P[oL + 0, k] * w0
        z1 = P[oL + 3, k] * w0 + P[oL + 4, k] * w1
        z2 = P[oL + 6, k] * w0 + P[oL + 7, k] * w1 + P[oL + 8, k] * w2
        q = z0 * z0
        q = q + z1 * z1
        q = q + z2 * z2
        v = P[oc, k] - 0.5 * q
        inb = (P[olo, k] <= u0) & (u0 <= P[ohi, k])
        inb = inb & (P[olo + 1, k] <= u1) & (u1 <= P[ohi + 1, k])
        inb = inb & (P[olo + 2, k] <= u2) & (u2 <= P[ohi + 2, k])
        inn = abs(w0) <= P[onh, k]
        inn = inn & (abs(w1) <= P[onh + 1, k])
        inn = inn & (abs(w2) <= P[onh + 2, k])
        good = ((not any_dbox) | inb) & ((not any_nbox) | inn) & ((not any_nell) | (q <= P[orr, k]))
        good = good & (v > -np.inf)
        r = log_b[k] + (v if good else -np.inf)
        after += 1 if r > -np.inf else 0
        log_b[k] = r
    if m > 0 or flags[F_DOM_ELL] != 0:
        after = _domain_pass(P, 3, m, flags, y1, log_b, ok)
    return after


@njit
def _linear_update_d4(P, d, m, flags, y0, y1, log_b, ll, work, ok):
    """:func:`_linear_update_nd` for d = 4 in one pass (generated by :func:`fused_source`)."""
    if flags[F_NOISE_SCALE] != 0:
        return _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok)
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(4, m)
    any_dbox = flags[F_DOM_BOX] != 0
    any_nbox = flags[F_NOISE_BOX] != 0
    any_nell = flags[F_NOISE_ELL] != 0
    x0 = y0[0]
    x1 = y0[1]
    x2 = y0[2]
    x3 = y0[3]
    u0 = y1[0]
    u1 = y1[1]
    u2 = y1[2]
    u3 = y1[3]
    after = np.int64(0)      # (not a literal: see _combine)
    for k in range(n):
        w0 = P[ob + 0, k] + P[oA + 0, k] * x0
        w0 = w0 + P[oA + 1, k] * x1
        w0 = w0 + P[oA + 2, k] * x2
        w0 = w0 + P[oA + 3, k] * x3
        w0 = u0 - w0
        w1 = P[ob + 1, k] + P[oA + 4, k] * x0
        w1 = w1 + P[oA + 5, k] * x1
        w1 = w1 + P[oA + 6, k] * x2
        w1 = w1 + P[oA + 7, k] * x3
        w1 = u1 - w1
        w2 = P[ob + 2, k] + P[oA + 8, k] * x0
        w2 = w2 + P[oA + 9, k] * x1
        w2 = w2 + P[oA + 10, k] * x2
        w2 = w2 + P[oA + 11, k] * x3
        w2 = u2 - w2
        w3 = P[ob + 3, k] + P[oA + 12, k] * x0
        w3 = w3 + P[oA + 13, k] * x1
        w3 = w3 + P[oA + 14, k] * x2
        w3 = w3 + P[oA + 15, k] * x3
        w3 = u3 - w3
        z0 = P[oL + 0, k] * w0
        z1 = P[oL + 4, k] * w0 + P[oL + 5, k] * w1
        z2 = P[oL + 8, k] * w0 + P[oL + 9, k] * w1 + P[oL + 10, k] * w2
        z3 = P[oL + 12, k] * w0 + P[oL + 13, k] * w1 + P[oL + 14, k] * w2 + P[oL + 15, k] * w3
        q = z0 * z0
        q = q + z1 * z1
        q = q + z2 * z2
        q = q + z3 * z3
        v = P[oc, k] - 0.5 * q
        inb = (P[olo, k] <= u0) & (u0 <= P[ohi, k])
        inb = inb & (P[olo + 1, k] <= u1) & (u1 <= P[ohi + 1, k])
        inb = inb & (P[olo + 2, k] <= u2) & (u2 <= P[ohi + 2, k])
        inb = inb & (P[olo + 3, k] <= u3) & (u3 <= P[ohi + 3, k])
        inn = abs(w0) <= P[onh, k]
        inn = inn & (abs(w1) <= P[onh + 1, k])
        inn = inn & (abs(w2) <= P[onh + 2, k])
        inn = inn & (abs(w3) <= P[onh + 3, k])
        good = ((not any_dbox) | inb) & ((not any_nbox) | inn) & ((not any_nell) | (q <= P[orr, k]))
        good = good & (v > -np.inf)
        r = log_b[k] + (v if good else -np.inf)
        after += 1 if r > -np.inf else 0
        log_b[k] = r
    if m > 0 or flags[F_DOM_ELL] != 0:
        after = _domain_pass(P, 4, m, flags, y1, log_b, ok)
    return after


@njit
def _linear_update_d5(P, d, m, flags, y0, y1, log_b, ll, work, ok):
    """:func:`_linear_update_nd` for d = 5 in one pass (generated by :func:`fused_source`)."""
    if flags[F_NOISE_SCALE] != 0:
        return _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok)
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(5, m)
    any_dbox = flags[F_DOM_BOX] != 0
    any_nbox = flags[F_NOISE_BOX] != 0
    any_nell = flags[F_NOISE_ELL] != 0
    x0 = y0[0]
    x1 = y0[1]
    x2 = y0[2]
    x3 = y0[3]
    x4 = y0[4]
    u0 = y1[0]
    u1 = y1[1]
    u2 = y1[2]
    u3 = y1[3]
    u4 = y1[4]
    after = np.int64(0)      # (not a literal: see _combine)
    for k in range(n):
        w0 = P[ob + 0, k] + P[oA + 0, k] * x0
        w0 = w0 + P[oA + 1, k] * x1
        w0 = w0 + P[oA + 2, k] * x2
        w0 = w0 + P[oA + 3, k] * x3
        w0 = w0 + P[oA + 4, k] * x4
        w0 = u0 - w0
        w1 = P[ob + 1, k] + P[oA + 5, k] * x0
        w1 = w1 + P[oA + 6, k] * x1
        w1 = w1 + P[oA + 7, k] * x2
        w1 = w1 + P[oA + 8, k] * x3
        w1 = w1 + P[oA + 9, k] * x4
        w1 = u1 - w1
        w2 = P[ob + 2, k] + P[oA + 10, k] * x0
        w2 = w2 + P[oA + 11, k] * x1
        w2 = w2 + P[oA + 12, k] * x2
        w2 = w2 + P[oA + 13, k] * x3
        w2 = w2 + P[oA + 14, k] * x4
        w2 = u2 - w2
        w3 = P[ob + 3, k] + P[oA + 15, k] * x0
        w3 = w3 + P[oA + 16, k] * x1
        w3 = w3 + P[oA + 17, k] * x2
        w3 = w3 + P[oA + 18, k] * x3
        w3 = w3 + P[oA + 19, k] * x4
        w3 = u3 - w3
        w4 = P[ob + 4, k] + P[oA + 20, k] * x0
        w4 = w4 + P[oA + 21, k] * x1
        w4 = w4 + P[oA + 22, k] * x2
        w4 = w4 + P[oA + 23, k] * x3
        w4 = w4 + P[oA + 24, k] * x4
        w4 = u4 - w4
        z0 = P[oL + 0, k] * w0
        z1 = P[oL + 5, k] * w0 + P[oL + 6, k] * w1
        z2 = P[oL + 10, k] * w0 + P[oL + 11, k] * w1 + P[oL + 12, k] * w2
        z3 = P[oL + 15, k] * w0 + P[oL + 16, k] * w1 + P[oL + 17, k] * w2 + P[oL + 18, k] * w3
        z4 = P[oL + 20, k] * w0 + P[oL + 21, k] * w1 + P[oL + 22, k] * w2 + P[oL + 23, k] * w3 + P[oL + 24, k] * w4
        q = z0 * z0
        q = q + z1 * z1
        q = q + z2 * z2
        q = q + z3 * z3
        q = q + z4 * z4
        v = P[oc, k] - 0.5 * q
        inb = (P[olo, k] <= u0) & (u0 <= P[ohi, k])
        inb = inb & (P[olo + 1, k] <= u1) & (u1 <= P[ohi + 1, k])
        inb = inb & (P[olo + 2, k] <= u2) & (u2 <= P[ohi + 2, k])
        inb = inb & (P[olo + 3, k] <= u3) & (u3 <= P[ohi + 3, k])
        inb = inb & (P[olo + 4, k] <= u4) & (u4 <= P[ohi + 4, k])
        inn = abs(w0) <= P[onh, k]
        inn = inn & (abs(w1) <= P[onh + 1, k])
        inn = inn & (abs(w2) <= P[onh + 2, k])
        inn = inn & (abs(w3) <= P[onh + 3, k])
        inn = inn & (abs(w4) <= P[onh + 4, k])
        good = ((not any_dbox) | inb) & ((not any_nbox) | inn) & ((not any_nell) | (q <= P[orr, k]))
        good = good & (v > -np.inf)
        r = log_b[k] + (v if good else -np.inf)
        after += 1 if r > -np.inf else 0
        log_b[k] = r
    if m > 0 or flags[F_DOM_ELL] != 0:
        after = _domain_pass(P, 5, m, flags, y1, log_b, ok)
    return after


@njit
def _linear_update_d6(P, d, m, flags, y0, y1, log_b, ll, work, ok):
    """:func:`_linear_update_nd` for d = 6 in one pass (generated by :func:`fused_source`)."""
    if flags[F_NOISE_SCALE] != 0:
        return _linear_update_nd(P, d, m, flags, y0, y1, log_b, ll, work, ok)
    n = log_b.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(6, m)
    any_dbox = flags[F_DOM_BOX] != 0
    any_nbox = flags[F_NOISE_BOX] != 0
    any_nell = flags[F_NOISE_ELL] != 0
    x0 = y0[0]
    x1 = y0[1]
    x2 = y0[2]
    x3 = y0[3]
    x4 = y0[4]
    x5 = y0[5]
    u0 = y1[0]
    u1 = y1[1]
    u2 = y1[2]
    u3 = y1[3]
    u4 = y1[4]
    u5 = y1[5]
    after = np.int64(0)      # (not a literal: see _combine)
    for k in range(n):
        w0 = P[ob + 0, k] + P[oA + 0, k] * x0
        w0 = w0 + P[oA + 1, k] * x1
        w0 = w0 + P[oA + 2, k] * x2
        w0 = w0 + P[oA + 3, k] * x3
        w0 = w0 + P[oA + 4, k] * x4
        w0 = w0 + P[oA + 5, k] * x5
        w0 = u0 - w0
        w1 = P[ob + 1, k] + P[oA + 6, k] * x0
        w1 = w1 + P[oA + 7, k] * x1
        w1 = w1 + P[oA + 8, k] * x2
        w1 = w1 + P[oA + 9, k] * x3
        w1 = w1 + P[oA + 10, k] * x4
        w1 = w1 + P[oA + 11, k] * x5
        w1 = u1 - w1
        w2 = P[ob + 2, k] + P[oA + 12, k] * x0
        w2 = w2 + P[oA + 13, k] * x1
        w2 = w2 + P[oA + 14, k] * x2
        w2 = w2 + P[oA + 15, k] * x3
        w2 = w2 + P[oA + 16, k] * x4
        w2 = w2 + P[oA + 17, k] * x5
        w2 = u2 - w2
        w3 = P[ob + 3, k] + P[oA + 18, k] * x0
        w3 = w3 + P[oA + 19, k] * x1
        w3 = w3 + P[oA + 20, k] * x2
        w3 = w3 + P[oA + 21, k] * x3
        w3 = w3 + P[oA + 22, k] * x4
        w3 = w3 + P[oA + 23, k] * x5
        w3 = u3 - w3
        w4 = P[ob + 4, k] + P[oA + 24, k] * x0
        w4 = w4 + P[oA + 25, k] * x1
        w4 = w4 + P[oA + 26, k] * x2
        w4 = w4 + P[oA + 27, k] * x3
        w4 = w4 + P[oA + 28, k] * x4
        w4 = w4 + P[oA + 29, k] * x5
        w4 = u4 - w4
        w5 = P[ob + 5, k] + P[oA + 30, k] * x0
        w5 = w5 + P[oA + 31, k] * x1
        w5 = w5 + P[oA + 32, k] * x2
        w5 = w5 + P[oA + 33, k] * x3
        w5 = w5 + P[oA + 34, k] * x4
        w5 = w5 + P[oA + 35, k] * x5
        w5 = u5 - w5
        z0 = P[oL + 0, k] * w0
        z1 = P[oL + 6, k] * w0 + P[oL + 7, k] * w1
        z2 = P[oL + 12, k] * w0 + P[oL + 13, k] * w1 + P[oL + 14, k] * w2
        z3 = P[oL + 18, k] * w0 + P[oL + 19, k] * w1 + P[oL + 20, k] * w2 + P[oL + 21, k] * w3
        z4 = P[oL + 24, k] * w0 + P[oL + 25, k] * w1 + P[oL + 26, k] * w2 + P[oL + 27, k] * w3 + P[oL + 28, k] * w4
        z5 = P[oL + 30, k] * w0 + P[oL + 31, k] * w1 + P[oL + 32, k] * w2 + P[oL + 33, k] * w3 + P[oL + 34, k] * w4 + P[oL + 35, k] * w5
        q = z0 * z0
        q = q + z1 * z1
        q = q + z2 * z2
        q = q + z3 * z3
        q = q + z4 * z4
        q = q + z5 * z5
        v = P[oc, k] - 0.5 * q
        inb = (P[olo, k] <= u0) & (u0 <= P[ohi, k])
        inb = inb & (P[olo + 1, k] <= u1) & (u1 <= P[ohi + 1, k])
        inb = inb & (P[olo + 2, k] <= u2) & (u2 <= P[ohi + 2, k])
        inb = inb & (P[olo + 3, k] <= u3) & (u3 <= P[ohi + 3, k])
        inb = inb & (P[olo + 4, k] <= u4) & (u4 <= P[ohi + 4, k])
        inb = inb & (P[olo + 5, k] <= u5) & (u5 <= P[ohi + 5, k])
        inn = abs(w0) <= P[onh, k]
        inn = inn & (abs(w1) <= P[onh + 1, k])
        inn = inn & (abs(w2) <= P[onh + 2, k])
        inn = inn & (abs(w3) <= P[onh + 3, k])
        inn = inn & (abs(w4) <= P[onh + 4, k])
        inn = inn & (abs(w5) <= P[onh + 5, k])
        good = ((not any_dbox) | inb) & ((not any_nbox) | inn) & ((not any_nell) | (q <= P[orr, k]))
        good = good & (v > -np.inf)
        r = log_b[k] + (v if good else -np.inf)
        after += 1 if r > -np.inf else 0
        log_b[k] = r
    if m > 0 or flags[F_DOM_ELL] != 0:
        after = _domain_pass(P, 6, m, flags, y1, log_b, ok)
    return after
# --- end of the generated block


@njit
def linear_loglik_pairs(P, d, m, flags, Y0, Y1, out):
    """Stage 1 over many pairs: ``out[t, k] = log p_k(Y1[t] | Y0[t])``; also checks ``Y0[t]``'s domain."""
    n = out.shape[1]
    work = np.empty((d + 2, n))
    ok = np.empty(n, dtype=np.bool_)
    dom0 = np.empty(n, dtype=np.bool_)
    for t in range(Y0.shape[0]):
        domain_all(P, d, m, flags, Y0[t], dom0)
        row = out[t]
        linear_loglik(P, d, m, flags, Y0[t], Y1[t], row, work, ok)
        for k in range(n):
            row[k] = row[k] + (0.0 if dom0[k] else -np.inf)      # (a select here compiles to a masked store)


@njit
def domain_contains(P, d, m, flags, Y, out):
    """``out[t, k]`` = does model k's domain contain ``Y[t]``."""
    for t in range(Y.shape[0]):
        domain_all(P, d, m, flags, Y[t], out[t])


@njit
def markov_loglik_pairs(logT, S0, S1, out):
    """Stage 1, symbols: ``out[t, k] = log P_k[S0[t], S1[t]]`` (``-inf`` outside the domain)."""
    n = logT.shape[2]
    for t in range(S0.shape[0]):
        for k in range(n):
            out[t, k] = logT[S0[t], S1[t], k]


# ----------------------------------------------------------------------------- exp

def _exp_table():
    """``2**(i/64)`` for i < 64, correctly rounded (from 60-digit decimals), and ln(2)/64 split."""
    with localcontext() as ctx:
        ctx.prec = 60
        tab = np.array([float(Decimal(2) ** (Decimal(i) / 64)) for i in range(64)])
        step = Decimal(2).ln() / 64
        hi = np.float64(float(step))
        hi = (hi.view(np.int64) & ~np.int64((1 << 21) - 1)).view(np.float64)   # 32 significant bits
        lo = float(step - Decimal(float(hi)))
        inv = float(64 / Decimal(2).ln())
    return tab.view(np.int64).copy(), float(hi), lo, inv


# exp(x) = 2**(j/64) * e**r with j = round(64 x / ln 2) and |r| <= ln(2)/128 (Tang's
# method): 2**(j/64) from a 64-entry table and the exponent field, e**r by its Taylor
# polynomial of degree 5 (truncation < 4e-17, under half an ulp).  Results are within
# two ulps of the correctly rounded value.  Branch-free, so the loops over models
# vectorise; libm's scalar exp costs several times more here and no vector maths
# library is available to numba.
_EXP2_TABLE_BITS, _LN2_64_HI, _LN2_64_LO, _INV_LN2_64 = _exp_table()
_SHIFTER = 6755399441055744.0            # 1.5 * 2**52: adding it rounds to an integer
_SHIFTER_BITS = 0x4338000000000000       # its bit pattern: bits(t) - this = the integer
EXP_FAST_MIN = -708.0                    # below, exp() is subnormal or 0: libm's job


@njit(fastmath={"contract"}, **_LEAF)
def _exp_parts(x):
    """For ``x`` in [-708, 709]: ``(t, q)`` with ``exp(x) = s + s q``, ``s = 2**(j/64)``, ``j`` in ``t``'s low bits.

    Compiled with fused multiply-adds allowed (they only make it more accurate); with
    the only place where ``fastmath`` flags are on, and it decides no
    membership.  A scalar function: LLVM inlines it into the loops and vectorises them.
    """
    t = x * _INV_LN2_64 + _SHIFTER
    jf = t - _SHIFTER
    r = (x - jf * _LN2_64_HI) - jf * _LN2_64_LO
    r2 = r * r
    return t, r + r2 * ((0.5 + r * 0.16666666666666666) + r2 * (0.041666666666666664 + r * 0.008333333333333333))


@njit(inline="always")
def _exp_value(t, q):
    """``exp`` from its parts (:func:`_exp_prepare`): ``s + s q`` with ``s = 2**(j/64)`` built in the bits."""
    j = bits_of(t) - _SHIFTER_BITS
    sc = float_of(_EXP2_TABLE_BITS[j & 63] + ((j >> 6) << 52))     # table entry, exponent added
    return sc + sc * q


@njit(inline="always")
def _exp_fast(v):
    """``exp(v)`` for ``v <= 709``, 0 below ``EXP_FAST_MIN``: :func:`_exp_prepare` then :func:`_exp_value`, bit for bit.

    One scalar function for a vectorised loop: below ``EXP_FAST_MIN`` the parts are
    garbage (``inf`` or NaN; the table index stays in range) and the select returns 0 —
    exactly what the prepared ``q = -1`` gives there (``s - s``), without a clamp.
    """
    tt, q = _exp_parts(v)
    e = _exp_value(tt, q)
    return e if v >= EXP_FAST_MIN else 0.0


@njit(inline="always")
def _exp_prepare(x, shift, work, qrow, trow):
    """Parts of ``exp(x[k] - shift)`` (arguments <= 709) into ``work[trow]`` and ``work[qrow]``.

    One vectorised pass; :func:`_exp_value` finishes each number (a table lookup, which
    does not vectorise on AVX2).  Arguments below -708 (a subnormal or zero result) get
    ``q = -1``, so they come out exactly 0 — :func:`_exp_fixup` hands them to libm where
    that matters; in a sum whose largest term is 1 they are below its rounding.
    """
    for k in range(x.shape[0]):
        v = x[k] - shift
        t, q = _exp_parts(max(v, EXP_FAST_MIN))
        work[trow, k] = t
        work[qrow, k] = q if v >= EXP_FAST_MIN else -1.0


@njit(inline="always")
def _exp_fixup(x, shift, out, orow):
    """``out[orow, k] = exp(x[k] - shift)`` by libm where the result is subnormal (0 below EXP_CUTOFF)."""
    for k in range(x.shape[0]):
        v = x[k] - shift
        if v < EXP_FAST_MIN and v >= EXP_CUTOFF:
            out[orow, k] = np.exp(v)


@njit(inline="always")
def _sum_exp(work, qrow, trow, n):
    """Sum of the prepared exponentials with four running partial sums, in a fixed order on any machine."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for i in range(n >> 2):
        k = 4 * i
        s0 += _exp_value(work[trow, k], work[qrow, k])
        s1 += _exp_value(work[trow, k + 1], work[qrow, k + 1])
        s2 += _exp_value(work[trow, k + 2], work[qrow, k + 2])
        s3 += _exp_value(work[trow, k + 3], work[qrow, k + 3])
    for k in range(n & ~3, n):
        s0 += _exp_value(work[trow, k], work[qrow, k])
    return (s0 + s1) + (s2 + s3)


@njit(inline="always")
def _max4(v):
    """Largest entry of ``v`` (``-inf`` for none; no NaN may occur), with four running maxima.

    A floating-point max reduction does not vectorise without fastmath flags; four
    independent lanes run at the speed of the loads.
    """
    n = v.shape[0]
    m0 = -np.inf
    m1 = -np.inf
    m2 = -np.inf
    m3 = -np.inf
    for i in range(n >> 2):
        k = 4 * i
        a = v[k]
        b = v[k + 1]
        c = v[k + 2]
        e = v[k + 3]
        m0 = a if a > m0 else m0
        m1 = b if b > m1 else m1
        m2 = c if c > m2 else m2
        m3 = e if e > m3 else m3
    for k in range(n & ~3, n):
        a = v[k]
        m0 = a if a > m0 else m0
    m0 = m1 if m1 > m0 else m0
    m2 = m3 if m3 > m2 else m2
    return m2 if m2 > m0 else m0


# ----------------------------------------------------------------------------- stage 2

@njit(**_LEAF)
def finish(log_b, mx, work):
    """Normalise ``log_b`` in place given its largest entry ``mx`` (finite); return the log normaliser.

    ``work`` is :func:`work_shape` float scratch.
    """
    n = log_b.shape[0]
    _exp_prepare(log_b, mx, work, 0, 1)
    lse = mx + np.log(_sum_exp(work, 0, 1, n))
    for k in range(n):
        log_b[k] = log_b[k] - lse           # -inf stays -inf
    return lse


@njit
def normalise(log_b, work):
    """Shift ``log_b`` so that ``sum(exp(log_b)) == 1``; return (count alive, log normaliser).

    ``-inf`` entries stay ``-inf``.  With nothing alive returns ``(0, -inf)``.
    """
    alive = 0
    for k in range(log_b.shape[0]):
        alive += 1 if log_b[k] > -np.inf else 0
    if alive == 0:
        return 0, -np.inf
    return alive, finish(log_b, _max4(log_b), work)


@njit
def restart(log_b, log_prior, pmask, dom_ok, work):
    """``log_b`` <- priors of the models with ``pmask & dom_ok``, normalised. Returns count."""
    n = log_b.shape[0]
    for k in range(n):
        v = log_prior[k]
        log_b[k] = v if pmask[k] & dom_ok[k] else -np.inf
    alive, lse = normalise(log_b, work)
    return alive


@njit(inline="always")
def _count_words(words):
    """Number of set bits (models alive) in the context set's bit mask."""
    total = 0
    for wi in range(words.shape[0]):
        x = words[wi]
        x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
        x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
        x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
        total += int((x * np.uint64(0x0101010101010101)) >> np.uint64(56))
    return total


@njit(**_LEAF)
def mask_words(log_b, words):
    """Pack ``isfinite(log_b)`` into uint64 words; return True iff they differ from ``words``."""
    n = log_b.shape[0]
    nw = words.shape[0]
    differs = False
    for wi in range(nw):
        acc = np.uint64(0)
        for bit in range(64):
            k = wi * 64 + bit
            if k >= n:
                break
            if log_b[k] > -np.inf:
                acc |= np.uint64(1) << np.uint64(bit)
        if acc != words[wi]:
            differs = True
            words[wi] = acc
    return differs


@njit
def _fill_dom_ok(cfg, P, flags, dom, z, s, dom_ok):
    n = dom_ok.shape[0]
    if cfg[C_KIND] == KIND_LINEAR:
        domain_all(P, cfg[C_D], cfg[C_M], flags, z, dom_ok)
    else:
        for k in range(n):
            dom_ok[k] = dom[s, k]


def scratch_shape(d, n):
    """Shape of the float scratch array that :func:`step` and friends need (Python; :func:`work_shape` in kernels)."""
    return (max(d, 1) + 2, n)


work_shape = njit(scratch_shape)
"""Shape of the float scratch array that :func:`step` and friends need (a kernel; from Python :func:`scratch_shape`,
which compiles nothing)."""


# ----------------------------------------------------------------------------- one step

@njit
def step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev, sprev, has_prev, z, s, work, ll, dom_ok, words):
    """Advance the filter by one (non-missing) observation.

    Continuous banks use ``z`` (``(d,)``) and ``zprev``; symbol banks ``s`` and
    ``sprev[0]``.  Mutates ``log_b``, the previous-observation buffers and ``words``
    (the bit mask of the context set); ``work`` (:func:`work_shape`), ``ll`` ``(n,)``
    and ``dom_ok`` ``(n,)`` are scratch.

    Returns (status, log likelihood, restarted, changed); status is STATUS_EMPTY only
    when the set emptied under EMPTY_RAISE (``log_b`` is then all ``-inf``: the caller
    restores its copy).
    """
    n = log_b.shape[0]
    kind = cfg[C_KIND]
    d = cfg[C_D]
    m = cfg[C_M]
    # stage 1: every model's log density of the transition (dead models too: no branch);
    # stage 2: membership and Bayes (run_one fuses the two on the phase plane)
    if kind == KIND_LINEAR:
        if has_prev:
            linear_loglik(P, d, m, flags, zprev, z, ll, work, dom_ok)
        else:
            domain_all(P, d, m, flags, z, dom_ok)
            for k in range(n):
                ll[k] = 0.0 if dom_ok[k] else -np.inf
    elif has_prev:
        s0 = sprev[0]
        for k in range(n):
            ll[k] = logT[s0, s, k]
    else:
        for k in range(n):
            ll[k] = 0.0 if dom[s, k] else -np.inf
    before, after = _combine(log_b, ll)
    status, lik, restarted, changed = _settle_body(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, z, s,
                                                   before, after, work, dom_ok, words)
    if kind == KIND_LINEAR:
        for i in range(d):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    return status, lik, restarted, changed


# step_dense's two byte buffers (update()'s call: numba's dispatcher unboxes each argument, ≈ 0.06 µs
# apiece, so the bank's arrays and the filter's state travel as one buffer each).  The bank's
# (bank_bytes, one per bank): an int64 header of the shapes, then P and logT (float64) and dom (bool).
B_P0, B_P1, B_T0, B_T1, B_T2, B_D0, B_D1 = range(7)
N_BHEAD = 8
# The state's (state_layout): int64 cfg, flags, the previous symbol, has_prev; then float64 priors,
# log beliefs, scratch ll, the previous point, scratch work; then bool policy mask, scratch dom_ok;
# then the context set's uint64 words
I_FLAGS = N_CFG
I_SPREV = N_CFG + N_FLAGS
I_HAS_PREV = I_SPREV + 1
N_ISTATE = I_HAS_PREV + 1


def state_layout(n, d):
    """Byte offsets ``(float64 part, bool part, words, total)`` of step_dense's state buffer (Python and kernels)."""
    dz = max(d, 1)
    of = 8 * N_ISTATE
    ob = of + 8 * (3 * n + dz + (dz + 2) * n)
    ou = ob + (2 * n + 7) // 8 * 8
    return of, ob, ou, ou + 8 * ((n + 63) // 64)


_state_layout = njit(state_layout)

_STEP_ENTRY: list = []


def step_entry():
    """:func:`step_dense`'s compiled entry point for ``update()``'s one signature, or the dispatcher until then.

    The entry point skips the dispatcher's typing of every argument (≈ 0.1 µs a call); it
    does not check its arguments' types, so its callers pass the signature's, in its order
    ``(kb, sb, z, s)``: two ``uint8`` buffers (the bank's and the filter's state,
    C-contiguous, aligned, writable), a 1-D float64 ``ndarray`` ``z`` and an int ``s`` —
    the kernel checks ``z``'s shape, strides and alignment before it reads it, and never
    writes it (so a read-only one is taken too, which the dispatcher would compile another
    specialisation for).  Found by :func:`~ctxfilter._jit.compiled_entry` (numba's internal
    ``Dispatcher.overloads``); where there is none, the dispatcher itself is returned.
    """
    if _STEP_ENTRY:
        return _STEP_ENTRY[0]
    disp = globals()["step_dense"]          # the dispatcher once numba is loaded (a stand-in before)
    try:
        from numba import types as nt
        u8 = nt.Array(nt.uint8, 1, "C")
        sig = (u8, u8, nt.Array(nt.float64, 1, "C"), nt.int64)
    except Exception:                # numba's internals moved: the dispatcher, always right
        return disp
    entry = compiled_entry(disp, sig)
    if entry is None:
        return disp
    _STEP_ENTRY.append(entry)
    return entry


def _make_carve():
    from numba.core import cgutils, types
    from numba.core.imputils import impl_ret_borrowed
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    @intrinsic
    def carve(typingctx, buf, offset, shape, dtype):
        """The C-contiguous array of ``dtype`` and ``shape`` (an int or a tuple of ints) at byte ``offset`` of ``buf``.

        ``buf`` is a 1-D C-contiguous array (of any dtype); the result shares its memory (and
        keeps it alive).  Nothing is checked: the caller's offsets and shapes stay inside ``buf``
        and keep the item's alignment.  numba's ``buf[a:b].view(dtype).reshape(shape)`` does
        the same with checks, ≈ 50 ns (measured) — a fifth of ``update()``'s step for the
        eight arrays of :func:`step_dense`.
        """
        if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C" and isinstance(offset, types.Integer)):
            return None
        if isinstance(shape, types.Integer):
            ndim = 1
        elif isinstance(shape, types.UniTuple) and isinstance(shape.dtype, types.Integer):
            ndim = shape.count
        else:
            return None
        if isinstance(dtype, types.DType):
            elt = dtype.dtype
        elif isinstance(dtype, types.NumberClass):
            elt = dtype.instance_type
        else:
            return None
        sig = types.Array(elt, ndim, "C")(buf, offset, shape, dtype)

        def codegen(context, builder, signature, args):
            ary = make_array(signature.args[0])(context, builder, args[0])
            ret = make_array(signature.return_type)(context, builder)
            if ndim == 1:
                shapes = [context.cast(builder, args[2], signature.args[2], types.intp)]
            else:
                shapes = [context.cast(builder, v, signature.args[2].dtype, types.intp)
                          for v in cgutils.unpack_tuple(builder, args[2])]
            itemsize = context.get_abi_sizeof(context.get_data_type(signature.return_type.dtype))
            strides = []
            step = context.get_constant(types.intp, itemsize)
            for extent in reversed(shapes):
                strides.append(step)
                step = builder.mul(step, extent)
            strides.reverse()
            off = context.cast(builder, args[1], signature.args[1], types.intp)
            base = builder.bitcast(ary.data, cgutils.voidptr_t)
            data = builder.bitcast(builder.gep(base, [off]), ret.data.type)
            populate_array(ret, data=data, shape=shapes, strides=strides,
                           itemsize=context.get_constant(types.intp, itemsize), meminfo=ary.meminfo,
                           parent=ary.parent)
            return impl_ret_borrowed(context, builder, signature.return_type, ret._getvalue())
        return sig, codegen
    return carve


carve = Lazy(_make_carve)
"""An array carved out of a ``uint8`` buffer without checks (a numba intrinsic: kernels only; see ``_make_carve``)."""


@njit(nogil=False)          # (releasing the GIL costs ≈ 40 ns a call, a twentieth of this one)
def step_dense(kb, sb, z, s):
    """:func:`step` with its arguments in two byte buffers (update()'s call; see ``bank_bytes`` / ``state_layout``).

    ``kb``: the bank's P, logT and dom (:func:`~ctxfilter._packing.bank_bytes`); ``sb``
    (:func:`state_layout`): int64 cfg, flags, previous symbol, has_prev (``I_*``); float64
    priors ``[0, n)``, log beliefs ``[n, 2n)``, scratch ``ll`` ``[2n, 3n)``, previous point
    ``[3n, 3n + dz)``, scratch ``work`` (:func:`work_shape`, row-major) after; bool policy
    mask ``[0, n)``, scratch ``dom_ok`` ``[n, 2n)``; the context set's uint64 words.  A point
    ``z`` of a phase-space bank that is not finite returns ``(STATUS_NONFINITE, 0.0, False,
    False)``, one that is not a C-contiguous, aligned ``(d,)`` array ``(STATUS_OTHER, ...)``,
    before anything is written (the caller's general path then checks it; update()'s
    fast call, :func:`step_entry`, checks only the type, the dtype and ``ndim``).
    has_prev becomes 1 unless the status is STATUS_EMPTY.  Otherwise as :func:`step` — on
    the phase plane (banks of box or no domains, without step-scaled noise) with a
    non-empty set after a first observation through run_one's hot-loop pass
    (:func:`_linear_update_2d`'s loop: the same bits as ``step``'s two stages), as run_one
    takes it.
    """
    ist = carve(sb, 0, N_ISTATE, np.int64)
    cfg = ist[0:N_CFG]
    d = cfg[C_D]
    linear = cfg[C_KIND] == KIND_LINEAR
    if linear:
        if z.shape[0] != d or z.strides[0] != 8 or z.ctypes.data % 8 != 0:
            return STATUS_OTHER, 0.0, False, False
        bad = False
        for i in range(d):
            v = z[i]
            bad = bad | (not (v - v == 0.0))      # inf - inf and NaN - NaN are NaN
        if bad:
            return STATUS_NONFINITE, 0.0, False, False
    hd = carve(kb, 0, N_BHEAD, np.int64)
    o = 8 * N_BHEAD
    P = carve(kb, o, (hd[B_P0], hd[B_P1]), np.float64)
    o += 8 * hd[B_P0] * hd[B_P1]
    logT = carve(kb, o, (hd[B_T0], hd[B_T1], hd[B_T2]), np.float64)
    o += 8 * hd[B_T0] * hd[B_T1] * hd[B_T2]
    dom = carve(kb, o, (hd[B_D0], hd[B_D1]), np.bool_)
    n = hd[B_T2]
    dz = max(d, 1)
    of, ob, ou, end = _state_layout(n, d)
    flags = carve(sb, 8 * I_FLAGS, N_FLAGS, np.int64)
    log_prior = carve(sb, of, n, np.float64)
    log_b = carve(sb, of + 8 * n, n, np.float64)
    ll = carve(sb, of + 16 * n, n, np.float64)
    zprev = carve(sb, of + 24 * n, dz, np.float64)
    work = carve(sb, of + 8 * (3 * n + dz), (dz + 2, n), np.float64)
    pmask = carve(sb, ob, n, np.bool_)
    dom_ok = carve(sb, ob + n, n, np.bool_)
    words = carve(sb, ou, (end - ou) // 8, np.uint64)
    has_prev = ist[I_HAS_PREV] != 0
    if linear and d == 2 and has_prev and cfg[C_M] == 0 and flags[F_NOISE_SCALE] == 0 and flags[F_DOM_ELL] == 0:
        alive = np.int64(_count_words(words))   # (np.int64: not a Literal[int], another settle specialisation)
        if alive > 0:
            # _linear_update_2d's loop for banks without polytope or ellipsoid domains and without step-scaled
            # noise, operation for operation (its other passes cost a first update() ≈ 2 s more to compile)
            oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(2, 0)
            y00 = zprev[0]
            y01 = zprev[1]
            y10 = z[0]
            y11 = z[1]
            after = np.int64(0)
            for k in range(n):
                w0 = y10 - ((P[ob, k] + P[oA, k] * y00) + P[oA + 1, k] * y01)
                w1 = y11 - ((P[ob + 1, k] + P[oA + 2, k] * y00) + P[oA + 3, k] * y01)
                z0 = P[oL, k] * w0
                z1 = P[oL + 2, k] * w0 + P[oL + 3, k] * w1
                q = z0 * z0 + z1 * z1
                e = _worse(_worse(_worse(P[olo, k] - y10, y10 - P[ohi, k]),
                                  _worse(P[olo + 1, k] - y11, y11 - P[ohi + 1, k])),
                           _worse(_worse(abs(w0) - P[onh, k], abs(w1) - P[onh + 1, k]), q - P[orr, k]))
                v = log_b[k] + (P[oc, k] - 0.5 * q)
                v = v if e <= 0.0 else -np.inf
                after += 1 if v > -np.inf else 0
                log_b[k] = v
            if after == alive:
                st, lik, rs, ch = STATUS_OK, finish(log_b, _max4(log_b), work), False, False
            else:
                st, lik, rs, ch = _settle_body(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, z, s, alive,
                                               after, work, dom_ok, words)
            zprev[0] = z[0]
            zprev[1] = z[1]
            return st, lik, rs, ch
    st, lik, rs, ch = step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev,
                           carve(sb, 8 * I_SPREV, 1, np.int64), has_prev, z, s, work, ll, dom_ok, words)
    if st != STATUS_EMPTY:
        ist[I_HAS_PREV] = 1
    return st, lik, rs, ch


@njit
def settle(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, z, s, before, after, work, dom_ok, words):
    """:func:`_settle_body` as a function of its own (for the rare paths of :func:`run_one`)."""
    return _settle_body(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, z, s, before, after, work, dom_ok,
                        words)


@njit
def _settle_body(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, z, s, before, after, work, dom_ok, words):
    """The end of a step, once ``log_b`` holds prior + log density: normalise, or act on an empty set.

    ``before`` / ``after``: models alive before and after.  Returns (status, log
    likelihood, restarted, changed) as :func:`step` does.
    """
    status = STATUS_OK
    restarted = False
    lik = -np.inf
    if after > 0:
        lik = finish(log_b, _max4(log_b), work)
        if not has_prev:
            lik = 0.0   # a first observation carries no transition density
    elif cfg[C_ON_EMPTY] == EMPTY_RESET:      # emptied now, or empty already: (re)try a restart
        _fill_dom_ok(cfg, P, flags, dom, z, s, dom_ok)
        restart(log_b, log_prior, pmask, dom_ok, work)
        restarted = True
    elif before > 0 and cfg[C_ON_EMPTY] == EMPTY_RAISE:
        status = STATUS_EMPTY
    changed = False
    if after != before or restarted:
        changed = mask_words(log_b, words)
    return status, lik, restarted, changed


@njit
def start(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing0, z, s, dom_ok, words, work):
    """Reset: context = models of the policy whose domain holds the observation.

    With a missing first observation every model of the policy stays (nothing rules any
    out); the first real observation then acts as the reset observation.  Returns
    (count alive, has_prev, changed).
    """
    n = log_b.shape[0]
    if missing0:
        for k in range(n):
            dom_ok[k] = True
        alive = restart(log_b, log_prior, pmask, dom_ok, work)
        return alive, False, mask_words(log_b, words)
    _fill_dom_ok(cfg, P, flags, dom, z, s, dom_ok)
    alive = restart(log_b, log_prior, pmask, dom_ok, work)
    if cfg[C_KIND] == KIND_LINEAR:
        for i in range(cfg[C_D]):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    return alive, True, mask_words(log_b, words)


# ----------------------------------------------------------------------------- whole runs

@njit(**_LEAF)
def _record_mu(log_b, mu_out, t, work):
    _exp_prepare(log_b, 0.0, work, 0, 1)
    for k in range(log_b.shape[0]):
        mu_out[t, k] = _exp_value(work[1, k], work[0, k])
    _exp_fixup(log_b, 0.0, mu_out, t)


@njit(**_LEAF)
def _normalise_rows(log_b, mx, rows, t, record, normalise, dead):
    """:func:`finish` (``normalise``) then :func:`_record_mu` into ``rows[t]`` (``record``), bit for bit: the log normaliser.

    :func:`run_plane`'s one normalisation, in vectorised passes with the same numbers in the
    same order: pass 1 puts each ``exp(log_b[k] - mx)`` in ``rows[t]`` (a separate array:
    LLVM vectorises a loop over two arrays it cannot tell apart only when they are separate
    objects, and ``work`` shares ``log_b``'s buffer), which :func:`_sum_exp`'s four lanes add
    up; pass 2 normalises and, with ``record``, stores each belief over the row and counts
    the entries below ``EXP_FAST_MIN`` (the select's own comparison): :func:`_exp_fixup`'s
    libm pass runs only when they are more than ``dead``, a lower bound on the ``-inf``
    entries (the models ruled out; 0 when not known), i.e. when one may be subnormal.
    Without ``normalise`` only the beliefs are recorded (``log_b - 0.0`` is ``log_b``, bit for
    bit).  ``mx`` is the largest entry (finite) when normalising.
    """
    n = log_b.shape[0]
    lse = 0.0
    if normalise:
        for k in range(n):
            rows[t, k] = _exp_fast(log_b[k] - mx)
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for i in range(n >> 2):
            k = 4 * i
            s0 += rows[t, k]
            s1 += rows[t, k + 1]
            s2 += rows[t, k + 2]
            s3 += rows[t, k + 3]
        for k in range(n & ~3, n):
            s0 += rows[t, k]
        lse = mx + np.log((s0 + s1) + (s2 + s3))
    if record:
        sub = np.int64(0)
        for k in range(n):
            v = log_b[k] - lse          # -inf stays -inf
            log_b[k] = v
            rows[t, k] = _exp_fast(v)
            sub += 0 if v >= EXP_FAST_MIN else 1
        if sub > dead:
            _exp_fixup(log_b, 0.0, rows, t)
    else:
        for k in range(n):
            log_b[k] = log_b[k] - lse
    return lse


@njit(inline="always")
def _add_compensated(s, c, x):
    """Neumaier's compensated sum: ``(s, c) + x``, the total being ``s + c``."""
    u = s + x
    if abs(s) >= abs(x):
        c = c + ((s - u) + x)
    else:
        c = c + ((x - u) + s)
    return u, c


@njit
def _close_block(log_b, work, acc, cmp):
    """Normalise a lazily shifted ``log_b`` (largest entry exactly 0) and return the block's log likelihood."""
    acc, cmp = _add_compensated(acc, cmp, finish(log_b, 0.0, work))
    return acc + cmp


@njit
def beliefs(log_b, out):
    """``out[0] = exp(log_b)``, exactly as :func:`run_one` records it (0 where ``log_b`` is -inf)."""
    _record_mu(log_b, out, out.shape[0] - 1, np.empty((2, log_b.shape[0])))    # (row 0: not a literal 0, which
    #                                                                             would be a compilation of its own)


@njit
def beliefs_rows(log_rows, out):
    """``out[t] = exp(log_rows[t])`` for every row, with the exp of :func:`beliefs` (the windowed batch's
    beliefs are then the streaming filter's, bit for bit)."""
    work = np.empty((2, log_rows.shape[1]))
    for t in range(log_rows.shape[0]):
        _record_mu(log_rows[t], out, t, work)


@njit
def _begin(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing, Z, s0, dom_ok, words, work, record_mu,
           mu_out, seg_out, masks_out, ll_out, restart_out):
    """The reset of a whole run (:func:`run_one`, :func:`run_skip`) and its row 0 of the outputs: (alive, has_prev)."""
    alive, has_prev, ch = start(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing[0], Z[0], s0,
                                dom_ok, words, work)
    for wi in range(words.shape[0]):
        masks_out[0, wi] = words[wi]
    seg_out[0] = 0
    ll_out[0] = 0.0 if alive > 0 else -np.inf
    restart_out[0] = False
    if record_mu:
        _record_mu(log_b, mu_out, np.int64(0), work)
    return alive, has_prev


@njit
def _record_step(t, lik, rs, ch, nseg, words, log_b, work, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out):
    """Row ``t`` of a whole run's outputs after a step the general way; returns the number of segments."""
    ll_out[t] = lik
    restart_out[t] = rs
    if ch:
        for wi in range(words.shape[0]):
            masks_out[nseg, wi] = words[wi]
        nseg += 1
    seg_out[t] = nseg - 1
    if record_mu:
        _record_mu(log_b, mu_out, t, work)
    return nseg


@njit
def run_one(cfg, P, flags, logT, dom, log_prior, pmask, Z, Sy, missing, log_b, zprev, sprev, words,
            record_mu, mu_out, seg_out, masks_out, ll_out, restart_out):
    """Filter one trajectory: reset with observation 0, then update with the rest.

    Outputs (length T = len(missing)): ``seg_out[t]`` = index of the context segment
    (a new segment starts whenever the set changes), ``masks_out[j]`` = bit mask of
    segment j, ``ll_out[t]`` = log likelihood of observation t (0 for missing ones and
    for the reset observation), ``restart_out[t]`` = an on-empty restart happened,
    ``mu_out[t]`` = beliefs (when ``record_mu``).  ``Z`` is a (1, 1) dummy for symbol
    banks, ``Sy`` a (1,) dummy for continuous ones.

    Returns (status, step where the status arose or -1, number of segments, has_prev).
    """
    T = missing.shape[0]
    n = log_b.shape[0]
    work = np.empty(work_shape(cfg[C_D], n))
    ll = np.empty(n)
    dom_ok = np.empty(n, dtype=np.bool_)
    linear = cfg[C_KIND] == KIND_LINEAR
    s0 = 0 if linear else Sy[0]
    alive, has_prev = _begin(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing, Z, s0, dom_ok, words,
                             work, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out)
    if alive == 0 and cfg[C_ON_EMPTY] == EMPTY_RAISE:
        return STATUS_EMPTY, 0, 0, has_prev
    nseg = np.int64(1)
    # t, alive: np.int64 rather than literals, which would first type the calls below with
    # Literal[int] arguments and compile a specialisation of each callee for them
    fast = linear          # the fused loop below: phase-space banks of every dimension
    d = cfg[C_D]
    d2 = d == 2            # the phase plane has a loop of its own (stages 1 and 2 in one pass)
    lazy = not record_mu
    m = cfg[C_M]
    t = np.int64(1)
    while t < T:
        restart_out[t] = False
        alive = _count_words(words) if fast else np.int64(0)
        if alive > 0 and has_prev and not missing[t]:
            # the hot loop of phase-space banks (d = 2: stages 1 and 2 in one pass; other d: stage 1,
            # then 2): update + normalise while the (non-empty) set
            # stays as it is, kept apart from the rare paths (they make the compiler's job harder);
            # an empty set goes the general way, which retries the restart.
            # Without beliefs to record (``lazy``) a step only shifts ``log_b`` by its largest
            # entry and the normalisation waits until the loop ends: the log-normalisers
            # telescope, so the block's log likelihood is the sum of the shifts plus the
            # log-normaliser at its end, written at the block's last step (``ll_out`` of the
            # steps before it is 0; only the sum is reported).  The last observation of the
            # trajectory always gets its own normalisation (the filter reports its likelihood).
            acc = 0.0        # the block's log likelihood so far, compensated sum (acc + cmp)
            cmp = 0.0
            t_last = -1      # last step of the pending block
            while True:
                if t_last >= 0 and t == T - 1:
                    ll_out[t_last] = _close_block(log_b, work, acc, cmp)
                    t_last = -1
                if d2:
                    after = _linear_update_2d(P, m, flags, zprev, Z, t, log_b, dom_ok)
                else:
                    after = _linear_update_nd(P, d, m, flags, zprev, Z[t], log_b, ll, work, dom_ok)
                if after != alive:
                    break
                if lazy and t < T - 1:
                    mx = _max4(log_b)
                    for k in range(n):
                        log_b[k] = log_b[k] - mx
                    acc, cmp = _add_compensated(acc, cmp, mx)
                    ll_out[t] = 0.0
                    t_last = t
                else:
                    ll_out[t] = finish(log_b, _max4(log_b), work)
                for i in range(d):
                    zprev[i] = Z[t, i]
                seg_out[t] = nseg - 1
                if record_mu:
                    _record_mu(log_b, mu_out, t, work)
                t += 1
                if t == T or missing[t]:
                    break
                restart_out[t] = False
            if t_last >= 0:
                # if the set changed at t, that step's normaliser (settle) includes the block's
                ll_out[t_last] = _close_block(log_b, work, acc, cmp) if after == alive else acc + cmp
            if after == alive:      # reached the end or a missing observation
                continue
            # the set changed at t: finish that step the general way
            # (has_prev and s0 rather than the constants True and 0: a literal argument would be
            # another compiled specialisation of settle)
            st, lik, rs, ch = settle(cfg, P, flags, dom, log_prior, pmask, log_b, has_prev, Z[t], s0, alive, after,
                                     work, dom_ok, words)
            for i in range(d):
                zprev[i] = Z[t, i]
        elif missing[t]:
            st, lik, rs, ch = STATUS_OK, 0.0, False, False
        else:
            st, lik, rs, ch = step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev, sprev, has_prev,
                                   Z[t if linear else 0], 0 if linear else Sy[t], work, ll, dom_ok, words)
        if not missing[t]:
            has_prev = True
        if st != STATUS_OK:
            return st, t, nseg, has_prev
        nseg = _record_step(t, lik, rs, ch, nseg, words, log_b, work, record_mu, mu_out, seg_out, masks_out, ll_out,
                            restart_out)
        t += 1
    return STATUS_OK, -1, nseg, has_prev


@njit
def run_dense(cfg, P, flags, logT, dom, log_prior, pmask, Z, record_mu, mu_out, fbuf, ibuf, ubuf):
    """:func:`run_one` on a phase-space trajectory with nothing missing, in one call of few arguments.

    The trajectory check of :meth:`ContextFilter.run`'s common case runs here, before
    anything is written: a value of ``Z`` that is not finite returns ``(STATUS_NONFINITE,
    its step, 0, False, 0)`` and the caller takes the general path (whose checks give the
    message, or read NaN rows as missing).  The outputs and state live in three buffers
    (numba unboxes each argument, so fewer arguments cost less; ``nw = ceil(n / 64)``):

    * ``fbuf``: final log beliefs ``[0, n)``, previous point ``[n, n + d)``, per-step log
      likelihoods ``[n + d, n + d + T)``;
    * ``ibuf``: segment index per step ``[0, T)``, the steps of the restarts ``[T, T + r)``,
      the change points (steps where a segment starts, ``t >= 1``) ``[2T, 2T + segments - 1)``,
      the previous symbol ``[3T]``;
    * ``ubuf``: segment bit masks ``[0, T nw)`` (``(T, nw)``, row-major), the final context
      set's words ``[T nw, T nw + nw)``.

    Returns (status, step where the status arose or -1, number of segments, has_prev, r, the
    total log likelihood — as ``np.add.reduceat`` sums the per-step values, :func:`reduceat_sum`).
    """
    T = Z.shape[0]
    d = cfg[C_D]
    bad = False
    for t in range(T):
        for i in range(d):
            v = Z[t, i]
            bad = bad | (not (v - v == 0.0))      # inf - inf and NaN - NaN are NaN
        if bad:
            return STATUS_NONFINITE, t, np.int64(0), False, np.int64(0), 0.0
    n = log_prior.shape[0]
    nw = (n + 63) // 64
    dz = max(d, 1)
    log_b = fbuf[0:n]
    zprev = fbuf[n:n + dz]
    ll = fbuf[n + dz:n + dz + T]
    seg = ibuf[0:T]
    rpos = ibuf[T:2 * T]
    cpos = ibuf[2 * T:3 * T]
    sprev = ibuf[3 * T:3 * T + 1]
    masks = ubuf[0:T * nw].reshape((T, nw))
    words = ubuf[T * nw:T * nw + nw]
    for i in range(dz):
        zprev[i] = 0.0
    sprev[0] = 0
    for wi in range(nw):
        words[wi] = np.uint64(0)
    missing = np.zeros(T, dtype=np.bool_)
    rs = np.empty(T, dtype=np.bool_)
    st, at, nseg, has_prev = run_one(cfg, P, flags, logT, dom, log_prior, pmask, Z, np.zeros(1, dtype=np.int64),
                                     missing, log_b, zprev, sprev, words, record_mu, mu_out, seg, masks, ll, rs)
    nr = np.int64(0)
    total = 0.0
    if st == STATUS_OK:               # (after a raise the rows past the step were not written)
        for t in range(T):
            if rs[t]:
                rpos[nr] = t
                nr += 1
        nc = 0
        for t in range(1, T):
            if seg[t] != seg[t - 1]:
                cpos[nc] = t
                nc += 1
        total = reduceat_sum(ll)
    return st, at, nseg, has_prev, nr, total


@njit
def run_plane(cfg, P, flags, log_prior, pmask, Z, record_mu, mu_out, fbuf, ibuf, ubuf):
    """:func:`run_dense` for a phase-plane bank (d = 2) without step-scaled noise, in one kernel of few leaves.

    The same results, bit for bit (the same arithmetic, in the same order), and the same
    buffers but for scratch after the outputs: ``fbuf`` holds ``work`` ``(4, n)`` after the
    log likelihoods, then ``S`` floats; ``ibuf`` ``3 S`` ints
    after the previous symbol — ``S`` the pairwise sum's stack rows, read from ``ibuf``'s length
    (``ContextFilter`` allocates :func:`pairwise_stack` ``(T)``); a buffer shorter than this layout
    raises ``ValueError`` before anything is written.  What a first ``run()`` on a fresh machine compiles: numba
    links every callee into its caller and optimises and generates it again, and this
    kernel reaches no general step, no symbol path, no missing observation and no other
    dimension — those are :func:`run_dense`'s (the caller sends every other bank there).
    Every normalisation (with beliefs on, every step's) is one leaf, :func:`_normalise_rows`,
    compiled once: written out in the hot loop it ran 4 % faster but compiled 0.6 s longer.
    """
    T = Z.shape[0]
    bad = False
    for t in range(T):
        v0 = Z[t, 0]
        v1 = Z[t, 1]
        bad = bad | (not (v0 - v0 == 0.0)) | (not (v1 - v1 == 0.0))      # inf - inf and NaN - NaN are NaN
        if bad:
            return STATUS_NONFINITE, t, np.int64(0), False, np.int64(0), 0.0
    n = log_prior.shape[0]
    nw = (n + 63) // 64
    # the summation's stack rows: what the caller allocated (ibuf's tail), checked before anything is written
    # (numba checks no bounds: a buffer the layout does not fit would be written past, review 18 #1)
    S = (ibuf.shape[0] - 3 * T - 1) // 3
    if S < pairwise_stack(T) or fbuf.shape[0] < 5 * n + 2 + T + S or ubuf.shape[0] < T * nw + nw or \
            (record_mu and (mu_out.shape[0] < T or mu_out.shape[1] != n)):
        raise ValueError("run_plane: a buffer is smaller than its layout (see the docstring)")
    m = cfg[C_M]
    on_empty = cfg[C_ON_EMPTY]
    log_b = fbuf[0:n]
    zprev = fbuf[n:n + 2]
    ll_out = fbuf[n + 2:n + 2 + T]
    scratch = fbuf[n + 2 + T:n + 2 + T + 4 * n].reshape((4, n))     # work: _normalise_rows' row 0 without beliefs
    yes = np.bool_(True)            # (not literals: one compilation of _normalise_rows, not one per flag pattern)
    no = np.bool_(False)
    row0 = np.int64(0)
    log_b_ = borrowed(log_b)        # the hot loop's call: no atomic reference counts (views of arguments)
    mu_ = borrowed(mu_out)
    seg_out = ibuf[0:T]
    rpos = ibuf[T:2 * T]
    cpos = ibuf[2 * T:3 * T]
    ibuf[3 * T] = 0
    masks_out = ubuf[0:T * nw].reshape((T, nw))
    words = ubuf[T * nw:T * nw + nw]
    for wi in range(nw):
        words[wi] = np.uint64(0)
    nseg = np.int64(0)
    nr = np.int64(0)
    lazy = not record_mu
    x0 = 0.0                # the previous point (zprev, written at the end)
    x1 = 0.0
    t = np.int64(0)
    while t < T:
        # t = 0: the reset (start, _begin) — the restart below, with no set before it
        alive = _count_words(words)
        after = np.int64(0)     # (an empty set stays empty: step's update changes nothing)
        if alive > 0 and t > 0:
            # run_one's hot loop (see there), nothing missing
            acc = 0.0
            cmp = 0.0
            t_last = -1
            while True:
                if t_last >= 0 and t == T - 1:
                    acc, cmp = _add_compensated(acc, cmp, _normalise_rows(log_b, 0.0, scratch, row0, no, yes, row0))  # (_close_block)
                    ll_out[t_last] = acc + cmp
                    t_last = -1
                y10 = Z[t, 0]
                y11 = Z[t, 1]
                # Stages 1 and 2 in one pass over the models: _linear_update_2d's unscaled pass,
                # operation for operation (tests/test_filter_plane.py checks the two bit for bit;
                # that one stays as it was so that run_one compiles to the same code).  This pass and
                # the largest entry are written out here rather than called: numba increfs (atomically)
                # every array argument of an inlined call, at every step; the normalisation's leaf gets
                # borrowed views (_jit.borrowed) instead.
                after = np.int64(0)     # (not a literal: see _combine)
                for k in range(n):
                    w0 = y10 - ((P[_P2_B, k] + P[_P2_A, k] * x0) + P[_P2_A + 1, k] * x1)
                    w1 = y11 - ((P[_P2_B + 1, k] + P[_P2_A + 2, k] * x0) + P[_P2_A + 3, k] * x1)
                    # linear_loglik's sums start from 0.0; leaving the "0.0 +" out changes no bit of q
                    # (it only turns a -0.0 into +0.0, and squares are +0.0 either way)
                    z0 = P[_P2_LINV, k] * w0
                    z1 = P[_P2_LINV + 2, k] * w0 + P[_P2_LINV + 3, k] * w1
                    q = z0 * z0 + z1 * z1
                    # max(lo - y, y - hi, |w| - h, q - r²), in _worse's order, as selects (no call
                    # for numba to inline seven times)
                    a = P[_P2_LO, k] - y10
                    b = y10 - P[_P2_HI, k]
                    e1 = a if a > b else b
                    a = P[_P2_LO + 1, k] - y11
                    b = y11 - P[_P2_HI + 1, k]
                    e2 = a if a > b else b
                    e1 = e1 if e1 > e2 else e2
                    a = abs(w0) - P[_P2_NH, k]
                    b = abs(w1) - P[_P2_NH + 1, k]
                    e2 = a if a > b else b
                    a = q - P[_P2_R2, k]
                    e2 = e2 if e2 > a else a
                    e = e1 if e1 > e2 else e2
                    # every load unconditional (a conditional one compiles to a slow masked load);
                    # a NaN q (from overflowing inputs) fails "e <= 0" like any other failed check
                    v = log_b[k] + (P[_P2_LOGC, k] - 0.5 * q)
                    v = v if e <= 0.0 else -np.inf
                    after += 1 if v > -np.inf else 0
                    log_b[k] = v
                if m > 0 or flags[F_DOM_ELL] != 0:
                    after = _plane_extra(P, m, flags, y10, y11, log_b, after)
                if after != alive:
                    break
                # _max4(log_b)
                m0 = -np.inf
                m1 = -np.inf
                m2 = -np.inf
                m3 = -np.inf
                for i in range(n >> 2):
                    k = 4 * i
                    a = log_b[k]
                    b = log_b[k + 1]
                    e1 = log_b[k + 2]
                    e2 = log_b[k + 3]
                    m0 = a if a > m0 else m0
                    m1 = b if b > m1 else m1
                    m2 = e1 if e1 > m2 else m2
                    m3 = e2 if e2 > m3 else m3
                for k in range(n & ~3, n):
                    a = log_b[k]
                    m0 = a if a > m0 else m0
                m0 = m1 if m1 > m0 else m0
                m2 = m3 if m3 > m2 else m2
                mx = m2 if m2 > m0 else m0
                if lazy and t < T - 1:
                    for k in range(n):
                        log_b[k] = log_b[k] - mx
                    acc, cmp = _add_compensated(acc, cmp, mx)
                    ll_out[t] = 0.0
                    t_last = t
                elif record_mu:
                    ll_out[t] = _normalise_rows(log_b_, mx, mu_, t, yes, yes, n - alive)
                else:
                    ll_out[t] = _normalise_rows(log_b, mx, scratch, row0, no, yes, row0)
                x0 = y10
                x1 = y11
                seg_out[t] = nseg - 1
                t += 1
                if t == T:
                    break
            if t_last >= 0:
                if after == alive:
                    acc, cmp = _add_compensated(acc, cmp, _normalise_rows(log_b, 0.0, scratch, row0, no, yes, row0))  # (_close_block)
                ll_out[t_last] = acc + cmp
            if after == alive:      # reached the end
                continue
        # the set changed at t, or was empty (_settle_body), or t = 0 (the reset)
        y10 = Z[t, 0]
        y11 = Z[t, 1]
        rs = False
        lik = -np.inf
        if after > 0:
            lik = _normalise_rows(log_b, _max4(log_b), scratch, row0, no, yes, row0)
        elif t == 0 or on_empty == EMPTY_RESET:      # emptied now, or empty already: (re)try a restart
            after = _restart_plane(P, m, flags, log_prior, pmask, y10, y11, log_b, scratch)
            rs = t > 0
            if t == 0:
                lik = 0.0 if after > 0 else -np.inf
        elif alive > 0 and on_empty == EMPTY_RAISE:
            return STATUS_EMPTY, t, nseg, True, np.int64(0), 0.0
        x0 = y10
        x1 = y11
        ll_out[t] = lik
        if rs:
            rpos[nr] = t
            nr += 1
        ch = mask_words(log_b, words) if (t == 0 or after != alive or rs) else False
        if ch or t == 0:
            for wi in range(nw):
                masks_out[nseg, wi] = words[wi]
            nseg += 1
        seg_out[t] = nseg - 1
        if record_mu:
            _normalise_rows(log_b, 0.0, mu_out, t, yes, no, row0)
        if t == 0 and after == 0 and on_empty == EMPTY_RAISE:
            return STATUS_EMPTY, t, nseg, True, np.int64(0), 0.0
        t += 1
    zprev[0] = x0
    zprev[1] = x1
    nc = 0
    for t in range(1, T):
        if seg_out[t] != seg_out[t - 1]:
            cpos[nc] = t
            nc += 1
    total = ll_out[0] + _pairwise_sum(ll_out, np.int64(1), T - 1, ibuf[3 * T + 1:3 * T + 1 + 3 * S],
                                      fbuf[n + 2 + T + 4 * n:n + 2 + T + 4 * n + S])
    return STATUS_OK, np.int64(-1), nseg, True, nr, total


@njit(inline="always")
def _pairwise_block(a, lo, n):
    """NumPy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128`` (one leaf of its recursion), in its order."""
    if n < 8:
        res = -0.0                 # (as NumPy: a sum of -0.0s stays -0.0)
        for i in range(n):
            res += a[lo + i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


PAIRWISE_STACK = 64      # depth of _pairwise_sum's stack: log2(n / 128) + 1 < 64 for any array


@njit(inline="always")
def pairwise_stack(m):
    """A stack depth enough for :func:`_pairwise_sum` of ``m`` entries: ``m.bit_length() + 4``.

    The few-argument kernels (:func:`run_plane`, :func:`run_skip_dense`) take scratch of this
    many rows, not ``PAIRWISE_STACK``, so that the buffers a result keeps hold little scratch
    (review 15 #3).  Why it is enough: a node of ``m > 128`` entries splits into
    ``h = m // 2 - (m // 2) % 8`` and ``m - h <= m / 2 + 8``, so a node at depth ``k`` holds at
    most ``m / 2**k + 16`` entries; a node at depth ``k`` exists only if its parent, at depth
    ``k - 1``, held more than 128, so the deepest ``k`` has ``m / 2**(k - 1) > 112``: ``k <
    log2(m / 112) + 1 < m.bit_length() - 4``, and the stack needs ``k + 1`` rows.  (The caller,
    in Python, computes ``T.bit_length() + 4`` — ``filter._stack_rows`` — the same number:
    tests/test_exp.py checks the two, and the kernels check what they were given.)
    """
    s = 4
    while m > 0:
        m >>= 1
        s += 1
    return s


@njit(inline="always")
def _pairwise_sum(a, lo, n, istack, left):
    """NumPy's pairwise summation of ``a[lo:lo + n]`` (``pairwise_sum`` in its loops), in its order.

    NumPy recurses: halves (the left one a multiple of 8) down to blocks of at most 128,
    then left + right at every node.  The same tree here with an explicit stack (a
    recursive kernel costs numba ≈ 0.6 s more to compile) in the caller's scratch:
    ``istack`` int64 of ``3 * PAIRWISE_STACK``, ``left`` float64 of ``PAIRWISE_STACK``
    (no allocation inside: ``np.empty`` is one more function for numba to compile) — or of
    ``3 * S`` and ``S`` for a smaller ``S`` that is enough for ``n`` (:func:`pairwise_stack`).
    """
    S = left.shape[0]
    sp = 0
    istack[0] = lo                            # rows: first index [0, S), length [S, 2S), phase [2S, 3S)
    istack[S] = n                             # phase 1: computing the left half, 2: the right half
    while True:
        m = istack[S + sp]
        if m > 128:                           # descend into the left half
            h = m // 2
            h -= h % 8
            istack[2 * S + sp] = 1
            istack[sp + 1] = istack[sp]
            istack[S + sp + 1] = h
            sp += 1
            continue
        v = _pairwise_block(a, istack[sp], m)
        sp -= 1
        while sp >= 0:                        # hand v up: a left half starts its right one, a right half adds
            if istack[2 * S + sp] == 1:
                left[sp] = v
                istack[2 * S + sp] = 2
                h = istack[S + sp] // 2
                h -= h % 8
                istack[sp + 1] = istack[sp] + h
                istack[S + sp + 1] = istack[S + sp] - h
                break
            v = left[sp] + v
            sp -= 1
        if sp < 0:
            return v
        sp += 1


@njit
def reduceat_sum(a):
    """``np.add.reduceat(a, [0])[0]`` bit for bit: the first entry plus the pairwise sum of the rest (``len(a) >= 1``).

    (``np.add.reduce`` rounds differently: it is not what the results have always reported.)
    """
    return a[0] + _pairwise_sum(a, np.int64(1), a.shape[0] - 1, np.empty(3 * PAIRWISE_STACK, dtype=np.int64),
                                np.empty(PAIRWISE_STACK))


@njit
def _trajectory_views(linear, Z, Sy, mu_out, record_mu, a, b):
    """Trajectory rows ``a:b`` of the stacked batch: its points (linear) or symbols (the other
    array a 1-row dummy, as for a single run) and its belief rows (empty when not recorded)."""
    if linear:
        Zi = Z[a:b]
        Si = Sy[0:1]
    else:
        Zi = Z[0:1]
        Si = Sy[a:b]
    return Zi, Si, (mu_out[a:b] if record_mu else mu_out[0:0])


@njit(parallel=True)
def run_batch(cfg, P, flags, logT, dom, log_prior, pmasks, Z, Sy, missing, offsets, traj_policy,
              log_b, zprev, sprev, words, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out, status_out):
    """``run_one`` on every trajectory ``i`` (rows ``offsets[i]:offsets[i+1]``), in parallel.

    ``log_b`` ``(N, n)``, ``zprev`` ``(N, d)``, ``sprev`` ``(N, 1)``, ``words`` ``(N, nw)``
    hold each trajectory's state; ``status_out`` ``(N, 4)`` receives (status, step,
    segments, has_prev).
    """
    N = offsets.shape[0] - 1
    linear = cfg[C_KIND] == KIND_LINEAR
    for i in prange(N):
        a = offsets[i]
        b = offsets[i + 1]
        Zi, Si, mu_i = _trajectory_views(linear, Z, Sy, mu_out, record_mu, a, b)
        st, at, nseg, hp = run_one(cfg, P, flags, logT, dom, log_prior, pmasks[traj_policy[i]], Zi, Si,
                                   missing[a:b], log_b[i], zprev[i], sprev[i], words[i], record_mu, mu_i,
                                   seg_out[a:b], masks_out[a:b], ll_out[a:b], restart_out[a:b])
        status_out[i, 0] = st
        status_out[i, 1] = at
        status_out[i, 2] = nseg
        status_out[i, 3] = 1 if hp else 0


# ----------------------------------------------------------------------------- outliers (on_empty="skip")
#
# Kept apart from the kernels above: the "reset" / "keep" / "raise" paths never enter
# this section, so their results are bit for bit what they were.  ``step`` and
# ``settle`` run unchanged with cfg[C_ON_EMPTY] == EMPTY_SKIP, which they treat as
# "keep" (an emptied set stays empty); ``step_skip`` then undoes or restarts.

# skip-state indices (a small int64 array the filter keeps between steps)
S_RUN = 0      # observations skipped in a row since the last accepted one
S_MAX = 1      # max_skips: a run longer than this restarts the filter
N_SSTATE = 2


@njit
def restart_carry(log_b, saved, log_prior, pmask, dom_ok, work, carry):
    """A restart whose prior mixes the priors with the beliefs before the restart; returns count.

    ``mu_0[k] ∝ [pmask & dom_ok][k] · ((1 - carry) π_k / Σ_policy π + carry · exp(saved[k]))``
    with ``saved`` normalised log beliefs (all ``-inf`` when there were none: then the
    plain priors).  ``carry == 0`` is :func:`restart`.
    """
    if carry == 0.0:
        return restart(log_b, log_prior, pmask, dom_ok, work)
    n = log_b.shape[0]
    mx = -np.inf                  # Σ_policy π in log space: priors near 1e308 must not overflow
    anyb = False
    for k in range(n):
        if pmask[k] and log_prior[k] > mx:
            mx = log_prior[k]
        anyb = anyb or saved[k] > -np.inf
    tot = 0.0
    for k in range(n):
        if pmask[k]:
            tot += np.exp(log_prior[k] - mx)
    ltot = mx + np.log(tot)
    lp = np.log1p(-carry) - ltot if anyb else -ltot
    lc = np.log(carry)
    for k in range(n):
        a = log_prior[k] + lp
        b = saved[k] + lc if anyb else -np.inf
        hi = a if a > b else b
        lo = b if a > b else a
        v = hi + np.log1p(np.exp(lo - hi)) if lo > -np.inf else hi
        log_b[k] = v if pmask[k] & dom_ok[k] else -np.inf
    alive, lse = normalise(log_b, work)
    return alive


@njit
def step_skip(cfg, Pk, flags, logTk, dom, log_prior, pmask, log_b, zprev, sprev, has_prev, z, s, work, ll, dom_ok,
              words, saved, saved_words, saved_z, sstate, carry):
    """:func:`step` with outliers: an observation that would empty the set is skipped.

    ``Pk[j]`` / ``logTk[j]`` hold the ``(j + 1)``-step models (effective bank), so the
    transition from the last accepted observation across ``j`` skipped ones is scored
    with the model iterated ``j + 1`` steps.  A skipped observation leaves ``log_b``,
    ``words`` and the previous observation as they were; after ``sstate[S_MAX]``
    skipped in a row, the next emptying one restarts the filter from the policy's models
    whose domain holds it (:func:`restart_carry`).  A set that is empty already (no
    domain held the restart's observation) retries the restart, as ``"reset"`` does.
    ``saved``, ``saved_words``, ``saved_z`` are scratch of the shapes of ``log_b``,
    ``words``, ``zprev``.

    Returns (status, log likelihood, restarted, changed, skipped).
    """
    n = log_b.shape[0]
    run = sstate[S_RUN]
    before = 0
    for k in range(n):
        v = log_b[k]
        saved[k] = v
        before += 1 if v > -np.inf else 0
    for wi in range(words.shape[0]):
        saved_words[wi] = words[wi]
    for i in range(saved_z.shape[0]):
        saved_z[i] = zprev[i]
    s_prev = sprev[0]
    st, lik, rs, ch = step(cfg, Pk[run], flags, logTk[run], dom, log_prior, pmask, log_b, zprev, sprev, has_prev,
                           z, s, work, ll, dom_ok, words)
    after = 0
    for k in range(n):
        after += 1 if log_b[k] > -np.inf else 0
    if after > 0:
        sstate[S_RUN] = 0
        return st, lik, False, ch, False
    if before > 0 and run < sstate[S_MAX]:
        for k in range(n):
            log_b[k] = saved[k]
        for wi in range(words.shape[0]):
            words[wi] = saved_words[wi]
        for i in range(saved_z.shape[0]):
            zprev[i] = saved_z[i]
        sprev[0] = s_prev
        sstate[S_RUN] = run + 1
        return STATUS_OK, -np.inf, False, False, True
    for wi in range(words.shape[0]):
        words[wi] = saved_words[wi]
    _fill_dom_ok(cfg, Pk[0], flags, dom, z, s, dom_ok)
    restart_carry(log_b, saved, log_prior, pmask, dom_ok, work, carry)
    sstate[S_RUN] = 0
    return STATUS_OK, -np.inf, True, mask_words(log_b, words), False


@njit
def run_skip(cfg, Pk, flags, logTk, dom, log_prior, pmask, Z, Sy, missing, log_b, zprev, sprev, words, sstate,
             carry, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out, skip_out):
    """:func:`run_one` with :func:`step_skip` (no fused phase-plane loop); ``skip_out[t]``: observation t was skipped.

    Returns (status, -1, number of segments, has_prev).
    """
    T = missing.shape[0]
    n = log_b.shape[0]
    nw = masks_out.shape[1]
    work = np.empty(work_shape(cfg[C_D], n))
    ll = np.empty(n)
    dom_ok = np.empty(n, dtype=np.bool_)
    saved = np.empty(n)
    saved_words = np.empty(nw, dtype=np.uint64)
    saved_z = np.empty(zprev.shape[0])
    linear = cfg[C_KIND] == KIND_LINEAR
    s0 = 0 if linear else Sy[0]
    sstate[S_RUN] = 0
    alive, has_prev = _begin(cfg, Pk[0], flags, dom, log_prior, pmask, log_b, zprev, sprev, missing, Z, s0, dom_ok,
                             words, work, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out)
    skip_out[0] = False
    nseg = np.int64(1)
    for t in range(1, T):
        rs = False
        sk = False
        ch = False
        lik = 0.0
        if not missing[t]:
            st, lik, rs, ch, sk = step_skip(cfg, Pk, flags, logTk, dom, log_prior, pmask, log_b, zprev, sprev,
                                            has_prev, Z[t if linear else 0], 0 if linear else Sy[t], work, ll, dom_ok,
                                            words, saved, saved_words, saved_z, sstate, carry)
            if not sk:
                has_prev = True
        skip_out[t] = sk
        nseg = _record_step(t, lik, rs, ch, nseg, words, log_b, work, record_mu, mu_out, seg_out, masks_out, ll_out,
                            restart_out)
    return STATUS_OK, -1, nseg, has_prev


@njit(parallel=True)
def run_batch_skip(cfg, Pk, flags, logTk, dom, log_prior, pmasks, Z, Sy, missing, offsets, traj_policy, log_b, zprev,
                   sprev, words, carry, max_skips, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out,
                   skip_out, status_out):
    """:func:`run_skip` on every trajectory, in parallel (as :func:`run_batch`)."""
    N = offsets.shape[0] - 1
    linear = cfg[C_KIND] == KIND_LINEAR
    for i in prange(N):
        a = offsets[i]
        b = offsets[i + 1]
        Zi, Si, mu_i = _trajectory_views(linear, Z, Sy, mu_out, record_mu, a, b)
        sstate = np.zeros(N_SSTATE, dtype=np.int64)
        sstate[S_MAX] = max_skips
        st, at, nseg, hp = run_skip(cfg, Pk, flags, logTk, dom, log_prior, pmasks[traj_policy[i]], Zi, Si,
                                    missing[a:b], log_b[i], zprev[i], sprev[i], words[i], sstate, carry, record_mu,
                                    mu_i, seg_out[a:b], masks_out[a:b], ll_out[a:b], restart_out[a:b], skip_out[a:b])
        status_out[i, 0] = st
        status_out[i, 1] = at
        status_out[i, 2] = nseg
        status_out[i, 3] = 1 if hp else 0

# ----------------------------------------------------------------------------- outliers, the fast path
#
# run_skip's results for a phase-space trajectory with nothing missing, bit for bit, in a loop of
# its own: the beliefs live in two buffers (a step writes its candidate into the other one, and the
# two swap when it leaves the set non-empty, so a skipped observation costs no save and restore),
# the update is the fused pass of run_one's hot loop for the (run + 1)-step models
# (_linear_update_2d's arithmetic written out for d = 2, the fused pass of kernels_for's copies for
# d = 3 ... 6, linear_loglik + _combine otherwise: each the same bits as step's two stages), and the
# normalisation is run_plane's leaf (_normalise_rows: finish then _record_mu, bit for bit).

@njit(inline="always")
def _skip_update_general(P, d, m, flags, zprev, Z, t, cur, nxt, ll, work, dom_ok):
    """:func:`_skip_dense_core`'s candidate ``nxt = cur + log p(Z[t] | zprev)`` but for the unscaled phase plane: models alive.

    Step-scaled noise at d = 2: :func:`_linear_update_2d`; other dimensions: :func:`_linear_update_nd`
    (in :func:`skip_kernels_for`'s copies, the dimension's fused pass).
    """
    n = cur.shape[0]
    for k in range(n):
        nxt[k] = cur[k]
    if d == 2:
        return _linear_update_2d(P, m, flags, zprev, Z, t, nxt, dom_ok)
    return _linear_update_nd(P, d, m, flags, zprev, Z[t], nxt, ll, work, dom_ok)


@njit(inline="always")
def _skip_reset(P0, d, m, flags, log_prior, pmask, Z, log_b, dom_ok, work):
    """:func:`_skip_dense_core`'s reset with ``Z[0]`` (:func:`start`): the models alive."""
    domain_all(P0, d, m, flags, Z[0], dom_ok)
    return restart(log_b, log_prior, pmask, dom_ok, work)


@njit(inline="always")
def _skip_reset_plane(P0, d, m, flags, log_prior, pmask, Z, log_b, dom_ok, work):
    """:func:`_skip_reset` in the phase-plane copies: run_plane's reset (:func:`_restart_plane`, the same bits)."""
    return _restart_plane(P0, m, flags, log_prior, pmask, Z[0, 0], Z[0, 1], log_b, work)


@njit(inline="always")
def _skip_update_none(P, d, m, flags, zprev, Z, t, cur, nxt, ll, work, dom_ok):
    """:func:`_skip_update_general` in the phase-plane copies of the skip kernels (never reached there: they take
    unscaled d = 2 banks only), so that those compile none of the general passes."""
    return np.int64(0)


@njit(inline="always")          # (in its callers: no call of two dozen array arguments, each reference-counted)
def _skip_dense_core(cfg, Pk, flags, log_prior, pmask, Z, carry, max_skips, record_mu, mu_out, log_b, zprev,
                     words, seg_out, masks_out, ll_out, restart_out, skip_out, other, work, ll, dom_ok):
    """:func:`run_skip` on a phase-space trajectory ``Z`` with nothing missing (finite: the caller checked), bit for bit.

    The outputs are :func:`run_skip`'s (``restart_out`` / ``skip_out`` bool per step); ``log_b``
    receives the final log beliefs, ``zprev`` the last accepted point, ``words`` the final
    context set.  ``other`` ``(n,)``, ``work`` (:func:`work_shape`), ``ll`` ``(n,)`` and ``dom_ok``
    ``(n,)`` are scratch.  Returns (number of segments, observations skipped in a row at the end).
    """
    T = Z.shape[0]
    n = log_prior.shape[0]
    d = cfg[C_D]
    m = cfg[C_M]
    nw = words.shape[0]
    d2 = d == 2 and flags[F_NOISE_SCALE] == 0        # the written-out pass (step-scaled noise: _linear_update_2d)
    extra = m > 0 or flags[F_DOM_ELL] != 0
    yes = np.bool_(True)            # (not literals: one compilation of _normalise_rows, not one per flag pattern)
    no = np.bool_(False)
    row0 = np.int64(0)
    # t = 0: the reset (_begin, start)
    P0 = Pk[0]
    alive = _skip_reset(P0, d, m, flags, log_prior, pmask, Z, log_b, dom_ok, work)
    for i in range(d):
        zprev[i] = Z[0, i]
    for wi in range(nw):
        words[wi] = np.uint64(0)
    mask_words(log_b, words)
    for wi in range(nw):
        masks_out[0, wi] = words[wi]
    seg_out[0] = 0
    ll_out[0] = 0.0 if alive > 0 else -np.inf
    restart_out[0] = False
    skip_out[0] = False
    if record_mu:
        _normalise_rows(log_b, 0.0, mu_out, row0, yes, no, row0)
    nseg = np.int64(1)
    run = np.int64(0)
    P = borrowed(P0)                # the loop's arrays: no atomic reference counts (views of arguments, see run_plane)
    cur = borrowed(log_b)
    nxt = borrowed(other)
    mu_ = borrowed(mu_out)
    flip = False                    # cur is other (the final beliefs to copy into log_b)
    y10 = 0.0
    y11 = 0.0
    x0 = zprev[0]
    x1 = zprev[1] if d2 else 0.0
    for t in range(1, T):
        # the candidate: nxt = cur + log p_(run+1)(Z[t] | zprev), dead models too (step's stages 1 and 2)
        if d2:
            y10 = Z[t, 0]
            y11 = Z[t, 1]
            after = np.int64(0)
            for k in range(n):
                w0 = y10 - ((P[_P2_B, k] + P[_P2_A, k] * x0) + P[_P2_A + 1, k] * x1)
                w1 = y11 - ((P[_P2_B + 1, k] + P[_P2_A + 2, k] * x0) + P[_P2_A + 3, k] * x1)
                z0 = P[_P2_LINV, k] * w0
                z1 = P[_P2_LINV + 2, k] * w0 + P[_P2_LINV + 3, k] * w1
                q = z0 * z0 + z1 * z1
                a = P[_P2_LO, k] - y10
                b = y10 - P[_P2_HI, k]
                e1 = a if a > b else b
                a = P[_P2_LO + 1, k] - y11
                b = y11 - P[_P2_HI + 1, k]
                e2 = a if a > b else b
                e1 = e1 if e1 > e2 else e2
                a = abs(w0) - P[_P2_NH, k]
                b = abs(w1) - P[_P2_NH + 1, k]
                e2 = a if a > b else b
                a = q - P[_P2_R2, k]
                e2 = e2 if e2 > a else a
                e = e1 if e1 > e2 else e2
                v = cur[k] + (P[_P2_LOGC, k] - 0.5 * q)
                v = v if e <= 0.0 else -np.inf
                after += 1 if v > -np.inf else 0
                nxt[k] = v
            if extra:
                after = _plane_extra(P, m, flags, y10, y11, nxt, after)
        else:
            after = _skip_update_general(P, d, m, flags, zprev, Z, t, cur, nxt, ll, work, dom_ok)
        rs = False
        sk = False
        if after > 0:
            # accepted (step_skip's first branch: step's _settle_body, then the filter moves on)
            if record_mu:
                lik = _normalise_rows(nxt, _max4(nxt), mu_, t, yes, yes, n - after)
            else:
                lik = _normalise_rows(nxt, _max4(nxt), work, row0, no, yes, row0)
            ch = mask_words(nxt, words) if after != alive else False
            tmp = cur
            cur = nxt
            nxt = tmp
            flip = not flip
            alive = after
            if run != 0:
                run = np.int64(0)
                P = borrowed(P0)
            if d2:
                x0 = y10
                x1 = y11
            else:
                for i in range(d):
                    zprev[i] = Z[t, i]
        elif alive > 0 and run < max_skips:
            # an outlier: the set, the beliefs and the previous point stay; the next transition spans one step more
            run += 1
            P = borrowed(Pk[run])
            lik = -np.inf
            ch = False
            sk = True
            if record_mu:
                _normalise_rows(cur, 0.0, mu_, t, yes, no, row0)
        else:
            # the restart (after max_skips outliers in a row, or from an empty set): restart_carry from the beliefs before
            domain_all(P0, d, m, flags, Z[t], dom_ok)
            alive = restart_carry(nxt, cur, log_prior, pmask, dom_ok, work, carry)
            tmp = cur
            cur = nxt
            nxt = tmp
            flip = not flip
            ch = mask_words(cur, words)
            run = np.int64(0)
            P = borrowed(P0)
            lik = -np.inf
            rs = True
            if d2:
                x0 = Z[t, 0]
                x1 = Z[t, 1]
            else:
                for i in range(d):
                    zprev[i] = Z[t, i]
            if record_mu:
                _normalise_rows(cur, 0.0, mu_, t, yes, no, row0)
        ll_out[t] = lik
        restart_out[t] = rs
        skip_out[t] = sk
        if ch:
            for wi in range(nw):
                masks_out[nseg, wi] = words[wi]
            nseg += 1
        seg_out[t] = nseg - 1
    if d2:
        zprev[0] = x0
        zprev[1] = x1
    if flip:
        for k in range(n):
            log_b[k] = cur[k]
    return nseg, run


@njit
def run_skip_dense(icfg, fcfg, Pk, pmask, Z, record_mu, mu_out, fbuf, ibuf, ubuf):
    """:func:`run_skip` on a phase-space trajectory with nothing missing, in one call of few arguments (``run()``).

    ``icfg``: int64 ``cfg`` (``N_CFG``), ``flags`` (``N_FLAGS``), then ``max_skips``; ``fcfg``: float64
    ``carry``, then the log priors (``n``).

    As :func:`run_dense`: a value of ``Z`` that is not finite returns ``(STATUS_NONFINITE, its
    step, ...)`` before anything is written (the caller takes the general path).  Buffers
    (``dz = max(d, 1)``, ``nw = ceil(n / 64)``, ``S`` the pairwise sum's stack rows, read from ``fbuf``'s
    length — ``ContextFilter`` allocates :func:`pairwise_stack` ``(T)``; a buffer shorter than this layout
    raises ``ValueError`` before anything is written):

    * ``fbuf``: final log beliefs ``[0, n)``, the last accepted point ``[n, n + dz)``, per-step
      log likelihoods ``[n + dz, n + dz + T)``, then ``(dz + 4) n + S`` floats of scratch, then the
      final log beliefs once more (the filter's state: ``n``);
    * ``ibuf``: segment index per step ``[0, T)``, the steps of the restarts ``[T, T + r)``,
      the change points ``[2T, 2T + segments - 1)``, the previous symbol ``[3T]`` (0), the
      skipped steps ``[3T + 1, 3T + 1 + s)``, then ``3 S`` ints and ``2 T + n`` bytes of scratch
      (``ceil((2 T + n) / 8)`` ints);
    * ``ubuf``: segment bit masks ``[0, T nw)`` (``(T, nw)``, row-major), the final context
      set's words ``[T nw, T nw + nw)``.

    Returns (status, step or -1, number of segments, has_prev, r, total log likelihood (as
    :func:`reduceat_sum`), s, observations skipped in a row at the end, and of the last step: the set
    changed (``T > 1``), a restart, a skip, its log likelihood).
    """
    T = Z.shape[0]
    cfg = icfg[0:N_CFG]
    flags = icfg[N_CFG:N_CFG + N_FLAGS]
    max_skips = icfg[N_CFG + N_FLAGS]
    carry = fcfg[0]
    log_prior = fcfg[1:]
    d = cfg[C_D]
    bad = False
    for t in range(T):
        for i in range(d):
            v = Z[t, i]
            bad = bad | (not (v - v == 0.0))      # inf - inf and NaN - NaN are NaN
        if bad:
            return (STATUS_NONFINITE, t, np.int64(0), False, np.int64(0), 0.0, np.int64(0), np.int64(0), False, False,
                    False, 0.0)
    n = log_prior.shape[0]
    nw = (n + 63) // 64
    dz = max(d, 1)
    # the summation's stack rows: what the caller allocated (fbuf's length), checked before anything is written
    # (numba checks no bounds, review 18 #1)
    S = fbuf.shape[0] - ((dz + 6) * n + dz + T)
    if S < pairwise_stack(T) or ibuf.shape[0] < 4 * T + 1 + 3 * S + (2 * T + n + 7) // 8 or \
            ubuf.shape[0] < T * nw + nw or (record_mu and (mu_out.shape[0] < T or mu_out.shape[1] != n)):
        raise ValueError("run_skip_dense: a buffer is smaller than its layout (see the docstring)")
    log_b = fbuf[0:n]
    zprev = fbuf[n:n + dz]
    ll_out = fbuf[n + dz:n + dz + T]
    o = n + dz + T
    other = fbuf[o:o + n]
    ll = fbuf[o + n:o + 2 * n]
    work = fbuf[o + 2 * n:o + 2 * n + (dz + 2) * n].reshape((dz + 2, n))
    fstack = fbuf[o + 2 * n + (dz + 2) * n:o + 2 * n + (dz + 2) * n + S]
    seg_out = ibuf[0:T]
    rpos = ibuf[T:2 * T]
    cpos = ibuf[2 * T:3 * T]
    ibuf[3 * T] = 0
    spos = ibuf[3 * T + 1:4 * T + 1]
    istack = ibuf[4 * T + 1:4 * T + 1 + 3 * S]
    masks_out = ubuf[0:T * nw].reshape((T, nw))
    words = ubuf[T * nw:T * nw + nw]
    ob = 8 * (4 * T + 1 + 3 * S)                         # restart and skip flags per step, then dom_ok (bool)
    rs = carve(ibuf, ob, T, np.bool_)
    sk = carve(ibuf, ob + T, T, np.bool_)
    dom_ok = carve(ibuf, ob + 2 * T, n, np.bool_)
    nseg, run = _skip_dense_core(cfg, Pk, flags, log_prior, pmask, Z, carry, max_skips, record_mu, mu_out,
                                 log_b, zprev, words, seg_out, masks_out, ll_out, rs, sk, other, work, ll, dom_ok)
    nr = np.int64(0)
    ns = np.int64(0)
    for t in range(T):
        if rs[t]:
            rpos[nr] = t
            nr += 1
        if sk[t]:
            spos[ns] = t
            ns += 1
    nc = 0
    for t in range(1, T):
        if seg_out[t] != seg_out[t - 1]:
            cpos[nc] = t
            nc += 1
    total = ll_out[0] + _pairwise_sum(ll_out, np.int64(1), T - 1, istack, fstack)
    o += 2 * n + (dz + 2) * n + S
    for k in range(n):
        fbuf[o + k] = log_b[k]                           # the filter's own copy of the final beliefs
    changed = T > 1 and seg_out[T - 1] != seg_out[T - 2]
    return STATUS_OK, np.int64(-1), nseg, True, nr, total, ns, run, changed, rs[T - 1], sk[T - 1], ll_out[T - 1]


# ----------------------------------------------------------------------------- kernels by dimension

_BY_DIM: dict[int, tuple[Any, Any, Any]] = {}
_BY_DIM_LOCK = threading.Lock()


def kernels_for(d: int) -> tuple[Any, Any, Any]:
    """``(run_one, run_batch, run_dense)`` for a phase-space bank of dimension ``d``.

    For ``d`` in :data:`FUSED_DIMS`, copies of the three compiled with that dimension's fused
    pass (``_linear_update_d{d}``) in the hot loop, made and compiled on first use (cached
    on disk as ``run_one_d{d}``, ...); otherwise (d = 2, symbol banks, d > 6) the module's
    own.  Same arguments, same results, bit for bit.
    """
    ks = _BY_DIM.get(d)
    if ks is not None:
        return ks
    if d not in FUSED_DIMS:
        return run_one, run_batch, run_dense
    with _BY_DIM_LOCK:
        ks = _BY_DIM.get(d)
        if ks is None:
            one = clone(run_one, f"run_one_d{d}", _linear_update_nd=globals()[f"_linear_update_d{d}"])
            ks = (one, clone(run_batch, f"run_batch_d{d}", run_one=one), clone(run_dense, f"run_dense_d{d}", run_one=one))
            _BY_DIM[d] = ks
    return ks


@njit(**_LEAF)
def _skip_dense_one(cfg, Pk, flags, log_prior, pmask, Z, carry, max_skips, record_mu, mu_out, log_b, zprev, words,
                    seg_out, masks_out, ll_out, restart_out, skip_out, other, work, ll, dom_ok):
    """:func:`_skip_dense_core` as a function of its own: :func:`run_batch_skip_dense`'s call (inlined into a parallel
    loop, the core cost a first batch twice the compile time: ≈ 11 s against ≈ 5 s)."""
    return _skip_dense_core(cfg, Pk, flags, log_prior, pmask, Z, carry, max_skips, record_mu, mu_out, log_b, zprev,
                            words, seg_out, masks_out, ll_out, restart_out, skip_out, other, work, ll, dom_ok)


@njit(parallel=True)
def run_batch_skip_dense(cfg, Pk, flags, log_prior, pmasks, Z, offsets, traj_policy, log_b, zprev, words, carry,
                         max_skips, record_mu, mu_out, seg_out, masks_out, ll_out, restart_out, skip_out, status_out):
    """:func:`run_batch_skip` for phase-space trajectories with nothing missing: :func:`_skip_dense_core` on each.

    The same arguments but ``dom``, ``logTk``, the symbols, ``missing`` and ``sprev`` (a phase-space
    batch with nothing missing has no use for them); the same results, bit for bit.
    """
    N = offsets.shape[0] - 1
    n = log_prior.shape[0]
    dz = zprev.shape[1]
    for i in prange(N):
        a = offsets[i]
        b = offsets[i + 1]
        fs = np.empty((dz + 4) * n)
        ok = np.empty(n, dtype=np.bool_)
        nseg, run = _skip_dense_one(cfg, Pk, flags, log_prior, pmasks[traj_policy[i]], Z[a:b], carry, max_skips,
                                    record_mu, mu_out[a:b] if record_mu else mu_out[0:0], log_b[i], zprev[i],
                                    words[i], seg_out[a:b], masks_out[a:b], ll_out[a:b], restart_out[a:b],
                                    skip_out[a:b], fs[0:n], fs[2 * n:].reshape((dz + 2, n)), fs[n:2 * n], ok)
        status_out[i, 0] = STATUS_OK
        status_out[i, 1] = -1
        status_out[i, 2] = nseg
        status_out[i, 3] = 1


_SKIP_BY_DIM: dict[tuple[int, bool], tuple[Any, Any]] = {}


def skip_kernels_for(d: int, plane: bool = False) -> tuple[Any, Any]:
    """``(run_skip_dense, run_batch_skip_dense)`` for a phase-space bank of dimension ``d`` (as :func:`kernels_for`).

    ``plane`` (d = 2 without step-scaled noise, the common case): copies whose core has only the
    written-out phase-plane pass (``run_skip_plane``, ``run_batch_skip_plane``: a first run
    compiles none of the general passes); for ``d`` in :data:`FUSED_DIMS`, copies with that
    dimension's fused pass (``run_skip_dense_d{d}``, ...); each made and compiled on first use,
    cached on disk under its name.  Otherwise the module's own.  Same arguments, same results,
    bit for bit.
    """
    key = (d, plane)
    ks = _SKIP_BY_DIM.get(key)
    if ks is not None:
        return ks
    if not plane and d not in FUSED_DIMS:
        return run_skip_dense, run_batch_skip_dense
    with _BY_DIM_LOCK:
        ks = _SKIP_BY_DIM.get(key)
        if ks is None:
            if plane:
                tag = "plane"
                upd = _skip_update_none
            else:
                tag = f"d{d}"
                upd = clone(_skip_update_general, f"_skip_update_general_d{d}",
                            _linear_update_nd=globals()[f"_linear_update_d{d}"])
            core = clone(_skip_dense_core, f"_skip_dense_core_{tag}", _skip_update_general=upd,
                         _skip_reset=_skip_reset_plane if plane else _skip_reset)
            one = clone(_skip_dense_one, f"_skip_dense_one_{tag}", _skip_dense_core=core)
            ks = (clone(run_skip_dense, f"run_skip_{'plane' if plane else 'dense_' + tag}", _skip_dense_core=core),
                  clone(run_batch_skip_dense, f"run_batch_skip_{'plane' if plane else 'dense_' + tag}",
                        _skip_dense_one=one))
            _SKIP_BY_DIM[key] = ks
    return ks
