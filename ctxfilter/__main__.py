"""Command line: ``python -m ctxfilter <command>`` (or the ``ctxfilter`` console script).

Commands
--------
demo
    Sample trials of both controllers of the synthetic Figure-1 system, fit a bank
    from them (one model per trial, equivalent models merged), filter held-out trials
    with the fitted bank, print how many models and context sets it found, the context
    diagram of each controller and how often the final context set is exactly the model
    of the true mode, and write a phase portrait
    (``phase_portrait.png``) and the context graph (``context_graph.png``,
    ``context_graph.dot``) to ``--out``.

Further commands (e.g. ``reproduce`` for the paper's experiments) plug in through
:data:`COMMANDS`: a name mapped to ``(help text, add_arguments, run)``.
"""

from __future__ import annotations

import argparse
import os
import stat
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .bank import ModelBank
from .filter import filter_batch
from .fitting import fit_bank
from ._files import write_json
from ._optional import require
from .graph import ContextGraph
from .plotting import plot_phase_portraits
from .sampling import explained_fraction, sample_behavior
from .systems import figure1

__all__ = ["main", "build_parser", "COMMANDS"]


# ----------------------------------------------------------------------------- demo

def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=_nonneg_int, default=0, help="root seed of the behavior sampling (default: 0)")
    p.add_argument("--trials", type=_positive_int, default=200, metavar="N",
                   help="trials per controller (default: 200)")
    p.add_argument("--out", type=Path, default=Path("ctxfilter-demo"), metavar="DIR",
                   help="folder for the figures and the DOT file (default: ./ctxfilter-demo)")
    p.add_argument("--show-trials", type=_nonneg_int, default=8, metavar="K",
                   help="trajectories per controller drawn in the phase portrait (default: 8)")


def _run_demo(args, out=None) -> int:
    out = out or sys.stdout
    if not _outputs_writable("demo", folder=args.out):
        return 2

    def say(text=""):
        print(text, file=out)

    t0 = time.perf_counter()
    system = figure1()
    truth = system.bank
    say(f"ctxfilter demo: synthetic Figure-1 system, seed {args.seed}, {args.trials} trials per controller")
    say(f"ground truth: {truth!r}")

    # 1. behavior sampling and 2. model derivation: the bank comes from the trials, not the truth
    train = sample_behavior(system, None, args.trials, seed=args.seed, progress=True)
    fitted = fit_bank(train, on_degenerate="skip")
    used = sum(len(s) for s in fitted.sources or ())
    # name each fitted model after the true mode most of its trials came from (evaluation only)
    names, lines = [], []
    for k, src in enumerate(fitted.sources or ()):
        modes = Counter(train[i].annotations["mode"] for i in src)
        mode, n = modes.most_common(1)[0]
        names.append(f"{mode}'")
        lines.append(f"  model {k} (policy {fitted.models[k].policy}): {len(src)} trials, {n} of mode {mode}"
                     + ("" if n == len(src) else f" (others: {dict(modes - Counter({mode: n}))})"))
    bank = ModelBank([m.with_policy(m.policy, names[k]) for k, m in enumerate(fitted.models)], fitted.priors,
                     sources=fitted.sources)
    say(f"fitted from {len(train)} sampled trials ({len(train) - used} too short to fit alone, left out): "
        f"{len(bank)} models — " + ", ".join(f"policy {p}: {len(bank.indices(p))} (truth {len(truth.indices(p))})"
                                             for p in system.policies))
    for line in lines:
        say(line)

    # 3. state inference on held-out trials with the fitted bank
    test = sample_behavior(system, None, args.trials, seed=args.seed, first_trial=args.trials, progress=False)
    trials = list(test)
    results = filter_batch(bank, [t.observations for t in trials], [t.policy for t in trials])
    cov = explained_fraction(bank, test)
    graph = ContextGraph(results, bank)
    say()
    say(f"held-out trials explained by the fitted bank: {cov.trials:.1%} of trials, {cov.observations:.1%} of "
        "observations")
    say("context diagram per controller (context set -> successors ×count):")
    say(graph.summary())
    say()
    for p in system.policies:
        name = system.names.get(p, f"policy {p}")
        pairs = [(t, r) for t, r in zip(trials, results) if t.policy == p]
        exact = sum(r.context_sets[int(r.context_ids[-1])] == frozenset(
            k for k in bank.indices(p) if bank.labels[k] == t.annotations["mode"] + "'") for t, r in pairs)
        steps = np.mean([len(t) for t, _ in pairs]) if pairs else 0.0
        say(f"policy {p} ({name}): {graph.n_contexts(p)} context sets over {len(bank.indices(p))} models; "
            f"final context set == {{model of the true mode}} in {exact}/{len(pairs)} trials "
            f"({exact / max(len(pairs), 1):.1%}); mean trial length {steps:.1f} observations")

    paths = _write_demo_files(args.out, bank, trials, graph, args.show_trials, system)
    say()
    for path in paths:
        say(f"wrote {path}")
    say(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _write_demo_files(folder: Path, bank, trials, graph, show_trials, system):
    Figure = require("matplotlib.figure", "the demo's figures").Figure

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pols = list(system.policies)

    fig = Figure(figsize=(5.6 * len(pols), 4.8), layout="constrained")
    axes = fig.subplots(1, len(pols), squeeze=False)[0]
    plot_phase_portraits(bank, trials, pols, axes=list(axes), max_trials=show_trials)
    for a, p in zip(axes, pols):
        name = system.names.get(p)
        a.set_title(f"policy {p}" + (f" ({name})" if name else "") + f": {len(bank.indices(p))} modes, "
                    f"{min(show_trials, sum(t.policy == p for t in trials))} trials", fontsize=10)
    fig.suptitle("Phase portraits: model domains (overlaps darker) and trajectories coloured by true mode",
                 fontsize=11)
    png1 = folder / "phase_portrait.png"
    fig.savefig(png1, dpi=130)

    fig = Figure(figsize=(6.0 * len(pols), 5.0), layout="constrained")
    axes = fig.subplots(1, len(pols), squeeze=False)[0]
    graph.plot(ax=axes[0] if len(pols) == 1 else list(axes))
    fig.suptitle("Context graphs (attractors highlighted)", fontsize=11)
    png2 = folder / "context_graph.png"
    fig.savefig(png2, dpi=130)

    dot = folder / "context_graph.dot"
    dot.write_text(graph.to_dot(), encoding="utf-8")
    return [png1.resolve(), png2.resolve(), dot.resolve()]


# ----------------------------------------------------------------------------- plumbing

def _probe_folder(folder: Path) -> str | None:
    """Create ``folder`` if needed and write (then remove) a probe file in it; the reason it failed, or None."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".ctxfilter-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _outputs_writable(command: str, *, folder=None, json_path=None) -> bool:
    """Check ``--out`` / ``--json`` before any work, so a long run never ends in a lost result.

    Prints a usage error (to stderr) and returns False when one cannot be written.
    """
    problems = []
    if folder is not None:
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            problems.append(f"--out {folder}: exists and is not a folder")
        else:
            why = _probe_folder(folder)
            if why:
                problems.append(f"--out {folder}: cannot write there ({why})")
    if json_path is not None:
        path = Path(json_path)
        if path.is_dir():
            problems.append(f"--json {path}: is a folder; give a file name")
        else:
            why = _probe_folder(path.resolve().parent)
            if why:
                problems.append(f"--json {path}: cannot write its folder ({why})")
            elif path.exists() and not os.stat(path).st_mode & stat.S_IWUSR:
                problems.append(f"--json {path}: is a read-only file")
    for text in problems:
        print(f"ctxfilter {command}: error: {text}", file=sys.stderr)
    return not problems


def _int_at_least(text: str, least: int, what: str) -> int:
    """One wording for every integer rule: "must be <what> (an integer >= <least>); got '<text>'"."""
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or v < least:
        raise argparse.ArgumentTypeError(f"must be {what} (an integer >= {least}); got {text!r}")
    return v


def _at_least_two(text: str) -> int:
    return _int_at_least(text, 2, "at least 2")


def _positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def _nonneg_int(text: str) -> int:
    return _int_at_least(text, 0, "a non-negative integer")


def _unit_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1]; got {text!r}")
    return v


#: ``ctxfilter.experiments.grasp.COMPOSITE_LEARNERS`` (spelled out: building the parser imports no experiment)
_COMPOSITE_LEARNERS = ("q", "watkins-lambda", "sarsa-lambda")


def _rules(text: str) -> tuple:
    from .experiments.grasp import COMPOSITE_RULES

    rules = tuple(r.strip() for r in text.split(",") if r.strip())
    bad = [r for r in rules if r not in COMPOSITE_RULES]
    if not rules or bad or len(set(rules)) != len(rules):
        raise argparse.ArgumentTypeError(f"expected distinct rules among {', '.join(COMPOSITE_RULES)}, comma-"
                                         f"separated; got {text!r}")
    return rules


#: name -> (help, add_arguments(parser), run(args) -> exit code)
# ----------------------------------------------------------------------------- reproduce

_EXPERIMENTS = {"foraging": "the frog foraging world (§4.1-4.2): components, diagnostics, composites, table",
                "grasp": "the planar tactile grasp world (§4.3): banks, context naming, the composite"}
#: options of one experiment only; the others apply to both (``_reproduce_options``)
_FORAGING_ONLY = {"--world", "--diagnose", "--preset", "--component-runs", "--component-episodes"}
_GRASP_ONLY = {"--composite", "--composite-bank", "--noise-scale", "--bound", "--composite-choices",
               "--composite-learner", "--composite-lambda"}


class _Options:
    """Records ``add_argument`` calls, so that each experiment's parser gets every option (the other
    experiment's hidden from its ``--help``, still parsed: using one gives ``_applicable``'s clear error)."""

    def __init__(self):
        self.calls: list[tuple[tuple, dict]] = []

    def add_argument(self, *flags, **kwargs):
        self.calls.append((flags, kwargs))


def _reproduce_arguments(p: argparse.ArgumentParser) -> None:
    opts = _Options()
    _reproduce_options(opts)
    sub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    for name, text in _EXPERIMENTS.items():
        q = sub.add_parser(name, help=text, description=f"Reproduce {text}.")
        other = _GRASP_ONLY if name == "foraging" else _FORAGING_ONLY
        for flags, kwargs in opts.calls:
            if other & set(flags):
                kwargs = {**kwargs, "help": argparse.SUPPRESS}
            elif isinstance(kwargs.get("help"), dict):          # a shared option, described per experiment
                kwargs = {**kwargs, "help": kwargs["help"][name]}
            q.add_argument(*flags, **kwargs)


def _reproduce_options(p) -> None:
    p.add_argument("--world", choices=["static", "dynamic"], default=None,
                   help="foraging world (default: static)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="root seed (default: 0)")
    p.add_argument("--out", type=Path, default=Path("ctxfilter-reproduce"), metavar="DIR",
                   help="folder for the figures (default: ./ctxfilter-reproduce)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the results as JSON")
    p.add_argument("--full", action="store_true",
                   help="paper scale: more learning trials, several seeds, and the spread across seeds")
    p.add_argument("--seeds", type=_positive_int, default=None, metavar="K", help="seeds with --full (default: 5)")
    p.add_argument("--n-test", type=_at_least_two, default=None, metavar="N",
                   help={"foraging": "test trials per policy, at least 2 (default: 1000)",
                         "grasp": "test trials per controller, at least 2 (default: 150)"})
    p.add_argument("--n-calibration", type=_positive_int, default=None, metavar="N",
                   help={"grasp": "trials per controller that map final contexts to objects and choose the "
                                  "calibrated bank (default: 150)",
                         "foraging": "calibration trials that select the components and carry the diagnostics "
                                     "(default: 500)"})
    p.add_argument("--composite", action="store_true",
                   help="grasp: also learn which controller to run per context (the paper's future work)")
    p.add_argument("--composite-bank", choices=["calibrated", "baseline"], default=None,
                   help="grasp --composite: the calibrated bank (default) or the baseline one-model-per-trial bank")
    p.add_argument("--noise-scale", choices=["constant", "step", "both"], default=None,
                   help="grasp: noise model of the calibrated banks: constant (default, the paper's additive noise), "
                        "step (step-scaled noise, fit_bank(noise_scale='step')) or both (chosen on the calibration "
                        "trials)")
    p.add_argument("--bound", choices=["max", "quantile"], default=None,
                   help="grasp: noise bound of the calibrated banks: max (default, the largest residual) or quantile "
                        "(the trimmed bound, fit_bank(bound='quantile'); the quantile and the filter's on-empty rule "
                        "chosen on the calibration trials, docs/grasp.md section 10)")
    p.add_argument("--composite-choices", type=_rules, default=None, metavar="RULES",
                   help="grasp --composite: comma-separated rules among tick, context, termination, context-window "
                        "(the windowed context as the state, its window chosen on the calibration trials; "
                        "default: all four)")
    p.add_argument("--composite-learner", choices=list(_COMPOSITE_LEARNERS), default=None,
                   help="grasp --composite: the learner — q (default, one-step SMDP Q-learning), watkins-lambda "
                        "(Watkins's Q(lambda)) or sarsa-lambda (Sarsa(lambda)), replacing traces (docs/grasp.md "
                        "section 14)")
    p.add_argument("--composite-lambda", type=_unit_float, default=None, metavar="LAMBDA",
                   help="grasp --composite-learner watkins-lambda / sarsa-lambda: the traces' decay in [0, 1] "
                        "(default: 0.9)")
    p.add_argument("--n-learning", type=_positive_int, default=None, metavar="N",
                   help={"foraging": "learning trials of each composite (default: 3000, 10000 with --full)",
                         "grasp": "with --composite: learning trials of each composite (default: 1500; 1500 and "
                                  "6000 with --full)"})
    p.add_argument("--model-trials", type=_positive_int, default=None, metavar="N",
                   help={"foraging": "trials per controller behind the bank (default: the paper's 4 static / 3 "
                                     "dynamic)",
                         "grasp": "trials per controller behind the bank, at least 2 (default: 20)"})
    p.add_argument("--component-episodes", type=_positive_int, default=None, metavar="N",
                   help="training episodes of each component policy (default: 50000)")
    p.add_argument("--diagnose", action="store_true",
                   help="foraging: the go/no-go diagnostics (selectors, information, filter statistics) are now "
                        "always computed and printed first; the flag is kept for compatibility")
    p.add_argument("--preset", choices=["calibrated", "v1"], default=None,
                   help="foraging world: 'calibrated' (default; pond side calibrated to the paper's component "
                        "figures, docs/foraging_protocol.md) or 'v1' (the first reconstruction)")
    p.add_argument("--component-runs", type=_at_least_two, default=None, metavar="N",
                   help="foraging: learning runs per learner from which the components are selected (default: 24)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _each_seed(args, seeds, run, table, write_figures, say) -> list:
    """``run(seed)`` for every seed, printing its table and writing its figures (a folder per seed with --full)."""
    results = []
    for s in seeds:
        res = run(s)
        results.append(res)
        say(table(res))
        for path in write_figures(res, Path(args.out) / f"seed{s}" if args.full else args.out):
            say(f"wrote {Path(path).resolve()}")
        say()
    return results


def _run_reproduce(args, out=None) -> int:
    from .experiments.foraging import reproduce_foraging, spread, table, write_foraging_figures

    out = out or sys.stdout

    def say(text=""):
        print(text, file=out, flush=True)

    if not _applicable(args):
        return 2
    if not _outputs_writable(f"reproduce {args.experiment}", folder=args.out, json_path=args.json):
        return 2
    if args.experiment == "grasp":
        return _run_reproduce_grasp(args, say)
    args.world = args.world or "static"
    args.component_episodes = args.component_episodes or 50000
    args.preset = args.preset or "calibrated"
    args.component_runs = args.component_runs or 24
    args.n_test = args.n_test or 1000

    n_learning = args.n_learning or (10000 if args.full else 3000)
    seeds = [args.seed + i for i in range(args.seeds or 5)] if args.full else [args.seed]

    def one(s):
        say(f"reproducing the foraging experiment, {args.world} world ({args.preset}), seed {s} "
            f"({n_learning} learning trials per composite, {args.n_test} test trials per policy)")
        return reproduce_foraging(args.world, seed=s, n_test=args.n_test, n_learning=n_learning,
                                  eval_every=max(n_learning // 6, 1), component_episodes=args.component_episodes,
                                  n_model_trials=args.model_trials, diagnose=True, preset=args.preset,
                                  n_component_runs=args.component_runs, n_calibration=args.n_calibration or 500,
                                  n_eval=min(200, args.n_test), progress=not args.no_progress, log=say)

    def policy_table(res):      # the diagnostics were printed first, as they were measured
        return table(res, diagnostics=False)

    results = _each_seed(args, seeds, one, policy_table, write_foraging_figures, say)
    payload = dict(results[0]) if not args.full else {"world": args.world, "runs": results, **{
        k: results[0][k] for k in ("components", "composite")}}
    if args.full:
        sp = spread(results)
        payload["spread"] = sp
        # the headline entries of the first seed stay at the top level for tools that read one run
        payload["policies"] = results[0]["policies"]
        payload["gain"] = results[0]["gain"]
        pd = sp["paired_difference"]
        payload["paired_difference"] = results[0]["paired_difference"]
        payload["diagnostics"] = results[0]["diagnostics"]
        say(f"across {len(results)} seeds: " + "; ".join(
            f"{n} {v['mean_of_means']:.3f} ± {v['std_of_means']:.3f}" for n, v in sp.items()
            if n not in ("gain", "paired_difference", "std_smaller"))
            + f"; gain {100 * sp['gain']['mean']:+.1f}% ± {100 * sp['gain']['std']:.1f}%"
            + f"; paired difference {pd['mean']:+.3f} [{pd['ci95'][0]:+.3f}, {pd['ci95'][1]:+.3f}] (t interval of "
              f"the seeds' means; above 0 in {pd['seeds_above_zero']} of {len(results)} seeds)"
            + f"; std smaller in {sp['std_smaller']['seeds']} of {len(results)} seeds")
    if args.json is not None:
        write_json(payload, args.json)
        say(f"wrote {Path(args.json).resolve()}")
    return 0


def _applicable(args) -> bool:
    """Options of the other experiment are usage errors (never silently ignored), before any work."""
    if args.experiment == "grasp":
        wrong = [flag for flag, given in (("--world", args.world is not None), ("--diagnose", args.diagnose),
                                          ("--component-episodes", args.component_episodes is not None),
                                          ("--preset", args.preset is not None),
                                          ("--component-runs", args.component_runs is not None)) if given]
        other = "foraging"
    else:
        wrong = [flag for flag, given in (("--composite", args.composite),
                                          ("--composite-bank", args.composite_bank is not None),
                                          ("--noise-scale", args.noise_scale is not None),
                                          ("--bound", args.bound is not None),
                                          ("--composite-choices", args.composite_choices is not None),
                                          ("--composite-learner", args.composite_learner is not None),
                                          ("--composite-lambda", args.composite_lambda is not None)) if given]
        other = "grasp"
    if wrong:
        print(f"ctxfilter reproduce {args.experiment}: error: {', '.join(wrong)} "
              f"{'applies' if len(wrong) == 1 else 'apply'} to the {other} experiment only", file=sys.stderr)
        return False
    # options that only mean something beside another one are usage errors without it, not silently ignored
    needs = [("--seeds", args.seeds is not None, "--full", args.full)]
    if args.experiment == "grasp":
        needs += [(flag, given, "--composite", args.composite) for flag, given in (
            ("--composite-bank", args.composite_bank is not None),
            ("--composite-choices", args.composite_choices is not None),
            ("--composite-learner", args.composite_learner is not None),
            ("--n-learning", args.n_learning is not None))]
        needs.append(("--composite-lambda", args.composite_lambda is not None,
                      "--composite-learner watkins-lambda or sarsa-lambda",
                      args.composite_learner in ("watkins-lambda", "sarsa-lambda")))
    lonely = [(flag, need) for flag, given, need, present in needs if given and not present]
    if lonely:
        print(f"ctxfilter reproduce {args.experiment}: error: " + "; ".join(f"{flag} applies with {need} only"
                                                                           for flag, need in lonely), file=sys.stderr)
        return False
    if args.experiment == "grasp" and args.bound == "quantile" and args.noise_scale not in (None, "constant"):
        print("ctxfilter reproduce grasp: error: --bound quantile needs --noise-scale constant (the trimmed bound is "
              f"not combined with step-scaled noise); got --noise-scale {args.noise_scale}", file=sys.stderr)
        return False
    if args.experiment == "grasp" and args.model_trials is not None and args.model_trials < 2:
        print("ctxfilter reproduce grasp: error: --model-trials must be at least 2 (a bank needs trials to merge "
              f"and fit); got {args.model_trials}", file=sys.stderr)
        return False
    return True


def _run_reproduce_grasp(args, say) -> int:
    from .experiments.grasp import grasp_spread, grasp_table, reproduce_grasp, write_grasp_figures

    seeds = [args.seed + i for i in range(args.seeds or 5)] if args.full else [args.seed]
    n_model = args.model_trials or 20
    args.n_calibration = args.n_calibration or 150
    n_test = args.n_test or 150

    def one(s):
        say(f"reproducing the grasp experiment, seed {s} ({n_model} model trials, {args.n_calibration} calibration "
            f"and {n_test} test trials per controller)")
        return reproduce_grasp(seed=s, n_model_trials=n_model, n_calibration=args.n_calibration, n_test=n_test,
                               composite=args.composite, composite_bank=args.composite_bank or "calibrated",
                               noise_scale=args.noise_scale or "constant", bound=args.bound or "max",
                               composite_learner=args.composite_learner or "q",
                               composite_lambda=0.9 if args.composite_lambda is None else args.composite_lambda,
                               **({"choices": args.composite_choices} if args.composite_choices else {}),
                               n_learning=args.n_learning or ((1500, 6000) if args.full else 1500),
                               progress=not args.no_progress, log=say)

    results = _each_seed(args, seeds, one, grasp_table, write_grasp_figures, say)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
    payload: dict[str, Any] = public[0] if not args.full else {"experiment": "grasp", "runs": public, "spread": grasp_spread(results)}
    if args.full:
        for name, v in payload["spread"].items():
            say(f"across {len(results)} seeds, {name}: " + "; ".join(
                f"{k} {x['mean']:.3f} ± {x['std']:.3f}" for k, x in v.items()))
    if args.json is not None:
        write_json(payload, args.json)
        say(f"wrote {Path(args.json).resolve()}")
    return 0


COMMANDS = {
    "demo": ("filter trials of the synthetic Figure-1 system and draw its context graph", _demo_arguments,
             _run_demo),
    "reproduce": ("reproduce an experiment of the paper (foraging §4.1-4.2, grasp §4.3)", _reproduce_arguments,
                  _run_reproduce),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ctxfilter",
        description="Context sets from dynamic control models (Coelho & Grupen, 1998).")
    parser.add_argument("--version", action="version", version=f"ctxfilter {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, add_args, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def _options_before_experiment(items: list[str]) -> bool:
    """``reproduce --seed 1 grasp`` (the order before the experiments became sub-commands): a usage error with
    the order to use, instead of argparse's "invalid choice: '1'" (review 13 #7).  True when reported."""
    if len(items) < 2 or items[0] != "reproduce" or not items[1].startswith("-") or items[1] in ("-h", "--help"):
        return False
    names = [a for a in items[2:] if a in _EXPERIMENTS]
    if not names:
        return False
    rest = [a for a in items[1:] if a != names[0]]
    print(f"ctxfilter reproduce: error: options go after the experiment: ctxfilter reproduce {names[0]} "
          f"{' '.join(rest)}", file=sys.stderr)
    return True


def main(argv=None) -> int:
    """Entry point; returns the exit code (0 success, 2 usage error).

    ``argv``: the arguments without the program name (default ``sys.argv[1:]``);
    path-like items are accepted.  ``--help`` / ``--version`` return 0 instead of exiting.
    """
    parser = build_parser()
    items = sys.argv[1:] if argv is None else [os.fspath(a) for a in argv]
    if _options_before_experiment(items):
        return 2
    try:
        args = parser.parse_args(items)
    except SystemExit as exc:   # argparse exits on --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
