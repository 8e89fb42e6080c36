"""Throughput benchmark of the context filter (worst case: every model stays alive).

Run from the repository root::

    python benchmarks/filter_throughput.py            # full run (about 1-2 minutes)
    python benchmarks/filter_throughput.py --quick    # smoke run, a few seconds
    python benchmarks/filter_throughput.py --json out.json

Everything is measured in one run and every ratio is against a baseline measured in the
same run.  Timings are the best of several repeats (``time.perf_counter``, garbage
collector paused) after a warm-up call that compiles or loads the numba kernels.  The
script never asserts on wall-clock numbers: the targets at the end are informational
and the exit code is 0 whatever they say.

Sections
--------
1. ``ContextFilter.update(z)`` cost per call.
2. ``ContextFilter.run(zs, policy)`` throughput in model-steps/s, with
   ``return_mu=False`` and ``True``.
3. ``filter_batch`` with 1 and 2 numba threads, and the speed-up.
4. filterpy's ``MMAEFilterBank`` and ``IMMEstimator`` on the same banks and data.
5. ``import ctxfilter`` + first ``run`` in a fresh subprocess with numba's cache warm.

Worst case
----------
The cost of a step does not depend on how many models are alive (the kernels evaluate
every model), but the work of the Bayes step does, so the banks are built so that no
model is ever ruled out: all models share a stable (spectral radius < 1) dynamics up to
small perturbations, have Gaussian noise truncated at a generous Mahalanobis radius and
a large box domain, and the data are simulated from model 0.  Every timed result is
checked: one context set for the whole trajectory, holding all ``n`` models, no
restart.  The script stops with an error if that ever fails.

Long trajectories drive the log-beliefs of the less likely models far below the best
one (they stay finite, so the models stay alive); the "underflow" column reports the
share of models whose log-belief ended more than 745 below the best, the regime where
``exp`` of the shifted log-belief underflows to 0.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

import numba

import ctxfilter as cf

SEED = 20240611
RADIUS = 10.0           # Mahalanobis radius of every model's truncated Gaussian noise
BOX_HALF = 100.0        # half-width of every model's box domain
N_MAX = 256             # models per master bank; smaller banks are its first n models


# ----------------------------------------------------------------------------- data

def master_models(d: int, seed: int = SEED):
    """``N_MAX`` LinearPhaseModel's of dimension ``d`` that all explain data of model 0.

    Returns the models and the raw arrays (A, b, cov) used to build them.
    """
    rng = np.random.default_rng([seed, d])
    A0 = rng.standard_normal((d, d))
    A0 *= 0.9 / np.max(np.abs(np.linalg.eigvals(A0)))
    b0 = 0.3 * rng.standard_normal(d)
    As, bs, covs = [], [], []
    for k in range(N_MAX):
        if k == 0:
            A, b, s = A0.copy(), b0.copy(), 1.0
        else:
            A = A0 + 0.003 * rng.standard_normal((d, d))
            b = b0 + 0.01 * rng.standard_normal(d)
            s = rng.uniform(0.8, 1.25)
        rho = np.max(np.abs(np.linalg.eigvals(A)))
        if not rho < 1.0:
            raise RuntimeError(f"benchmark bank: model {k} has spectral radius {rho} >= 1")
        M = 0.03 * rng.standard_normal((d, d))
        cov = s * 0.01 * (np.eye(d) + M @ M.T)
        As.append(A)
        bs.append(b)
        covs.append(cov)
    box = cf.Box(np.full(d, -BOX_HALF), np.full(d, BOX_HALF))
    models = [cf.LinearPhaseModel(A, b, cf.TruncatedGaussian(cov, RADIUS), box, policy=0, label=f"M{k}")
              for k, (A, b, cov) in enumerate(zip(As, bs, covs))]
    return models, (np.array(As), np.array(bs), np.array(covs))


@numba.njit(cache=False)
def _simulate(A, b, y0, W):
    T = W.shape[0] + 1
    d = y0.shape[0]
    out = np.empty((T, d))
    for i in range(d):
        out[0, i] = y0[i]
    for t in range(1, T):
        for i in range(d):
            acc = b[i] + W[t - 1, i]
            for j in range(d):
                acc += A[i, j] * out[t - 1, j]
            out[t, i] = acc
    return out


def simulate(model: cf.LinearPhaseModel, T: int, rng, start_spread: float = 0.0) -> np.ndarray:
    """``T`` observations of ``model`` from near its equilibrium (noise from the model itself)."""
    d = model.dim
    y_eq = np.linalg.solve(np.eye(d) - model.A, model.b)
    y0 = y_eq + start_spread * rng.standard_normal(d)
    W = model.noise.sample(T - 1, rng) if T > 1 else np.zeros((0, d))
    return _simulate(model.A, model.b, y0, np.ascontiguousarray(W))


def check_all_alive(res: cf.FilterResult, n: int, what: str) -> None:
    sets = list(res.context_sets.values())
    if len(sets) != 1 or len(sets[0]) != n or res.restarts.size or res.change_points.size:
        sizes = sorted(len(s) for s in sets)
        raise RuntimeError(f"worst-case check failed for {what}: expected one context set holding all {n} models, "
                           f"got {len(sets)} set(s) of sizes {sizes[:5]}{'...' if len(sizes) > 5 else ''}, "
                           f"{res.restarts.size} restart(s)")


def underflow_share(f: cf.ContextFilter) -> float:
    lm = np.asarray(f.log_mu)
    return float(np.mean(lm - lm.max() < -745.0))


# ----------------------------------------------------------------------------- timing

def best_of(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn`` (gc paused)."""
    best = float("inf")
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t)
    finally:
        if enabled:
            gc.enable()
    return best


# ----------------------------------------------------------------------------- sections

def bench_update(cfg, banks, trajs):
    rows = []
    M = cfg["update_steps"]
    for d in (2, 4):
        zs = trajs[d][:M + 1]
        zlist = [np.array(z) for z in zs]
        for n in (4, 16, 32, 64, 256):
            bank = banks[d][n]
            f = cf.ContextFilter(bank)

            def loop():
                f.reset(0, zlist[0])
                upd = f.update
                for z in zlist[1:]:
                    upd(z)

            loop()  # warm-up
            t = best_of(loop, cfg["repeats"])   # one reset per M updates is included (< 0.1 %)
            if f.context != frozenset(range(n)):
                raise RuntimeError(f"worst-case check failed for update d={d} n={n}: context has "
                                   f"{len(f.context)} of {n} models")
            # the same observations through run(): same semantics, and it also reports restarts
            check_all_alive(cf.ContextFilter(bank).run(zs, 0, return_mu=False), n, f"update d={d} n={n}")
            rows.append({"d": d, "n": n, "calls": M, "us_per_call": t / M * 1e6,
                         "ns_per_model_step": t / (M * n) * 1e9})
    return rows


def bench_run(cfg, banks, trajs):
    rows = []
    for d in (2, 4):
        for n in (4, 16, 64, 256):
            bank = banks[d][n]
            f = cf.ContextFilter(bank)
            full = trajs[d]
            # calibrate the length so that one run takes about cfg["run_seconds"]
            Tc = min(cfg["calib_steps"], full.shape[0])
            f.run(full[:Tc], 0, return_mu=False)                      # warm-up
            tc = best_of(lambda: f.run(full[:Tc], 0, return_mu=False), 1)
            T = int(np.clip(Tc * cfg["run_seconds"] / max(tc, 1e-9), 1000, full.shape[0]))
            zs = full[:T]
            out = {}
            for mu in (False, True):
                res_box = []

                def once():
                    res_box.append(f.run(zs, 0, return_mu=mu))

                t = best_of(once, cfg["repeats_run"])
                for r in res_box:
                    check_all_alive(r, n, f"run d={d} n={n} return_mu={mu}")
                out[mu] = (t, underflow_share(f))
            rows.append({"d": d, "n": n, "T": T,
                         "seconds": out[False][0], "model_steps_per_s": n * T / out[False][0],
                         "seconds_mu": out[True][0], "model_steps_per_s_mu": n * T / out[True][0],
                         "ns_per_model_step": out[False][0] / (n * T) * 1e9,
                         "underflow_share": out[False][1]})
    return rows


def bench_batch(cfg, banks):
    rows = []
    N, T = cfg["batch_trajs"], cfg["batch_steps"]
    max_threads = numba.config.NUMBA_NUM_THREADS
    for d, n in cfg["batch_configs"]:
        bank = banks[d][n]
        rng = np.random.default_rng([SEED, 7, d, n])
        trajs = [simulate(bank[i % n], T, rng, start_spread=0.05) for i in range(N)]
        cf.filter_batch(bank, trajs[:4], 0, return_mu=False, n_threads=1)  # warm-up (compiles or loads)
        cf.filter_batch(bank, trajs[:4], 0, return_mu=False, n_threads=2)
        times = {}
        for th in (1, 2):
            box = []
            times[th] = best_of(lambda: box.append(cf.filter_batch(bank, trajs, 0, return_mu=False, n_threads=th)),
                                cfg["repeats_run"])
            for res in box[-1:]:
                for i, r in enumerate(res):
                    check_all_alive(r, n, f"filter_batch d={d} n={n} trajectory {i}")
        ms = n * N * T
        rows.append({"d": d, "n": n, "trajectories": N, "steps": T, "max_threads": max_threads,
                     "seconds_1": times[1], "seconds_2": times[2],
                     "model_steps_per_s_1": ms / times[1], "model_steps_per_s_2": ms / times[2],
                     "speedup": times[1] / times[2]})
    return rows


def _kalman_filters(bank, z0):
    from filterpy.kalman import KalmanFilter

    d = bank.dim
    filters = []
    for mdl in bank:
        kf = KalmanFilter(dim_x=d, dim_z=d, dim_u=1)
        kf.x = np.array(z0, dtype=float).reshape(d, 1)
        kf.P = np.eye(d) * 1e-2
        kf.F = mdl.A.copy()
        kf.B = mdl.b.reshape(d, 1).copy()
        kf.Q = mdl.noise.cov
        kf.H = np.eye(d)
        kf.R = np.eye(d) * 1e-6
        filters.append(kf)
    return filters


def bench_filterpy(cfg, banks, trajs):
    from filterpy.kalman import IMMEstimator, MMAEFilterBank

    rows = []
    u = np.array([[1.0]])
    for d, n in cfg["filterpy_configs"]:
        bank = banks[d][n]
        zs = trajs[d]
        row = {"d": d, "n": n}
        for name in ("MMAE", "IMM"):
            steps = cfg["mmae_steps"] if name == "MMAE" else max(5, cfg["imm_steps"] * 16 // max(n, 16))
            zl = [z.reshape(d, 1).copy() for z in zs[:steps + 1]]

            def one(zl):
                filters = _kalman_filters(bank, zl[0])
                if name == "MMAE":
                    est = MMAEFilterBank(filters, np.full(n, 1.0 / n), d)
                else:
                    M = np.full((n, n), 0.03 / max(n - 1, 1))
                    np.fill_diagonal(M, 0.97 if n > 1 else 1.0)
                    est = IMMEstimator(filters, np.full(n, 1.0 / n), M)
                t = time.perf_counter()
                for z in zl[1:]:
                    est.predict(u)
                    est.update(z)
                return time.perf_counter() - t

            with np.errstate(all="ignore"):
                one(zl[:3])  # warm-up
                t = min(one(zl) for _ in range(cfg["repeats_fp"]))
            row[f"{name}_steps"] = steps
            row[f"{name}_us_per_model_step"] = t / (steps * n) * 1e6
        rows.append(row)
    return rows


_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import ctxfilter as cf
t1 = time.perf_counter()
data = np.load(sys.argv[1])
n, d = data["A"].shape[0], data["A"].shape[1]
box = cf.Box(data["lo"], data["hi"])
bank = cf.ModelBank([cf.LinearPhaseModel(data["A"][k], data["b"][k],
                                         cf.TruncatedGaussian(data["cov"][k], float(data["radius"])), box)
                     for k in range(n)])
f = cf.ContextFilter(bank)
t2 = time.perf_counter()
res = f.run(data["zs"], 0)
t3 = time.perf_counter()
from ctxfilter import _kernels as K
hits = misses = 0
for name in dir(K):
    st = getattr(getattr(K, name), "stats", None)
    if st is not None and hasattr(st, "cache_hits"):
        hits += sum(st.cache_hits.values())
        misses += sum(st.cache_misses.values())
alive = len(res.context_sets) == 1 and len(next(iter(res.context_sets.values()))) == n
print(json.dumps({"import": t1 - t0, "build": t2 - t1, "first_run": t3 - t2, "total": t3 - t0,
                  "cache_hits": hits, "cache_misses": misses, "all_alive": alive}))
"""


def bench_startup(cfg, raw, trajs):
    d, n, T = 2, 64, cfg["startup_steps"]
    As, bs, covs = raw[d]
    out = []
    with tempfile.TemporaryDirectory(prefix="ctxfilter-bench-") as tmp:
        path = os.path.join(tmp, "bank.npz")
        np.savez(path, A=As[:n], b=bs[:n], cov=covs[:n], radius=np.array(RADIUS),
                 lo=np.full(d, -BOX_HALF), hi=np.full(d, BOX_HALF), zs=trajs[d][:T])
        env = dict(os.environ)
        for _ in range(2):
            t = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", _CHILD, path], capture_output=True, text=True, env=env,
                                  cwd=tmp, timeout=600)
            wall = time.perf_counter() - t
            if proc.returncode != 0:
                raise RuntimeError(f"startup subprocess failed:\n{proc.stderr}")
            rec = json.loads(proc.stdout.strip().splitlines()[-1])
            rec["process_wall"] = wall
            out.append(rec)
    if not out[-1]["all_alive"]:
        raise RuntimeError("worst-case check failed in the startup subprocess")
    return {"d": d, "n": n, "T": T, "first": out[0], "second": out[1]}


# ----------------------------------------------------------------------------- output

def header():
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        affinity = os.cpu_count()
    import filterpy
    import scipy

    return {"cpu": cpu, "cpu_count": os.cpu_count(), "cpu_affinity": affinity,
            "numba_threads": numba.get_num_threads(), "NUMBA_NUM_THREADS": numba.config.NUMBA_NUM_THREADS,
            "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "scipy": scipy.__version__, "filterpy": filterpy.__version__, "ctxfilter": cf.__version__,
            "svml": bool(numba.config.USING_SVML), "platform": platform.platform()}


def fmt_rate(x):
    return f"{x / 1e6:8.2f} M"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fast smoke run (a few seconds; numbers are rough)")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    args = ap.parse_args(argv)
    quick = args.quick
    cfg = dict(quick=quick,
               repeats=2 if quick else 5, repeats_run=1 if quick else 3, repeats_fp=1 if quick else 2,
               update_steps=300 if quick else 4000,
               run_seconds=0.01 if quick else 0.3, calib_steps=2000 if quick else 20000,
               batch_trajs=20 if quick else 200, batch_steps=300 if quick else 2000,
               batch_configs=[(2, 64)] if quick else [(2, 16), (2, 64), (4, 64)],
               mmae_steps=10 if quick else 300, imm_steps=10 if quick else 200,
               filterpy_configs=[(2, 16), (2, 64)] if quick else [(2, 4), (2, 16), (2, 64), (4, 16), (4, 64)],
               startup_steps=500 if quick else 2000)
    t_start = time.perf_counter()
    H = header()
    print(f"# ctxfilter filter throughput{' (--quick: rough numbers)' if quick else ''}")
    print(f"machine: {H['cpu']}; cpu_count={H['cpu_count']} (usable {H['cpu_affinity']}); numba threads="
          f"{H['numba_threads']} (NUMBA_NUM_THREADS={H['NUMBA_NUM_THREADS']}); python {H['python']}, "
          f"numpy {H['numpy']}, numba {H['numba']}, scipy {H['scipy']}, filterpy {H['filterpy']}, "
          f"ctxfilter {H['ctxfilter']}, SVML={'yes' if H['svml'] else 'no'}")

    # banks and trajectories: one master bank and one long trajectory (from model 0) per d
    banks, raw, trajs = {}, {}, {}
    T_max = 30000 if quick else 500_000
    for d in (2, 4):
        models, raw[d] = master_models(d)
        banks[d] = {n: cf.ModelBank(models[:n]) for n in (4, 16, 32, 64, 256)}
        trajs[d] = simulate(models[0], T_max, np.random.default_rng([SEED, 1, d]))
    print(f"worst case: banks of n stable models (spectral radius < 1), TruncatedGaussian noise (radius {RADIUS:g}), "
          f"box domain [-{BOX_HALF:g}, {BOX_HALF:g}]^d; data simulated from model 0. Every timed result is checked: "
          "one context set with all n models, no restart.")

    results = {"header": H, "config": {k: v for k, v in cfg.items()}}

    # 1. update
    ts = time.perf_counter()
    rows = bench_update(cfg, banks, trajs)
    results["update"] = rows
    print("\n## 1. ContextFilter.update(z): cost per call (all models alive)")
    print(f"{'d':>2} {'n':>4} {'calls':>6} {'µs/call':>9} {'ns/model-step':>14}")
    for r in rows:
        print(f"{r['d']:>2} {r['n']:>4} {r['calls']:>6} {r['us_per_call']:>9.2f} {r['ns_per_model_step']:>14.1f}")
    print(f"check: all models alive after every update loop: OK   [section: {time.perf_counter() - ts:.1f} s]")

    # 2. run
    ts = time.perf_counter()
    rows = bench_run(cfg, banks, trajs)
    results["run"] = rows
    print("\n## 2. ContextFilter.run(zs, 0): throughput, one thread (model-steps/s = n*T/s)")
    print(f"{'d':>2} {'n':>4} {'T':>8} {'s (mu=F)':>9} {'mu=False':>11} {'ns/mstep':>9} {'s (mu=T)':>9} "
          f"{'mu=True':>11} {'underflow':>9}")
    for r in rows:
        print(f"{r['d']:>2} {r['n']:>4} {r['T']:>8} {r['seconds']:>9.3f} {fmt_rate(r['model_steps_per_s']):>11} "
              f"{r['ns_per_model_step']:>9.1f} {r['seconds_mu']:>9.3f} {fmt_rate(r['model_steps_per_s_mu']):>11} "
              f"{100 * r['underflow_share']:>8.0f}%")
    print("check: every run kept one context set with all n models (no restart): OK")
    print("underflow = share of models whose final log-belief is > 745 below the best (exp underflows to 0)"
          f"   [section: {time.perf_counter() - ts:.1f} s]")

    # 3. filter_batch
    ts = time.perf_counter()
    rows = bench_batch(cfg, banks)
    results["batch"] = rows
    try:
        layer = numba.threading_layer()
    except ValueError:  # pragma: no cover
        layer = "?"
    results["header"]["threading_layer"] = layer
    print(f"\n## 3. filter_batch(..., return_mu=False): 1 vs 2 numba threads (threading layer: {layer})")
    print(f"{'d':>2} {'n':>4} {'trajs x steps':>14} {'s (1 thr)':>10} {'1 thread':>11} {'s (2 thr)':>10} "
          f"{'2 threads':>11} {'speed-up':>9}")
    for r in rows:
        print(f"{r['d']:>2} {r['n']:>4} {str(r['trajectories']) + ' x ' + str(r['steps']):>14} "
              f"{r['seconds_1']:>10.3f} {fmt_rate(r['model_steps_per_s_1']):>11} {r['seconds_2']:>10.3f} "
              f"{fmt_rate(r['model_steps_per_s_2']):>11} {r['speedup']:>8.2f}x")
    if rows and rows[0]["max_threads"] < 2:
        print(f"note: NUMBA_NUM_THREADS={rows[0]['max_threads']}: n_threads=2 is clamped to it")
    print(f"check: every trajectory of every batch kept all n models: OK   [section: {time.perf_counter() - ts:.1f} s]")

    # 4. filterpy
    ts = time.perf_counter()
    run_ns = {(r["d"], r["n"]): r["ns_per_model_step"] for r in results["run"]}
    rows = bench_filterpy(cfg, banks, trajs)
    for r in rows:
        base = run_ns.get((r["d"], r["n"]))
        for name in ("MMAE", "IMM"):
            r[f"{name}_speedup"] = r[f"{name}_us_per_model_step"] * 1e3 / base if base else None
    results["filterpy"] = rows
    print(f"\n## 4. filterpy {H['filterpy']} on the same banks and data (one KalmanFilter per model: F=A_k, B=b_k, u=1, "
          "Q=noise cov, H=I, R=1e-6 I)")
    print("speed-up = filterpy cost per model-step / ctxfilter run(return_mu=False) cost per model-step (section 2)")
    print(f"{'d':>2} {'n':>4} {'MMAE steps':>10} {'MMAE µs/mstep':>14} {'speed-up':>10} {'IMM steps':>10} "
          f"{'IMM µs/mstep':>13} {'speed-up':>10}")
    for r in rows:
        print(f"{r['d']:>2} {r['n']:>4} {r['MMAE_steps']:>10} {r['MMAE_us_per_model_step']:>14.1f} "
              f"{r['MMAE_speedup']:>9.0f}x {r['IMM_steps']:>10} {r['IMM_us_per_model_step']:>13.1f} "
              f"{r['IMM_speedup']:>9.0f}x")

    print(f"[section: {time.perf_counter() - ts:.1f} s]")

    # 5. startup
    ts = time.perf_counter()
    st = bench_startup(cfg, raw, trajs)
    results["startup"] = st
    s1, s2 = st["first"], st["second"]
    print(f"\n## 5. fresh subprocess: import ctxfilter + build bank + first run (d={st['d']}, n={st['n']}, "
          f"T={st['T']}), numba cache warm")
    print(f"{'':>8} {'import':>8} {'build':>8} {'1st run':>8} {'total':>8} {'process':>8} {'cache hits/misses':>18}")
    for name, s in (("1st", s1), ("2nd", s2)):
        print(f"{name:>8} {s['import']:>8.3f} {s['build']:>8.3f} {s['first_run']:>8.3f} {s['total']:>8.3f} "
              f"{s['process_wall']:>8.3f} {str(s['cache_hits']) + '/' + str(s['cache_misses']):>18}")
    print("reported: the 2nd subprocess (seconds; 'process' includes interpreter start-up)"
          f"   [section: {time.perf_counter() - ts:.1f} s]")

    # targets
    def find(rows, **kw):
        return next((r for r in rows if all(r[k] == v for k, v in kw.items())), None)

    tg = []
    r = find(results["run"], d=2, n=64)
    tg.append(("run(return_mu=False), d=2, n=64, one core", ">= 150 M model-steps/s",
               f"{r['model_steps_per_s'] / 1e6:.1f} M model-steps/s", r["model_steps_per_s"] >= 150e6))
    r = find(results["filterpy"], d=2, n=64)
    if r is not None:
        tg.append(("speed-up vs filterpy MMAE per model-step, d=2, n=64", ">= 10000x",
                   f"{r['MMAE_speedup']:.0f}x", r["MMAE_speedup"] >= 1e4))
    for d in (2, 4):
        r = find(results["update"], d=d, n=32)
        tg.append((f"update() per call, n=32, d={d}", "<= 10 µs", f"{r['us_per_call']:.2f} µs",
                   r["us_per_call"] <= 10.0))
    r = find(results["batch"], d=2, n=64)
    tg.append(("filter_batch 2 threads / 1 thread, d=2, n=64", ">= 1.6x", f"{r['speedup']:.2f}x",
               r["speedup"] >= 1.6))
    tg.append(("warm import + first run (2nd subprocess)", "< 2 s", f"{s2['total']:.3f} s", s2["total"] < 2.0))
    results["targets"] = [{"target": a, "required": b, "measured": c, "pass": bool(p)} for a, b, c, p in tg]
    print("\n## targets (informational; the exit code is 0 regardless)")
    w = max(len(a) for a, *_ in tg)
    print(f"{'target':<{w}}  {'required':<24} {'measured':<24} result")
    for a, b, c, p in tg:
        print(f"{a:<{w}}  {b:<24} {c:<24} {'PASS' if p else 'FAIL'}")
    elapsed = time.perf_counter() - t_start
    results["elapsed_seconds"] = elapsed
    print(f"\ntotal benchmark time: {elapsed:.1f} s")

    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2, default=float)
        print(f"results written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
