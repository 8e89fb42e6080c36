"""The one place that sets numba's options, so kernels never drift apart.

``cache=True`` keeps compiled kernels on disk between sessions; ``error_model="numpy"``
makes division by zero give inf/nan like NumPy instead of raising inside a kernel
(kernels are written so that this never happens on validated input); ``fastmath`` is
off on purpose: the filter's membership tests rely on IEEE comparisons being exact and
on sums being evaluated in the written order.
"""

from __future__ import annotations

import numba

_OPTIONS = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (keyword arguments override)."""
    opts = dict(_OPTIONS)
    opts.update(kwargs)
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**opts)(args[0])
    return numba.njit(*args, **opts)
