"""Mode identification: ctxfilter against filterpy's IMM and MMAE on the same banks and data.

Run from the repository root::

    python benchmarks/vs_filterpy.py                  # full run (300 trials per controller, seeds 0-2)
    python benchmarks/vs_filterpy.py --quick          # smoke run, a few seconds
    python benchmarks/vs_filterpy.py --json out.json  # also write every number as JSON
    python benchmarks/vs_filterpy.py --systems 4d-8mode --data exact --banks true,jackknife-policy \
        --seeds 5 --no-peers --no-probe --no-speed   # a subset (see --help)
    python benchmarks/vs_filterpy.py --speed-only     # only the speed tables

The protocol (what is compared, what is fixed a priori) is benchmarks/vs_filterpy_protocol.md.

Systems: ``figure1()`` (two controllers, 9 modes) and ``switched4d()`` (4-D, 8 modes of one
controller).  Data: exact observations, and noisy ones ``z = y + v`` with ``v`` Gaussian of
0.5 σ_w per coordinate truncated at 3 of its std (σ_w the controller's process-noise std) —
noise of known bound, given to the methods that take it (``obs_noise=`` for ctxfilter,
``R`` for the Kalman filters).  Banks: the true bank, and two banks fitted on separate
training trials (``fit_bank`` defaults; ``fit_bank(greedy=False, jackknife=True)`` and
``fit_bank(greedy=False, jackknife="policy")``, both with ``obs_noise`` on noisy data).  A
fitted model counts for the mode most of its training trials came from.

Methods: ctxfilter ``on_empty`` "reset" (today's default), "keep", "skip" (max_skips 2) and
"skip" + carry 0.5, each without and (noisy data) with ``obs_noise``; filterpy: one
``KalmanFilter`` per model (F = A, B = b, u = 1, Q = the model's noise covariance, H = I,
R = the observation noise covariance, or (1e-3 σ_w)² I on exact data; x0 = z0, P0 = R),
``MMAEFilterBank`` with the bank's priors and ``IMMEstimator`` with 0.999 stay
probability.  Each controller's trials are filtered with that controller's models.

Metrics: accuracy (the true mode holds the largest belief, which must be positive) after
observation 1, 2, 5, 10 (over the trials that long) and at the end; mean log-probability
of the true mode over steps 1..T-1 (floored at log 1e-300); share of those steps with the
true mode below 1e-6; µs per model-step in the accuracy tables (wall time of ``filter_batch``
on one thread / of the filterpy loop, the policy's models counted).  Paired differences:
ctxfilter − filterpy, and fitted bank − true bank, on the shared test trials.  Speed
tables (true bank, noisy data, CPU time): ``ContextFilter.run`` once per trajectory and
``filter_batch`` over the same trajectories, on the short test trials and on long
(20,001-step) trajectories, against MMAE / IMM on the same data.  Outlier probe: 20 clean noisy
steps, one observation 4 × the observation std off in every coordinate (bound 3 std), 10
more; the true mode's belief after the outlier and at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import ctxfilter as cf  # noqa: E402
from ctxfilter.experiments._stats import paired_difference  # noqa: E402
from ctxfilter.systems import figure1, switched4d  # noqa: E402
from _timing import best_time  # noqa: E402  (benchmarks/_timing.py: CPU time of this process, best round)

STEPS = (1, 2, 5, 10)
STAY = 0.999
CARRY = 0.5
METHODS_CF = [("reset", dict(on_empty="reset")), ("keep", dict(on_empty="keep")),
              ("skip", dict(on_empty="skip", max_skips=2)),
              ("skip+carry", dict(on_empty="skip", max_skips=2, carry=CARRY))]


# ----------------------------------------------------------------------------- data

def _systems():
    f1, s4 = figure1(), switched4d()
    return {"figure1": (f1, {0: 0.015, 1: 0.02}), "4d-8mode": (s4, {0: 0.02})}


def _obs_noise(sigma_w, d):
    return cf.BoxTruncatedGaussian(np.full(d, 0.5 * sigma_w), np.full(d, 1.5 * sigma_w))


def _trials(system, policy, n, rng, obs):
    """n trials; returns (trials, exact observations, noisy observations)."""
    trials = system.sample_trials(policy, n, rng)
    exact = [t.observations for t in trials]
    noisy = [z + obs.sample(z.shape[0], rng) for z in exact]
    return trials, exact, noisy


# ----------------------------------------------------------------------------- filterpy

def _kalman_bank(models, R):
    from filterpy.kalman import KalmanFilter

    out = []
    for m in models:
        d = m.dim
        kf = KalmanFilter(dim_x=d, dim_z=d, dim_u=1)
        kf.F = m.A.copy()
        kf.B = m.b.reshape(d, 1).copy()
        kf.Q = m.noise.cov.copy()
        kf.H = np.eye(d)
        kf.R = R.copy()
        out.append(kf)
    return out


def _run_filterpy(kind, models, priors, R, z):
    """Beliefs (T, n) of MMAE or IMM over ``models`` on observations ``z``."""
    from filterpy.kalman import IMMEstimator, MMAEFilterBank

    n = len(models)
    filters = _kalman_bank(models, R)
    for f in filters:
        f.x = z[0].reshape(-1, 1).copy()
        f.P = R.copy()
    p = np.asarray(priors, dtype=float) / np.sum(priors)
    u = np.array([[1.0]])
    out = np.empty((z.shape[0], n))
    out[0] = p
    if kind == "mmae":
        est = MMAEFilterBank(filters, p.copy(), models[0].dim)
    else:
        M = np.full((n, n), (1.0 - STAY) / max(n - 1, 1))
        np.fill_diagonal(M, STAY if n > 1 else 1.0)
        est = IMMEstimator(filters, p.copy(), M)
    for t in range(1, z.shape[0]):
        est.predict(u)
        est.update(z[t].reshape(-1, 1))
        out[t] = est.p if kind == "mmae" else est.mu
    return out


# ----------------------------------------------------------------------------- metrics

def _metrics(beliefs, truth):
    """beliefs: list of (T, n_modes) arrays over the true modes; truth: list of mode indices."""
    acc = {s: [] for s in STEPS}
    final, logp, low = [], [], []
    for B, k in zip(beliefs, truth):
        B = np.nan_to_num(B, nan=0.0)
        right = (B[:, k] >= B.max(axis=1)) & (B[:, k] > 0)
        for s in STEPS:
            if B.shape[0] > s:
                acc[s].append(bool(right[s]))
        final.append(bool(right[-1]))
        tb = B[1:, k]
        logp.extend(np.log(np.maximum(tb, 1e-300)).tolist())
        low.extend((tb < 1e-6).tolist())
    out = {f"acc@{s}": float(np.mean(v)) if v else float("nan") for s, v in acc.items()}
    out["acc_final"] = float(np.mean(final))
    out["mean_logp_true"] = float(np.mean(logp)) if logp else float("nan")
    out["share_true_below_1e-6"] = float(np.mean(low)) if low else float("nan")
    out["final_per_trial"] = [int(x) for x in final]
    return out


def _mode_beliefs(mu, mode_of, n_modes):
    """Sum model beliefs (T, n_models) into mode beliefs (T, n_modes)."""
    out = np.zeros((mu.shape[0], n_modes))
    for j, k in enumerate(mode_of):
        if k >= 0:
            out[:, k] += mu[:, j]
    return out


# ----------------------------------------------------------------------------- one condition

def _condition(bank, mode_of, n_modes, policy, zs, truth, obs, sigma_w, with_obs_variants, peers=True):
    """Every method on one (bank, policy, data); returns {method: metrics}."""
    res = {}
    idx = bank.indices(policy)
    sub_mode = [mode_of[j] for j in idx]
    for name, kw in METHODS_CF:
        for use_obs in ([False, True] if with_obs_variants else [False]):
            label = name + (" + obs_noise" if use_obs else "")
            extra = dict(obs_noise=obs) if use_obs else {}
            cf.filter_batch(bank, zs[:1], policy, n_threads=1, **kw, **extra)       # warm-up (compile/load)
            t0 = time.perf_counter()
            out = cf.filter_batch(bank, zs, policy, n_threads=1, **kw, **extra)
            dt = time.perf_counter() - t0
            steps = sum(z.shape[0] for z in zs)
            m = _metrics([_mode_beliefs(r.mu, mode_of, n_modes) for r in out], truth)
            m["us_per_model_step"] = 1e6 * dt / (steps * len(idx))    # the policy's models, as for filterpy
            m["restarted_trials"] = int(sum(r.restarts.size > 0 for r in out))
            m["skipped_steps"] = int(sum(r.skipped.size for r in out))
            res[label] = m
    if peers:
        R = obs.cov if with_obs_variants else np.eye(bank.dim) * (1e-3 * sigma_w) ** 2
        models = [bank.models[j] for j in idx]
        pri = bank.priors[idx]
        for kind, label in (("mmae", "filterpy MMAE"), ("imm", "filterpy IMM")):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                B = [_run_filterpy(kind, models, pri, R, z) for z in zs]
            dt = time.perf_counter() - t0
            steps = sum(z.shape[0] for z in zs)
            m = _metrics([_mode_beliefs(b, sub_mode, n_modes) for b in B], truth)
            m["us_per_model_step"] = 1e6 * dt / (steps * len(models))
            res[label] = m
    return res


BANKS = {"true": "true", "defaults": "fitted (defaults)", "jackknife": "fitted (greedy=False, jackknife)",
         "jackknife-policy": "fitted (greedy=False, jackknife=policy)"}
DEFAULT_BANKS = ("true", "defaults", "jackknife", "jackknife-policy")


def _fitted(train, obs, noisy, variant):
    kw = dict(on_degenerate="skip")
    if variant in (BANKS["jackknife"], BANKS["jackknife-policy"]):
        kw.update(greedy=False, jackknife=True if variant == BANKS["jackknife"] else "policy")
        if noisy:
            kw["obs_noise"] = obs
    return cf.fit_bank(train, **kw)


def _mode_map(bank, train_truth):
    return [int(np.bincount([train_truth[i] for i in src]).argmax()) for src in bank.sources]


# ----------------------------------------------------------------------------- outlier probe

def _outlier_probe(system, sigma_w, n, rng):
    out = {}
    bank = system.bank
    for policy, sw in sigma_w.items():
        obs = _obs_noise(sw, bank.dim)
        sv = 0.5 * sw
        zs, truth = [], []
        idx = bank.indices(policy)
        for i in range(n):
            k = int(idx[i % idx.size])
            mdl = bank.models[k]
            while True:
                y = mdl.sample(mdl.domain.sample(rng=rng), 30, rng)
                if y.shape[0] == 31:
                    break
            z = y + obs.sample(31, rng)
            z[20] += 4.0 * sv * np.sign(rng.uniform(-1, 1, size=bank.dim))
            zs.append(z)
            truth.append(k)
        rows = {}
        for name, kw in METHODS_CF:
            for use_obs in (False, True):
                extra = dict(obs_noise=obs) if use_obs else {}
                res = cf.filter_batch(bank, zs, policy, **kw, **extra)
                B = np.array([[r.mu[19, k], r.mu[20, k], r.mu[21, k], r.mu[-1, k]] for r, k in zip(res, truth)])
                rows[name + (" + obs_noise" if use_obs else "")] = B
        local = [int(np.searchsorted(idx, k)) for k in truth]
        for kind, label in (("mmae", "filterpy MMAE"), ("imm", "filterpy IMM")):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                Bs = [_run_filterpy(kind, [bank.models[j] for j in idx], bank.priors[idx], obs.cov, z) for z in zs]
            rows[label] = np.array([[b[19, j], b[20, j], b[21, j], b[-1, j]] for b, j in zip(Bs, local)])
        out[f"policy {policy}"] = {k: {"before": float(np.mean(v[:, 0])), "at_outlier": float(np.mean(v[:, 1])),
                                       "min_at_outlier": float(np.min(v[:, 1])), "next": float(np.mean(v[:, 2])),
                                       "end": float(np.mean(v[:, 3])), "min_end": float(np.min(v[:, 3]))}
                                   for k, v in rows.items()}
    return out


# ----------------------------------------------------------------------------- tables

def _print_table(title, res):
    print(f"\n### {title}\n")
    cols = [f"acc@{s}" for s in STEPS] + ["acc_final", "mean_logp_true", "share_true_below_1e-6", "us_per_model_step"]
    print("| method | " + " | ".join(cols) + " | restarted | skipped |")
    print("|---" * (len(cols) + 3) + "|")
    for name, m in res.items():
        vals = [f"{m[c]:.3f}" if c != "us_per_model_step" else f"{m[c]:.3g}" for c in cols]
        tail = f" | {m.get('restarted_trials', '')} | {m.get('skipped_steps', '')} |"
        print(f"| {name} | " + " | ".join(vals) + tail)


# ----------------------------------------------------------------------------- speed



def _long_trajectory(model, T, obs, rng):
    """One noisy trajectory of ``T + 1`` observations of ``model`` (the domain is not enforced)."""
    y = [model.domain.sample(rng=rng)]
    w = model.noise.sample(T, rng)
    for t in range(T):
        y.append(model.A @ y[-1] + model.b + w[t])
    return np.array(y) + obs.sample(T + 1, rng)


def _speed(system, policy, sigma_w, quick, rng):
    """µs per model-step of every path on short test trials and on long trajectories (noisy data, true bank).

    The denominator is the number of the policy's models for every method (the models each has to score).
    ctxfilter: ``ContextFilter.run`` called once per trajectory (one filter object reused) and ``filter_batch``
    (one thread) over the same trajectories, each with ``on_empty="reset"`` and ``"skip"`` + ``obs_noise``
    (and with ``"reset"`` once more with every per-step field of every result read — ``context_ids``,
    ``context_sets``, ``mu``, ``log_likelihoods``, ``change_points``, ``restarts`` and ``skipped``: results make
    those on first access; the "fields read" rows);
    best of 5 after a warm-up pass over the same trajectories.  filterpy: MMAE and IMM over (a subset of) the same trajectories, best of 3
    (one pass varied by 2x between runs).
    All in CPU time of this process (``time.process_time``)."""
    bank = system.bank
    obs = _obs_noise(sigma_w, bank.dim)
    idx = bank.indices(policy)
    n = idx.size
    n_short = 30 if quick else 300
    trials, _, short = _trials(system, policy, n_short, rng, obs)
    T_long, n_long = (2000, 2) if quick else (20000, 5)
    longs = [_long_trajectory(bank.models[int(idx[i % n])], T_long, obs, rng) for i in range(n_long)]
    sets = {"short": short, "long": longs}
    rounds = 1 if quick else 5
    rows = {}
    for label, kw in (("reset", dict(on_empty="reset")), ("skip + obs_noise", dict(on_empty="skip", obs_noise=obs))):
        f = cf.ContextFilter(bank, **kw)
        for sname, zs in sets.items():
            steps = sum(z.shape[0] for z in zs)
            # warm-up: one whole pass (the first passes over a few hundred short trajectories measured up to
            # 1.6x slower than the later ones: allocator and cache warm-up, not the filter)
            [f.run(z, policy) for z in zs]
            dt = best_time(lambda: [f.run(z, policy) for z in zs], rounds)
            rows[f"ctxfilter run() per trajectory, {label} | {sname}"] = dict(
                us_per_model_step=1e6 * dt / (steps * n), us_per_call=1e6 * dt / len(zs), steps=steps, calls=len(zs))
            cf.filter_batch(bank, zs, policy, n_threads=1, **kw)          # warm-up: one whole call
            dt = best_time(lambda: cf.filter_batch(bank, zs, policy, n_threads=1, **kw), rounds)
            rows[f"ctxfilter filter_batch (1 thread), {label} | {sname}"] = dict(
                us_per_model_step=1e6 * dt / (steps * n), us_per_call=1e6 * dt / len(zs), steps=steps, calls=len(zs))
            if label == "reset":
                # results make most fields on first access: the same calls with every per-step field of every
                # result read (context ids and sets, beliefs, per-step log-likelihoods, change points, restarts,
                # skipped steps: what filterpy's MMAE makes too, per-step model probabilities); final_log_mu
                # (the final beliefs, normalised on first access since issue 12) is not among them
                for path, call in (("run() per trajectory", lambda: [f.run(z, policy) for z in zs]),
                                   ("filter_batch (1 thread)",
                                    lambda: cf.filter_batch(bank, zs, policy, n_threads=1, **kw))):
                    dt = best_time(lambda: [(r.context_ids, r.context_sets, r.mu, r.log_likelihoods, r.change_points,
                                            r.restarts, r.skipped) for r in call()], rounds)
                    rows[f"ctxfilter {path}, {label}, fields read | {sname}"] = dict(
                        us_per_model_step=1e6 * dt / (steps * n), us_per_call=1e6 * dt / len(zs), steps=steps,
                        calls=len(zs))
    models = [bank.models[j] for j in idx]
    pri = bank.priors[idx]
    peer_sets = {"short": short[: (10 if quick else 60)], "long": [longs[0][: (200 if quick else 1000)]]}
    for kind, label in (("mmae", "filterpy MMAE"), ("imm", "filterpy IMM")):
        for sname, zs in peer_sets.items():
            steps = sum(z.shape[0] for z in zs)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                dt = best_time(lambda: [_run_filterpy(kind, models, pri, obs.cov, z) for z in zs], rounds)
            rows[f"{label} | {sname}"] = dict(us_per_model_step=1e6 * dt / (steps * n), us_per_call=1e6 * dt / len(zs),
                                              steps=steps, calls=len(zs))
    mean_len = {k: float(np.mean([z.shape[0] for z in v])) for k, v in sets.items()}
    return {"models": int(n), "mean_length": mean_len, "rows": rows}


def _print_speed(name, sp):
    print(f"\n### speed: {name} ({sp['models']} models of the policy; noisy data, true bank; mean length "
          f"{sp['mean_length']['short']:.1f} short / {sp['mean_length']['long']:.0f} long)\n")
    rows = sp["rows"]
    print("| path | trajectories | µs per model-step | µs per call | × filterpy MMAE | × filterpy IMM |")
    print("|---|---|---|---|---|---|")
    for key, r in rows.items():
        path, length = key.rsplit(" | ", 1)
        if path.startswith("filterpy"):
            ratio = " | | "
        else:
            mm = rows[f"filterpy MMAE | {length}"]["us_per_model_step"] / r["us_per_model_step"]
            im = rows[f"filterpy IMM | {length}"]["us_per_model_step"] / r["us_per_model_step"]
            ratio = f" | {mm:,.0f}× | {im:,.0f}×"
        print(f"| {path} | {length} ({r['calls']}) | {r['us_per_model_step']:.4g} | {r['us_per_call']:.4g}{ratio} |")


# ----------------------------------------------------------------------------- main

def _csv(value, allowed, what):
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad:
        raise SystemExit(f"unknown {what} {bad}; choose from {list(allowed)}")
    return items


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run: few trials, one seed")
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--trials", type=int, default=None, help="test trials per controller and seed")
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0 .. N-1 (default 3; --quick 1)")
    ap.add_argument("--systems", type=str, default="figure1,4d-8mode", help="comma-separated subset")
    ap.add_argument("--data", type=str, default="exact,noisy", help="comma-separated subset of exact,noisy")
    ap.add_argument("--banks", type=str, default=",".join(DEFAULT_BANKS),
                    help="comma-separated subset of " + ",".join(BANKS))
    ap.add_argument("--no-peers", action="store_true", help="skip filterpy in the accuracy tables")
    ap.add_argument("--no-probe", action="store_true", help="skip the outlier probe")
    ap.add_argument("--no-speed", action="store_true", help="skip the speed tables")
    ap.add_argument("--speed-only", action="store_true", help="only the speed tables")
    args = ap.parse_args(argv)
    n_test = args.trials or (6 if args.quick else 300)
    seeds = list(range(args.seeds or (1 if args.quick else 3)))
    n_train = {"figure1": 12 if args.quick else 40, "4d-8mode": 24 if args.quick else 80}
    all_systems = _systems()
    systems = {k: all_systems[k] for k in _csv(args.systems, all_systems, "system")}
    datas = _csv(args.data, ("exact", "noisy"), "data")
    banks = [BANKS[b] for b in _csv(args.banks, BANKS, "bank")]
    results = {"config": {"n_test": n_test, "seeds": seeds, "n_train": n_train, "stay": STAY, "carry": CARRY,
                          "quick": args.quick, "systems": list(systems), "data": datas, "banks": banks,
                          "peers": not args.no_peers}, "conditions": {}}
    pooled = {}
    t_start = time.time()
    for sname, (system, sigma_w) in ({} if args.speed_only else systems).items():
        n_modes = len(system.bank)
        for data in datas:
            for bname in banks:
                key = f"{sname} | {data} | {bname}"
                per_seed = []
                for seed in seeds:
                    merged = {}
                    for policy, sw in sigma_w.items():
                        obs = _obs_noise(sw, system.dim)
                        rng = np.random.default_rng([seed, len(sname), policy])
                        trials, exact, noisy = _trials(system, policy, n_test, rng, obs)
                        zs = exact if data == "exact" else noisy
                        truth = [t.annotations["model"] for t in trials]
                        if bname == "true":
                            bank, mode_of = system.bank, list(range(n_modes))
                        else:
                            trng = np.random.default_rng([1000 + seed, len(sname), policy])
                            ttr, tex, tno = _trials(system, policy, n_train[sname], trng, obs)
                            src = tex if data == "exact" else tno
                            train = [cf.Trial(z, policy, t.annotations) for z, t in zip(src, ttr)]
                            bank = _fitted(train, obs, data == "noisy", bname)
                            mode_of = _mode_map(bank, [t.annotations["model"] for t in train])
                        r = _condition(bank, mode_of, n_modes, bank.policies[0] if bname != "true" else policy, zs,
                                       truth, obs, sw, data == "noisy", peers=not args.no_peers)
                        for meth, m in r.items():
                            merged.setdefault(meth, []).append(m)
                    per_seed.append(merged)
                # pool the controllers and seeds (trial-weighted)
                table = {}
                for meth in per_seed[0]:
                    ms = [m for ps in per_seed for m in ps[meth]]
                    agg = {}
                    for c in ms[0]:
                        if c == "final_per_trial":
                            agg[c] = [x for m in ms for x in m[c]]
                        elif c in ("restarted_trials", "skipped_steps"):
                            agg[c] = int(sum(m[c] for m in ms))
                        else:
                            agg[c] = float(np.nanmean([m[c] for m in ms]))
                    agg["acc_final_per_seed"] = [float(np.mean([x for m in ps[meth] for x in m["final_per_trial"]]))
                                                 for ps in per_seed]
                    table[meth] = agg
                pooled[key] = table
                _print_table(key, table)
                print("per-seed final accuracy: " + "; ".join(f"{m}: " + ", ".join(f"{v:.3f}" for v in d["acc_final_per_seed"])
                                                              for m, d in table.items()))
                print(f"(elapsed {time.time() - t_start:.0f} s)", flush=True)
    # paired differences of final accuracy on the shared trials
    diffs = {}
    for key, table in pooled.items():
        best = "skip + obs_noise" if "skip + obs_noise" in table else "skip"
        for peer in ("filterpy MMAE", "filterpy IMM"):
            for mine in (best, "skip+carry + obs_noise" if best.endswith("obs_noise") else "skip+carry", "reset"):
                if mine in table and peer in table:
                    diffs[f"{key} | {mine} - {peer}"] = paired_difference(table[mine]["final_per_trial"],
                                                                         table[peer]["final_per_trial"])
        # fitted bank against the true bank (hidden-information reference), same method, same test trials
        sname, data, bname = key.split(" | ")
        ref = pooled.get(f"{sname} | {data} | true")
        if bname != "true" and ref is not None:
            for meth in ("reset", best, "filterpy MMAE"):
                if meth in table and meth in ref:
                    diffs[f"{key} | {meth} - true bank {meth}"] = paired_difference(table[meth]["final_per_trial"],
                                                                                   ref[meth]["final_per_trial"])
    if diffs:
        print("\n### paired differences of final accuracy (mean, 95% CI over shared test trials)\n")
    for k, v in diffs.items():
        print(f"- {k}: {v['mean']:+.4f} [{v['ci95'][0]:+.4f}, {v['ci95'][1]:+.4f}]")
    probe = {}
    if not (args.no_probe or args.speed_only):
        for sname, (system, sigma_w) in systems.items():
            probe[sname] = _outlier_probe(system, sigma_w, 6 if args.quick else 60,
                                          np.random.default_rng([77, len(sname)]))
        print("\n### outlier probe: belief of the true mode (mean; min) — before / at the 4σ outlier / next / end\n")
    for sname, per in probe.items():
        for pol, rows in per.items():
            for meth, v in rows.items():
                print(f"- {sname} {pol} {meth}: {v['before']:.3f} / {v['at_outlier']:.3f} "
                      f"(min {v['min_at_outlier']:.3f}) / {v['next']:.3f} / {v['end']:.3f} (min {v['min_end']:.3f})")
    speed = {}
    if not args.no_speed:
        for sname, (system, sigma_w) in systems.items():
            policy = min(sigma_w)
            speed[sname] = _speed(system, policy, sigma_w[policy], args.quick, np.random.default_rng([99, len(sname)]))
            _print_speed(f"{sname}, policy {policy}", speed[sname])
    results.update(tables={k: {m: {c: v for c, v in d.items()} for m, d in t.items()} for k, t in pooled.items()},
                   paired=diffs, outlier=probe, speed=speed)
    if args.json:
        tmp = Path(args.json).with_suffix(".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.replace(args.json)
    print(f"\ndone in {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
