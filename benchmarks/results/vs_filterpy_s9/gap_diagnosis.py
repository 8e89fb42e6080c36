"""(c) why fitted banks on noisy data stay below MMAE: causes of the wrong trials, on DIAGNOSTIC trials
(training rng [2000+s, len(name), policy], test rng [3000+s, len(name), policy]; not the benchmark's)."""
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository
import ctxfilter as cf  # noqa: E402
import vs_filterpy as B  # noqa: E402

systems = B._systems()
variant = sys.argv[1] if len(sys.argv) > 1 else B.BANKS["jackknife-policy"]
n_seeds = int(sys.argv[2]) if len(sys.argv) > 2 else 2
for sname, (system, sigma_w) in systems.items():
    n_modes = len(system.bank)
    for data in ("exact", "noisy"):
        tot = dict(n=0, cf_wrong=0, mmae_wrong=0, both=0, start_out=0, trans_out=0, soft=0, impure=0)
        for seed in range(n_seeds):
            for policy, sw in sigma_w.items():
                obs = B._obs_noise(sw, system.dim)
                trng = np.random.default_rng([2000 + seed, len(sname), policy])
                ttr, tex, tno = B._trials(system, policy, {"figure1": 40, "4d-8mode": 80}[sname], trng, obs)
                src = tex if data == "exact" else tno
                train = [cf.Trial(z, policy, t.annotations) for z, t in zip(src, ttr)]
                bank = B._fitted(train, obs, data == "noisy", variant)
                ttruth = [t.annotations["model"] for t in train]
                mode_of = B._mode_map(bank, ttruth)
                pur = cf.fitting.purity(bank, train, "model")
                rng = np.random.default_rng([3000 + seed, len(sname), policy])
                trials, exact, noisy = B._trials(system, policy, 300, rng, obs)
                zs = exact if data == "exact" else noisy
                truth = [t.annotations["model"] for t in trials]
                on = obs if data == "noisy" else None
                kw = dict(on_empty="skip", max_skips=2) if data == "noisy" else dict(on_empty="reset")
                out = cf.filter_batch(bank, zs, policy, obs_noise=on, **kw)
                eff = cf.effective_bank(bank, on)
                R = obs.cov if data == "noisy" else np.eye(system.dim) * (1e-3 * sw) ** 2
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    Bm = [B._run_filterpy("mmae", list(bank.models), bank.priors, R, z) for z in zs]
                for r, k, z, bm in zip(out, truth, zs, Bm):
                    tot["n"] += 1
                    cb = B._mode_beliefs(r.mu, mode_of, n_modes)[-1]
                    mb = B._mode_beliefs(bm, mode_of, n_modes)[-1]
                    cw = not (cb[k] >= cb.max() and cb[k] > 0)
                    mw = not (mb[k] >= mb.max() and mb[k] > 0)
                    tot["cf_wrong"] += cw
                    tot["mmae_wrong"] += mw
                    tot["both"] += cw and mw
                    if not cw:
                        continue
                    own = np.array([mode_of[j] == k for j in range(len(bank))])
                    if not own.any():
                        tot["impure"] += 1
                        continue
                    start = eff.domain_membership(z[:1])[0]
                    ll = eff.transition_loglik(z)
                    if not start[own].any():
                        tot["start_out"] += 1
                    elif not np.isfinite(ll[:, own]).any(axis=1).all():
                        tot["trans_out"] += 1
                    else:
                        tot["soft"] += 1
                print(f"  {sname} {data} seed {seed} policy {policy}: {len(bank)} models, min purity {min(pur):.2f}, "
                      f"modes without a model {sorted(set(range(n_modes)) - set(mode_of)) if sname == '4d-8mode' else '-'}", flush=True)
        print(f"{sname} | {data} | {variant}: {tot}", flush=True)
