import sys, time
t0 = time.process_time()
import numpy as np
import ctxfilter as cf
from ctxfilter.systems import figure1
sysm = figure1()
bank = sysm.bank
z = sysm.sample_trials(0, 1, np.random.default_rng(0))[0].observations.copy()
obs = cf.BoxTruncatedGaussian(np.full(2, 0.0075), np.full(2, 0.0225))
f = cf.ContextFilter(bank, on_empty="skip", obs_noise=obs)
t1 = time.process_time()
f.run(z, 0)
t2 = time.process_time()
cf.filter_batch(bank, [z, z], 0, on_empty="skip", obs_noise=obs, n_threads=1)
t3 = time.process_time()
print(f"{sys.argv[1]}: import+setup {t1 - t0:.2f} s, first skip run() {t2 - t1:.2f} s CPU, first skip filter_batch {t3 - t2:.2f} s CPU")
