"""Hypothesis strategies: random banks and trajectories, continuous and symbolic."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

import ctxfilter as cf


def _spd(rng, d, scale):
    M = rng.normal(size=(d, d))
    return scale * (M @ M.T / d + 0.3 * np.eye(d))


def random_noise(rng, d):
    kind = rng.integers(3)
    scale = float(rng.uniform(0.05, 0.5))
    if kind == 0:
        return cf.TruncatedGaussian(_spd(rng, d, scale ** 2), float(rng.uniform(0.5, 4.0)))
    if kind == 1:
        std = rng.uniform(0.05, 0.5, size=d)
        return cf.BoxTruncatedGaussian(std, std * rng.uniform(0.5, 3.0, size=d))
    return cf.UniformNoise(rng.uniform(0.05, 1.0, size=d))


def random_domain(rng, d):
    kind = rng.integers(3)
    c = rng.uniform(-1.0, 1.0, size=d)
    if kind == 0:
        half = rng.uniform(0.5, 2.5, size=d)
        return cf.Box(c - half, c + half)
    if kind == 1 and d >= 1:
        pts = c + rng.normal(scale=rng.uniform(0.5, 2.0), size=(max(d + 2, 6), d))
        return cf.Polytope.from_points(pts, inflate=float(rng.uniform(0.0, 0.5)))
    return cf.Ellipsoid(c, _spd(rng, d, float(rng.uniform(0.5, 3.0))))


def random_linear_model(rng, d, policy, scaled=False):
    A = rng.uniform(-0.9, 0.9, size=(d, d)) / np.sqrt(d)
    b = rng.uniform(-0.3, 0.3, size=d)
    noise, domain = random_noise(rng, d), random_domain(rng, d)
    # scaled banks: step-scaled noise on about two models in three (the rest keep step_scale 0)
    kap = float(rng.uniform(0.05, 3.0)) if scaled and rng.uniform() < 0.67 else 0.0
    return cf.LinearPhaseModel(A, b, noise, domain, policy=policy, step_scale=kap)


def random_markov_model(rng, S, policy):
    size = int(rng.integers(1, S + 1))
    dom = np.sort(rng.choice(S, size=size, replace=False))
    P = np.zeros((S, S))
    for i in range(S):
        if i in dom:
            w = rng.uniform(size=size) * (rng.uniform(size=size) < 0.7)
            if w.sum() == 0:
                w[rng.integers(size)] = 1.0
            P[i, dom] = w / w.sum()
        else:
            P[i, rng.integers(S)] = 1.0   # unused row (outside the domain)
    # the rows outside the domain may point anywhere; rows inside must stay inside
    for i in range(S):
        if i not in dom:
            P[i] = 0.0
            P[i, i] = 1.0
    return cf.MarkovModel(P, dom, policy=policy)


@st.composite
def banks(draw, kind=None, max_models=6, dim=None, scaled=False):
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    kind = kind or draw(st.sampled_from(["linear", "markov"]))
    n = draw(st.integers(1, max_models))
    n_pol = draw(st.integers(1, 2))
    policies = [int(rng.integers(n_pol)) for _ in range(n)]
    policies[0] = 0
    if kind == "linear":
        d = dim or draw(st.integers(1, 3))
        models = [random_linear_model(rng, d, p, scaled) for p in policies]
    else:
        S = draw(st.integers(2, 6))
        models = [random_markov_model(rng, S, p) for p in policies]
    use_priors = draw(st.booleans())
    priors = None
    if use_priors:
        priors = rng.integers(0, 4, size=n).astype(float)
        for p in set(policies):
            idx = [k for k in range(n) if policies[k] == p]
            if priors[idx].sum() == 0:
                priors[idx[0]] = 1.0
    return cf.ModelBank(models, priors)


def trajectory(bank, rng, T, p_missing=0.1, p_jump=0.1, policy=0):
    """A trajectory that mostly follows one of the policy's models, with jumps and gaps."""
    idx = bank.indices(policy)
    k = int(rng.choice(idx))
    mdl = bank.models[k]
    out = []
    if bank.kind == "linear":
        lo, hi = mdl.domain.bounding_box()
        lo = np.where(np.isfinite(lo), lo, -3.0)
        hi = np.where(np.isfinite(hi), hi, 3.0)
        y = mdl.domain.sample(rng=rng) if np.all(np.isfinite(mdl.domain.bounding_box()[0])) else rng.uniform(lo, hi)
        for _t in range(T):
            out.append(y.copy())
            if rng.uniform() < p_jump:
                y = rng.uniform(lo - 0.5, hi + 0.5)
            else:
                y = mdl.A @ y + mdl.b + mdl.noise_scale(y) * mdl.noise.sample(rng=rng)
        arr = np.array(out, dtype=float)
        miss = rng.uniform(size=T) < p_missing
        arr[miss] = np.nan
        return arr
    s = int(rng.choice(sorted(mdl.domain)))
    for _t in range(T):
        out.append(s)
        if rng.uniform() < p_jump or s not in mdl.domain:
            s = int(rng.integers(bank.n_symbols))
        else:
            s = int(mdl.sample(s, 1, rng)[1])
    arr = np.array(out, dtype=float)
    miss = rng.uniform(size=T) < p_missing
    arr[miss] = np.nan
    return arr
