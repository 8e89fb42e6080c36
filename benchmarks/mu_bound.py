"""What bounds ``run(return_mu=True)`` at d = 2: a hot-loop step's parts alone, per model-step.

Usage (from the repository root)::

    python benchmarks/mu_bound.py [--T 20000] [--rounds 3] [--json out.json]

On the worst-case bank of ``filter_throughput.py`` (64 phase-plane models, every one alive),
in ns per step of 64 models (process CPU time, best of 5, in each of ``--rounds`` rounds):

* ``run_mu1`` / ``run_mu0``: ``ContextFilter.run`` with and without beliefs (the whole call:
  validation, the 10 MB beliefs array, the kernel ``run_plane``, the result);
* ``normalise_record``: the normalisation of a step with beliefs on alone —
  ``_normalise_rows(log_b, mx, mu, t, record=True, normalise=True)`` called once per step from
  a compiled loop (pass 1: ``exp(log_b - mx)`` into the beliefs row, the four-lane sum, ``log``;
  pass 2: ``log_b - lse``, its ``exp`` into the row, the subnormal count);
* ``normalise_only`` (pass 1 and a subtraction pass) and ``record_only`` (pass 2 alone);
* ``exp_only``: 64 of the kernels' ``exp`` (``_exp_fast``) into a row, nothing else — the
  arithmetic both passes repeat.

``run_mu1 - run_mu0`` is what beliefs cost a step; ``normalise_record`` is most of it.
Nothing is asserted; exit status 0.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import ctxfilter as cf  # noqa: E402
from ctxfilter import _jit  # noqa: E402
from ctxfilter import _kernels as K  # noqa: E402
from filter_throughput import check_all_alive, master_models, simulate  # noqa: E402
from _timing import best_time  # noqa: E402


def _loops():
    nj = _jit.njit(cache=False)

    @nj
    def normalise(log_b0, mu, record, normalise):
        n = log_b0.shape[0]
        log_b = log_b0.copy()
        tot = 0.0
        for t in range(mu.shape[0]):
            for k in range(n):
                log_b[k] = log_b0[k] + 1e-3 * (t & 7)      # a fresh unnormalised step (no drift, nothing dies)
            mx = K._max4(log_b) if normalise else 0.0
            tot += K._normalise_rows(log_b, mx, mu, t, record, normalise, np.int64(0))
        return tot

    @nj
    def exp_only(log_b0, mu):
        n = log_b0.shape[0]
        for t in range(mu.shape[0]):
            s = 1e-3 * (t & 7)
            for k in range(n):
                mu[t, k] = K._exp_fast(log_b0[k] - s)
        return mu[0, 0]

    @nj
    def refill(log_b0, mu):
        n = log_b0.shape[0]
        for t in range(mu.shape[0]):
            for k in range(n):
                mu[t, k] = log_b0[k] + 1e-3 * (t & 7)
        return mu[0, 0]
    return normalise, exp_only, refill




def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    T = args.T
    models = master_models(2)[0]
    bank = cf.ModelBank(models[:64])
    zs = simulate(models[0], T, np.random.default_rng(12))
    f = cf.ContextFilter(bank)
    res = f.run(zs, 0, return_mu=True)
    check_all_alive(res, 64, "run d=2")
    check_all_alive(f.run(zs, 0, return_mu=False), 64, "run d=2")
    log_b0 = np.log(res.mu[T // 2])                    # a step's beliefs, unnormalised below by a shift
    normalise, exp_only, refill = _loops()
    mu = np.empty((T, 64))
    normalise(log_b0, mu[:4], True, True)
    exp_only(log_b0, mu[:4])
    refill(log_b0, mu[:4])
    yes, no = True, False
    cases = {
        "run_mu1": lambda: f.run(zs, 0, return_mu=True),
        "run_mu0": lambda: f.run(zs, 0, return_mu=False),
        "normalise_record": lambda: normalise(log_b0, mu, yes, yes),
        "normalise_only": lambda: normalise(log_b0, mu, no, yes),
        "record_only": lambda: normalise(log_b0, mu, yes, no),
        "exp_only": lambda: exp_only(log_b0, mu),
        "loop_alone": lambda: refill(log_b0, mu),
    }
    got = {k: [] for k in cases}
    for _ in range(args.rounds):
        for k, fn in cases.items():
            got[k].append(best_time(fn, 5) / T * 1e9)
    print(f"d = 2, n = 64, T = {T}: ns per step (64 model-steps), median of {args.rounds} rounds (each the best of 5)")
    med = {k: statistics.median(v) for k, v in got.items()}
    for k, v in got.items():
        print(f"  {k:18s} {med[k]:7.1f}   rounds {' '.join(f'{x:.1f}' for x in v)}")
    print(f"  beliefs cost a step {med['run_mu1'] - med['run_mu0']:.1f} ns; the normalisation with beliefs alone "
          f"{med['normalise_record']:.1f} ns, of which 128 exps alone ~{2 * med['exp_only']:.1f} ns "
          f"(the harness loop's own refill of the row: {med['loop_alone']:.1f} ns)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"T": T, "rounds": got, "median": med}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
