"""numba loaded on first use (ctxfilter._jit): ``import ctxfilter`` imports neither numba nor scipy,
the first kernel call makes every kernel, and kernels are numba dispatchers from then on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _child(code: str) -> dict:
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_loads_neither_numba_nor_scipy():
    got = _child("""
        import json, sys
        import ctxfilter as cf
        import ctxfilter._kernels as K
        before = {m: m in sys.modules for m in ("numba", "llvmlite", "scipy", "scipy.sparse", "scipy.special")}
        lazy = type(K.run_one).__name__
        bank = cf.ModelBank([cf.LinearPhaseModel([[0.5]], [0.0], cf.UniformNoise([1.0]), cf.Box([-5], [5]))])
        res = cf.ContextFilter(bank).run([[0.0], [0.2], [0.1]], 0)
        print(json.dumps({"before": before, "lazy": lazy, "after": "numba" in sys.modules,
                          "real": type(K.run_one).__name__, "step": type(K.step).__name__,
                          "prange": K.prange.__module__, "sets": [sorted(s) for s in res.contexts()]}))
    """)
    assert not any(got["before"].values()), got["before"]
    assert got["lazy"] == "Lazy"
    assert got["after"] and got["real"] == "CPUDispatcher" and got["step"] == "CPUDispatcher"
    assert got["prange"].startswith("numba")
    assert got["sets"] == [[0], [0], [0]]


def test_a_stand_in_forwards_attributes_and_calls():
    from ctxfilter import _jit

    @_jit.njit
    def twice(x):
        return 2 * x

    assert twice(21) == 42
    assert callable(getattr(twice, "py_func", twice))     # a dispatcher's attribute (numba may be loaded already)
    assert (twice.py_func if isinstance(twice, _jit.Lazy) else twice.py_func)(4) == 8
