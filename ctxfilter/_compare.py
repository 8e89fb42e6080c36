"""Equality of frozen result dataclasses whose fields hold arrays.

A dataclass's generated ``__eq__`` compares its fields as a tuple, and ``==`` of two
arrays is an array: ``result_a == result_b`` then raises "the truth value of an array
... is ambiguous".  :func:`fields_equal` compares array fields with ``np.array_equal``
(shape, then values; ``-inf`` equals ``-inf``) and the others with ``==``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["fields_equal", "values_equal"]


def _equal(a, b, nan: bool = False) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        return a.dtype.kind == b.dtype.kind and np.array_equal(a, b, equal_nan=nan and a.dtype.kind in "fc")
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_equal(x, y, nan) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k], nan) for k in a)
    if nan and isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return bool(a == b)


def values_equal(a, b, *, equal_nan: bool = False) -> bool:
    """``a == b`` for nested lists, tuples, dicts and arrays (arrays by value; NaN equal to NaN on request)."""
    return _equal(a, b, equal_nan)


def fields_equal(a, b) -> bool:
    """``a == b`` for two instances of one dataclass: every compared field equal (arrays by value)."""
    if type(a) is not type(b):
        return NotImplemented
    return all(_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a) if f.compare)
