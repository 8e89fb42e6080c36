"""Plain NumPy/SciPy reference twins of the jitted kernels (slow and obvious).

Everything here is written from the models' public attributes, not from the packed
arrays, and the normalising constants come from scipy.stats, so a packing or kernel bug
shows up as a disagreement.  Membership tests are written with the same order of
floating-point operations as the kernels, so boundary cases agree bit for bit.
"""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.special import logsumexp

import ctxfilter as cf
from ctxfilter.effective import effective_model


def _dot(row, v):
    acc = 0.0
    for a, x in zip(row, v):
        acc = acc + float(a) * float(x)
    return acc


def domain_contains(dom, y) -> bool:
    y = [float(v) for v in y]
    if isinstance(dom, cf.Box):
        return all(lo <= v <= hi for lo, hi, v in zip(dom.lo, dom.hi, y))
    if isinstance(dom, cf.Polytope):
        return all(_dot(Hr, y) <= hr for Hr, hr in zip(dom.H, dom.h))
    if isinstance(dom, cf.Ellipsoid):
        diff = [v - c for v, c in zip(y, dom.center)]
        q = 0.0
        for row in dom._Linv:
            z = _dot(row, diff)
            q = q + z * z
        return q <= 1.0
    raise TypeError(dom)


def noise_logpdf(noise, w) -> float:
    w = [float(v) for v in w]
    d = len(w)
    if isinstance(noise, cf.TruncatedGaussian):
        q = 0.0
        for row in noise._Linv:
            z = _dot(row, w)
            q = q + z * z
        if not q <= noise.radius ** 2:
            return -np.inf
        lp = stats.multivariate_normal(np.zeros(d), noise.cov_matrix).logpdf(np.array(w))
        if np.isfinite(noise.radius):
            lp -= stats.chi2.logcdf(noise.radius ** 2, d)
        return float(lp)
    if isinstance(noise, cf.BoxTruncatedGaussian):
        if not all(abs(v) <= h for v, h in zip(w, noise.half_width)):
            return -np.inf
        a = noise.half_width / noise.std
        return float(np.sum(stats.truncnorm.logpdf(np.array(w) / noise.std, -a, a) - np.log(noise.std)))
    if isinstance(noise, cf.UniformNoise):
        if not all(abs(v) <= h for v, h in zip(w, noise.half_width)):
            return -np.inf
        return float(np.sum(stats.uniform.logpdf(np.array(w), -noise.half_width, 2 * noise.half_width)))
    raise TypeError(noise)


def linear_residual(model, y0, y1):
    w = []
    for i in range(model.dim):
        acc = float(model.b[i])
        for j in range(model.dim):
            acc = acc + float(model.A[i, j]) * float(y0[j])
        w.append(float(y1[i]) - acc)
    return w


def linear_scale(model, y0) -> float:
    """The noise scale ``1 + κ ‖A y0 + b − y0‖`` of a step-scaled model (1.0 without), in the kernels' order."""
    if model.step_scale == 0.0:
        return 1.0
    ss = 0.0
    for i in range(model.dim):
        acc = float(model.b[i])
        for j in range(model.dim):
            acc = acc + float(model.A[i, j]) * float(y0[j])
        g = acc - float(y0[i])
        ss = ss + g * g                 # (a Python float: inf past 1.3e154, no warning)
    return 1.0 + model.step_scale * float(np.sqrt(ss))


def transition_logpdf(model, y0, y1) -> float:
    """log p(y1 | y0) under one model, checking the domain of y1 only (as the filter does).

    Step-scaled noise: ``log p_u(w / s) − d log s`` (membership: ``w / s`` in the bound).
    """
    if isinstance(model, cf.MarkovModel):
        s0, s1 = int(y0), int(y1)
        if not (model.domain_mask[s1] and model.P[s0, s1] > 0):
            return -np.inf
        return float(np.log(model.P[s0, s1]))
    if not domain_contains(model.domain, y1):
        return -np.inf
    w = linear_residual(model, y0, y1)
    if model.step_scale == 0.0:
        return noise_logpdf(model.noise, w)
    sc = linear_scale(model, y0)
    lp = noise_logpdf(model.noise, [v / sc for v in w])
    return lp - model.dim * float(np.log(sc)) if np.isfinite(lp) else -np.inf


def in_domain(model, y) -> bool:
    if isinstance(model, cf.MarkovModel):
        return bool(model.domain_mask[int(y)])
    return domain_contains(model.domain, y)


def is_missing(z) -> bool:
    return z is None or bool(np.any(np.isnan(np.asarray(z, dtype=float))))


class ReferenceFilter:
    """The filter's semantics written out plainly (see ctxfilter.filter's module notes)."""

    def __init__(self, bank, on_empty="reset"):
        self.models = list(bank.models)
        self.priors = np.asarray(bank.priors, dtype=float)
        self.on_empty = on_empty

    def _restart(self, z):
        lb = np.full(len(self.models), -np.inf)
        for k, mdl in enumerate(self.models):
            if mdl.policy == self.policy and self.priors[k] > 0 and (z is None or in_domain(mdl, z)):
                lb[k] = np.log(self.priors[k])
        return self._norm(lb)

    @staticmethod
    def _norm(lb):
        if np.isfinite(lb).any():
            return lb - logsumexp(lb[np.isfinite(lb)])
        return np.full_like(lb, -np.inf)

    def reset(self, policy, z):
        self.policy = policy
        if is_missing(z):
            self.prev = None
            self.lb = self._restart(None)
        else:
            self.prev = z
            self.lb = self._restart(z)
        if not np.isfinite(self.lb).any() and self.on_empty == "raise":
            raise cf.EmptyContextError("empty at reset")
        self.restarted = False
        return 0.0 if np.isfinite(self.lb).any() else -np.inf

    def update(self, z):
        self.restarted = False
        if is_missing(z):
            return 0.0
        alive = np.isfinite(self.lb)
        if not alive.any():
            if self.on_empty == "reset":
                self.lb = self._restart(z)
                self.restarted = True
            self.prev = z
            return -np.inf
        ll = np.full(len(self.models), -np.inf)
        for k in np.flatnonzero(alive):
            if self.prev is None:
                ll[k] = 0.0 if in_domain(self.models[k], z) else -np.inf
            else:
                ll[k] = transition_logpdf(self.models[k], self.prev, z)
        new = self.lb + ll
        if np.isfinite(new).any():
            lik = logsumexp(new[np.isfinite(new)])
            if self.prev is None:
                lik = 0.0
            self.lb = self._norm(new)
        else:
            lik = -np.inf
            if self.on_empty == "reset":
                self.lb = self._restart(z)
                self.restarted = True
            elif self.on_empty == "raise":
                raise cf.EmptyContextError("empty")
            else:
                self.lb = np.full_like(self.lb, -np.inf)
        self.prev = z
        return lik

    @property
    def context(self):
        return frozenset(int(k) for k in np.flatnonzero(np.isfinite(self.lb)))

    @property
    def mu(self):
        return np.exp(self.lb)

    def run(self, zs, policy):
        """Returns (list of context sets, (T, n) mu, (T,) log-likelihoods, restart flags)."""
        sets, mus, lls, rs = [], [], [], []
        for t, z in enumerate(zs):
            lik = self.reset(policy, z) if t == 0 else self.update(z)
            sets.append(self.context)
            mus.append(self.mu)
            lls.append(lik)
            rs.append(self.restarted)
        return sets, np.array(mus), np.array(lls), np.array(rs)


def k_step_logpdf(model, y0, y1, steps: int) -> float:
    """log p(y1 | y0) with the model iterated ``steps`` times (the transition across skipped outliers).

    Symbols models: the row of ``P^k``, step by step in log space (rows outside the domain
    ignored).  Continuous
    models: the effective model of :mod:`ctxfilter.effective` (its bound is checked
    against brute-force sampling in tests/test_effective.py).
    """
    if steps == 1:
        return transition_logpdf(model, y0, y1)
    if isinstance(model, cf.MarkovModel):
        s0, s1 = int(y0), int(y1)
        if not (model.domain_mask[s1] and model.domain_mask[s0]):
            return -np.inf
        v = model.logP[s0]                  # log of the k-step row, path by path in log space (no underflow)
        for _ in range(steps - 1):
            v = logsumexp(v[:, None] + model.logP, axis=0)
        return float(v[s1])
    return transition_logpdf(effective_model(model, None, steps), y0, y1)


class ReferenceSkipFilter(ReferenceFilter):
    """``on_empty="skip"`` (outliers) and restarts that carry evidence, written out plainly.

    An observation that would empty a non-empty set is skipped (set, beliefs and the
    previous observation unchanged) while fewer than ``max_skips`` were skipped in a
    row; the next transition is scored with the model iterated once per step since the
    last accepted observation.  Otherwise the filter restarts from the policy's models
    whose domain holds the observation, with prior ``(1 - carry) π / Σπ + carry μ_before``.
    ``on_empty="reset"`` with ``carry`` is the same with ``max_skips = 0``.
    """

    def __init__(self, bank, on_empty="skip", max_skips=2, carry=0.0):
        super().__init__(bank, "reset")
        self.max_skips = max_skips if on_empty == "skip" else 0
        self.carry = carry

    def _restart_carry(self, z, before):
        if self.carry == 0.0 or not np.isfinite(before).any():
            return self._restart(z)
        pol = np.array([m.policy == self.policy for m in self.models])
        prior = np.where(pol, self.priors, 0.0)
        prior = prior / prior.max()          # priors near 1e308 must not overflow the sum
        prior = prior / prior.sum()
        w = (1.0 - self.carry) * prior + self.carry * np.exp(before)
        ok = pol & np.array([in_domain(m, z) for m in self.models]) & (w > 0)
        with np.errstate(divide="ignore"):
            lb = np.where(ok, np.log(np.where(ok, w, 1.0)), -np.inf)
        return self._norm(lb)

    def reset(self, policy, z):
        self.run_len = 0
        self.skipped = False
        return super().reset(policy, z)

    def update(self, z):
        self.restarted = False
        self.skipped = False
        if is_missing(z):
            return 0.0
        alive = np.isfinite(self.lb)
        if not alive.any():
            self.lb = self._restart(z)
            self.restarted = True
            self.prev = z
            self.run_len = 0
            return -np.inf
        ll = np.full(len(self.models), -np.inf)
        for k in np.flatnonzero(alive):
            if self.prev is None:
                ll[k] = 0.0 if in_domain(self.models[k], z) else -np.inf
            else:
                ll[k] = k_step_logpdf(self.models[k], self.prev, z, self.run_len + 1)
        new = self.lb + ll
        if np.isfinite(new).any():
            lik = 0.0 if self.prev is None else logsumexp(new[np.isfinite(new)])
            self.lb = self._norm(new)
            self.prev = z
            self.run_len = 0
            return lik
        if self.run_len < self.max_skips:
            self.run_len += 1
            self.skipped = True
            return -np.inf
        self.lb = self._restart_carry(z, self.lb)
        self.restarted = True
        self.prev = z
        self.run_len = 0
        return -np.inf

    def run(self, zs, policy):
        """As :meth:`ReferenceFilter.run`, plus the skip flags."""
        sets, mus, lls, rs, sk = [], [], [], [], []
        for t, z in enumerate(zs):
            lik = self.reset(policy, z) if t == 0 else self.update(z)
            sets.append(self.context)
            mus.append(self.mu)
            lls.append(lik)
            rs.append(self.restarted)
            sk.append(self.skipped)
        return sets, np.array(mus), np.array(lls), np.array(rs), np.array(sk)

def windowed_context(bank, zs, policy, window):
    """The windowed context of ``filter_batch(..., window=W)`` by brute force: per observation,
    the longest window ``j <= min(W, t)`` of observed transitions that some model of the policy
    explains, its models and beliefs.  Returns (list of frozensets, (T, n) log beliefs, the window used
    per observation: None where it is missing)."""
    models = list(bank.models)
    n = len(models)
    priors = np.asarray(bank.priors, dtype=float)
    cand = [k for k, m in enumerate(models) if m.policy == policy and priors[k] > 0]
    seen = []                    # observed points so far
    sets, logs, jlens = [], [], []

    def key(z):
        return int(z) if bank.kind == "markov" else np.asarray(z, dtype=float)

    def explains(k, a, b):
        return in_domain(models[k], a) and np.isfinite(transition_logpdf(models[k], a, b))

    state = (frozenset(cand), None, None)
    for z in zs:
        missing = is_missing(z)
        if not missing:
            seen.append(key(z))
            t = len(seen) - 1
            chosen, used = None, 0
            for j in range(min(window, t), 0, -1):
                ks = [k for k in cand if all(explains(k, seen[s - 1], seen[s]) for s in range(t - j + 1, t + 1))]
                if ks:
                    chosen, used = ks, j
                    break
            if chosen is None:
                chosen = [k for k in cand if in_domain(models[k], seen[t])]
            lb = np.full(n, -np.inf)
            for k in chosen:
                lb[k] = np.log(priors[k]) + sum(transition_logpdf(models[k], seen[s - 1], seen[s])
                                                for s in range(t - used + 1, t + 1))
            if np.isfinite(lb).any():
                lb = lb - logsumexp(lb[np.isfinite(lb)])
            state = (frozenset(chosen), lb, used)
        elif state[1] is None:
            lb = np.full(n, -np.inf)
            for k in cand:
                lb[k] = np.log(priors[k])
            if cand:
                lb = lb - logsumexp(lb[cand])
            state = (state[0], lb, None)
        sets.append(state[0])
        logs.append(state[1])
        jlens.append(None if missing else state[2])
    return sets, np.array(logs), jlens


def _unit_bits(*arrays) -> int:
    """The fewest bits ``b`` for which every finite value of ``arrays`` times ``2**b`` is an integer."""
    bits = 0
    for a in arrays:
        a = np.asarray(a, dtype=float)
        a = a[np.isfinite(a) & (a != 0)]
        if a.size:
            bits = max(bits, int((53 - np.frexp(a)[1]).max()))
    return bits


def window_run_exact(L, D, log_prior, pmask, window):
    """The NumPy twin of ``ctxfilter._window.window_run`` with exact sums, in O(T n).

    ``L`` (T-1, n) transition log-densities, ``D`` (T, n) domain membership, ``log_prior``
    (n,), ``pmask`` (n,) the policy's models.  The window's log-density sums are exact
    (Python integers in units of ``2**-b``, ``b`` the fewest bits that make every input an
    integer; per-model running sums since the start of each run of finite densities, the
    window's sum a difference of two), and ``log_prior + sum`` is rounded once (``int /
    int`` is correctly rounded), so ``v`` is the correctly rounded un-normalised log
    belief.  Returns ``(log_b (T, n)`` normalised, ``v (T, n)``, ``jlen (T,)``, ``ll
    (T,))`` — the kernel's outputs, for long trajectories where :func:`windowed_context`
    (quadratic, per-point model calls) is too slow; checked against it on short ones.
    Keeps the last ``min(W + 1, T)`` rows of running sums."""
    L = np.asarray(L, dtype=float)
    log_prior = np.asarray(log_prior, dtype=float)
    T, n = D.shape
    unit = 2 ** _unit_bits(L, log_prior)

    def exact(x):
        num, den = float(x).as_integer_ratio()
        return num * (unit // den)

    R = max(min(window + 1, T), 1)
    run = [0] * n
    C = [[0] * n for _ in range(R)]          # C[s % R][k]: model k's exact running sum at transition s (in its run)
    vs = np.full((T, n), -np.inf)
    jlen = np.zeros(T, dtype=np.int64)
    alive = [k for k in range(n) if pmask[k] and log_prior[k] > -np.inf]
    lp = {k: exact(log_prior[k]) for k in alive}
    for t in range(T):
        if t > 0:
            prev, cur = C[(t - 1) % R], C[t % R]
            for k in range(n):
                x = L[t - 1, k]
                if x > -np.inf:
                    cur[k] = (prev[k] if run[k] > 0 else 0) + exact(x)
                    run[k] += 1
                else:
                    run[k] = 0
        jmax = min(window, t)
        best = max([min(run[k], jmax) for k in alive], default=0)
        for k in alive:
            if best > 0 and run[k] >= best:
                w = C[t % R][k] - (C[(t - best) % R][k] if run[k] > best else 0)
                vs[t, k] = (lp[k] + w) / unit
            elif best == 0 and D[t, k]:
                vs[t, k] = log_prior[k]
        jlen[t] = best
    log_b = np.full((T, n), -np.inf)
    fin = np.isfinite(vs)
    rows = fin.any(axis=1)
    log_b[rows] = vs[rows] - logsumexp(np.where(fin[rows], vs[rows], -np.inf), axis=1)[:, None]
    ll = np.zeros(T)
    if T > 1:
        u = log_b[:-1] + L
        ok = np.isfinite(u).any(axis=1)
        ll[1:] = -np.inf
        ll[1:][ok] = logsumexp(u[ok], axis=1)
    return log_b, vs, jlen, ll
