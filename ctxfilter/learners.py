"""Deprecated: moved to :mod:`ctxfilter.rl.learners` and :mod:`ctxfilter.rl.foraging`.

This module re-exports their public names for one release (0.2) and will then be
removed; importing it warns with a ``DeprecationWarning``.
"""

from __future__ import annotations

import warnings

from .rl import foraging as _m1
from .rl import learners as _m0

_MODULES = (_m0, _m1,)
__all__ = [name for m in _MODULES for name in m.__all__]


def __getattr__(name):
    for m in _MODULES:
        if name in m.__all__:
            return getattr(m, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


warnings.warn("ctxfilter.learners is deprecated and will be removed after 0.2; import from "
              "ctxfilter.rl.learners and ctxfilter.rl.foraging instead.", DeprecationWarning, stacklevel=2)
