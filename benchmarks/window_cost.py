"""Cost and accuracy of the windowed context filter (``ContextFilter(bank, window=W)``, ``filter_batch(window=W)``).

Run from the repository root::

    python benchmarks/window_cost.py                 # before/after cost table + accuracy (about 2 minutes)
    python benchmarks/window_cost.py --quick         # smoke run (shorter trajectories, no 'before')
    python benchmarks/window_cost.py --before REV    # the 'before' code from git revision REV
    python benchmarks/window_cost.py --json out.json

Review 10 #5: each windowed ``update()`` cost O(points seen) (the ring of the last ``W``
transitions was copied every call and the window re-summed every step) and ``run()``
replayed the last ``W + 2`` points through ``update()`` — O(T²) for ``W >= T``.  Now a
step is O(n): per-model double-double running sums in a ring of ``W + 1`` transitions
(ctxfilter/_window.py).

1. **Cost, before and after, measured in one run.**  The same measuring code runs in two
   subprocesses: one on this checkout's ``ctxfilter``, one on ``git archive REV
   ctxfilter`` (default: ``dcd70c4``, the commit before the change) with a numba cache of
   its own.  Bank and data as the review's reproducer: 4 one-dimensional models
   ``y' = 0.9 y + U(-1, 1)`` on the box ``[-100, 100]``, data ``y' = 0.9 y + U(-0.5, 0.5)``
   (seed 0) — every model explains every transition, so the window never shrinks and
   the ring fills.  Per-update cost at points 1e3, 1e4, 4e4: the median of 201
   consecutive ``update()`` calls from that point.  ``run()`` and ``filter_batch`` on
   T = 20,000: best of up to 5 repeats (1 when a call takes over 2 s).  All after a
   warm-up that compiles the kernels.  ``time.perf_counter``; no assertion on times.
2. **Accuracy over long runs (this checkout only).**  T = 10**6 points of the test
   suite's long case (tests/test_window.py ``_long_case``: two wide models whose runs
   last 550,000 transitions, two narrow ones that switch every 500 points), W = 50 and
   10**12: the worst error of the log beliefs against exact sums
   (tests/reference.py ``window_run_exact``: Python-integer sums, one rounding), in
   units of eps × the row's largest un-normalised log belief; beside it what a plain
   float64 running sum (one prefix sum per model, window = difference of two) would give
   on the same windows.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np
from _timing import best_time  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
_WALL = dict(clock=time.perf_counter, budget=2.0)     # wall time, best of 5 (fewer once a round takes 2 s)
BEFORE = "dcd70c4"
WINDOWS = (10, 1000, 10 ** 12)
EPS = np.finfo(float).eps


def _bank_and_data(T):
    import ctxfilter as cf
    rng = np.random.default_rng(0)
    bank = cf.ModelBank([cf.LinearPhaseModel([[0.9]], [0.0], cf.UniformNoise([1.0]), cf.Box([-100.0], [100.0]))
                         for _ in range(4)])
    z = np.zeros((T, 1))
    for t in range(1, T):
        z[t] = 0.9 * z[t - 1] + rng.uniform(-0.5, 0.5)
    return bank, z




def measure_cost(points, T):
    """The cost table of this interpreter's ctxfilter (run in a subprocess per version)."""
    import ctxfilter as cf
    top = max(points) + 201
    bank, z = _bank_and_data(max(top, T))
    cf.filter_batch(bank, [z[:5]], 0, window=3)
    cf.ContextFilter(bank, window=3).run(z[:5], 0)
    cf.ContextFilter(bank).run(z[:5], 0)
    f = cf.ContextFilter(bank, window=3)
    f.reset(0, z[0])
    f.update(z[1])
    rows = []
    for W in WINDOWS:
        f = cf.ContextFilter(bank, window=W)
        f.reset(0, z[0])
        per = {}
        t = 1
        for p in sorted(points):
            while t < p:
                f.update(z[t])
                t += 1
            ts = []
            for _ in range(201):
                s = time.perf_counter()
                f.update(z[t])
                ts.append(time.perf_counter() - s)
                t += 1
            per[str(p)] = 1e6 * statistics.median(ts)
        zs = z[:T]
        run = best_time(lambda: cf.ContextFilter(bank, window=W).run(zs, 0), 5, **_WALL)
        batch = best_time(lambda: cf.filter_batch(bank, [zs], 0, window=W), 5, **_WALL)
        rows.append({"W": W, "update_us": per, "run_s": run, "batch_s": batch})
    since = best_time(lambda: cf.ContextFilter(bank).run(z[:T], 0), 5, **_WALL)
    return {"rows": rows, "since_reset_run_s": since, "T": T}


def _subprocess_cost(pythonpath, cache, points, T):
    env = dict(os.environ, PYTHONPATH=str(pythonpath), NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, __file__, "--_measure", json.dumps([points, T])], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _extract(rev, where):
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "ctxfilter"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(where, filter="data")


def accuracy(T, windows=(50, 10 ** 12)):
    """Worst error of the kernel's log beliefs against exact sums; and a plain float64 running sum's."""
    import ctxfilter as cf
    sys.path.insert(0, str(ROOT / "tests"))
    from reference import window_run_exact
    from test_window import _long_case, _stage1
    bank, z = _long_case(T, seed=7)
    L, D, lp = _stage1(bank, z)
    n = len(bank)
    pmask = np.ones(n, dtype=bool)
    prefix = np.vstack([np.zeros((1, n)), np.cumsum(np.where(np.isfinite(L), L, 0.0), axis=0)])  # plain prefix sums
    out = []
    cf.filter_batch(bank, [z[:5]], 0, window=3, return_mu=False)      # warm-up: load the kernels
    for W in windows:
        s = time.perf_counter()
        res = cf.filter_batch(bank, [z], 0, window=W, return_mu=False)[0]
        t_batch = time.perf_counter() - s
        lb = np.empty((T, n))
        jl = np.empty(T, dtype=np.int64)
        ll = np.empty(T)
        from ctxfilter import _window
        run = np.zeros(n, dtype=np.int64)
        ring = np.zeros((_window.ring_rows(W, T), 2, n))
        _window.window_run(L, D, lp, pmask, W, lb, jl, ll, run, ring)
        want, v, jlen, _ = window_run_exact(L, D, lp, pmask, W)
        fin = np.isfinite(want)
        assert np.array_equal(np.isfinite(lb), fin) and np.array_equal(jl, jlen)
        scale = np.max(np.where(np.isfinite(v), np.abs(v), 0.0), axis=1) + np.max(np.abs(lp)) + 1
        err = (np.where(fin, np.abs(lb - np.where(fin, want, 0.0)), 0.0).max(axis=1) / (EPS * scale)).max()
        # the plain running sum on the same windows (un-normalised values: no normalisation error in either)
        t_idx = np.arange(T)
        plain = lp[None, :] + prefix[t_idx][:, :] - prefix[np.maximum(t_idx - jlen, 0)][:, :]
        m = fin & (jlen[:, None] > 0)
        perr = (np.where(m, np.abs(plain - np.where(m, v, 0.0)), 0.0).max(axis=1) / (EPS * scale)).max()
        out.append({"W": W, "T": T, "restarts": int(res.restarts.size), "err_eps": float(err),
                    "plain_running_sum_err_eps": float(perr), "max_abs_running_sum": float(np.abs(prefix).max()),
                    "filter_batch_s": t_batch})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--before", default=BEFORE)
    ap.add_argument("--json")
    ap.add_argument("--_measure", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._measure:
        points, T = json.loads(args._measure)
        print(json.dumps(measure_cost(points, T)))
        return
    points, T, Tacc = ([1000, 10000], 5000, 20000) if args.quick else ([1000, 10000, 40000], 20000, 10 ** 6)
    results = {"points": points, "T": T}
    with tempfile.TemporaryDirectory() as tmp:
        after = _subprocess_cost(ROOT, os.environ.get("NUMBA_CACHE_DIR", Path(tmp) / "cache-after"), points, T)
        results["after"] = after
        if not args.quick:
            _extract(args.before, Path(tmp) / "before")
            results["before"] = _subprocess_cost(Path(tmp) / "before", Path(tmp) / "cache-before", points, T)
            results["before_rev"] = args.before
    hdr = "W".rjust(14) + "".join(f"  update@{p:>6}".rjust(16) for p in points) + "      run(T)  filter_batch"
    for name in ("before", "after"):
        if name not in results:
            continue
        r = results[name]
        print(f"\n{name} ({results.get('before_rev', '') if name == 'before' else 'this checkout'}), "
              f"T = {r['T']}; since-reset run {r['since_reset_run_s']:.4f} s")
        print(hdr)
        for row in r["rows"]:
            print(f"{row['W']:>14}" + "".join(f"{row['update_us'][str(p)]:>13.1f} us"
                                              for p in points) + f"  {row['run_s']:>8.3f} s  {row['batch_s']:>8.3f} s")
    print(f"\naccuracy vs exact sums, T = {Tacc} (units: eps x the row's largest |un-normalised log belief|)")
    acc = accuracy(Tacc)
    results["accuracy"] = acc
    for a in acc:
        print(f"  W = {a['W']:>14}: worst error {a['err_eps']:.2f} eps; a plain float64 running sum: "
              f"{a['plain_running_sum_err_eps']:.1f} eps (its sums reach {a['max_abs_running_sum']:.3g}); "
              f"{a['restarts']} restarts; filter_batch {a['filter_batch_s']:.2f} s")
    if args.json:
        tmpf = args.json + ".tmp"
        with open(tmpf, "w") as fh:
            json.dump(results, fh, indent=1)
        os.replace(tmpf, args.json)


if __name__ == "__main__":
    main()
