"""Summarise the composite of ``reproduce grasp --full --composite`` runs: per learning scale and rule, the gain
against the best controller (mean ± sd over seeds, per seed), the seeds whose paired 95 % interval is above 0,
decisions per evaluation trial and context states met while learning; the references beside them.

    python benchmarks/grasp_composite_summary.py RUN.json [OTHER.json ...]
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(paths):
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            runs = json.load(fh)["runs"]
        print(f"== {path}")
        for n in runs[0]["composite_by_learning"]:
            comps = [r["composite_by_learning"][n] for r in runs]
            best = [c["best_controller"] for c in comps]
            perf = {k: [c["policies"][k]["mean"] for c in comps] for k in comps[0]["policies"]}
            print(f"  {n} learning trials; best controller per seed {best}; " + "; ".join(
                f"{k} {np.mean(v):.3f} ± {np.std(v, ddof=1):.3f}" for k, v in perf.items()))
            rows = [(rule, [c["by_choice"][rule] for c in comps]) for rule in comps[0]["by_choice"]]
            rows += [(ref, [c["references"][ref] for c in comps]) for ref in comps[0]["references"]]
            for rule, vs in rows:
                g = [100 * v["gain"] for v in vs]
                above = sum(v["gain_ci_above"] for v in vs)
                pd = [f"{v['paired_difference']['mean']:+.3f} [{v['paired_difference']['ci95'][0]:+.3f}, "
                      f"{v['paired_difference']['ci95'][1]:+.3f}]" for v in vs]
                extra = ""
                if "decisions_per_trial" in vs[0]:
                    extra = (f"; decisions/trial {[round(v['decisions_per_trial'], 1) for v in vs]}; states met "
                             f"{[v['contexts_seen_while_learning'] for v in vs]}; unseen-state decisions "
                             f"{[round(v['unseen_state_decisions'], 3) for v in vs]}")
                perf_r = [v["performance"]["mean"] for v in vs] if "performance" in vs[0] else None
                ptxt = f"{np.mean(perf_r):.3f} ± {np.std(perf_r, ddof=1):.3f}, " if perf_r else ""
                print(f"    {rule:<12} {ptxt}gain {np.mean(g):+.1f} ± {np.std(g, ddof=1):.1f} % "
                      f"{[round(x, 1) for x in g]}; paired interval above 0 on {above}/{len(vs)}; per seed {pd}{extra}")


if __name__ == "__main__":
    main(sys.argv[1:])
