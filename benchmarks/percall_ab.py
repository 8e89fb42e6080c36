"""Per-call costs of this tree against another one, in ONE process, rounds interleaved (issues 11 and 12).

Usage (from the repository root)::

    git worktree add /tmp/base40 40e04dc            # or any copy of a tree
    python benchmarks/percall_ab.py --other /tmp/base40 [--rounds 7] [--json out.json]

As ``ab_inprocess.py``: the other tree's ``ctxfilter`` is copied under the name
``ctxother`` and imported beside this tree's; every case is timed on both, alternately,
round after round (process CPU time, best of 3 per round, garbage collector ON — result
objects are part of the cost), and the same inputs go to both (their results are
checked equal).  Cases:

* issue 12's per-call figures: ``run()`` on 20 steps x 8 models (beliefs on / off),
  ``update()`` at n = 32 (200 updates after a reset), ``filter_batch`` per 20-step
  trajectory (8 models, 2,000 trajectories, one thread) — the banks and data of
  ``compare_baseline.py``;
* issue 11's: figure 1's 300 noisy short test trials of ``vs_filterpy.py --speed-only``
  (policy 0, 5 models), through ``filter_batch`` (one thread) and ``run()`` per trial,
  each also with every per-step field of every result read (context ids and sets,
  beliefs, log-likelihoods, change points, restarts, skipped steps), and both with
  ``on_empty="skip"`` + the benchmark's ``obs_noise``.

Prints, per case, both trees' medians over the rounds and the per-round ratio (median
and range).  Nothing is asserted; exit status 0.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import statistics
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from _timing import best_time  # noqa: E402  (benchmarks/_timing.py)

READ = ("context_ids", "context_sets", "mu", "log_likelihoods", "change_points", "restarts", "skipped")


def _read(results):
    return [tuple(getattr(r, f, None) for f in READ) for r in results]     # (40e04dc has no "skipped")


def _cases(lib, np, ft, raw, data, short, obs_args):
    """name -> (callable, per what it is divided by, inner repeats, result for the equality check)."""
    As, bs, covs = raw
    box = lib.Box(np.full(2, -ft.BOX_HALF), np.full(2, ft.BOX_HALF))
    models = [lib.LinearPhaseModel(A, b, lib.TruncatedGaussian(cov, ft.RADIUS), box, policy=0)
              for A, b, cov in zip(As, bs, covs)]
    bank8, bank32 = lib.ModelBank(models[:8]), lib.ModelBank(models[:32])
    z20, zl, trajs = data
    f = lib.ContextFilter(bank8)
    f32 = lib.ContextFilter(bank32)

    def upd():
        f32.reset(0, zl[0])
        u = f32.update
        for z in zl[1:]:
            u(z)

    fig = lib.systems.figure1().bank
    g = lib.ContextFilter(fig)
    std, bound = obs_args
    skip = dict(on_empty="skip", obs_noise=lib.BoxTruncatedGaussian(std, bound))     # (each tree's own noise class)
    gs = lib.ContextFilter(fig, **skip)
    return {
        "run 20x8, beliefs on (us per call)": (lambda: f.run(z20, 0), 1, 2000, lambda: f.run(z20, 0)),
        "run 20x8, beliefs off (us per call)": (lambda: f.run(z20, 0, return_mu=False), 1, 2000,
                                                lambda: f.run(z20, 0, return_mu=False)),
        "update n=32 (us per call)": (upd, 200, 20, lambda: (upd(), f32.log_mu.copy())[1]),
        "filter_batch 20x8 (us per trajectory)": (
            lambda: lib.filter_batch(bank8, trajs, 0, return_mu=False, n_threads=1), len(trajs), 1,
            lambda: lib.filter_batch(bank8, trajs, 0, return_mu=False, n_threads=1)),
        "figure 1 short, filter_batch (us per trajectory)": (
            lambda: lib.filter_batch(fig, short, 0, n_threads=1), len(short), 1,
            lambda: lib.filter_batch(fig, short, 0, n_threads=1)),
        "figure 1 short, filter_batch + fields read": (
            lambda: _read(lib.filter_batch(fig, short, 0, n_threads=1)), len(short), 1, None),
        "figure 1 short, run() per trial (us per trajectory)": (
            lambda: [g.run(z, 0) for z in short], len(short), 1, lambda: [g.run(z, 0) for z in short]),
        "figure 1 short, run() per trial + fields read": (
            lambda: _read([g.run(z, 0) for z in short]), len(short), 1, None),
        "figure 1 short, skip + obs_noise, run() per trial": (
            lambda: [gs.run(z, 0) for z in short], len(short), 1, lambda: [gs.run(z, 0) for z in short]),
        "figure 1 short, skip + obs_noise, filter_batch": (
            lambda: lib.filter_batch(fig, short, 0, n_threads=1, **skip), len(short), 1,
            lambda: lib.filter_batch(fig, short, 0, n_threads=1, **skip)),
    }


def _same(a, b, np):
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y, np) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.tobytes() == b.tobytes()
    return (a.context_ids.tobytes() == b.context_ids.tobytes() and a.log_likelihood == b.log_likelihood
            and {k: sorted(v) for k, v in a.context_sets.items()} == {k: sorted(v) for k, v in b.context_sets.items()}
            and (a.mu is None) == (b.mu is None) and (a.mu is None or a.mu.tobytes() == b.mu.tobytes()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--other", required=True, help="work tree to compare against")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="ctxfilter-percall-")
    try:
        shutil.copytree(os.path.join(args.other, "ctxfilter"), os.path.join(tmp, "ctxother"),
                        ignore=shutil.ignore_patterns("__pycache__"))
        sys.path.insert(0, ROOT)
        sys.path.insert(0, HERE)
        sys.path.insert(0, tmp)
        import numpy as np

        import ctxfilter as new
        import ctxfilter.systems  # noqa: F401
        import ctxother as old
        import ctxother.systems  # noqa: F401
        import filter_throughput as ft
        import vs_filterpy as vf

        models, raw = ft.master_models(2)
        rng = np.random.default_rng(12)
        z20 = ft.simulate(models[0], 20, rng)
        zl = [np.array(z) for z in ft.simulate(models[0], 201, rng)]
        trajs = [ft.simulate(models[i % 8], 20, rng, start_spread=0.05) for i in range(2000)]
        system, sw = vf._systems()["figure1"]
        obs = vf._obs_noise(sw[0], system.bank.dim)
        _, _, short = vf._trials(system, 0, 300, np.random.default_rng([99, len("figure1")]), obs)
        data = (z20, zl, trajs)
        obs_args = (obs.std, obs.half_width)
        cases = {"this": _cases(new, np, ft, raw, data, short, obs_args),
                 "other": _cases(old, np, ft, raw, data, short, obs_args)}
        for name, (fn, _per, _inner, check) in cases["this"].items():
            fn()
            cases["other"][name][0]()
            if check is not None and not _same(check(), cases["other"][name][3](), np):
                raise RuntimeError(f"{name}: the two trees disagree")
        rec = {name: ([], []) for name in cases["this"]}
        print(f"this tree vs {args.other}: {args.rounds} interleaved rounds (process CPU time, best of 3 each)",
              flush=True)
        for r in range(args.rounds):
            for name in rec:
                order = ("this", "other") if r % 2 == 0 else ("other", "this")
                for who in order:
                    fn, per, inner, _ = cases[who][name]
                    gc.collect()
                    rec[name][0 if who == "this" else 1].append(best_time(fn, 3, inner=inner) / per * 1e6)
            print(f"round {r + 1}/{args.rounds} done", flush=True)
        rows = []
        for name, (x, y) in rec.items():
            ratio = [b / a for a, b in zip(x, y)]
            rows.append({"case": name, "this_us": x, "other_us": y, "gain_per_round": ratio})
            print(f"  {name:<52} this {statistics.median(x):8.3f}  other {statistics.median(y):8.3f}  "
                  f"gain per round: median {statistics.median(ratio):.2f}x (range {min(ratio):.2f}-{max(ratio):.2f})")
        if args.json:
            with open(args.json + ".tmp", "w") as fh:
                json.dump({"other": args.other, "rounds": args.rounds, "rows": rows}, fh, indent=1)
            os.replace(args.json + ".tmp", args.json)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
