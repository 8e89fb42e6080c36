"""numba loaded on first use (ctxfilter._jit): ``import ctxfilter`` imports neither numba nor scipy,
the first kernel call makes every kernel, and kernels are numba dispatchers from then on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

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


def test_first_calls_from_threads_and_no_stand_in_left():
    """Several threads make the process's first kernel calls at once (one loads, the others wait for
    the swap), every ctxfilter module's stand-ins are replaced (also names imported from another
    module), and a stand-in pickles to its kernel."""
    got = _child("""
        import json, pickle, sys, threading
        import numpy as np
        import ctxfilter as cf
        import ctxfilter._kernels as K
        from ctxfilter._jit import Lazy
        norm = K.normalise                                  # captured before numba is loaded
        blob = pickle.dumps(K.run_one)
        bank = cf.ModelBank([cf.LinearPhaseModel([[0.5]], [0.0], cf.UniformNoise([1.0]), cf.Box([-5], [5]))])
        out, errs = [None] * 6, []
        def work(i):
            try:
                if i % 2:
                    out[i] = [sorted(s) for s in cf.ContextFilter(bank).run([[0.0], [0.2], [0.1]], 0).contexts()]
                else:
                    v = np.array([0.0, np.log(3.0)])
                    norm(v, np.empty(K.work_shape(1, 2)))
                    out[i] = v.tolist()
            except Exception as e:
                errs.append(repr(e))
        ts = [threading.Thread(target=work, args=(i,)) for i in range(6)]
        for t in ts: t.start()
        for t in ts: t.join()
        left = sorted(f"{n}.{k}" for n, m in list(sys.modules.items()) if n.startswith("ctxfilter")
                      for k, v in vars(m).items() if isinstance(v, Lazy))
        print(json.dumps({"errs": errs, "out": out, "left": left,
                          "pickled": type(pickle.loads(blob)).__name__}))
    """)
    assert got["errs"] == [], got["errs"]
    assert all(o == [[0], [0], [0]] for o in got["out"][1::2])
    for o in got["out"][0::2]:
        np.testing.assert_allclose(o, [np.log(0.25), np.log(0.75)], rtol=1e-15)
    assert got["left"] == [], got["left"]
    assert got["pickled"] == "CPUDispatcher"


def test_every_kernels_cache_entry_is_stamped_with_the_whole_package(tmp_path):
    """Review 12 #10: numba keys a cached kernel on its own file, but the machine code it keeps holds its
    callees from other files (_window's streaming kernels call _kernels'): after a change to _kernels.py
    alone the windowed update() kept the old densities.  Each ctxfilter kernel's entry now carries a stamp
    of the whole package as well."""
    import shutil
    from pathlib import Path

    import numba
    from numba.core import caching

    from ctxfilter import _jit, _window

    _jit.load()
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    assert getattr(impl._locator_classes[0], "_ctxfilter_stamped", False)      # active with this numba
    for kernel in (_window.observe_linear, _window.observe_markov):
        locator = kernel._cache._impl.locator
        own, package = locator.get_source_stamp()
        assert package == _jit.package_stamp()
        assert own == type(locator._inner).get_source_stamp(locator._inner)
    # any change to any file of the package changes the stamp
    copy = tmp_path / "ctxfilter"
    shutil.copytree(Path(_jit.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = _jit.package_stamp(copy)
    assert before == _jit.package_stamp()
    with open(copy / "_kernels.py", "a") as fh:
        fh.write("\n# edited\n")
    assert _jit.package_stamp(copy) != before
    # functions outside the package keep numba's own locator
    mod = tmp_path / "elsewhere.py"
    mod.write_text("def f(x):\n    return x + 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import elsewhere
        disp = numba.njit(cache=True)(elsewhere.f)
        disp.enable_caching()
        assert not getattr(type(disp._cache._impl.locator), "_ctxfilter_stamped", False)
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("elsewhere", None)


def test_the_stamp_skips_dangling_links_and_reads_a_zipped_package(tmp_path):
    """Review 13 #1: an editor's lock file (``.#_kernels.py``, a dangling symlink) made the stamp, and so the
    first kernel call of every process, fail with FileNotFoundError.  #2: inside a zip the stamp globbed
    nothing (the SHA-256 of no bytes), so a zipped install kept numba's one-file rule and its stale code."""
    import os
    import shutil
    import zipfile
    from pathlib import Path

    from ctxfilter import _jit

    here = _jit.package_stamp()
    copy = tmp_path / "pkg" / "ctxfilter"
    shutil.copytree(Path(_jit.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    os.symlink("user@host.1234:1700000000", copy / ".#_kernels.py")            # dangling
    os.symlink(copy, copy / "loop")                                             # a folder loop
    assert _jit.package_stamp(copy) == here
    archive = tmp_path / "ctx.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in sorted(copy.rglob("*")):
            if path.is_file() and not path.is_symlink():
                zf.write(path, path.relative_to(copy.parent).as_posix())
    assert _jit.package_stamp(zipfile.Path(archive, "ctxfilter/")) == here
    with zipfile.ZipFile(archive, "a") as zf:
        zf.writestr("ctxfilter/_kernels_extra.py", "# edited\n")
    assert _jit.package_stamp(zipfile.Path(archive, "ctxfilter/")) != here
