"""docs/grasp.md §10.1: where the model that holds the most final sets of the trimmed banks sits.

For each seed of ``grasp-quantile.json`` (``reproduce grasp --full --bound quantile``), the bank and
filter rule its calibration chose for the since-reset lookup are refitted (same trials, same code),
the test trials filtered, and for the model in the most final sets of each controller: its share
(must equal the JSON's), its bound, its fixed point, and how its share splits between test trials that
end at ``eps < 0.005`` (the shared attractor of the 2-contact controller, §7.1 (b)) and the others,
with the objects of the trials ending there.

    python benchmarks/grasp_robust_attractor.py benchmarks/results/grasp_issue10_robust/grasp-quantile.json
"""

from __future__ import annotations

import json
import sys
from collections import Counter

import numpy as np

from ctxfilter import filter_batch, fit_bank
from ctxfilter.envs.grasp import GraspParams, grasp_controllers
from ctxfilter.experiments import grasp as G
from ctxfilter.fitting import fixed_point

NEAR_ZERO = 0.005


def main(path):
    with open(path, encoding="utf-8") as fh:
        runs = json.load(fh)["runs"]
    for run in runs:
        seed = run["seed"]
        cfg = dict(run["calibration"]["reset_lookup"]["config"])
        on_empty = cfg.pop("on_empty")
        cfg.pop("window")
        params, ctrls = GraspParams(), grasp_controllers()
        sets = {}
        for name, n, first in (("model", 20, 0), ("test", 150, 170)):
            parts = [G._sample(params, ctrls, p, n, seed, first, False) for p in ctrls]
            sets[name] = parts[0] + parts[1]
        bank = fit_bank(list(sets["model"]), on_degenerate="skip", min_std=1e-3, **cfg)
        for p, cname in G.CONTROLLER_NAMES.items():
            test = [t for t in sets["test"] if t.policy == p]
            res = filter_batch(bank, [t.observations for t in test], p,
                               **({} if on_empty == "reset" else {"on_empty": on_empty}))
            finals = [r.context_sets[int(r.context_ids[-1])] for r in res]
            share = Counter(k for f in finals for k in f)
            k, c = max(share.items(), key=lambda kv: (kv[1], -kv[0]))
            assert abs(c / len(finals) - run["controllers"][cname]["catch_all"]["reset"]["max_share_of_final_sets"]) \
                < 1e-12
            m = bank.models[k]
            fp = fixed_point(m.A, m.b)
            near = np.array([t.observations[-1][0] < NEAR_ZERO for t in test])
            holds = np.array([k in f for f in finals])
            objs = Counter(t.annotations["object"] for t, n_ in zip(test, near) if n_)
            print(f"seed {seed} {cname}: top model {k} in {c / len(finals):.2f} of final sets, bound "
                  f"{G._bound(m):.4f}, fixed point {None if fp is None else np.round(fp, 4).tolist()}; "
                  f"test trials ending at eps < {NEAR_ZERO}: {near.mean():.2f} ({dict(objs)}); the top model is in "
                  f"{holds[near].mean() if near.any() else float('nan'):.2f} of their final sets and in "
                  f"{holds[~near].mean() if (~near).any() else float('nan'):.2f} of the others'; "
                  f"{(holds & near).sum() / max(holds.sum(), 1):.2f} of its final sets end there", flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
