"""A/B of one row: figure 1's short trials, reset run() per trial, this tree against /work/main, in one process.

15 interleaved rounds, best of 3 passes over 300 trials each (process CPU time); main's package is
copied under the name ``ctxother``.  Run from the repository root with ``PYTHONPATH`` set to it.
"""

import gc
import os
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.getcwd(), "benchmarks"))
tmp = tempfile.mkdtemp()
shutil.copytree("/work/main/ctxfilter", os.path.join(tmp, "ctxother"), ignore=shutil.ignore_patterns("__pycache__"))
sys.path.insert(0, tmp)
import ctxfilter as new  # noqa: E402
import ctxfilter.systems  # noqa: E402, F401
import ctxother as old  # noqa: E402
import ctxother.systems  # noqa: E402, F401
import vs_filterpy as vf  # noqa: E402

system, sw = vf._systems()["figure1"]
obs = vf._obs_noise(sw[0], 2)
_, _, short = vf._trials(system, 0, 300, np.random.default_rng([99, 7]), obs)
fs = {"this": new.ContextFilter(new.systems.figure1().bank), "main": old.ContextFilter(old.systems.figure1().bank)}
for f in fs.values():
    [f.run(z, 0) for z in short]
rec: dict = {k: [] for k in fs}
for r in range(15):
    for who in (("this", "main") if r % 2 == 0 else ("main", "this")):
        f = fs[who]
        gc.collect()
        b = 1e9
        for _ in range(3):
            t = time.process_time()
            [f.run(z, 0) for z in short]
            b = min(b, time.process_time() - t)
        rec[who].append(b / 300 * 1e6)
ratio = [m / t for t, m in zip(rec["this"], rec["main"])]
med_t, med_m = statistics.median(rec["this"]), statistics.median(rec["main"])
print(f"reset run() per trial, figure 1 short: this {med_t:.3f} main {med_m:.3f} us; gain median "
      f"{statistics.median(ratio):.3f}x range {min(ratio):.2f}-{max(ratio):.2f}")
shutil.rmtree(tmp)
