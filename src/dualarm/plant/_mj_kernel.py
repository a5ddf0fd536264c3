"""One control period of one arm in MuJoCo, from compiled code: the physics plant's one kernel.

:func:`arm_period` writes the drive's set-point and feedforward into the
arm's ``MjData.ctrl`` and runs ``substeps`` physics steps, calling MuJoCo's
C library (``mj_step``; for the computed-torque drive ``mj_step1``,
``mj_mulM``, ``mj_step2``) by symbol: the symbols are registered with
LLVM's JIT once per process from the very library the Python bindings
loaded, and the calls are emitted by intrinsics, so the kernel caches like
any other (a ctypes pointer in the kernel would not).  The model and data
are passed as their addresses (``MjModel._address``), their arrays as the
bindings' NumPy views of MjData's own memory.

:class:`~dualarm.plant.physics.PhysicsArm` calls it from Python and the
closed loop (:func:`dualarm.sim.loop.actuate`) from compiled code: one
implementation, both runners (fused and stepwise agree bit for bit).
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
from llvmlite import binding as llvm_binding
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic


def _library() -> ctypes.CDLL:
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib")))
    if not found:  # pragma: no cover - a mujoco wheel without its shared library beside the bindings
        raise ImportError(f"no libmujoco in {here}")
    return ctypes.CDLL(found[0])


_lib = _library()
for _name in ("mj_step", "mj_step1", "mj_step2", "mj_mulM"):
    llvm_binding.add_symbol(_name, ctypes.cast(getattr(_lib, _name), ctypes.c_void_p).value)


def _void_call(name: str, nargs: int):
    """An intrinsic calling the C function ``void name(void*, ...)`` with ``nargs`` int64 addresses."""

    def impl(typingctx, *args):
        sig = types.void(*[types.int64] * nargs)

        def codegen(context, builder, signature, cargs):
            i8p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [i8p] * nargs)
            fn = cgutils.get_or_insert_function(builder.module, fnty, name)
            builder.call(fn, [builder.inttoptr(a, i8p) for a in cargs])
            return context.get_dummy_value()

        return sig, codegen

    impl.__name__ = f"_{name}"
    return impl


@intrinsic
def _mj_step(typingctx, m, d):  # pragma: no cover - compiled
    return _void_call("mj_step", 2)(typingctx, m, d)


@intrinsic
def _mj_step1(typingctx, m, d):  # pragma: no cover - compiled
    return _void_call("mj_step1", 2)(typingctx, m, d)


@intrinsic
def _mj_step2(typingctx, m, d):  # pragma: no cover - compiled
    return _void_call("mj_step2", 2)(typingctx, m, d)


@intrinsic
def _mj_mulM(typingctx, m, d, res, vec):  # pragma: no cover - compiled
    return _void_call("mj_mulM", 4)(typingctx, m, d, res, vec)


@njit(cache=True, nogil=True)
def arm_period(addr, ctrl, qpos, qvel, bias, q_set, tau_ff, cfg, acc, tau):  # pragma: no cover - compiled
    """One control period: ``ctrl = [q_set, tau_ff]`` held, ``cfg[0]`` physics steps; in place on MjData.

    ``addr`` int64 [model, data] addresses; ``ctrl``, ``qpos``, ``qvel``,
    ``bias`` (qfrc_bias) the data's own arrays; ``q_set`` (rad; m) and
    ``tau_ff`` (N m) per joint; ``cfg`` float64 [substeps, computed torque
    (0/1), wn (rad/s), zeta]; ``acc``, ``tau`` (n,) scratch.  The PD drive is
    MuJoCo's position actuator (set at every physics step); the computed-torque
    drive sets ``tau = M(q) (wn^2 (q_set - q) - 2 zeta wn qd) + qfrc_bias + tau_ff``
    at every physics step (between ``mj_step1`` and ``mj_step2``).
    """
    n = q_set.shape[0]
    m, d = addr[0], addr[1]
    sub = int(cfg[0])
    for i in range(n):
        ctrl[i] = q_set[i]
        ctrl[n + i] = tau_ff[i]
    if cfg[1] == 0.0:
        for _ in range(sub):
            _mj_step(m, d)
        return
    wn, zeta = cfg[2], cfg[3]
    for _ in range(sub):
        _mj_step1(m, d)
        for i in range(n):
            acc[i] = wn * wn * (q_set[i] - qpos[i]) - 2.0 * zeta * wn * qvel[i]
        _mj_mulM(m, d, tau.ctypes.data, acc.ctypes.data)
        for i in range(n):
            ctrl[n + i] = tau[i] + bias[i] + tau_ff[i]
        _mj_step2(m, d)


__all__ = ["arm_period"]
