"""Paired per-trial comparison of grasp naming runs (docs/grasp.md §10.1).

Reads the JSON of ``python -m ctxfilter reproduce grasp --full`` runs that keep per-trial
correctness (``object_naming[reading]["correct"]``, ``object_identity["final_point_knn"]
["correct"]``) and prints, per controller and reading: the naming mean ± sd over seeds
and per seed; the paired per-trial difference of correctness of the first run against
each other run and against the final-point 5-NN (per seed: mean and 95 % t interval over
the 150 shared test trials; over seeds: mean of the seed differences with the t interval
over seeds); the catch-all statistic; the filter's restarts and skips; what the
calibration chose.  With ``--check OLD.json`` pairs it checks that a rerun reproduces an
older run's accuracies exactly (the older JSON need not hold per-trial correctness).

Usage::

    python benchmarks/grasp_robust_compare.py NEW.json [OTHER.json ...] [--names a,b,...]
        [--check RERUN.json OLD.json ...] [--out summary.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy import stats

READINGS = ("reset_lookup", "reset_sources", "window_lookup", "window_sources")
CONTROLLERS = ("2-contact", "3-contact")


def t_interval(x):
    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, [m, m]
    h = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return m, [m - h, m + h]


def load(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)["runs"]


def paired(a_runs, b_runs, ctrl, reading, b_reading=None, knn=False):
    """Per seed (mean, ci) of correct_a - correct_b on the same test trials; and over seeds."""
    per_seed = []
    for ra, rb in zip(a_runs, b_runs):
        assert ra["seed"] == rb["seed"]
        ca = np.array(ra["controllers"][ctrl]["object_naming"][reading]["correct"])
        if knn:
            cb = np.array(rb["controllers"][ctrl]["object_identity"]["final_point_knn"]["correct"])
        else:
            cb = np.array(rb["controllers"][ctrl]["object_naming"][b_reading or reading]["correct"])
        assert ca.shape == cb.shape
        per_seed.append(t_interval(ca - cb))
    over = t_interval([m for m, _ in per_seed])
    return per_seed, over


def fmt_int(m, ci):
    return f"{m:+.3f} [{ci[0]:+.3f}, {ci[1]:+.3f}]"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--names", default=None)
    ap.add_argument("--check", nargs="*", default=[])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    names = args.names.split(",") if args.names else [f"run{i}" for i in range(len(args.runs))]
    runs = [load(p) for p in args.runs]
    out = {"runs": dict(zip(names, args.runs)), "checks": [], "by_controller": {}}
    for rerun, old in zip(args.check[::2], args.check[1::2]):
        a, b = load(rerun), load(old)
        same = all(ra["controllers"][c]["object_naming"][r]["accuracy"] == rb["controllers"][c]["object_naming"][r]
                   ["accuracy"] and ra["controllers"][c]["catch_all"] == {k: {kk: vv for kk, vv in v.items()}
                                                                          for k, v in rb["controllers"][c]
                                                                          ["catch_all"].items()}
                   for ra, rb in zip(a, b) for c in CONTROLLERS for r in ("baseline_lookup", *READINGS))
        acc_same = all(ra["controllers"][c]["object_naming"][r]["accuracy"] == rb["controllers"][c]["object_naming"][r]
                       ["accuracy"] for ra, rb in zip(a, b) for c in CONTROLLERS for r in ("baseline_lookup", *READINGS))
        knn_same = all(ra["controllers"][c]["object_identity"]["final_point_knn"]["accuracy"]
                       == rb["controllers"][c]["object_identity"]["final_point_knn"]["accuracy"]
                       for ra, rb in zip(a, b) for c in CONTROLLERS)
        line = (f"check {rerun} against {old}: naming accuracies identical {acc_same}, 5-NN identical {knn_same}, "
                f"catch-all identical {same}")
        print(line)
        out["checks"].append({"rerun": rerun, "old": old, "naming_identical": acc_same, "knn_identical": knn_same,
                              "catch_all_identical": same})
    first = runs[0]
    for ctrl in CONTROLLERS:
        res = out["by_controller"][ctrl] = {}
        knn = [r["controllers"][ctrl]["object_identity"]["final_point_knn"]["accuracy"] for r in first]
        res["final_point_knn"] = {"mean": float(np.mean(knn)), "std": float(np.std(knn, ddof=1)), "values": knn}
        print(f"\n== {ctrl}: final-point 5-NN {np.mean(knn):.3f} ± {np.std(knn, ddof=1):.3f} "
              f"{[round(x, 3) for x in knn]}")
        for reading in ("baseline_lookup", *READINGS):
            row = res[reading] = {}
            for name, rr in zip(names, runs):
                v = [r["controllers"][ctrl]["object_naming"][reading]["accuracy"] for r in rr]
                row[name] = {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)), "values": v,
                             "configs": [r["controllers"][ctrl]["object_naming"][reading]["config"] for r in rr],
                             "filter": [r["controllers"][ctrl]["object_naming"][reading].get("filter") for r in rr]}
                print(f"{reading:<16} {name:<10} {np.mean(v):.3f} ± {np.std(v, ddof=1):.3f} {[round(x, 3) for x in v]}")
            if reading.startswith("baseline"):
                continue
            ps, over = paired(first, first, ctrl, reading, knn=True)
            row[f"{names[0]}_minus_knn"] = {"per_seed": [{"mean": m, "ci95": c} for m, c in ps],
                                            "over_seeds": {"mean": over[0], "ci95": over[1]}}
            print(f"   {names[0]} - 5-NN: over seeds {fmt_int(*over)}; per seed "
                  + "; ".join(fmt_int(m, c) for m, c in ps))
            for name, rr in zip(names[1:], runs[1:]):
                ps, over = paired(first, rr, ctrl, reading)
                row[f"{names[0]}_minus_{name}"] = {"per_seed": [{"mean": m, "ci95": c} for m, c in ps],
                                                  "over_seeds": {"mean": over[0], "ci95": over[1]}}
                print(f"   {names[0]} - {name}: over seeds {fmt_int(*over)}; per seed "
                      + "; ".join(fmt_int(m, c) for m, c in ps))
        for kind in ("baseline", "reset", "window"):
            for name, rr in zip(names, runs):
                ca = [r["controllers"][ctrl]["catch_all"][kind] for r in rr]
                v = [c["max_share_of_final_sets"] for c in ca]
                w = [c["share_with_a_wide_model"] for c in ca]
                res.setdefault("catch_all", {}).setdefault(kind, {})[name] = {
                    "max_share": v, "wide_share": w, "bound_of_that_model": [c["bound_of_that_model"] for c in ca],
                    "median_bound": [c["median_bound"] for c in ca], "mean_final_set_size":
                        [c["mean_final_set_size"] for c in ca], "sources_of_that_model":
                        [c.get("sources_of_that_model") for c in ca]}
                print(f"catch-all {kind:<8} {name:<10} max share {np.mean(v):.2f} ± {np.std(v, ddof=1):.2f} "
                      f"{[round(x, 2) for x in v]}; wide {np.mean(w):.2f}; bound of that model "
                      f"{[round(c['bound_of_that_model'], 3) for c in ca]}; median bound "
                      f"{[round(c['median_bound'], 4) for c in ca]}; mean final set "
                      f"{[round(c['mean_final_set_size'], 1) for c in ca]}")
        models = [r["controllers"][ctrl]["models"] for r in first]
        res["models"] = models
        print(f"models ({names[0]}, since-reset lookup bank): {np.mean(models):.1f} ± {np.std(models, ddof=1):.1f} "
              f"{models}")
    out["calibration"] = [{k: v["config"] for k, v in r["calibration"].items()} for r in first]
    for r in first:
        print(f"seed {r['seed']} chose: " + "; ".join(f"{k}: {v['config']}" for k, v in r["calibration"].items()))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
