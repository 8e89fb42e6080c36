"""Cold compile of the skip path: CPU time of a first skip run() and a first skip filter_batch (figure 1).

Run with a fresh ``NUMBA_CACHE_DIR`` and ``PYTHONPATH`` set to the tree to measure, e.g.
``NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=/work/wt2 python cold_compile.py wt2``.
"""

import sys
import time

t0 = time.process_time()
import numpy as np  # noqa: E402

import ctxfilter as cf  # noqa: E402
from ctxfilter.systems import figure1  # noqa: E402

system = figure1()
bank = system.bank
z = system.sample_trials(0, 1, np.random.default_rng(0))[0].observations.copy()
obs = cf.BoxTruncatedGaussian(np.full(2, 0.0075), np.full(2, 0.0225))
f = cf.ContextFilter(bank, on_empty="skip", obs_noise=obs)
t1 = time.process_time()
f.run(z, 0)
t2 = time.process_time()
cf.filter_batch(bank, [z, z], 0, on_empty="skip", obs_noise=obs, n_threads=1)
t3 = time.process_time()
print(f"{sys.argv[1] if len(sys.argv) > 1 else 'tree'}: import+setup {t1 - t0:.2f} s, first skip run() "
      f"{t2 - t1:.2f} s CPU, first skip filter_batch {t3 - t2:.2f} s CPU")
