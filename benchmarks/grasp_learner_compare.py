"""Compare two ``reproduce grasp --full --composite`` runs that differ in the composite's learner (docs/grasp.md §14).

    python benchmarks/grasp_learner_compare.py NEW.json OLD.json [OLD_SEED_OVERRIDE.json ...]

Per learning scale and rule present in both: per seed, the new and the old gain and paired difference
[95 % interval] against the best controller, and how many seeds have the interval above 0; decisions
per evaluation trial and states met while learning.  First, the determinism check: every controller's
and reference's performance on the evaluation trials must be the same in both runs, seed by seed (they
do not depend on the learner).  An override file (e.g. a single-seed rerun) replaces the old run's
entries for its seeds.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _runs(path):
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    return {r["seed"]: r for r in (data["runs"] if "runs" in data else [data])}


def _fmt(v):
    d = v["paired_difference"]
    return f"{100 * v['gain']:+.1f} % ({d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}])"


def main(new_path, old_path, *overrides):
    new, old = _runs(new_path), _runs(old_path)
    for p in overrides:
        old.update(_runs(p))
    seeds = sorted(set(new) & set(old))
    print(f"new {new_path}, old {old_path} {list(overrides)}; seeds {seeds}")
    ok = True
    for n in new[seeds[0]]["composite_by_learning"]:
        for s in seeds:
            a, b = new[s]["composite_by_learning"][n], old[s]["composite_by_learning"][n]
            for k in a["policies"]:
                same = a["policies"][k] == b["policies"][k]
                ok &= same
                if not same:
                    print(f"  DIFFERENT: seed {s}, {n} learning trials, {k}: {a['policies'][k]['mean']} vs "
                          f"{b['policies'][k]['mean']}")
            ok &= a["best_controller"] == b["best_controller"]
    print(f"determinism check (controllers and references identical on every seed and scale): {ok}")
    for n in new[seeds[0]]["composite_by_learning"]:
        c0 = new[seeds[0]]["composite_by_learning"][n]
        refs = {k: [new[s]["composite_by_learning"][n]["references"][k] for s in seeds] for k in c0["references"]}
        print(f"== {n} learning trials; best controller per seed "
              f"{[new[s]['composite_by_learning'][n]['best_controller'] for s in seeds]}")
        for k, vs in refs.items():
            print(f"  {k}: {np.mean([100 * v['gain'] for v in vs]):+.1f} %, above 0 on "
                  f"{sum(v['gain_ci_above'] for v in vs)}/{len(vs)}")
        for rule in c0["by_choice"]:
            if rule not in old[seeds[0]]["composite_by_learning"][n]["by_choice"]:
                continue
            for tag, src in (("new", new), ("old", old)):
                vs = [src[s]["composite_by_learning"][n]["by_choice"][rule] for s in seeds]
                learner = src[seeds[0]]["composite_by_learning"][n]["settings"].get("learner", "q")
                g = [100 * v["gain"] for v in vs]
                print(f"  {rule:<12} {tag} ({learner}): gain {np.mean(g):+.1f} ± {np.std(g, ddof=1):.1f} %, "
                      f"above 0 on {sum(v['gain_ci_above'] for v in vs)}/{len(vs)}; decisions/trial "
                      f"{[round(v['decisions_per_trial'], 1) for v in vs]}; states met "
                      f"{[v['contexts_seen_while_learning'] for v in vs]}; switches/trial "
                      f"{[round(v['switches_per_trial'], 2) for v in vs]}")
                for s, v in zip(seeds, vs):
                    print(f"      seed {s}: {_fmt(v)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
