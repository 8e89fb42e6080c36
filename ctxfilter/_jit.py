"""The one place that sets numba's options, so kernels never drift apart — and numba loaded on first use.

``cache=True`` keeps compiled kernels on disk between sessions; ``error_model="numpy"``
makes division by zero give inf/nan like NumPy instead of raising inside a kernel
(kernels are written so that this never happens on validated input); ``fastmath`` is
off on purpose: the filter's membership tests rely on IEEE comparisons being exact and
on sums being evaluated in the written order.

Importing numba costs about 0.2 s, most of ``import ctxfilter`` — and many sessions never
call a kernel (loading a bank, plotting, the CLI's ``--help``).  So :func:`njit`, while
numba is not loaded yet, returns a :class:`Lazy` stand-in: the first call of any kernel
(or a look at one of its attributes) imports numba, makes the real dispatcher of every
kernel defined so far, and puts each in place of its stand-in in the modules' globals —
so kernels calling kernels see real dispatchers when numba compiles them, and
``module.kernel`` is the dispatcher itself from then on (no forwarding cost).  Kernels
defined after that are made directly.  :data:`prange`, :func:`bits_of` and
:func:`float_of` are stand-ins of the same kind, for numba's ``prange`` and two
intrinsics.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.resources
import os
import sys
import threading
from pathlib import Path
from types import FunctionType
from typing import Any

_OPTIONS = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)
_ROOT = Path(__file__).resolve().parent        # the package: every kernel's cache entry is stamped with it

_pending: list[Lazy] = []          # stand-ins not made yet, in order of definition
_loaded = False                    # numba imported: new kernels are made directly
_ready = False                     # every stand-in made and swapped into the modules' globals
_lock = threading.RLock()          # one thread loads; the others wait for the swap to finish


class Lazy:
    """Stand-in for a numba object made on first use (see the module notes)."""

    def __init__(self, make, like=None, globals_=None):
        self._make = make
        self._real = None
        self.__wrapped__ = like
        self.__name__ = getattr(like, "__name__", "lazy")
        self.__qualname__ = getattr(like, "__qualname__", self.__name__)
        self.__doc__ = getattr(like, "__doc__", None)
        self.__module__ = getattr(like, "__module__", __name__)
        self._globals = globals_
        _pending.append(self)

    def real(self):
        """The numba object (numba imported and every pending stand-in made, if not done yet).

        Handed out only once every stand-in has been swapped for its real object: a kernel
        compiled earlier would see stand-ins among its callees' globals (a numba typing error
        that numba would keep for the rest of the process)."""
        if not _ready or self._real is None:
            load()
        return self._real

    def __call__(self, *args, **kwargs):
        return self.real()(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self.real(), name)

    def __reduce__(self):
        return (_resolve, (self.__module__, self.__qualname__))

    def __repr__(self):
        return f"<lazy numba object {self.__qualname__}{' (made)' if self._real is not None else ''}>"


def load():
    """Import numba and make every pending kernel (idempotent, thread-safe); returns the numba module."""
    global _loaded, _ready
    import numba
    if _ready and not _pending:
        return numba
    with _lock:
        if not _loaded:
            _stamp_the_cache()
        _loaded = True
        todo: list[Lazy] = []
        while _pending:                      # (a module imported meanwhile may add stand-ins)
            batch = list(_pending)
            del _pending[:len(batch)]
            for lz in batch:
                if lz._real is None:
                    lz._real = lz._make()
            todo.extend(batch)
        # every module that defined a kernel, and every ctxfilter module (those that imported one
        # by name): their stand-ins become the real objects
        spaces = {id(g): g for g in (lz._globals for lz in todo) if g is not None}
        spaces[id(globals())] = globals()
        for name, mod in list(sys.modules.items()):
            if (name == "ctxfilter" or name.startswith("ctxfilter.")) and mod is not None:
                g = vars(mod)
                spaces[id(g)] = g
        for g in spaces.values():
            for key, value in list(g.items()):
                if isinstance(value, Lazy) and value._real is not None:
                    g[key] = value._real
        _ready = True
    return numba


def _py_files(node: Any, prefix: str = ""):
    """``(relative path, node)`` of every regular ``.py`` file under a directory or a zip's folder, in order.

    Works on anything with ``iterdir`` / ``is_dir`` / ``is_file`` / ``read_bytes``: a
    :class:`~pathlib.Path`, or the :mod:`importlib.resources` view of a package inside a zip
    (where globbing the file system finds nothing).  What is not a readable regular file
    is skipped: an editor's lock file (``.#_kernels.py``, a dangling symlink, review 13 #1),
    a symlinked folder (no loops), ``__pycache__``.
    """
    for child in sorted(node.iterdir(), key=lambda c: c.name):
        if getattr(child, "is_symlink", lambda: False)() and child.is_dir():
            continue
        if child.is_dir():
            if child.name != "__pycache__":
                yield from _py_files(child, prefix + child.name + "/")
        elif child.name.endswith(".py") and child.is_file():
            yield prefix + child.name, child


def package_stamp(root: Any = None) -> str:
    """SHA-256 of every ``.py`` file of the package (relative paths and contents, in order).

    ``root``: the package's folder (a path, or an :mod:`importlib.resources` traversable);
    by default the installed package itself, wherever it lives — a folder or a zip
    (review 13 #2: a zipped install hashed nothing before, so its stamp changed with nothing).
    """
    if root is None:
        root = _ROOT if _ROOT.is_dir() else importlib.resources.files(__package__ or "ctxfilter")
    h = hashlib.sha256()
    for rel, node in _py_files(root):
        try:
            data = node.read_bytes()
        except OSError:                   # vanished or unreadable since listed: not part of the package
            continue
        h.update(rel.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _stamp_the_cache() -> None:
    """Make numba's on-disk cache of ctxfilter's kernels depend on the whole package, not one file.

    numba keys a cached kernel on its own source file only, while the machine code it
    stores holds every kernel it calls and every module constant it reads — from other
    files too (``_window``'s streaming kernels call ``_kernels``'; ``rl.foraging``'s loop
    calls ``envs.foraging``'s).  After a change to a callee's file (an upgrade, a merge) the
    caller would load stale code.  Every ctxfilter kernel's cache entry is therefore stamped
    with :func:`package_stamp` as well: any change to the package recompiles its kernels
    once.  (A locator placed before numba's own, for files inside the package only; if
    numba's caching internals are not as expected, its own behaviour is kept.)
    """
    try:
        from numba.core import caching
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # type: ignore[attr-defined]  # older name
        originals = list(impl._locator_classes)
        base = caching._CacheLocator
    except (ImportError, AttributeError):         # another numba: keep its own rule
        return
    if any(getattr(c, "_ctxfilter_stamped", False) for c in originals):
        return
    stamp = package_stamp()
    root = str(_ROOT) + os.sep

    class _PackageStampedLocator(base):           # type: ignore[misc, valid-type]
        _ctxfilter_stamped = True

        def __init__(self, inner):
            self._inner = inner

        def ensure_cache_path(self):
            return self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), stamp)

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            if not os.path.realpath(py_file).startswith(root):
                return None
            for other in originals:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
            return None

    impl._locator_classes = [_PackageStampedLocator, *originals]


def compiled_entry(dispatcher, types: tuple):
    """The compiled entry point of ``dispatcher`` for the argument types ``types``, or None.

    Numba keeps its compiled overloads in ``Dispatcher.overloads`` (a mapping from argument
    types to compile results with an ``entry_point``), an internal attribute: None when it
    is not there, not in that shape, or has no overload for ``types`` — the callers then
    keep the dispatcher, always right.  The entry point skips the dispatcher's typing of
    every argument; it does not check their types, so a caller passes only ``types``.
    """
    try:
        cres = dispatcher.overloads.get(types)
        entry = cres.entry_point if cres is not None else None
    except Exception:                # numba's internals moved
        return None
    return entry if callable(entry) else None


def _resolve(module: str, qualname: str):
    """The object a pickled stand-in names (the real one, numba loaded)."""
    load()
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj.real() if isinstance(obj, Lazy) else obj


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (keyword arguments override); lazy while numba is not loaded."""
    opts = dict(_OPTIONS)
    opts.update(kwargs)

    def decorate(fn):
        if _loaded:
            import numba
            return numba.njit(**opts)(fn)
        return Lazy(lambda: _numba().njit(**opts)(fn), like=fn, globals_=fn.__globals__)

    if args and callable(args[0]) and len(args) == 1:
        return decorate(args[0])
    if args:
        raise TypeError("njit: give options as keywords (the project's kernels have no explicit signatures)")
    return decorate


def _numba():
    return sys.modules.get("numba") or load()


def num_threads() -> int:
    """numba's current number of threads."""
    return load().get_num_threads()


def max_threads() -> int:
    """numba's ``NUMBA_NUM_THREADS`` (the most :func:`set_num_threads` accepts)."""
    return load().config.NUMBA_NUM_THREADS


def set_num_threads(n: int) -> None:
    load().set_num_threads(n)


def _make_prange():
    import numba
    return numba.prange


def _make_bits_of():
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def bits_of(typingctx, x):
        """The IEEE-754 bit pattern of a float64, as an int64."""
        if x != types.float64:
            return None

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.IntType(64))
        return types.int64(types.float64), codegen
    return bits_of


def _make_float_of():
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def float_of(typingctx, i):
        """The float64 whose IEEE-754 bit pattern is the int64 ``i``."""
        if i != types.int64:
            return None

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.DoubleType())
        return types.float64(types.int64), codegen
    return float_of


def _make_borrowed():
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def borrowed(typingctx, a):
        """A view of the array ``a`` that holds no reference to its memory (a null meminfo)."""
        if not isinstance(a, types.Array):
            return None

        def codegen(context, builder, signature, args):
            view = context.make_array(signature.args[0])(context, builder, value=args[0])
            view.meminfo = cgutils.get_null_value(view.meminfo.type)
            return view._getvalue()
        return a(a), codegen
    return borrowed


prange = Lazy(_make_prange)
"""numba's ``prange`` (a stand-in until numba is loaded; only kernels use it)."""

# Bit reinterpretation between float64 and int64 (no conversion, no memory round trip),
# for the exponent-field arithmetic of the kernels' exp.
bits_of = Lazy(_make_bits_of)
"""The IEEE-754 bit pattern of a float64, as an int64 (a numba intrinsic: kernels only)."""
float_of = Lazy(_make_float_of)
"""The float64 whose IEEE-754 bit pattern is the int64 ``i`` (a numba intrinsic: kernels only)."""
# numba increfs and decrefs (atomically: a locked instruction, which waits for every pending
# store) each array argument of a call, inlined or not; in a loop of a few hundred cycles per
# step that is a tenth of the time.  A view with a null meminfo makes those a test of a null
# pointer.  Only for views of arrays that stay alive for the view's whole life (a kernel's own
# arguments: the caller holds them), and never returned or stored.
borrowed = Lazy(_make_borrowed)
"""A view of an array that holds no reference to its memory (a numba intrinsic: kernels only; see above)."""


def clone(kernel, name: str, **replace):
    """A new dispatcher of ``kernel``'s code under the name ``name``, with some of its globals replaced.

    The kernel's Python code is compiled again (with the kernel's own options, cached on disk
    under ``name``) seeing ``replace[g]`` wherever it names the global ``g``: a kernel
    specialised by the callees it reaches, compiled only when first called.  Numba is loaded.
    """
    numba = load()
    real = kernel.real() if isinstance(kernel, Lazy) else kernel
    py = real.py_func
    space = dict(py.__globals__)
    for key, value in replace.items():
        if key not in space:
            raise KeyError(f"clone: {py.__qualname__} has no global {key!r}")
        space[key] = value.real() if isinstance(value, Lazy) else value
    fn = FunctionType(py.__code__, space, name, py.__defaults__, py.__closure__)
    fn.__qualname__ = name
    fn.__module__ = py.__module__
    fn.__doc__ = py.__doc__
    opts = dict(_OPTIONS)           # (cache is not among a dispatcher's target options)
    opts.update((k, v) for k, v in real.targetoptions.items() if k != "nopython")      # (njit sets it; passing it warns)
    return numba.njit(**opts)(fn)
