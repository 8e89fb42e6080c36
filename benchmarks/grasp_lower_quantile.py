"""``reproduce grasp --full --bound quantile`` with ``quantile_method="lower"`` (docs/grasp.md §13).

The CLI (``ctxfilter/__main__.py``) has no flag for the quantile rule; this script runs the same
thing through :func:`ctxfilter.experiments.grasp.reproduce_grasp` — seeds 0–4 (``--seeds``), 20 model,
150 calibration and 150 test trials per controller, naming only — and writes the JSON in the
CLI's ``--full`` layout (``runs``, ``spread``), so the comparison scripts read it unchanged.

    python benchmarks/grasp_lower_quantile.py --json OUT.json [--seeds 5] [--model-trials 20]
"""

from __future__ import annotations

import argparse

from ctxfilter._files import write_json
from ctxfilter.experiments.grasp import grasp_spread, grasp_table, reproduce_grasp


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", required=True)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--model-trials", type=int, default=20)
    ap.add_argument("--method", default="lower")
    args = ap.parse_args(argv)
    results = []
    for s in range(args.seeds):
        print(f"reproducing the grasp experiment, seed {s}, bound='quantile', quantile_method={args.method!r}",
              flush=True)
        r = reproduce_grasp(seed=s, n_model_trials=args.model_trials, bound="quantile", quantile_method=args.method,
                            progress=False, log=lambda text: print(text, flush=True))
        print(grasp_table(r), flush=True)
        results.append(r)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
    write_json({"experiment": "grasp", "runs": public, "spread": grasp_spread(results)}, args.json)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
