"""Reproduction of the paper's grasp experiment (Coelho & Grupen 1998, §4.3), in the plane.

:func:`reproduce_grasp` runs the method on :class:`~ctxfilter.envs.GraspEnv`:

1. **Behavior sampling** — ``n_model_trials`` trials of each grasp controller (2 and 3
   contacts) on objects drawn at random (square, disc, triangle; random orientation and
   finger placement), recorded in each controller's phase space ``(eps, d eps)``.
2. **Models** — :func:`~ctxfilter.fit_bank` on the model trials (least squares, hull
   domain, truncated-Gaussian noise, equivalent models merged), in the configuration
   chosen on the calibration trials (step 5) from ``BANK_GRID``: one model per trial
   (``max_segments=1``, the paper's fit and the *baseline*) or per segment of a trial
   cut where its noise scale changes (``max_segments=2, 3``), with or without the
   fixed-point merge rule (``fixed_point_tol``); with ``noise_scale="step"`` the
   step-scaled noise and with ``bound="quantile"`` the trimmed noise bound
   (docs/grasp.md §9, §10) on every configuration; the paper reports "a few dozen
   models" giving "tens of context sets per controller".
3. **Context sets** — every trial of two further, disjoint sets (*calibration* and
   *test*) is filtered with the bank (:func:`~ctxfilter.filter_batch`); the table counts
   the distinct context sets per controller, the attractors of the context graph, and
   the share of trials the bank explains (the set never empties).
4. **Object identity** — the paper expected the object to correlate with the context.
   Measured on the test trials: the accuracy of naming the object from the *final*
   context set, with a 95% Wilson interval, in four readings — the since-reset context
   (the paper's) or the windowed context (``filter_batch(window=W)``: the models
   consistent with the last ``W`` transitions), each read by a *lookup* (the majority
   object of the calibration trials that ended in the same set) or by the *sources*
   (the belief-weighted share of each object among the set's models' own source
   trials) — next to the baseline bank's readings and two references under the same
   protocol: the majority object (chance) and the 5 nearest calibration trials in the
   final phase point ``(eps, d eps)`` (what the error alone tells); also the 5 nearest
   among the calibration trials that ended in the *same* context.  Two *combined* readings
   (``reset_point``, ``window_point``; docs/grasp.md §12) read the since-reset or windowed
   final context together with the final point: the object maximising
   ``log share_5NN(o) + lam * log share_context(o)`` (both shares add-one smoothed; ``lam``
   chosen on the calibration trials among ``POINT_WEIGHTS``, ``lam = 0`` being the 5-NN
   itself) — whether the context adds to what the final point tells.  The *catch-all
   statistic* (``catch_all``) is the largest share of final context sets that one model
   is in, with that model's noise bound.
5. **Calibration** — each reading's bank configuration (and window) is the one with the
   best mean naming accuracy over both controllers on the calibration trials alone
   (lookups by two-fold cross-validation within them); the test trials only report.

The paper leaves learning which controller to use per context for future work.  As an
extension, ``composite=True`` learns it: SMDP Q-learning
(:class:`~ctxfilter.rl.QLearning`) through
:class:`~ctxfilter.rl.OptionsWrapper` chooses the controller that makes the next
probes from the since-reset context alone (``state="context"``), at each of the three
choice points (``tick``, ``context`` — at every context change, the paper's proposal —
and ``termination`` — one choice at the reset, as the controllers never terminate
early); switching controllers resets the filter to the new controller's models
(``learner="sarsa-lambda"`` / ``"watkins-lambda"``: the same with eligibility traces,
:class:`~ctxfilter.rl.SarsaLambda` / :class:`~ctxfilter.rl.WatkinsQLambda`, docs/grasp.md §14).  It is
compared, on the same evaluation trials (same objects, poses and finger placements),
with each controller alone, with a reference that *knows the object* and runs the
controller that does best on it, and with a rule that picks the controller from the 15
reference trials nearest in the reset errors (both references chosen on trials of
their own).  Every gain's interval is that of the paired per-trial difference against
the best controller.  Whatever comes out is reported as measured.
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
from ..fitting import QUANTILE_METHODS, DegenerateTrialError, fit_bank, fit_model, segment_trial
from ..graph import ContextGraph
from ..plotting import plot_phase_portraits
from ..rl.adapters import CHOICE_POINTS, OptionsWrapper
from ..rl.learners import QLearning, SarsaLambda, WatkinsQLambda
from ..rl.options import apply_schedule, run_options
from ..sampling import explained_fraction, sample_behavior
from ._stats import summarize, wilson_interval

__all__ = ["reproduce_grasp", "grasp_composite", "grasp_composite_by_choice", "grasp_table", "grasp_spread",
           "write_grasp_figures"]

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
    knn_correct = []

    def knn(rows, point):
        d = np.linalg.norm(X[rows] - point, axis=1)
        near = np.asarray(rows)[np.argsort(d, kind="stable")[:k_nn]]
        return _vote(Counter(y[i] for i in near), overall, objects)

    for t, r, guess in zip(test, test_res, by_context):
        truth = t.annotations["object"]
        hits["context"] += (majority if guess is None else guess) == truth
        hits["majority"] += majority == truth
        point = _final_point(t)
        knn_correct.append(int(knn(everyone, point) == truth))
        hits["final_point_knn"] += knn_correct[-1]
        # the nearest calibration trials *that ended in the same context* (all of them if unseen)
        hits["context_and_final_point"] += knn(rows_of.get(_context_at(r, -1), everyone), point) == truth
    n = len(test)
    out = {name: {"accuracy": h / n if n else float("nan"), "ci95": wilson_interval(h, n), "n_trials": n}
           for name, h in hits.items()}
    out["final_point_knn"]["correct"] = knn_correct
    out["context"]["unseen_final_contexts"] = by_context.count(None)
    out["context"]["final_contexts_in_calibration"] = n_contexts
    return out


def _episode_seeds(seed: int, tag: int, n: int) -> np.ndarray:
    return np.random.SeedSequence([seed, tag]).generate_state(n, dtype=np.uint32).astype(np.int64)


def _fixed_runs(params, seeds, resets=None):
    """Performance and object of each controller alone on ``seeds``: ``{controller: (perf array, objects)}``.

    ``resets``, if given (a list), receives each trial's reset observation (controller 0's runs)."""

    env = GraspEnv(params)
    out = {}
    for k in range(2):
        perf, objs = np.empty(len(seeds)), []
        for i, s in enumerate(seeds):
            obs, info = env.reset(seed=int(s))
            if resets is not None and k == 0:
                resets.append(np.asarray(obs, dtype=float).copy())
            done = False
            while not done:
                obs, r, te, tr, info = env.step(k)
                done = te or tr
            perf[i] = info["performance"]
            objs.append(info["object"])
        out[k] = (perf, objs)
    return out


def _composite_checks(bank, params, owner):

    if not isinstance(bank, ModelBank) or set(bank.policies) != {0, 1}:
        raise ValidationError(f"The 'bank' parameter of {owner} must be a ModelBank with the models of both grasp "
                              f"controllers (policies 0 and 1).")
    params = params if params is not None else GraspParams()
    if not isinstance(params, GraspParams):
        raise ValidationError(f"The 'params' parameter of {owner} must be a GraspParams; got {type(params).__name__}.")
    return params


#: The composite's learners: ``"q"`` one-step SMDP Q-learning (:class:`~ctxfilter.rl.QLearning`, the
#: default), ``"watkins-lambda"`` Watkins's Q(λ) (:class:`~ctxfilter.rl.WatkinsQLambda`) and
#: ``"sarsa-lambda"`` Sarsa(λ) (:class:`~ctxfilter.rl.SarsaLambda`), both with replacing traces.
COMPOSITE_LEARNERS = ("q", "watkins-lambda", "sarsa-lambda")


def _learner_checks(learner, lam, owner, names=("learner", "lam")):
    if not isinstance(learner, str) or learner not in COMPOSITE_LEARNERS:
        raise ValidationError(f"The {names[0]!r} parameter of {owner} must be one of {COMPOSITE_LEARNERS}; got "
                              f"{learner!r}.")
    lam = V.unit_interval(lam, names[1], owner, allow_zero=True)
    return learner, lam


def _make_learner(kind, lam, alpha, gamma, epsilon, seed):
    if kind == "q":
        return QLearning(None, 2, alpha=alpha[0], gamma=gamma, epsilon=epsilon[0], seed=seed)
    cls = WatkinsQLambda if kind == "watkins-lambda" else SarsaLambda
    return cls(None, 2, lam=lam, alpha=alpha[0], gamma=gamma, epsilon=epsilon[0], seed=seed)


def _learn_composite(bank, params, seed, n_learning, evals, choice, gamma, alpha, epsilon, progress, log=None,
                     desc="learning the grasp composite", window=None, on_empty="reset", learner="q", lam=0.9):
    """Learn one composite (an SMDP learner over the context) and evaluate it frozen on ``evals``.

    ``learner``: ``"q"`` (one-step Q-learning), ``"watkins-lambda"`` or ``"sarsa-lambda"``
    (eligibility traces with decay ``lam``; the same seed, schedules and trials).

    ``window``: the state is the windowed context (``OptionsWrapper(window=W)``) instead of the
    since-reset one.  Returns (per-trial performance, switches per trial on the first 100,
    contexts met while learning, (decisions per evaluation trial, share of the evaluation decisions
    made in a state never met while learning — there the frozen policy runs controller 0 —, share
    of the evaluation decisions made in a state with fewer than ``RARE_VISITS`` learning decisions
    (never met included), median number of learning decisions in the state of an evaluation
    decision, states with at least one learning decision)).  Counting the learning decisions
    changes nothing that is learned or evaluated."""

    ctrls = grasp_controllers()
    env = OptionsWrapper(GraspEnv(params), [ctrls[0], ctrls[1]], bank, choice=choice, state="context", gamma=gamma,
                         phase={0: phase_of(0), 1: phase_of(1)}, max_contexts=1 << 20, window=window,
                         on_empty=on_empty)
    learner = _make_learner(learner, lam, alpha, gamma, epsilon, seed)
    train = _episode_seeds(seed, 1, n_learning)
    bar = progress_bar(n_learning, progress, desc, unit="trials", log=log)
    visits: Counter = Counter()             # learning decisions per state
    try:
        for j in range(n_learning):
            apply_schedule(learner, alpha, epsilon, j, n_learning)
            learned_at: list = []
            run_options(env, learner, train[j:j + 1], learn=True, states=learned_at)
            visits.update(s for ep in learned_at for s in ep)
            bar.update(1)
    finally:
        bar.close()
    contexts_learning = len(env.tracker.registry)
    chosen, at = [], []
    comp = run_options(env, learner, evals, learn=False, actions=chosen, states=at)
    known = set(learner.states)
    decisions_at = [s for ep in at for s in ep]
    unseen = sum(s not in known for s in decisions_at) / max(len(decisions_at), 1)
    met = [visits.get(s, 0) for s in decisions_at]
    rare = sum(v < RARE_VISITS for v in met) / max(len(met), 1)
    median_visits = float(np.median(met)) if met else 0.0
    watched = min(100, len(evals))          # switches are counted on the first 100 evaluation trials
    switches = sum(sum(a != b for a, b in zip(ep, ep[1:])) for ep in chosen[:watched])
    decisions = float(np.mean([len(ep) for ep in chosen]))      # decisions per evaluation trial
    return comp, switches / watched, contexts_learning, (decisions, unseen, rare, median_visits, len(visits))


#: A state is *rarely visited* when fewer than this many learning decisions were made in it
#: (``rare_state_decisions`` of :func:`grasp_composite_by_choice`; docs/grasp.md §15).
RARE_VISITS = 10


RESET_KNN = 15


def _references(params, seed, n_eval, k_nn=RESET_KNN):
    """The evaluation trials run by each controller alone, the object oracle and the reset-point k-NN rule.

    Both references are chosen on ``n_eval`` trials of their own (tag 3), never on the
    evaluation trials (tag 2).  The k-NN rule runs, per evaluation trial, the controller
    with the better mean performance over the ``k_nn`` reference trials nearest in the
    reset observation (both errors; Euclidean)."""
    evals = _episode_seeds(seed, 2, n_eval)
    eval_resets, pick_resets = [], []
    fixed = _fixed_runs(params, evals, eval_resets)
    objs = fixed[0][1]
    pick = _fixed_runs(params, _episode_seeds(seed, 3, n_eval), pick_resets)
    best_for = {}
    for o in params.objects:
        rows = [i for i, x in enumerate(pick[0][1]) if x == o]
        means = [float(np.mean(pick[k][0][rows])) if rows else 0.0 for k in (0, 1)]
        best_for[o] = 0 if means[0] >= means[1] else 1
    oracle = np.array([fixed[best_for[o]][0][i] for i, o in enumerate(objs)])
    Xp = np.array(pick_resets)[:, [0, 2]]
    gain_p = pick[1][0] - pick[0][0]
    knn = np.empty(len(evals))
    for i, x in enumerate(np.array(eval_resets)[:, [0, 2]]):
        near = np.argsort(np.linalg.norm(Xp - x, axis=1), kind="stable")[:k_nn]
        knn[i] = fixed[1 if gain_p[near].mean() > 0 else 0][0][i]
    return evals, fixed, oracle, best_for, knn


def _paired(x, base, base_mean):

    d = summarize(x - base)
    return {"gain": float(np.mean(x)) / base_mean - 1.0, "paired_difference": d,
            "gain_ci_above": bool(d["ci95"][0] > 0.0)}


def grasp_composite(bank, params=None, *, seed: int = 0, n_learning: int = 1500, n_eval: int = 300,
                    choice: str = "context", gamma: float = 0.99, alpha=(0.2, 0.02), epsilon=(0.2, 0.0),
                    progress: bool = True, log=None, learner: str = "q", lam: float = 0.9) -> dict:
    """Learn which grasp controller to run per context (the paper's future work); see the module notes.

    Parameters
    ----------
    bank : ModelBank
        The grasp controllers' models (policies 0 and 1).
    params : GraspParams, optional
        The world (default ``GraspParams()``).
    seed : int, default 0
        Root seed of the learning and evaluation trials.
    n_learning : int, default 1500
        Learning trials.
    n_eval : int, default 300
        Evaluation trials, shared by every policy (a paired comparison).
    choice : {"tick", "context", "termination"}
        The choice point of the options environment.
    gamma : float, default 0.99
        Discount per primitive step.
    alpha, epsilon : float or (start, end)
        Schedules of the SMDP learner.
    progress : bool, default True
        A bar on a terminal.
    log : callable, optional
        Otherwise, ``log(text)`` receives a few progress lines.
    learner : {"q", "watkins-lambda", "sarsa-lambda"}, default "q"
        The learner (``COMPOSITE_LEARNERS``): one-step SMDP Q-learning
        (:class:`~ctxfilter.rl.QLearning`), Watkins's Q(λ)
        (:class:`~ctxfilter.rl.WatkinsQLambda`) or Sarsa(λ)
        (:class:`~ctxfilter.rl.SarsaLambda`), replacing traces.
    lam : float, default 0.9
        The traces' decay λ in ``[0, 1]`` (unused by ``"q"``).

    Returns
    -------
    dict
        ``policies`` (``"2-contact"``, ``"3-contact"``, ``"composite"``,
        ``"object-oracle"``: the summary of each on the evaluation trials),
        ``best_controller``, ``gain`` (composite mean / best controller mean − 1),
        ``paired_difference`` and ``gain_ci_above``, ``oracle_controller_per_object``,
        ``switches_per_trial``, ``contexts_seen_while_learning`` and ``settings``.

    Raises
    ------
    ValidationError
        If the bank does not fit the grasp world or a parameter is out of range.

    See Also
    --------
    reproduce_grasp : the whole experiment.
    """

    owner = "grasp_composite"
    params = _composite_checks(bank, params, owner)
    seed = V.integer(seed, "seed", owner, minimum=0)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=1)
    n_eval = V.integer(n_eval, "n_eval", owner, minimum=2)
    alpha = _pair(alpha, "alpha", owner)
    epsilon = _pair(epsilon, "epsilon", owner)
    progress = V.flag(progress, "progress", owner, allow_none=True)
    learner, lam = _learner_checks(learner, lam, owner)
    evals, fixed, oracle, best_for, _ = _references(params, seed, n_eval)
    comp, switches, contexts_learning, _ = _learn_composite(bank, params, seed, n_learning, evals, choice, gamma,
                                                            alpha, epsilon, progress, log, learner=learner, lam=lam)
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
        "switches_per_trial": switches,
        "contexts_seen_while_learning": contexts_learning,
        "settings": {"n_learning": n_learning, "n_eval": n_eval, "choice": choice, "gamma": gamma,
                     "alpha": list(alpha), "epsilon": list(epsilon), "learner": learner,
                     "lam": None if learner == "q" else lam},
    }


#: The composite's rules: the adapter's choice points over the since-reset context, and
#: ``"context-window"`` — the windowed context as the state, a choice at each of its changes.
COMPOSITE_RULES = CHOICE_POINTS + ("context-window",)


def grasp_composite_by_choice(bank, params=None, *, seed: int = 0, n_learning: int = 1500, n_eval: int = 300,
                              choices=("tick", "context", "termination"), gamma: float = 0.99,
                              alpha=(0.2, 0.02), epsilon=(0.2, 0.0), progress: bool = True, log=None,
                              window: int | None = None, on_empty: str = "reset", learner: str = "q",
                              lam: float = 0.9) -> dict:
    """The composite at each choice point of ``choices``, against the same references on the same trials.

    ``choices`` are rules of ``COMPOSITE_RULES``: ``"tick"``, ``"context"`` and
    ``"termination"`` over the since-reset context, and ``"context-window"`` — the
    *windowed* context (the models consistent with the last ``window`` transitions,
    ``OptionsWrapper(window=window)``) as the state, with a choice at each of its
    changes; it needs ``window``.

    Returns ``policies`` (each controller alone, the object oracle, the reset-point
    15-NN rule), ``best_controller``, ``references`` (gain and paired difference of the
    oracle and the 15-NN rule against the best controller) and ``by_choice[rule]`` with
    the composite's ``performance``, ``gain``, ``paired_difference`` ``{mean, ci95, …}``
    (per-trial difference against the best controller on the shared evaluation trials),
    ``gain_ci_above``, ``switches_per_trial``, ``contexts_seen_while_learning``,
    ``decisions_per_trial`` (on the evaluation trials), ``unseen_state_decisions`` (the
    share of evaluation decisions made in a state never met while learning, where the
    frozen policy runs controller 0, the 2-contact one), ``rare_state_decisions`` (the
    share of evaluation decisions made in a state in which fewer than ``RARE_VISITS`` = 10
    learning decisions were made, never-met states included), ``median_learning_visits``
    (the median, over the evaluation decisions, of the learning decisions made in their
    state) and ``decision_states_while_learning`` (the states with at least one learning
    decision; ``contexts_seen_while_learning`` counts every context the filter met).
    ``per_trial`` keeps the performance of each policy (``per_trial["policies"][name]``,
    the names of ``policies``) and of each rule's composite (``per_trial["by_choice"][rule]``)
    on every evaluation trial, in the order of the shared evaluation trials, so that any two
    of them can be compared paired afterwards (``paired_difference(a, b)``; docs/grasp.md
    §16).  It is a copy of the values the summaries above are taken from; it changes none.

    Parameters
    ----------
    bank : ModelBank
        The grasp controllers' models (policies 0 and 1).
    params : GraspParams, optional
        The world (default ``GraspParams()``).
    seed : int, default 0
        Root seed of the learning and evaluation trials.
    n_learning : int, default 1500
        Learning trials per choice rule.
    n_eval : int, default 300
        Evaluation trials, shared by every policy.
    choices : sequence of {"tick", "context", "termination", "context-window"}
        The choice points compared (distinct).
    gamma : float, default 0.99
        Discount per primitive step.
    alpha, epsilon : float or (start, end)
        Schedules of the SMDP learner.
    progress : bool, default True
        A bar on a terminal.
    log : callable, optional
        ``log(text)`` receives progress lines.
    window : int, optional
        The window ``W`` of the ``"context-window"`` rule (the state is then
        ``ContextFilter(bank, window=W)``'s context; required with that rule).
    on_empty : {"reset", "skip"}, default "reset"
        The since-reset filter's on-empty rule (:class:`~ctxfilter.ContextFilter`); the
        windowed rule always restarts.
    learner : {"q", "watkins-lambda", "sarsa-lambda"}, default "q"
        The learner of every rule, as for :func:`grasp_composite`.
    lam : float, default 0.9
        The traces' decay λ (unused by ``"q"``).

    Returns
    -------
    dict
        The keys named above.

    Raises
    ------
    ValidationError
        If ``choices`` is not a set of distinct choice points, or a count is out of range.
    """

    owner = "grasp_composite_by_choice"
    params = _composite_checks(bank, params, owner)
    seed = V.integer(seed, "seed", owner, minimum=0)
    n_learning = V.integer(n_learning, "n_learning", owner, minimum=1)
    n_eval = V.integer(n_eval, "n_eval", owner, minimum=2)
    alpha = _pair(alpha, "alpha", owner)
    epsilon = _pair(epsilon, "epsilon", owner)
    if isinstance(choices, str) or not choices or any(c not in COMPOSITE_RULES for c in choices) \
            or len(set(choices)) != len(choices):
        raise ValidationError(f"The 'choices' parameter of {owner} must be distinct rules of "
                              f"{COMPOSITE_RULES}; got {choices!r}.")
    if window is not None:
        window = V.integer(window, "window", owner, minimum=1)
    if "context-window" in choices and window is None:
        raise ValidationError(f"The 'window' parameter of {owner} must be a positive integer with the rule "
                              f"'context-window' in choices; got window=None.")
    if on_empty not in ON_EMPTY_RULES:
        raise ValidationError(f"The 'on_empty' parameter of {owner} must be one of {ON_EMPTY_RULES}; got "
                              f"{on_empty!r}.")
    progress = V.flag(progress, "progress", owner, allow_none=True)
    learner, lam = _learner_checks(learner, lam, owner)
    evals, fixed, oracle, best_for, knn = _references(params, seed, n_eval)
    pol = {CONTROLLER_NAMES[k]: summarize(fixed[k][0]) for k in (0, 1)}
    pol["object-oracle"] = summarize(oracle)
    pol[f"reset-{RESET_KNN}nn"] = summarize(knn)
    best_k = max((0, 1), key=lambda k: (pol[CONTROLLER_NAMES[k]]["mean"], -k))
    base, base_mean = fixed[best_k][0], pol[CONTROLLER_NAMES[best_k]]["mean"]
    by_choice = {}
    per_trial = {"policies": {**{CONTROLLER_NAMES[k]: fixed[k][0].tolist() for k in (0, 1)},
                              "object-oracle": oracle.tolist(), f"reset-{RESET_KNN}nn": knn.tolist()},
                 "by_choice": {}}
    for rule in choices:
        windowed = rule == "context-window"
        comp, switches, contexts, decisions = _learn_composite(
            bank, params, seed, n_learning, evals, "context" if windowed else rule, gamma, alpha, epsilon, progress,
            log, desc=f"learning the grasp composite (choice={rule})", window=window if windowed else None,
            on_empty="reset" if windowed else on_empty, learner=learner, lam=lam)
        by_choice[rule] = {"performance": summarize(comp), **_paired(comp, base, base_mean),
                           "switches_per_trial": switches, "contexts_seen_while_learning": contexts,
                           "decisions_per_trial": decisions[0], "unseen_state_decisions": decisions[1],
                           "rare_state_decisions": decisions[2], "median_learning_visits": decisions[3],
                           "decision_states_while_learning": decisions[4]}
        per_trial["by_choice"][rule] = np.asarray(comp, dtype=float).tolist()
    return {
        "policies": pol, "best_controller": CONTROLLER_NAMES[best_k],
        "references": {"object-oracle": _paired(oracle, base, base_mean),
                       f"reset-{RESET_KNN}nn": _paired(knn, base, base_mean)},
        "oracle_controller_per_object": {o: CONTROLLER_NAMES[k] for o, k in sorted(best_for.items())},
        "by_choice": by_choice,
        "per_trial": per_trial,
        "settings": {"n_learning": n_learning, "n_eval": n_eval, "choices": list(choices), "gamma": gamma,
                     "alpha": list(alpha), "epsilon": list(epsilon), "reset_knn": RESET_KNN, "window": window,
                     "on_empty": on_empty, "learner": learner, "lam": None if learner == "q" else lam,
                     "rare_visits": RARE_VISITS},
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


# ----------------------------------------------------------------------------- reading the context

#: The bank configurations and windows the calibration chooses among (docs/grasp.md, §6).
BANK_GRID = tuple({"max_segments": m, "fixed_point_tol": f} for m in (1, 2, 3) for f in (None, 0.02, 0.05))
WINDOWS = (1, 2, 3, 5)
BASELINE = {"max_segments": 1, "fixed_point_tol": None}
READINGS = ("reset_lookup", "reset_sources", "window_lookup", "window_sources")


def _source_fractions(bank, model_trials, objects) -> np.ndarray:
    """``F[k, o]``: the share of model ``k``'s source trials that probed object ``o``."""
    F = np.zeros((len(bank), len(objects)))
    for k, src in enumerate(bank.sources):
        for i in src:
            F[k, objects.index(model_trials[i].annotations["object"])] += 1.0
        F[k] /= max(len(src), 1)
    return F


def _name_by_sources(F, results, objects, overall):
    """Per trial, the object with the largest belief-weighted share among the final context's models'
    source trials (``Σ_k mu_k F[k, o]``); None where the final set is empty."""
    out = []
    for r in results:
        mu = r.mu[-1]
        if not np.any(mu > 0):
            out.append(None)
            continue
        score = mu @ F
        out.append(max(objects, key=lambda o: (score[objects.index(o)], overall[o], -objects.index(o))))
    return out


def _hits(guesses, trials, fallback):
    return sum((fallback if g is None else g) == t.annotations["object"] for g, t in zip(guesses, trials))


def _correct(guesses, trials, fallback) -> list:
    """Per trial, 1 where the guess (``fallback`` where None) names the trial's object, else 0 (for paired intervals)."""
    return [int((fallback if g is None else g) == t.annotations["object"]) for g, t in zip(guesses, trials)]


#: The combined readings (docs/grasp.md §12): the final context's lookup together with the final
#: point's 5-NN, ``name -> the lookup reading whose bank, window and filter rule it reads``.
POINT_READINGS = {"reset_point": "reset_lookup", "window_point": "window_lookup"}
#: The weights ``lam`` of the context's lookup against the final point's 5-NN the calibration chooses among;
#: ``lam = 0`` is the 5-NN itself.
POINT_WEIGHTS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
POINT_KNN = 5


def _name_by_context_and_point(calib, calib_res, test, test_res, objects, overall, weights, k_nn=POINT_KNN):
    """Per weight ``lam`` of ``weights``, per test trial: the object maximising
    ``log((v_o + 1) / (k + n)) + lam * log((c_o + 1) / (m + n))``.

    ``v_o``: the trial's ``k_nn`` nearest calibration trials in the final phase point that probed
    object ``o``; ``c_o``: the calibration trials that ended in the trial's final context set and
    probed ``o`` (``m`` of them in all; an unseen set gives every object the same term); ``n``:
    the number of objects (add-one smoothing of both shares).  Ties go to the more frequent
    object overall, then to the first listed, as in the 5-NN; so ``lam = 0`` names what the
    final point's ``k_nn``-NN names.  Returns ``{lam: [object per test trial]}``."""
    X = np.array([_final_point(t) for t in calib])
    y = [t.annotations["object"] for t in calib]
    by_ctx = {}
    for t, r in zip(calib, calib_res):
        by_ctx.setdefault(_context_at(r, -1), Counter())[t.annotations["object"]] += 1
    n_obj = len(objects)
    out = {lam: [] for lam in weights}
    for t, r in zip(test, test_res):
        d = np.linalg.norm(X - _final_point(t), axis=1)
        votes = Counter(y[i] for i in np.argsort(d, kind="stable")[:k_nn])
        ctx = by_ctx.get(_context_at(r, -1), Counter())
        m = sum(ctx.values())
        knn_term = {o: np.log((votes[o] + 1.0) / (k_nn + n_obj)) for o in objects}
        ctx_term = {o: np.log((ctx[o] + 1.0) / (m + n_obj)) for o in objects}
        for lam in weights:
            # rounded, so that equal count pairs tie exactly whatever the order of the float sums
            out[lam].append(max(objects, key=lambda o: (round(float(knn_term[o] + lam * ctx_term[o]), 12),
                                                        overall[o], -objects.index(o))))
    return out


def _point_cv(calib, calib_res, objects, weights) -> np.ndarray:
    """Per weight, the accuracy of the combined reading on the calibration trials by two-fold
    cross-validation (the halves of :func:`_lookup_cv`: lookup and nearest trials from one half,
    scored on the other)."""
    folds = [list(range(0, len(calib), 2)), list(range(1, len(calib), 2))]
    hits = np.zeros(len(weights))
    for a, b in (folds, folds[::-1]):
        ca, cb = [calib[i] for i in a], [calib[i] for i in b]
        if not ca or not cb:
            continue
        overall = Counter(t.annotations["object"] for t in ca)
        g = _name_by_context_and_point(ca, [calib_res[i] for i in a], cb, [calib_res[i] for i in b], objects,
                                       overall, weights)
        hits += [_hits(g[lam], cb, None) for lam in weights]
    return hits / len(calib)


def _filter_stats(results) -> dict:
    """Per trial on average: on-empty restarts and skipped observations; the share of trials with any of either."""
    n = max(len(results), 1)
    return {"restarts_per_trial": sum(len(r.restarts) for r in results) / n,
            "skipped_per_trial": sum(len(r.skipped) for r in results) / n,
            "trials_restarted": sum(len(r.restarts) > 0 for r in results) / n,
            "trials_with_a_skip": sum(len(r.skipped) > 0 for r in results) / n}


def _lookup_cv(calib, calib_res, objects):
    """Accuracy of the context-to-object lookup on the calibration trials by two-fold cross-validation."""
    folds = [list(range(0, len(calib), 2)), list(range(1, len(calib), 2))]
    hits = 0
    for a, b in (folds, folds[::-1]):
        ca = [calib[i] for i in a]
        overall = Counter(t.annotations["object"] for t in ca)
        g, _ = _name_by_context(ca, [calib_res[i] for i in a], [calib_res[i] for i in b], objects, overall, -1)
        hits += _hits(g, [calib[i] for i in b], _vote(overall, overall, objects))
    return hits / len(calib)


def _bound(model) -> float:
    """The largest extent of a model's noise support (ε units; for step-scaled noise at scale 1, a zero step)."""
    nz = model.noise
    if hasattr(nz, "radius"):
        return float(nz.radius * np.sqrt(np.linalg.eigvalsh(nz.cov_matrix).max()))
    return float(np.max(nz.half_width))


WIDE = 10.0


def _catch_all(bank, policy, results) -> dict:
    """How much one model dominates the final context sets of ``results`` (trials of ``policy``).

    ``share_with_a_wide_model``: the share of final sets holding a model whose bound is
    more than ``WIDE`` (10) times the median bound of the policy's models."""
    finals = [r.context_sets[int(r.context_ids[-1])] for r in results]
    share = Counter(k for f in finals for k in f)
    bounds = [_bound(bank.models[k]) for k in bank.indices(policy)]
    if not share:
        return {"max_share_of_final_sets": 0.0, "share_with_a_wide_model": 0.0, "only_member_share": 0.0,
                "bound_of_that_model": float("nan"),
                "median_bound": float(np.median(bounds)), "largest_bound": float(np.max(bounds)),
                "mean_final_set_size": 0.0, "empty_final_sets": 1.0}
    k, c = max(share.items(), key=lambda kv: (kv[1], -kv[0]))
    wide = {j for j in bank.indices(policy).tolist() if _bound(bank.models[j]) > WIDE * np.median(bounds)}
    return {"max_share_of_final_sets": c / len(finals),
            "share_with_a_wide_model": sum(bool(f & wide) for f in finals) / len(finals),
            "only_member_share": sum(f == frozenset([k]) for f in finals) / len(finals),
            "bound_of_that_model": _bound(bank.models[k]), "median_bound": float(np.median(bounds)),
            "that_model": k, "step_scale_of_that_model": float(getattr(bank.models[k], "step_scale", 0.0)),
            "sources_of_that_model": list(bank.sources[k]) if bank.sources is not None else None,
            "largest_bound": float(np.max(bounds)), "mean_final_set_size": float(np.mean([len(f) for f in finals])),
            "empty_final_sets": sum(len(f) == 0 for f in finals) / len(finals)}


def _units(trials, cfg, min_std) -> int:
    """How many segments (units of the bank) the fittable ``trials`` are cut into under ``cfg``."""

    n = 0
    for t in trials:
        try:
            fit_model(t, min_std=min_std)
        except DegenerateTrialError:
            continue
        n += len(segment_trial(t, max_segments=cfg["max_segments"], min_std=min_std)) - 1
    return n


def _index_of(items, x):
    return next(i for i, y in enumerate(items) if y is x)


def _config_key(cfg, window, on_empty="reset"):
    key = {"max_segments": cfg["max_segments"], "fixed_point_tol": cfg["fixed_point_tol"], "window": window,
           "noise_scale": cfg.get("noise_scale", "constant")}
    if cfg.get("bound", "max") != "max":
        key.update(bound=cfg["bound"], bound_quantile=cfg["bound_quantile"], on_empty=on_empty)
        if cfg.get("quantile_method", "linear") != "linear":
            key["quantile_method"] = cfg["quantile_method"]
    return key


NOISE_SCALE_OPTIONS = ("constant", "step", "both")
BOUND_OPTIONS = ("max", "quantile")
#: ``bound="quantile"``: the quantiles and the filter's on-empty rules the calibration chooses among (§10).
BOUND_QUANTILES = (0.5, 0.75, 0.9)
ON_EMPTY_RULES = ("reset", "skip")


def _bank_grid(noise_scale, bound="max", quantile_method="linear"):
    """The bank configurations and which of them the calibration may choose.

    ``"constant"``: ``BANK_GRID`` (today's); ``"step"``: the baseline (index 0, a reference,
    never chosen) then ``BANK_GRID`` with step-scaled noise; ``"both"``: both grids, any.
    ``bound="quantile"`` (with constant noise): the baseline (index 0, never chosen) then
    ``BANK_GRID`` with the trimmed bound at each of ``BOUND_QUANTILES`` (its quantile read by
    ``quantile_method``, :func:`~ctxfilter.fit_model`)."""
    const = [dict(cfg, noise_scale="constant") for cfg in BANK_GRID]
    if bound == "quantile":
        method = {} if quantile_method == "linear" else {"quantile_method": quantile_method}
        trimmed = [dict(cfg, noise_scale="constant", bound="quantile", bound_quantile=q, **method)
                   for q in BOUND_QUANTILES for cfg in BANK_GRID]
        return [const[0]] + trimmed, list(range(1, len(trimmed) + 1))
    step = [dict(cfg, noise_scale="step") for cfg in BANK_GRID]
    if noise_scale == "constant":
        return const, list(range(len(const)))
    if noise_scale == "step":
        return [const[0]] + step, list(range(1, len(step) + 1))
    return const + step, list(range(len(const) + len(step)))


def _calibrate(sets, objects, min_std, say, noise_scale="constant", bound="max", quantile_method="linear"):
    """Every reading's (bank configuration, window) chosen by its mean calibration accuracy over both controllers.

    Lookup readings are scored by two-fold cross-validation within the calibration trials;
    source readings need no lookup and are scored on all of them.  Test trials are not used.
    With ``bound="quantile"`` the since-reset readings also choose the filter's on-empty
    rule among ``ON_EMPTY_RULES`` (the windowed filter restarts: ``"reset"``)."""

    calib_all = list(sets["calibration"])
    model_trials = list(sets["model"])
    scores = {r: [] for r in READINGS}
    banks = []
    grid, choosable = _bank_grid(noise_scale, bound, quantile_method)
    rules = ON_EMPTY_RULES if bound == "quantile" else ("reset",)
    for cfg in grid:
        bank = fit_bank(model_trials, on_degenerate="skip", min_std=min_std, **cfg)
        F = _source_fractions(bank, model_trials, objects)
        banks.append(bank)
        for window, on_empty in [(None, rule) for rule in rules] + [(w, "reset") for w in WINDOWS]:
            acc = {"lookup": [], "sources": []}
            for p in CONTROLLER_NAMES:
                calib = [t for t in calib_all if t.policy == p]
                res = filter_batch(bank, [t.observations for t in calib], p, registry=ContextRegistry(),
                                   window=window, **({} if on_empty == "reset" else {"on_empty": on_empty}))
                overall = Counter(t.annotations["object"] for t in calib)
                acc["lookup"].append(_lookup_cv(calib, res, objects))
                g = _name_by_sources(F, res, objects, overall)
                acc["sources"].append(_hits(g, calib, _vote(overall, overall, objects)) / len(calib))
            kind = "reset" if window is None else "window"
            if len(banks) - 1 not in choosable:
                continue
            for how in ("lookup", "sources"):
                scores[f"{kind}_{how}"].append((float(np.mean(acc[how])), len(banks) - 1, window, acc[how],
                                                rules.index(on_empty)))
    chosen = {}
    for r in READINGS:
        # best mean accuracy; ties to the simpler configuration (earlier in the grid, shorter window, "reset")
        best = max(scores[r], key=lambda v: (v[0], -v[1], -(v[2] or 0), -v[4]))
        on_empty = rules[best[4]]
        chosen[r] = {"bank": best[1], "window": best[2], "on_empty": on_empty, "calibration_accuracy": best[0],
                     "calibration_accuracy_per_controller": dict(zip(CONTROLLER_NAMES.values(), best[3])),
                     "config": _config_key(grid[best[1]], best[2], on_empty)}
        say(f"calibrated {r}: {chosen[r]['config']} (calibration accuracy {best[0]:.3f})")
    # per bank, the window of the windowed lookup (for a composite over the windowed context on that bank)
    window_of = {}
    for i in choosable:
        best = max((v for v in scores["window_lookup"] if v[1] == i), key=lambda v: (v[0], -v[2]))
        window_of[i] = {"window": best[2], "calibration_accuracy": best[0],
                        "calibration_accuracy_per_controller": dict(zip(CONTROLLER_NAMES.values(), best[3])),
                        "config": _config_key(grid[i], best[2])}
    return chosen, banks, window_of, grid


def reproduce_grasp(*, seed: int = 0, n_model_trials: int = 20, n_calibration: int = 150, n_test: int = 150,
                    params=None, min_std: float = 1e-3, composite: bool = False, n_learning: int = 1500,
                    choices=("tick", "context", "termination", "context-window"), n_eval: int = 300,
                    composite_bank: str = "calibrated", noise_scale: str = "constant", bound: str = "max",
                    quantile_method: str = "linear", composite_learner: str = "q", composite_lambda: float = 0.9,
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
        Also learn which controller to run per context (:func:`grasp_composite_by_choice`,
        the extension) at each choice point of ``choices``, with ``n_learning`` learning
        trials, evaluated on ``n_eval`` trials; adds ``"composite"``
        (``composite["by_choice"][rule]``; ``"context-window"``: the windowed context as the
        state, its window chosen per seed on the calibration trials by the windowed lookup's
        naming accuracy on the composite's bank, ``composite["window_calibration"]``; see
        docs/grasp.md §8).  ``n_learning`` may be a sequence of learning
        scales: ``"composite_by_learning"`` holds each (by its number, as a string) and
        ``"composite"`` the last.  ``composite_bank``: ``"calibrated"`` (default; the bank
        chosen for the since-reset lookup) or ``"baseline"`` (one model per trial, the
        equivalence test alone: the paper's fit, for comparison).
    n_learning : int or sequence of int, default 1500
        Learning trials of the composite (see ``composite``).
    choices : sequence of str
        Choice points of the composite (see ``composite``).
    n_eval : int, default 300
        Evaluation trials of the composite.
    composite_bank : {"calibrated", "baseline"}
        The bank of the composite (see ``composite``).
    composite_learner : {"q", "watkins-lambda", "sarsa-lambda"}, default "q"
        The composite's learner (``learner`` of :func:`grasp_composite_by_choice`): one-step
        SMDP Q-learning (the default) or eligibility traces (docs/grasp.md §14).
    composite_lambda : float, default 0.9
        λ of the traces' learners.
    noise_scale : {"constant", "step", "both"}
        The noise model of the calibrated banks: ``"constant"`` (default) the additive
        noise of the paper's fit, ``"step"`` step-scaled noise (``fit_bank(...,
        noise_scale="step")``) on every configuration of ``BANK_GRID``, ``"both"`` either,
        chosen per reading on the calibration trials like the rest of the grid.  The
        baseline readings stay the paper's fit (constant noise) in every case.
    bound : {"max", "quantile"}
        The noise bound of the calibrated banks: ``"max"`` (default) the largest residual;
        ``"quantile"`` the trimmed bound (``fit_bank(..., bound="quantile",
        bound_quantile=q)``) on every configuration of ``BANK_GRID`` at each ``q`` of
        ``BOUND_QUANTILES``, and for the since-reset readings the filter's ``on_empty``
        rule among ``ON_EMPTY_RULES``, all chosen per reading on the calibration trials
        (docs/grasp.md §10); needs ``noise_scale="constant"``.
    quantile_method : {"linear", "lower"}
        With ``bound="quantile"``: how the trimmed banks read the quantile of the radii
        (``fit_bank(..., quantile_method=...)``; ``"lower"``: an order statistic, never
        the largest radius; docs/grasp.md §13).
    progress : bool
        Progress bars (on a terminal).
    log : callable, optional
        ``log(text)`` for progress lines.

    Returns
    -------
    dict
        The results (see the module notes), JSON-ready.

    Raises
    ------
    ValidationError
        If a count or option is out of range.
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
        raw = list(n_learning) if isinstance(n_learning, (tuple, list)) and n_learning else [n_learning]
        scales: tuple[int, ...] = tuple(V.integer(n, "n_learning", owner, minimum=1) for n in raw)
    if composite and (isinstance(choices, str) or not choices or any(c not in COMPOSITE_RULES for c in choices)
                      or len(set(choices)) != len(choices)):
        raise ValidationError(f"The 'choices' parameter of {owner} must be distinct rules of {COMPOSITE_RULES}; "
                              f"got {choices!r}.")
    composite_learner, composite_lambda = _learner_checks(composite_learner, composite_lambda, owner,
                                                           ("composite_learner", "composite_lambda"))
    if composite_bank not in ("calibrated", "baseline"):
        raise ValidationError(f"The 'composite_bank' parameter of {owner} must be 'calibrated' or 'baseline'; got "
                              f"{composite_bank!r}.")
    if noise_scale not in NOISE_SCALE_OPTIONS:
        raise ValidationError(f"The 'noise_scale' parameter of {owner} must be one of {NOISE_SCALE_OPTIONS}; got "
                              f"{noise_scale!r}.")
    if bound not in BOUND_OPTIONS:
        raise ValidationError(f"The 'bound' parameter of {owner} must be one of {BOUND_OPTIONS}; got {bound!r}.")
    if bound == "quantile" and noise_scale != "constant":
        raise ValidationError(f"The 'bound' parameter of {owner}: bound='quantile' needs noise_scale='constant'; "
                              f"got noise_scale={noise_scale!r}.")
    if quantile_method not in QUANTILE_METHODS:
        raise ValidationError(f"The 'quantile_method' parameter of {owner} must be one of {QUANTILE_METHODS}; got "
                              f"{quantile_method!r}.")
    if quantile_method != "linear" and bound != "quantile":
        raise ValidationError(f"The 'quantile_method' parameter of {owner} applies to bound='quantile'; got "
                              f"quantile_method={quantile_method!r} with bound={bound!r}.")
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

    chosen, banks, window_of, grid = _calibrate(sets, objects, min_std, say, noise_scale, bound, quantile_method)
    say(f"calibrated the bank and the window on the calibration trials [{time.perf_counter() - t0:.1f} s]")
    bank = banks[chosen["reset_lookup"]["bank"]]
    say(f"fitted {len(bank)} models from {len(sets['model'])} trials [{time.perf_counter() - t0:.1f} s]")
    model_trials = list(sets["model"])

    def filtered(b, window, on_empty="reset"):
        out = {}
        registry = ContextRegistry()            # one id space for both sets
        for name in ("calibration", "test"):
            trials = list(sets[name])
            out[name] = filter_batch(b, [t.observations for t in trials], [t.policy for t in trials],
                                     registry=registry, window=window,
                                     **({} if on_empty == "reset" else {"on_empty": on_empty}))
        return out

    res = filtered(bank, None, chosen["reset_lookup"]["on_empty"])
    graph = ContextGraph.from_results(res["calibration"] + res["test"], bank)
    readings = {"baseline_lookup": (banks[0], None, "lookup", "reset"),
                "baseline_sources": (banks[0], None, "sources", "reset")}
    for r in READINGS:
        readings[r] = (banks[chosen[r]["bank"]], chosen[r]["window"], r.split("_")[1], chosen[r]["on_empty"])
    runs = {}
    for b, window, _, on_empty in readings.values():
        key = (id(b), window, on_empty)
        if key not in runs:
            runs[key] = filtered(b, window, on_empty)

    # the combined readings' weight, chosen on the calibration trials alone (mean over both controllers)
    point_cal = {}
    for name, base in POINT_READINGS.items():
        b, window, _, on_empty = readings[base]
        rr = runs[(id(b), window, on_empty)]
        per = {}
        for p, cname in CONTROLLER_NAMES.items():
            calib = [t for t in sets["calibration"] if t.policy == p]
            c_res = [r for t, r in zip(sets["calibration"], rr["calibration"]) if t.policy == p]
            per[cname] = _point_cv(calib, c_res, objects, POINT_WEIGHTS)
        mean = np.mean(list(per.values()), axis=0)
        i = int(np.argmax(mean))            # ties to the smaller weight (the first maximum)
        point_cal[name] = {"base": base, "weight": POINT_WEIGHTS[i], "calibration_accuracy": float(mean[i]),
                           "calibration_accuracy_by_weight": {str(w): float(a) for w, a in zip(POINT_WEIGHTS, mean)},
                           "calibration_accuracy_per_controller": {c: float(v[i]) for c, v in per.items()},
                           "k_nn": POINT_KNN, "config": chosen[base]["config"]}
        say(f"calibrated {name}: weight {POINT_WEIGHTS[i]} of the context's lookup against the final point's "
            f"{POINT_KNN}-NN on {base}'s bank (calibration accuracy {mean[i]:.3f}; 5-NN alone {mean[0]:.3f})")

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
            "model_segments": _units(model_tr, grid[_index_of(banks, bank)], min_std),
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
            "object_naming": {},
            "catch_all": {},
        }
        overall = Counter(t.annotations["object"] for t in calib)
        fallback = _vote(overall, overall, objects)
        for name, (b, window, how, on_empty) in readings.items():
            rr = runs[(id(b), window, on_empty)]
            c_res = [r for t, r in zip(sets["calibration"], rr["calibration"]) if t.policy == p]
            t_res = [r for t, r in zip(sets["test"], rr["test"]) if t.policy == p]
            if how == "lookup":
                g, _ = _name_by_context(calib, c_res, t_res, objects, overall, -1)
            else:
                g = _name_by_sources(_source_fractions(b, model_trials, objects), t_res, objects, overall)
            correct = _correct(g, test, fallback)
            h = int(sum(correct))
            cfg = grid[_index_of(banks, b)]
            controllers[cname]["object_naming"][name] = {
                "accuracy": h / len(test), "ci95": wilson_interval(h, len(test)), "n_trials": len(test),
                "config": _config_key(cfg, window, on_empty), "models": len(b.indices(p)),
                "correct": correct, "filter": _filter_stats(t_res)}
            if name in ("baseline_lookup", "reset_lookup", "window_lookup"):
                controllers[cname]["catch_all"][name.split("_")[0]] = {**_catch_all(b, p, t_res),
                                                                       "config": _config_key(cfg, window, on_empty)}
        for name, pc in point_cal.items():
            b, window, _, on_empty = readings[pc["base"]]
            rr = runs[(id(b), window, on_empty)]
            c_res = [r for t, r in zip(sets["calibration"], rr["calibration"]) if t.policy == p]
            t_res = [r for t, r in zip(sets["test"], rr["test"]) if t.policy == p]
            g = _name_by_context_and_point(calib, c_res, test, t_res, objects, overall, (pc["weight"],))
            correct = _correct(g[pc["weight"]], test, fallback)
            h = int(sum(correct))
            controllers[cname]["object_naming"][name] = {
                "accuracy": h / len(test), "ci95": wilson_interval(h, len(test)), "n_trials": len(test),
                "config": {**pc["config"], "point_weight": pc["weight"], "k_nn": POINT_KNN},
                "models": len(b.indices(p)), "correct": correct, "filter": _filter_stats(t_res)}
        say(f"{cname}: {controllers[cname]['models']} models, {controllers[cname]['context_sets']} context sets")
    comp, by_learning = None, None
    if composite:
        by_learning = {}
        comp_index = _index_of(banks, bank) if composite_bank == "calibrated" else 0
        comp_window = window_of[comp_index]
        if "context-window" in choices:
            say(f"composite over the windowed context: window {comp_window['window']} (windowed lookup on the "
                f"composite's bank, calibration accuracy {comp_window['calibration_accuracy']:.3f})")
        for n in scales:
            comp = grasp_composite_by_choice(banks[comp_index], params, seed=seed, n_learning=n, n_eval=n_eval,
                                             choices=choices, progress=progress, log=log,
                                             learner=composite_learner, lam=composite_lambda,
                                             window=comp_window["window"] if "context-window" in choices else None,
                                             on_empty=chosen["reset_lookup"]["on_empty"]
                                             if composite_bank == "calibrated" else "reset")
            comp["bank"] = composite_bank
            comp["bank_config"] = _config_key(grid[comp_index], None, comp["settings"]["on_empty"])
            if "context-window" in choices:
                comp["window_calibration"] = {**comp_window, "chosen_on": "calibration trials: windowed lookup "
                                              "naming accuracy (two-fold cross-validation), on the composite's bank"}
            by_learning[str(n)] = comp
            # the learner named unless it is the default one-step Q-learning (review 16 #4: logs of different
            # learners read the same)
            who = "" if composite_learner == "q" else f", learner={composite_learner} (lambda {comp['settings']['lam']})"
            for rule, v in comp["by_choice"].items():
                say(f"composite ({n} learning trials{who}), choice={rule}: {v['performance']['mean']:.3f} (best "
                    f"controller {comp['best_controller']} {comp['policies'][comp['best_controller']]['mean']:.3f}, "
                    f"gain {100 * v['gain']:+.1f}%) [{time.perf_counter() - t0:.1f} s]")
    return {
        "experiment": "grasp",
        "seed": seed,
        "settings": {"n_model_trials": n_model_trials, "n_calibration": n_calibration, "n_test": n_test,
                     "min_std": min_std, "noise_scale": noise_scale, "bound": bound,
                     "quantile_method": quantile_method,
                     "params": {k: (list(v) if isinstance(v, tuple) else v)
                                for k, v in params.__dict__.items()}},
        "n_models": len(bank),
        "bank_config": _config_key(grid[_index_of(banks, bank)], None),
        "calibration": {r: {k: v for k, v in c.items() if k != "bank"} for r, c in chosen.items()},
        "point_calibration": point_cal,
        "controllers": controllers,
        "composite": comp,
        "composite_by_learning": by_learning,
        "seconds": time.perf_counter() - t0,
        "_bank": bank, "_graph": graph, "_trials": sets,
    }


def grasp_table(result: dict) -> str:
    """The table of one grasp result.

    Parameters
    ----------
    result : dict
        A result of :func:`reproduce_grasp`.

    Returns
    -------
    str
        The table.
    """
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

        def acc(key, oi=oi):
            a = oi[key]
            return f"{a['accuracy']:.2f} [{a['ci95'][0]:.2f}, {a['ci95'][1]:.2f}]"

        rows.append(f"{name:<10} {c['models']:>6} {c['context_sets']:>8} {c['explained_trials']:>9.2f} "
                    f"{c['mean_probes']:>6.1f} {p['mean']:>6.3f} [{p['ci95'][0]:.3f}, {p['ci95'][1]:.3f}]   "
                    f"{acc('context')} | {acc('majority')} | {acc('final_point_knn')} | "
                    f"{acc('context_and_final_point')}")
    rows.append("object from the context after 0/1/2/4/8 probes: " + "; ".join(
        f"{name} " + " / ".join(f"{v['accuracy']:.2f}" for v in c["object_from_context_after_probes"].values())
        for name, c in result["controllers"].items()))
    rows.append("object naming on the test trials (bank and window chosen on calibration trials): " + "; ".join(
        f"{name} " + ", ".join(f"{r} {v['accuracy']:.2f}" for r, v in c["object_naming"].items())
        for name, c in result["controllers"].items()))
    rows.append("largest share of final context sets held by one model (baseline -> since-reset -> windowed): "
                + "; ".join(f"{name} " + " -> ".join(f"{v['max_share_of_final_sets']:.2f}"
                                                      for v in c["catch_all"].values())
                            for name, c in result["controllers"].items()))
    for n, comp in (result.get("composite_by_learning") or {}).items():
        pol = comp["policies"]
        best = comp["best_controller"]
        parts = [f"{name} {v['mean']:.3f}" for name, v in pol.items()]
        for rule, v in comp["by_choice"].items():
            d = v["paired_difference"]
            parts.append(f"choice={rule} {v['performance']['mean']:.3f} ({100 * v['gain']:+.1f}%, paired "
                         f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}])")
        for name, v in comp["references"].items():
            d = v["paired_difference"]
            parts.append(f"{name} {100 * v['gain']:+.1f}% (paired [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}])")
        learner = comp["settings"].get("learner", "q")
        who = "" if learner == "q" else f", learner {learner} (lambda {comp['settings']['lam']})"
        rows.append(f"extension — which controller per context ({n} learning trials{who}, "
                    f"{comp['settings']['n_eval']} evaluation trials; gains against {best}): " + "; ".join(parts))
    rows.append("performance per object: " + "; ".join(
        f"{name} " + ", ".join(f"{o} {v['mean']:.2f}" for o, v in c["performance_per_object"].items())
        for name, c in result["controllers"].items()))
    return "\n".join(rows)


def write_grasp_figures(result: dict, folder) -> list:
    """Phase portraits of both controllers' banks and the context graph, as PNG (and the graph as DOT).

    Parameters
    ----------
    result : dict
        A result of :func:`reproduce_grasp`.
    folder : str or os.PathLike
        Where the files go.

    Returns
    -------
    list
        The paths written.
    """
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
    """Across seeds, per controller: mean and standard deviation of the headline numbers.

    Parameters
    ----------
    results : list of dict
        Results of :func:`reproduce_grasp`, one per seed.

    Returns
    -------
    dict
        Per name, per number: ``mean`` and ``std`` across seeds.
    """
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
        for reading in results[0]["controllers"][name]["object_naming"]:
            vals[f"naming_{reading}"] = [r["controllers"][name]["object_naming"][reading]["accuracy"] for r in results]
        for kind in results[0]["controllers"][name]["catch_all"]:
            vals[f"catch_all_{kind}"] = [r["controllers"][name]["catch_all"][kind]["max_share_of_final_sets"]
                                         for r in results]
        if results[0].get("composite"):
            vals["extension_performance"] = [r["composite"]["policies"][name]["mean"] for r in results]
        out[name] = {k: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                         "values": [float(x) for x in v]} for k, v in vals.items()}
    for n in (results[0].get("composite_by_learning") or {}):
        comps = [r["composite_by_learning"][n] for r in results]
        vals = {}
        for rule in comps[0]["by_choice"]:
            vals[f"gain_{rule}"] = [c["by_choice"][rule]["gain"] for c in comps]
            vals[f"paired_mean_{rule}"] = [c["by_choice"][rule]["paired_difference"]["mean"] for c in comps]
            vals[f"seeds_paired_interval_above_0_{rule}"] = [float(c["by_choice"][rule]["gain_ci_above"])
                                                             for c in comps]
        for ref in comps[0]["references"]:
            vals[f"gain_{ref}"] = [c["references"][ref]["gain"] for c in comps]
            vals[f"seeds_paired_interval_above_0_{ref}"] = [float(c["references"][ref]["gain_ci_above"])
                                                            for c in comps]
        out[f"extension_{n}"] = {k: {"mean": float(np.mean(v)),
                                     "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                                     "values": [float(x) for x in v]} for k, v in vals.items()}
    return out
