# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Context sets with `ctxfilter` — a first tutorial
#
# Coelho & Grupen, *Dynamic Control Models as State Abstractions* (1998), propose to let
# an agent describe its situation not by raw sensor values but by **the dynamics its own
# controllers elicit**.  Running controller $\pi$ from many starting configurations gives
# trials; from each trial one fits a small stochastic model of the phase-space motion
# $(\varepsilon, \dot\varepsilon)$ — a controller error and its rate:
#
# $$ y_{t+1} = A_k\, y_t + b_k + w_t, \qquad w_t \in W_k \text{ (bounded noise)}, \qquad y_t \in D_k \text{ (domain)}. $$
#
# On line, given the observations $y_0 \dots y_t$ since the controller was started, the
# **context set** $K_t$ is the set of models that can still explain *every* observation:
# a model leaves $K$ — for good, until the next reset — as soon as an observation falls
# outside its domain $D_k$ or a transition needs noise outside its bounded support $W_k$.
# Inside $K$ a Bayesian belief $\mu_t(k) \propto \text{prior}_k \prod_s p_k(y_s \mid y_{s-1})$
# ranks the survivors; outside $K$ the belief is exactly $0$.
#
# Each distinct context set is a discrete state, and a *change* of the context set is an
# event at which the agent may switch controllers.  This notebook:
#
# 1. builds a few models by hand and shows that their densities are exactly zero outside
#    the domain and the noise support;
# 2. runs the filter step by step and watches the context set shrink;
# 3. moves to the synthetic two-controller system in the spirit of the paper's Figure 1:
#    beliefs over time, phase portraits with the (overlapping) domains, many trials at
#    once and the finite-state **context graph**;
# 4. saves and reloads a model bank.
#
# Every random draw uses an explicit seed.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import ctxfilter
from ctxfilter import (Box, BoxTruncatedGaussian, ContextFilter, ContextGraph, Ellipsoid, LinearPhaseModel,
                       ModelBank, Polytope, Trial, TruncatedGaussian, UniformNoise, filter_batch)
from ctxfilter.plotting import plot_beliefs, plot_phase_portrait, plot_phase_portraits
from ctxfilter.systems import figure1

np.set_printoptions(precision=3, suppress=True)
print("ctxfilter", ctxfilter.__version__)

# %% [markdown]
# ## 1. Models by hand
#
# Three models of one controller (policy 0) in the plane $y = (\varepsilon, \dot\varepsilon)$,
# with $\dot\varepsilon_{t+1} = \varepsilon_{t+1} - \varepsilon_t$ up to noise:
#
# | model | dynamics | noise $W_k$ | domain $D_k$ |
# |---|---|---|---|
# | `slow` | $\varepsilon' = 0.9\,\varepsilon$ | box-truncated Gaussian, $\lvert w_i\rvert \le 0.03$ | box |
# | `fast` | $\varepsilon' = 0.6\,\varepsilon$ | Gaussian truncated to a Mahalanobis ellipse of radius 3 | ellipse |
# | `plateau` | $\varepsilon' - 0.35 = 0.9\,(\varepsilon - 0.35)$ | uniform, $\lvert w_i\rvert \le 0.05$ | polygon $H y \le h$ with $\varepsilon \ge 0.3$ |

# %%
slow = LinearPhaseModel(
    A=[[0.9, 0.0], [-0.1, 0.0]], b=[0.0, 0.0],
    noise=BoxTruncatedGaussian(std=[0.01, 0.01], half_width=[0.03, 0.03]),
    domain=Box(lo=[-0.1, -0.25], hi=[1.0, 0.05]),
    policy=0, label="slow")

fast = LinearPhaseModel(
    A=[[0.6, 0.0], [-0.4, 0.0]], b=[0.0, 0.0],
    noise=TruncatedGaussian(cov=0.01**2 * np.eye(2), radius=3.0),
    domain=Ellipsoid(center=[0.45, -0.15], shape=np.diag([0.6, 0.3]) ** 2),
    policy=0, label="fast")

eps_star = 0.35   # its fixed point is (eps_star, 0)
plateau = LinearPhaseModel(
    A=[[0.9, 0.0], [-0.1, 0.0]], b=[0.035, 0.035],      # (1 - 0.9) * eps_star
    noise=UniformNoise(half_width=[0.05, 0.05]),
    # ε >= 0.3,  ε <= 1,  ε̇ <= 0.05,  ε̇ >= -0.5 (ε - 0.3) - 0.06
    domain=Polytope(H=[[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-0.5, -1.0]], h=[-0.3, 1.0, 0.05, -0.09]),
    policy=0, label="plateau")

for m in (slow, fast, plateau):
    print(m, end="\n\n")

# %% [markdown]
# `logpdf(y, y_next)` is the log-density of the transition.  It is finite only when both
# points lie in the domain **and** the implied noise $w = y_{t+1} - A y_t - b$ lies in the
# bounded support; otherwise it is exactly `-inf` (not a tiny number) — that is what lets
# a model leave the context set for good.

# %%
y = np.array([0.9, 0.0])
expected = slow.mean_next(y)
print("mean next point under slow:      ", expected)
print("logpdf at the mean:              ", slow.logpdf(y, expected))
print("noise 0.02 (inside |w| <= 0.03): ", slow.logpdf(y, expected + [0.02, 0.0]))
print("noise 0.05 (outside the support):", slow.logpdf(y, expected + [0.05, 0.0]))
outside = np.array([1.2, 0.0])
print("start outside the domain:        ", outside in slow.domain, slow.logpdf(outside, slow.mean_next(outside)))
print("noise densities at w = 0:        ", [round(m.noise.logpdf([0.0, 0.0]), 2) for m in (slow, fast, plateau)])
print("plateau noise at w = (0.06, 0):  ", plateau.noise.logpdf([0.06, 0.0]))

# %% [markdown]
# A **model bank** is an ordered, immutable collection of models; index `k` is model `k`
# everywhere (beliefs, context sets, files).  Priors are the paper's "how many trials
# produced this model" — any non-negative weights.

# %%
bank = ModelBank([slow, fast, plateau], priors=[2.0, 1.0, 1.0])
print(bank, bank.labels)

# %% [markdown]
# ## 2. The filter, step by step
#
# `ContextFilter` speaks filterpy's language: `reset(policy, z0)` starts the controller
# (the context set becomes the models whose domain holds `z0`), `update(z)` adds one
# observation, `mu` holds the model probabilities, `log_likelihood` that of the last
# observation.  We simulate the true model `slow` from `(0.9, 0)` and watch the set
# shrink — `fast` is ruled out by its noise bound, `plateau` when the trajectory leaves
# its domain.

# %%
traj = slow.sample([0.9, 0.0], 14, rng=np.random.default_rng(3))

f = ContextFilter(bank)
f.reset(0, traj[0])
print(f"t= 0  z={traj[0]}  K={bank.format_set(f.context):<22}  mu={f.mu}")
for t in range(1, len(traj)):
    before = f.context
    f.update(traj[t])
    why = []
    for k in sorted(before - f.context):
        m = bank[k]
        reason = "left its domain" if not m.contains(traj[t]) else "noise outside its support"
        why.append(f"{bank.labels[k]}: {reason}")
    note = ("  <- " + "; ".join(why)) if f.changed else ""
    print(f"t={t:2d}  z={traj[t]}  K={bank.format_set(f.context):<22}  mu={f.mu}{note}")

# %% [markdown]
# A missing observation (`None`, or NaN) carries no information: neither the context set
# nor the belief changes.

# %%
mu_before, ctx_before = f.mu.copy(), f.context
f.update(None)
print("unchanged:", f.context == ctx_before and np.array_equal(f.mu, mu_before), "| log-likelihood", f.log_likelihood)

# %% [markdown]
# The same trajectory in one jitted call: `run` returns a `FilterResult` with the
# context id after every step, the change points, the beliefs and the log-likelihoods.

# %%
res = ContextFilter(bank).run(traj, policy=0)
print("change points:", res.change_points.tolist())
for start, stop, ctx in res.segments():
    print(f"  steps {start:2d}..{stop - 1:2d}: {bank.format_set(ctx)}")
print("total log-likelihood:", round(res.log_likelihood, 2))

fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), layout="constrained")
# wrapped in a Trial that records the true model, the trajectory is drawn in its colour
plot_phase_portrait(bank, 0, trials=[Trial(traj, policy=0, annotations={"model": 0})], ax=axes[0],
                    title="hand-built bank: domains and a trajectory of slow")
plot_beliefs(res, bank, ax=axes[1]);

# %% [markdown]
# ## 3. The synthetic Figure-1 system
#
# `figure1()` builds a system in the spirit of the paper's Figure 1: controller 0 elicits
# five first-order modes A–E (box domains), controller 1 four damped spirals I–IV
# (ellipse domains).  Each trial follows one hidden mode — think "which object is
# grasped" — recorded in `trial.annotations["model"]` for evaluation only; the filter
# never sees it.  `system.bank` is the ground-truth model bank.

# %%
system = figure1()
fbank = system.bank
print(fbank)
for p in fbank.policies:
    print(f"policy {p} ({system.names[p]}):", [fbank.labels[k] for k in fbank.indices(p)])

# %% [markdown]
# One trial of controller 0, filtered with `run`, and its beliefs over time.  The dashed
# lines are the change points, each labelled with the new context set.

# %%
rng = np.random.default_rng(7)
trial = system.sample_trial(0, rng)
print(trial)
result = ContextFilter(fbank).run(trial.observations, trial.policy)
for start, stop, ctx in result.segments():
    print(f"  steps {start:2d}..{stop - 1:2d}: {fbank.format_set(ctx)}")
print("true mode:", trial.annotations["mode"])
plot_beliefs(result, fbank);

# %% [markdown]
# The phase portraits: each controller's domains, semi-transparent so that the overlaps —
# the paper's grey areas, where an observation alone cannot tell the modes apart — show
# darker; trajectories coloured by their true mode, the start marked `o`, each mode's
# fixed point `×`.

# %%
rng = np.random.default_rng(11)
trials = system.sample_trials(0, 200, rng) + system.sample_trials(1, 200, rng)
plot_phase_portraits(fbank, trials, max_trials=10);

# %% [markdown]
# ## 4. Many trials at once and the context graph
#
# `filter_batch` filters trajectories of different lengths in parallel.  A
# `ContextGraph` collects the context sets as nodes and the observed changes as edges —
# one finite-state diagram per controller.  Its **attractors** (no way out) should be
# single models, as in the paper's Figure 1.

# %%
results = filter_batch(fbank, [t.observations for t in trials], [t.policy for t in trials])
graph = ContextGraph(results, fbank)
print(graph)
print(graph.summary())

for p in fbank.policies:
    pairs = [(t, r) for t, r in zip(trials, results) if t.policy == p]
    exact = np.mean([r.contexts()[-1] == {t.annotations["model"]} for t, r in pairs])
    print(f"policy {p}: {graph.n_contexts(p)} context sets; final set is exactly the true model in {exact:.0%} "
          "of the trials")

# %%
graph.plot();

# %% [markdown]
# `graph.to_dot()` gives Graphviz text for nicer layouts:

# %%
print(graph.to_dot()[:400], "...")

# %% [markdown]
# ## 5. Saving and loading a bank
#
# `ModelBank.save` writes a NumPy `.npz` archive with JSON metadata and a checksum;
# `ModelBank.load` reads it back without pickle and refuses damaged or edited files.

# %%
with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "figure1_bank.npz"
    fbank.save(path)
    loaded = ModelBank.load(path)
    print(f"{path.name}: {path.stat().st_size} bytes ->", loaded)

same_models = all(a == b for a, b in zip(fbank.models, loaded.models))
same_priors = np.array_equal(fbank.priors, loaded.priors)
again = filter_batch(loaded, [t.observations for t in trials], [t.policy for t in trials])
same_results = all(np.array_equal(a.context_ids, b.context_ids) and np.array_equal(a.mu, b.mu)
                   for a, b in zip(results, again))
print("models equal:", same_models, "| priors equal:", same_priors, "| identical filter results:", same_results)
assert same_models and same_priors and same_results
