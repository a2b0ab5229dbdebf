"""Chipmunk's C functions called from compiled code: the robots' drive loop without Python.

pymunk wraps Chipmunk with cffi, one Python call per C call (about 1 us for a call that passes
a vector).  A control period drives every robot at every sub-step (read its heading, set its
control body's velocity and turn rate) and steps the space: 5 x (3 N + 1) C calls.  Here the
same C functions, in the same order with the same arguments, are called from one numba
kernel through their addresses, so a period of one world — or of B worlds
(:mod:`deform_env.vector`) — costs one Python call.  Collision callbacks still run: Chipmunk
calls pymunk's cffi callbacks, which take the GIL the kernel holds and run the Python handlers
of :class:`deform_env.physics.World` as before.

The kernels pass Chipmunk's ``cpVect`` (two doubles) by value as two double arguments, which is
the same call on the System V x86-64 and the AArch64 calling conventions; elsewhere
:data:`AVAILABLE` is False and :class:`~deform_env.physics.World` keeps its Python loop.
"""

from __future__ import annotations

import platform
import sys

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
from pymunk._chipmunk import ffi
from pymunk._chipmunk import lib as _cp

__all__ = ["AVAILABLE", "address", "functions", "drive", "drive_parallel", "poses"]

#: whether the compiled drive loop can be used on this platform (see the module docstring)
AVAILABLE = sys.platform != "win32" and platform.machine().lower() in ("x86_64", "amd64", "aarch64", "arm64")


def address(cdata) -> int:
    """The address of a cffi pointer (a ``cpBody *``, ``cpSpace *`` or a function), as an int."""
    return int(ffi.cast("uintptr_t", cdata))


def functions() -> np.ndarray:
    """``(5,)`` int64 addresses of cpBodyGetAngle, cpBodySetVelocity, cpBodySetAngularVelocity,
    cpSpaceStep and cpBodyGetPosition."""
    names = ("cpBodyGetAngle", "cpBodySetVelocity", "cpBodySetAngularVelocity", "cpSpaceStep", "cpBodyGetPosition")
    return np.array([address(ffi.addressof(_cp, n)) for n in names], np.int64)


_VOIDP = ir.IntType(8).as_pointer()


@intrinsic
def _get_double(typingctx, fn, ptr):  # double f(void *)
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [_VOIDP])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], _VOIDP)])

    return types.float64(types.int64, types.int64), codegen


@intrinsic
def _set_double(typingctx, fn, ptr, x):  # void f(void *, double)
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_VOIDP, ir.DoubleType()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _VOIDP), args[2]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.float64), codegen


@intrinsic
def _set_vect(typingctx, fn, ptr, x, y):  # void f(void *, cpVect) with cpVect = {double, double}
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_VOIDP, ir.DoubleType(), ir.DoubleType()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _VOIDP), args[2], args[3]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.float64, types.float64), codegen


@intrinsic
def _get_vect(typingctx, fn, ptr):  # cpVect f(void *), returned as {double, double}
    def codegen(context, builder, signature, args):
        vect = ir.LiteralStructType([ir.DoubleType(), ir.DoubleType()])
        fnty = ir.FunctionType(vect, [_VOIDP])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        r = builder.call(f, [builder.inttoptr(args[1], _VOIDP)])
        return context.make_tuple(builder, signature.return_type, [builder.extract_value(r, 0), builder.extract_value(r, 1)])

    return types.UniTuple(types.float64, 2)(types.int64, types.int64), codegen


@nb.njit(cache=True)
def poses(fns, bodies):  # pragma: no cover - compiled
    """``(positions (M, 2) m, headings (M,) rad wrapped to [-pi, pi))`` of bodies ``(M,)``
    (``cpBody *`` addresses), as :meth:`deform_env.physics.World.pose` reads them."""
    m = bodies.shape[0]
    p = np.empty((m, 2))
    h = np.empty(m)
    for i in range(m):
        x, y = _get_vect(fns[4], bodies[i])
        p[i, 0], p[i, 1] = x, y
        h[i] = (_get_double(fns[0], bodies[i]) + np.pi) % (2 * np.pi) - np.pi
    return p, h


@nb.njit(cache=True, nogil=True)
def _drive_world(fns, k, n, spaces, bodies, controls, v, w, h, substeps, clocks):  # pragma: no cover - compiled
    """World k's control period (its robots ``k * n .. (k + 1) * n - 1``): per sub-step, every
    robot's control body set from its command and heading, then the space stepped."""
    get_angle, set_vel, set_avel, step = fns[0], fns[1], fns[2], fns[3]
    for _ in range(substeps):
        for i in range(k * n, (k + 1) * n):
            th = _get_double(get_angle, bodies[i])
            _set_vect(set_vel, controls[i], v[i] * np.cos(th), v[i] * np.sin(th))
            _set_double(set_avel, controls[i], w[i])
        _set_double(step, spaces[k], h)
        clocks[k] += h


@nb.njit(cache=True)
def drive(fns, spaces, bodies, controls, v, w, h, substeps, clocks):  # pragma: no cover - compiled
    """One control period of W worlds of N robots each, as :meth:`World.step`'s Python loop does it.

    Args:
        fns: :func:`functions`.
        spaces: ``(W,)`` ``cpSpace *`` addresses; bodies, controls: ``(W * N,)`` the robots'
            and their control bodies' ``cpBody *`` addresses, world by world.
        v, w: ``(W * N,)`` forward speeds (m/s) and turn rates (rad/s).
        h: the sub-step, s; substeps: sub-steps per period.
        clocks: ``(W,)`` each world's simulated time, s, advanced by ``h`` after each sub-step
            (the collision handlers read it).
    """
    n = bodies.shape[0] // spaces.shape[0]
    for k in range(spaces.shape[0]):
        _drive_world(fns, k, n, spaces, bodies, controls, v, w, h, substeps, clocks)


@nb.njit(cache=True, nogil=True, parallel=True)
def drive_parallel(fns, spaces, bodies, controls, v, w, h, substeps, clocks):  # pragma: no cover - compiled
    """:func:`drive` with the worlds shared among numba's threads (``prange``), the GIL released.

    Each world's C calls are :func:`drive`'s, in the same order, so each world ends as
    :func:`drive` leaves it; worlds share nothing in Chipmunk.  A collision callback takes the
    GIL itself (cffi's callbacks do), so the Python handlers of different worlds run one at a
    time, each on its own world's objects.
    """
    n = bodies.shape[0] // spaces.shape[0]
    for k in nb.prange(spaces.shape[0]):
        _drive_world(fns, k, n, spaces, bodies, controls, v, w, h, substeps, clocks)
