"""Numba kernels of the context filter (private).

Two stages, as in the design notes of the package:

* **stage 1** turns a bank and an observation pair into per-model transition
  log-densities, ``-inf`` meaning "this model cannot have produced the transition"
  (outside the domain or outside the bounded noise): :func:`linear_loglik`,
  :func:`domain_all`;
* **stage 2** is set membership + Bayes in log space over those numbers:
  :func:`step`'s update pass, :func:`finish` (normalise), :func:`restart`.

Dead models are skipped: once the context narrows, a step costs only what the
survivors cost.  The kernels see
packed arrays only (layout in :func:`layout`), are deterministic and write into arrays
given by the caller.  All sums run in the written order and ``fastmath`` is off, so a
membership test gives the same answer, bit for bit, as the NumPy twins in the tests.

Continuous parameters: ``P`` of shape ``(n, R)``, one row of ``R`` scalars per model.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from ._jit import njit

# kinds of bank
KIND_LINEAR = 0
KIND_MARKOV = 1

# on_empty codes
EMPTY_RESET = 0
EMPTY_KEEP = 1
EMPTY_RAISE = 2

# status codes returned by the kernels
STATUS_OK = 0
STATUS_EMPTY = 1

# flag indices (which checks the bank needs at all)
F_NOISE_ELL = 0   # some model has an ellipsoidal noise bound
F_NOISE_BOX = 1   # some model has a box noise bound
F_DOM_BOX = 2     # some model has a box domain
F_DOM_ELL = 3     # some model has an ellipsoid domain
N_FLAGS = 4

# cfg indices (the small integers every step needs, in one array: fewer arguments to unbox)
C_KIND = 0
C_D = 1
C_M = 2
C_ON_EMPTY = 3
N_CFG = 4

# below this, exp() is exactly 0.0 in double precision (exp(-745.14) rounds to 0):
# skipping the call changes no bit and avoids libm's slow path for tiny results
EXP_CUTOFF = -746.0


def layout(d: int, m: int) -> dict:
    """Column offsets of the continuous parameter matrix for dimension ``d`` and ``m`` facets."""
    off = {}
    pos = 0
    for name, size in (("A", d * d), ("b", d), ("Linv", d * d), ("r2", 1), ("nh", d), ("logc", 1),
                       ("lo", d), ("hi", d), ("ec", d), ("eL", d * d), ("H", m * d), ("h", m)):
        off[name] = (pos, size)
        pos += size
    off["_rows"] = pos
    return off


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


# ----------------------------------------------------------------------------- stage 1
#
# The per-model code sits inside the loop over models (not in a helper called per
# model): a numba call with array arguments costs atomic reference counting, which
# would dominate the few flops a model needs.

@njit
def domain_all(P, d, m, flags, y, out):
    """``out[k]`` = does model k's (closed) domain hold ``y``?  NaN never does."""
    n = P.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    box = flags[F_DOM_BOX] != 0
    ell = flags[F_DOM_ELL] != 0
    for k in range(n):
        ok = True
        if box:
            for i in range(d):
                if not (P[k, olo + i] <= y[i] and y[i] <= P[k, ohi + i]):
                    ok = False
                    break
        if ok:
            for r in range(m):
                acc = 0.0
                for i in range(d):
                    acc = acc + P[k, oH + r * d + i] * y[i]
                if not (acc <= P[k, oh + r]):
                    ok = False
                    break
        if ok and ell:
            q = 0.0
            for i in range(d):
                z = 0.0
                for j in range(i + 1):            # eL is lower triangular
                    z = z + P[k, oeL + i * d + j] * (y[j] - P[k, oec + j])
                q = q + z * z
            ok = q <= 1.0
        out[k] = ok


@njit
def linear_loglik(P, d, m, flags, y0, y1, log_b, out, w):
    """Stage 1, continuous: ``out[k] = log p_k(y1 | y0)`` for the models alive in ``log_b``.

    ``-inf`` when ``y1`` is outside model k's domain or the residual
    ``w = y1 - A_k y0 - b_k`` outside its noise support, and for models already ruled
    out (``log_b[k] = -inf``).  ``y0``'s own domain is not checked (the filter checked it
    when it arrived).  ``w`` is ``(d,)`` scratch.
    """
    n = P.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    box = flags[F_DOM_BOX] != 0
    ell = flags[F_DOM_ELL] != 0
    nbox = flags[F_NOISE_BOX] != 0
    nell = flags[F_NOISE_ELL] != 0
    if d == 2:
        _linear_loglik_2d(P, m, box, ell, nbox, nell, y0, y1, log_b, out)
        return
    for k in range(n):
        out[k] = -np.inf
        if log_b[k] == -np.inf:
            continue
        # domain of y1
        ok = True
        if box:
            for i in range(d):
                if not (P[k, olo + i] <= y1[i] and y1[i] <= P[k, ohi + i]):
                    ok = False
                    break
        if ok:
            for r in range(m):
                acc = 0.0
                for i in range(d):
                    acc = acc + P[k, oH + r * d + i] * y1[i]
                if not (acc <= P[k, oh + r]):
                    ok = False
                    break
        if ok and ell:
            q = 0.0
            for i in range(d):
                z = 0.0
                for j in range(i + 1):
                    z = z + P[k, oeL + i * d + j] * (y1[j] - P[k, oec + j])
                q = q + z * z
            ok = q <= 1.0
        if not ok:
            continue
        # residual w_i = y1_i - (b_i + sum_j A_ij y0_j)
        for i in range(d):
            acc = P[k, ob + i]
            for j in range(d):
                acc = acc + P[k, oA + i * d + j] * y0[j]
            w[i] = y1[i] - acc
        if nbox:
            for i in range(d):
                if not (abs(w[i]) <= P[k, onh + i]):
                    ok = False
                    break
            if not ok:
                continue
        # q = |Linv w|^2 (Linv lower triangular; zero for uniform noise)
        q = 0.0
        for i in range(d):
            z = 0.0
            for j in range(i + 1):
                z = z + P[k, oL + i * d + j] * w[j]
            q = q + z * z
        if nell and not (q <= P[k, orr]):
            continue
        v = P[k, oc] - 0.5 * q
        if v > -np.inf:            # NaN from absurd inputs counts as impossible
            out[k] = v


@njit
def _linear_loglik_2d(P, m, box, ell, nbox, nell, y0, y1, log_b, out):
    """:func:`linear_loglik` written out for the phase plane (d = 2), the common case.

    Same operations in the same order as the generic loops (bit-identical results),
    with the loops over coordinates unrolled by hand so that the compiler keeps every
    value in registers.
    """
    n = P.shape[0]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(2, m)
    y00 = y0[0]
    y01 = y0[1]
    y10 = y1[0]
    y11 = y1[1]
    for k in range(n):
        out[k] = -np.inf
        if log_b[k] == -np.inf:
            continue
        if box:
            if not (P[k, olo] <= y10 and y10 <= P[k, ohi] and P[k, olo + 1] <= y11 and y11 <= P[k, ohi + 1]):
                continue
        ok = True
        for r in range(m):
            acc = 0.0
            acc = acc + P[k, oH + 2 * r] * y10
            acc = acc + P[k, oH + 2 * r + 1] * y11
            if not (acc <= P[k, oh + r]):
                ok = False
                break
        if not ok:
            continue
        if ell:
            e0 = y10 - P[k, oec]
            e1 = y11 - P[k, oec + 1]
            z0 = 0.0 + P[k, oeL] * e0
            z1 = (0.0 + P[k, oeL + 2] * e0) + P[k, oeL + 3] * e1
            q = (0.0 + z0 * z0) + z1 * z1
            if not (q <= 1.0):
                continue
        a0 = (P[k, ob] + P[k, oA] * y00) + P[k, oA + 1] * y01
        a1 = (P[k, ob + 1] + P[k, oA + 2] * y00) + P[k, oA + 3] * y01
        w0 = y10 - a0
        w1 = y11 - a1
        if nbox:
            if not (abs(w0) <= P[k, onh] and abs(w1) <= P[k, onh + 1]):
                continue
        z0 = 0.0 + P[k, oL] * w0
        z1 = (0.0 + P[k, oL + 2] * w0) + P[k, oL + 3] * w1
        q = (0.0 + z0 * z0) + z1 * z1
        if nell and not (q <= P[k, orr]):
            continue
        v = P[k, oc] - 0.5 * q
        if v > -np.inf:
            out[k] = v


@njit
def linear_loglik_pairs(P, d, m, flags, Y0, Y1, out):
    """Stage 1 over many pairs: ``out[t, k] = log p_k(Y1[t] | Y0[t])``; also checks ``Y0[t]``'s domain."""
    n = P.shape[0]
    w = np.empty(max(d, 1))
    alive = np.zeros(n)
    dom0 = np.empty(n, dtype=np.bool_)
    for t in range(Y0.shape[0]):
        domain_all(P, d, m, flags, Y0[t], dom0)
        for k in range(n):
            alive[k] = 0.0 if dom0[k] else -np.inf
        linear_loglik(P, d, m, flags, Y0[t], Y1[t], alive, out[t], w)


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


# ----------------------------------------------------------------------------- stage 2

@njit
def finish(log_b, mx):
    """Normalise ``log_b`` in place given its largest finite entry ``mx``; return the log normaliser."""
    n = log_b.shape[0]
    s = 0.0
    for k in range(n):
        v = log_b[k] - mx
        if v >= EXP_CUTOFF:
            s += np.exp(v)
    lse = mx + np.log(s)
    for k in range(n):
        if log_b[k] > -np.inf:
            log_b[k] = log_b[k] - lse
    return lse


@njit
def normalise(log_b):
    """Shift ``log_b`` so that ``sum(exp(log_b)) == 1``; return (count alive, log normaliser).

    ``-inf`` entries stay ``-inf``.  With nothing alive returns ``(0, -inf)``.
    """
    mx = -np.inf
    alive = 0
    for k in range(log_b.shape[0]):
        v = log_b[k]
        if v > -np.inf:
            alive += 1
            if v > mx:
                mx = v
    if alive == 0:
        return 0, -np.inf
    return alive, finish(log_b, mx)


@njit
def restart(log_b, log_prior, pmask, dom_ok):
    """``log_b`` <- priors of the models with ``pmask & dom_ok``, normalised. Returns count."""
    n = log_b.shape[0]
    for k in range(n):
        if pmask[k] and dom_ok[k]:
            log_b[k] = log_prior[k]
        else:
            log_b[k] = -np.inf
    alive, lse = normalise(log_b)
    return alive


@njit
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


# ----------------------------------------------------------------------------- one step

@njit(inline="always")
def step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev, sprev, has_prev, z, s, w, ll, dom_ok, words):
    """Advance the filter by one (non-missing) observation, in one pass over the live models.

    Continuous banks use ``z`` (``(d,)``) and ``zprev``; symbol banks ``s`` and
    ``sprev[0]``.  Mutates ``log_b``, the previous-observation buffers and ``words``
    (the bit mask of the context set); ``w`` ``(d,)``, ``ll`` ``(n,)`` and ``dom_ok``
    ``(n,)`` are scratch.

    Returns (status, log likelihood, restarted, changed); status is STATUS_EMPTY only
    when the set emptied under EMPTY_RAISE (``log_b`` is then all ``-inf``: the caller
    restores its copy).
    """
    n = log_b.shape[0]
    kind = cfg[C_KIND]
    d = cfg[C_D]
    m = cfg[C_M]
    on_empty = cfg[C_ON_EMPTY]
    if kind == KIND_LINEAR:
        if has_prev and d == 2:
            # called directly (not through linear_loglik) so that the compiler inlines
            # it: a non-inlined call with array arguments costs more than the models
            _linear_loglik_2d(P, m, flags[F_DOM_BOX] != 0, flags[F_DOM_ELL] != 0, flags[F_NOISE_BOX] != 0,
                              flags[F_NOISE_ELL] != 0, zprev, z, log_b, ll)
        elif has_prev:
            linear_loglik(P, d, m, flags, zprev, z, log_b, ll, w)
        else:
            domain_all(P, d, m, flags, z, dom_ok)
            for k in range(n):
                ll[k] = 0.0 if dom_ok[k] else -np.inf
    before = 0
    after = 0
    mx = -np.inf
    for k in range(n):
        lb = log_b[k]
        if lb == -np.inf:
            continue
        before += 1
        if kind == KIND_LINEAR:
            v = lb + ll[k]
        elif has_prev:
            v = lb + logT[sprev[0], s, k]
        else:
            v = lb if dom[s, k] else -np.inf
        if v > -np.inf:
            after += 1
            if v > mx:
                mx = v
        else:
            v = -np.inf
        log_b[k] = v
    status = STATUS_OK
    restarted = False
    lik = -np.inf
    if after > 0:
        lik = finish(log_b, mx)
        if not has_prev:
            lik = 0.0   # a first observation carries no transition density
    elif on_empty == EMPTY_RESET:      # emptied now, or empty already: (re)try a restart
        _fill_dom_ok(cfg, P, flags, dom, z, s, dom_ok)
        restart(log_b, log_prior, pmask, dom_ok)
        restarted = True
    elif before > 0 and on_empty == EMPTY_RAISE:
        status = STATUS_EMPTY
    if kind == KIND_LINEAR:
        for i in range(d):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    changed = False
    if after != before or restarted:
        changed = mask_words(log_b, words)
    return status, lik, restarted, changed


@njit
def start(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing0, z, s, dom_ok, words):
    """Reset: context = models of the policy whose domain holds the observation.

    With a missing first observation every model of the policy stays (nothing rules any
    out); the first real observation then acts as the reset observation.  Returns
    (count alive, has_prev, changed).
    """
    n = log_b.shape[0]
    if missing0:
        for k in range(n):
            dom_ok[k] = True
        alive = restart(log_b, log_prior, pmask, dom_ok)
        return alive, False, mask_words(log_b, words)
    _fill_dom_ok(cfg, P, flags, dom, z, s, dom_ok)
    alive = restart(log_b, log_prior, pmask, dom_ok)
    if cfg[C_KIND] == KIND_LINEAR:
        for i in range(cfg[C_D]):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    return alive, True, mask_words(log_b, words)


# ----------------------------------------------------------------------------- whole runs

@njit
def _record_mu(log_b, row):
    for k in range(log_b.shape[0]):
        v = log_b[k]
        row[k] = np.exp(v) if v >= EXP_CUTOFF else 0.0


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
    nw = masks_out.shape[1]
    w = np.empty(max(cfg[C_D], 1))
    ll = np.empty(n)
    dom_ok = np.empty(n, dtype=np.bool_)
    linear = cfg[C_KIND] == KIND_LINEAR
    s0 = 0 if linear else Sy[0]
    alive, has_prev, ch = start(cfg, P, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing[0], Z[0], s0,
                                dom_ok, words)
    if alive == 0 and cfg[C_ON_EMPTY] == EMPTY_RAISE:
        return STATUS_EMPTY, 0, 0, has_prev
    for wi in range(nw):
        masks_out[0, wi] = words[wi]
    nseg = 1
    seg_out[0] = 0
    ll_out[0] = 0.0 if alive > 0 else -np.inf
    restart_out[0] = False
    if record_mu:
        _record_mu(log_b, mu_out[0])
    for t in range(1, T):
        restart_out[t] = False
        if missing[t]:
            ll_out[t] = 0.0
        else:
            if linear:
                st, lik, rs, ch = step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev, sprev, has_prev,
                                       Z[t], 0, w, ll, dom_ok, words)
            else:
                st, lik, rs, ch = step(cfg, P, flags, logT, dom, log_prior, pmask, log_b, zprev, sprev, has_prev,
                                       Z[0], Sy[t], w, ll, dom_ok, words)
            has_prev = True
            if st != STATUS_OK:
                return st, t, nseg, has_prev
            ll_out[t] = lik
            restart_out[t] = rs
            if ch:
                for wi in range(nw):
                    masks_out[nseg, wi] = words[wi]
                nseg += 1
        seg_out[t] = nseg - 1
        if record_mu:
            _record_mu(log_b, mu_out[t])
    return STATUS_OK, -1, nseg, has_prev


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
        if linear:
            Zi = Z[a:b]
            Si = Sy[0:1]
        else:
            Zi = Z[0:1]
            Si = Sy[a:b]
        mu_i = mu_out[a:b] if record_mu else mu_out[0:0]
        st, at, nseg, hp = run_one(cfg, P, flags, logT, dom, log_prior, pmasks[traj_policy[i]], Zi, Si,
                                   missing[a:b], log_b[i], zprev[i], sprev[i], words[i], record_mu, mu_i,
                                   seg_out[a:b], masks_out[a:b], ll_out[a:b], restart_out[a:b])
        status_out[i, 0] = st
        status_out[i, 1] = at
        status_out[i, 2] = nseg
        status_out[i, 3] = 1 if hp else 0
