"""Diagnostics of step-scaled noise on the grasp world (docs/grasp.md §9.1): the noise model alone.

For each seed and controller, on the trials of ``reproduce grasp`` (same trial numbers), the
paper's fit (one model per trial, the equivalence test alone) with constant noise and with
step-scaled noise, side by side — no calibration, no choice among configurations, so the
difference is the noise model's: models, the fitted slopes κ, the since-reset lookup naming
on the test trials, the catch-all statistic, and the model that holds the most final sets.

    python benchmarks/grasp_hetero_diag.py --seeds 0 1 2 3 4 --json out.json
    python benchmarks/grasp_hetero_diag.py --kappa-fit subspace     # post-hoc variant, see below

``--kappa-fit subspace`` is a *post-hoc diagnostic* (docs/grasp.md §9.1), not the
library's estimator: it replaces, in this process only, the likelihood that chooses κ by
one restricted to the span of the residuals (their numerical rank ``r``, no ``min_std``
floor, ``r log s`` per transition).  On the grasp's ``(ε, ε̇)`` every residual lies along
``(1, 1)``; with the floor in the likelihood, scaling the residual-free direction costs
``log s`` and gains nothing, which holds κ at 0 for most models.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np

from ctxfilter import ContextRegistry, filter_batch, fit_bank
from ctxfilter.envs.grasp import GraspParams, grasp_controllers
from ctxfilter.experiments import grasp as G


def _subspace_loglik(R: np.ndarray, s: np.ndarray, min_std: float) -> float:
    """The κ likelihood in the residuals' own span (numerical rank r; no floor)."""
    N = R.shape[0]
    _, sv, Vt = np.linalg.svd(R, full_matrices=False)
    r = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
    if r == 0:
        return -np.inf
    U = (R @ Vt[:r].T) / s[:, None]
    sign, logdet = np.linalg.slogdet(U.T @ U / N)
    if not sign > 0:
        return -np.inf
    return float(-r * np.sum(np.log(s)) - 0.5 * N * logdet - 0.5 * N * r)


def one_seed(seed: int, n_model: int = 20, n_cal: int = 150, n_test: int = 150, min_std: float = 1e-3) -> dict:
    params = GraspParams()
    ctrls = grasp_controllers()
    objects = list(params.objects)
    sets = {}
    for name, n, first in (("model", n_model, 0), ("calibration", n_cal, n_model), ("test", n_test, n_model + n_cal)):
        parts = [G._sample(params, ctrls, p, n, seed, first, False) for p in ctrls]
        sets[name] = parts[0] + parts[1]
    out: dict = {"seed": seed}
    for scale in ("constant", "step"):
        bank = fit_bank(list(sets["model"]), on_degenerate="skip", min_std=min_std, noise_scale=scale)
        reg = ContextRegistry()
        res = {name: filter_batch(bank, [t.observations for t in sets[name]], [t.policy for t in sets[name]],
                                  registry=reg) for name in ("calibration", "test")}
        per = {}
        for p, cname in G.CONTROLLER_NAMES.items():
            calib = [t for t in sets["calibration"] if t.policy == p]
            c_res = [r for t, r in zip(sets["calibration"], res["calibration"]) if t.policy == p]
            test = [t for t in sets["test"] if t.policy == p]
            t_res = [r for t, r in zip(sets["test"], res["test"]) if t.policy == p]
            overall = Counter(t.annotations["object"] for t in calib)
            g, _ = G._name_by_context(calib, c_res, t_res, objects, overall, -1)
            acc = G._hits(g, test, G._vote(overall, overall, objects)) / len(test)
            ca = G._catch_all(bank, p, t_res)
            kaps = [bank.models[k].step_scale for k in bank.indices(p)]
            bounds = [G._bound(bank.models[k]) for k in bank.indices(p)]
            per[cname] = {"models": len(kaps), "scaled_models": int(sum(k > 0 for k in kaps)),
                          "step_scale_median": float(np.median(kaps)), "step_scale_max": float(np.max(kaps)),
                          "bounds_median": float(np.median(bounds)), "bounds_max": float(np.max(bounds)),
                          "reset_lookup_accuracy": acc, "catch_all": ca}
        out[scale] = per
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--json", default=None)
    ap.add_argument("--kappa-fit", choices=["library", "subspace"], default="library")
    args = ap.parse_args()
    if args.kappa_fit == "subspace":
        import ctxfilter.fitting as F
        F._scaled_loglik = _subspace_loglik        # this process only: the post-hoc diagnostic
    rows = []
    for s in args.seeds:
        r = one_seed(s)
        rows.append(r)
        for scale in ("constant", "step"):
            for c, v in r[scale].items():
                ca = v["catch_all"]
                print(f"seed {s} {scale:8s} {c}: models {v['models']:2d} (scaled {v['scaled_models']:2d}, κ median "
                      f"{v['step_scale_median']:.3g}, max {v['step_scale_max']:.3g}); bound median "
                      f"{v['bounds_median']:.3g} max {v['bounds_max']:.3g}; lookup {v['reset_lookup_accuracy']:.3f}; "
                      f"max share {ca['max_share_of_final_sets']:.2f} (model {ca.get('that_model')}, κ "
                      f"{ca.get('step_scale_of_that_model', 0):.3g}, bound {ca['bound_of_that_model']:.3g}, sources "
                      f"{ca.get('sources_of_that_model')}); wide share {ca['share_with_a_wide_model']:.2f}; "
                      f"mean final set {ca['mean_final_set_size']:.2f}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
