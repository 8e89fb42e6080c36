"""Reproduction of the paper's foraging experiments (Coelho & Grupen 1998, §4.1–4.2).

:func:`reproduce_foraging` runs the whole method on the foraging world:

The protocol — what was calibrated, to which component figures, the selection rule,
the variants, seeds, metrics and what counts as reproduced — is
``docs/foraging_protocol.md``, written before any composite was learned.

1. **World** — ``preset="calibrated"`` (default: the pond side calibrated to the paper's
   component figures) or ``"v1"`` (the first reconstruction).
2. **Component policies** — populations of runs per learner (Q-learning and Q(λ) in the
   static world, Q(λ) in the dynamic one), learned on raw observations, frozen, and
   selected by a rule on calibration trials only (:func:`select_components`).
3. **Behavior sampling and models** — 4 (static) / 3 (dynamic) trials per controller,
   one Markov model per trial (no merging): the dwell-aware chain over (symbol, dwell
   bucket) (:mod:`ctxfilter.dwell`) for the headline composite, the first-order chain
   for its ablation.
4. **Go / no-go diagnostics** — before any composite is learned: the hidden-state,
   previous-observation and dwell selectors, the components' disagreement, the
   information the context carries about the hidden state beside simple-history
   baselines, and how the filter behaves (restarts, empty contexts, memoryless contexts).
5. **Composite policies** — SMDP Q-learning whose actions are the components, through
   :class:`~ctxfilter.rl.OptionsWrapper` with state = observation + context and choice
   points at context changes (M2 / M4), the other choice-point rules, the first-order
   ablation and the no-context ablation.
6. **Evaluation** — every policy, the searching oracle (the upper reference) and the
   straight-hopping oracle on the same ``n_test`` test trials (paired): mean, Student-t
   95 % interval, standard deviation, gain over the best component and the paired
   difference (per-trial composite − best component) with its 95 % interval; learning
   curves on separate evaluation trials.

Whatever comes out is reported as measured.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _validate as V
from .._optional import require
from .._progress import progress_bar
from ..envs import ForagingEnv
from ..envs.foraging import DEFAULT_PRESET, ForagingParams, episode_seeds, rollout_greedy, rollout_oracle
from ..errors import ValidationError
from ..fitting import fit_bank
from ..rl.adapters import OptionsWrapper
from ..rl.foraging import train_foraging
from ..rl.learners import QLearning
from ..rl.options import apply_schedule, run_options, schedule_pair
from ..sampling import sample_behavior
from ._stats import paired_difference, summarize
from .diagnostics import component_disagreement, context_information, selector_ceiling

__all__ = ["reproduce_foraging", "select_components", "diagnostics_lines", "table", "spread", "write_foraging_figures",
           "SELECTION", "DWELL_BUCKETS"]

COMPONENTS = {"static": ("P1", "P2"), "dynamic": ("P3", "P4")}
COMPOSITE = {"static": "M2", "dynamic": "M4"}
MODEL_TRIALS = {"static": 4, "dynamic": 3}
#: Selection rule of the components (docs/foraging_protocol.md §3): name -> (learner, target calibration mean);
#: SELECTION_ORDER is the order in which they are picked (a run is picked once).
SELECTION = {"static": {"P1": ("q", 0.57), "P2": ("qlambda", 0.81)},
             "dynamic": {"P3": ("qlambda", 0.57), "P4": ("qlambda", 0.57)}}
SELECTION_ORDER = {"static": ("P2", "P1"), "dynamic": ("P4", "P3")}
#: Dwell buckets of the headline composite's bank (docs/foraging_protocol.md §4).
DWELL_BUCKETS = 4
#: The world parameters the protocol allows to calibrate (recorded in every result).
CALIBRATABLE = ("arena", "perception", "energy_start", "energy_max", "energy_per_value", "cost_turn", "cost_hop",
                "cost_strike", "cost_rest", "max_steps", "n_prey")


def _composite(world, controllers, bank, *, choice, state, seed, n_learning, eval_every, eval_seeds, gamma,
               alpha, epsilon, progress, label, dwell=None, log=None):
    """Learn one composite; returns (learner, learning curve rows)."""
    env = OptionsWrapper(ForagingEnv(world), controllers, bank, choice=choice, state=state, gamma=gamma,
                         max_contexts=1 << 20, max_option_steps=None, dwell=dwell)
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


def select_components(world: str | ForagingParams, *, seed: int | np.random.SeedSequence, n_runs: int = 24, n_episodes: int = 50000,
                      calibration_seeds: Sequence[int] | np.ndarray, progress: bool = False,
                      **settings: Any) -> tuple[dict, dict]:
    """Train populations of component runs and select the components by the protocol's rule.

    ``docs/foraging_protocol.md`` §3: static — ``n_runs`` Q-learning and ``n_runs`` Q(λ)
    runs, P1 = the Q-learning run whose mean on the calibration trials is closest to
    0.57, P2 = the Q(λ) run closest to 0.81; dynamic — ``n_runs`` Q(λ) runs, P4 = the
    run closest to 0.57, P3 = the closest among the others (ties: the lower run index).
    Only component-level statistics on ``calibration_seeds`` (reset seeds of trials not
    used for anything else) enter the choice.  Run ``i`` of a learner is trained with
    child ``i`` of child 0 (Q-learning) / 1 (Q(λ)) of ``SeedSequence(seed)``.

    Returns ``(components, selection)``: name -> :class:`~ctxfilter.rl.foraging.TrainingResult`,
    and a JSON-ready record (per learner the calibration means of every run; per
    component the run index, its learner, its calibration mean and its target).

    Parameters
    ----------
    world : {"static", "dynamic"} or ForagingParams
        The foraging world.
    seed : int or numpy.random.SeedSequence
        Root seed of the populations.
    n_runs : int, default 24
        Runs per learner.
    n_episodes : int, default 50000
        Training episodes per run.
    calibration_seeds : sequence of int
        Reset seeds of the calibration trials.
    progress : bool, default False
        Progress bars.
    **settings
        Passed to :func:`train_foraging`.

    Returns
    -------
    components : dict
        Name -> TrainingResult.
    selection : dict
        The JSON-ready record of the choice.
    """
    owner = "select_components"
    p = ForagingParams.for_world(world)
    n_runs = V.integer(n_runs, "n_runs", owner, minimum=2)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(
        V.integer(seed, "seed", owner, minimum=0))
    children = dict(zip(("q", "qlambda"), ss.spawn(2)))
    rule = SELECTION[p.world]
    runs: dict[str, list] = {}
    means: dict[str, list[float]] = {}
    for alg in dict.fromkeys(a for a, _ in rule.values()):
        runs[alg] = []
        for child in children[alg].spawn(n_runs):
            res = train_foraging(p, algorithm=alg, n_episodes=n_episodes, seed=np.random.default_rng(child),
                                 progress=progress, **settings)
            runs[alg].append(res)
        means[alg] = [float(rollout_greedy(r.policy, p, seeds=calibration_seeds).performance.mean())
                      for r in runs[alg]]
    comps, chosen = {}, {}
    taken: dict[str, set] = {alg: set() for alg in runs}
    for name in SELECTION_ORDER[p.world]:
        alg, target = rule[name]
        free = [i for i in range(n_runs) if i not in taken[alg]]
        i = min(free, key=lambda j: (abs(means[alg][j] - target), j))
        taken[alg].add(i)
        res = runs[alg][i]
        res.policy.meta.update(name=name, run=i)
        comps[name] = res
        chosen[name] = {"learner": alg, "run": i, "calibration_mean": means[alg][i], "target": target}
    selection = {"n_runs": n_runs, "n_calibration_trials": int(len(calibration_seeds)),
                 "population": {alg: {"calibration_means": m, "min": min(m), "median": float(np.median(m)),
                                      "max": max(m)} for alg, m in means.items()},
                 "selected": {n: chosen[n] for n in COMPONENTS[p.world]}}
    return {n: comps[n] for n in COMPONENTS[p.world]}, selection


def reproduce_foraging(world: str = "static", *, seed: int = 0, n_test: int = 1000, n_learning: int = 3000,
                       eval_every: int = 500, n_eval: int = 200, n_model_trials: int | None = None,
                       component_episodes: int = 50000, gamma: float = 0.95, alpha: float | tuple[float, float] = (0.1, 0.01),
                       epsilon: float | tuple[float, float] = (0.2, 0.0), diagnose: bool = True, progress: bool = True,
                       log: Callable[[str], Any] | None = None,
                       preset: str | None = None, n_component_runs: int = 24, n_calibration: int = 500,
                       dwell: int = DWELL_BUCKETS, search_every: int = 5) -> dict:
    """Run the foraging reproduction for one world and seed; returns the results (JSON-ready).

    The protocol is ``docs/foraging_protocol.md``: ``preset`` picks the world
    (``"calibrated"``, the default, or ``"v1"``, the first reconstruction); the
    components are selected from populations of ``n_component_runs`` runs per learner
    (:func:`select_components`) on ``n_calibration`` calibration trials; the bank holds
    ``n_model_trials`` per-trial models per controller, dwell-aware (``dwell`` buckets)
    for the headline composite and first-order for the ablation.

    The result holds ``world``, ``preset``, ``world_params``, ``seed``, ``policies`` (name
    -> ``mean``, ``ci95``, ``std``, ``n_trials``, and ``performance`` — the per-test-trial
    values), ``components``, ``composite``, ``best_component``, ``gain`` (composite mean /
    best component mean − 1), ``paired_difference`` (``mean``, ``ci95`` of the per-trial
    composite − best component on the same test trials) and ``paired_differences`` (the
    same for every policy), ``std_smaller``, ``diagnostics`` (computed before any
    composite is learned: see the protocol §5), ``selection``, ``variants`` (policy name ->
    how it was built), ``learning_curves``, ``bank``, ``context_information`` and
    ``settings``.

    ``diagnose=False`` skips the three selectors (hidden state, previous observation,
    dwell bucket) — the diagnostics that need a learning run; the other diagnostics
    are always computed.

    Parameters
    ----------
    world : {"static", "dynamic"}
        The foraging world.
    seed : int, default 0
        Root seed; every part of the run (components, models, learning, evaluation,
        test, calibration) gets its own child of ``SeedSequence(seed)``.
    n_test : int, default 1000
        Shared test trials of every policy.
    n_learning : int, default 3000
        Learning trials of the composite.
    eval_every : int, default 500
        Learning-curve evaluation period (in learning trials).
    n_eval : int, default 200
        Trials per learning-curve evaluation.
    n_model_trials : int, optional
        Per-trial models per controller (default: the protocol's, per world).
    component_episodes : int, default 50000
        Training episodes of each component run.
    gamma : float, default 0.95
        Discount per primitive step of the composite's SMDP learner.
    alpha, epsilon : float or (start, end)
        The composite's schedules (see :func:`apply_schedule`).
    diagnose : bool, default True
        Run the three selector diagnostics.
    progress : bool, default True
        Progress bars (only when stderr is a terminal).
    log : callable, optional
        ``log(text)`` receives progress lines.
    preset : {"calibrated", "v1"}, optional
        The world's parameter set.
    n_component_runs : int, default 24
        Runs per learner in the component populations.
    n_calibration : int, default 500
        Calibration trials of the component selection.
    dwell : int
        Dwell buckets of the headline composite's bank (``>= 2``).
    search_every : int, default 5
        The oracle's search period.

    Returns
    -------
    dict
        The results (keys above), JSON-ready.

    Raises
    ------
    ValidationError
        If ``world`` is unknown or a count is out of range.

    See Also
    --------
    paired_difference : the interval of the headline comparison.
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
    n_component_runs = V.integer(n_component_runs, "n_component_runs", owner, minimum=2)
    n_calibration = V.integer(n_calibration, "n_calibration", owner, minimum=2)
    dwell = V.integer(dwell, "dwell", owner, minimum=2)
    search_every = V.integer(search_every, "search_every", owner, minimum=1)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    alpha = schedule_pair(alpha, "alpha", owner, allow_zero=False)
    epsilon = schedule_pair(epsilon, "epsilon", owner)
    params = ForagingParams.for_world(world, preset)
    preset_name = DEFAULT_PRESET if preset is None else preset
    say = log or (lambda text: None)
    t0 = time.perf_counter()
    ss = np.random.SeedSequence(seed)
    c_comp, c_model, c_learn, c_eval, c_test, c_cal = ss.spawn(6)
    s_model, s_learn, s_eval, s_test, s_cal = (int(c.generate_state(1)[0] % (2 ** 31))
                                               for c in (c_model, c_learn, c_eval, c_test, c_cal))
    test_seeds = episode_seeds(s_test, n_test)
    eval_seeds = episode_seeds(s_eval, n_eval)
    cal_seeds = episode_seeds(s_cal, n_calibration)

    # 1. component policies: populations, selected on the calibration trials only
    names = COMPONENTS[world]
    comps, selection = select_components(params, seed=c_comp, n_runs=n_component_runs,
                                         n_episodes=component_episodes, calibration_seeds=cal_seeds,
                                         progress=progress)
    controllers = [comps[n].policy for n in names]
    say(f"[{time.perf_counter() - t0:6.1f} s] component populations trained ({n_component_runs} runs per learner); "
        "selected " + ", ".join(f"{n} = {v['learner']} run {v['run']} (calibration mean {v['calibration_mean']:.3f}, "
                                f"target {v['target']:.2f})" for n, v in selection["selected"].items()))

    # 2. behavior sampling and per-trial Markov models: dwell-aware and first-order, from the same trials
    n_obs = params.n_observations
    trials = sample_behavior(functools.partial(ForagingEnv, params), dict(enumerate(controllers)), n_model_trials,
                             seed=s_model, progress=False)
    banks = {"dwell": fit_bank(trials, merge=False, n_symbols=n_obs, dwell=dwell),
             "first-order": fit_bank(trials, merge=False, n_symbols=n_obs)}
    bank_dwell = {"dwell": dwell, "first-order": None}

    # 3. components and oracles on the shared test trials
    policies, curves, variants, perf = {}, {}, {}, {}

    def record(name, values, what):
        perf[name] = np.asarray(values, dtype=float)
        policies[name] = {**summarize(values), "performance": perf[name].tolist()}
        variants[name] = what

    for name, ctrl in zip(names, controllers):
        record(name, rollout_greedy(ctrl.q_table, params, seeds=test_seeds).performance,
               f"component: {comps[name].policy.meta.get('algorithm', 'tabular Q')} on raw observations, "
               f"run {selection['selected'][name]['run']} of {n_component_runs} (selection rule of the protocol)")
        curves[name] = [{"learning_trials": 0, **summarize(rollout_greedy(ctrl.q_table, params, seeds=eval_seeds)
                                                            .performance)}]
    best = max(names, key=lambda n: policies[n]["mean"])
    record("oracle-search", rollout_oracle(params, seeds=test_seeds, search_every=search_every).performance,
           f"upper reference, not a policy the frog can run: full state, turns to the closest prey in range, hops, "
           f"strikes; with nothing in range hops and turns once after every {search_every} empty hops")
    record("oracle-straight", rollout_oracle(params, seeds=test_seeds, search_every=0).performance,
           "the same oracle hopping straight on when nothing is in range (the first reconstruction's oracle)")
    say(f"[{time.perf_counter() - t0:6.1f} s] components and oracles evaluated on {n_test} test trials")

    comp_name = COMPOSITE[world]
    learn_kw: dict[str, Any] = dict(seed=s_learn, gamma=gamma, alpha=alpha, epsilon=epsilon, progress=progress)

    # 4. go / no-go diagnostics, before any composite is learned
    diagnostics: dict[str, Any] = {"measured_on": f"{n_calibration} calibration trials (not the test trials)"}
    diagnostics["disagreement"] = component_disagreement(params, controllers, cal_seeds)
    info = {}
    for i, cname in enumerate(names):
        info[cname] = {kind: context_information(params, controllers[i], banks[kind], i, cal_seeds,
                                                 dwell=bank_dwell[kind]) for kind in banks}
    diagnostics["context"] = info
    if diagnose:
        for extra, name, what in (
                ("hidden", f"{comp_name}-hidden-state", "diagnostic, not a policy the frog can run: same learner, "
                 "choice every tick, state = observation + hidden state (prey in range? ahead / left / right)"),
                ("previous", f"{comp_name}-previous-observation", "diagnostic: same learner, choice every tick, "
                 "state = observation + previous observation (one step of memory, no filter)"),
                ("dwell", f"{comp_name}-observation-dwell", f"diagnostic: same learner, choice every tick, "
                 f"state = observation + dwell bucket (min(dwell, {dwell}); no filter)")):
            values = selector_ceiling(params, controllers, banks["first-order"], n_learning=n_learning,
                                      test_seeds=test_seeds, extra=extra, dwell=dwell, **learn_kw)
            record(name, values, what)
            say(f"[{time.perf_counter() - t0:6.1f} s] {name}: mean {policies[name]['mean']:.3f}")
        hs = policies[f"{comp_name}-hidden-state"]["mean"]
        diagnostics["selector_gain"] = {
            "hidden_state": hs / policies[best]["mean"] - 1.0 if policies[best]["mean"] > 0 else None,
            "paired_difference": paired_difference(perf[f"{comp_name}-hidden-state"], perf[best])}
    diagnostics["oracle_gain"] = (policies["oracle-search"]["mean"] / policies[best]["mean"] - 1.0
                                  if policies[best]["mean"] > 0 else None)
    for line in diagnostics_lines({"diagnostics": diagnostics, "best_component": best,
                                   "policies": policies, "composite": comp_name}):
        say(line)

    # 5. the composites
    runs = [
        (comp_name, "dwell", "context", "observation+context",
         f"composite: SMDP Q-learning over observation + context of the dwell-aware bank ({dwell} buckets), "
         "choice at context changes"),
        (f"{comp_name}-first-order", "first-order", "context", "observation+context",
         "ablation of the dwell phase: the same over the first-order chain bank "
         "(the first reconstruction's composite)"),
        (f"{comp_name}-tick", "dwell", "tick", "observation+context", "dwell-aware bank, choice at every tick"),
        (f"{comp_name}-termination", "dwell", "termination", "observation+context",
         "dwell-aware bank, choice at controller termination (once per trial)"),
        (f"{comp_name}-no-context", "first-order", "tick", "observation",
         "ablation: same learner on the observation alone, choice at every tick"),
    ]
    contexts_seen = {}
    for name, kind, choice, state, what in runs:
        learner, env, curve = _composite(params, controllers, banks[kind], choice=choice, state=state,
                                         n_learning=n_learning, eval_every=eval_every, eval_seeds=eval_seeds,
                                         label=name, dwell=bank_dwell[kind], log=log, **learn_kw)
        contexts_seen[name] = len(env.tracker.registry)     # learning (and learning-curve) trials only
        record(name, run_options(env, learner, test_seeds, learn=False), what)
        curves[name] = curve
        say(f"[{time.perf_counter() - t0:6.1f} s] {name}: mean {policies[name]['mean']:.3f}")

    gain = policies[comp_name]["mean"] / policies[best]["mean"] - 1.0 if policies[best]["mean"] > 0 else None
    pd_all = {name: paired_difference(perf[name], perf[best]) for name in policies if name != best}
    return {
        "world": world, "preset": preset_name, "world_params": {k: getattr(params, k) for k in CALIBRATABLE},
        "seed": seed,
        "policies": policies, "components": list(names), "composite": comp_name, "best_component": best,
        "gain": gain, "paired_difference": pd_all[comp_name], "paired_differences": pd_all,
        "std_smaller": bool(policies[comp_name]["std"] < policies[best]["std"]),
        "gain_ci_above": bool(policies[comp_name]["ci95"][0] > policies[best]["ci95"][1]),
        "diagnostics": diagnostics, "selection": selection,
        "variants": variants, "learning_curves": curves,
        "context_information": {n: v["dwell"] for n, v in info.items()},
        "bank": {"n_models": len(banks["dwell"]), "models_per_controller": {
                     str(p): int(len(banks["dwell"].indices(p))) for p in banks["dwell"].policies},
                 "trials_per_controller": n_model_trials, "dwell_buckets": dwell,
                 "contexts_seen_while_learning": contexts_seen},
        "settings": {"n_test": n_test, "n_learning": n_learning, "eval_every": eval_every, "n_eval": n_eval,
                     "component_episodes": component_episodes, "n_component_runs": n_component_runs,
                     "n_calibration": n_calibration, "gamma": gamma, "alpha": list(alpha),
                     "epsilon": list(epsilon), "dwell": dwell, "search_every": search_every},
        "seconds": time.perf_counter() - t0,
    }


def diagnostics_lines(result: dict) -> list[str]:
    """The go / no-go diagnostics of a result as text lines (printed before the composites).

    Parameters
    ----------
    result : dict
        A result of :func:`reproduce_foraging`.

    Returns
    -------
    list of str
        The lines.
    """
    d = result["diagnostics"]
    best = result["best_component"]
    rows = [f"go / no-go diagnostics ({d['measured_on']}; selectors and oracle on the test trials):"]
    pol = result["policies"]
    o = d.get("oracle_gain")
    rows.append(f"  searching oracle {pol['oracle-search']['mean']:.3f} vs best component {best} "
                f"{pol[best]['mean']:.3f}" + ("" if o is None else f" ({100 * o:+.1f}%: the room in this world)"))
    sg = d.get("selector_gain")
    if sg:
        g = sg["hidden_state"]
        pd = sg["paired_difference"]
        hidden = pol[result["composite"] + "-hidden-state"]["mean"]
        rows.append(f"  hidden-state selector of these components: {hidden:.3f}"
                    + ("" if g is None else f" ({100 * g:+.1f}%, paired {pd['mean']:+.3f} "
                                            f"[{pd['ci95'][0]:+.3f}, {pd['ci95'][1]:+.3f}])")
                    + " — the most any context-based selector of them could gain")
    dis = d["disagreement"]
    rows.append(f"  components disagree on {100 * dis['raw']:.1f}% of visited steps, {100 * dis['mirror_merged']:.1f}% "
                "with turn-left = turn-right")
    for cname, kinds in d["context"].items():
        for kind, v in kinds.items():
            rows.append(f"  following {cname}, {kind} bank: H(h|o) {v['H_h_given_obs']:.3f} bits; removed by the "
                        f"context {v['info_bits']:+.3f}, previous obs {v['info_bits_previous_obs']:+.3f}, last three "
                        f"{v['info_bits_last_three_obs']:+.3f}, dwell {v['info_bits_dwell']:+.3f}; context = f(symbol) "
                        f"on {100 * v['symbol_function_share']:.0f}% of steps, {v['restarts_per_trial']:.1f} restarts "
                        f"per {v['mean_trial_steps']:.0f}-step trial, empty on {100 * v['empty_context_share']:.0f}%")
    return rows


def table(result: dict, *, diagnostics: bool = True) -> str:
    """The paper-style table of one result: the diagnostics first (unless ``diagnostics=False``), then
    every policy, then the verdict.

    Parameters
    ----------
    result : dict
        A result of :func:`reproduce_foraging`.
    diagnostics : bool, default True
        Print the diagnostics first.

    Returns
    -------
    str
        The table.
    """
    wp = result.get("world_params", {})
    rows = diagnostics_lines(result) if diagnostics and "diagnostics" in result else []
    rows += [f"foraging, {result['world']} world (preset {result.get('preset', '?')}, "
             f"pond side {wp.get('arena', '?')}; "
             f"seed {result['seed']}): mean performance over {result['settings']['n_test']} test trials without "
             "exploration; paired = per-trial difference to the best component on the same trials",
             f"{'policy':<26} {'mean':>6} {'95% CI':>17} {'std':>6} {'paired diff [95% CI]':>26}  built as"]
    best = result["best_component"]
    pds = result.get("paired_differences", {})
    for name, p in result["policies"].items():
        pd = pds.get(name)
        cell = "(best component)" if name == best else (
            "" if pd is None else f"{pd['mean']:+.3f} [{pd['ci95'][0]:+.3f}, {pd['ci95'][1]:+.3f}]")
        rows.append(f"{name:<26} {p['mean']:6.3f} [{p['ci95'][0]:6.3f}, {p['ci95'][1]:6.3f}] {p['std']:6.3f} "
                    f"{cell:>26}  {result['variants'][name]}")
    g = result["gain"]
    pd = result.get("paired_difference")
    rows.append(f"gain of {result['composite']} over the best component ({best}): "
                + ("n/a" if g is None else f"{100 * g:+.1f}%")
                + ("" if pd is None else f"; paired difference {pd['mean']:+.3f} [{pd['ci95'][0]:+.3f}, "
                                         f"{pd['ci95'][1]:+.3f}] ({'above' if pd['ci95'][0] > 0 else 'NOT above'} 0)")
                + ("" if "std_smaller" not in result else
                   f"; std {result['policies'][result['composite']]['std']:.3f} vs "
                   f"{result['policies'][best]['std']:.3f}"
                   f" ({'smaller' if result['std_smaller'] else 'NOT smaller'})"))
    b = result["bank"]
    rows.append(f"bank: {b['n_models']} per-trial Markov models ({b['trials_per_controller']} trials per "
                f"controller{', ' + str(b['dwell_buckets']) + ' dwell buckets' if 'dwell_buckets' in b else ''}); "
                "distinct context sets met while learning: "
                + ", ".join(f"{k} {v}" for k, v in b["contexts_seen_while_learning"].items()))
    sel = result.get("selection")
    if sel:
        rows.append("component selection (calibration trials): " + "; ".join(
            f"{alg} population of {sel['n_runs']}: {v['min']:.3f} / {v['median']:.3f} / {v['max']:.3f} (min / median"
            f" / max)" for alg, v in sel["population"].items()) + "; " + ", ".join(
            f"{n} = run {v['run']} ({v['calibration_mean']:.3f}, target {v['target']:.2f})"
            for n, v in sel["selected"].items()))
    return "\n".join(rows)


def write_foraging_figures(result: dict, folder: str | os.PathLike[str]) -> list:
    """Learning curves (Figures 4/6) and performance histograms (Figures 3/5) as PNG.

    Parameters
    ----------
    result : dict
        A result of :func:`reproduce_foraging`.
    folder : str or os.PathLike
        Where the PNG files go.

    Returns
    -------
    list
        The paths written.
    """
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
    """Across seeds: mean and standard deviation of each policy's mean, of the gain, and of the paired difference.

    ``"paired_difference"`` also has ``ci95``: the Student-t 95 % interval of the seeds'
    mean paired differences (composite − best component, each on its seed's test trials).

    Parameters
    ----------
    results : list of dict
        Results of :func:`reproduce_foraging`, one per seed.

    Returns
    -------
    dict
        Per policy (and for the gain and the paired difference) ``mean`` and ``std``
        across seeds.
    """
    out = {}
    for name in results[0]["policies"]:
        means = np.array([r["policies"][name]["mean"] for r in results])
        out[name] = {"mean_of_means": float(means.mean()), "std_of_means": float(means.std(ddof=1))
                     if len(means) > 1 else 0.0, "means": means.tolist()}
    gains = np.array([r["gain"] for r in results if r["gain"] is not None])
    out["gain"] = {"mean": float(gains.mean()), "std": float(gains.std(ddof=1)) if len(gains) > 1 else 0.0,
                   "values": gains.tolist()}
    if all("paired_difference" in r for r in results):
        d = [r["paired_difference"]["mean"] for r in results]
        s = summarize(d)
        out["paired_difference"] = {"mean": s["mean"], "ci95": s["ci95"], "std": s["std"], "values": d,
                                    "seeds_above_zero": int(sum(r["paired_difference"]["ci95"][0] > 0
                                                                for r in results))}
        out["std_smaller"] = {"seeds": int(sum(r["std_smaller"] for r in results)), "of": len(results)}
    return out
