"""Kernel of the windowed context (``filter_batch(..., window=W)``): models consistent with the last W transitions.

Works on a trajectory's per-model transition log-densities (stage 1 of the filter,
``ModelBank.transition_loglik``) and domain membership, so the since-reset filter's
kernels are not touched.  The NumPy reference twin is in ``tests/reference.py``.
"""

from __future__ import annotations

import numpy as np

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
    for t in range(T):
        if t > 0:
            for k in range(n):
                if L[t - 1, k] > -np.inf:
                    run[k] += 1
                else:
                    run[k] = 0
        jmax = min(W, t)
        best = 0
        for k in range(n):
            if pmask[k] and log_prior[k] > -np.inf:
                r = min(run[k], jmax)
                if r > best:
                    best = r
        jlen[t] = best
        mx = -np.inf
        for k in range(n):
            v = -np.inf
            if pmask[k]:
                if best > 0:
                    if run[k] >= best:
                        v = log_prior[k]
                        for s in range(t - best, t):
                            v += L[s, k]
                elif D[t, k]:
                    v = log_prior[k]
            log_b[t, k] = v
            if v > mx:
                mx = v
        if mx > -np.inf:
            tot = 0.0
            for k in range(n):
                if log_b[t, k] > -np.inf:
                    tot += np.exp(log_b[t, k] - mx)
            c = mx + np.log(tot)
            for k in range(n):
                if log_b[t, k] > -np.inf:
                    log_b[t, k] -= c
        if t == 0:
            ll[t] = 0.0
        else:
            m2 = -np.inf
            for k in range(n):
                v = log_b[t - 1, k] + L[t - 1, k]
                if v > m2:
                    m2 = v
            if m2 == -np.inf:
                ll[t] = -np.inf
            else:
                tot = 0.0
                for k in range(n):
                    v = log_b[t - 1, k] + L[t - 1, k]
                    if v > -np.inf:
                        tot += np.exp(v - m2)
                ll[t] = m2 + np.log(tot)
