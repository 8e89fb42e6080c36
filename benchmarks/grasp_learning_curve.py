"""The learning curve at the context-change choice point (docs/grasp.md §15).

Runs what ``python -m ctxfilter reproduce grasp --full --composite --composite-bank baseline
--composite-choices context,termination --composite-learner LEARNER`` runs (seeds 0–4, 20 model,
150 calibration and 150 test trials per controller, 300 evaluation trials, λ = 0.9), but at several
learning scales per seed (``--n-learning 1500,6000,24000``; the CLI takes one), through
:func:`ctxfilter.experiments.grasp.reproduce_grasp`.  Each scale is its own run (the step-size and
exploration schedules are stretched over the learning trials), not a continuation.  The JSON, in
the CLI's ``--full`` layout (``runs``, ``spread``), is rewritten after every seed, so a run cut
short keeps the seeds it finished.

    python benchmarks/grasp_learning_curve.py --learner sarsa-lambda --json OUT.json \
        [--n-learning 1500,6000,24000] [--seeds 0,1,2,3,4]
"""

from __future__ import annotations

import argparse
import time

from ctxfilter._files import write_json
from ctxfilter.experiments.grasp import grasp_spread, reproduce_grasp


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", required=True)
    ap.add_argument("--learner", required=True, choices=("q", "sarsa-lambda"))
    ap.add_argument("--n-learning", default="1500,6000,24000")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--choices", default="context,termination")
    args = ap.parse_args(argv)
    scales = tuple(int(x) for x in args.n_learning.split(","))
    seeds = [int(x) for x in args.seeds.split(",")]
    choices = tuple(args.choices.split(","))
    results = []
    for s in seeds:
        t0 = time.perf_counter()
        print(f"seed {s}: learner {args.learner}, learning trials {scales}, choices {choices} "
              f"[{time.strftime('%H:%M:%S', time.gmtime())} UTC]", flush=True)
        r = reproduce_grasp(seed=s, n_model_trials=20, n_calibration=150, n_test=150, composite=True,
                            composite_bank="baseline", choices=choices, n_learning=scales,
                            composite_learner=args.learner, composite_lambda=0.9, progress=False,
                            log=lambda text: print(text, flush=True))
        results.append(r)
        public = [{k: v for k, v in x.items() if not k.startswith("_")} for x in results]
        write_json({"experiment": "grasp", "learner": args.learner, "runs": public,
                    "spread": grasp_spread(results)}, args.json)
        print(f"seed {s} done in {time.perf_counter() - t0:.0f} s; wrote {args.json} "
              f"[{time.strftime('%H:%M:%S', time.gmtime())} UTC]", flush=True)


if __name__ == "__main__":
    main()
