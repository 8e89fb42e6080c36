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
# # The grasp world: tactile probing, context sets and object identity
#
# The third experiment of Coelho & Grupen (1998, §4.3): a *grasp controller* moves two or
# three fingers over an object's surface, one **probe** per step, down the gradient of the
# grasp error `ε` — the residual wrench of unit normal contact forces.  Successive probes
# converge to a locally optimal grasp.  The controllers' phase space is `(ε, ε̇)`, and the
# models the method fits there should tell the objects apart: the paper reports "a few
# dozen models" giving "tens of context sets per controller", and expected object identity
# to correlate with the context.
#
# This notebook builds the pieces by hand — the world (§1), trials and the model bank
# (§2), the filter on one trial (§3) — then runs the reproduction (§4) at a small scale,
# so that it finishes in well under a minute.  The numbers the cells print are what this
# run measured; the text makes no claim about them.  Every choice behind the world is in
# `docs/grasp.md`.  Every random draw uses an explicit seed.

# %%
import matplotlib.pyplot as plt
import numpy as np

from ctxfilter import ContextFilter, ContextGraph, filter_batch, fit_bank, sample_behavior
from ctxfilter.envs import GraspEnv
from ctxfilter.envs.grasp import OBJECTS, grasp_controllers, phase_of
from ctxfilter.envs.grasp import plot_grasp
from ctxfilter.plotting import plot_phase_portraits

# %% [markdown]
# ## 1. The world
#
# Three objects of equal perimeter — a square, a disc and a triangle — are drawn at random
# per trial, with a random orientation and three fingers placed at random on the surface.
# The observation is `(ε₂, ε̇₂, ε₃, ε̇₃)`: the errors of the 2-finger set {0, 1} and of all
# three fingers, and their change over the last probe.  The action chooses which
# controller makes the next probe: 0 moves fingers {0, 1}, 1 moves all three.

# %%
env = GraspEnv()
print(env.observation_space, env.action_space)

fig, axes = plt.subplots(2, 3, figsize=(9, 6), layout="constrained")
for col, obj in enumerate(OBJECTS):
    obs, info = env.reset(seed=10 + col, options={"object": obj})
    plot_grasp(env, axes[0, col])
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(1)
        done = terminated or truncated
    plot_grasp(env, axes[1, col])
    axes[1, col].set_xlabel(f"after {info['probes']} probes: mu_min {info['mu_min']:.3f}, "
                            f"performance {info['performance']:.2f}", fontsize=8)
fig.suptitle("3-contact controller: initial (top) and final (bottom) grasps; arrows are the unit pushes")
plt.show()

# %% [markdown]
# One trial of each controller on the same start: the error of the probing finger set
# never increases (a probe that would make it worse is retracted and the controller
# probes half as far next time).

# %%
fig, ax = plt.subplots(figsize=(6, 3.2), layout="constrained")
for ctrl in (0, 1):
    obs, info = env.reset(seed=4, options={"object": "square"})
    eps = [obs[2 * ctrl]]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(ctrl)
        eps.append(obs[2 * ctrl])
        done = terminated or truncated
    ax.plot(eps, marker="o", ms=3, label=f"controller {ctrl} ({2 + ctrl} contacts): {info['probes']} probes")
ax.set_xlabel("probe")
ax.set_ylabel("error of the probing set")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## 2. Trials and the model bank
#
# `sample_behavior` runs each controller from random starts and records the trial in that
# controller's own phase space (`phase_of(k)`); the annotation keeps the object, which the
# method never sees.  `fit_bank` fits one locally linear model per trial (least squares,
# hull domain, truncated Gaussian noise) and merges equivalent ones.  Because `ε̇` is a
# difference of errors, one-step residuals span one direction only, so the fit needs a
# small noise floor (`min_std`).

# %%
controllers = grasp_controllers()


def annotate(info):
    return {"object": info["object"]}


def trials(n, first):
    parts = [sample_behavior(GraspEnv, {k: controllers[k]}, n, seed=0, phase=phase_of(k), annotate=annotate,
                             progress=False, first_trial=first) for k in (0, 1)]
    return parts[0] + parts[1]


model_trials = trials(12, first=0)
bank = fit_bank(model_trials, on_degenerate="skip", min_std=1e-3)
print(bank)
for p in bank.policies:
    print(f"controller {p}: {len(bank.indices(p))} models from "
          f"{sum(t.policy == p for t in model_trials)} trials")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), layout="constrained")
plot_phase_portraits(bank, model_trials, [0, 1], axes=list(axes), max_trials=12)
for ax, p in zip(axes, (0, 1)):
    ax.set_title(f"controller {p}: domains of its models and its trials", fontsize=10)
plt.show()

# %% [markdown]
# ## 3. The context set along one trial
#
# A new trial of the 3-contact controller, filtered with the bank: the context set is the
# set of the controller's models that still explain every observation.

# %%
held = trials(30, first=100)
trial = next(t for t in held if t.policy == 1)
result = ContextFilter(bank).run(trial.observations, trial.policy)
sizes = [len(s) for s in result.contexts()]
print(f"object {trial.annotations['object']}, {len(trial)} observations; context-set sizes: {sizes}")
print("final context set:", bank.format_set(result.contexts()[-1]))

# %%
results = filter_batch(bank, [t.observations for t in held], [t.policy for t in held])
graph = ContextGraph.from_results(results, bank)
print(graph.summary())
final = {}
for t, r in zip(held, results):
    final.setdefault((t.policy, r.contexts()[-1]), []).append(t.annotations["object"])
print("final context sets met by more than one held-out trial, with their objects:")
for (p, ctx), objs in sorted(final.items(), key=lambda kv: -len(kv[1])):
    if len(objs) > 1:
        print(f"  controller {p}, {bank.format_set(ctx)}: " + ", ".join(f"{o} {objs.count(o)}" for o in OBJECTS))

# %% [markdown]
# ## 4. The reproduction
#
# `reproduce_grasp` does all of the above with disjoint model, calibration and test
# trials, and measures how well the final context names the object (the majority object
# of that context among the calibration trials) against chance, against the final phase
# point `(ε, ε̇)` alone (5 nearest calibration trials), and against both together.
# It first chooses, on the calibration trials only, how the bank is fitted (one model
# per trial, or per segment of a trial cut where its noise scale changes —
# `fit_bank(max_segments=...)` — with or without the fixed-point merge rule) and
# whether the context is read since the reset or over a recent window
# (`filter_batch(..., window=W)`).
# Here at a small scale; `python -m ctxfilter reproduce grasp --full` runs five seeds at
# the default scale (the README reports those numbers).

# %%
from ctxfilter.experiments.grasp import grasp_table, reproduce_grasp

res = reproduce_grasp(seed=0, n_model_trials=12, n_calibration=60, n_test=60, progress=False)
print(grasp_table(res))

# %%
for name, c in res["controllers"].items():
    oi = c["object_identity"]
    ctx, chance, point = (oi[k]["accuracy"] for k in ("context", "majority", "final_point_knn"))
    print(f"{name}: the final context names the object in {ctx:.0%} of the test trials "
          f"({'above' if oi['context']['ci95'][0] > oi['majority']['ci95'][1] else 'not clearly above'} "
          f"chance, {chance:.0%}); the final phase point alone in {point:.0%}")

# %% [markdown]
# ## 5. A segmented bank and the windowed context
#
# The probes' noise is multiplicative: the first steps are large, the last ones tiny.
# One bound per trial is set by its largest (early) step; with `max_segments=2` each
# trial is cut where the noise scale changes and each part gets a model, a bound and a
# domain of its own.  The windowed context keeps the models consistent with the last `W`
# transitions only.

# %%
seg = fit_bank(model_trials, on_degenerate="skip", min_std=1e-3, max_segments=2, fixed_point_tol=0.05)
print(f"one model per trial: {len(bank)} models; per segment, fixed points respected: {len(seg)} models")
for name, b in (("per trial", bank), ("per segment", seg)):
    ext = [m.noise.radius * np.sqrt(np.linalg.eigvalsh(m.noise.cov_matrix).max()) for m in b.models]
    print(f"  {name}: noise bound median {np.median(ext):.4f}, largest {max(ext):.3f}")
since = filter_batch(seg, [t.observations for t in held], [t.policy for t in held])
recent = filter_batch(seg, [t.observations for t in held], [t.policy for t in held], window=3)
print("final set sizes, since the reset:", [len(r.contexts()[-1]) for r in since][:12])
print("final set sizes, last 3 transitions:", [len(r.contexts()[-1]) for r in recent][:12])

# %%
for name, c in res["controllers"].items():
    print(name, "; ".join(f"{r} {v['accuracy']:.0%}" for r, v in c["object_naming"].items()))
