"""The benchmark scripts' one timing helper: the shortest of a few timed rounds.

The machines these run on are shared: process CPU time (the default clock) is the
process's own, and the shortest round is the one least disturbed.  Not part of the
package; the scripts import it from their own folder.
"""

from __future__ import annotations

import gc
import time


def best_time(fn, rounds, *, inner=1, clock=time.process_time, warm=False, collect=False, gc_off=False,
              budget=None):
    """The shortest time of one call of ``fn`` over ``rounds`` rounds of ``inner`` calls each (seconds per call).

    ``warm``: one untimed call first; ``collect``: ``gc.collect()`` before each round (outside the
    timing); ``gc_off``: the garbage collector off while the rounds run (on again after, whatever
    happens); ``budget``: stop after a round that took longer than this many seconds (long cases:
    fewer rounds).  ``clock``: ``time.process_time`` by default; ``time.perf_counter`` for wall time.
    """
    if warm:
        fn()
    best = float("inf")
    was_on = gc.isenabled()
    if gc_off:
        gc.disable()
    try:
        for _ in range(rounds):
            if collect:
                gc.collect()
            t = clock()
            for _ in range(inner):
                fn()
            dt = (clock() - t) / inner
            best = min(best, dt)
            if budget is not None and dt * inner > budget:
                break
    finally:
        if gc_off and was_on:
            gc.enable()
    return best
