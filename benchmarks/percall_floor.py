"""Where the time of one ``run()`` on a short trajectory goes, layer by layer, down to the kernel (issue 11).

Usage (from the repository root)::

    python benchmarks/percall_floor.py [--rounds 9] [--mmae] [--json out.json]

On figure 1's 300 noisy short test trials of ``vs_filterpy.py --speed-only`` (policy 0, 5 of
the bank's 9 models, ≈ 16 observations; ``on_empty="reset"``), per trajectory, process CPU
time, best of ``--rounds`` passes after a warm-up pass, garbage collector on:

1. ``kernel, buffers reused``: the compiled phase-plane kernel alone (its entry point, as
   ``run()`` calls it), on buffers allocated once — the filter's arithmetic and the call;
2. ``kernel + its buffers``: the same with the four buffers of a call allocated per call
   (and freed: the allocator hands the same memory back), and ``kept``: every call's
   buffers kept until the pass ends, as a caller keeping the results keeps them (new
   memory every call: what kept results cost beyond the arithmetic);
3. ``+ a bare result``: and a result object holding what ``run()``'s result holds at
   first (policy, beliefs, total log-likelihood, final log beliefs), results kept;
4. ``+ its fields as views``: and the per-step fields every reader takes (context ids
   through a segment -> id array, the sets dict copied, change points, restarts and
   log-likelihoods as views), read once — the least Python a result with every field
   read needs;
5. ``run()`` and 6. ``run()``, every per-step field read (the library);
7. ``filter_batch`` per trajectory and 8. the same, every field read.

Rows 1-4 are not the library: they leave out what ``run()`` must also do (the policy and
array checks, the context-id cache and registry, the filter's final state for a later
``update()``, the flags ``changed`` / ``restarted``); row 4 is the floor under row 6
(``run()`` with every field read), row 3 the floor under row 5.  On a loaded machine rows
move by tens of per cent between passes: compare rows of one quiet run only.  With
``--mmae`` filterpy's MMAE is timed on 60 of the trials in the same process (best of 3) and
every row is also given as × MMAE per model-step (the policy's 5 models on both sides), as
in ``vs_filterpy.py``.  Prints a table; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import ctxfilter as cf  # noqa: E402
from ctxfilter import filter as F  # noqa: E402  (the run() internals this floor is measured against)

import vs_filterpy as vf  # noqa: E402
from _timing import best_time  # noqa: E402




def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--mmae", action="store_true", help="time filterpy's MMAE too (about 10 s)")
    ap.add_argument("--json", type=str, default=None)
    args = ap.parse_args(argv)

    system, sw = vf._systems()["figure1"]
    bank = system.bank
    obs = vf._obs_noise(sw[0], bank.dim)
    _, _, short = vf._trials(system, 0, 300, np.random.default_rng([99, 7]), obs)
    n_pol = int(bank.indices(0).size)
    steps = sum(z.shape[0] for z in short)
    f = cf.ContextFilter(bank)
    f.run(short[0], 0)
    if f._plane_head is None or "run_plane" not in F._ENTRIES:
        raise SystemExit("figure 1's bank is expected on the phase-plane kernel; this script measures that path")
    entry = F._ENTRIES["run_plane"]
    plane = f._plane_head
    n, nw, dz, _ = f._dense_head
    pmask = f._pmask_rows[f._policy_rows[0]]
    T_max = max(z.shape[0] for z in short)
    # the kernel writes T rows / entries of buffers sized for T (its scratch after them, sized by T, as run()'s):
    # the reused ones are cut to each trajectory's size
    S = F._stack_rows(T_max)                 # (the stack rows run() allocates; the kernel checks them)
    fixed = (np.empty((T_max, n)), np.empty(5 * n + dz + T_max + S), np.empty(3 * T_max + 1 + 3 * S, dtype=np.int64),
             np.empty(T_max * nw + nw, dtype=np.uint64))
    cut = []
    for z in short:
        T = z.shape[0]
        s = F._stack_rows(T)
        cut.append((z, fixed[0][:T], fixed[1][:5 * n + dz + T + s], fixed[2][:3 * T + 1 + 3 * s], fixed[3][:T * nw + nw]))
    ids_of = np.arange(T_max, dtype=np.int64)   # (a segment per observation at most)
    sets = {i: frozenset([i]) for i in range(4)}
    FR = F.FilterResult

    def kernel_reused():
        for z, mu, fb, ib, ub in cut:
            entry(*plane, pmask, z, True, mu, fb, ib, ub)

    def one(z):
        T = z.shape[0]
        ubuf = np.empty(T * nw + nw, dtype=np.uint64)
        mu = np.empty((T, n))
        s = F._stack_rows(T)
        fbuf = np.empty(5 * n + dz + T + s)
        ibuf = np.empty(3 * T + 1 + 3 * s, dtype=np.int64)
        st, at, nseg, has_prev, nr, total = entry(*plane, pmask, z, True, mu, fbuf, ibuf, ubuf)
        return T, mu, fbuf, ibuf, nseg, nr, total

    def kernel_alloc():
        for z in short:
            one(z)

    def kernel_alloc_kept():
        return [one(z) for z in short]

    def bare(z):
        T, mu, fbuf, ibuf, nseg, nr, total = one(z)
        res = object.__new__(FR)
        d = res.__dict__
        d["policy"] = 0
        d["mu"] = mu
        d["log_likelihood"] = total
        d["_raw_log_b"] = fbuf[:n]
        return res, T, fbuf, ibuf, nseg, nr

    def results():
        return [bare(z)[0] for z in short]

    def results_fields():
        out = []
        for z in short:
            res, T, fbuf, ibuf, nseg, nr = bare(z)
            d = res.__dict__
            ci = ids_of[ibuf[:T]]
            ci.setflags(write=False)
            d["context_ids"] = ci
            d["context_sets"] = sets.copy()
            d["change_points"] = ibuf[2 * T:2 * T + nseg - 1]
            d["restarts"] = ibuf[T:T + nr]
            d["log_likelihoods"] = fbuf[n + dz:n + dz + T]
            out.append((res, res.context_ids, res.context_sets, res.mu, res.log_likelihoods, res.change_points,
                        res.restarts))
        return out

    def read(rs):
        return [(r.context_ids, r.context_sets, r.mu, r.log_likelihoods, r.change_points, r.restarts, r.skipped)
                for r in rs]

    rows = {
        "kernel, buffers reused": kernel_reused,
        "kernel + its buffers": kernel_alloc,
        "kernel + its buffers, kept": kernel_alloc_kept,
        "+ a bare result": results,
        "+ its fields as views": results_fields,
        "run()": lambda: [f.run(z, 0) for z in short],
        "run(), every field read": lambda: read([f.run(z, 0) for z in short]),
        "filter_batch (1 thread)": lambda: cf.filter_batch(bank, short, 0, n_threads=1),
        "filter_batch, every field read": lambda: read(cf.filter_batch(bank, short, 0, n_threads=1)),
    }
    got = {k: 1e6 * best_time(fn, args.rounds, warm=True, collect=True) / len(short) for k, fn in rows.items()}
    mmae = None
    if args.mmae:
        models = [bank.models[j] for j in bank.indices(0)]
        pri = bank.priors[bank.indices(0)]
        peer = short[:60]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dt = best_time(lambda: [vf._run_filterpy("mmae", models, pri, obs.cov, z) for z in peer], 5, warm=True,
                           collect=True)                 # (best of 5, as vs_filterpy.py)
        mmae = 1e6 * dt / (sum(z.shape[0] for z in peer) * n_pol)
    per_call_steps = steps * n_pol / len(short)
    print(f"figure 1, policy 0: {len(short)} short trials, mean {steps / len(short):.1f} observations, "
          f"{n_pol} models of the policy ({n} in the bank the kernel scores)\n")
    head = "| layer | µs per trajectory | µs per model-step |" + (" × filterpy MMAE |" if mmae else "")
    print(head)
    print("|---|---|---|" + ("---|" if mmae else ""))
    for k, us in got.items():
        ps = us / per_call_steps
        print(f"| {k} | {us:.2f} | {ps:.4f} |" + (f" {mmae / ps:,.0f}× |" if mmae else ""))
    if mmae:
        print(f"\nfilterpy MMAE: {mmae:.1f} µs per model-step; 1,000× needs {per_call_steps * mmae / 1000:.2f} µs "
              "per trajectory")
    if args.json:                            # written whole or not at all
        tmp = args.json + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump({"us_per_trajectory": got, "model_steps_per_trajectory": per_call_steps,
                       "mmae_us_per_model_step": mmae}, fh, indent=1)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
