"""Calibration of the foraging world's pond side to the paper's component figures (docs/foraging_protocol.md §1).

Components only: for every grid point, 12 learning runs per learner (seeds SeedSequence(9009).spawn(12)),
each evaluated greedily on 500 calibration trials (episode_seeds(9010, 500)); prints one JSON line per
(world, arena, learner) with the population's calibration means.  No composite is learned here.

    python benchmarks/calibrate_foraging.py static 14 14.5 15 ...
"""

import json
import sys
import time

import numpy as np

from ctxfilter.envs.foraging import ForagingParams, episode_seeds, rollout_greedy
from ctxfilter.learners import train_foraging


def population(params, algorithm, n_runs=12, n_episodes=50000):
    seeds = episode_seeds(9010, 500)
    out = []
    for child in np.random.SeedSequence(9009).spawn(n_runs):
        res = train_foraging(params, algorithm=algorithm, n_episodes=n_episodes, seed=np.random.default_rng(child),
                             progress=False)
        out.append(float(rollout_greedy(res.policy, params, seeds=seeds).performance.mean()))
    return out


def main(argv):
    world, arenas = argv[0], [float(a) for a in argv[1:]]
    base = ForagingParams.static if world == "static" else ForagingParams.dynamic
    learners = ("q", "qlambda") if world == "static" else ("qlambda",)
    for arena in arenas:
        p = base(arena=arena)
        for alg in learners:
            t0 = time.perf_counter()
            m = population(p, alg)
            print(json.dumps({"world": world, "arena": arena, "learner": alg, "median": float(np.median(m)),
                              "min": min(m), "max": max(m), "means": m,
                              "seconds": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
