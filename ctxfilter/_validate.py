"""Input validation shared by the public classes (validate once, at the entry)."""

from __future__ import annotations

import numbers

import numpy as np

from .errors import ParameterTypeError, ValidationError


def _fmt(value, limit: int = 80) -> str:
    text = np.array2string(value, threshold=8, edgeitems=2) if isinstance(value, np.ndarray) else repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def float_array(value, name: str, owner: str, *, ndim: int | None = None,
                shape: tuple | None = None, finite: bool = True, allow_nan: bool = False) -> np.ndarray:
    """Return ``value`` as a new, read-only C-contiguous float64 array, or raise.

    ``shape`` may contain ``None`` for a free axis.
    """
    if isinstance(value, (str, bytes)):
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an array of real numbers; got the string {value!r}.")
    try:
        arr = np.array(value, dtype=np.float64, copy=True, order="C")
    except (TypeError, ValueError) as exc:
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an array of real numbers; got {_fmt(value)} "
            f"({type(value).__name__}).") from exc
    if np.iscomplexobj(np.asarray(value)):
        raise ParameterTypeError(f"The {name!r} parameter of {owner} must be real; got complex values.")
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
                f"The {name!r} parameter of {owner} must be {what}; got {_fmt(arr)}.")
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


def integer(value, name: str, owner: str, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterTypeError(
            f"The {name!r} parameter of {owner} must be an integer; got {value!r} ({type(value).__name__}).")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValidationError(f"The {name!r} parameter of {owner} must be >= {minimum}; got {v}.")
    return v


def spd_matrix(value, name: str, owner: str, d: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validate a symmetric positive-definite matrix; return (matrix, cholesky factor)."""
    arr = float_array(value, name, owner, ndim=2)
    if arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ValidationError(f"The {name!r} parameter of {owner} must be a non-empty square matrix; "
                              f"got shape {arr.shape}.")
    if d is not None and arr.shape[0] != d:
        raise ValidationError(f"The {name!r} parameter of {owner} must be {d}x{d}; got shape {arr.shape}.")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValidationError(f"The {name!r} parameter of {owner} must be symmetric; got {_fmt(arr)}.")
    sym = 0.5 * (arr + arr.T)
    try:
        chol = np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        chol = None
    if chol is None or not np.all(np.diag(chol) > 0) or not np.all(np.isfinite(chol)):
        eig = np.linalg.eigvalsh(sym)
        raise ValidationError(
            f"The {name!r} parameter of {owner} must be symmetric positive definite; got eigenvalues {_fmt(eig)}.")
    sym.setflags(write=False)
    chol.setflags(write=False)
    return sym, chol


def rng_from(seed_or_rng, name: str = "rng", owner: str = "sample") -> np.random.Generator:
    """Normalise ``None`` / int seed / ``Generator`` to a ``Generator``."""
    if isinstance(seed_or_rng, np.random.Generator):
        return seed_or_rng
    if seed_or_rng is None or (isinstance(seed_or_rng, numbers.Integral) and not isinstance(seed_or_rng, bool)):
        return np.random.default_rng(seed_or_rng)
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
        raise ParameterTypeError(f"The 'size' parameter of {owner} must be an int or tuple of ints; got {size!r}.")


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
