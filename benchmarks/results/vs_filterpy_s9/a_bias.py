"""Errors-in-variables check: A fitted from noisy vs exact training trials (diagnostic seeds [2000 + s, 8, 0]), 4-D."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository
import ctxfilter as cf  # noqa: E402
import vs_filterpy as B  # noqa: E402

system, sw = B._systems()["4d-8mode"]
obs = B._obs_noise(0.02, 4)
for s in range(2):
    trng = np.random.default_rng([2000 + s, 8, 0])
    ttr, tex, tno = B._trials(system, 0, 80, trng, obs)
    truth = [t.annotations["model"] for t in ttr]
    for name, src in (("exact", tex), ("noisy", tno)):
        train = [cf.Trial(z, 0, t.annotations) for z, t in zip(src, ttr)]
        bank = B._fitted(train, obs, name == "noisy", B.BANKS["jackknife-policy"])
        mode_of = B._mode_map(bank, truth)
        rel, rho = [], []
        for m, k in zip(bank.models, mode_of):
            At = system.bank.models[k].A
            rel.append(np.linalg.norm(m.A - At) / np.linalg.norm(At))
            rho.append(max(abs(np.linalg.eigvals(m.A))) / max(abs(np.linalg.eigvals(At))))
        # how far apart the two modes of a pair are, for scale
        tm = system.bank.models
        pair = [np.linalg.norm(tm[2 * j].A - tm[2 * j + 1].A) / np.linalg.norm(tm[2 * j].A) for j in range(4)]
        print(f"seed {s} {name}: models {len(bank)}; ||A_fit - A_true||/||A_true|| mean {np.mean(rel):.3f} "
              f"max {np.max(rel):.3f}; spectral radius ratio fit/true mean {np.mean(rho):.3f} "
              f"[{np.min(rho):.3f}, {np.max(rho):.3f}]; pair distance {np.mean(pair):.3f}", flush=True)
