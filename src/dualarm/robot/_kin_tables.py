"""The kinematic tables of the compiled kinematics, built once in Python from an :class:`~dualarm.robot.arm.Arm`.

:func:`kin_table` gives ``(consts, jtype, qlim)``; the format and the
``exact`` option are described in :mod:`dualarm.robot._kin_kernels`.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from dualarm.robot._kin_fk import _mul_const_right

__all__ = ["kin_table", "JOINT_CODES", "FLIP", "NO_JOINT"]

#: jtype codes of the elementary joint transforms
JOINT_CODES = {"Rx": 0, "Ry": 1, "Rz": 2, "tx": 3, "ty": 4, "tz": 5}
#: added to a jtype code when the joint variable is negated
FLIP = 8
#: jtype of a slot without a joint (exact tables only)
NO_JOINT = -1


# --------------------------------------------------------------------------- table (Python)
def _merge(mats) -> np.ndarray:
    out = np.eye(4)
    for M in mats:
        _mul_const_right(out, M)
    return out


#: tables already built, by ETS object (arms of one model and placement share theirs): (the ETS, exact) -> tables
_TABLES: OrderedDict = OrderedDict()
_TABLES_SIZE = 32
_TABLES_LOCK = threading.Lock()


def kin_table(arm, exact: bool = False):
    """``(consts, jtype, qlim)`` for the kernels, from ``arm._ets`` (the toolbox ETS with base and tool).

    Built once per ETS object, option and joint limits (every closed loop
    asks for both arms' tables; building them takes ~0.15 ms an arm): an ETS
    whose joint limits were changed in place gets new tables, other in-place
    changes of its elements are not looked for; each call returns copies of
    its own.

    ``exact=False`` (default): ``consts`` (n+1, 4, 4), each run of constant
    elements multiplied into one matrix, ``jtype`` (n,).  ``exact=True``: one
    slot per constant element (``jtype`` -1 where no joint follows it), so the
    kernels reproduce the toolbox's C++ bit for bit; shapes (K+1, 4, 4), (K,).
    ``qlim`` (2, n) is what the C++ uses: each joint's limits, [-pi, pi] (revolute)
    or [0, 1] (prismatic) where the toolbox has none; for the models
    and custom DH tables of :class:`~dualarm.robot.arm.Arm` this is ``arm.qlim``.

    Raises NotImplementedError for what the kernels do not handle: symbolic
    elements, joints with an ET offset (the toolbox does not use its C++ for
    them either), joints out of index order, kinds other than Rx..tz / SE3,
    constants that are not finite homogeneous transforms.
    """
    ets = arm._ets
    key = (id(ets), bool(exact))
    limits = _limits_of(ets)
    with _TABLES_LOCK:
        hit = _TABLES.get(key)
        # the same object (an id is reused only once the object is gone: not while kept here), with the same joint
        # limits and length (an ETS whose limits were changed in place is built anew)
        if hit is not None and hit[0] is ets and hit[2] == limits:
            _TABLES.move_to_end(key)
            return tuple(a.copy() for a in hit[1])
    tables = _build_table(ets, getattr(arm, "name", "arm"), exact)
    with _TABLES_LOCK:
        _TABLES[key] = (ets, tables, limits)
        while len(_TABLES) > _TABLES_SIZE:
            _TABLES.popitem(last=False)
    return tuple(a.copy() for a in tables)


def _limits_of(ets) -> tuple:
    """What of an ETS can change in place and decides its tables: its length and each element's joint limits (bytes)."""
    return (len(ets), tuple(None if getattr(et, "qlim", None) is None else np.asarray(et.qlim, dtype=float).tobytes() for et in ets))


def _build_table(ets, name: str, exact: bool):
    runs: list[list[np.ndarray]] = [[]]  # constant elements before each joint, and after the last
    codes: list[int] = []
    qlim_cols: list[tuple[float, float]] = []
    for idx, et in enumerate(ets):
        if getattr(et, "_isstaticsym", False):
            raise NotImplementedError(f"{name}: element {idx} ({et}) is symbolic; the compiled kinematics are numeric only")
        if et.isjoint:
            kind = et.kind
            if kind not in JOINT_CODES:
                raise NotImplementedError(
                    f"{name}: joint element {idx} has kind {kind!r}; only {sorted(JOINT_CODES)} are supported"
                )
            if getattr(et, "_offset", 0) != 0:
                raise NotImplementedError(
                    f"{name}: joint element {idx} has an ET offset, which the toolbox's C++ path does not support"
                )
            if et.jindex != len(codes):
                raise NotImplementedError(
                    f"{name}: joint element {idx} has jindex {et.jindex}, expected {len(codes)} (joints must be in index order)"
                )
            codes.append(JOINT_CODES[kind] + (FLIP if et.isflip else 0))
            if et.qlim is None:
                lim = (-np.pi, np.pi) if kind[0] == "R" else (0.0, 1.0)
            else:
                lim = tuple(float(v) for v in np.asarray(et.qlim, dtype=float).ravel()[:2])
            qlim_cols.append(lim)
            runs.append([])
        else:
            M = np.array(et.A(), dtype=float, order="C")
            if M.shape != (4, 4) or not np.all(np.isfinite(M)) or not np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0]):
                raise NotImplementedError(f"{name}: constant element {idx} ({et}) is not a finite 4x4 homogeneous transform")
            runs[-1].append(M)
    n = len(codes)
    if n == 0:
        raise NotImplementedError(f"{name}: the ETS has no joints")
    if exact:
        consts_l: list[np.ndarray] = []
        jtype_l: list[int] = []
        for k, run in enumerate(runs):
            mats = run if run else [np.eye(4)]
            for i, M in enumerate(mats):
                consts_l.append(M)
                last = i == len(mats) - 1
                if k < n and last:
                    jtype_l.append(codes[k])
                else:
                    jtype_l.append(NO_JOINT)
        jtype_l.pop()  # the very last constant closes the chain
        consts = np.ascontiguousarray(np.array(consts_l, dtype=float))
        jtype = np.array(jtype_l, dtype=np.int64)
    else:
        consts = np.ascontiguousarray(np.array([_merge(run) for run in runs], dtype=float))
        jtype = np.array(codes, dtype=np.int64)
    qlim = np.ascontiguousarray(np.array(qlim_cols, dtype=float).T)
    return consts, jtype, qlim
