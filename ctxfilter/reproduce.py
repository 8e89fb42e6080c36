"""Deprecated: moved to :mod:`ctxfilter.experiments.foraging`.

This module re-exports their public names for one release (0.2) and will then be
removed; importing it warns with a ``DeprecationWarning``.
"""

from __future__ import annotations

from ._deprecated import forward
from .experiments import foraging

__all__, __getattr__ = forward(__name__, (foraging,))
