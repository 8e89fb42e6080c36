"""Kernel of the windowed context (``filter_batch(..., window=W)``): models consistent with the last W transitions.

Works on a trajectory's per-model transition log-densities (stage 1 of the filter,
``ModelBank.transition_loglik``) and domain membership, so the since-reset filter's
kernels are not touched.  The NumPy reference twin is in ``tests/reference.py``.
"""

from __future__ import annotations

import numpy as np

from . import _kernels as K
from ._jit import njit


@njit
def window_run(L, D, log_prior, pmask, W, log_b, jlen, ll):
    """Windowed context sets and beliefs of one trajectory.

    ``L`` (T-1, n): ``log p_k(z_t | z_{t-1})`` in row ``t-1`` (``-inf``: ruled out, the
    domain of ``z_{t-1}`` included); ``D`` (T, n): domain holds ``z_t``; ``pmask`` (n,):
    the policy's models.  For each ``t`` with ``j = min(W, t)``: the context is the
    policy's models with finite density on each of the last ``j`` transitions; if none,
    the longest shorter window that leaves some model (``jlen[t]`` is the window used);
    with window 0 the models whose domain holds ``z_t``.  Outputs: ``log_b`` (T, n)
    normalised log beliefs ``∝ log prior + Σ window log-densities`` (``-inf`` outside);
    ``ll[t] = log Σ_k mu_{t-1}[k] p_k(z_t | z_{t-1})`` (0 at ``t = 0``).
    """
    T = D.shape[0]
    n = D.shape[1]
    run = np.zeros(n, dtype=np.int64)
    ring = np.empty((max(min(W, T), 1), n))   # rows (t - 1) % W: never more than T - 1 of them
    none = np.zeros(n)                  # the transition row at t = 0 (never read there)
    for t in range(T):
        if t == 0:
            jlen[t], ll[t] = window_step(none, D[t], log_prior, pmask, W, t, run, ring, log_b[0], log_b[t])
        else:
            jlen[t], ll[t] = window_step(L[t - 1], D[t], log_prior, pmask, W, t, run, ring, log_b[t - 1], log_b[t])


@njit
def window_step(Lrow, Drow, log_prior, pmask, W, t, run, ring, log_b_prev, log_b):
    """One observation of the windowed context, streaming: :func:`window_run`'s row ``t``.

    ``t`` counts observed points since the reset (0: the reset point, domain check only).
    ``Lrow`` (n,): the log-densities of the transition into this point (ignored at
    ``t = 0``); ``Drow`` (n,): its domain membership.  ``run`` (n,) and ``ring`` (W, n)
    are the state, updated in place: the length of each model's current run of finite
    densities and the last ``min(W, t)`` transition rows (row ``(s - 1) % W`` holds
    transition ``s``).  ``log_b_prev`` (n,): the beliefs after the previous point;
    ``log_b`` (n,) receives the new ones.  The same operations in the same order as
    :func:`window_run`, which is this step in a loop.  Returns ``(jlen, ll)``.
    """
    n = Drow.shape[0]
    if t > 0:
        r = (t - 1) % W
        for k in range(n):
            ring[r, k] = Lrow[k]
            if Lrow[k] > -np.inf:
                run[k] += 1
            else:
                run[k] = 0
    jmax = min(W, t)
    best = 0
    for k in range(n):
        if pmask[k] and log_prior[k] > -np.inf:
            rk = min(run[k], jmax)
            if rk > best:
                best = rk
    mx = -np.inf
    for k in range(n):
        v = -np.inf
        if pmask[k]:
            if best > 0:
                if run[k] >= best:
                    v = log_prior[k]
                    for s in range(t - best, t):
                        v += ring[s % W, k]
            elif Drow[k]:
                v = log_prior[k]
        log_b[k] = v
        if v > mx:
            mx = v
    if mx > -np.inf:
        tot = 0.0
        for k in range(n):
            if log_b[k] > -np.inf:
                tot += np.exp(log_b[k] - mx)
        c = mx + np.log(tot)
        for k in range(n):
            if log_b[k] > -np.inf:
                log_b[k] -= c
    ll = 0.0
    if t > 0:
        m2 = -np.inf
        for k in range(n):
            v = log_b_prev[k] + Lrow[k]
            if v > m2:
                m2 = v
        if m2 == -np.inf:
            ll = -np.inf
        else:
            tot = 0.0
            for k in range(n):
                v = log_b_prev[k] + Lrow[k]
                if v > -np.inf:
                    tot += np.exp(v - m2)
            ll = m2 + np.log(tot)
    return best, ll


class WindowState:
    """The streaming state of the windowed context of one filter (``ContextFilter(bank, window=W)``).

    Holds what :func:`window_step` needs between observations — the previous observed
    point, the run lengths, the ring of the last ``W`` transition rows, the count of
    observed points since the reset — and computes each new row of log-densities and
    domain tests with the filter's stage-1 kernels, as ``filter_batch(window=W)`` does.
    ``observe`` never changes the state before it has computed the new beliefs, so a
    caller can refuse an emptying observation (``on_empty="raise"``) by not calling
    ``commit``.
    """

    def __init__(self, pk, W: int):
        n = pk.log_prior.shape[0]
        self.pk = pk
        self.W = int(W)
        self.linear = pk.kind == K.KIND_LINEAR
        self.log_prior = np.ascontiguousarray(pk.log_prior)
        self.run = np.zeros(n, dtype=np.int64)
        self.ring = np.zeros((min(self.W, 16), n))  # grows (doubling, up to W rows) as points arrive
        self.t = -1                                  # observed points since the reset, minus one
        self.zbuf = np.zeros((2, max(pk.d, 1)))      # previous and current point (linear banks)
        self.sbuf = np.zeros(2, dtype=np.int64)      # previous and current symbol code (symbol banks)
        self.L = np.empty((1, n))
        self.D = np.empty((1, n), dtype=np.bool_)
        self.pmask = np.zeros(n, dtype=np.bool_)
        self._pending: tuple | None = None

    def start(self, pmask_row) -> np.ndarray:
        """A reset with a missing observation: every model of the policy at its normalised prior."""
        self.pmask = np.ascontiguousarray(np.asarray(pmask_row).astype(np.bool_))
        self.run = np.zeros_like(self.run)          # new arrays: a refused reset restores the old ones
        self.t = -1
        row = np.where(self.pmask, self.log_prior, -np.inf)
        fin = row[np.isfinite(row)]
        if fin.size:
            row = row - (fin.max() + np.log(np.sum(np.exp(fin - fin.max()))))
        return row

    def observe(self, z, s, log_b_prev):
        """The beliefs after observing ``z`` (linear) or symbol code ``s``; returns ``(log_b, jlen, ll, restarted)``.

        Call :meth:`commit` to make it the state."""
        pk = self.pk
        t = self.t + 1
        n = self.log_prior.shape[0]
        L, D = self.L, self.D
        if self.linear:
            zb = np.empty_like(self.zbuf)
            zb[0] = self.zbuf[1]
            zb[1] = z
            if t > 0:
                K.linear_loglik_pairs(pk.P, pk.d, pk.m, pk.flags, zb[0:1], zb[1:2], L)
            K.domain_contains(pk.P, pk.d, pk.m, pk.flags, zb[1:2], D)
            pend = zb
        else:
            sb = np.array([self.sbuf[1], s], dtype=np.int64)
            if t > 0:
                K.markov_loglik_pairs(pk.logT, sb[0:1], sb[1:2], L)
                L[0, ~pk.dom[sb[0]]] = -np.inf
            D[0] = pk.dom[sb[1]]
            pend = sb
        run = self.run.copy()
        R = self.ring.shape[0]
        if t > 0 and t - 1 >= R and R < self.W:
            # not wrapped yet (t - 1 < W): rows 0 … R-1 hold transitions 1 … R, in order; row t - 1 is next
            ring = np.zeros((min(self.W, 2 * R), n))
            ring[:R] = self.ring
        else:
            ring = self.ring.copy()
        log_b = np.empty(n)
        jlen, ll = window_step(L[0], D[0], self.log_prior, self.pmask, self.W, t, run, ring,
                               np.ascontiguousarray(log_b_prev), log_b)
        self._pending = (t, run, ring, pend)
        return log_b, int(jlen), float(ll), bool(jlen < min(self.W, t))

    def commit(self) -> None:
        """Make the last :meth:`observe` the state."""
        assert self._pending is not None, "commit() without a pending observe()"
        t, run, ring, pend = self._pending
        self.t, self.run, self.ring = t, run, ring
        if self.linear:
            self.zbuf = pend
        else:
            self.sbuf = pend
        self._pending = None
