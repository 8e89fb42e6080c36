"""The filter's figures as an asv suite (the same cases as ``benchmarks/compare_baseline.py``).

``asv continuous 40e04dc HEAD`` builds both commits in virtual environments of their own
and compares every figure; ``asv run --python=same --quick`` times the installed tree.
Worst case throughout: every model stays in the context set (all models share a stable
dynamics up to small perturbations; generous noise bounds and domains).  Only the
public API both commits share is used.
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

import ctxfilter as cf


def _models(d, n, seed=20240611):
    rng = np.random.default_rng([seed, d])
    A0 = rng.standard_normal((d, d))
    A0 *= 0.9 / np.max(np.abs(np.linalg.eigvals(A0)))
    b0 = 0.3 * rng.standard_normal(d)
    box = cf.Box(np.full(d, -100.0), np.full(d, 100.0))
    out = []
    for k in range(n):
        A = A0 if k == 0 else A0 + 0.003 * rng.standard_normal((d, d))
        b = b0 if k == 0 else b0 + 0.01 * rng.standard_normal(d)
        out.append(cf.LinearPhaseModel(A, b, cf.TruncatedGaussian(0.01 * np.eye(d), 10.0), box))
    return out


def _trajectory(model, T, rng, spread=0.0):
    d = model.dim
    y = np.empty((T, d))
    y[0] = np.linalg.solve(np.eye(d) - model.A, model.b) + spread * rng.standard_normal(d)
    W = model.noise.sample(max(T - 1, 1), rng)
    for t in range(1, T):
        y[t] = model.A @ y[t - 1] + model.b + W[t - 1]
    return y


class PerCall:
    """Fixed costs: ``run`` on 20 steps × 8 models, ``update`` at n = 32, ``filter_batch`` per short trajectory."""

    timeout = 600          # setup compiles the kernels when numba's cache is cold

    def setup(self):
        rng = np.random.default_rng(12)
        models = _models(2, 32)
        self.bank8 = cf.ModelBank(models[:8])
        self.z20 = _trajectory(models[0], 20, rng)
        self.f8 = cf.ContextFilter(self.bank8)
        self.f8.run(self.z20, 0)
        self.f8.run(self.z20, 0, return_mu=False)
        self.f32 = cf.ContextFilter(cf.ModelBank(models))
        self.zl = [np.array(z) for z in _trajectory(models[0], 101, rng)]
        self.f32.reset(0, self.zl[0])
        self.f32.update(self.zl[1])
        self.trajs = [_trajectory(models[i % 8], 20, rng, 0.05) for i in range(500)]
        cf.filter_batch(self.bank8, self.trajs[:4], 0, return_mu=False, n_threads=1)

    def time_run_20x8(self):
        self.f8.run(self.z20, 0)

    def time_run_20x8_no_mu(self):
        self.f8.run(self.z20, 0, return_mu=False)

    def time_update_n32_x100(self):
        f = self.f32
        f.reset(0, self.zl[0])
        for z in self.zl[1:]:
            f.update(z)

    def time_filter_batch_500x20x8(self):
        cf.filter_batch(self.bank8, self.trajs, 0, return_mu=False, n_threads=1)


class Throughput:
    """``run`` over 20,000 steps at n = 64 (one core); per d and with/without beliefs."""

    params = ([2, 3, 4, 6], [False, True])
    param_names = ["d", "return_mu"]
    timeout = 300

    def setup(self, d, return_mu):
        rng = np.random.default_rng(5)
        models = _models(d, 64)
        self.f = cf.ContextFilter(cf.ModelBank(models))
        self.zs = _trajectory(models[0], 20000, rng)
        self.f.run(self.zs[:50], 0, return_mu=return_mu)

    def time_run_n64(self, d, return_mu):
        self.f.run(self.zs, 0, return_mu=return_mu)

    def track_ns_per_model_step(self, d, return_mu):
        # (time per model-step, not throughput: asv reads a larger tracked value as a
        # regression, so a throughput would show every gain as "PERFORMANCE DECREASED")
        import time
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            self.f.run(self.zs, 0, return_mu=return_mu)
            best = min(best, time.perf_counter() - t)
        return best / (64 * self.zs.shape[0]) * 1e9
    track_ns_per_model_step.unit = "ns"


_COLD = r"""
import time
t0 = time.process_time()
import numpy as np
import ctxfilter as cf
t1 = time.process_time()
A = np.array([[0.9, 0.1], [-0.1, 0.9]])
bank = cf.ModelBank([cf.LinearPhaseModel(A, [0.1 * k, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 10.0),
                                         cf.Box([-100, -100], [100, 100])) for k in range(8)])
zs = np.cumsum(0.01 * np.random.default_rng(3).standard_normal((20, 2)), axis=0)
cf.ContextFilter(bank).run(zs, 0)
print(t1 - t0, time.process_time() - t0)
"""


class Startup:
    """Fresh processes: ``import ctxfilter``, and everything to a first ``run`` with an empty numba cache (CPU s)."""

    timeout = 600
    number = 1
    repeat = 1

    def _child(self, cache):
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", _COLD], capture_output=True, text=True, env=env, check=True)
        return [float(x) for x in out.stdout.split()]

    def track_cold_first_run_cpu_s(self):
        with tempfile.TemporaryDirectory() as tmp:
            return self._child(tmp)[1]
    track_cold_first_run_cpu_s.unit = "s"

    def track_import_cpu_s(self):
        with tempfile.TemporaryDirectory() as tmp:
            self._child(tmp)
            return min(self._child(tmp)[0] for _ in range(3))
    track_import_cpu_s.unit = "s"
