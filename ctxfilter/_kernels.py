"""Numba kernels of the context filter (private).

Two stages, as in the design notes of the package:

* **stage 1** turns a bank and an observation pair into per-model transition
  log-densities, ``-inf`` meaning "this model cannot have produced the transition"
  (outside the domain or outside the bounded noise);
* **stage 2** is generic set membership + Bayes in log space over those numbers.

The kernels see packed arrays only (see :mod:`ctxfilter.bank` for the layout).  They are
deterministic, allocate nothing that depends on the data except their scratch, and
write into arrays given by the caller.  All sums run in the written order and
``fastmath`` is off, so a membership test gives the same answer, bit for bit, as the
NumPy twins in the tests.

Continuous parameter matrix ``P`` has shape ``(R, n)``: one column per model, one row
per scalar parameter (structure of arrays, so the loops over models vectorise).  Row
offsets are given by :func:`layout`.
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


def layout(d: int, m: int) -> dict:
    """Row offsets of the continuous parameter matrix for dimension ``d`` and ``m`` facets."""
    off = {}
    pos = 0
    for name, size in (("A", d * d), ("b", d), ("Linv", d * d), ("r2", 1), ("nh", d), ("logc", 1),
                       ("lo", d), ("hi", d), ("ec", d), ("eL", d * d), ("H", m * d), ("h", m)):
        off[name] = (pos, size)
        pos += size
    off["_rows"] = pos
    return off


@njit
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


@njit
def domain_violation(P, d, m, flags, y, viol, acc, acc2):
    """Write into ``viol[k]`` a number that is ``<= 0`` iff ``y`` lies in the domain of model k.

    NaN never passes (callers test ``viol <= 0``).  ``acc``, ``acc2`` are ``(n,)`` scratch.
    """
    n = P.shape[1]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    for k in range(n):
        viol[k] = -1.0
    if flags[F_DOM_BOX]:
        for i in range(d):
            yi = y[i]
            for k in range(n):
                v = max(P[olo + i, k] - yi, yi - P[ohi + i, k])
                viol[k] = max(viol[k], v)
    for r in range(m):
        for k in range(n):
            acc[k] = 0.0
        for i in range(d):
            yi = y[i]
            for k in range(n):
                acc[k] = acc[k] + P[oH + r * d + i, k] * yi
        for k in range(n):
            viol[k] = max(viol[k], acc[k] - P[oh + r, k])
    if flags[F_DOM_ELL]:
        # q = |eL (y - c)|^2, inside iff q <= 1
        for k in range(n):
            acc[k] = 0.0
        for i in range(d):
            # z_i = sum_j eL[i, j] (y_j - c_j)
            for k in range(n):
                acc2[k] = 0.0
            for j in range(d):
                yj = y[j]
                for k in range(n):
                    acc2[k] = acc2[k] + P[oeL + i * d + j, k] * (yj - P[oec + j, k])
            for k in range(n):
                acc[k] = acc[k] + acc2[k] * acc2[k]
        for k in range(n):
            viol[k] = max(viol[k], acc[k] - 1.0)


@njit
def linear_loglik(P, d, m, flags, y0, y1, out, w, acc, viol):
    """Stage 1, continuous: ``out[k] = log p_k(y1 | y0)`` for every model (``-inf`` if impossible).

    Checks ``y1`` against the domain (``y0`` is assumed to have been checked when it
    was observed).  Scratch: ``w`` ``(d, n)``, ``acc`` and ``viol`` ``(n,)``.
    """
    n = P.shape[1]
    oA, ob, oL, orr, onh, oc, olo, ohi, oec, oeL, oH, oh = _offsets(d, m)
    # residual w_i = y1_i - (b_i + sum_j A_ij y0_j)
    for i in range(d):
        for k in range(n):
            acc[k] = P[ob + i, k]
        for j in range(d):
            y0j = y0[j]
            for k in range(n):
                acc[k] = acc[k] + P[oA + i * d + j, k] * y0j
        y1i = y1[i]
        for k in range(n):
            w[i, k] = y1i - acc[k]
    domain_violation(P, d, m, flags, y1, viol, acc, out)
    # quadratic form q = |Linv w|^2 (Linv = 0 for uniform noise)
    for k in range(n):
        out[k] = 0.0
    for i in range(d):
        for k in range(n):
            acc[k] = 0.0
        for j in range(d):
            for k in range(n):
                acc[k] = acc[k] + P[oL + i * d + j, k] * w[j, k]
        for k in range(n):
            out[k] = out[k] + acc[k] * acc[k]
    if flags[F_NOISE_ELL]:
        for k in range(n):
            viol[k] = max(viol[k], out[k] - P[orr, k])
    if flags[F_NOISE_BOX]:
        for i in range(d):
            for k in range(n):
                viol[k] = max(viol[k], abs(w[i, k]) - P[onh + i, k])
    for k in range(n):
        if viol[k] <= 0.0:
            out[k] = P[oc, k] - 0.5 * out[k]
        else:
            out[k] = -np.inf


@njit
def linear_loglik_pairs(P, d, m, flags, Y0, Y1, out):
    """Stage 1 over many pairs: ``out[t, k] = log p_k(Y1[t] | Y0[t])``; also checks ``Y0[t]``'s domain."""
    n = P.shape[1]
    w = np.empty((d, n))
    acc = np.empty(n)
    viol = np.empty(n)
    v0 = np.empty(n)
    for t in range(Y0.shape[0]):
        linear_loglik(P, d, m, flags, Y0[t], Y1[t], out[t], w, acc, viol)
        domain_violation(P, d, m, flags, Y0[t], v0, acc, viol)
        for k in range(n):
            if not (v0[k] <= 0.0):
                out[t, k] = -np.inf


@njit
def domain_contains(P, d, m, flags, Y, out):
    """``out[t, k]`` = does model k's domain contain ``Y[t]``."""
    n = P.shape[1]
    acc = np.empty(n)
    acc2 = np.empty(n)
    viol = np.empty(n)
    for t in range(Y.shape[0]):
        domain_violation(P, d, m, flags, Y[t], viol, acc, acc2)
        for k in range(n):
            out[t, k] = viol[k] <= 0.0


@njit
def markov_loglik_pairs(logT, S0, S1, out):
    """Stage 1, symbols: ``out[t, k] = log P_k[S0[t], S1[t]]`` (``-inf`` outside the domain)."""
    n = logT.shape[2]
    for t in range(S0.shape[0]):
        for k in range(n):
            out[t, k] = logT[S0[t], S1[t], k]


# ----------------------------------------------------------------------------- stage 2

@njit
def normalise(log_b):
    """Shift ``log_b`` so that ``sum(exp(log_b)) == 1``; return (count alive, log normaliser).

    ``-inf`` entries stay ``-inf``.  With nothing alive returns ``(0, -inf)`` and leaves
    the array as it is.
    """
    n = log_b.shape[0]
    mx = -np.inf
    alive = 0
    for k in range(n):
        v = log_b[k]
        if v > -np.inf:
            alive += 1
            if v > mx:
                mx = v
    if alive == 0:
        return 0, -np.inf
    s = 0.0
    for k in range(n):
        v = log_b[k]
        if v > -np.inf:
            s += np.exp(v - mx)
    lse = mx + np.log(s)
    for k in range(n):
        if log_b[k] > -np.inf:
            log_b[k] = log_b[k] - lse
    return alive, lse


@njit
def bayes_step(log_b, ll):
    """Stage 2: ``log_b <- normalise(log_b + ll)``; models with ``ll = -inf`` leave for good.

    ``log_b`` must be normalised on entry.  Returns (alive before, alive after, log
    predictive likelihood ``log sum_k b_k p_k``).  When every model is ruled out,
    ``log_b`` becomes all ``-inf`` and the likelihood is ``-inf``.
    """
    n = log_b.shape[0]
    before = 0
    for k in range(n):
        if log_b[k] > -np.inf:
            before += 1
            v = log_b[k] + ll[k]
            # ll is never +inf or NaN for a valid bank; guard anyway so that NaN rules out
            if not (v > -np.inf):
                v = -np.inf
            log_b[k] = v
    after, lse = normalise(log_b)
    if after == 0:
        for k in range(n):
            log_b[k] = -np.inf
    return before, after, lse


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


# ----------------------------------------------------------------------------- one step

@njit
def step(kind, P, d, m, flags, logT, dom, log_prior, pmask, on_empty,
         log_b, zprev, sprev, has_prev, z, s, ll, w, acc, viol, dom_ok):
    """Advance the filter by one (non-missing) observation.

    Continuous banks use ``z`` (shape ``(d,)``) and ``zprev``; symbol banks use ``s`` and
    ``sprev[0]``.  Mutates ``log_b`` and the previous-observation buffers.

    Returns (status, log likelihood, restarted) where status is STATUS_EMPTY only when
    the set emptied under ``on_empty = EMPTY_RAISE`` (state then left ruled-out, the
    caller restores it).
    """
    n = log_b.shape[0]
    alive_before = 0
    for k in range(n):
        if log_b[k] > -np.inf:
            alive_before += 1
    restarted = False
    # domain membership of the new observation (needed for first observations and restarts)
    if kind == KIND_LINEAR:
        if has_prev:
            linear_loglik(P, d, m, flags, zprev, z, ll, w, acc, viol)
        else:
            domain_violation(P, d, m, flags, z, viol, acc, ll)
            for k in range(n):
                ll[k] = 0.0 if viol[k] <= 0.0 else -np.inf
    else:
        if has_prev:
            for k in range(n):
                ll[k] = logT[sprev[0], s, k]
        else:
            for k in range(n):
                ll[k] = 0.0 if dom[s, k] else -np.inf
    status = STATUS_OK
    if alive_before == 0:
        # empty context: "keep" stays empty; "reset" retries a restart at each observation
        lik = -np.inf
        if on_empty == EMPTY_RESET:
            _fill_dom_ok(kind, P, d, m, flags, dom, z, s, dom_ok, viol, acc, ll)
            restart(log_b, log_prior, pmask, dom_ok)
            restarted = True
    else:
        before, after, lik = bayes_step(log_b, ll)
        if not has_prev and after > 0:
            lik = 0.0   # a first observation carries no transition density
        if after == 0:
            if on_empty == EMPTY_RESET:
                _fill_dom_ok(kind, P, d, m, flags, dom, z, s, dom_ok, viol, acc, ll)
                restart(log_b, log_prior, pmask, dom_ok)
                restarted = True
            elif on_empty == EMPTY_RAISE:
                status = STATUS_EMPTY
    if kind == KIND_LINEAR:
        for i in range(d):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    return status, lik, restarted


@njit
def _fill_dom_ok(kind, P, d, m, flags, dom, z, s, dom_ok, viol, acc, acc2):
    n = dom_ok.shape[0]
    if kind == KIND_LINEAR:
        domain_violation(P, d, m, flags, z, viol, acc, acc2)
        for k in range(n):
            dom_ok[k] = viol[k] <= 0.0
    else:
        for k in range(n):
            dom_ok[k] = dom[s, k]


@njit
def start(kind, P, d, m, flags, dom, log_prior, pmask, log_b, zprev, sprev, missing0, z, s, dom_ok, viol, acc, acc2):
    """Reset: context = models of the policy whose domain holds the observation.

    With a missing first observation every model of the policy stays (nothing rules any
    out); the first real observation then acts as the reset observation.  Returns
    (count alive, has_prev).
    """
    n = log_b.shape[0]
    if missing0:
        for k in range(n):
            dom_ok[k] = True
        return restart(log_b, log_prior, pmask, dom_ok), False
    _fill_dom_ok(kind, P, d, m, flags, dom, z, s, dom_ok, viol, acc, acc2)
    alive = restart(log_b, log_prior, pmask, dom_ok)
    if kind == KIND_LINEAR:
        for i in range(d):
            zprev[i] = z[i]
    else:
        sprev[0] = s
    return alive, True


# ----------------------------------------------------------------------------- whole runs

@njit
def run_one(kind, P, d, m, flags, logT, dom, log_prior, pmask, on_empty,
            Z, Sy, missing, log_b, zprev, sprev, record_mu,
            mu_out, seg_out, masks_out, ll_out, restart_out):
    """Filter one trajectory: reset with observation 0, then update with the rest.

    Outputs (length T = len(missing)): ``seg_out[t]`` = index of the context segment
    (a new segment starts whenever the set changes), ``masks_out[j]`` = bit mask of
    segment j, ``ll_out[t]`` = log likelihood of observation t (0 for missing ones and
    for the reset observation), ``restart_out[t]`` = an on-empty restart happened,
    ``mu_out[t]`` = beliefs (when ``record_mu``).

    Returns (status, step where the status arose or -1, number of segments, has_prev).
    """
    T = missing.shape[0]
    n = log_b.shape[0]
    w = np.empty((max(d, 1), n))
    acc = np.empty(n)
    viol = np.empty(n)
    ll = np.empty(n)
    dom_ok = np.empty(n, dtype=np.bool_)
    nw = masks_out.shape[1]
    words = np.zeros(nw, dtype=np.uint64)
    # Z is a (1, 1) dummy for symbol banks, Sy a (1,) dummy for continuous ones
    s0 = Sy[0] if kind == KIND_MARKOV else 0
    z0 = Z[0]
    alive, has_prev = start(kind, P, d, m, flags, dom, log_prior, pmask, log_b, zprev, sprev,
                            missing[0], z0, s0, dom_ok, viol, acc, ll)
    if alive == 0 and on_empty == EMPTY_RAISE:
        return STATUS_EMPTY, 0, 0, has_prev
    mask_words(log_b, words)
    for wi in range(nw):
        masks_out[0, wi] = words[wi]
    nseg = 1
    seg_out[0] = 0
    ll_out[0] = 0.0 if alive > 0 else -np.inf
    restart_out[0] = False
    if record_mu:
        for k in range(n):
            mu_out[0, k] = np.exp(log_b[k])
    for t in range(1, T):
        restart_out[t] = False
        if missing[t]:
            ll_out[t] = 0.0
        else:
            st = 0
            if kind == KIND_LINEAR:
                st, lik, rs = step(kind, P, d, m, flags, logT, dom, log_prior, pmask, on_empty,
                                   log_b, zprev, sprev, has_prev, Z[t], 0, ll, w, acc, viol, dom_ok)
            else:
                st, lik, rs = step(kind, P, d, m, flags, logT, dom, log_prior, pmask, on_empty,
                                   log_b, zprev, sprev, has_prev, z0, Sy[t], ll, w, acc, viol, dom_ok)
            has_prev = True
            if st != STATUS_OK:
                return st, t, nseg, has_prev
            ll_out[t] = lik
            restart_out[t] = rs
            if mask_words(log_b, words):
                for wi in range(nw):
                    masks_out[nseg, wi] = words[wi]
                nseg += 1
        seg_out[t] = nseg - 1
        if record_mu:
            for k in range(n):
                mu_out[t, k] = np.exp(log_b[k])
    return STATUS_OK, -1, nseg, has_prev


@njit(parallel=True)
def run_batch(kind, P, d, m, flags, logT, dom, log_prior, pmasks, on_empty,
              Z, Sy, missing, offsets, traj_policy, log_b, zprev, sprev, record_mu,
              mu_out, seg_out, masks_out, ll_out, restart_out, status_out):
    """``run_one`` on every trajectory ``i`` (rows ``offsets[i]:offsets[i+1]``), in parallel.

    ``log_b`` ``(N, n)``, ``zprev`` ``(N, d)``, ``sprev`` ``(N, 1)`` hold each trajectory's
    state; ``status_out`` ``(N, 4)`` receives (status, step, segments, has_prev).
    """
    N = offsets.shape[0] - 1
    for i in prange(N):
        a = offsets[i]
        b = offsets[i + 1]
        if kind == KIND_LINEAR:
            Zi = Z[a:b]
            Si = Sy[0:1]
        else:
            Zi = Z[0:1]
            Si = Sy[a:b]
        mu_i = mu_out[a:b] if record_mu else mu_out[0:0]
        st, at, nseg, hp = run_one(kind, P, d, m, flags, logT, dom, log_prior, pmasks[traj_policy[i]],
                                   on_empty, Zi, Si, missing[a:b], log_b[i], zprev[i], sprev[i],
                                   record_mu, mu_i, seg_out[a:b], masks_out[a:b], ll_out[a:b],
                                   restart_out[a:b])
        status_out[i, 0] = st
        status_out[i, 1] = at
        status_out[i, 2] = nseg
        status_out[i, 3] = 1 if hp else 0
