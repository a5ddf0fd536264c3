"""MJCF (MuJoCo's model format) of one arm, generated from its DH table and rigid-body data.

The chain: one body per joint, nested.  Body i sits where joint i acts and
carries the joint (a hinge or a slide along its z axis); link frame i (the
DH frame the toolbox's centre of mass and inertia are given in) is a fixed
transform ``C_i`` of body i, and body i+1 is placed at ``C_i P_{i+1}``:

========================  ===================================  ================
convention, joint         P_i (previous link frame -> body i)  C_i (body i -> link frame i)
========================  ===================================  ================
standard DH, revolute     identity                             Rz(offset) Tz(d) Tx(a) Rx(alpha)
standard DH, prismatic    Rz(theta)                            Tz(offset) Tx(a) Rx(alpha)
modified DH, revolute     Rx(alpha) Tx(a) Rz(offset)           Tz(d)
modified DH, prismatic    Rx(alpha) Tx(a) Rz(theta) Tz(offset) identity
========================  ===================================  ================

so the joint coordinate is the toolbox's q.  The base is ``base P_1`` in the
world; the tool is a site ``tool`` at ``C_n tool`` in the last body.

Drives: the joint's ``armature`` (motor inertia behind the gear, ``Jm G^2``),
``damping`` (viscous friction) and ``frictionloss`` (Coulomb friction, with a
near-hard impedance, :data:`STICTION_IMPEDANCE`, so a joint sticks);
``actuatorfrcrange`` is the joint's torque limit, which clamps the sum of
its actuators: a position servo (``kp``, ``kv``, set after compilation by
:mod:`dualarm.plant.physics`), a torque motor (the feedforward) and gravity
compensation (``gravcomp`` on every body, routed through the actuators).
Contacts are off; joint limits are not modelled (the IK keeps to them).

MuJoCo's compiler refuses an inertia that violates the triangle inequality
A + B >= C (the toolbox's Puma560 has three: link 1 has only Iyy, link 3's
Iyy exceeds Ixx + Izz, and the UR10's link 5): the text carries a feasible
one (the two smaller principal moments raised) and :func:`build_model`
writes every link's exact principal moments and axes into the compiled
model, where nothing checks them (the dynamics then equal the toolbox's,
tested); ``regularised`` lists the links whose text inertia was raised.  The
compiled model's only changes to the data are the floors
:data:`INERTIA_FLOOR` and :data:`MASS_FLOOR` (a principal moment of 0, a
massless link); an inertia with a negative principal moment (not physical)
warns, naming the arm and the link.
"""

from __future__ import annotations

import warnings

import numpy as np

#: MuJoCo's impedance of the Coulomb friction (frictionloss) constraint: near hard, so that a joint
#: whose torque stays below the friction level sticks; with MuJoCo's default (0.9 0.95 ...) a
#: Puma joint held 0.5 deg short of its set-point crept to within 3 % of the offset in 1.5 s (measured)
STICTION_IMPEDANCE = "0.999 0.999 0.001 0.5 2"
#: physics integrators the scenario may name (MuJoCo's)
INTEGRATORS = ("implicitfast", "Euler", "implicit", "RK4")
#: the least principal moment (kg m^2) and mass (kg) a moving link gets in the compiled model: a moment of 0
#: (the toolbox's Puma link 1 has only Iyy) or a massless link is raised to it, which changes no dynamics
#: measurably (the mass matrix equals the toolbox's to 1e-9, tested); a negative moment warns
INERTIA_FLOOR, MASS_FLOOR = 1e-12, 1e-9


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tx(x):
    T = np.eye(4)
    T[0, 3] = x
    return T


def _tz(z):
    T = np.eye(4)
    T[2, 3] = z
    return T


def joint_transforms(dyn, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(P_i, C_i) of joint i (see the module's table)."""
    d, a, al, th, off = dyn.d[i], dyn.a[i], dyn.alpha[i], dyn.theta[i], dyn.offset[i]
    pr = bool(dyn.prismatic[i])
    if not dyn.modified:
        if pr:
            return _rz(th), _tz(off) @ _tx(a) @ _rx(al)
        return np.eye(4), _rz(off) @ _tz(d) @ _tx(a) @ _rx(al)
    if pr:
        return _rx(al) @ _tx(a) @ _rz(th) @ _tz(off), np.eye(4)
    return _rx(al) @ _tx(a) @ _rz(off), _tz(d)


def quaternion(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def feasible_inertia(I) -> tuple[np.ndarray, bool]:
    """The inertia with its smaller principal moments raised to satisfy A + B >= C; and whether it changed."""
    I = 0.5 * (np.asarray(I, dtype=float) + np.asarray(I, dtype=float).T)
    w, V = np.linalg.eigh(I)  # ascending
    w = np.maximum(w, 0.0)
    gap = w[2] * (1 + 1e-6) - w[0] - w[1]
    if gap <= 0:
        return I, False
    w = w + np.array([0.5 * gap, 0.5 * gap, 0.0])
    return (V * w) @ V.T, gap > 1e-6 * max(w[2], 1e-12)


def _f(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _pose_attrs(T) -> str:
    return f'pos="{_f(T[:3, 3])}" quat="{_f(quaternion(T[:3, :3]))}"'


def arm_mjcf(dyn, timestep_s: float, integrator: str = "implicitfast", friction: bool = True, name: str = "arm",
             gravity_compensation: bool = True) -> tuple[str, list[int]]:
    """The MJCF text of one arm (see the module docstring), and the links whose inertia was regularised.

    ``friction`` False leaves out damping and Coulomb friction (armature
    stays).  Names: bodies ``link1..n``, joints ``j1..n``, actuators
    ``servo1..n`` (position) and ``ff1..n`` (torque), site ``tool``.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; choose one of {', '.join(INTEGRATORS)}")
    n = dyn.n
    regularised = []
    body_open = []
    T_prev = np.asarray(dyn.base, dtype=float)  # parent body -> the previous link frame
    gc = ' gravcomp="1"' if gravity_compensation else ""
    for i in range(n):
        P, C = joint_transforms(dyn, i)
        I, changed = feasible_inertia(dyn.inertia[i])
        if changed:
            regularised.append(i)
        R = C[:3, :3]
        Ib = R @ I @ R.T
        com = C[:3, :3] @ dyn.com[i] + C[:3, 3]
        mass = max(float(dyn.mass[i]), MASS_FLOOR)  # MuJoCo wants a moving body to have mass
        full = [Ib[0, 0], Ib[1, 1], Ib[2, 2], Ib[0, 1], Ib[0, 2], Ib[1, 2]]
        kind = "slide" if dyn.prismatic[i] else "hinge"
        lim = float(dyn.torque_limit[i])
        fr = (f' damping="{float(dyn.damping[i])!r}" frictionloss="{float(dyn.coulomb[i])!r}" solimpfriction="{STICTION_IMPEDANCE}"'
              if friction else "")
        body_open.append(
            f'<body name="link{i + 1}" {_pose_attrs(T_prev @ P)}{gc}>'
            f'<joint name="j{i + 1}" type="{kind}" axis="0 0 1" armature="{float(dyn.armature[i])!r}"{fr}'
            f' actuatorfrcrange="{-lim!r} {lim!r}" actuatorgravcomp="{"true" if gravity_compensation else "false"}"/>'
            f'<inertial pos="{_f(com)}" mass="{mass!r}" fullinertia="{_f(full)}"/>'
        )
        T_prev = C
    site = f'<site name="tool" {_pose_attrs(T_prev @ np.asarray(dyn.tool, dtype=float))}/>'
    bodies = "".join(body_open) + site + "</body>" * n
    acts = "".join(f'<position name="servo{i + 1}" joint="j{i + 1}" kp="1" kv="0"/>' for i in range(n))
    acts += "".join(f'<motor name="ff{i + 1}" joint="j{i + 1}"/>' for i in range(n))
    xml = (
        f'<mujoco model="{name}"><compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{float(timestep_s)!r}" integrator="{integrator}" gravity="0 0 -9.81">'
        f'<flag contact="disable"/></option>'
        f"<worldbody>{bodies}</worldbody><actuator>{acts}</actuator></mujoco>"
    )
    return xml, regularised


def principal(I) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) and the quaternion (w, x, y, z) of their axes, of a symmetric inertia."""
    w, V = np.linalg.eigh(0.5 * (np.asarray(I, dtype=float) + np.asarray(I, dtype=float).T))
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return np.maximum(w, 0.0), quaternion(V)


def build_model(dyn, timestep_s: float, integrator: str = "implicitfast", friction: bool = True, name: str = "arm",
                gravity_compensation: bool = True):
    """The compiled ``mujoco.MjModel`` of one arm with every link's exact inertia (see the module docstring), and the regularised links."""
    import mujoco

    xml, reg = arm_mjcf(dyn, timestep_s, integrator, friction, name, gravity_compensation)
    m = mujoco.MjModel.from_xml_string(xml)
    for i in range(dyn.n):
        R = joint_transforms(dyn, i)[1][:3, :3]
        I = R @ np.asarray(dyn.inertia[i], dtype=float) @ R.T
        moments = np.linalg.eigvalsh(0.5 * (I + I.T))
        lowest = float(moments[0])
        if lowest < -1e-9 * max(float(moments[-1]), 1e-3):  # beyond rounding
            warnings.warn(f"{name}: link {i + 1}'s inertia is not positive semi-definite (principal moment {lowest:.3g} kg m^2): "
                          "its negative moment is set to 0", stacklevel=2)
        w, q = principal(I)
        b = i + 1  # body 0 is the world
        m.body_inertia[b] = np.maximum(w, INERTIA_FLOOR)
        m.body_iquat[b] = q
        m.body_sameframe[b] = 0  # the compiler's shortcut for an inertial frame equal to the body's: no longer true
        m.body_simple[b] = 0
    return m, reg


__all__ = ["INERTIA_FLOOR", "INTEGRATORS", "MASS_FLOOR", "STICTION_IMPEDANCE", "arm_mjcf", "build_model", "feasible_inertia", "joint_transforms", "principal", "quaternion"]
