"""Side-by-side benchmark of this tree against a baseline tree (issue 12's ratios).

Usage (from the repository root)::

    git worktree add /tmp/base 40e04dc                      # the baseline, once
    python benchmarks/compare_baseline.py --baseline /tmp/base [--rounds 5] [--json out.json]

Every figure is measured in child processes, one per tree and round, with ``PYTHONPATH``
set to that tree and a numba cache directory of its own; the rounds alternate
(baseline, new, baseline, new, ...) so that load on a shared machine hits both alike.
Within a child each figure is the best of several repeats (gc paused); across rounds
the script reports the median of the per-round figures and the ratio of the medians.
Warm figures are timed by process CPU time by default (``--clock wall`` for the wall
clock): on a machine shared by several busy processes the wall clock mostly measures the
scheduler, CPU time what the code costs.  Cold compile and import are measured in fresh
processes (an empty numba cache directory for the cold compile; CPU and wall time).  The script never asserts on timings; it exits 0.

The child uses only the public API that both trees share (``ContextFilter.run``,
``update``, ``filter_batch``), on the worst-case banks of ``filter_throughput.py``
(every model stays alive; checked).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# ----------------------------------------------------------------------------- child: warm figures

_CHILD = r"""
import gc, json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])          # this benchmarks/ folder (bank and data builders only)
import ctxfilter as cf
from filter_throughput import master_models, simulate, check_all_alive
quick = sys.argv[2] == "1"
out = {}

clock = time.process_time if sys.argv[3] == "cpu" else time.perf_counter

def best(fn, reps, inner=1):
    b = float("inf")
    gc.disable()
    try:
        for _ in range(reps):
            t = clock()
            for _ in range(inner):
                fn()
            b = min(b, (clock() - t) / inner)
    finally:
        gc.enable()
    return b

models = {d: master_models(d)[0] for d in (2, 3, 4, 6)}
rng = np.random.default_rng(12)
# per-call overhead: 8 models, 20 steps
bank8 = cf.ModelBank(models[2][:8])
z20 = simulate(models[2][0], 20, rng)
f = cf.ContextFilter(bank8)
for mu in (True, False):
    check_all_alive(f.run(z20, 0, return_mu=mu), 8, "run 20x8")
    out[f"run_20x8_mu{int(mu)}_us"] = best(lambda: f.run(z20, 0, return_mu=mu), 7, 300 if quick else 2000) * 1e6
bank32 = cf.ModelBank(models[2][:32])
f32 = cf.ContextFilter(bank32)
zl = [np.array(z) for z in simulate(models[2][0], 201, rng)]
def upd():
    f32.reset(0, zl[0])
    u = f32.update
    for z in zl[1:]:
        u(z)
upd()
if f32.context != frozenset(range(32)):
    raise RuntimeError("update: not all alive")
out["update_n32_us"] = best(upd, 7, 3 if quick else 20) / 200 * 1e6
trajs = [simulate(models[2][i % 8], 20, rng, start_spread=0.05) for i in range(2000)]
cf.filter_batch(bank8, trajs[:4], 0, return_mu=False, n_threads=1)
res = cf.filter_batch(bank8, trajs, 0, return_mu=False, n_threads=1)
for i, r in enumerate(res):
    check_all_alive(r, 8, f"batch {i}")
out["batch_20x8_us_per_traj"] = best(lambda: cf.filter_batch(bank8, trajs, 0, return_mu=False, n_threads=1),
                                     3 if quick else 7) / len(trajs) * 1e6
# throughput at n = 64, one core
T = 2000 if quick else 20000
for d in ((2, 3, 4, 6) if sys.argv[4] == "all" else ()):
    bank = cf.ModelBank(models[d][:64])
    zs = simulate(models[d][0], T, rng)
    g = cf.ContextFilter(bank)
    for mu in ((False, True) if d in (2, 4) else (False,)):
        check_all_alive(g.run(zs, 0, return_mu=mu), 64, f"run d={d}")
        t = best(lambda: g.run(zs, 0, return_mu=mu), 3 if quick else 5)
        out[f"run_d{d}_n64_mu{int(mu)}_Msteps"] = 64 * T / t / 1e6
print(json.dumps(out))
"""

# ----------------------------------------------------------------------------- child: cold start

_COLD = r"""
import json, sys, time
c0 = time.process_time()
t0 = time.perf_counter()
import numpy as np
import ctxfilter as cf
t1 = time.perf_counter()
rng = np.random.default_rng(3)
A = np.array([[0.9, 0.1], [-0.1, 0.9]])
models = [cf.LinearPhaseModel(A, [0.1 * k, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 10.0),
                              cf.Box([-100, -100], [100, 100])) for k in range(8)]
bank = cf.ModelBank(models)
zs = np.cumsum(0.01 * rng.standard_normal((20, 2)), axis=0)
t2 = time.perf_counter()
cf.ContextFilter(bank).run(zs, 0)
t3 = time.perf_counter()
c3 = time.process_time()
what = sys.argv[1]
if what == "all":
    f = cf.ContextFilter(bank)
    f.reset(0, zs[0]); f.update(zs[1]); f.run(zs, 0, return_mu=False)
    cf.filter_batch(bank, [zs, zs], 0)
    mk = cf.MarkovModel(np.full((3, 3), 1 / 3), [True, True, True], policy=0)
    mb = cf.ModelBank([mk, mk])
    g = cf.ContextFilter(mb); g.reset(0, 0); g.update(1); g.run([0, 1, 2], 0)
    cf.filter_batch(mb, [[0, 1], [2, 1]], 0)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_run_s": t3 - t2, "rest_s": t4 - t3,
                  "cpu_to_first_run_s": c3 - c0, "cpu_total_s": time.process_time() - c0}))
"""


_DASK = r"""
import json, sys, time, warnings
import numpy as np
sys.path.insert(0, sys.argv[1])
import ctxfilter as cf
import distributed
from filter_throughput import master_models, simulate
models = master_models(2)[0]
bank = cf.ModelBank(models[:16])
rng = np.random.default_rng(8)
trajs = [simulate(models[i % 16], 200, rng, start_spread=0.05) for i in range(4000)]
local = cf.filter_batch(bank, trajs, 0, return_mu=False, n_threads=1)
t_local = min(_t for _t in [(lambda t0: (cf.filter_batch(bank, trajs, 0, return_mu=False, n_threads=1),
                                          time.perf_counter() - t0)[1])(time.perf_counter()) for _ in range(3)])
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ex = client.get_executor()
        got = cf.filter_batch(bank, trajs, 0, return_mu=False, n_threads=1, executor=ex)   # warm-up (workers compile/load)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            got = cf.filter_batch(bank, trajs, 0, return_mu=False, n_threads=1, executor=ex)
            times.append(time.perf_counter() - t0)
same = all(np.array_equal(a.context_ids, b.context_ids) and a.context_sets == b.context_sets
           and a.log_likelihood == b.log_likelihood for a, b in zip(got, local))
print(json.dumps({"trajectories": len(trajs), "steps": 200, "n": 16, "local_1_thread_s": t_local,
                  "dask_2_workers_s": min(times), "identical": same}))
"""


def _env(tree: str, cache: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = tree
    env["NUMBA_CACHE_DIR"] = cache
    env["MPLBACKEND"] = "Agg"
    return env


def _run(code, args, env, timeout=900):
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env,
                       timeout=timeout, cwd=tempfile.gettempdir())
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def _import_time(env) -> float:
    p = subprocess.run([sys.executable, "-X", "importtime", "-c", "import ctxfilter"], capture_output=True,
                       text=True, env=env, cwd=tempfile.gettempdir())
    for line in reversed(p.stderr.splitlines()):
        if line.rstrip().endswith("| ctxfilter"):
            return int(line.split("|")[1]) / 1e6
    raise RuntimeError(p.stderr[-2000:])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="work tree of the baseline commit (e.g. 40e04dc)")
    ap.add_argument("--new", default=ROOT, help="work tree to compare (default: this one)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cold-rounds", type=int, default=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time warm figures by process CPU time (default: robust on a shared, oversubscribed "
                         "machine) or by wall clock")
    ap.add_argument("--json")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask row")
    ap.add_argument("--percall-only", action="store_true",
                    help="only the per-call figures (run 20 x 8, update n = 32, filter_batch 20 x 8): no cold "
                         "compile, import, throughput or Dask rows")
    args = ap.parse_args(argv)
    if args.percall_only:
        args.cold_rounds, args.no_dask = 0, True
    trees = {"base": os.path.abspath(args.baseline), "new": os.path.abspath(args.new)}
    tmp = tempfile.mkdtemp(prefix="ctxfilter-compare-")
    caches = {k: os.path.join(tmp, f"cache-{k}") for k in trees}
    rec = {k: {} for k in trees}

    def add(k, d):
        for name, v in d.items():
            rec[k].setdefault(name, []).append(v)

    t0 = time.perf_counter()
    for r in range(args.cold_rounds):                 # cold compile: a fresh cache dir every time
        for k in trees:
            cold = os.path.join(tmp, f"cold-{k}-{r}")
            d = _run(_COLD, ["first"], _env(trees[k], cold))
            add(k, {"cold_first_run_wall_s": d["first_run_s"], "cold_first_run_cpu_s": d["cpu_to_first_run_s"]})
            cold = os.path.join(tmp, f"coldall-{k}-{r}")
            d = _run(_COLD, ["all"], _env(trees[k], cold))
            add(k, {"cold_all_entry_points_wall_s": d["first_run_s"] + d["rest_s"],
                    "cold_all_entry_points_cpu_s": d["cpu_total_s"]})
            print(f"cold round {r} {k}: first run {rec[k]['cold_first_run_cpu_s'][-1]:.1f} s CPU "
                  f"({rec[k]['cold_first_run_wall_s'][-1]:.1f} s wall), all entry points "
                  f"{rec[k]['cold_all_entry_points_cpu_s'][-1]:.1f} s CPU", flush=True)
    for k in trees:                                    # warm the caches once
        _run(_COLD, ["all"], _env(trees[k], caches[k]))
    for r in range(args.rounds):
        for k in (("base", "new") if r % 2 == 0 else ("new", "base")):
            add(k, _run(_CHILD, [HERE, "1" if args.quick else "0", args.clock,
                                 "percall" if args.percall_only else "all"], _env(trees[k], caches[k])))
            if not args.percall_only:
                add(k, {"import_s": _import_time(_env(trees[k], caches[k]))})
        print(f"round {r + 1}/{args.rounds} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    lower_better = lambda name: not name.endswith("Msteps")   # noqa: E731
    rows = []
    print(f"\n{'figure':<32} {'baseline':>12} {'new':>12} {'ratio':>8}   (median of rounds; ratio = gain)")
    for name in rec["base"]:
        b = statistics.median(rec["base"][name])
        n = statistics.median(rec["new"][name])
        gain = b / n if lower_better(name) else n / b
        rows.append({"figure": name, "baseline": b, "new": n, "gain": gain,
                     "baseline_all": rec["base"][name], "new_all": rec["new"][name]})
        print(f"{name:<32} {b:12.4g} {n:12.4g} {gain:7.2f}x")
    dask = None
    if not args.no_dask:
        dask = _run(_DASK, [HERE], _env(trees["new"], caches["new"]))
        print(f"\nfilter_batch on a local Dask cluster (new tree only; wall clock, best of 3): "
              f"{dask['trajectories']} trajectories x {dask['steps']} steps, n = {dask['n']}: "
              f"local 1 thread {dask['local_1_thread_s']:.3f} s, 2 Dask workers x 1 thread "
              f"{dask['dask_2_workers_s']:.3f} s, results identical: {dask['identical']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"trees": trees, "rounds": args.rounds, "clock": args.clock, "rows": rows, "dask": dask},
                      fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
