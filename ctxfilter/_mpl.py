"""matplotlib plumbing shared by every drawing helper (the core's plots, the envs' pictures).

matplotlib is an optional dependency (the ``[plot]`` extra): it is imported on first
use, and a missing install raises :class:`~ctxfilter.errors.MissingDependencyError`
naming the extra.  When no display is available (Linux without ``DISPLAY`` /
``WAYLAND_DISPLAY``), no backend was chosen (``MPLBACKEND`` unset) and pyplot is not yet
imported, :func:`pyplot` selects the non-interactive ``"Agg"`` backend first.
"""

from __future__ import annotations

import os
import sys

from ._optional import require

__all__ = ["headless", "matplotlib", "pyplot", "new_axes"]


def headless() -> bool:
    """Linux without a display."""
    if not sys.platform.startswith("linux"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def matplotlib(what: str = "plotting"):
    """The ``matplotlib`` module, or a clear error naming the ``[plot]`` extra."""
    return require("matplotlib", what)


def pyplot(what: str = "plotting"):
    """``matplotlib.pyplot``, with the Agg backend chosen first when there is no display."""
    mpl = matplotlib(what)
    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND") and headless():
        mpl.use("Agg")
    return require("matplotlib.pyplot", what)


def new_axes(ax, figsize, what: str = "plotting"):
    """``ax`` itself, or the axes of a new pyplot figure of size ``figsize``."""
    if ax is not None:
        return ax
    _, ax = pyplot(what).subplots(figsize=figsize, layout="constrained")
    return ax
