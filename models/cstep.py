"""A co-simulation step of a C library called from the compiled kernels, by address.

A substructure exported as an FMU with a C binary (e.g. a ROM from `hil rom export`) is stepped
by the host kernel itself: ``fmi2SetReal``, ``fmi2DoStep`` and ``fmi2GetReal`` are called through
their addresses, so a 1 kHz exchange with 0.1 ms host steps never leaves the kernel. Opening the
FMU and taking the addresses is the caller's (I/O, outside this package); here only numbers
arrive: the slot array ``pb`` and a float64 buffer ``xb``.

``pb`` (float64; addresses below 2**53 are exact)::

    [0] FMU_SLOT_KIND  [1] &fmi2SetReal  [2] &fmi2DoStep  [3] &fmi2GetReal  [4] component
    [5] &value references of the 2 inputs (uint32)  [6] &value reference of the output (uint32)

``xb`` (float64, 4): inputs (force, omega), the output, the number of steps taken (time is
``steps * h``, never a float sum). Compiled: LLVM calls through the addresses; with
``NUMBA_DISABLE_JIT=1`` the same calls go through ctypes.
"""

from __future__ import annotations

import ctypes
import math

from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic, overload

from models._typing import FloatArray

#: pb[0] of an FMU slot
FMU_SLOT_KIND = 7.0
#: length of the buffer xb
FMU_STATE_SIZE = 4


@intrinsic
def _call_values(typingctx, fn, comp, vr, n, values):
    """``int32 fn(void *comp, const uint32 *vr, size_t n, double *values)`` at address fn."""
    sig = types.int32(types.int64, types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        f, c, r, count, v = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p, i8p, ir.IntType(64), i8p])
        ptr = builder.inttoptr(f, fnty.as_pointer())
        return builder.call(ptr, [builder.inttoptr(c, i8p), builder.inttoptr(r, i8p), count,
                                  builder.inttoptr(v, i8p)])

    return sig, codegen


@intrinsic
def _call_do_step(typingctx, fn, comp, t, h):
    """``int32 fn(void *comp, double t, double h, int32 noSetFMUStatePriorToCurrentPoint)``."""
    sig = types.int32(types.int64, types.int64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f, c, tt, hh = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p, ir.DoubleType(), ir.DoubleType(),
                                                ir.IntType(32)])
        ptr = builder.inttoptr(f, fnty.as_pointer())
        no_prior = ir.Constant(ir.IntType(32), 1)
        return builder.call(ptr, [builder.inttoptr(c, i8p), tt, hh, no_prior])

    return sig, codegen


_VALUES = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                           ctypes.c_void_p)
_DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                            ctypes.c_int)


def fmu_step(pb: FloatArray, xb: FloatArray, force: float, omega: float, h: float) -> float:
    """One step of ``h`` [s] with (``force``, ``omega``) held; the output, NaN on an FMI error.

    Plain-Python version (ctypes); compiled kernels use the overload below.
    """
    xb[0] = force
    xb[1] = omega
    comp = int(pb[4])
    base = xb.ctypes.data
    status = _VALUES(int(pb[1]))(comp, int(pb[5]), 2, base)
    status = max(status, _DO_STEP(int(pb[2]))(comp, xb[3] * h, h, 1))
    status = max(status, _VALUES(int(pb[3]))(comp, int(pb[6]), 1, base + 16))
    xb[3] += 1.0
    return float(xb[2]) if status <= 1 else math.nan


@overload(fmu_step)
def _fmu_step_compiled(pb, xb, force, omega, h):
    def impl(pb, xb, force, omega, h):
        xb[0] = force
        xb[1] = omega
        comp = int(pb[4])
        base = xb.ctypes.data
        status: int = _call_values(int(pb[1]), comp, int(pb[5]), 2,  # type: ignore[call-arg]
                                   base)
        status = max(status, _call_do_step(int(pb[2]), comp, xb[3] * h, h))
        status = max(status, _call_values(int(pb[3]), comp, int(pb[6]), 1, base + 16))
        xb[3] += 1.0
        return xb[2] if status <= 1 else math.nan

    return impl
