"""Deprecated: moved to :mod:`ctxfilter.experiments.diagnostics`.

This module re-exports their public names for one release (0.2) and will then be
removed; importing it warns with a ``DeprecationWarning``.
"""

from __future__ import annotations

import warnings

from .experiments import diagnostics as _m0

_MODULES = (_m0,)
__all__ = [name for m in _MODULES for name in m.__all__]


def __getattr__(name):
    for m in _MODULES:
        if name in m.__all__:
            return getattr(m, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


warnings.warn("ctxfilter.diagnose is deprecated and will be removed after 0.2; import from "
              "ctxfilter.experiments.diagnostics instead.", DeprecationWarning, stacklevel=2)
