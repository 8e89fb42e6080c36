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
# # The foraging world: component policies, context sets and a composite policy
#
# Coelho & Grupen (1998, §4) test their method on a foraging task taken from Araujo &
# Grupen (1996).  A frog with a limited store of energy must find, approach and strike
# prey on a 2-D pond that is set up at random for every trial.  It perceives very little:
# only the closest prey within its neighbourhood, coarsely, plus its own energy level.
# Its *component policies* are tabular Q-learners on these raw observations.  Because of
# the hidden state, different learning runs end in different local optima.
#
# The method, on this task:
#
# 1. run each component policy for a **few trials** and fit one Markov chain over
#    observation symbols per trial (no merging);
# 2. filter on line: the **context set** is the set of models of the running component
#    that can still explain every observation since it was started;
# 3. learn, by SMDP Q-learning, **which component to run** given the observation and
#    the context set (the paper's "observations + context information"), choosing
#    again whenever the context set changes.
#
# **The paper's claim.**  In the static world the composite policy M2 scores about
# **15 % above** the best component (0.93 against 0.81); in the dynamic world M4 scores
# about **23 % above** the best component (0.70 against 0.57); both with a smaller
# variance than the components.  (Some of the paper's digits are damaged; these are the
# corrected figures of the project's specification.)
#
# This notebook builds every piece by hand — the world (§1), the component policies
# (§2), the model bank (§3), the filter and the context graph (§4), one composite
# policy (§5) — and then runs the whole reproduction with `reproduce_foraging` (§6).
# Everything runs at a **small scale** so that the notebook finishes in about a minute
# (once numba's compiled kernels are cached; a first run on a new machine adds about two
# minutes of compilation): fewer training episodes, learning trials and test trials than the defaults.  The
# numbers the cells print are what this run measured at that scale.  They are never
# typed into the text, and the text makes no claim about which policy wins: where a
# comparison is made, a cell computes it from the printed numbers.  The world and every
# choice behind it are documented in `docs/foraging.md`.
#
# Every random draw uses an explicit seed.

# %%
import functools
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

import ctxfilter
from ctxfilter import ContextFilter, ContextGraph, explained_fraction, filter_batch, fit_bank, sample_behavior
from ctxfilter.envs import ForagingEnv
from ctxfilter.envs.foraging import (ACTIONS, HOP, STATUS, STRIKE, TURN_LEFT, decode_observation, encode_observation,
                                     episode_seeds, record_trial, rollout_greedy, rollout_table, save_trial_png)
from ctxfilter.experiments import summarize
from ctxfilter.experiments.foraging import reproduce_foraging, table, write_foraging_figures
from ctxfilter.plotting import plot_beliefs
from ctxfilter.rl import OptionsWrapper, QLearning, apply_schedule, run_options
from ctxfilter.rl.foraging import foraging_component_policies

np.set_printoptions(precision=3, suppress=True)
print("ctxfilter", ctxfilter.__version__)
FIGURES = Path(tempfile.mkdtemp(prefix="ctxfilter-foraging-"))   # PNG files written below

# %% [markdown]
# ## 1. The foraging world
#
# `ForagingEnv` is a `gymnasium.Env`.  The pond is a torus of side 20 hops; in the
# **static** world it holds 6 stationary prey.  The frog has 5 actions (turn left, turn
# right, hop, strike, rest), each with an energy cost; a meal gives energy back.  A trial
# ends when the pond is cleared, when the frog starves, or after 300 steps.  The reward
# of a step is the value eaten divided by the value of all prey at the start, so the
# return of a trial is its **performance index** in $[0, 1]$.
#
# The observation is one integer out of 36:
#
# $$ \text{obs} = \text{dist} + 3\,\text{zone} + 6\,\text{second} + 12\,\text{energy} \;(+\,36\,\text{type in the dynamic world}) $$
#
# with `dist` the closest prey's distance level (near / mid / far), `zone` its angular
# zone (centre / off-centre — the frog cannot tell left from right), `second` whether a
# second prey is in range, and `energy` the frog's own energy level (low / mid / high).
# There is no symbol for *no prey in range*: it reads as *far, off-centre, no second
# prey* — the frog cannot tell an empty neighbourhood from a distant prey at its side.

# %%
DIST, ZONE, ENERGY = ("near", "mid", "far"), ("centre", "off-centre"), ("low", "mid", "high")


def describe(obs: int) -> str:
    p = decode_observation(obs)
    second = "a second prey in range" if p.second else "no second prey"
    return f"closest prey {DIST[p.dist]}, {ZONE[p.zone]}; {second}; energy {ENERGY[p.energy]}"


env = ForagingEnv("static", render_mode="rgb_array")
print(repr(env), "| actions:", env.action_space, ACTIONS)
for obs in (0, 4, 9, 13, 17, 35):
    print(f"obs {obs:2d} = {decode_observation(obs)}  ->  {describe(obs)}")
empty = encode_observation(dist=2, zone=1, second=0, energy=1)
print(f"an empty neighbourhood at mid energy reads as obs {empty}: {describe(empty)}")

# %% [markdown]
# A rendered frame (`render_mode="rgb_array"`): the pale-blue pond; the frog's
# neighbourhood shaded by distance level, with the centre sector lighter; prey as discs
# coloured by type; the frog as a green disc with a line along its heading; and the
# energy bar along the top.  On the right, the **dynamic** world: 2 beetles (crawl,
# freeze when the frog is close), 2 flies (erratic, may dodge a strike) and 2 crickets
# (flee a hopping frog), of values 1, 2 and 3; the frog also perceives the closest prey's
# type, which gives 108 observations.  The titles print each frame's observation and,
# from the full world state (which the frog never sees), how many prey are really in
# range: with none in range the frog reads *far, off-centre, no second prey*.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 5.6), layout="constrained")
for ax, world, seed in zip(axes, ("static", "dynamic"), (3, 0)):
    e = ForagingEnv(world, render_mode="rgb_array")
    obs, info = e.reset(seed=seed)
    ax.imshow(e.render())
    p = decode_observation(obs)
    st, L = info["state"], e.params.arena
    d = np.abs(st.prey_positions - st.position)
    d = np.minimum(d, L - d)                                  # distances on the torus
    in_range = int(np.sum((np.hypot(d[:, 0], d[:, 1]) <= e.params.perception) & st.prey_alive))
    kind = f", type {e.params.prey[p.prey_type].name}" if world == "dynamic" else ""
    ax.set_title(f"{world} world, reset(seed={seed}): obs {obs} — prey actually in range: {in_range}\n"
                 f"{describe(obs % 36)}{kind}", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])

# %% [markdown]
# **A short trial.**  A hand-written reflex — strike at a near prey in the centre, hop
# towards any other prey in the centre, turn left towards a near or mid prey off-centre,
# hop otherwise (a far prey off-centre and "nothing" look the same) — run step by step.

# %%
def reflex(obs: int) -> int:
    p = decode_observation(obs)
    if p.zone == 0:
        return STRIKE if p.dist == 0 else HOP
    return TURN_LEFT if p.dist < 2 else HOP


obs, info = env.reset(seed=5)
print(f"start: obs {obs:2d} ({describe(obs)})")
for t in range(1, 16):
    a = reflex(obs)
    obs, r, term, trunc, info = env.step(a)
    print(f"t={t:2d} {ACTIONS[a]:<10} -> obs {obs:2d} ({describe(obs)}); reward {r:.3f}, event {info['event']}, "
          f"energy {info['energy']:.3f}")
    if term or trunc:
        break

# %% [markdown]
# The same trial (reset seed 5) to its end, with `record_trial` and `save_trial_png`:
# the frog's path (green; the torus wraps, so the path breaks at the edges), the prey
# (× where one was eaten), the energy over time and a strip of frames.

# %%
states = record_trial("static", reflex, seed=5)
save_trial_png(FIGURES / "reflex_trial.png", "static", states)
display(Image(filename=FIGURES / "reflex_trial.png"))

# %% [markdown]
# ## 2. The component policies
#
# `foraging_component_policies` trains the paper's four components on the raw
# observations: P1 (one-step Q-learning) and P2 (Watkins Q(λ)) in the static world, P3
# and P4 (Q(λ), two runs with different seeds) in the dynamic world, each from its own
# child of one seed.  The step size and the exploration rate decay linearly, so that each
# run settles on one greedy policy.  The default is 50 000 episodes per run; here we use
# far fewer, so these policies need not score like the full-scale ones in
# `docs/foraging.md`.
#
# Each frozen greedy policy is then evaluated without exploration by `rollout_greedy` on
# the **same** test trials (the same reset seeds for every policy), with the reflex as a
# reference, and summarised by `summarize`: the mean, its 95 % confidence interval
# (mean ± 1.96·sd/√n) and the standard deviation.

# %%
N_EPISODES = 5000
comps = foraging_component_policies(seed=0, n_episodes=N_EPISODES, progress=False)
test_seeds = episode_seeds(2024, 500)


def show(name, perf, status=None):
    s = summarize(perf)
    ends = "" if status is None else "  " + ", ".join(f"{np.sum(status == k)} {STATUS[k]}" for k in (1, 2, 3)
                                                       if np.any(status == k))
    print(f"{name:<22} {s['mean']:.3f} [{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]  sd {s['std']:.3f}{ends}")
    return s


component_scores = {}
print(f"{len(test_seeds)} test trials per policy: mean performance [95% CI], sd, trial ends")
for world in ("static", "dynamic"):
    table_ = np.array([reflex(o) for o in range(ForagingEnv(world).observation_space.n)])
    ref = rollout_table(table_, world, seeds=test_seeds)
    show(f"reflex ({world})", ref.performance, ref.status)
    for name, res in comps.items():
        if res.world == world:
            out = rollout_greedy(res.policy, world, seeds=test_seeds)
            component_scores[name] = show(f"{name} ({res.policy.meta['algorithm']}, {world})", out.performance,
                                          out.status)

# %% [markdown]
# The training curves (performance of the training episodes, with exploration, averaged
# over windows of 250 episodes), and how much the runs of one world disagree: the number
# of observations in which their greedy actions differ — different local optima.

# %%
fig, ax = plt.subplots(figsize=(7.5, 3.6), layout="constrained")
W = 250
for name, res in comps.items():
    curve = res.performance[: len(res.performance) // W * W].reshape(-1, W).mean(axis=1)
    ax.plot((np.arange(curve.size) + 0.5) * W, curve, "-o", ms=3, label=f"{name} ({res.world}, "
            f"{res.policy.meta['algorithm']})")
ax.set(xlabel="training episode", ylabel=f"mean performance per {W} episodes",
       title=f"component policies: training curves ({N_EPISODES} episodes, exploration decaying to 0)")
ax.title.set_fontsize(10)
ax.legend(fontsize=8)
for a, b in (("P1", "P2"), ("P3", "P4")):
    n = comps[a].policy.q_table.shape[0]
    diff = int(np.sum(comps[a].policy.action_table(n) != comps[b].policy.action_table(n)))
    print(f"{a} and {b} choose different actions in {diff} of {n} observations")

# %% [markdown]
# ## 3. The model bank
#
# From here on we work in the static world with the controllers P1 (policy id 0) and P2
# (policy id 1).  `sample_behavior` runs each controller from random initial
# configurations — the env factory makes a fresh `ForagingEnv` for every trial, each
# seeded from the root seed — and keeps every run as a `Trial`: the symbol sequence,
# tagged with its controller, and annotated with the performance (for evaluation only).
# Like the paper, we take only **4 trials per controller**.
#
# `fit_bank(merge=False, n_symbols=36)` fits one Markov chain per trial: the maximum
# likelihood transition matrix $P_k[i, j] = n_{ij} / n_i$ of the trial's symbol
# transitions, with the set of symbols visited as its domain.  A transition the trial
# never showed has probability exactly zero, so an observed one rules the model out.

# %%
controllers = [comps["P1"].policy, comps["P2"].policy]
static_env = functools.partial(ForagingEnv, "static")
trials = sample_behavior(static_env, dict(enumerate(controllers)), 4, seed=11, progress=False)
bank = fit_bank(trials, merge=False, n_symbols=36)
print(trials)
print(bank)
print(f"{'model':<6} {'policy':>6} {'steps':>6} {'performance':>12} {'symbols':>8} {'transitions':>12} {'terminal':>9}")
for k, m in enumerate(bank):
    t = trials[bank.sources[k][0]]
    terminal = sorted(s for s in m.domain if m.P[s].sum() == 0)
    print(f"{bank.labels[k]:<6} {m.policy:>6} {len(t) - 1:>6} {t.annotations['performance']:>12.3f} "
          f"{len(m.domain):>8} {int(np.count_nonzero(m.P[sorted(m.domain)])):>12} {str(terminal):>9}")

# %% [markdown]
# The transition matrices of the eight models (36 × 36; white = probability zero).  Each
# model knows only the few symbols and transitions its own trial showed.  The grey lines
# separate the energy levels — symbols 0–11 low, 12–23 mid, 24–35 high; every trial
# starts at mid energy.

# %%
fig, axes = plt.subplots(2, 4, figsize=(12, 6.4), layout="constrained")
for k, (ax, m) in enumerate(zip(axes.ravel(), bank)):
    im = ax.imshow(np.where(m.P > 0, m.P, np.nan), cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
    ax.set_title(f"model {bank.labels[k]} (policy {m.policy}): {len(m.domain)} symbols", fontsize=9)
    ax.set_xticks(range(0, 36, 6))
    ax.set_yticks(range(0, 36, 6))
    ax.tick_params(labelsize=7)
    for edge in (11.5, 23.5):
        ax.axhline(edge, color="0.6", lw=0.6)
        ax.axvline(edge, color="0.6", lw=0.6)
for ax in axes[1]:
    ax.set_xlabel("next symbol", fontsize=8)
for ax in axes[:, 0]:
    ax.set_ylabel("symbol", fontsize=8)
fig.colorbar(im, ax=axes, shrink=0.6, label="transition probability");


# %% [markdown]
# ## 4. Filtering with the bank
#
# New trials of both controllers — 40 each, none of them among the bank's trials —
# filtered with the bank.  The context set starts as the running controller's models
# whose domain holds the first symbol; a model leaves it, for good, at the first symbol
# or transition its own trial never showed.  How much of these held-out trials does a
# bank of 4 trials per controller explain?  A trial is *explained* when its context set
# never empties.

# %%
held = sample_behavior(static_env, dict(enumerate(controllers)), 40, seed=12, progress=False)
cov = explained_fraction(bank, held)
print(f"{cov.n_trials} held-out trials: {cov.trials:.0%} explained to the end, "
      f"{cov.observations:.0%} of their observations explained before the context set emptied")

# %% [markdown]
# One of them in detail: the held-out trial of controller 0 that the bank explains for
# the most steps (a choice, to show the filter at work for a while), filtered with
# `on_empty="keep"`, so that an empty context set stays empty.  The stacked beliefs
# show the Bayesian weights inside the context set; the dashed lines are the changes of
# the set.

# %%
first_empty = {i: int(round(f * len(t))) for i, (t, f) in enumerate(zip(held, cov.per_trial))}
pick = max((i for i, t in enumerate(held) if t.policy == 0), key=lambda i: (first_empty[i], -i))
trial = held[pick]
result = ContextFilter(bank, on_empty="keep").run(trial.observations, policy=0)
print(trial)
for start, stop, ctx in result.segments():
    print(f"  steps {start:3d}..{stop - 1:3d}: {bank.format_set(ctx)}")
t_empty = first_empty[pick]
if t_empty < len(trial):
    before = result.contexts()[t_empty - 1] if t_empty > 0 else set()
    y = int(trial.observations[t_empty])
    why = ("symbol outside their domains" if not any(y in bank[k].domain for k in before) else
           "a transition they never saw")
    print(f"at step {t_empty} symbol {y} ({describe(y)}) ruled out {bank.format_set(before)}: {why}")
plot_beliefs(result, bank);

# %% [markdown]
# The **context graph** of all the held-out trials (filtered at once with
# `filter_batch`, again with `on_empty="keep"`): one node per distinct context set, one
# edge per observed change with its count, attractors (no way out) tinted.  Within one
# run of one controller a context set can only shrink, so the diagram runs downwards.

# %%
results = filter_batch(bank, [t.observations for t in held], [t.policy for t in held], on_empty="keep")
graph = ContextGraph(results, bank)
print(graph)
print(graph.summary())
ends_empty = np.mean([not r.contexts()[-1] for r in results])
for p in graph.policies:
    print(f"policy {p}: attractors {', '.join(graph.label(nd) for nd in graph.attractors(p))}")
print(f"{ends_empty:.0%} of the held-out trials end with every model ruled out")

# %%
graph.plot();

# %% [markdown]
# The composite below uses the default `on_empty="reset"`: when every model is ruled
# out, the filter restarts from the models whose domain holds the current symbol (and
# from `{}` if there is none), so the context keeps changing through the trial.  The
# same held-out trials filtered that way:

# %%
results_reset = filter_batch(bank, [t.observations for t in held], [t.policy for t in held])
n_restarts = np.array([r.restarts.size for r in results_reset])
print(ContextGraph(results_reset, bank))
print(f"restarts per held-out trial: mean {n_restarts.mean():.1f}, max {n_restarts.max()}")

# %% [markdown]
# ## 5. The composite policy
#
# `OptionsWrapper` turns the controllers into the actions of a semi-Markov decision
# problem.  With `choice="context"` one step of the wrapper runs the chosen controller
# until the context set changes (or the trial ends), and returns the reward accumulated
# over those steps, already discounted, $R = \sum_{i<\tau} \gamma^i r_i$, with the
# duration $\tau$ in `info["duration"]`.  Switching controller resets the filter to the
# new controller's models.  With `state="observation+context"` the agent's state is the
# pair (observation, context id): the paper's "observations + context information" — an
# int64 array `[observation, context id]` in a `MultiDiscrete` space (a space RL libraries
# such as Stable-Baselines3 accept), which the tabular learner keys by its tuple.
#
# The learner is SMDP Q-learning over a table that grows as new states appear
# (`QLearning(None, 2)`):
# $\delta = R + \gamma^\tau \max_{a'} Q(s', a') - Q(s, a)$, so every update passes
# `info["duration"]`.  Like the components, its step size (0.1 → 0.01) and exploration
# (0.2 → 0) decay linearly over the learning trials; every 100 learning trials the
# greedy policy (no exploration) is evaluated on 100 separate evaluation trials.
#
# `ctxfilter.rl.run_options` is the loop: it runs episodes of an options env with a
# learner — learning (ε-greedy, an SMDP update after every decision) or evaluating the
# frozen greedy policy — and can record each decision's controller and duration;
# `apply_schedule` sets α and ε for one learning trial.  The reproductions run their
# composites through the same function.

# %%
GAMMA = 0.95
opt_env = OptionsWrapper(ForagingEnv("static"), controllers, bank, choice="context", state="observation+context",
                         gamma=GAMMA)
state, info = opt_env.reset(seed=0)
print("state after reset:", state, "| context set:", bank.format_set(info["context_set"]))
for a in (0, 0, 1):
    state, R, term, trunc, info = opt_env.step(a)
    print(f"run P{a + 1}: {info['duration']} primitive steps, R = {R:.3f}, now state {state}, "
          f"context {bank.format_set(info['context_set'])}")


N_LEARN, EVAL_EVERY = 600, 100
learner = QLearning(None, len(controllers), alpha=0.1, gamma=GAMMA, epsilon=0.2, seed=5)
learn_seeds, eval_seeds = episode_seeds(6, N_LEARN), episode_seeds(7, 100)
curve = []
for i, s in enumerate(learn_seeds):
    if i % EVAL_EVERY == 0:
        curve.append((i, summarize(run_options(opt_env, learner, eval_seeds, learn=False))))
    apply_schedule(learner, (0.1, 0.01), (0.2, 0.0), i, N_LEARN)
    run_options(opt_env, learner, [s], learn=True)
curve.append((N_LEARN, summarize(run_options(opt_env, learner, eval_seeds, learn=False))))
acts, durs = [], []
composite_perf = run_options(opt_env, learner, test_seeds, learn=False, actions=acts, durations=durs)
choices = np.array([(a, d) for ea, ed in zip(acts, durs) for a, d in zip(ea, ed)])
print(f"learned over {N_LEARN} trials: {learner.n_states} states (observation, context) seen, "
      f"{len(opt_env.tracker.registry)} distinct context sets met")
dur = choices[:, 1]
print(f"on the {len(test_seeds)} test trials: {len(choices)} choices, lasting {dur.mean():.1f} primitive steps on "
      f"average (median {np.median(dur):.0f}, max {dur.max()})")
for a in range(len(controllers)):
    print(f"  P{a + 1} chosen {np.mean(choices[:, 0] == a):.0%} of the time, running "
          f"{dur[choices[:, 0] == a].sum() / dur.sum():.0%} of the primitive steps")

# %% [markdown]
# The learning curve against the components (dashed, with their 95 % bands, on the same
# evaluation trials), and then the composite on the same 500 test trials as the
# components in §2.

# %%
fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
for name in ("P1", "P2"):
    s = summarize(rollout_greedy(comps[name].policy, "static", seeds=eval_seeds).performance)
    ax.axhspan(*s["ci95"], color="0.5", alpha=0.15)
    ax.axhline(s["mean"], ls="--", color="0.4", lw=1)
    ax.text(N_LEARN, s["mean"], f" {name}", va="center", fontsize=8)
x = [n for n, _ in curve]
y = np.array([s["mean"] for _, s in curve])
err = np.array([[s["mean"] - s["ci95"][0], s["ci95"][1] - s["mean"]] for _, s in curve]).T
ax.errorbar(x, y, yerr=err, marker="o", ms=4, capsize=3, label="composite (observation + context)")
ax.set(xlabel="learning trials", ylabel=f"mean performance on {len(eval_seeds)} evaluation trials",
       title="composite policy over P1 and P2 (static world): learning curve")
ax.title.set_fontsize(10)
ax.legend(fontsize=8, loc="lower right")

print(f"{len(test_seeds)} test trials: mean performance [95% CI], sd")
for name in ("P1", "P2"):
    s = component_scores[name]
    print(f"{name:<22} {s['mean']:.3f} [{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]  sd {s['std']:.3f}")
m = show("composite", composite_perf)
best = max(("P1", "P2"), key=lambda n: component_scores[n]["mean"])
b = component_scores[best]
where = ("lies above" if m["ci95"][0] > b["ci95"][1] else
         "lies below" if m["ci95"][1] < b["ci95"][0] else "overlaps")
print(f"measured here: composite / {best} - 1 = {100 * (m['mean'] / b['mean'] - 1):+.1f}%; the composite's 95% "
      f"interval {where} that of {best} (the better component); sd {m['std']:.3f} against {b['std']:.3f}")

# %% [markdown]
# ## 6. The reproduction table
#
# `reproduce_foraging(world, ...)` runs all of the above for one world and one seed, by
# the protocol of `docs/foraging_protocol.md`: it trains a population of component runs
# per learner and selects the components on calibration trials, samples 4 (static) or
# 3 (dynamic) trials per controller, fits one dwell-aware Markov model per trial (and a
# first-order one, for the ablation), prints the go / no-go diagnostics, learns the
# composite (M2 / M4) with choice points at context changes, and — with the same learner
# — the variants: the first-order bank, choice at every tick, choice once per trial
# ("termination": a component never terminates by itself), and the ablation on the
# observation alone, without any context.  Every policy and the two full-state oracles
# are tested on the same test trials without exploration; the 95 % intervals are
# Student-t, and the paired difference is composite − best component trial by trial.
#
# Here it runs at a small scale — populations of 3 runs of 10 000 training episodes,
# 500 learning trials per composite, 200 test trials, and without the three selectors
# (`diagnose=False`; §7 runs them by hand) — so the policies are not fully trained and
# the intervals are wide: the table is what this run measured, not a full-scale result
# (the defaults are 24 runs of 50 000 episodes, 3000 learning trials and 1000 test
# trials).

# %%
SCALE = dict(n_test=200, n_learning=500, eval_every=250, n_eval=100, component_episodes=10000, n_component_runs=3,
             n_calibration=100, diagnose=False, progress=False)
repro = {"static": reproduce_foraging("static", seed=0, **SCALE)}
print(table(repro["static"]))

# %%
repro["dynamic"] = reproduce_foraging("dynamic", seed=0, **SCALE)
print(table(repro["dynamic"]))

# %% [markdown]
# The paper's claim against this run.  The sentences below are computed from the
# numbers in the tables above.

# %%
PAPER = {"static": "+15%", "dynamic": "+23%"}
for world, r in repro.items():
    pol, comp, best = r["policies"], r["composite"], r["best_component"]
    m, b = pol[comp], pol[best]
    where = ("lies above" if m["ci95"][0] > b["ci95"][1] else
             "lies below" if m["ci95"][1] < b["ci95"][0] else "overlaps")
    gain = "n/a" if r["gain"] is None else f"{100 * r['gain']:+.1f}%"
    sd = "smaller" if m["std"] < b["std"] else "not smaller"
    print(f"{world} world — paper: {comp} ≈ {PAPER[world]} over the best component, with a smaller variance.\n"
          f"  measured here: {comp} {m['mean']:.3f} against {best} {b['mean']:.3f} (the better component), "
          f"{comp} / {best} - 1 = {gain}; {comp}'s 95% interval {where} that of {best}; "
          f"its sd {m['std']:.3f} is {sd} than {best}'s {b['std']:.3f}.")

# %% [markdown]
# The figures of the reproduction (`write_foraging_figures`): the learning curves (the
# paper's Figures 4 and 6; the components as dashed lines with their 95 % bands) and the
# histograms of the test performance of every policy (the paper's Figures 3 and 5).

# %%
for r in repro.values():
    for path in write_foraging_figures(r, FIGURES):
        display(Image(filename=path))

# %% [markdown]
# ## 7. Where could a composite gain?  Diagnostics
#
# `ctxfilter.experiments.diagnostics` asks two questions of the components and the bank of §3.
#
# * **What would a selector of these two components reach if it could see the hidden
#   state?**  `selector_ceiling` trains the same SMDP Q-learner as §5, choosing every
#   tick, on the observation plus `hidden_feature` — is a prey in range, and is the
#   closest one ahead, to the left or to the right (what the observation aliases).  This
#   is an upper reference, not a policy the frog could run.  With `extra="previous"` the
#   learner sees the previous observation instead: one step of memory, no filter.
# * **How much does the context tell about that hidden state?**  `context_information`
#   follows one component with its filter and measures, on held-out trials, the
#   cross-entropy of the hidden feature given the observation and given the observation
#   and the context (in bits per step; the difference is the information the context
#   adds), with one and two remembered observations for comparison.

# %%
from ctxfilter.experiments.diagnostics import HIDDEN_NAMES, context_information, selector_ceiling

ceilings = {extra: selector_ceiling("static", controllers, bank, n_learning=N_LEARN, test_seeds=test_seeds, seed=5,
                                    extra=extra) for extra in ("previous", "hidden")}
show("selector, obs + previous obs", ceilings["previous"])
show("selector, obs + hidden state", ceilings["hidden"])
info = context_information("static", controllers[0], bank, 0, episode_seeds(30, 200))
print(f"hidden feature: {', '.join(f'{i} = {n}' for i, n in enumerate(HIDDEN_NAMES))}")
print(f"following P1, bits per step on held-out trials: H(h) {info['H_h']:.3f}, H(h | obs) {info['H_h_given_obs']:.3f}, "
      f"H(h | obs, context) {info['H_h_given_obs_context']:.3f} ({info['contexts']} contexts)")
print(f"information added about h — by the context: {info['info_bits']:+.3f}, by the previous observation: "
      f"{info['info_bits_previous_obs']:+.3f}, by the last three observations: {info['info_bits_last_three_obs']:+.3f}")

# %% [markdown]
# The comparison, computed from the numbers above: how much of the room that the hidden
# state would open does the composite of §5 take?  At this notebook's scale (600
# learning trials) the selectors are far from converged — the "room" can even come out
# negative; `python -m ctxfilter reproduce foraging --world static --diagnose` runs the
# same diagnostics at the default scale, and the README reports them over 5 seeds.

# %%
best_mean = max(component_scores[n]["mean"] for n in ("P1", "P2"))
room = ceilings["hidden"].mean() - best_mean
taken = composite_perf.mean() - best_mean
print(f"best component {best_mean:.3f}; hidden-state selector {ceilings['hidden'].mean():.3f} "
      f"(room {room:+.3f}); composite {composite_perf.mean():.3f} (taken {taken:+.3f}); "
      f"the context removes {100 * info['info_bits'] / info['H_h_given_obs']:.0f} % of the uncertainty about h "
      f"that the observation leaves.")
