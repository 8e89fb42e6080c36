"""Reproduction of the paper's foraging experiments (Coelho & Grupen 1998, §4.1–4.2).

:func:`reproduce_foraging` runs the whole method on the foraging world:

1. **Component policies** — P1 (Q-learning) and P2 (Q(λ)) in the static world, P3 and
   P4 (Q(λ), other seeds) in the dynamic world, learned on raw observations and frozen
   (:func:`ctxfilter.rl.foraging.foraging_component_policies`).
2. **Behavior sampling and models** — a few trials of each component (4 per controller
   in the static world, 3 in the dynamic one: the paper's "data of only 4 (3) trials";
   we read the numbers per controller), one Markov model per trial (no merging), the
   symbol case of the core library.
3. **Composite policy** — SMDP Q-learning whose actions are the components, run through
   :class:`~ctxfilter.rl.OptionsWrapper` with state = observation + context (the
   paper's "observations + context information") and choice points at context changes
   (the paper's proposal): M2 (static) / M4 (dynamic).  The same learner is also run
   with choice points at every tick and at controller termination (a component
   policy never terminates by itself, so "termination" means: choose once per trial),
   and, as the ablation, on the observation alone without any context (choice every
   tick) — so the table shows whether the context, not only the composition, helps.
4. **Evaluation** — every policy on the same ``n_test`` test trials (same reset seeds)
   without exploration (composites: the frozen greedy policy; a state never met while
   learning runs controller 0); every composite variant learns on the same learning
   trials with the same learner seed: mean performance, its 95% confidence interval (Student t,
   ``mean ± t s/√n``), the standard deviation, and the composite's
   gain over the best component; the learning curve (test performance vs learning
   trials, with 95% intervals, on a separate set of evaluation trials) and the
   performance histograms.

Whatever comes out is reported as measured.
"""

from __future__ import annotations

import functools
import os
import time

import numpy as np

from .. import _validate as V
from .._optional import require
from .._progress import progress_bar
from ..envs import ForagingEnv
from ..envs.foraging import episode_seeds, rollout_greedy
from ..errors import ValidationError
from ..fitting import fit_bank
from ..rl.adapters import OptionsWrapper
from ..rl.foraging import foraging_component_policies
from ..rl.learners import QLearning
from ..rl.options import apply_schedule, run_options
from ..sampling import sample_behavior
from ._stats import summarize
from .diagnostics import context_information, selector_ceiling

__all__ = ["reproduce_foraging", "table", "spread", "write_foraging_figures"]

COMPONENTS = {"static": ("P1", "P2"), "dynamic": ("P3", "P4")}
COMPOSITE = {"static": "M2", "dynamic": "M4"}
MODEL_TRIALS = {"static": 4, "dynamic": 3}


def _composite(world, controllers, bank, *, choice, state, seed, n_learning, eval_every, eval_seeds, gamma,
               alpha, epsilon, progress, label, log=None):
    """Learn one composite; returns (learner, learning curve rows)."""
    env = OptionsWrapper(ForagingEnv(world), controllers, bank, choice=choice, state=state, gamma=gamma,
                         max_contexts=1 << 20, max_option_steps=None)
    learner = QLearning(None, len(controllers), alpha=alpha[0], gamma=gamma, epsilon=epsilon[0],
                        seed=seed)
    train_seeds = episode_seeds(seed, n_learning)
    curve = []
    bar = progress_bar(n_learning, progress, f"learning {label}", unit="trials", log=log)
    done = 0
    try:
        while True:
            perf = run_options(env, learner, eval_seeds, learn=False)
            curve.append({"learning_trials": done, **summarize(perf)})
            if done >= n_learning:
                break
            batch = min(eval_every, n_learning - done)
            for j in range(batch):
                apply_schedule(learner, alpha, epsilon, done + j, n_learning)
                run_options(env, learner, train_seeds[done + j:done + j + 1], learn=True)
            done += batch
            bar.update(batch)
    finally:
        bar.close()
    return learner, env, curve


def reproduce_foraging(world: str = "static", *, seed: int = 0, n_test: int = 1000, n_learning: int = 3000,
                       eval_every: int = 500, n_eval: int = 200, n_model_trials: int | None = None,
                       component_episodes: int = 50000, gamma: float = 0.95, alpha=(0.1, 0.01),
                       epsilon=(0.2, 0.0), diagnose: bool = False, progress: bool = True, log=None) -> dict:
    """Run the foraging reproduction for one world and seed; returns the results (JSON-ready).

    The result holds ``world``, ``seed``, ``policies`` (name -> ``mean``, ``ci95``,
    ``std``, ``n_trials``, and ``performance`` — the per-test-trial values), ``components``,
    ``composite``, ``gain`` (composite mean / best component mean − 1), ``variants``
    (policy name -> how it was built), ``learning_curves`` (name -> rows), ``bank``
    (models and distinct context sets) and ``settings``.

    ``diagnose=True`` adds the diagnostics of :mod:`ctxfilter.experiments.diagnostics`: policy entries
    ``"<composite>-hidden-state"`` — the same learner choosing between the components
    every tick from the observation *and the hidden state* (an upper reference for any
    context-based selector of these components, not a policy the frog could run) — and
    ``"<composite>-previous-observation"`` (observation + previous observation), and
    ``"context_information"``: per component, the bits per step the context adds about
    the hidden state beyond the observation, on the test trials.
    """
    owner = "reproduce_foraging"
    if world not in COMPONENTS:
        raise ValidationError(f"The 'world' parameter of {owner} must be 'static' or 'dynamic'; got {world!r}.")
    seed = V.integer(seed, "seed", owner, minimum=0)
    n_test = V.integer(n_test, "n_test", owner, minimum=2)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=0)
    eval_every = V.integer(eval_every, "eval_every", owner, minimum=1)
    n_eval = V.integer(n_eval, "n_eval", owner, minimum=2)
    n_model_trials = MODEL_TRIALS[world] if n_model_trials is None else V.integer(
        n_model_trials, "n_model_trials", owner, minimum=1)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    say = log or (lambda text: None)
    t0 = time.perf_counter()
    ss = np.random.SeedSequence(seed)
    s_comp, s_model, s_learn, s_eval, s_test = (int(c.generate_state(1)[0] % (2 ** 31)) for c in ss.spawn(5))

    # 1. component policies (the two of this world, as the full set of four would train them)
    names = COMPONENTS[world]
    comps = foraging_component_policies(seed=s_comp, n_episodes=component_episodes, progress=progress, names=names)
    controllers = [comps[n].policy for n in names]
    say(f"[{time.perf_counter() - t0:6.1f} s] component policies {', '.join(names)} trained")

    # 2. behavior sampling and per-trial Markov models
    n_obs = ForagingEnv(world).observation_space.n
    trials = sample_behavior(functools.partial(ForagingEnv, world), dict(enumerate(controllers)), n_model_trials,
                             seed=s_model, progress=False)
    bank = fit_bank(trials, merge=False, n_symbols=n_obs)

    # 3. evaluation seeds shared by every policy
    test_seeds = episode_seeds(s_test, n_test)
    eval_seeds = episode_seeds(s_eval, n_eval)
    policies, curves, variants = {}, {}, {}
    for name, ctrl in zip(names, controllers):
        perf = rollout_greedy(ctrl.q_table, world, seeds=test_seeds).performance
        policies[name] = {**summarize(perf), "performance": perf.tolist()}
        variants[name] = f"component: {comps[name].policy.meta.get('algorithm', 'tabular Q')} on raw observations"
        curves[name] = [{"learning_trials": 0, **summarize(rollout_greedy(ctrl.q_table, world, seeds=eval_seeds)
                                                            .performance)}]
    say(f"[{time.perf_counter() - t0:6.1f} s] components evaluated on {n_test} test trials")

    comp_name = COMPOSITE[world]
    runs = [
        (comp_name, "context", "observation+context", "composite: SMDP Q-learning over observation + context, "
                                                       "choice at context changes"),
        (f"{comp_name}-tick", "tick", "observation+context", "same learner, choice at every tick"),
        (f"{comp_name}-termination", "termination", "observation+context",
         "same learner, choice at controller termination (once per trial)"),
        (f"{comp_name}-no-context", "tick", "observation", "ablation: same learner on the observation alone, "
                                                          "choice at every tick"),
    ]
    contexts_seen = {}
    for name, choice, state, what in runs:
        learner, env, curve = _composite(world, controllers, bank, choice=choice, state=state,
                                         seed=s_learn, n_learning=n_learning, eval_every=eval_every,
                                         eval_seeds=eval_seeds, gamma=gamma, alpha=alpha, epsilon=epsilon,
                                         progress=progress, label=name, log=log)
        contexts_seen[name] = len(env.tracker.registry)     # learning (and learning-curve) trials only
        perf = run_options(env, learner, test_seeds, learn=False)
        policies[name] = {**summarize(perf), "performance": perf.tolist()}
        curves[name] = curve
        variants[name] = what
        say(f"[{time.perf_counter() - t0:6.1f} s] {name}: mean {policies[name]['mean']:.3f}")

    diagnostics = None
    if diagnose:
        for extra, name, what in (
                ("hidden", f"{comp_name}-hidden-state", "diagnostic, not a policy the frog can run: same learner, "
                 "choice every tick, state = observation + hidden state (prey in range? ahead / left / right)"),
                ("previous", f"{comp_name}-previous-observation", "diagnostic: same learner, choice every tick, "
                 "state = observation + previous observation (one step of memory, no filter)")):
            perf = selector_ceiling(world, controllers, bank, n_learning=n_learning, test_seeds=test_seeds,
                                    seed=s_learn, gamma=gamma, alpha=alpha, epsilon=epsilon, extra=extra,
                                    progress=progress)
            policies[name] = {**summarize(perf), "performance": perf.tolist()}
            variants[name] = what
            say(f"[{time.perf_counter() - t0:6.1f} s] {name}: mean {policies[name]['mean']:.3f}")
        diagnostics = {}
        for i, cname in enumerate(names):
            diagnostics[cname] = context_information(world, controllers[i], bank, i, test_seeds)
            say(f"[{time.perf_counter() - t0:6.1f} s] context information following {cname}: "
                f"{diagnostics[cname]['info_bits']:+.3f} bits/step")

    best = max(names, key=lambda n: policies[n]["mean"])
    gain = policies[comp_name]["mean"] / policies[best]["mean"] - 1.0 if policies[best]["mean"] > 0 else None
    return {
        "world": world, "seed": seed,
        "policies": policies, "components": list(names), "composite": comp_name, "best_component": best,
        "gain": gain,
        "gain_ci_above": bool(policies[comp_name]["ci95"][0] > policies[best]["ci95"][1]),
        "variants": variants, "learning_curves": curves, "context_information": diagnostics,
        "bank": {"n_models": len(bank), "models_per_controller": {str(p): int(len(bank.indices(p)))
                                                                  for p in bank.policies},
                 "trials_per_controller": n_model_trials, "contexts_seen_while_learning": contexts_seen},
        "settings": {"n_test": n_test, "n_learning": n_learning, "eval_every": eval_every, "n_eval": n_eval,
                     "component_episodes": component_episodes, "gamma": gamma, "alpha": list(alpha),
                     "epsilon": list(epsilon)},
        "seconds": time.perf_counter() - t0,
    }


def table(result: dict) -> str:
    """The paper-style table of one result."""
    rows = [f"foraging, {result['world']} world (seed {result['seed']}): mean performance over "
            f"{result['settings']['n_test']} test trials without exploration",
            f"{'policy':<22} {'mean':>6} {'95% CI':>17} {'std':>6}  built as"]
    for name, p in result["policies"].items():
        rows.append(f"{name:<22} {p['mean']:6.3f} [{p['ci95'][0]:6.3f}, {p['ci95'][1]:6.3f}] {p['std']:6.3f}  "
                    f"{result['variants'][name]}")
    g = result["gain"]
    rows.append(f"gain of {result['composite']} over the best component ({result['best_component']}): "
                + ("n/a" if g is None else f"{100 * g:+.1f}%")
                + ("; its 95% interval lies above the best component's" if result["gain_ci_above"] else
                   "; its 95% interval does NOT lie above the best component's"))
    b = result["bank"]
    rows.append(f"bank: {b['n_models']} per-trial Markov models ({b['trials_per_controller']} trials per "
                f"controller); distinct context sets met while learning: "
                + ", ".join(f"{k} {v}" for k, v in b["contexts_seen_while_learning"].items()))
    ci = result.get("context_information")
    if ci:
        rows.append("context information about the hidden state (held-out trials, bits per step): " + "; ".join(
            f"following {k}: H(h|obs) {v['H_h_given_obs']:.3f} -> H(h|obs,context) {v['H_h_given_obs_context']:.3f} "
            f"({v['info_bits']:+.3f}, {v['contexts']} contexts; the previous observation alone: "
            f"{v['info_bits_previous_obs']:+.3f}, the last three: {v['info_bits_last_three_obs']:+.3f})"
            for k, v in ci.items()))
    return "\n".join(rows)


def write_foraging_figures(result: dict, folder) -> list:
    """Learning curves (Figures 4/6) and performance histograms (Figures 3/5) as PNG."""
    Figure = require("matplotlib.figure", "write_foraging_figures").Figure

    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    w = result["world"]
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    curves = result["learning_curves"]
    for name in result["components"]:
        m = curves[name][0]
        ax.axhspan(m["ci95"][0], m["ci95"][1], alpha=0.15, color="0.5")
        ax.axhline(m["mean"], ls="--", color="0.4", lw=1)
        ax.text(0, m["mean"], f" {name}", va="bottom", fontsize=8, color="0.3")
    for name, rows in curves.items():
        if name in result["components"]:
            continue
        x = [r["learning_trials"] for r in rows]
        y = [r["mean"] for r in rows]
        err = [[r["mean"] - r["ci95"][0] for r in rows], [r["ci95"][1] - r["mean"] for r in rows]]
        ax.errorbar(x, y, yerr=err, marker="o", ms=3, capsize=2, lw=1.2 if name == result["composite"] else 0.8,
                    label=name)
    ax.set_xlabel("learning trials")
    ax.set_ylabel("mean performance (95% CI)")
    ax.set_title(f"foraging, {w} world: learning curves (components dashed)")
    ax.legend(fontsize=8)
    p1 = os.path.join(folder, f"foraging_{w}_learning_curve.png")
    fig.savefig(p1, dpi=120)

    names = list(result["policies"])
    fig = Figure(figsize=(3.0 * len(names), 3.0), layout="constrained")
    axes = fig.subplots(1, len(names), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), names):
        p = result["policies"][name]
        ax.hist(p["performance"], bins=np.linspace(0, 1, 21), color="#4c72b0")
        ax.set_title(f"{name}\nmean {p['mean']:.2f}, std {p['std']:.2f}", fontsize=9)
        ax.set_xlabel("performance")
    np.atleast_1d(axes)[0].set_ylabel("test trials")
    p2 = os.path.join(folder, f"foraging_{w}_histograms.png")
    fig.savefig(p2, dpi=120)
    return [p1, p2]


def spread(results: list[dict]) -> dict:
    """Across seeds: mean and standard deviation of each policy's mean, and of the gain."""
    out = {}
    for name in results[0]["policies"]:
        means = np.array([r["policies"][name]["mean"] for r in results])
        out[name] = {"mean_of_means": float(means.mean()), "std_of_means": float(means.std(ddof=1))
                     if len(means) > 1 else 0.0, "means": means.tolist()}
    gains = np.array([r["gain"] for r in results if r["gain"] is not None])
    out["gain"] = {"mean": float(gains.mean()), "std": float(gains.std(ddof=1)) if len(gains) > 1 else 0.0,
                   "values": gains.tolist()}
    return out
