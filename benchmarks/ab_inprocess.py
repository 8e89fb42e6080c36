"""Hot-loop throughput of this tree against another one, in ONE process, rounds interleaved.

Usage (from the repository root)::

    git worktree add /tmp/other <commit>           # or any copy of a tree
    python benchmarks/ab_inprocess.py --other /tmp/other [--dims 2,4] [--rounds 6]

The other tree's ``ctxfilter`` package is copied into a temporary folder under the name
``ctxother`` (its imports are relative) and imported beside this tree's; both get the
worst-case banks of ``filter_throughput.py`` (n = 64, every model stays alive, the same
observations; the two results are checked equal) and are timed alternately, round after
round (process CPU time, best of 3 per round).  On a shared machine whose load moves by
2x within a minute, the per-round ratio of two figures taken seconds apart is steadier
than figures from separate processes.  Numba compiles (or loads from the cache
directory in use) both packages' kernels.  Nothing is asserted; exit status 0.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import statistics
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from _timing import best_time  # noqa: E402  (benchmarks/_timing.py)


def _load_throughput(lib, tag):
    """``filter_throughput.py`` with ``ctxfilter`` bound to ``lib`` (its bank builders then make ``lib``'s models)."""
    saved = sys.modules.get("ctxfilter")
    sys.modules["ctxfilter"] = lib
    try:
        spec = importlib.util.spec_from_file_location("filter_throughput_" + tag, os.path.join(HERE, "filter_throughput.py"))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        if saved is not None:
            sys.modules["ctxfilter"] = saved
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--other", required=True, help="work tree to compare against")
    ap.add_argument("--dims", default="2,4")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="ctxfilter-ab-")
    try:
        shutil.copytree(os.path.join(args.other, "ctxfilter"), os.path.join(tmp, "ctxother"),
                        ignore=shutil.ignore_patterns("__pycache__"))
        sys.path.insert(0, ROOT)
        sys.path.insert(0, tmp)
        import numpy as np

        import ctxfilter as new
        import ctxother as old
        fn, fo = _load_throughput(new, "new"), _load_throughput(old, "other")
        T = args.steps
        cases = {}
        for d in (int(x) for x in args.dims.split(",")):
            mn, mo = fn.master_models(d)[0], fo.master_models(d)[0]
            zs = fn.simulate(mn[0], T, np.random.default_rng(12))
            a, b = new.ContextFilter(new.ModelBank(mn[:64])), old.ContextFilter(old.ModelBank(mo[:64]))
            for mu in (False, True):
                ra, rb = a.run(zs, 0, return_mu=mu), b.run(zs, 0, return_mu=mu)
                if ra.log_likelihood != rb.log_likelihood or not np.array_equal(ra.context_ids, rb.context_ids):
                    raise RuntimeError(f"d={d} mu={mu}: the two trees disagree")
                cases[(d, mu)] = (a, b, zs)
        rates = {k: ([], []) for k in cases}
        for _ in range(args.rounds):
            for k, (a, b, zs) in cases.items():
                mu = k[1]
                rates[k][0].append(64 * T / best_time(lambda: a.run(zs, 0, return_mu=mu), 3, gc_off=True) / 1e6)
                rates[k][1].append(64 * T / best_time(lambda: b.run(zs, 0, return_mu=mu), 3, gc_off=True) / 1e6)
        print(f"this tree vs {args.other} (n = 64, {T} steps, {args.rounds} interleaved rounds; M model-steps/s)")
        for (d, mu), (x, y) in rates.items():
            r = [p / q for p, q in zip(x, y)]
            print(f"  d={d} return_mu={mu!s:5}: this {statistics.median(x):6.1f}  other {statistics.median(y):6.1f}  "
                  f"ratio per round: median {statistics.median(r):.3f} (range {min(r):.3f}-{max(r):.3f})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
