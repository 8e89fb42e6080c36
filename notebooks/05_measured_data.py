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
# # Measured data: observation noise, outliers and fitted banks
#
# The first two tutorials filtered the exact phase points $y_t$ of the synthetic system.
# A sensor gives something else: **measurements**
#
# $$ z_t = y_t + v_t, \qquad v_t \in V \text{ (bounded observation noise, drawn anew at every step)}, $$
#
# and now and then a **glitch** — one reading far off.  The context filter's set
# membership is exact: a model leaves the context set for good when one transition needs
# noise outside its bound $W_k$.  With measurements, the residual the filter tests is
#
# $$ z_{t+1} - A_k z_t - b_k \;=\; w_t + v_{t+1} - A_k v_t , $$
#
# which can leave $W_k$ even for the true model.  This notebook shows what that does and
# the three options made for it:
#
# 1. the problem, on one trajectory of the Figure-1 system: the exact filter restarts
#    again and again;
# 2. `ContextFilter(bank, obs_noise=V)`: the filter runs on an *effective bank* whose
#    bounds hold $w + v' - A v$;
# 3. outliers: `on_empty="skip"` (with `max_skips`) keeps the evidence through a glitch,
#    `carry=` lets a restart keep part of it;
# 4. fitting a bank from noisy trials: `fit_bank(..., obs_noise=V)`, `greedy=False`,
#    `jackknife=...` and the leave-trials-out report;
# 5. accuracy over a few hundred trials, against filterpy's MMAE and IMM on the same data.
#
# Every random draw uses an explicit seed.  Measured numbers are never typed into the
# text: the cells print them.

# %%
import textwrap
import warnings
from collections import Counter

import matplotlib.pyplot as plt
import numpy as np

import ctxfilter
from ctxfilter import (BoxTruncatedGaussian, ContextFilter, CtxfilterError, Trial, TrialSet, TruncatedGaussian,
                       UniformNoise, effective_bank, filter_batch, fit_bank)
from ctxfilter.plotting import model_colors, plot_beliefs
from ctxfilter.systems import figure1

np.set_printoptions(precision=4, suppress=True)
print("ctxfilter", ctxfilter.__version__)

# %% [markdown]
# ## 1. The problem: exact set membership on measured data
#
# `figure1()` is the system of the first tutorial: controller 0 elicits modes A–E
# (box-truncated Gaussian process noise, std 0.015 per coordinate, bound
# $\lvert w_i \rvert \le 0.03$), controller 1 modes I–IV (Gaussian noise of std 0.02,
# truncated to Mahalanobis radius 3).  Our sensor adds noise of std 0.0075 per
# coordinate, truncated at 3 of its std — half the process noise of controller 0, the
# level of `benchmarks/vs_filterpy.py` for that controller:

# %%
system = figure1()
bank = system.bank
SV = 0.0075                                               # std of the observation noise per coordinate
V = BoxTruncatedGaussian(std=[SV, SV], half_width=[3 * SV, 3 * SV])
print(bank)
print("observation noise V:", V)
print("    exact std", np.sqrt(np.diag(V.cov)))
for k in (0, 5):
    print(f"model {bank.labels[k]}'s noise: {bank[k].noise}")
    print("    exact std", np.sqrt(np.diag(bank[k].noise.cov)))

# %% [markdown]
# How often does the *true* model rule out one of its own transitions once it is measured
# (a residual outside its noise bound, or a point outside its domain)?
# `ModelBank.transition_loglik` gives every model's log-density of every
# transition (`-inf`: impossible).  Over many trials, the share of transitions that the
# true model itself rules out:

# %%
rng = np.random.default_rng(1)
pool = system.sample_trials(0, 200, rng) + system.sample_trials(1, 200, rng)
for p in bank.policies:
    exact_out, noisy_out, n_tr = 0, 0, 0
    for t in (t for t in pool if t.policy == p):
        k = t.annotations["model"]
        z = t.observations + V.sample(len(t), rng)
        exact_out += np.isneginf(bank.transition_loglik(t.observations)[:, k]).sum()
        noisy_out += np.isneginf(bank.transition_loglik(z)[:, k]).sum()
        n_tr += len(t) - 1
    print(f"policy {p}: of {n_tr} transitions, the true model rules out")
    print(f"    {exact_out / n_tr:.2%} on exact data, {noisy_out / n_tr:.2%} measured")

# %% [markdown]
# On exact data the true model never rules itself out; on measured data it does, now and
# then.  Each time, the true model leaves the context set: the set goes on with wrong
# models only, or — when the true model was the last one in it, as it is after the first
# few steps — it empties and, under the default `on_empty="reset"`, the filter restarts
# from the priors of the models whose domain holds the current point.
#
# One trajectory makes it visible.  From 30 seeded trials of controller 0 we take the one
# on which the exact filter restarts most often — a bad case, chosen to show the effect
# (section 5 measures how much it costs on average).  The plots: the phase points and the
# measurements; the size of the context set $\lvert K_t\rvert$ over time, with each
# restart marked; and the belief of the true model $\mu_t(k^\ast)$.

# %%
rng = np.random.default_rng(2)
trials0 = system.sample_trials(0, 30, rng)
measured0 = [t.observations + V.sample(len(t), rng) for t in trials0]
exact_filter = ContextFilter(bank)                         # on_empty="reset", no obs_noise: exact semantics
n_restarts = [exact_filter.run(z, 0).restarts.size for z in measured0]
pick = int(np.argmax(n_restarts))
trial, z = trials0[pick], measured0[pick]
k_true = trial.annotations["model"]
print(f"trial {pick}: mode {trial.annotations['mode']}, {len(trial)} observations")

on_exact = exact_filter.run(trial.observations, 0)
on_measured = exact_filter.run(z, 0)
for name, r in (("exact data", on_exact), ("measured data", on_measured)):
    print(f"exact filter, {name:<13}: restarts at steps {r.restarts.tolist()}")
    print(f"    final set {bank.format_set(r.contexts()[-1])}, belief of {bank.labels[k_true]} {r.mu[-1, k_true]:.3f}")


# %%
def set_sizes(result):
    return np.array([len(s) for s in result.contexts()])


def trajectory_figure(runs, title):
    """Phase plane, |K_t| and the true model's belief for a few (label, data, result, style) runs."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.9), layout="constrained")
    col = model_colors(bank, 0)[k_true]
    axes[0].plot(*trial.observations.T, "-", color=col, lw=1.5, label=r"phase points $y_t$")
    axes[0].plot(*z.T, ".", color="0.3", ms=5, label=r"measurements $z_t$")
    axes[0].plot(*trial.observations[0], "o", color=col, ms=7)
    axes[0].set(xlabel=r"$\varepsilon$", ylabel=r"$\dot\varepsilon$",
                title=f"a trial of mode {trial.annotations['mode']}")
    t_ = np.arange(len(trial))
    for label, r, style in runs:
        line, = axes[1].step(t_, set_sizes(r), where="post", ls=style, label=label)
        axes[1].plot(r.restarts, set_sizes(r)[r.restarts], "x", color=line.get_color(), ms=8, mew=2)
        axes[2].plot(t_, r.mu[:, k_true], ls=style, marker=".", color=line.get_color(), label=label)
    axes[1].set(xlabel="step t", ylabel=r"$|K_t|$", title=r"context set size ($\times$ = restart)",
                yticks=range(0, 6))
    axes[2].set(xlabel="step t", ylabel=rf"$\mu_t$({bank.labels[k_true]})", ylim=(-0.03, 1.03),
                title="belief of the true model")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.title.set_fontsize(10)
    fig.suptitle(title, fontsize=11)


trajectory_figure([("exact data", on_exact, "-"), ("measured data", on_measured, "--")],
                  'the exact filter (on_empty="reset") on exact and on measured data')

# %% [markdown]
# On exact data the set shrinks to the true model and stays there.  On measured data each
# restart sends the belief of the true model back to its prior among the models whose
# domain holds the current point; until the next few transitions rule the others out
# again, the filter's answer is a guess.  Keeping the empty set instead
# (`on_empty="keep"`) is no way out: it stays empty, with all beliefs 0, until the next
# explicit reset (section 5 measures both).
#
# ## 2. `obs_noise=`: the effective bank
#
# `ContextFilter(bank, obs_noise=V)` (and `filter_batch(..., obs_noise=V)`) reads the
# observations as $z = y + v$, $v \in V$.  `V` must be a *bounded* noise object of the
# bank's dimension: a `BoxTruncatedGaussian`, a `UniformNoise`, or a `TruncatedGaussian`
# with a finite radius; anything else is refused with an error that says so.

# %%
for bad in (TruncatedGaussian(cov=SV ** 2 * np.eye(2), radius=np.inf),      # unbounded
            UniformNoise(half_width=[0.02, 0.02, 0.02]),                      # wrong dimension
            0.0075):                                                          # not a noise object
    try:
        ContextFilter(bank, obs_noise=bad)
    except CtxfilterError as exc:                        # ValidationError / ParameterTypeError
        print(textwrap.fill(f"{type(exc).__name__}: {exc}", 72, subsequent_indent="    "))

# %% [markdown]
# The filter then runs its unchanged kernels on the **effective bank**
# `effective_bank(bank, V)` (`ContextFilter.effective_bank`).  For every model:
#
# * **noise bound**: an *outer* bound of the Minkowski sum $W_k \oplus V \oplus (-A_k V)$ —
#   a transition of the true model, measured through $V$, always passes.  For box-family
#   noise (`BoxTruncatedGaussian`, `UniformNoise`) it is the tightest box, exactly
#   $h_w + h_v + \lvert A\rvert h_v$; for ellipsoidal noise (`TruncatedGaussian`) an
#   outer ellipsoid;
# * **domain**: $D_k \oplus V$ (boxes and polytope facets exactly, ellipsoids by an outer
#   ellipsoid) — a measured point of the domain stays inside;
# * **density** — an approximation, documented: the density of $w + v' - A v$ is a
#   convolution of truncated densities without a closed form; the effective noise is a
#   Gaussian with the residual's *exact* covariance
#   $C_w + C_v + A C_v A^\top$, truncated to the outer bound (per coordinate, correlations
#   dropped, in the box family; full covariance in the ellipsoid family).  Successive
#   residuals share $v_t$; they are scored as independent, as a bank of Kalman filters
#   with $H = I$ would.
#
# Model A (box noise) and model I (ellipsoidal noise), checked against those formulas:

# %%
eff = effective_bank(bank, V)
A_m, A_eff = bank[0], eff[0]
h_w, h_v = A_m.noise.half_width, V.half_width
C = A_m.noise.cov + V.cov + A_m.A @ V.cov @ A_m.A.T
print("model A, noise    ", A_m.noise)
print("       effective  ", A_eff.noise)
print("  h_w + h_v + |A| h_v    ", h_w + h_v + np.abs(A_m.A) @ h_v)
print("  sqrt diag(C_w + C_v + A C_v A^T)", np.sqrt(np.diag(C)))
print("  effective std                   ", A_eff.noise.std)
print("  domain", A_m.domain)
print("      ->", A_eff.domain)
I_m, I_eff = bank[5], eff[5]
print("model I, noise    ", I_m.noise)
print("       effective  ", I_eff.noise)
print("  domain", I_m.domain)
print("      ->", I_eff.domain)
print("the filter runs on these models:",
      all(a == b for a, b in zip(ContextFilter(bank, obs_noise=V).effective_bank.models, eff.models)))

# %% [markdown]
# What the context set means now: the models that no **single** transition test has ruled
# out.  The true model is never ruled out by noise within the declared bounds; the set is a superset of the models consistent
# with the whole sequence (consecutive residuals share $v_t$, and the set test does not
# use that), and the wider bounds keep wrong models in the set a little longer — the
# belief has to tell them apart.  The same trajectory:

# %%
noisy_filter = ContextFilter(bank, obs_noise=V)
with_obs = noisy_filter.run(z, 0)
print(f"obs_noise=V, measured data: restarts at steps {with_obs.restarts.tolist()}")
print(f"    final set {bank.format_set(with_obs.contexts()[-1])}, belief of {bank.labels[k_true]} "
      f"{with_obs.mu[-1, k_true]:.3f}")
for name, r in (("exact filter, exact data", on_exact), ("exact filter, measured", on_measured),
                ("obs_noise=V, measured", with_obs)):
    print(f"  {name:<25} |K_t| = {set_sizes(r).tolist()}")
print(f"  obs_noise=V, measured: smallest belief of {bank.labels[k_true]} after step 0: "
      f"{with_obs.mu[1:, k_true].min():.3f}")

fig, axes = plt.subplots(1, 2, figsize=(13, 3.6), layout="constrained")
plot_beliefs(on_measured, bank, ax=axes[0], title="exact filter on measured data (restarts in red)")
plot_beliefs(with_obs, bank, ax=axes[1], title="obs_noise=V on measured data");

# %% [markdown]
# ## 3. Outliers: `on_empty="skip"`, `max_skips` and `carry`
#
# `obs_noise` covers noise of a known bound.  A glitch — one reading far outside any
# bound — still empties the set, and `"reset"` throws away everything the trial said so
# far.  With `on_empty="skip"` an observation that would empty a non-empty set is treated
# as an **outlier**: the set, the beliefs and the previous observation stay as they were,
# the step is listed in `FilterResult.skipped` (`ContextFilter.skipped` after an
# `update`), and the next transition is scored from the last *accepted* observation with
# the model iterated over the gap ($A^2$, $b_2 = b + A b$, the two-step noise bound).
# After `max_skips` (default 2) skipped observations in a row, the next emptying one
# restarts the filter as `"reset"` does — a real change of mode must not be skipped
# forever.
#
# `carry=c` (with `"reset"` or `"skip"`) makes a restart keep evidence: its prior is
# $(1 - c)\,\pi_k / \sum \pi + c\,\mu_k$, with $\mu$ the beliefs just before the
# observation that forced it (restricted to the models whose domain holds that
# observation).  The **context set** after a restart does not depend on `c` — it is
# `"reset"`'s set — only the beliefs inside it remember.
#
# A test trajectory: 30 steps of model A from a seeded start, measured through $V$, and
# one glitch at step 20 that moves $\varepsilon$ by 0.15 (20 std of the sensor noise).

# %%
rng = np.random.default_rng(8)
k_out = 0                                                   # model A
mA = bank[k_out]
while True:                                                 # a start from which A stays in its domain for 30 steps
    y = mA.sample(mA.domain.sample(rng=rng), 30, rng)
    if len(y) == 31:
        break
zo = y + V.sample(len(y), rng)
GLITCH = 20
zo[GLITCH, 0] += 0.15

variants = {"reset + obs_noise": dict(on_empty="reset", obs_noise=V),
            "reset + obs_noise, carry=0.5": dict(on_empty="reset", obs_noise=V, carry=0.5),
            "skip + obs_noise": dict(on_empty="skip", obs_noise=V)}
outlier_runs = {name: ContextFilter(bank, **kw).run(zo, 0) for name, kw in variants.items()}
for name, r in outlier_runs.items():
    print(f"{name:<29} restarts {str(r.restarts.tolist()):<9} skipped {str(r.skipped.tolist()):<5}")
    print(f"    belief of A at steps 19..23 {r.mu[GLITCH - 1:GLITCH + 4, k_out].round(3)}, end "
          f"{r.mu[-1, k_out]:.3f}")
same_sets = outlier_runs["reset + obs_noise"].contexts() == outlier_runs["reset + obs_noise, carry=0.5"].contexts()
print("carry changes the context sets:", not same_sets)

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 3.8), layout="constrained")
t_ = np.arange(len(zo))
axes[0].plot(t_, y[:, 0], "-", color="0.6", lw=1.5, label=r"$\varepsilon$ (phase point)")
axes[0].plot(t_, zo[:, 0], ".", color="k", ms=5, label=r"measured $\varepsilon$")
axes[0].annotate("glitch", (GLITCH, zo[GLITCH, 0]), xytext=(GLITCH + 3, zo[GLITCH, 0] - 0.03),
                 arrowprops=dict(arrowstyle="->"), fontsize=9)
axes[0].set(xlabel="step t", ylabel=r"$\varepsilon$", title="model A, one glitch at step 20")
for (name, r), style in zip(outlier_runs.items(), ("--", "-.", "-")):
    axes[1].plot(t_, r.mu[:, k_out], ls=style, marker=".", label=name)
axes[1].axvline(GLITCH, color="0.7", lw=0.8)
axes[1].set(xlabel="step t", ylabel=r"$\mu_t$(A)", ylim=(-0.03, 1.03), title="belief of the true model")
for ax in axes:
    ax.legend(fontsize=8)
    ax.title.set_fontsize(10)

# %% [markdown]
# Under `"reset"` the glitch empties the set, the restart lands on the models whose domain
# holds the glitch point, and the next observation — back on the trajectory — empties it
# again: two restarts and a belief that needs several transitions to recover.  `"skip"`
# never leaves the true model.  `carry=0.5` keeps half of the belief at each restart: the
# first mixes the priors with the evidence before the glitch, the second with what the
# first one left — the same context sets as `"reset"`, better beliefs inside them.  It can
# carry only what there is: a glitch that lands outside *every* domain empties the set at
# the restart itself (the restart is retried at the next observation, from beliefs that
# are all 0), and then `carry` changes nothing:

# %%
zo2 = y + V.sample(len(y), np.random.default_rng(9))
zo2[GLITCH, 1] += 0.1                        # ε̇ above every domain of controller 0
for name in ("reset + obs_noise", "reset + obs_noise, carry=0.5", "skip + obs_noise"):
    r = ContextFilter(bank, **variants[name]).run(zo2, 0)
    print(f"{name:<29} set at step 20: {bank.format_set(r.contexts()[GLITCH])}")
    print(f"    belief of A at steps 19..23 {r.mu[GLITCH - 1:GLITCH + 4, k_out].round(3)}")

# %% [markdown]
# **`max_skips`.**  Bursts of 1, 2 and 3 glitches in a row, step by step with
# `ContextFilter.update`: with the default `max_skips=2` the third emptying observation in
# a row restarts the filter (`restarted`), and the count starts again.

# %%
for burst in (1, 2, 3):
    zb = y + V.sample(len(y), np.random.default_rng(10))
    zb[GLITCH:GLITCH + burst, 0] += 0.15
    f = ContextFilter(bank, on_empty="skip", obs_noise=V)           # max_skips=2 (default)
    f.reset(0, zb[0])
    events = []
    for t in range(1, len(zb)):
        f.update(zb[t])
        if f.skipped or f.restarted:
            events.append(f"{t} {'skipped' if f.skipped else 'restarted'}")
    print(f"burst of {burst}: belief of A at the end {f.mu[k_out]:.3f}")
    print(f"    steps {', '.join(events)}")

# %% [markdown]
# In the burst of 3 the observation after the restart, back on the trajectory, is skipped
# in its turn: the filter restarted *at a glitch point*, and seen from there the true
# trajectory is the outlier — until `max_skips` runs out again or the transitions from the
# glitch point fit.
#
# One caution: `"skip"` without `obs_noise` treats ordinary measurement noise as outliers
# too (any transition outside the exact bounds), and on exact data with a *fitted* bank an
# emptying observation is often a misfit of the model rather than a glitch — the README's
# filterpy section measures `"skip"` losing accuracy there.  `"reset"` stays the default.
#
# ## 4. Fitting a bank from noisy trials
#
# `fit_bank` fits one model per trial and merges equivalent ones (tutorial 2).  Fitted on
# measurements, a model's residuals are $w + v' - A v$: its fitted noise already holds the
# observation noise.  A filter run with `obs_noise=V` on such a bank would enlarge the bounds
# a second time.  `fit_bank(..., obs_noise=V)` takes the observation noise back out
# (`deflate_for_obs_noise`): residual covariance minus $C_v + A C_v A^\top$, the smallest
# process-noise bound whose *effective* bound holds `radius_margin` × every residual, and
# box and polytope domains shrunk by $V$'s bound.  $A$ keeps its least-squares value, which
# noisy regressors bias towards 0 (errors in variables; not corrected).
#
# Two more options of issue 11:
#
# * `greedy=False` merges agglomeratively (the most compatible pair of groups first)
#   instead of assigning each trial to the best group as it comes, so that two close modes
#   are not joined through short trials whose tests have little power;
# * `jackknife=True` grows each model's domain by at least the margin its own trials need
#   to cover each other when one is left out; `jackknife="policy"` gives every model of a
#   controller the largest such margin among all of the controller's models.
#
# 40 noisy training trials per controller, with their own seed:

# %%
rng = np.random.default_rng(11)
clean_train = system.sample_trials(0, 40, rng) + system.sample_trials(1, 40, rng)
train = TrialSet(Trial(t.observations + V.sample(len(t), rng), t.policy, t.annotations) for t in clean_train)
print(train)

naive = fit_bank(train, on_degenerate="skip")
fitted, report = fit_bank(train, on_degenerate="skip", obs_noise=V, greedy=False, jackknife="policy",
                          report=True, labels="mode")
print("naive fit:      ", naive)
print("with obs_noise: ", fitted)


def majority_modes(b):
    """The true mode most of each model's training trials came from (evaluation only)."""
    return [Counter(train[i].annotations["model"] for i in src).most_common(1)[0][0] for src in b.sources]


def std(noise, cov=None):
    """The exact std per coordinate of a (truncated) noise (or of cov), in units of 1e-3, as text."""
    return "/".join(f"{1e3 * x:.1f}" for x in np.sqrt(np.diag(noise.cov if cov is None else cov)))


naive_of = dict(zip(majority_modes(naive), naive.models))      # one model per mode in both banks here
eff_fitted = effective_bank(fitted, V)
print("\nprocess noise w, std per coordinate x 1000 (exact: of the truncated noise)")
print(f"{'':>11} {'naive fit':>9}  {'--- with obs_noise=V ---':>26} {'true':>9}")
print(f"{'mode':>4} {'trials':>6} {'exact':>9}  {'Gaussian':>9} {'radius':>6} {'exact':>9} {'exact':>9}")
for k, (mdl, mode) in enumerate(zip(fitted.models, majority_modes(fitted))):
    print(f"{bank.labels[mode]:>4} {len(fitted.sources[k]):>6} {std(naive_of[mode].noise):>9}  "
          f"{std(mdl.noise, mdl.noise.cov_matrix):>9} {mdl.noise.radius:>6.2f} {std(mdl.noise):>9} "
          f"{std(bank[mode].noise):>9}")
print("\nthe residual the filter scores, w + v' - A v:")
print("exact std x 1000 of the effective noise")
print(f"{'mode':>4} {'fitted bank':>12} {'true bank':>12}")
for k, mode in enumerate(majority_modes(fitted)):
    print(f"{bank.labels[mode]:>4} {std(eff_fitted[k].noise):>12} {std(eff[mode].noise):>12}")

# %% [markdown]
# Read the columns from the left.  The naive fit's noise holds the observation noise (its
# std is above the true one).  With `obs_noise`, the Gaussian's std parameter comes out
# close to the true std, but its truncation radius is small: the radius is the smallest
# whose *effective* bound holds the residuals, and the effective bound (an outer
# ellipsoid of $W \oplus V \oplus (-A V)$, with the box $V$ inside an ellipsoid) already
# covers most of them.  Truncated at such a radius, the fitted noise's exact covariance —
# which is what the effective density uses — is smaller than the truth, most visibly on
# controller 0, so the filter scores the fitted models with a narrower density than the
# true models' (the last two columns).  The bounds, which decide the context set, hold
# the training residuals by construction.

# %% [markdown]
# **The report** (`report=True`) is a leave-trials-out estimate of how the bank
# generalises: the trials of each controller are dealt to `folds` folds (default 5, seeded),
# the bank is refitted without each fold with the same options, and the held-out trials are
# scored with the observation noise:
#
# * `start_coverage` — held-out trials whose first observation lies in the domain of a
#   model of their own mode (the model's majority label, with `labels=`);
# * `transition_coverage` — held-out transitions such a model explains;
# * `trial_coverage` — held-out trials the filter follows without a restart;
# * `accuracy` — held-out trials whose final most probable model has the trial's label;
# * `purity` — per model of the final bank, the share of its trials with its majority label.
#
# The same report for the bank fitted with the defaults (no `obs_noise`, `greedy=True`, no
# jackknife) — filtered, as it was fitted, without `obs_noise`:

# %%
_, naive_report = fit_bank(train, on_degenerate="skip", report=True, labels="mode")
print(f"{'':<21}{'defaults':>17}{'issue-11 options':>19}")
for field in ("start_coverage", "transition_coverage", "trial_coverage", "accuracy"):
    print(f"{field:<21}{getattr(naive_report, field):>17.3f}{getattr(report, field):>19.3f}")
print(f"{'models per fold':<21}{str(naive_report.n_models):>17}{str(report.n_models):>19}")
print("purity per model:", " ".join(f"{x:.2f}" for x in report.purity))
print("(issue-11 options: obs_noise=V, greedy=False, jackknife='policy')")

# %% [markdown]
# ## 5. Accuracy over many trials, against filterpy
#
# 100 test trials per controller with their own seed, measured through $V$.  A trial counts
# as identified at step $s$ when the true mode holds the largest belief after observation
# $s$ and that belief is positive (the criterion of `benchmarks/vs_filterpy.py`); accuracy
# at step 5 is over the trials longer than 5 observations.  The first row, the exact filter
# on the *exact* phase points of the same trials, is the reference: what the data would
# allow without the sensor.
#
# The peers: filterpy's `MMAEFilterBank` and `IMMEstimator` (stay probability 0.999), one
# `KalmanFilter` per model of the trial's controller with $F = A$, $B = b$ (input $u = 1$),
# $Q$ the model's noise covariance, $H = I$, $R$ the covariance of $V$, started at
# $x_0 = z_0$, $P_0 = R$.  They know the same observation noise but not its bound, and use
# no domains.

# %%
from filterpy.kalman import IMMEstimator, KalmanFilter, MMAEFilterBank   # noqa: E402  (a core dependency)


def kalman_beliefs(kind, b, policy, zs, stay=0.999):
    """Model probabilities (T, len(b)) of filterpy's MMAE or IMM over the policy's models of bank b."""
    idx = b.indices(policy)
    filters = []
    for j in idx:
        m = b[j]
        kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=1)
        kf.F, kf.B, kf.Q, kf.H, kf.R = m.A.copy(), m.b.reshape(2, 1).copy(), m.noise.cov.copy(), np.eye(2), V.cov.copy()
        kf.x, kf.P = zs[0].reshape(2, 1).copy(), V.cov.copy()
        filters.append(kf)
    p = b.priors[idx] / b.priors[idx].sum()
    if kind == "MMAE":
        est = MMAEFilterBank(filters, p.copy(), 2)
    else:
        M = np.full((idx.size, idx.size), (1 - stay) / (idx.size - 1))
        np.fill_diagonal(M, stay)
        est = IMMEstimator(filters, p.copy(), M)
    out = np.zeros((len(zs), len(b)))
    out[0, idx] = p
    for t in range(1, len(zs)):
        est.predict(np.array([[1.0]]))
        est.update(zs[t].reshape(2, 1))
        out[t, idx] = est.p if kind == "MMAE" else est.mu
    return out


# %% [markdown]
# The test data, and the score: beliefs over models are summed into beliefs over the true
# modes (a fitted model counts for the mode most of its training trials came from).

# %%
rng = np.random.default_rng(12)
test = system.sample_trials(0, 100, rng) + system.sample_trials(1, 100, rng)
exact_zs = [t.observations for t in test]
zs = [t.observations + V.sample(len(t), rng) for t in test]
policies = [t.policy for t in test]
true_modes = np.array([t.annotations["model"] for t in test])


def mode_beliefs(mu, modes_of_models):
    """Beliefs over models (T, n) summed into beliefs over the true modes (T, 9)."""
    out = np.zeros((mu.shape[0], len(bank)))
    for j, m in enumerate(modes_of_models):
        out[:, m] += mu[:, j]
    return out


def right_per_step(beliefs, steps=range(1, 11)):
    """Per trial: identified at the end, and at each step s (NaN for trials not longer than s)."""
    final, at = [], []
    for B, k in zip(beliefs, true_modes):
        ok = (B[:, k] >= B.max(axis=1)) & (B[:, k] > 0)
        final.append(ok[-1])
        at.append([ok[s] if len(B) > s else np.nan for s in steps])
    return np.array(final), np.array(at, dtype=float)


# %%
identity, fitted_modes = list(range(len(bank))), majority_modes(fitted)
cases = {}                        # bank · method -> (final right per trial, right per step and trial, restarted, skipped)
for name, b, modes_, kw, data in (
        ("true · reset · exact data", bank, identity, {}, exact_zs),
        ("true · reset", bank, identity, {}, zs),
        ("true · keep", bank, identity, dict(on_empty="keep"), zs),
        ("true · skip", bank, identity, dict(on_empty="skip"), zs),
        ("true · reset + obs_noise", bank, identity, dict(obs_noise=V), zs),
        ("true · skip + obs_noise", bank, identity, dict(on_empty="skip", obs_noise=V), zs),
        ("fitted · reset + obs_noise", fitted, fitted_modes, dict(obs_noise=V), zs),
        ("fitted · skip + obs_noise", fitted, fitted_modes, dict(on_empty="skip", obs_noise=V), zs)):
    res = filter_batch(b, data, policies, **kw)
    cases[name] = (*right_per_step([mode_beliefs(r.mu, modes_) for r in res]),
                   sum(r.restarts.size > 0 for r in res), sum(r.skipped.size for r in res))
with warnings.catch_warnings():
    warnings.simplefilter("ignore", RuntimeWarning)     # filterpy's likelihoods can underflow on a wrong model
    for kind in ("MMAE", "IMM"):
        B = [kalman_beliefs(kind, bank, p, z) for p, z in zip(policies, zs)]
        cases[f"true · filterpy {kind}"] = (*right_per_step(B), None, None)
    B = [mode_beliefs(kalman_beliefs("MMAE", fitted, p, z), fitted_modes) for p, z in zip(policies, zs)]
    cases["fitted · filterpy MMAE"] = (*right_per_step(B), None, None)

print(f"{len(test)} test trials, measured through V: accuracy after observation 1")
print("and 5 and at the end; trials with a restart; skipped observations\n")
print(f"{'bank · method':<27}{'1':>6}{'5':>6}{'end':>6}{'restarts':>9}{'skips':>6}")
for name, (final, at, n_restarted, n_skipped) in cases.items():
    counts = "" if n_restarted is None else f"{n_restarted:>9}{n_skipped:>6}"
    print(f"{name:<27}{np.nanmean(at[:, 0]):>6.3f}{np.nanmean(at[:, 4]):>6.3f}"
          f"{final.mean():>6.3f}{counts}")

# %% [markdown]
# Where do two methods disagree?  Counted trial by trial on the shared test trials, after
# observation 5 and at the end:

# %%
pairs = [("true · skip + obs_noise", "true · filterpy MMAE"),
         ("true · reset", "true · skip + obs_noise"),
         ("fitted · skip + obs_noise", "fitted · filterpy MMAE")]
for a, b_ in pairs:
    print(f"(1) {a}  vs  (2) {b_}")
    for when, fa, fb in (("step 5", cases[a][1][:, 4], cases[b_][1][:, 4]), ("final", cases[a][0], cases[b_][0])):
        keep = ~np.isnan(fa)
        fa, fb = fa[keep].astype(bool), fb[keep].astype(bool)
        print(f"    {when:<6}  only (1) right {np.sum(fa & ~fb):>2}, only (2) right {np.sum(~fa & fb):>2}, "
              f"both wrong {np.sum(~fa & ~fb):>2}  (of {fa.size})")

# %%
fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
steps = np.arange(1, 11)
shown = ["true · reset · exact data", "true · reset", "true · reset + obs_noise",
         "true · skip + obs_noise", "true · filterpy MMAE", "true · filterpy IMM",
         "fitted · skip + obs_noise", "fitted · filterpy MMAE"]
styles = [dict(color="k"), dict(color="C3", ls="--"), dict(color="C0", lw=5, alpha=0.35), dict(color="C2"),
          dict(color="C1", ls=":"), dict(color="C4", ls=":"), dict(color="C2", ls="-."), dict(color="C1", ls="-.")]
for name, style in zip(shown, styles):          # reset + obs_noise: the wide pale line (under skip + obs_noise)
    ax.plot(steps, np.nanmean(cases[name][1], axis=0), marker="o", ms=3, label=name, **style)
ax.set(xlabel="observation s since the reset (over the trials longer than s)", ylabel="accuracy", xticks=steps,
       title="mode identification on measured data: accuracy after each observation")
ax.legend(fontsize=8, loc="lower right");

# %% [markdown]
# Read the table with its size in mind: 200 trials of one system at one noise level and
# one seed, so a difference of one or two trials is within chance.  The README's filterpy
# section gives the protocol's figures (900 trials per controller and two systems, with
# paired intervals).  What the run shows is how each option acts on measured data: without
# them the exact filter restarts (`reset`) or gets stuck on the empty set (`keep`);
# `skip` alone keeps the evidence but skips ordinary noise as outliers; with `obs_noise`
# the true model is never ruled out, and the table puts the result beside the Kalman
# banks, which are given the same observation noise (its covariance, not its bound) and
# the same models.  The fitted bank, from 40 noisy trials per controller, restarts on a few
# test trials: its domains and bounds come from the training trials alone, and a test
# trial can leave them.  filterpy's MMAE on the same fitted models has no domains and no
# bounds, so it has nothing to restart from.
#
# ## 6. Where to read more
#
# * README, "Measured data: observation noise, outliers, fitted banks — against filterpy":
#   the measured comparison on the Figure-1 system and a 4-D system with 8 modes (accuracy
#   tables with paired intervals, the outlier probe, fitted banks, speed per model-step).
# * docs/design.md, "Measured data: observation noise and outliers": the exact semantics of
#   `obs_noise`, `"skip"` and `carry`, and what the context set means with them.
# * `ctxfilter.effective` (API reference): the effective noise, domain and bank.
# * `benchmarks/vs_filterpy.py` and `benchmarks/vs_filterpy_protocol.md`: the full
#   comparison and its protocol (`--quick` for a smoke run).
