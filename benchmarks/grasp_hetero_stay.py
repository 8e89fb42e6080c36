"""docs/grasp.md §9.1: does the model that holds the most final sets accept a zero step at the final points?

The paper's fit with step-scaled noise (the library's κ likelihood, and the post-hoc subspace one of
grasp_hetero_diag.py), seeds 0-4, the trials of ``reproduce grasp``: the share of test trials whose last
transition is exactly stationary, and for the top model of each controller (the one in the most final
sets) the share of final points in its domain and, of those, where ``logpdf(y, y)`` is finite — where
it would explain the controller stopping.

    python benchmarks/grasp_hetero_stay.py
"""

from __future__ import annotations

import os
import sys

import numpy as np

import ctxfilter.fitting as F
from ctxfilter import filter_batch, fit_bank
from ctxfilter.envs.grasp import GraspParams, grasp_controllers
from ctxfilter.experiments import grasp as G

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from grasp_hetero_diag import _subspace_loglik  # noqa: E402

LIBRARY = F._scaled_loglik


def main() -> None:
    for seed in range(5):
        params, ctrls = GraspParams(), grasp_controllers()
        sets = {}
        for name, n, first in (("model", 20, 0), ("test", 150, 170)):
            parts = [G._sample(params, ctrls, p, n, seed, first, False) for p in ctrls]
            sets[name] = parts[0] + parts[1]
        test = list(sets["test"])
        still = np.mean([np.array_equal(t.observations[-1], t.observations[-2]) for t in test])
        out = [f"seed {seed}: last transition stationary in {still:.2f} of the test trials"]
        for label, fn in (("library", LIBRARY), ("subspace", _subspace_loglik)):
            F._scaled_loglik = fn                    # this process only (the post-hoc variant)
            bank = fit_bank(list(sets["model"]), on_degenerate="skip", min_std=1e-3, noise_scale="step")
            res = filter_batch(bank, [t.observations for t in test], [t.policy for t in test])
            for p, c in G.CONTROLLER_NAMES.items():
                tr = [r for t, r in zip(test, res) if t.policy == p]
                tt = [t for t in test if t.policy == p]
                ca = G._catch_all(bank, p, tr)
                m = bank.models[ca["that_model"]]
                finals = [t.observations[-1] for t in tt]
                inside = [y for y in finals if m.contains(y)]
                stay = [bool(np.isfinite(m.logpdf(y, y))) for y in inside]
                out.append(f"{label} {c}: top model κ={m.step_scale:.3g}, share {ca['max_share_of_final_sets']:.2f}; "
                           f"final points in its domain {len(inside) / len(tt):.2f}, a zero step accepted at "
                           f"{np.mean(stay) if stay else float('nan'):.2f} of them")
        F._scaled_loglik = LIBRARY
        print("\n  ".join(out), flush=True)


if __name__ == "__main__":
    main()
