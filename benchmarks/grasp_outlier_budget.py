"""docs/grasp.md §10 addendum: a per-model outlier budget for the since-reset context (a NumPy prototype).

The library's filter drops a model at the first transition it rejects, unless every model
rejects it (``on_empty``).  With trimmed bounds (``fit_bank(bound="quantile")``) a model's own
largest steps are outside its bound, so this prototype keeps a model in the set until it has
rejected more than ``m`` transitions since the reset:

* ``K_0``: the policy's models whose domain holds ``z_0``, each with an outlier count 0;
* at transition ``t`` a member whose ``logpdf(z_{t-1}, z_t)`` is ``-inf`` gets its count raised
  and leaves once the count exceeds ``m``;
* an empty set restarts at the current observation (the models whose domain holds it, counts 0),
  as ``on_empty="reset"`` does — so ``m = 0`` is the filter's ``"reset"`` rule (checked here
  against ``filter_batch`` on every trial).

Calibrated like the since-reset lookup (two-fold cross-validation within the calibration
trials, mean over both controllers) over the trimmed grid x ``m``; reported on the test trials
with per-trial correctness, so paired differences can be formed against other runs.

    python benchmarks/grasp_outlier_budget.py [--seeds 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from types import SimpleNamespace

import numpy as np

from ctxfilter import filter_batch, fit_bank
from ctxfilter.envs.grasp import GraspParams, grasp_controllers
from ctxfilter.experiments import grasp as G

BUDGETS = (0, 1, 2, 3)


def _checks(bank, trials):
    """Per trial: (models of its policy, domain membership (n, T), finite logpdf (n, T - 1))."""
    out = []
    for t in trials:
        idx = bank.indices(t.policy).tolist()
        Z = t.observations
        inside = np.array([bank.models[k].contains(Z) for k in idx]).reshape(len(idx), Z.shape[0])
        ok = np.array([np.isfinite(bank.models[k].logpdf(Z[:-1], Z[1:])) for k in idx]).reshape(len(idx), -1)
        out.append((idx, inside, ok))
    return out


def budget_sets(checks, m):
    """The final context set of each trial under the outlier budget ``m`` (module notes)."""
    finals = []
    for idx, inside, ok in checks:
        count = {j: 0 for j in range(len(idx)) if inside[j, 0]}
        for t in range(ok.shape[1]):
            if count:
                for j in list(count):
                    if not ok[j, t]:
                        count[j] += 1
                        if count[j] > m:
                            del count[j]
            if not count:
                count = {j: 0 for j in range(len(idx)) if inside[j, t + 1]}
        finals.append(frozenset(idx[j] for j in count))
    return finals


def _as_results(finals):
    return [SimpleNamespace(context_ids=np.array([0]), context_sets={0: f}) for f in finals]


def _catch_all(finals):
    share = Counter(k for f in finals for k in f)
    if not share:
        return {"max_share_of_final_sets": 0.0, "mean_final_set_size": 0.0}
    k, c = max(share.items(), key=lambda kv: (kv[1], -kv[0]))
    return {"max_share_of_final_sets": c / len(finals), "that_model": int(k),
            "mean_final_set_size": float(np.mean([len(f) for f in finals])),
            "empty_final_sets": sum(len(f) == 0 for f in finals) / len(finals)}


def run_seed(seed, say):
    params, ctrls = GraspParams(), grasp_controllers()
    objects = list(params.objects)
    sets = {}
    for name, n, first in (("model", 20, 0), ("calibration", 150, 20), ("test", 150, 170)):
        parts = [G._sample(params, ctrls, p, n, seed, first, False) for p in ctrls]
        sets[name] = parts[0] + parts[1]
    model_trials = list(sets["model"])
    grid, choosable = G._bank_grid("constant", "quantile")
    scores, kept, mismatches = [], {}, 0
    for i in choosable:
        bank = fit_bank(model_trials, on_degenerate="skip", min_std=1e-3, **grid[i])
        per_p = {}
        for p in G.CONTROLLER_NAMES:
            calib = [t for t in sets["calibration"] if t.policy == p]
            test = [t for t in sets["test"] if t.policy == p]
            cc, tc = _checks(bank, calib), _checks(bank, test)
            # m = 0 must be the filter's on_empty="reset"
            ref = filter_batch(bank, [t.observations for t in calib + test], p)
            lib = [r.context_sets[int(r.context_ids[-1])] for r in ref]
            mismatches += sum(a != b for a, b in zip(budget_sets(cc + tc, 0), lib))
            per_p[p] = (calib, test, cc, tc)
        for m in BUDGETS:
            acc = []
            for calib, _test, cc, _tc in per_p.values():
                acc.append(G._lookup_cv(calib, _as_results(budget_sets(cc, m)), objects))
            scores.append((float(np.mean(acc)), i, m, acc))
        kept[i] = (bank, per_p)
    best = max(scores, key=lambda v: (v[0], -v[1], -v[2]))
    acc_cal, i, m, per_ctrl = best
    bank, per_p = kept[i]
    out = {"seed": seed, "config": {**G._config_key(grid[i], None), "budget": m},
           "calibration_accuracy": acc_cal, "m0_mismatches_with_filter_batch": mismatches, "controllers": {}}
    for p, (calib, test, cc, tc) in per_p.items():
        overall = Counter(t.annotations["object"] for t in calib)
        c_res, t_fin = _as_results(budget_sets(cc, m)), budget_sets(tc, m)
        g, _ = G._name_by_context(calib, c_res, _as_results(t_fin), objects, overall, -1)
        correct = G._correct(g, test, G._vote(overall, overall, objects))
        out["controllers"][G.CONTROLLER_NAMES[p]] = {"accuracy": float(np.mean(correct)), "correct": correct,
                                                     "catch_all": _catch_all(t_fin), "models": len(bank.indices(p))}
    say(f"seed {seed}: chose {out['config']} (calibration {acc_cal:.3f}); m=0 mismatches {mismatches}; " + "; ".join(
        f"{c} {v['accuracy']:.3f} (largest share {v['catch_all']['max_share_of_final_sets']:.2f})"
        for c, v in out["controllers"].items()))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    runs = [run_seed(s, lambda x: print(x, flush=True)) for s in range(args.seeds)]
    print(f"[{time.perf_counter() - t0:.0f} s]")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"runs": runs}, fh, indent=1)


if __name__ == "__main__":
    main()
