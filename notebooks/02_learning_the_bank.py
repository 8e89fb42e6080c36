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
# # Learning the model bank from behavior
#
# The first tutorial used the ground-truth bank of the synthetic Figure-1 system.  An
# agent does not have one: Coelho & Grupen (1998) build it **off line, from the agent's
# own behavior**, in two steps.
#
# 1. **Behavior sampling.** Start the system from random initial configurations and run
#    one controller until it terminates.  Each run is a *trial* — the whole observation
#    sequence $y_0 \dots y_T$, tagged with its controller and annotated (performance,
#    which object was grasped, ...: kept for evaluation, never shown to the filter).
# 2. **Model derivation.** Fit one model per trial — the parameters that maximise the
#    likelihood of all its observations — then merge the redundant ones; the number of
#    trials behind a model becomes its prior.
#
# How many trials are enough is open; the paper's indirect measures are how many new
# models the last batch of trials added, and how much of a held-out set the bank
# explains.  This notebook:
#
# 1. samples trials with `sample_behavior` (with per-trial seeds: the same trials on any
#    executor);
# 2. fits one model per trial with `fit_model` and compares it with the true model;
# 3. fits and merges a whole bank with `fit_bank` and checks it against the truth: how
#    many models, which trials behind each, priors, domains;
# 4. measures coverage — the explained fraction of held-out trials as the training set
#    grows — and lets `sample_until` decide when to stop sampling;
# 5. estimates the phase point $(\varepsilon, \dot\varepsilon)$ from a noisy measurement
#    of $\varepsilon$ alone with `PhaseEstimator`;
# 6. filters held-out trials with the learned bank and builds the context graph.
#
# Every random draw uses an explicit seed.  Measured numbers are never typed into the
# text: the cells print them.

# %%
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

import ctxfilter
from ctxfilter import (ContextGraph, LinearPhaseModel, ModelBank, PhaseEstimator, TrialSet, equivalence_pvalue,
                       explained_fraction, filter_batch, fit_bank, fit_model, sample_behavior, sample_until)
from ctxfilter.plotting import domain_patch, model_colors, plot_phase_portraits, plot_trajectories
from ctxfilter.systems import figure1

np.set_printoptions(precision=3, suppress=True)
print("ctxfilter", ctxfilter.__version__)

# %% [markdown]
# ## 1. Behavior sampling
#
# `figure1()` is the synthetic system of the first tutorial: controller 0 elicits five
# modes A–E, controller 1 four modes I–IV; each trial follows one hidden mode, drawn with
# the mode's prevalence.  Its ground-truth bank `system.bank` is used below **only to
# evaluate** what we learn.
#
# `sample_behavior(system, controllers, n, seed=...)` runs `n` trials of each controller
# (`None`: all of the system's controllers).  We sample a training set and, with another
# root seed, a held-out set for the coverage measures.

# %%
system = figure1()
truth = system.bank
N_TRAIN, N_HELD = 160, 200          # trials per controller

train = sample_behavior(system, None, N_TRAIN, seed=1, progress=False)
held = sample_behavior(system, None, N_HELD, seed=2, progress=False)
print("training:", train, "| lengths", train.lengths.min(), "to", train.lengths.max())
print("held out:", held)
print(train[0])

# %% [markdown]
# Every trial carries its annotations: `model` / `mode` (the hidden mode — evaluation
# only), `converged`, `steps`, and `seed = [root seed, controller position, trial number]`.
# Trial $(i, j)$ draws from its own `numpy.random.SeedSequence(root, spawn_key=(i, j))`
# (`ctxfilter.trial_seed`), so no trial depends on which process ran it, on how the
# trials were chunked, or on the order in which chunks finished.  The same seed therefore
# gives **the same `TrialSet`** in process, on a `ProcessPoolExecutor` or on a Dask
# cluster (`client.get_executor()`) — the test suite checks all three.  A small check
# here with two worker threads, chunks of 4 trials finishing in any order (a process pool
# works the same way; run from a script, it needs the usual `if __name__ == "__main__":`
# guard, because `spawn`ed workers re-import the script):

# %%
local = sample_behavior(system, None, 12, seed=1, progress=False)
with ThreadPoolExecutor(max_workers=2) as pool:
    pooled = sample_behavior(system, None, 12, seed=1, executor=pool, chunk_size=4, progress=False)
print("a pool of 2 workers gives the identical TrialSet:", pooled == local)

# trials are numbered per controller: sampling in batches (first_trial=...) gives the same trials,
# and the first 12 trials of each controller are those of the large training set
batches = sample_behavior(system, None, 6, seed=1, progress=False) + \
    sample_behavior(system, None, 6, seed=1, first_trial=6, progress=False)
print("two batches of 6 == one call of 12:",
      all(batches.by_policy(p) == local.by_policy(p) for p in local.policies))
prefix = TrialSet(t for t in train if t.annotations["seed"][2] < 12)
print("first 12 trials of the training set == the call of 12:", prefix == local)
assert pooled == local

# %% [markdown]
# The sampled trials over the true domains, and how often each mode occurred compared
# with its prevalence:

# %%
plot_phase_portraits(truth, train, max_trials=15);

modes = train.annotation("mode")
for p in truth.policies:
    idx = truth.indices(p)
    prev = truth.priors[idx] / truth.priors[idx].sum()
    counts = Counter(t.annotations["mode"] for t in train.by_policy(p))
    n_p = sum(counts.values())
    print(f"policy {p}: " + "; ".join(f"{truth.labels[k]} {counts[truth.labels[k]]} trials = "
                                      f"{counts[truth.labels[k]] / n_p:.0%} (prevalence {pr:.0%})"
                                      for k, pr in zip(idx, prev)))

# %% [markdown]
# ## 2. One model per trial
#
# `fit_model(trial)` is the maximum-likelihood fit of
# $y_{t+1} = A y_t + b + w$ to one trial's transitions: least squares for $A, b$; the
# noise covariance from the residuals, truncated to an ellipse whose Mahalanobis radius
# is `radius_margin` (1.5) × the largest residual of the trial; the domain is the convex
# hull of the trial's points, inflated by 5 % of their bounding-box diagonal.
#
# We fit the longest training trial of each controller and compare it with the model
# that produced it.  The points of a trial of controller 0 lie close to a line in the
# plane ($\dot\varepsilon$ follows $\varepsilon$), so the split of $A$ between its two
# columns is poorly determined by one trial; what a trial does
# determine is the motion along the points it visits — compare the fixed points
# $(I - A)^{-1} b$ and the one-step predictions on the trial's own points.

# %%
def fixed_point(m):
    return np.linalg.solve(np.eye(2) - m.A, m.b)


examples = [max(train.by_policy(p), key=len) for p in train.policies]
single = [fit_model(t) for t in examples]
for t, fit in zip(examples, single):
    true_m = truth[t.annotations["model"]]
    pts = t.observations
    pred_gap = np.abs(fit.mean_next(pts[:-1]) - true_m.mean_next(pts[:-1])).max()
    print(f"policy {t.policy}, a trial of mode {t.annotations['mode']} ({len(t)} observations)")
    print(f"  A fitted {fit.A.round(3).tolist()}   true {true_m.A.round(3).tolist()}")
    print(f"  b fitted {fit.b.round(3).tolist()}   true {true_m.b.round(3).tolist()}")
    print(f"  fixed point fitted {fixed_point(fit).round(3).tolist()}   true {fixed_point(true_m).round(3).tolist()}")
    print(f"  noise std fitted {np.sqrt(np.diag(fit.noise.cov)).round(4).tolist()}   "
          f"true {np.sqrt(np.diag(true_m.noise.cov)).round(4).tolist()}")
    print(f"  largest gap between fitted and true one-step predictions on the trial's points: {pred_gap:.4f}")
    print(f"  domain: {fit.domain}")

# %% [markdown]
# The trial, its fitted domain (filled) and the true domain (dashed):

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
for ax, t, fit in zip(axes, examples, single):
    k = t.annotations["model"]
    c = model_colors(truth, t.policy)[k]
    ax.add_patch(domain_patch(fit.domain, facecolor=c, alpha=0.3, edgecolor=c, lw=1.0))
    ax.add_patch(domain_patch(truth[k].domain, facecolor="none", edgecolor="black", ls="--", lw=1.4))
    plot_trajectories([t], truth, t.policy, ax)
    ax.plot(*fixed_point(truth[k]), "kx", ms=8, mew=2, zorder=6)
    ax.plot(*fixed_point(fit), "P", mfc=c, mec="black", ms=10, mew=1.0, zorder=7)
    ax.autoscale_view()
    ax.set_xlabel(r"$\varepsilon$")
    ax.set_ylabel(r"$\dot\varepsilon$")
    ax.set_title(f"policy {t.policy}: one trial of mode {t.annotations['mode']} and its fit", fontsize=10)
    ax.legend(handles=[Patch(facecolor=c, alpha=0.3, edgecolor=c, label="fitted domain (hull)"),
                       Patch(facecolor="none", edgecolor="black", ls="--", label=f"true domain of {truth.labels[k]}"),
                       Line2D([], [], color="k", marker="x", ls="none", mew=2, label="true fixed point"),
                       Line2D([], [], marker="P", mfc=c, mec="black", ls="none", ms=9, label="fitted fixed point")],
              fontsize=8, loc="best")

# %% [markdown]
# **When are two trials the same model?**  `equivalence_pvalue(a, b)` tests that one model
# produced both (a Chow F-test of equal coefficients and an F-test of equal noise
# variances per output coordinate, Bonferroni-combined); `fit_bank` merges when the
# p-value exceeds `alpha` (default $10^{-3}$).  Two single trials are weak evidence.
# Over all pairs among the first 8 training trials of each mode: how often would the
# test merge two trials of the same mode, and two trials of different modes?

# %%
ALPHA = 1e-3
for p in truth.policies:
    labs = [truth.labels[k] for k in truth.indices(p)]
    first = [(t, t.annotations["mode"]) for lab in labs
             for t in [t for t in train.by_policy(p) if t.annotations["mode"] == lab][:8]]
    same, diff = [], []
    for i in range(len(first)):
        for j in range(i + 1, len(first)):
            merge = equivalence_pvalue(first[i][0], first[j][0]) > ALPHA
            (same if first[i][1] == first[j][1] else diff).append(merge)
    print(f"policy {p}: pairs of one mode that would merge {np.mean(same):.0%} (of {len(same)}); "
          f"pairs of different modes that would merge {np.mean(diff):.0%} (of {len(diff)})")

# %% [markdown]
# ## 3. A whole bank: fit, merge, compare with the truth
#
# `fit_bank(trials)` fits one model per trial and merges groups of trials while the
# equivalence test does not reject them at level `alpha` (default $10^{-3}$); each group
# is refitted on all of its transitions (a pooled group holds more transitions than a
# single trial, so tests against a group are sharper).  The bank's `priors` are the numbers of trials
# behind each model and `bank.sources[k]` the indices of those trials.  Trials too short
# to fit alone are skipped with `on_degenerate="skip"`.

# %%
bank = fit_bank(train, on_degenerate="skip")
unmerged = fit_bank(train, merge=False, on_degenerate="skip")
print(bank)
print(f"without merging: {len(unmerged)} models (one per fitted trial)")
for p in truth.policies:
    print(f"policy {p}: {len(bank.indices(p))} models learned, {len(truth.indices(p))} true modes")

# %% [markdown]
# Which trials ended up behind each learned model?  The hidden mode of each source trial
# (evaluation only) tells whether a model gathered the trials of exactly one mode.  We
# also name each learned model after the mode most of its trials came from, and compare
# the learned priors (normalised per controller) with the share of that mode among the
# training trials and with its true prevalence.

# %%
def matched_modes(b, trials):
    """The true mode most of each model's source trials came from (evaluation only)."""
    return [Counter(trials[i].annotations["mode"] for i in src).most_common(1)[0][0] for src in b.sources]


source_modes = [Counter(modes[i] for i in src) for src in bank.sources]
matched = matched_modes(bank, train)
print(f"{'model':>5}  {'trials':>6}  {'prior':>6}  {'share of training trials':>24}  {'true prevalence':>15}  "
      "modes of its trials")
for p in bank.policies:
    idx = bank.indices(p)
    tidx = truth.indices(p)
    prior = bank.priors[idx] / bank.priors[idx].sum()
    prev = dict(zip((truth.labels[k] for k in tidx), truth.priors[tidx] / truth.priors[tidx].sum()))
    share = Counter(t.annotations["mode"] for t in train.by_policy(p))
    for k, pr in zip(idx, prior):
        mix = ", ".join(f"{m}×{n}" for m, n in source_modes[k].most_common())
        sh = share[matched[k]] / len(train.by_policy(p))
        print(f"{bank.labels[k]:>5}  {len(bank.sources[k]):>6}  {pr:>6.3f}  {sh:>24.3f}  {prev[matched[k]]:>15.3f}  "
              f"{mix}")
pure = sum(len(c) == 1 for c in source_modes)
print(f"\n{pure} of {len(bank)} learned models hold trials of a single mode;",
      f"true modes with at least one learned model: {len(set(matched))} of {len(truth)}")
skipped = len(train) - sum(len(s) for s in bank.sources)
print(f"trials skipped as too short to fit: {skipped}")

# %% [markdown]
# For the plots and the filter below, a copy of the bank whose models carry the name of
# their matched mode with a prime (`D'` is "the learned model of mode D"; a second model
# of the same mode would get a number), reordered like the true modes.  The models
# themselves are unchanged.

# %%
order = sorted(range(len(bank)), key=lambda k: (bank[k].policy, truth.labels.index(matched[k]), k))
matched = [matched[k] for k in order]
seen, used, names = Counter(matched), Counter(), []
for m in matched:
    used[m] += 1
    names.append(f"{m}'" if seen[m] == 1 else f"{m}'{used[m]}")
reordered = bank.permuted(order)
learned = ModelBank([LinearPhaseModel(mdl.A, mdl.b, mdl.noise, mdl.domain, policy=mdl.policy, label=name)
                     for mdl, name in zip(reordered.models, names)], reordered.priors, sources=reordered.sources)
print(learned, learned.labels)

# %% [markdown]
# **Learned domains over the true ones**, per controller: each learned domain (the
# inflated convex hull of its trials' points) filled in the colour of its matched mode,
# each true domain as a dashed outline in the same colour; `+` marks the learned fixed
# points.  A learned domain is the region its trials visited, pushed out by the
# inflation margin: it can reach beyond the true domain (the margin) and miss the parts
# of it that no trial visited.

# %%
true_col = model_colors(truth)


def learned_colour(k):
    return true_col[truth.labels.index(matched[k])]


fig, axes = plt.subplots(1, 2, figsize=(14, 5), layout="constrained")
for ax, p in zip(axes, truth.policies):
    handles = []
    for k in learned.indices(p):
        c = learned_colour(k)
        ax.add_patch(domain_patch(learned[k].domain, facecolor=c, alpha=0.22, edgecolor=c, lw=0.8))
        ax.plot(*fixed_point(learned[k]), "+", color=c, ms=10, mew=2, zorder=5)
        handles.append(Patch(facecolor=c, alpha=0.5, edgecolor=c, label=f"{learned.labels[k]} learned"))
    for k in truth.indices(p):
        c = true_col[int(k)]
        ax.add_patch(domain_patch(truth[k].domain, facecolor="none", edgecolor=c, ls="--", lw=1.6, zorder=3))
        handles.append(Line2D([], [], color=c, ls="--", label=f"{truth.labels[k]} true"))
    ax.autoscale_view()
    ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
    ax.set_xlabel(r"$\varepsilon$")
    ax.set_ylabel(r"$\dot\varepsilon$")
    ax.set_title(f"policy {p}: {len(learned.indices(p))} learned domains (filled) over "
                 f"{len(truth.indices(p))} true ones (dashed)", fontsize=10)
    ax.legend(handles=handles, fontsize=8, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)

# %% [markdown]
# The overlaps make the overview busy; one panel per true mode is easier to read: the
# true domain (dashed), the learned model(s) matched to it (filled) and the training
# points of that mode (grey).  Each row shares its axes.

# %%
n_cols = max(len(truth.indices(p)) for p in truth.policies)
fig, grid = plt.subplots(len(truth.policies), n_cols, figsize=(3.0 * n_cols, 2.9 * len(truth.policies)),
                         sharex="row", sharey="row", layout="constrained", squeeze=False)
for row, p in zip(grid, truth.policies):
    tidx = truth.indices(p)
    for ax, k in zip(row, tidx):
        lab = truth.labels[k]
        for t in train.by_policy(p):
            if t.annotations["mode"] == lab:
                ax.plot(t.observations[:, 0], t.observations[:, 1], ".", color="0.55", ms=1.5, zorder=2)
        mine = [j for j in learned.indices(p) if matched[j] == lab]
        for j in mine:
            c = learned_colour(j)
            ax.add_patch(domain_patch(learned[j].domain, facecolor=c, alpha=0.3, edgecolor=c, lw=0.8, zorder=1))
        ax.add_patch(domain_patch(truth[k].domain, facecolor="none", edgecolor=true_col[int(k)], ls="--", lw=1.6,
                                  zorder=3))
        ax.autoscale_view()
        ax.set_title(f"{lab} (dashed) vs " + (", ".join(learned.labels[j] for j in mine) or "no learned model"),
                     fontsize=9)
        ax.set_xlabel(r"$\varepsilon$", fontsize=8)
        ax.tick_params(labelsize=7)
    row[0].set_ylabel(f"policy {p}\n" + r"$\dot\varepsilon$", fontsize=9)
    for ax in row[len(tidx):]:
        ax.set_axis_off()

# %% [markdown]
# ## 4. How many trials are enough?
#
# **Coverage curve.**  A held-out trial is *explained* when, filtered with its own
# controller's models, its context set never empties; `explained_fraction` reports the
# fraction of explained trials and of observations seen before the set emptied.  Because
# trials are numbered per controller, the first $n$ trials of each controller of the
# training set are exactly what `sample_behavior(system, None, n, seed=1)` would return:
# nested training sets for free.

# %%
sizes = [5, 10, 20, 40, 80, 160]
curve = []
for n in sizes:
    sub = TrialSet(t for t in train if t.annotations["seed"][2] < n)
    b = fit_bank(sub, on_degenerate="skip")
    cov = explained_fraction(b, held)
    curve.append((n, len(b), cov.trials, cov.observations))
print(f"{'trials/controller':>17} {'models':>7} {'explained trials':>17} {'explained obs':>14}")
for n, m, et, eo in curve:
    print(f"{n:>17} {m:>7} {et:>17.3f} {eo:>14.3f}")
print(f"(true bank: {len(truth)} models; it explains {explained_fraction(truth, held).trials:.3f} of the held-out "
      "trials)")

# %%
n_, m_, et_, eo_ = map(np.array, zip(*curve))
fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
ax.plot(n_, et_, "o-", label="held-out trials explained")
ax.plot(n_, eo_, "s--", label="held-out observations explained")
ax.set_xscale("log", base=2)
ax.set_xticks(n_, [str(v) for v in n_])
ax.set_ylim(0, 1.02)
ax.set_xlabel("training trials per controller")
ax.set_ylabel("explained fraction")
ax2 = ax.twinx()
ax2.plot(n_, m_, "d:", color="0.4", lw=1.0, label="models in the bank")
ax2.axhline(len(truth), color="0.4", ls="-", lw=0.6, label="true number of models")
ax2.set_ylabel("models in the bank", color="0.3")
ax2.set_ylim(0, max(m_.max(), len(truth)) + 2)
lines = ax.get_legend_handles_labels()
lines2 = ax2.get_legend_handles_labels()
ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="lower right", fontsize=8)
ax.set_title(f"coverage of {len(held)} held-out trials vs the training set", fontsize=10);

# %% [markdown]
# Why are the remaining held-out trials not explained?  At the first observation that
# empties the context set, either it lies outside the domains of every surviving model
# (no training trial of those models went there, up to the margin), or it is inside a domain but
# the transition needs more noise than the learned bounds allow.

# %%
cov = explained_fraction(learned, held)
reasons = {p: Counter() for p in learned.policies}
for t, frac in zip(held, cov.per_trial):
    if frac == 1.0:
        continue
    first = int(round(frac * len(t)))
    if first == 0:
        reasons[t.policy]["start outside every domain"] += 1
        continue
    r = filter_batch(learned, [t.observations[:first]], t.policy, return_mu=False)[0]
    alive = r.contexts()[-1]
    y = t.observations[first]
    why = "left the domains" if not any(learned[k].contains(y) for k in alive) else "noise outside the bounds"
    reasons[t.policy][why] += 1
print(f"bank from {N_TRAIN} trials per controller, {cov.n_trials} held-out trials:")
for p in learned.policies:
    mine = [f for t, f in zip(held, cov.per_trial) if t.policy == p]
    n_bad = sum(f < 1.0 for f in mine)
    print(f"  policy {p}: {n_bad} of {len(mine)} unexplained" + (f" {dict(reasons[p])}" if n_bad else ""))

# %% [markdown]
# **Sampling until the bank is good enough.**  `sample_until` automates the paper's
# indirect measures: it samples batches, scores each new batch with the bank fitted on
# the trials before it, adds it and refits — and stops when the explained fraction of a
# batch reaches `target`, or the budget runs out.  The report records, per batch, the
# number of models and how many new ones the batch added.

# %%
auto_bank, auto_trials, report = sample_until(system, None, target=0.95, batch_size=20, max_trials=400, seed=3,
                                              progress=False)
print(report.table())
print(f"\nstopped after {len(auto_trials)} trials with {len(auto_bank)} models;",
      "new models per batch:", [row["new_models"] for row in report.batches])

# %% [markdown]
# ## 5. The phase point from a measurement of ε alone
#
# A real agent often measures the controller error $\varepsilon$ but not its rate.
# `PhaseEstimator` runs a constant-velocity Kalman filter (filterpy) on the measured
# $\varepsilon$ and returns $(\varepsilon, \dot\varepsilon)$ — filtered (only the past, what an
# on-line agent has) or, with `smooth=True`, the Rauch–Tung–Striebel smoothed estimate
# (for off-line behavior sampling).  We take the longest held-out trial of controller 1,
# add Gaussian measurement noise to its $\varepsilon$ and estimate the phase points.
#
# In the synthetic system $\dot\varepsilon$ carries its own process noise: it is not
# exactly the step-to-step change of $\varepsilon$.  As a reference, the last row prints
# the error of the exact difference $\varepsilon_t - \varepsilon_{t-1}$ of the *true*,
# noise-free $\varepsilon$: even that is not $\dot\varepsilon$.

# %%
trial = max(held.by_policy(1), key=len)
true_pts = trial.observations
MEAS_STD = 0.01
measured = true_pts[:, 0] + np.random.default_rng(5).normal(0.0, MEAS_STD, len(trial))
est = PhaseEstimator(measurement_std=MEAS_STD, process_var=1e-3)
filt = est.estimate(measured)
smoothed = est.estimate(measured, smooth=True)


def rmse(a, b):
    return np.sqrt(np.nanmean((a - b) ** 2, axis=0))


print(f"trial of mode {trial.annotations['mode']}, {len(trial)} observations, measurement std {MEAS_STD}")
print(f"{'':<34}{'RMSE eps':>10}{'RMSE eps_dot':>14}")
print(f"{'raw measurement / its difference':<34}{rmse(measured, true_pts[:, 0]):>10.4f}"
      f"{rmse(np.r_[np.nan, np.diff(measured)], true_pts[:, 1]):>14.4f}")
for name, e in (("Kalman filter", filt), ("RTS smoother", smoothed)):
    r = rmse(e, true_pts)
    print(f"{name:<34}{r[0]:>10.4f}{r[1]:>14.4f}")
print(f"{'difference of the true eps':<34}{'':>10}{rmse(np.r_[np.nan, np.diff(true_pts[:, 0])], true_pts[:, 1]):>14.4f}")

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
t_ = np.arange(len(trial))
axes[0].plot(t_, true_pts[:, 0], "k-", lw=1.5, label="true")
axes[0].plot(t_, measured, ".", color="0.5", ms=4, label="measured")
axes[0].plot(t_, filt[:, 0], "-", color="tab:blue", lw=1, label="filtered")
axes[0].plot(t_, smoothed[:, 0], "-", color="tab:orange", lw=1, label="smoothed")
axes[0].set(xlabel="step t", ylabel=r"$\varepsilon$", title=r"$\varepsilon$: measured vs estimated")
axes[1].plot(t_, true_pts[:, 1], "k-", lw=1.5, label="true")
axes[1].plot(t_, filt[:, 1], "-", color="tab:blue", lw=1, label="filtered")
axes[1].plot(t_, smoothed[:, 1], "-", color="tab:orange", lw=1, label="smoothed")
axes[1].set(xlabel="step t", ylabel=r"$\dot\varepsilon$", title=r"$\dot\varepsilon$ estimated from $\varepsilon$ alone")
axes[2].plot(true_pts[:, 0], true_pts[:, 1], "k.-", lw=0.8, ms=4, label="true phase points")
axes[2].plot(filt[:, 0], filt[:, 1], ".-", color="tab:blue", lw=0.8, ms=3, label="filtered")
axes[2].plot(smoothed[:, 0], smoothed[:, 1], ".-", color="tab:orange", lw=0.8, ms=3, label="smoothed")
axes[2].set(xlabel=r"$\varepsilon$", ylabel=r"$\dot\varepsilon$", title="phase plane")
for ax in axes:
    ax.legend(fontsize=8)
    ax.title.set_fontsize(10)

# %% [markdown]
# ## 6. Filtering held-out trials with the learned bank
#
# The learned bank is an ordinary `ModelBank`: filter the held-out trials with it and
# build the context graph, as in the first tutorial with the true bank.  A held-out
# trial whose context set empties restarts from its controller's models (`on_empty`
# default `"reset"`): in the graph such a restart is a dashed edge, and a trial that
# starts outside every domain starts in `{}`.  Since each learned model carries its
# matched mode's name, we can also check how often the final context set holds only
# learned models of the trial's true mode — and compare with the true bank on the same
# held-out trials.

# %%
results = filter_batch(learned, [t.observations for t in held], [t.policy for t in held])
graph = ContextGraph(results, learned)
print(graph.summary())

# %%
graph.plot();

# %% [markdown]
# How good is the learned bank as a state abstraction?  For each held-out trial, the
# final context set is either exactly the (learned model of the) true mode, an
# *ambiguous* set that still holds the true mode together with others, or *wrong* (the
# true mode is not in it).  The same held-out trials filtered with the true bank give
# the reference.

# %%
def outcomes(b, names_, res, trials):
    """Per policy: fractions of final sets exact / ambiguous / wrong, context sets, restarts."""
    g = ContextGraph(res, b)
    out = {}
    for p in b.policies:
        mine = [i for i, t in enumerate(trials) if t.policy == p]
        fin = [{names_[k] for k in res[i].contexts()[-1]} for i in mine]
        true_ = [trials[i].annotations["mode"] for i in mine]
        exact = np.mean([f == {m} for f, m in zip(fin, true_)])
        ambiguous = np.mean([m in f and len(f) > 1 for f, m in zip(fin, true_)])
        wrong = np.mean([m not in f for f, m in zip(fin, true_)])
        restarted = np.mean([res[i].restarts.size > 0 for i in mine])
        out[p] = (exact, ambiguous, wrong, g.n_contexts(p), restarted)
    return out


true_results = filter_batch(truth, [t.observations for t in held], [t.policy for t in held])
print(f"{'bank':<8} {'policy':>6} {'exact':>6} {'ambiguous':>10} {'wrong':>6} {'context sets':>13} {'restarted':>10}")
for name, b, nm, res in (("learned", learned, matched, results), ("true", truth, truth.labels, true_results)):
    for p, (ex, am, wr, nc, rs) in outcomes(b, nm, res, held).items():
        print(f"{name:<8} {p:>6} {ex:>6.0%} {am:>10.0%} {wr:>6.0%} {nc:>13} {rs:>10.0%}")

# %% [markdown]
# **Coverage against discrimination.**  The learned noise bound is `radius_margin` × the
# largest residual of the model's trials (the merging does not depend on it).  A wider
# bound lets fewer held-out transitions fall outside it, but it also keeps wrong models
# in the context set longer, which tends to leave more trials in an ambiguous set; a
# tighter bound works the other way.  Refitting the same training set with a few margins
# shows the trade-off as measured here:

# %%
print(f"{'radius_margin':>13} {'models':>7} {'explained trials':>17}   final set exact / ambiguous / wrong (policy 0 | 1)")
for margin in (1.0, 1.5, 2.5):
    b = fit_bank(train, on_degenerate="skip", radius_margin=margin)
    res = filter_batch(b, [t.observations for t in held], [t.policy for t in held], return_mu=False)
    o = outcomes(b, matched_modes(b, train), res, held)
    cells = " | ".join(f"{o[p][0]:.0%} / {o[p][1]:.0%} / {o[p][2]:.0%}" for p in b.policies)
    print(f"{margin:>13} {len(b):>7} {explained_fraction(b, held).trials:>17.3f}   {cells}")
