"""Kernel of the windowed context (``filter_batch(..., window=W)``): models consistent with the last W transitions.

Works on a trajectory's per-model transition log-densities (stage 1 of the filter,
``ModelBank.transition_loglik``) and domain membership, so the since-reset filter's
kernels are not touched.  The NumPy reference twins are in ``tests/reference.py``
(``windowed_context``, by brute force, and ``windowed_context_exact``, with exact sums).

Cost.  A step is O(n) whatever the window: the state keeps, per model, the running sum
of its log-densities since the start of its current run of finite ones, for each of the
last ``W + 1`` transitions (a ring); the window's sum is the difference of two of them.
The sums are double-double (a ``(hi, lo)`` pair, error-free additions), so the
difference of two long running sums keeps all its digits: the window's sum is the
exactly rounded sum of its terms up to a few units of ``2**-106`` of the running sum
(measured: benchmarks/window_cost.py; tested against exact sums in tests/test_window.py).
A run whose running sum leaves float64's range (log-densities near ±1e308 per step) is
ruled out (``-inf``) rather than giving NaN.
"""

from __future__ import annotations

import numpy as np

from . import _kernels as K
from ._jit import njit


@njit
def window_run(L, D, log_prior, pmask, W, log_b, jlen, ll, run, ring):
    """Windowed context sets and beliefs of one trajectory.

    ``L`` (T-1, n): ``log p_k(z_t | z_{t-1})`` in row ``t-1`` (``-inf``: ruled out, the
    domain of ``z_{t-1}`` included); ``D`` (T, n): domain holds ``z_t``; ``pmask`` (n,):
    the policy's models.  For each ``t`` with ``j = min(W, t)``: the context is the
    policy's models with finite density on each of the last ``j`` transitions; if none,
    the longest shorter window that leaves some model (``jlen[t]`` is the window used);
    with window 0 the models whose domain holds ``z_t``.  Outputs: ``log_b`` (T, n)
    normalised log beliefs ``∝ log prior + Σ window log-densities`` (``-inf`` outside);
    ``ll[t] = log Σ_k mu_{t-1}[k] p_k(z_t | z_{t-1})`` (0 at ``t = 0``).  ``run`` (n,)
    int64 and ``ring`` (R, 2, n) with ``R = max(min(W + 1, T), 1)`` receive the final
    state (:func:`window_step`'s), from which a streaming filter can go on.
    """
    T = D.shape[0]
    n = D.shape[1]
    for k in range(n):
        run[k] = 0
    run_new = np.zeros(n, dtype=np.int64)
    row = np.zeros((2, n))
    none = np.zeros(n)                  # the transition row at t = 0 (never read there)
    for t in range(T):
        if t == 0:
            jlen[t], ll[t] = window_step(none, D[t], log_prior, pmask, W, t, run, ring, log_b[0], log_b[t],
                                         run_new, row)
        else:
            jlen[t], ll[t] = window_step(L[t - 1], D[t], log_prior, pmask, W, t, run, ring, log_b[t - 1], log_b[t],
                                         run_new, row)
        window_commit(t, run, ring, run_new, row)


@njit
def window_step(Lrow, Drow, log_prior, pmask, W, t, run, ring, log_b_prev, log_b, run_new, row):
    """One observation of the windowed context, streaming: :func:`window_run`'s row ``t``, in O(n).

    ``t`` counts observed points since the reset (0: the reset point, domain check only).
    ``Lrow`` (n,): the log-densities of the transition into this point (ignored at
    ``t = 0``); ``Drow`` (n,): its domain membership.  The state, read only here:
    ``run`` (n,), the length of each model's current run of finite densities, and
    ``ring`` (R, 2, n), row ``s % R`` holding, for transition ``s`` (one of the last
    ``min(W + 1, t)``), each model's running sum since the start of its run as a
    double-double ``(hi, lo)`` (rows of models not in a run are never read; ``R`` is
    ``W + 1`` or more than ``t - 1``).  ``log_b_prev`` (n,): the beliefs after the
    previous point; ``log_b`` (n,) receives the new ones, ``run_new`` (n,) and ``row``
    (2, n) the new state's run lengths and transition row, which :func:`window_commit`
    makes the state (a caller that refuses the observation just does not commit).
    Returns ``(jlen, ll)``.
    """
    n = Drow.shape[0]
    R = ring.shape[0]
    if t > 0:
        rp = (t - 1) % R
        for k in range(n):
            x = Lrow[k]
            if x > -np.inf:
                run_new[k] = run[k] + 1
                hi = 0.0
                lo = 0.0
                if run[k] > 0:
                    hi = ring[rp, 0, k]
                    lo = ring[rp, 1, k]
                # (hi, lo) + x: two-sum, then renormalise (fast two-sum)
                s = hi + x
                bb = s - hi
                lo = lo + ((hi - (s - bb)) + (x - bb))
                h2 = s + lo
                row[0, k] = h2
                row[1, k] = lo - (h2 - s)
            else:
                run_new[k] = 0
                row[0, k] = 0.0
                row[1, k] = 0.0
    else:
        for k in range(n):
            run_new[k] = run[k]
    jmax = min(W, t)
    best = 0
    for k in range(n):
        if pmask[k] and log_prior[k] > -np.inf:
            rk = min(run_new[k], jmax)
            if rk > best:
                best = rk
    mx = -np.inf
    for k in range(n):
        v = -np.inf
        if pmask[k]:
            if best > 0:
                if run_new[k] >= best:
                    hi = row[0, k]
                    lo = row[1, k]
                    if run_new[k] > best:
                        # minus the running sum at transition t - best (in this run: t - best >= 1)
                        r0 = (t - best) % R
                        h0 = ring[r0, 0, k]
                        s = hi - h0
                        bb = s - hi
                        e = (hi - (s - bb)) + (-h0 - bb)
                        w = s + (e + (lo - ring[r0, 1, k]))
                    else:
                        w = hi + lo
                    v = log_prior[k] + w
                    if not v > -np.inf:        # NaN: a running sum beyond float64's range
                        v = -np.inf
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


@njit
def window_commit(t, run, ring, run_new, row):
    """Make :func:`window_step`'s ``run_new`` and ``row`` (transition ``t``) the state, in O(n).

    ``ring`` must hold row ``t % R`` without losing a transition still needed: ``R`` is
    ``W + 1`` or more than ``t`` (:meth:`WindowState.commit` grows it first)."""
    n = run.shape[0]
    for k in range(n):
        run[k] = run_new[k]
    if t > 0:
        r = t % ring.shape[0]
        for k in range(n):
            ring[r, 0, k] = row[0, k]
            ring[r, 1, k] = row[1, k]


@njit(inline="always")
def _alive_changed(log_b_prev, log_b):
    """Models alive in ``log_b``; does the set differ from ``log_b_prev``'s."""
    alive = 0
    changed = False
    for k in range(log_b.shape[0]):
        a = log_b[k] > -np.inf
        alive += 1 if a else 0
        changed = changed or (a != (log_b_prev[k] > -np.inf))
    return alive, changed


@njit
def observe_linear(P, d, m, flags, zb, t, L, D, log_prior, pmask, W, run, ring, log_b_prev, log_b, run_new, row):
    """A streaming observation of a linear bank in one call: stage 1 on the pair ``zb`` (2, d) (previous,
    current point) into ``L`` (1, n) and ``D`` (1, n) — the kernels ``filter_batch(window=W)`` calls, on the
    same values — then :func:`window_step`.  Returns ``(jlen, ll, models alive, set changed)``."""
    if t > 0:
        K.linear_loglik_pairs(P, d, m, flags, zb[0:1], zb[1:2], L)
    K.domain_contains(P, d, m, flags, zb[1:2], D)
    jlen, ll = window_step(L[0], D[0], log_prior, pmask, W, t, run, ring, log_b_prev, log_b, run_new, row)
    alive, changed = _alive_changed(log_b_prev, log_b)
    return jlen, ll, alive, changed


@njit
def observe_markov(logT, dom, sb, t, L, D, log_prior, pmask, W, run, ring, log_b_prev, log_b, run_new, row):
    """:func:`observe_linear` for a symbol bank: ``sb`` (2,) the previous and current symbol codes."""
    n = L.shape[1]
    if t > 0:
        K.markov_loglik_pairs(logT, sb[0:1], sb[1:2], L)
        for k in range(n):
            if not dom[sb[0], k]:
                L[0, k] = -np.inf
    for k in range(n):
        D[0, k] = dom[sb[1], k]
    jlen, ll = window_step(L[0], D[0], log_prior, pmask, W, t, run, ring, log_b_prev, log_b, run_new, row)
    alive, changed = _alive_changed(log_b_prev, log_b)
    return jlen, ll, alive, changed


def ring_rows(W: int, points: int) -> int:
    """The ring's rows for ``points`` observed points: ``max(min(W + 1, points), 1)``."""
    return max(min(W + 1, points), 1)


class WindowState:
    """The streaming state of the windowed context of one filter (``ContextFilter(bank, window=W)``).

    Holds what :func:`window_step` needs between observations — the previous observed
    point, the run lengths, the ring of running sums of the last ``W + 1`` transitions,
    the count of observed points since the reset — and computes each new row of
    log-densities and domain tests with the filter's stage-1 kernels, as
    ``filter_batch(window=W)`` does.  ``observe`` never changes the state (the new run
    lengths and transition row go to scratch arrays), so a caller can refuse an
    emptying observation (``on_empty="raise"``) by not calling ``commit``; ``commit``
    writes one ring row, O(n), and grows the ring by doubling (up to ``W + 1`` rows)
    when it is full, so memory is ``min(W + 1, 2 t)`` rows and W = 10**12 costs none.
    ``grown_rows`` counts the rows copied by growing (a test checks it stays below
    twice the points seen: no per-step O(t) work).
    """

    def __init__(self, pk, W: int):
        n = pk.log_prior.shape[0]
        self.pk = pk
        self.W = int(W)
        self.linear = pk.kind == K.KIND_LINEAR
        self.log_prior = np.ascontiguousarray(pk.log_prior)
        self.run = np.zeros(n, dtype=np.int64)
        self.ring = np.zeros((ring_rows(self.W, 16), 2, n))  # grows (doubling, up to W + 1 rows) as points arrive
        self.t = -1                                  # observed points since the reset, minus one
        self.zbuf = np.zeros((2, max(pk.d, 1)))      # previous and current point (linear banks)
        self.sbuf = np.zeros(2, dtype=np.int64)      # previous and current symbol code (symbol banks)
        self.L = np.empty((1, n))
        self.D = np.empty((1, n), dtype=np.bool_)
        self.pmask = np.zeros(n, dtype=np.bool_)
        self.grown_rows = 0
        self._run_new = np.zeros(n, dtype=np.int64)
        self._row = np.zeros((2, n))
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
        """The beliefs after observing ``z`` (linear) or symbol code ``s``.

        Returns ``(log_b, jlen, ll, restarted, alive, changed)``: ``alive`` the models in
        the new set, ``changed`` whether it differs from ``log_b_prev``'s.  Changes no
        state; call :meth:`commit` to make it the state."""
        pk = self.pk
        t = self.t + 1
        log_b = np.empty(self.log_prior.shape[0])
        if self.linear:
            pend = np.empty_like(self.zbuf)
            pend[0] = self.zbuf[1]
            pend[1] = z
            jlen, ll, alive, changed = observe_linear(pk.P, pk.d, pk.m, pk.flags, pend, t, self.L, self.D, self.log_prior,
                                      self.pmask, self.W, self.run, self.ring, log_b_prev, log_b, self._run_new,
                                      self._row)
        else:
            pend = np.array([self.sbuf[1], s], dtype=np.int64)
            jlen, ll, alive, changed = observe_markov(pk.logT, pk.dom, pend, t, self.L, self.D, self.log_prior, self.pmask, self.W,
                                      self.run, self.ring, log_b_prev, log_b, self._run_new, self._row)
        self._pending = (t, pend)
        return log_b, int(jlen), float(ll), bool(jlen < min(self.W, t)), int(alive), bool(changed)

    def commit(self) -> None:
        """Make the last :meth:`observe` the state: O(n), plus the ring's doubling now and then."""
        assert self._pending is not None, "commit() without a pending observe()"
        t, pend = self._pending
        R = self.ring.shape[0]
        if t >= R and R < self.W + 1:
            # not wrapped yet (R <= W): rows 0 … R-1 hold transitions 0 … R-1 (t - 1 < R); row t is next
            ring = np.zeros((min(self.W + 1, 2 * R), 2, self.ring.shape[2]))
            ring[:R] = self.ring
            self.grown_rows += R
            self.ring = ring
        window_commit(t, self.run, self.ring, self._run_new, self._row)
        self.t = t
        if self.linear:
            self.zbuf = pend
        else:
            self.sbuf = pend
        self._pending = None

    def adopt(self, t: int, run, ring, z, s, pmask_row) -> None:
        """Take the final state of :func:`window_run` (``t`` observed points minus one, the last point ``z`` or
        symbol code ``s``): ``ContextFilter.run`` leaves the filter where the updates would, without replaying."""
        self.pmask = np.ascontiguousarray(np.asarray(pmask_row).astype(np.bool_))
        self.t = int(t)
        self.run = run
        self.ring = ring
        if self.linear:
            zb = np.zeros_like(self.zbuf)
            zb[1] = z
            self.zbuf = zb
        else:
            self.sbuf = np.array([0, s], dtype=np.int64)
        self._pending = None
