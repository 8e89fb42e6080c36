"""Input validation shared by the public classes (validate once, at the entry).

The one home of the checks of points, symbols and trajectories: every public entry
point (models, noise, domains, banks, the filter) calls these, so the same input gets
the same message wherever it is given.
"""

from __future__ import annotations

import math
import numbers
import operator

import numpy as np

from .errors import ParameterTypeError, ValidationError

_F64 = np.dtype(np.float64)     # ``a.dtype is _F64``: numpy's float64 dtype is a singleton

MAX_SYMBOLS = 2 ** 31
"""Symbols are integers in ``[0, MAX_SYMBOLS)``: an alphabet has at most 2**31 symbols."""


def fmt(value, limit: int = 80) -> str:
    """A short, one-line rendering of a value for an error message."""
    text = np.array2string(value, threshold=8, edgeitems=2) if isinstance(value, np.ndarray) else repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def float_array(value, name: str, owner: str, *, ndim: int | None = None,
                shape: tuple | None = None, finite: bool = True, allow_nan: bool = False,
                scalar_ok: bool = False) -> np.ndarray:
    """Return ``value`` as a new, read-only C-contiguous float64 array, or raise.

    ``shape`` may contain ``None`` for a free axis.  With ``scalar_ok`` a single number
    stands for the one-element array of the wanted dimension (``ndim``, or ``len(shape)``).
    """
    if isinstance(value, (str, bytes)):
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an array of real numbers; got the string {value!r}.")
    try:
        src = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (TypeError, ValueError) as exc:       # e.g. a ragged sequence
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an array of real numbers; got {fmt(value)} "
            f"({type(value).__name__}).") from exc
    if np.iscomplexobj(src):                     # refused before numpy's ComplexWarning (an error under -W error)
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be real; got complex values.")
    try:
        # a new array: the one just made from a list or tuple (not copied twice), else a copy (np.asarray
        # of another object may share its memory)
        arr = np.ascontiguousarray(src, dtype=np.float64) if isinstance(value, (list, tuple)) \
            else np.array(src, dtype=np.float64, copy=True, order="C")
    except (TypeError, ValueError) as exc:
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an array of real numbers; got {fmt(value)} "
            f"({type(value).__name__}).") from exc
    if scalar_ok and arr.ndim == 0:
        arr = arr.reshape((1,) * (ndim if ndim is not None else len(shape) if shape is not None else 1))
    if ndim is not None and arr.ndim != ndim:
        raise ValidationError(
            f"The {name!r} parameter of {owner} must be {ndim}-dimensional; got shape {arr.shape}.")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise ValidationError(
                f"The {name!r} parameter of {owner} must have shape {want}; got shape {arr.shape}.")
    if finite:
        bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
        if bad.any():
            what = "finite" if not allow_nan else "finite or NaN (missing)"
            raise ValidationError(
                f"The {name!r} parameter of {owner} must be {what}; got {fmt(arr)}.")
    arr.setflags(write=False)
    return arr


def positive_float(value, name: str, owner: str, *, allow_zero: bool = False, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be a real number; got {value!r} ({type(value).__name__}).")
    v = float(value)
    ok = (v >= 0 if allow_zero else v > 0) and (allow_inf or np.isfinite(v)) and not np.isnan(v)
    if not ok:
        want = "non-negative" if allow_zero else "positive"
        if not allow_inf:
            want += " and finite"
        raise ValidationError(f"The {name!r} parameter of {owner} must be {want}; got {value!r}.")
    return v


def unit_interval(value, name: str, owner: str, *, allow_zero: bool = False) -> float:
    """A number in (0, 1] (or [0, 1] with ``allow_zero``)."""
    v = positive_float(value, name, owner, allow_zero=allow_zero)
    if v > 1:
        interval = "[0, 1]" if allow_zero else "(0, 1]"
        raise ValidationError(f"The {name!r} parameter of {owner} must be in {interval}; got {value!r}.")
    return v


def integer(value, name: str, owner: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an integer; got {value!r} ({type(value).__name__}).")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValidationError(f"The {name!r} parameter of {owner} must be >= {minimum}; got {v}.")
    if maximum is not None and v > maximum:
        raise ValidationError(f"The {name!r} parameter of {owner} must be <= {maximum}; got {v}.")
    return v


def flag(value, name: str, owner: str, *, allow_none: bool = False):
    """A real boolean flag (``bool`` or ``numpy.bool_``) -> ``bool``; strings, ints and the like are refused.

    A flag read by truthiness would take ``"no"`` for True and ``0.0`` for False; every public
    boolean parameter goes through here instead.  With ``allow_none``, ``None`` is passed through.
    """
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    want = "True, False or None" if allow_none else "True or False"
    raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a boolean ({want}); "
                             f"got {fmt(value)} ({type(value).__name__}).")


def spd_matrix(value, name: str, owner: str, d: int | None = None,
               scalar_ok: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Validate a symmetric positive-definite matrix; return (matrix, cholesky factor)."""
    arr = float_array(value, name, owner, ndim=2, scalar_ok=scalar_ok)
    if arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a non-empty square matrix; "
                              f"got shape {arr.shape}.")
    if d is not None and arr.shape[0] != d:
        raise ValidationError(f"The {name!r} parameter of {owner} must be {d}x{d}; got shape {arr.shape}.")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValidationError(f"The {name!r} parameter of {owner} must be symmetric; got {fmt(arr)}.")
    sym = 0.5 * (arr + arr.T)
    try:
        chol = np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        chol = None
    if chol is None or not np.all(np.diag(chol) > 0) or not np.all(np.isfinite(chol)):
        eig = np.linalg.eigvalsh(sym)
        raise ValidationError(
            f"The {name!r} parameter of {owner} must be symmetric positive definite; got eigenvalues {fmt(eig)}.")
    sym.setflags(write=False)
    chol.setflags(write=False)
    return sym, chol


def rng_from(seed_or_rng, name: str = "rng", owner: str = "sample") -> np.random.Generator:
    """Normalise ``None`` / int seed / ``Generator`` to a ``Generator``."""
    if isinstance(seed_or_rng, np.random.Generator):
        return seed_or_rng
    if seed_or_rng is None or (isinstance(seed_or_rng, numbers.Integral) and not isinstance(seed_or_rng, bool)):
        if seed_or_rng is not None and seed_or_rng < 0:
            raise ValidationError(f"The {name!r} parameter of {owner} must be a non-negative integer seed (or a "
                                  f"numpy.random.Generator); got {seed_or_rng!r}.")
        return np.random.default_rng(None if seed_or_rng is None else int(seed_or_rng))
    if isinstance(seed_or_rng, np.random.SeedSequence):
        return np.random.default_rng(seed_or_rng)
    raise ParameterTypeError(
        f"The {name!r} parameter of {owner} must be a numpy.random.Generator, an integer seed or None; "
        f"got {type(seed_or_rng).__name__}. (ctxfilter never uses numpy's global random state.)")


def size_tuple(size, owner: str) -> tuple[int, ...]:
    if size is None:
        return ()
    if isinstance(size, numbers.Integral) and not isinstance(size, bool):
        return (integer(size, "size", owner, minimum=0),)
    try:
        return tuple(integer(s, "size", owner, minimum=0) for s in size)
    except TypeError:
        raise ParameterTypeError(f"The 'size' parameter of {owner} must be an int or tuple of ints; got {size!r}.") from None


class ArrayValue:
    """Mixin: equality and hashing from ``_state()``'s arrays (immutable parameter objects)."""

    __slots__ = ()

    def _state(self) -> tuple[dict, dict]:
        raise NotImplementedError

    def _pack(self) -> dict:
        raise NotImplementedError

    def __eq__(self, other):
        if type(self) is not type(other):
            return NotImplemented
        a, b = self._state()[1], other._state()[1]
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)

    def __hash__(self):
        return hash((type(self).__name__,) + tuple(np.asarray(v).tobytes() for v in self._state()[1].values()))


# ----------------------------------------------------------------------------- points and symbols
def points(w, d: int, owner: str, name: str) -> tuple[np.ndarray, bool]:
    """One point ``(d,)`` or many ``(N, d)`` -> ``((N, d) float array, single)``."""
    if (isinstance(w, (list, tuple)) and holds_bool(w)) or (isinstance(w, np.ndarray) and w.dtype == np.bool_):
        # (review 12 #14: read as 1.0 / 0.0 otherwise)
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must hold numbers; got booleans.")
    arr = float_array(w, name, owner)
    if arr.ndim == 1 and arr.shape[0] == d:
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == d:
        return arr, False
    if d == 1 and arr.ndim == 0:
        return arr.reshape(1, 1), True
    raise ValidationError(f"The {name!r} parameter of {owner} must have shape ({d},) or (N, {d}); got shape {arr.shape}.")


def symbol(s, n_symbols: int, owner: str, name: str) -> int:
    """One integer symbol in ``[0, n_symbols)`` (an integral float is accepted; a bool is not)."""
    if isinstance(s, (bool, np.bool_)) or not isinstance(s, (numbers.Integral, np.integer)):
        if isinstance(s, (numbers.Real, np.floating)) and not isinstance(s, (bool, np.bool_)) \
                and math.isfinite(float(s)) and float(s).is_integer():
            s = int(float(s))
        else:
            raise ParameterTypeError(f"The {name!r} parameter of {owner} must be an integer symbol; got {s!r}.")
    s = int(s)
    if not 0 <= s < n_symbols:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a symbol in [0, {n_symbols}); got {s}.")
    return s


def symbols(s, n_symbols: int, owner: str, name: str) -> np.ndarray:
    """An array of integer symbols in ``[0, n_symbols)`` -> int64 array (same shape)."""
    arr = np.asarray(s)
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must hold integer symbols; got dtype {arr.dtype}.")
    if np.issubdtype(arr.dtype, np.floating):
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValidationError(f"The {name!r} parameter of {owner} must hold integer symbols; got {fmt(arr)}.")
    # range check on the values themselves, before any integer conversion can wrap them
    if np.any((arr < 0) | (arr >= n_symbols)):
        raise ValidationError(f"The {name!r} parameter of {owner} must hold symbols in [0, {n_symbols}); got {fmt(arr)}.")
    return arr.astype(np.int64)


# ----------------------------------------------------------------------------- observations
def holds_bool(seq, depth: int = 2) -> bool:
    """A boolean among the items of a (nested) list or tuple, which ``np.asarray`` would read as 1.0 / 0.0
    (a boolean array is refused by its dtype; inside a list it must be refused too)."""
    for x in seq:
        if isinstance(x, (bool, np.bool_)) or (isinstance(x, np.ndarray) and x.dtype == np.bool_):
            return True
        if depth > 1 and isinstance(x, (list, tuple)) and holds_bool(x, depth - 1):
            return True
    return False


def unmasked(z: np.ma.MaskedArray) -> np.ndarray:
    """A masked array's values with NaN where masked: masked observations are missing ones (review 12 #9)."""
    if z.dtype.kind not in "iuf":
        return np.asarray(z)                        # refused by the caller's dtype check
    return np.ma.filled(z.astype(np.float64), np.nan)


def observation(z, owner: str, *, dim: int | None, n_symbols: int | None, name: str = "z"):
    """One observation for a filter step -> ``(missing, point, symbol)``.

    ``None`` (or NaN) is a missing observation.  For a phase-space bank (``dim`` given)
    ``point`` is a C-contiguous float64 ``(dim,)`` array and ``symbol`` 0; for a symbol
    bank (``n_symbols`` given) ``point`` is ``None`` and ``symbol`` the integer symbol.
    """
    if z is None:
        return True, None, 0
    if isinstance(z, np.ma.MaskedArray):
        z = unmasked(z)
    if dim is not None:
        d = dim
        if type(z) is np.ndarray and z.dtype == np.float64 and z.shape == (d,):
            # the common case, checked cheaply; a read-only array is another type to numba (a second
            # compilation of every step kernel, seconds): copied, as observations() does
            arr = z if z.flags.writeable else z.copy()
        else:
            try:
                raw = np.asarray(z) if not isinstance(z, (str, bytes)) else None
            except ValueError:                   # a ragged sequence
                raw = None
            if raw is None or raw.dtype.kind not in "iuf" or (isinstance(z, (list, tuple)) and holds_bool(z)):
                raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a length-{d} vector of real "
                                         f"numbers or None; got {z!r}.")
            arr = raw.astype(np.float64)
            if arr.ndim == 0 and d == 1:
                arr = arr.reshape(1)
            if arr.shape != (d,):
                raise ValidationError(f"The {name!r} parameter of {owner} must have shape ({d},); got shape "
                                      f"{arr.shape}.")
        vals = arr.tolist()
        if not all(map(math.isfinite, vals)):
            if any(map(math.isnan, vals)):
                return True, None, 0
            raise ValidationError(f"The {name!r} parameter of {owner} must be finite (or None/NaN for missing); "
                                  f"got {vals}.")
        return False, arr if arr.flags.c_contiguous else np.ascontiguousarray(arr), 0
    if isinstance(z, (float, np.floating)) and np.isnan(z):
        return True, None, 0
    if n_symbols is None:
        raise ParameterTypeError(f"{owner}: observation() needs 'dim' or 'n_symbols'.")
    try:
        return False, None, symbol(z, n_symbols, owner, name)
    except ParameterTypeError:
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be an integer symbol or None; "
                                 f"got {z!r}.") from None


# the symbol array of a phase-space trajectory: a dummy the kernels never read (nor write);
# writable, so that it has the type of a real one (one compiled specialisation)
NO_SYMBOLS = np.zeros(1, dtype=np.int64)


def observations(zs, owner: str, name: str, *, dim: int | None, n_symbols: int | None):
    """Validate a trajectory; return ``(Z (T, d) float, S (T,) int64, missing (T,) bool)``.

    Give ``dim`` for a phase-space trajectory, ``n_symbols`` for a symbol one; the array
    not used by that kind is a 1-element dummy.  ``None`` / NaN entries are missing.
    """
    if dim is not None and type(zs) is np.ndarray and zs.dtype is _F64 and zs.ndim == 2 \
            and zs.shape[1] == dim and zs.shape[0] > 0 and (fl := zs.flags).c_contiguous and fl.writeable \
            and np.isfinite(zs).all():
        # the common case, checked in one pass (a sum would be 0.4 µs cheaper, but warns when finite
        # values overflow it or when +inf and -inf meet, and RuntimeWarnings are errors to many users)
        return zs, NO_SYMBOLS, np.zeros(zs.shape[0], dtype=np.bool_)
    if isinstance(zs, (str, bytes)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be an array of observations; got a string.")
    if isinstance(zs, np.ma.MaskedArray):
        zs = unmasked(zs)
    if dim is not None:
        d = dim
        if isinstance(zs, (list, tuple)) and any(z is None for z in zs):
            # a flat 1-D trajectory ([0.5, None, 0.7]) takes a scalar NaN, a list of rows a NaN row
            flat = d == 1 and all(z is None or np.ndim(z) == 0 for z in zs)
            rows = [(np.nan if flat else np.full(d, np.nan)) if z is None else z for z in zs]
        else:
            rows = zs
        try:
            raw = np.asarray(rows) if not isinstance(rows, np.ndarray) else rows
        except ValueError as exc:
            raise ValidationError(f"The {name!r} parameter of {owner} must be a (T, {d}) array: every observation "
                                  f"with {d} values; got a ragged sequence ({exc}).") from None
        if (raw.dtype.kind not in "iuf" and raw.dtype != object) or (isinstance(zs, (list, tuple))
                                                                     and holds_bool(zs)) \
                or (raw.dtype == object and holds_bool(raw.ravel().tolist(), 1)):
            what = f"dtype {raw.dtype}" if raw.dtype.kind not in "iuf" else "a boolean among the values"
            raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a (T, {d}) array of real numbers; "
                                     f"got {what}.")
        try:
            Z = np.asarray(rows, dtype=np.float64)      # no copy of a float array: the kernels only read it
        except (TypeError, ValueError) as exc:
            raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a (T, {d}) array of real numbers; "
                                     f"got {type(zs).__name__} that does not convert ({exc}).") from None
        if d == 1 and Z.ndim == 1:
            Z = Z[:, None]
        if Z.ndim != 2 or Z.shape[1] != d:
            raise ValidationError(f"The {name!r} parameter of {owner} must have shape (T, {d}) for this bank; "
                                  f"got shape {Z.shape}.")
        if Z.shape[0] == 0:
            raise ValidationError(f"The {name!r} parameter of {owner} must hold at least one observation.")
        if np.isfinite(Z).all():            # the common case: nothing missing, one pass
            Z = np.ascontiguousarray(Z)
            if not Z.flags.writeable:
                # a read-only array is another type to numba: copied, so that every caller shares
                # one compiled specialisation of the kernels (no second ~15 s compilation)
                Z = Z.copy()
            return Z, np.zeros(1, dtype=np.int64), np.zeros(Z.shape[0], dtype=np.bool_)
        if np.isinf(Z).any():
            t = int(np.flatnonzero(np.isinf(Z).any(axis=1))[0])
            raise ValidationError(f"The {name!r} parameter of {owner} must be finite or NaN (missing); "
                                  f"observation {t} is {Z[t].tolist()}.")
        missing = np.asarray(np.isnan(Z).any(axis=1))
        Z = np.ascontiguousarray(np.where(missing[:, None], 0.0, Z))
        return Z, np.zeros(1, dtype=np.int64), missing
    if n_symbols is None:
        raise ParameterTypeError(f"{owner}: observations() needs 'dim' or 'n_symbols'.")
    S_ = int(n_symbols)
    if isinstance(zs, (list, tuple)):
        for t, z in enumerate(zs):
            if isinstance(z, (bool, np.bool_)):
                raise ParameterTypeError(f"The {name!r} parameter of {owner} must hold integer symbols (None/NaN for "
                                         f"missing); observation {t} is {z!r}, a boolean.")
        items = [np.nan if z is None else z for z in zs]
    else:
        items = zs
    try:
        arr = np.asarray(items)
    except ValueError as exc:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a 1-D sequence of symbols; got a ragged "
                              f"sequence ({exc}).") from None
    if arr.ndim != 1:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a 1-D sequence of symbols for this bank; "
                              f"got shape {arr.shape}.")
    if arr.shape[0] == 0:
        raise ValidationError(f"The {name!r} parameter of {owner} must hold at least one observation.")
    if arr.dtype == object or arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                                        or np.issubdtype(arr.dtype, np.floating)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must hold integer symbols (None/NaN for missing); "
                                 f"got dtype {arr.dtype}.")
    if np.issubdtype(arr.dtype, np.floating):
        missing = np.isnan(arr)
        good = arr[~missing]
        if np.isinf(good).any() or np.any(good != np.round(good)):
            raise ValidationError(f"The {name!r} parameter of {owner} must hold integer symbols; got {fmt(arr)}.")
    else:
        missing = np.zeros(arr.shape[0], dtype=bool)
    vals = np.where(missing, 0, arr)
    # range check on the values themselves, before any integer conversion can wrap them
    bad = (~missing) & ((vals < 0) | (vals >= S_))
    if bad.any():
        t = int(np.flatnonzero(bad)[0])
        raise ValidationError(f"The {name!r} parameter of {owner} must hold symbols in [0, {S_}); "
                              f"observation {t} is {vals[t]:g}.")
    return np.zeros((1, 1)), np.ascontiguousarray(vals.astype(np.int64)), missing


def stacked_observations(trajectories, dim: int):
    """Many phase-space trajectories checked at once -> ``(Z stacked (ΣT, dim), lengths)``, or ``None``.

    The common case only: every trajectory a float64 ``(T, dim)`` array with ``T >= 1`` and
    nothing missing or infinite anywhere (one pass over the stacked data).  ``None`` means
    "check them one by one" (:func:`observations` gives the messages and the missing data).
    The per-item tests run at C speed (``map``): the exact type and the dtype (by identity)
    of every item, then ``np.concatenate``, which refuses items of different ``ndim`` or
    trailing shape (or 0-d ones), so that a 2-D result with ``dim`` columns means every
    item is ``(T, dim)``; ``lengths`` (``int64``) then rules out the empty ones.
    """
    if set(map(type, trajectories)) != _ND_ONLY or set(map(id, map(_DTYPE, trajectories))) != _F64_ID:
        return None
    if len(trajectories) > 1:
        try:
            Z = np.concatenate(trajectories)
        except ValueError:               # items of different ndim or trailing shape, or 0-d
            return None
    else:
        Z = trajectories[0].copy()
    if Z.ndim != 2 or Z.shape[1] != dim:
        return None
    lengths = np.fromiter(map(len, trajectories), dtype=np.int64, count=len(trajectories))
    if not lengths.all():
        return None
    if not np.isfinite(Z).all():         # (not a sum: it warns on overflow and on +inf meeting -inf)
        return None
    return Z, lengths


_ND_ONLY = {np.ndarray}
_F64_ID = {id(_F64)}
_DTYPE = operator.attrgetter("dtype")


def bank_observations(bank, zs, owner: str, name: str):
    """:func:`observations` for a ``ModelBank`` (its kind picks the phase-space or symbol check)."""
    if bank.kind == "linear":
        return observations(zs, owner, name, dim=bank.dim, n_symbols=None)
    return observations(zs, owner, name, dim=None, n_symbols=bank.n_symbols)
