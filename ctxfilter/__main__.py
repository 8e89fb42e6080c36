"""Command line: ``python -m ctxfilter <command>`` (or the ``ctxfilter`` console script).

Commands
--------
demo
    Sample trials of both controllers of the synthetic Figure-1 system, filter them
    with the ground-truth bank, print the context diagram of each controller and how
    often the final context set is exactly the true model, and write a phase portrait
    (``phase_portrait.png``) and the context graph (``context_graph.png``,
    ``context_graph.dot``) to ``--out``.

Further commands (e.g. ``reproduce`` for the paper's experiments) plug in through
:data:`COMMANDS`: a name mapped to ``(help text, add_arguments, run)``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

__all__ = ["main", "build_parser", "COMMANDS"]


# ----------------------------------------------------------------------------- demo

def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of numpy.random.default_rng (default: 0)")
    p.add_argument("--trials", type=_positive_int, default=200, metavar="N",
                   help="trials per controller (default: 200)")
    p.add_argument("--out", type=Path, default=Path("ctxfilter-demo"), metavar="DIR",
                   help="folder for the figures and the DOT file (default: ./ctxfilter-demo)")
    p.add_argument("--show-trials", type=_nonneg_int, default=8, metavar="K",
                   help="trajectories per controller drawn in the phase portrait (default: 8)")


def _run_demo(args, out=None) -> int:
    import numpy as np

    from .filter import filter_batch
    from .graph import ContextGraph
    from .systems import figure1

    out = out or sys.stdout

    def say(text=""):
        print(text, file=out)

    t0 = time.perf_counter()
    system = figure1()
    bank = system.bank
    rng = np.random.default_rng(args.seed)
    say(f"ctxfilter demo: synthetic Figure-1 system, seed {args.seed}, {args.trials} trials per controller")
    say(f"bank: {bank!r}")
    trials = []
    for p in system.policies:
        trials.extend(system.sample_trials(p, args.trials, rng))
    results = filter_batch(bank, [t.observations for t in trials], [t.policy for t in trials])
    graph = ContextGraph(results, bank)
    say()
    say("context diagram per controller (context set -> successors ×count):")
    say(graph.summary())
    say()
    for p in system.policies:
        name = system.names.get(p, f"policy {p}")
        pairs = [(t, r) for t, r in zip(trials, results) if t.policy == p]
        exact = sum(r.context_sets[int(r.context_ids[-1])] == frozenset({t.annotations["model"]}) for t, r in pairs)
        steps = np.mean([len(t) for t, _ in pairs]) if pairs else 0.0
        say(f"policy {p} ({name}): {graph.n_contexts(p)} context sets over {len(bank.indices(p))} models; "
            f"final context set == {{true model}} in {exact}/{len(pairs)} trials ({exact / max(len(pairs), 1):.1%}); "
            f"mean trial length {steps:.1f} observations")

    paths = _write_demo_files(args.out, bank, trials, graph, args.show_trials, system)
    say()
    for path in paths:
        say(f"wrote {path}")
    say(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _write_demo_files(folder: Path, bank, trials, graph, show_trials, system):
    from matplotlib.figure import Figure

    from .plotting import plot_phase_portraits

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

def _positive_int(text: str) -> int:
    v = _nonneg_int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer; got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer; got {text!r}")
    return v


#: name -> (help, add_arguments(parser), run(args) -> exit code)
COMMANDS = {
    "demo": ("filter trials of the synthetic Figure-1 system and draw its context graph", _demo_arguments,
             _run_demo),
}


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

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


def main(argv=None) -> int:
    """Entry point; returns the exit code (0 success, 2 usage error).

    ``argv``: the arguments without the program name (default ``sys.argv[1:]``);
    path-like items are accepted.  ``--help`` / ``--version`` return 0 instead of exiting.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else [os.fspath(a) for a in argv])
    except SystemExit as exc:   # argparse exits on --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
