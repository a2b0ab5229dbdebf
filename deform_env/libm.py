"""``sincos``: the sine and the cosine of one angle in one C library call, for compiled kernels.

numba lowers ``np.sin(x)`` and ``np.cos(x)`` of a float64 to two calls of the C library's
``sin`` and ``cos``.  The GNU C library also exports ``sincos(x, &s, &c)``, which reduces the
argument once and then runs the same ``sin`` and ``cos`` code on it (the same algorithms, the
same rounding), so it returns the same two floats, bit for bit, in about two thirds of the
time (14 ns against 21 ns per angle on this project's reference machine).  The rays of
:func:`deform_env.geometry._cast` and the drive loops take one per direction.

Where the process has no ``sincos`` symbol (e.g. macOS, whose C library spells it
differently), :func:`sincos` is the two separate calls, the same values.  ``tests/test_libm.py``
checks the two against each other on random angles of every size and on the special values.
"""

from __future__ import annotations

import ctypes

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["HAVE_SINCOS", "sincos"]


def _have_sincos() -> bool:
    """Whether the process exports ``sincos``: the symbol the compiled code's call resolves
    to, found the same way (in the process's own symbol table)."""
    try:
        return hasattr(ctypes.CDLL(None), "sincos")
    except (OSError, TypeError):  # no process handle (Windows)
        return False


#: whether the process's C library exports ``sincos`` (then :func:`sincos` calls it)
HAVE_SINCOS = _have_sincos()


@intrinsic
def _sincos_c(typingctx, x):  # (sin x, cos x) from void sincos(double, double *, double *)
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [d, d.as_pointer(), d.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "sincos")
        ps, pc = cgutils.alloca_once(builder, d), cgutils.alloca_once(builder, d)
        builder.call(fn, [args[0], ps, pc])
        return context.make_tuple(builder, signature.return_type, [builder.load(ps), builder.load(pc)])

    return types.UniTuple(types.float64, 2)(types.float64), codegen


if HAVE_SINCOS:

    @nb.njit(cache=True, inline="always")
    def sincos(x):  # pragma: no cover - compiled
        """``(sin x, cos x)`` of a float64 angle ``x`` (rad), one C library call."""
        return _sincos_c(x)

else:  # pragma: no cover - platform

    @nb.njit(cache=True, inline="always")
    def sincos(x):
        """``(sin x, cos x)`` of a float64 angle ``x`` (rad), two C library calls."""
        return np.sin(x), np.cos(x)
