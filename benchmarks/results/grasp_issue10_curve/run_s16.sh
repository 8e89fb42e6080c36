#!/bin/bash
# §16's runs, in order, one at a time; none started after 22:35 UTC
. /work/venv/bin/activate
export PYTHONPATH=/tmp/s16-export NUMBA_CACHE_DIR=/tmp/s16-export/.numba-cache MPLBACKEND=Agg
cd /tmp/s16-export
OUT=/work/wt1/benchmarks/results/grasp_issue10_curve
run() {  # name learner n choices
  now=$(date -u +%H%M)
  if [ "$now" -ge 2235 ]; then echo "not started $1 at $(date -u)" >> $OUT/run-s16-driver.log; exit 0; fi
  echo "start $1 $(date -u)" >> $OUT/run-s16-driver.log
  { echo "commit 5caebba (export) start $(date -u)"; nice -n 5 python benchmarks/grasp_learning_curve.py --learner $2 --n-learning $3 --choices $4 --json $OUT/$1.json; echo "rc $? end $(date -u)"; } > $OUT/run-$1.log 2>&1
  echo "end $1 $(date -u)" >> $OUT/run-s16-driver.log
}
run grasp-baseline-q-48000-context q 48000 context
run grasp-baseline-sarsa-lambda-48000-paired sarsa-lambda 48000 termination,context
run grasp-baseline-q-48000-termination q 48000 termination
run grasp-baseline-sarsa-lambda-24000-paired sarsa-lambda 24000 context,termination
run grasp-baseline-q-24000-paired q 24000 context,termination
