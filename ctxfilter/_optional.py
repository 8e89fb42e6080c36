"""Optional dependencies: import them on first use, or say which extra to install.

The estimation core needs only numpy, scipy, numba, filterpy and tqdm.  The
environments need ``[envs]`` (gymnasium, pymunk), the pictures ``[plot]``
(matplotlib); ``[all]`` has everything.
"""

from __future__ import annotations

import importlib

from .errors import MissingDependencyError

__all__ = ["require", "EXTRAS"]

# module -> the extra that installs it
EXTRAS = {"gymnasium": "envs", "pymunk": "envs", "matplotlib": "plot", "dask": "dask", "distributed": "dask"}


def require(module: str, what: str):
    """Import ``module`` (e.g. ``"matplotlib.pyplot"``) for ``what``, or raise MissingDependencyError naming the extra."""
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if getattr(exc, "name", None) not in (None, top) and not (exc.name or "").startswith(top + "."):
            raise                       # the package is there but something inside it failed
        extra = EXTRAS.get(top, "all")
        raise MissingDependencyError(
            f"{what} needs the optional dependency {top!r}, which is not installed; install it with "
            f"pip install \"ctxfilter[{extra}]\" (or \"ctxfilter[all]\").") from exc
