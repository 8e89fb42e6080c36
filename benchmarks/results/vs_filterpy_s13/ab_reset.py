import os, sys, shutil, tempfile, time, gc, statistics
sys.path.insert(0, "/work/wt2/benchmarks")
tmp = tempfile.mkdtemp()
shutil.copytree("/work/main/ctxfilter", os.path.join(tmp, "ctxother"), ignore=shutil.ignore_patterns("__pycache__"))
sys.path.insert(0, tmp)
import numpy as np
import ctxfilter as new, ctxfilter.systems
import ctxother as old, ctxother.systems
import vs_filterpy as vf
system, sw = vf._systems()["figure1"]
obs = vf._obs_noise(sw[0], 2)
_, _, short = vf._trials(system, 0, 300, np.random.default_rng([99, 7]), obs)
fs = {"this": new.ContextFilter(new.systems.figure1().bank), "main": old.ContextFilter(old.systems.figure1().bank)}
for f in fs.values():
    [f.run(z, 0) for z in short]
rec = {k: [] for k in fs}
for r in range(15):
    for who in (("this", "main") if r % 2 == 0 else ("main", "this")):
        f = fs[who]
        gc.collect()
        b = 1e9
        for _ in range(3):
            t = time.process_time(); [f.run(z, 0) for z in short]; b = min(b, time.process_time() - t)
        rec[who].append(b / 300 * 1e6)
ratio = [m / t for t, m in zip(rec["this"], rec["main"])]
print("reset run() per trial, figure 1 short: this %.3f main %.3f us; gain median %.3fx range %.2f-%.2f" % (
    statistics.median(rec["this"]), statistics.median(rec["main"]), statistics.median(ratio), min(ratio), max(ratio)))
shutil.rmtree(tmp)
