"""Where a cold start's compile time goes: numba's compile events, per function, with an empty cache.

Usage (from the repository root)::

    python benchmarks/compile_profile.py                  # everything a first ContextFilter.run() compiles
    python benchmarks/compile_profile.py --dim 4          # the same for a bank of dimension 4
    python benchmarks/compile_profile.py --foraging ARGS  # everything `ctxfilter reproduce foraging ARGS` compiles

Runs the workload in a child process with a fresh, empty ``NUMBA_CACHE_DIR`` and numba's
``numba:compile`` events recorded; prints each compiled function's exclusive time (its
own compilation, the callees it triggered subtracted) and its share, and the total.
Event times are the child's CPU time (``time.process_time``: on a shared machine steadier
than wall-clock time, which is printed beside for the whole child; compiling is
single-threaded).  ``--repeat N`` runs N children, each with a fresh cache, and prints
the spread.  Nothing is asserted; exit status 0.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_CHILD = r"""
import json, sys, time
c0 = time.process_time()
w0 = time.perf_counter()
from ctxfilter import _jit
_jit.load()
from numba.core import event as ev


class CpuListener(ev.Listener):
    # numba's RecordingListener, stamping events with the process's CPU time (steadier under load)

    def __init__(self):
        self.buffer = []

    def on_start(self, event):
        self.buffer.append((time.process_time(), event))

    def on_end(self, event):
        self.buffer.append((time.process_time(), event))


rec = CpuListener()
ev.register("numba:compile", rec)
what = sys.argv[1]
if what == "first-run":
    import numpy as np
    import ctxfilter as cf
    dim = int(sys.argv[2])
    A = np.array([[0.9, 0.1], [-0.1, 0.9]]) if dim == 2 else 0.9 * np.eye(dim)
    models = [cf.LinearPhaseModel(A, [0.1 * k] + [0.0] * (dim - 1), cf.TruncatedGaussian(0.01 * np.eye(dim), 10.0),
                                  cf.Box([-100] * dim, [100] * dim)) for k in range(8)]
    zs = np.cumsum(0.01 * np.random.default_rng(3).standard_normal((20, dim)), axis=0)
    cf.ContextFilter(cf.ModelBank(models)).run(zs, 0)
else:
    from ctxfilter.__main__ import main
    try:
        main(["reproduce", "foraging", *sys.argv[2:]])
    except SystemExit:
        pass
stack, excl, top = [], {}, 0.0
for ts, e in rec.buffer:
    d = e.data.get("dispatcher")
    key = d.py_func.__module__ + "." + d.py_func.__qualname__ if d is not None else str(e.data)
    if e.is_start:
        stack.append([key, ts, 0.0])
    else:
        k, t0, child = stack.pop()
        dt = ts - t0
        excl[k] = excl.get(k, 0.0) + dt - child
        if stack:
            stack[-1][2] += dt
        else:
            top += dt
print(json.dumps({"exclusive_cpu_s": excl, "compile_cpu_s": top, "child_cpu_s": time.process_time() - c0,
                  "child_wall_s": time.perf_counter() - w0}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--foraging", nargs=argparse.REMAINDER, default=None,
                    help="profile `ctxfilter reproduce foraging` with these arguments instead of a first run()")
    ap.add_argument("--dim", type=int, default=2, help="dimension of the first run()'s bank (default 2, the phase plane)")
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=1, help="children to run, each with a fresh cache (default 1)")
    args = ap.parse_args(argv)
    what = ["first-run", str(args.dim)] if args.foraging is None else ["foraging", *args.foraging]
    runs = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="ctxfilter-compile-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, MPLBACKEND="Agg",
                       PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
            load = os.getloadavg()[0]
            p = subprocess.run([sys.executable, "-W", "ignore", "-c", _CHILD, *what], capture_output=True,
                               text=True, env=env, cwd=tempfile.gettempdir())
            if p.returncode != 0:
                sys.stderr.write(p.stderr[-3000:])
                return 1
            out = json.loads(p.stdout.strip().splitlines()[-1])
        out["load"] = load
        runs.append(out)
        excl = out["exclusive_cpu_s"]
        total = sum(excl.values()) or 1.0
        print(f"compile {out['compile_cpu_s']:.1f} s CPU of the child's {out['child_cpu_s']:.1f} s CPU "
              f"({out['child_wall_s']:.1f} s wall); {len(excl)} functions compiled (load average {load:.1f} at the start)")
        for k, v in sorted(excl.items(), key=lambda kv: -kv[1])[:args.top]:
            print(f"{v:8.2f} s {100 * v / total:5.1f} %  {k}")
    if args.repeat > 1:
        cpu = sorted(r["child_cpu_s"] for r in runs)
        wall = sorted(r["child_wall_s"] for r in runs)
        print(f"{args.repeat} children: CPU {', '.join(f'{c:.1f}' for c in cpu)} s (min {cpu[0]:.1f}); "
              f"wall {', '.join(f'{w:.1f}' for w in wall)} s (min {wall[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
