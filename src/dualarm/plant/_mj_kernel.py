"""One control period of one arm in MuJoCo, from compiled code: the physics plant's one kernel.

:func:`arm_period` writes the drive's set-point and feedforward into the
arm's ``MjData.ctrl`` and runs ``substeps`` physics steps, calling MuJoCo's
C library (``mj_step``; for the computed-torque drive ``mj_step1``,
``mj_mulM``, ``mj_step2``) by symbol: the symbols are registered with
LLVM's JIT once per process from the very library the Python bindings
loaded, and the calls are emitted by intrinsics, so the kernel caches like
any other (a ctypes pointer in the kernel would not).  The model and data
are passed as their addresses (``MjModel._address``, :func:`addresses`),
their arrays as the bindings' NumPy views of MjData's own memory.  At
import the library the bindings loaded is found (the process's memory map,
else beside the bindings) and must be the bindings' own release
(ImportError otherwise, naming both; a release other than the pinned
:data:`PINNED_MUJOCO` warns).

:class:`~dualarm.plant.physics.PhysicsArm` calls it from Python and the
closed loop (:func:`dualarm.sim.loop.actuate`) from compiled code: one
implementation, both runners (fused and stepwise agree bit for bit).
"""

from __future__ import annotations

import ctypes
import os
import warnings

import mujoco
import numpy as np
from llvmlite import binding as llvm_binding
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

#: the MuJoCo release the kernel is built and tested against (pyproject's pin)
PINNED_MUJOCO = "4.0.1"


def _library_path() -> str:
    """The libmujoco the bindings loaded (from the process's memory map), else the one beside them."""
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                path = line.rsplit(None, 1)[-1]
                if "libmujoco" in os.path.basename(path) and os.path.isfile(path):
                    return path
    except OSError:  # pragma: no cover - no /proc (macOS)
        pass
    here = os.path.dirname(mujoco.__file__)
    for name in (f"libmujoco.so.{mujoco.__version__}", f"libmujoco.{mujoco.__version__}.dylib", "libmujoco.so", "libmujoco.dylib"):
        if os.path.isfile(os.path.join(here, name)):
            return os.path.join(here, name)
    raise ImportError(f"the physics plant calls MuJoCo's C library, and there is no libmujoco beside the mujoco bindings in {here}: "
                      f"reinstall mujoco=={PINNED_MUJOCO}")


def _library() -> ctypes.CDLL:
    """MuJoCo's C library, checked: the same release as the bindings (whose model and data addresses it is given)."""
    path = _library_path()
    lib = ctypes.CDLL(path)
    lib.mj_versionString.restype = ctypes.c_char_p
    version = lib.mj_versionString().decode()
    if version != mujoco.__version__:
        raise ImportError(f"{path} is MuJoCo {version} but the mujoco bindings are {mujoco.__version__}: reinstall mujoco=={PINNED_MUJOCO}")
    if version != PINNED_MUJOCO:
        warnings.warn(f"MuJoCo {version} installed, the physics plant is tested with {PINNED_MUJOCO} (pinned): numbers may differ", stacklevel=2)
    if not hasattr(mujoco.MjModel, "_address") or not hasattr(mujoco.MjData, "_address"):  # pragma: no cover - other bindings
        raise ImportError(f"the mujoco bindings {mujoco.__version__} do not expose MjModel._address / MjData._address: "
                          f"reinstall mujoco=={PINNED_MUJOCO}")
    return lib


def addresses(model, data):
    """(model, data) addresses as the kernel takes them: int64 [2], from the bindings' ``_address``."""
    return np.array([model._address, data._address], dtype=np.int64)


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


@njit(cache=True, nogil=True)
def arm_run(addr, ctrl, qpos, qvel, bias, frc, q_set, tau_ff, cfg, acc, tau, out):  # pragma: no cover - compiled
    """Periods 0..n-2 of :func:`arm_period` with set-points ``q_set[k]`` and feedforward ``tau_ff[k]``; ``out`` (3, n, nq):
    qpos, qvel and ``frc`` (the data's qfrc_actuator) at the start (row 0) and after each period."""
    n = out.shape[1]
    for k in range(n):
        if k > 0:
            arm_period(addr, ctrl, qpos, qvel, bias, q_set[k - 1], tau_ff[k - 1], cfg, acc, tau)
        for i in range(qpos.shape[0]):
            out[0, k, i] = qpos[i]
            out[1, k, i] = qvel[i]
            out[2, k, i] = frc[i]


__all__ = ["PINNED_MUJOCO", "addresses", "arm_period", "arm_run"]
