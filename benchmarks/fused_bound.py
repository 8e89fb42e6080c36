"""What bounds the d >= 3 hot loop: the fused pass alone against the whole run(), per model-step.

Usage (from the repository root)::

    python benchmarks/fused_bound.py [--dims 3 4 6] [--T 20000] [--json out.json]

For each dimension, on the worst-case bank of ``filter_throughput.py`` (64 models, all alive):

* ``run_Msteps``: ``ContextFilter.run(return_mu=False)``, model-steps per second (CPU time, best of 5);
* ``pass_Msteps``: the fused pass ``_linear_update_d{d}`` alone, called once per observation
  from a compiled loop over the same trajectory (``log_b`` reset every step, so nothing dies);
* ``shift_Msteps``: the rest of a lazy hot-loop step alone (the largest entry and the shift of
  ``log_b``), the same way;
* the pass's work per model-step, counted from its source: loads of a parameter, multiplies,
  adds and subtracts, compares — and the vector instructions of its compiled loop per model
  (from the assembly, when numba can show it: ``--asm``, compiles in a fresh cache).

Nothing is asserted; exit status 0.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import ctxfilter as cf  # noqa: E402
from ctxfilter import _jit  # noqa: E402
from ctxfilter import _kernels as K  # noqa: E402
from ctxfilter._packing import kernel_arrays  # noqa: E402
from filter_throughput import check_all_alive, master_models, simulate  # noqa: E402


def work_per_model(d: int) -> dict:
    """Operations of one model's fused step (unscaled bank), counted from :func:`ctxfilter._kernels.fused_source`."""
    tri = d * (d + 1) // 2
    return {"loads": d * d + d + tri + 3 * d + 3,            # A, b, Linv (lower), lo, hi, nh, logc, r2, log_b
            "multiplies": d * d + tri + d + 1,               # A y, Linv w, squares, 0.5 q
            "adds": d * d + d + (tri - d) + (d - 1) + 2,     # sums of A y + b, y - ., Linv w, q, v, log_b + v
            "compares": 3 * d + 2}


def _loop(fn):
    @_jit.njit(cache=False)
    def many(P, d, m, flags, Z, log_b, ll, work, ok, reps):
        tot = 0
        for _ in range(reps):
            for t in range(1, Z.shape[0]):
                for k in range(log_b.shape[0]):
                    log_b[k] = 0.0
                tot += fn(P, d, m, flags, Z[t - 1], Z[t], log_b, ll, work, ok)
        return tot
    return many


@_jit.njit(cache=False)
def _shift_loop(Z, log_b, reps):
    tot = 0.0
    for _ in range(reps):
        for _t in range(1, Z.shape[0]):
            mx = K._max4(log_b)
            for k in range(log_b.shape[0]):
                log_b[k] = log_b[k] - mx
            tot += mx
    return tot


def best(fn, reps=5):
    b = float("inf")
    for _ in range(reps):
        t = time.process_time()
        fn()
        b = min(b, time.process_time() - t)
    return b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[3, 4, 6])
    ap.add_argument("--T", type=int, default=20000)
    ap.add_argument("--asm", action="store_true", help="count the vector instructions of the compiled pass")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    _jit.load()
    rng = np.random.default_rng(12)
    out = {}
    for d in args.dims:
        models = master_models(d)[0]
        bank = cf.ModelBank(models[:64])
        zs = simulate(models[0], args.T, rng)
        g = cf.ContextFilter(bank)
        check_all_alive(g.run(zs, 0, return_mu=False), 64, f"run d={d}")
        steps = 64 * (args.T - 1)
        row = {"run_Msteps": steps / best(lambda: g.run(zs, 0, return_mu=False)) / 1e6}
        pk = kernel_arrays(bank.packed)
        Z = np.ascontiguousarray(zs, dtype=float)
        n = 64
        args_ = (pk.P, d, pk.m, pk.flags, Z, np.zeros(n), np.empty(n), np.empty(K.work_shape(d, n)),
                 np.empty(n, dtype=np.bool_))
        fused = getattr(K, f"_linear_update_d{d}", None)
        for name, fn in (("pass", fused), ("generic_pass", K._linear_update_nd)):
            if fn is None:
                continue
            many = _loop(fn)
            if many(*args_, 1) != 64 * (args.T - 1):
                raise RuntimeError(f"d={d}: {name} ruled models out")
            row[f"{name}_Msteps"] = steps / best(lambda many=many: many(*args_, 1)) / 1e6
        lb = np.zeros(n)
        _shift_loop(Z, lb, 1)
        row["shift_Msteps"] = steps / best(lambda: _shift_loop(Z, lb, 1)) / 1e6
        row["work_per_model"] = work_per_model(d)
        if args.asm and fused is not None:
            asm = "".join(fused.inspect_asm().values())
            row["asm_ymm_instructions"] = len([ln for ln in asm.splitlines() if re.search(r"\bymm\d", ln)])
        out[f"d{d}"] = row
        print(d, json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
