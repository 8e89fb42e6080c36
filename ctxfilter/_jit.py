"""The one place that sets numba's options, so kernels never drift apart.

``cache=True`` keeps compiled kernels on disk between sessions; ``error_model="numpy"``
makes division by zero give inf/nan like NumPy instead of raising inside a kernel
(kernels are written so that this never happens on validated input); ``fastmath`` is
off on purpose: the filter's membership tests rely on IEEE comparisons being exact and
on sums being evaluated in the written order.
"""

from __future__ import annotations

import numba
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

_OPTIONS = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (keyword arguments override)."""
    opts = dict(_OPTIONS)
    opts.update(kwargs)
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**opts)(args[0])
    return numba.njit(*args, **opts)


# Bit reinterpretation between float64 and int64 (no conversion, no memory round trip),
# for the exponent-field arithmetic of the kernels' exp.
@intrinsic
def bits_of(typingctx, x):
    """The IEEE-754 bit pattern of a float64, as an int64."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


@intrinsic
def float_of(typingctx, i):
    """The float64 whose IEEE-754 bit pattern is the int64 ``i``."""
    if i != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen

