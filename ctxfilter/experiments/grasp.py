"""Reproduction of the paper's grasp experiment (Coelho & Grupen 1998, §4.3), in the plane.

:func:`reproduce_grasp` runs the method on :class:`~ctxfilter.envs.GraspEnv`:

1. **Behavior sampling** — ``n_model_trials`` trials of each grasp controller (2 and 3
   contacts) on objects drawn at random (square, disc, triangle; random orientation and
   finger placement), recorded in each controller's phase space ``(eps, d eps)``.
2. **Models** — one locally linear model per trial (:func:`~ctxfilter.fit_bank`:
   least squares, hull domain, truncated-Gaussian noise), equivalent models merged; the
   paper reports "a few dozen models" giving "tens of context sets per controller".
3. **Context sets** — every trial of two further, disjoint sets (*calibration* and
   *test*) is filtered with the bank (:func:`~ctxfilter.filter_batch`); the table counts
   the distinct context sets per controller, the attractors of the context graph, and
   the share of trials the bank explains (the set never empties).
4. **Object identity** — the paper expected the object to correlate with the context.
   Measured on the test trials: the accuracy of naming the object from the *final*
   context set (the majority object of that set among the calibration trials), with a
   95% Wilson interval, next to two references under the same protocol — the majority
   object (chance) and the 5 nearest calibration trials in the final phase point
   ``(eps, d eps)`` (what the error alone tells) — and the 5 nearest in the final
   point among the calibration trials that ended in the *same* context: whether the
   context adds anything to the final error.

The paper leaves learning which controller to use per context for future work.  As an
extension, ``composite=True`` learns it: SMDP Q-learning
(:class:`~ctxfilter.rl.QLearning`) through
:class:`~ctxfilter.rl.OptionsWrapper` chooses the controller that makes the next
probes from the context alone (``state="context"``), again at every context change
(``choice="context"``); switching controllers resets the filter to the new controller's
models.  It is compared, on the same evaluation trials (same objects, poses and finger
placements), with each controller alone and with a reference that *knows the object*
and runs the controller that does best on it (chosen on trials of its own).  The gain's
interval is that of the paired per-trial difference.  Whatever comes out is reported as measured.
"""

from __future__ import annotations

import functools
import os
import time
from collections import Counter

import numpy as np

from .. import _validate as V
from .._optional import require
from .._progress import progress_bar
from ..bank import ModelBank
from ..envs.grasp import GraspEnv, GraspParams, grasp_controllers, phase_of
from ..errors import ValidationError
from ..filter import ContextRegistry, filter_batch
from ..fitting import fit_bank
from ..graph import ContextGraph
from ..plotting import plot_phase_portraits
from ..rl.adapters import OptionsWrapper
from ..rl.learners import QLearning
from ..rl.options import apply_schedule, run_options
from ..sampling import explained_fraction, sample_behavior
from ._stats import summarize, wilson_interval

__all__ = ["reproduce_grasp", "grasp_composite", "grasp_table", "grasp_spread", "write_grasp_figures"]

CONTROLLER_NAMES = {0: "2-contact", 1: "3-contact"}


def _annotate(info) -> dict:
    return {"object": info["object"], "mu_min": float(info["mu_min"]), "quality": float(info["quality"])}


def _sample(params, controllers, policy, n, seed, first_trial, progress):

    return sample_behavior(functools.partial(GraspEnv, params), {policy: controllers[policy]}, n, seed=seed,
                           phase=phase_of(policy), annotate=_annotate, progress=progress,
                           first_trial=first_trial)


def _final_point(trial):
    return np.asarray(trial.observations[-1], dtype=float)


def _vote(counts, overall, objects):
    """The object with the most ``counts``; ties go to the more frequent one overall, then to the first listed."""
    return max(objects, key=lambda o: (counts[o], overall[o], -objects.index(o)))


def _context_at(result, t):
    """The context set after observation ``t`` (the last one if the trial is shorter; ``-1``: the final set)."""
    ids = result.context_ids
    return result.context_sets[int(ids[-1 if t < 0 else min(t, len(ids) - 1)])]


def _name_by_context(calib, calib_res, test_res, objects, overall, t):
    """Per test trial, the majority object of the calibration trials in the same context after ``t``
    (None where no calibration trial had that context); and the number of contexts seen."""
    by_ctx = {}
    for tr, r in zip(calib, calib_res):
        by_ctx.setdefault(_context_at(r, t), Counter())[tr.annotations["object"]] += 1
    guesses = []
    for r in test_res:
        c = by_ctx.get(_context_at(r, t))
        guesses.append(None if c is None else _vote(c, overall, objects))
    return guesses, len(by_ctx)


def _identify(calib, calib_res, test, test_res, objects, k_nn=5):
    """Object naming accuracy on ``test`` from the final context (and the references)."""
    overall = Counter(t.annotations["object"] for t in calib)
    majority = _vote(overall, overall, objects)
    by_context, n_contexts = _name_by_context(calib, calib_res, test_res, objects, overall, -1)
    rows_of = {}
    for j, r in enumerate(calib_res):
        rows_of.setdefault(_context_at(r, -1), []).append(j)
    X = np.array([_final_point(t) for t in calib])
    y = [t.annotations["object"] for t in calib]
    everyone = list(range(len(y)))
    hits = {"context": 0, "majority": 0, "final_point_knn": 0, "context_and_final_point": 0}

    def knn(rows, point):
        d = np.linalg.norm(X[rows] - point, axis=1)
        near = np.asarray(rows)[np.argsort(d, kind="stable")[:k_nn]]
        return _vote(Counter(y[i] for i in near), overall, objects)

    for t, r, guess in zip(test, test_res, by_context):
        truth = t.annotations["object"]
        hits["context"] += (majority if guess is None else guess) == truth
        hits["majority"] += majority == truth
        point = _final_point(t)
        hits["final_point_knn"] += knn(everyone, point) == truth
        # the nearest calibration trials *that ended in the same context* (all of them if unseen)
        hits["context_and_final_point"] += knn(rows_of.get(_context_at(r, -1), everyone), point) == truth
    n = len(test)
    out = {name: {"accuracy": h / n if n else float("nan"), "ci95": wilson_interval(h, n), "n_trials": n}
           for name, h in hits.items()}
    out["context"]["unseen_final_contexts"] = by_context.count(None)
    out["context"]["final_contexts_in_calibration"] = n_contexts
    return out


def _episode_seeds(seed: int, tag: int, n: int) -> np.ndarray:
    return np.random.SeedSequence([seed, tag]).generate_state(n, dtype=np.uint32).astype(np.int64)


def _fixed_runs(params, seeds):
    """Performance and object of each controller alone on ``seeds``: ``{controller: (perf array, objects)}``."""

    env = GraspEnv(params)
    out = {}
    for k in range(2):
        perf, objs = np.empty(len(seeds)), []
        for i, s in enumerate(seeds):
            obs, info = env.reset(seed=int(s))
            done = False
            while not done:
                obs, r, te, tr, info = env.step(k)
                done = te or tr
            perf[i] = info["performance"]
            objs.append(info["object"])
        out[k] = (perf, objs)
    return out


def grasp_composite(bank, params=None, *, seed: int = 0, n_learning: int = 1500, n_eval: int = 300,
                    choice: str = "context", gamma: float = 0.99, alpha=(0.2, 0.02), epsilon=(0.2, 0.0),
                    progress: bool = True, log=None) -> dict:
    """Learn which grasp controller to run per context (the paper's future work); see the module notes.

    ``progress``: a bar on a terminal; otherwise, with ``log`` (a ``log(text)`` callback),
    a few progress lines through it.

    Returns per policy (``"2-contact"``, ``"3-contact"``, ``"composite"``,
    ``"object-oracle"``) the summary of its performance on ``n_eval`` evaluation trials,
    the composite's gain over the best controller, how often it switched, and the
    number of context states it met while learning.
    """
    owner = "grasp_composite"

    if not isinstance(bank, ModelBank) or set(bank.policies) != {0, 1}:
        raise ValidationError(f"The 'bank' parameter of {owner} must be a ModelBank with the models of both grasp "
                              f"controllers (policies 0 and 1).")
    params = params if params is not None else GraspParams()
    if not isinstance(params, GraspParams):
        raise ValidationError(f"The 'params' parameter of {owner} must be a GraspParams; got {type(params).__name__}.")
    seed = V.integer(seed, "seed", owner, minimum=0)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=1)
    n_eval = V.integer(n_eval, "n_eval", owner, minimum=2)
    alpha = _pair(alpha, "alpha", owner)
    epsilon = _pair(epsilon, "epsilon", owner)
    ctrls = grasp_controllers()
    env = OptionsWrapper(GraspEnv(params), [ctrls[0], ctrls[1]], bank, choice=choice, state="context", gamma=gamma,
                         phase={0: phase_of(0), 1: phase_of(1)}, max_contexts=1 << 20)
    learner = QLearning(None, 2, alpha=alpha[0], gamma=gamma, epsilon=epsilon[0], seed=seed)
    train = _episode_seeds(seed, 1, n_learning)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    bar = progress_bar(n_learning, progress, "learning the grasp composite", unit="trials", log=log)
    try:
        for j in range(n_learning):
            apply_schedule(learner, alpha, epsilon, j, n_learning)
            run_options(env, learner, train[j:j + 1], learn=True)
            bar.update(1)
    finally:
        bar.close()
    contexts_learning = len(env.tracker.registry)
    evals = _episode_seeds(seed, 2, n_eval)
    chosen = []
    comp = run_options(env, learner, evals, learn=False, actions=chosen)
    watched = min(100, n_eval)          # switches are counted on the first 100 evaluation trials
    switches = sum(sum(a != b for a, b in zip(ep, ep[1:])) for ep in chosen[:watched])
    fixed = _fixed_runs(params, evals)
    objs = fixed[0][1]
    # the oracle's controller per object is chosen on trials of its own, not on the evaluation trials
    pick = _fixed_runs(params, _episode_seeds(seed, 3, n_eval))
    best_for = {}
    for o in params.objects:
        rows = [i for i, x in enumerate(pick[0][1]) if x == o]
        means = [float(np.mean(pick[k][0][rows])) if rows else 0.0 for k in (0, 1)]
        best_for[o] = 0 if means[0] >= means[1] else 1
    oracle = np.array([fixed[best_for[o]][0][i] for i, o in enumerate(objs)])
    pol = {CONTROLLER_NAMES[k]: summarize(fixed[k][0]) for k in (0, 1)}
    pol["composite"] = summarize(comp)
    pol["object-oracle"] = summarize(oracle)
    best_k = max((0, 1), key=lambda k: (pol[CONTROLLER_NAMES[k]]["mean"], -k))
    best = CONTROLLER_NAMES[best_k]
    paired = summarize(comp - fixed[best_k][0])      # every policy ran the same trials: a paired comparison
    return {
        "policies": pol, "best_controller": best,
        "gain": pol["composite"]["mean"] / pol[best]["mean"] - 1.0,
        "paired_difference": paired,
        "gain_ci_above": bool(paired["ci95"][0] > 0.0),
        "oracle_controller_per_object": {o: CONTROLLER_NAMES[k] for o, k in sorted(best_for.items())},
        "switches_per_trial": switches / watched,
        "contexts_seen_while_learning": contexts_learning,
        "settings": {"n_learning": n_learning, "n_eval": n_eval, "choice": choice, "gamma": gamma,
                     "alpha": list(alpha), "epsilon": list(epsilon)},
    }


EARLY_PROBES = (0, 1, 2, 4, 8)


def _pair(value, name, owner):
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValidationError(f"The {name!r} parameter of {owner} must be a pair (first, last) of numbers; "
                              f"got {value!r}.") from None
    if not (0.0 <= a <= 1.0 and 0.0 <= b <= 1.0):
        raise ValidationError(f"The {name!r} parameter of {owner} must hold values in [0, 1]; got {value!r}.")
    return (a, b)


def _identify_early(calib, calib_res, test, test_res, objects, probes=EARLY_PROBES) -> dict:
    """Accuracy of naming the object from the context after ``t`` probes (the final one if the trial is shorter)."""
    overall = Counter(t.annotations["object"] for t in calib)
    majority = _vote(overall, overall, objects)
    out = {}
    for t_probe in probes:
        guesses, _ = _name_by_context(calib, calib_res, test_res, objects, overall, t_probe)
        hits = sum((majority if g is None else g) == tr.annotations["object"] for tr, g in zip(test, guesses))
        out[str(t_probe)] = {"accuracy": hits / len(test) if test else float("nan"),
                             "ci95": wilson_interval(hits, len(test))}
    return out


def reproduce_grasp(*, seed: int = 0, n_model_trials: int = 20, n_calibration: int = 150, n_test: int = 150,
                    params=None, min_std: float = 1e-3, composite: bool = False, n_learning: int = 1500,
                    progress: bool = True, log=None) -> dict:
    """Run the grasp experiment; returns a JSON-ready dict (see the module notes).

    Parameters
    ----------
    seed : int
        Root seed; the model, calibration and test trials are disjoint trial numbers of it.
    n_model_trials : int
        Trials per controller behind the bank.
    n_calibration, n_test : int
        Trials per controller for the context-to-object map and for its evaluation.
    params : GraspParams, optional
        The world (default: :class:`~ctxfilter.envs.grasp.GraspParams` ()).
    min_std : float
        Noise floor of the fitted models (:func:`~ctxfilter.fit_model`): ``d eps`` is a
        difference of errors, so a trial's one-step residuals span one direction only
        and the truncated Gaussian needs a floor to be full rank.
    composite : bool
        Also learn which controller to run per context (:func:`grasp_composite`, the
        extension), with ``n_learning`` learning trials; adds ``"composite"``.
    progress : bool
        Progress bars (on a terminal).
    log : callable, optional
        ``log(text)`` for progress lines.
    """
    owner = "reproduce_grasp"
    progress = V.flag(progress, "progress", owner, allow_none=True)
    seed = V.integer(seed, "seed", owner, minimum=0)
    n_model_trials = V.integer(n_model_trials, "n_model_trials", owner, minimum=2)
    n_calibration = V.integer(n_calibration, "n_calibration", owner, minimum=1)
    n_test = V.integer(n_test, "n_test", owner, minimum=1)
    if params is None:
        params = GraspParams()
    elif not isinstance(params, GraspParams):
        raise ValidationError(f"The 'params' parameter of {owner} must be a GraspParams; got {type(params).__name__}.")
    min_std = V.positive_float(min_std, "min_std", owner)
    if composite:
        n_learning = V.integer(n_learning, "n_learning", owner, minimum=1)
    say = log or (lambda text: None)
    t0 = time.perf_counter()
    ctrls = grasp_controllers()
    objects = list(params.objects)

    sets = {}
    for name, n, first in (("model", n_model_trials, 0), ("calibration", n_calibration, n_model_trials),
                           ("test", n_test, n_model_trials + n_calibration)):
        parts = [_sample(params, ctrls, p, n, seed, first, progress) for p in ctrls]
        sets[name] = parts[0] + parts[1]
        say(f"sampled {len(sets[name])} {name} trials ({n} per controller) [{time.perf_counter() - t0:.1f} s]")

    bank = fit_bank(sets["model"], on_degenerate="skip", min_std=min_std)
    say(f"fitted {len(bank)} models from {len(sets['model'])} trials [{time.perf_counter() - t0:.1f} s]")

    res = {}
    registry = ContextRegistry()            # one id space for both sets
    for name in ("calibration", "test"):
        trials = list(sets[name])
        res[name] = filter_batch(bank, [t.observations for t in trials], [t.policy for t in trials],
                                 registry=registry)
    graph = ContextGraph.from_results(res["calibration"] + res["test"], bank)

    controllers = {}
    for p, cname in CONTROLLER_NAMES.items():
        model_tr = sets["model"].by_policy(p)
        calib = [t for t in sets["calibration"] if t.policy == p]
        calib_res = [r for t, r in zip(sets["calibration"], res["calibration"]) if t.policy == p]
        test = [t for t in sets["test"] if t.policy == p]
        test_res = [r for t, r in zip(sets["test"], res["test"]) if t.policy == p]
        cov = explained_fraction(bank, test)
        perf = [t.annotations["performance"] for t in test]
        per_object = {o: summarize([t.annotations["performance"] for t in test if t.annotations["object"] == o])
                      for o in objects}
        controllers[cname] = {
            "policy": p,
            "models": len(bank.indices(p)),
            "model_trials": len(model_tr),
            "trials_fitted": int(sum(len(bank.sources[k]) for k in bank.indices(p))),
            "context_sets": graph.n_contexts(p),
            "attractors": len(graph.attractors(p)),
            "explained_trials": cov.trials,
            "explained_observations": cov.observations,
            "mean_probes": float(np.mean([t.annotations["steps"] for t in test])),
            "performance": summarize(perf),
            "performance_per_object": per_object,
            "object_identity": _identify(calib, calib_res, test, test_res, objects),
            "object_from_context_after_probes": _identify_early(calib, calib_res, test, test_res, objects),
        }
        say(f"{cname}: {controllers[cname]['models']} models, {controllers[cname]['context_sets']} context sets")
    comp = None
    if composite:
        comp = grasp_composite(bank, params, seed=seed, n_learning=n_learning, progress=progress, log=log)
        say(f"composite: {comp['policies']['composite']['mean']:.3f} (best controller {comp['best_controller']} "
            f"{comp['policies'][comp['best_controller']]['mean']:.3f}) [{time.perf_counter() - t0:.1f} s]")
    return {
        "experiment": "grasp",
        "seed": seed,
        "settings": {"n_model_trials": n_model_trials, "n_calibration": n_calibration, "n_test": n_test,
                     "min_std": min_std,
                     "params": {k: (list(v) if isinstance(v, tuple) else v)
                                for k, v in params.__dict__.items()}},
        "n_models": len(bank),
        "controllers": controllers,
        "composite": comp,
        "seconds": time.perf_counter() - t0,
        "_bank": bank, "_graph": graph, "_trials": sets,
    }


def grasp_table(result: dict) -> str:
    """The table of one grasp result."""
    s = result["settings"]
    rows = [f"grasp (seed {result['seed']}): bank from {s['n_model_trials']} trials per controller "
            f"({result['n_models']} models in all); {s['n_calibration']} calibration and {s['n_test']} test "
            f"trials per controller",
            f"{'controller':<10} {'models':>6} {'contexts':>8} {'explained':>9} {'probes':>6} "
            f"{'performance (95% CI)':>22}   object from: final context | chance | final (eps, d eps) 5-NN | "
            f"both"]
    for name, c in result["controllers"].items():
        p = c["performance"]
        oi = c["object_identity"]

        def acc(key):
            a = oi[key]
            return f"{a['accuracy']:.2f} [{a['ci95'][0]:.2f}, {a['ci95'][1]:.2f}]"

        rows.append(f"{name:<10} {c['models']:>6} {c['context_sets']:>8} {c['explained_trials']:>9.2f} "
                    f"{c['mean_probes']:>6.1f} {p['mean']:>6.3f} [{p['ci95'][0]:.3f}, {p['ci95'][1]:.3f}]   "
                    f"{acc('context')} | {acc('majority')} | {acc('final_point_knn')} | "
                    f"{acc('context_and_final_point')}")
    rows.append("object from the context after 0/1/2/4/8 probes: " + "; ".join(
        f"{name} " + " / ".join(f"{v['accuracy']:.2f}" for v in c["object_from_context_after_probes"].values())
        for name, c in result["controllers"].items()))
    comp = result.get("composite")
    if comp:
        pol = comp["policies"]
        rows.append(f"extension — which controller per context ({comp['settings']['n_learning']} learning trials, "
                    f"{comp['settings']['n_eval']} evaluation trials): " + "; ".join(
                        f"{n} {v['mean']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}]" for n, v in pol.items())
                    + f"; gain over {comp['best_controller']} {100 * comp['gain']:+.1f}%"
                    + (" (paired 95% interval above 0)" if comp["gain_ci_above"] else
                       " (paired 95% interval not above 0)")
                    + f"; {comp['switches_per_trial']:.2f} switches per trial")
    rows.append("performance per object: " + "; ".join(
        f"{name} " + ", ".join(f"{o} {v['mean']:.2f}" for o, v in c["performance_per_object"].items())
        for name, c in result["controllers"].items()))
    return "\n".join(rows)


def write_grasp_figures(result: dict, folder) -> list:
    """Phase portraits of both controllers' banks and the context graph, as PNG (and the graph as DOT)."""
    Figure = require("matplotlib.figure", "write_grasp_figures").Figure


    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    bank, graph = result["_bank"], result["_graph"]
    trials = result["_trials"]["test"]
    pols = list(bank.policies)
    fig = Figure(figsize=(5.6 * len(pols), 4.8), layout="constrained")
    axes = fig.subplots(1, len(pols), squeeze=False)[0]
    plot_phase_portraits(bank, trials, pols, axes=list(axes), max_trials=12)
    for a, p in zip(axes, pols):
        a.set_title(f"{CONTROLLER_NAMES[p]} controller: {len(bank.indices(p))} models", fontsize=10)
        a.set_xlabel("eps")
        a.set_ylabel("d eps")
    p1 = os.path.join(folder, "grasp_phase_portraits.png")
    fig.savefig(p1, dpi=120)
    fig = Figure(figsize=(6.0 * len(pols), 5.0), layout="constrained")
    axes = fig.subplots(1, len(pols), squeeze=False)[0]
    graph.plot(ax=axes[0] if len(pols) == 1 else list(axes))
    fig.suptitle("grasp: context graphs (attractors highlighted)", fontsize=11)
    p2 = os.path.join(folder, "grasp_context_graph.png")
    fig.savefig(p2, dpi=120)
    p3 = os.path.join(folder, "grasp_context_graph.dot")
    with open(p3, "w", encoding="utf-8") as fh:
        fh.write(graph.to_dot())
    return [p1, p2, p3]


def grasp_spread(results: list[dict]) -> dict:
    """Across seeds, per controller: mean and standard deviation of the headline numbers."""
    out = {}
    for name in results[0]["controllers"]:
        vals = {
            "models": [r["controllers"][name]["models"] for r in results],
            "context_sets": [r["controllers"][name]["context_sets"] for r in results],
            "performance": [r["controllers"][name]["performance"]["mean"] for r in results],
            "object_from_context": [r["controllers"][name]["object_identity"]["context"]["accuracy"] for r in results],
            "object_by_chance": [r["controllers"][name]["object_identity"]["majority"]["accuracy"] for r in results],
            "object_from_final_point": [r["controllers"][name]["object_identity"]["final_point_knn"]["accuracy"]
                                        for r in results],
            "object_from_both": [r["controllers"][name]["object_identity"]["context_and_final_point"]["accuracy"]
                                 for r in results],
        }
        for t_probe in EARLY_PROBES:
            vals[f"object_from_context_after_{t_probe}_probes"] = [
                r["controllers"][name]["object_from_context_after_probes"][str(t_probe)]["accuracy"] for r in results]
        if results[0].get("composite"):
            vals["extension_performance"] = [r["composite"]["policies"][name]["mean"] for r in results]
        out[name] = {k: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                         "values": [float(x) for x in v]} for k, v in vals.items()}
    if results[0].get("composite"):
        vals = {k: [r["composite"]["policies"][k]["mean"] for r in results] for k in ("composite", "object-oracle")}
        vals["gain"] = [r["composite"]["gain"] for r in results]
        out["extension"] = {k: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                                "values": [float(x) for x in v]} for k, v in vals.items()}
    return out
