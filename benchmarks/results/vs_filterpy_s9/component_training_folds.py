"""Amendment 2 component check: leave-trials-out start coverage on the benchmark's TRAINING trials only."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository
import ctxfilter as cf  # noqa: E402
from ctxfilter.fitting import holdout_coverage  # noqa: E402
from ctxfilter.systems import switched4d  # noqa: E402
import vs_filterpy as B  # noqa: E402
s4 = switched4d()
obs = B._obs_noise(0.02, 4)
for s in range(5):
    trng = np.random.default_rng([1000 + s, 8, 0])
    ttr, tex, _ = B._trials(s4, 0, 80, trng, obs)
    train = [cf.Trial(z, 0, t.annotations) for z, t in zip(tex, ttr)]
    row = []
    for jk in (True, "policy"):
        r = holdout_coverage(train, folds=5, labels="model", on_degenerate="skip", greedy=False, jackknife=jk)
        row.append(f"jackknife={jk!r}: start {r.start_coverage:.3f} trans {r.transition_coverage:.4f} "
                   f"trial {r.trial_coverage:.3f} acc {r.accuracy:.3f} models {r.n_models}")
    print(f"seed {s}: " + " | ".join(row), flush=True)
