"""Paired comparison of the combined readings (docs/grasp.md §12) of ``reproduce grasp --full`` runs.

For each run and controller: the final-point 5-NN, the combined readings ``reset_point`` and
``window_point`` (the final context's lookup with the final point's 5-NN, weight chosen on the
calibration trials) and their base readings (``reset_lookup``, ``window_lookup``), mean ± sd over
seeds and per seed; the weight chosen per seed; and the paired per-trial differences of correctness
on the same test trials — combined − 5-NN and combined − base (per seed: mean and 95 % t interval
over the 150 test trials; over seeds: the mean of the seed differences with the t interval over
seeds).

Usage::

    python benchmarks/grasp_point_compare.py RUN.json [RUN.json ...] [--out summary.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from grasp_robust_compare import CONTROLLERS, fmt_int, load, t_interval

POINT = {"reset_point": "reset_lookup", "window_point": "window_lookup"}


def correct(run, ctrl, reading):
    c = run["controllers"][ctrl]
    if reading == "knn":
        return np.array(c["object_identity"]["final_point_knn"]["correct"], dtype=float)
    return np.array(c["object_naming"][reading]["correct"], dtype=float)


def paired(runs, ctrl, a, b):
    per_seed = [t_interval(correct(r, ctrl, a) - correct(r, ctrl, b)) for r in runs]
    return per_seed, t_interval([m for m, _ in per_seed])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = {}
    for path in args.runs:
        runs = load(path)
        res = out[path] = {"weights": {}, "by_controller": {}}
        print(f"== {path} (seeds {[r['seed'] for r in runs]})")
        for name in POINT:
            w = [r["point_calibration"][name]["weight"] for r in runs]
            acc = [r["point_calibration"][name]["calibration_accuracy_by_weight"] for r in runs]
            res["weights"][name] = {"chosen": w, "calibration_accuracy_by_weight": acc}
            print(f"  {name}: weight chosen per seed {w}; calibration accuracy (5-NN alone -> chosen) "
                  + ", ".join(f"{a['0.0']:.3f} -> {a[str(x)]:.3f}" for a, x in zip(acc, w)))
        for ctrl in CONTROLLERS:
            row = res["by_controller"][ctrl] = {}
            for reading in ("knn", *POINT.values(), *POINT):
                v = [float(correct(r, ctrl, reading).mean()) for r in runs]
                row[reading] = {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)), "values": v}
                print(f"  {ctrl} {reading:<14} {np.mean(v):.3f} ± {np.std(v, ddof=1):.3f} {[round(x, 3) for x in v]}")
            for name, base in POINT.items():
                for other in ("knn", base):
                    ps, over = paired(runs, ctrl, name, other)
                    row[f"{name}_minus_{other}"] = {"per_seed": [{"mean": m, "ci95": c} for m, c in ps],
                                                   "over_seeds": {"mean": over[0], "ci95": over[1]}}
                    print(f"    {name} - {other}: over seeds {fmt_int(*over)}; per seed "
                          + "; ".join(fmt_int(m, c) for m, c in ps))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
