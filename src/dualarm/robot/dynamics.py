"""Rigid-body data of an arm: its DH table and, per link, mass, centre of mass, inertia and drive (SI, joint side).

The toolbox's DH models carry their kinematics and, in part, their dynamics;
this module reads both (only :mod:`dualarm.robot` imports the toolbox) into
an :class:`ArmDynamics` of plain arrays that the physics plant
(:mod:`dualarm.plant`) turns into a MuJoCo model.

Where the data come from (``ArmDynamics.sources`` says it per quantity):

* Puma560: the toolbox's model is complete (Armstrong, Khatib and Burdick's
  measurements, via Corke): m, r, I, Jm, G, B, Tc.  Armature ``Jm G^2``,
  viscous friction ``B G^2`` and Coulomb friction ``|G| mean(|Tc+|, |Tc-|)``
  are referred to the joint, as :meth:`roboticstoolbox.Link.friction` does.
  Torque limits (not in the toolbox's model): the joint torque maxima
  commonly quoted for the Puma 560 in the computed-torque literature
  (97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N m).
* UR3/UR5/UR10: masses and centres of mass from the toolbox (Universal
  Robots' published parameters); the UR10's inertias from the toolbox, the
  UR3's and UR5's estimated as slender cylinders; torque limits published by
  Universal Robots; armature and friction estimated (harmonic drives, ratio
  about 100).
* IRB140, KR5, Stanford and custom DH tables: estimates (the toolbox's
  IRB140 centres of mass are metres off the arm and the Stanford arm's are
  implausible; the KR5 has none): masses from the arm's published total
  weight split by link, centres of mass half-way along each link, slender
  cylinder inertias, torque limits, armature and friction estimated.

Every value can be replaced from the scenario (``[slave.dynamics]``,
``[master.dynamics]``, see :func:`arm_dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dualarm.errors import ConfigError

#: radius (m) of the slender cylinder a link's inertia is estimated as
LINK_RADIUS_M = 0.04

#: estimates per model: moving link masses (kg), torque limits (N m; N for a
#: prismatic joint), armature (kg m^2; kg), viscous (N m s/rad) and Coulomb
#: (N m) friction, all at the joint
_ESTIMATES: dict[str, dict[str, tuple[float, ...]]] = {
    "Puma560": {"torque_limit": (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)},
    "UR3": {"torque_limit": (56.0, 56.0, 28.0, 12.0, 12.0, 12.0), "armature": (0.1, 0.1, 0.1, 0.02, 0.02, 0.02),
            "damping": (2.0, 2.0, 1.0, 0.5, 0.5, 0.5), "coulomb": (2.0, 2.0, 1.0, 0.4, 0.4, 0.4)},
    "UR5": {"torque_limit": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0), "armature": (0.4, 0.4, 0.4, 0.1, 0.1, 0.1),
            "damping": (5.0, 5.0, 3.0, 1.0, 1.0, 1.0), "coulomb": (4.0, 4.0, 3.0, 1.0, 1.0, 1.0)},
    "UR10": {"torque_limit": (330.0, 330.0, 150.0, 56.0, 56.0, 56.0), "armature": (1.0, 1.0, 0.4, 0.1, 0.1, 0.1),
             "damping": (8.0, 8.0, 4.0, 1.5, 1.5, 1.5), "coulomb": (8.0, 8.0, 4.0, 1.5, 1.5, 1.5)},
    "IRB140": {"mass": (27.0, 22.0, 13.0, 6.0, 3.0, 1.0), "torque_limit": (250.0, 250.0, 120.0, 30.0, 30.0, 15.0),
               "armature": (1.2, 1.2, 0.5, 0.1, 0.1, 0.05), "damping": (8.0, 8.0, 4.0, 1.0, 1.0, 0.5),
               "coulomb": (8.0, 8.0, 4.0, 1.0, 1.0, 0.5)},
    "KR5": {"mass": (35.0, 25.0, 15.0, 6.0, 3.0, 1.0), "torque_limit": (300.0, 300.0, 150.0, 40.0, 40.0, 20.0),
            "armature": (1.5, 1.5, 0.6, 0.1, 0.1, 0.05), "damping": (8.0, 8.0, 4.0, 1.0, 1.0, 0.5),
            "coulomb": (8.0, 8.0, 4.0, 1.0, 1.0, 0.5)},
    "Stanford": {"mass": (9.29, 5.01, 4.25, 1.08, 0.63, 0.51), "torque_limit": (100.0, 100.0, 300.0, 20.0, 20.0, 20.0),
                 "armature": (0.953, 2.193, 0.782, 0.106, 0.097, 0.020), "damping": (2.0, 2.0, 20.0, 0.5, 0.5, 0.5),
                 "coulomb": (2.0, 2.0, 20.0, 0.5, 0.5, 0.5)},
    "custom": {"mass": (10.0, 10.0, 5.0, 2.0, 1.0, 0.5), "torque_limit": (200.0, 200.0, 100.0, 30.0, 30.0, 15.0),
               "armature": (0.5, 0.5, 0.3, 0.05, 0.05, 0.02), "damping": (4.0, 4.0, 2.0, 0.5, 0.5, 0.2),
               "coulomb": (4.0, 4.0, 2.0, 0.5, 0.5, 0.2)},
}
#: which models' toolbox values are taken: (mass, centre of mass, inertia, drive)
_FROM_TOOLBOX = {"Puma560": ("mass", "com", "inertia", "drive"), "UR3": ("mass", "com"), "UR5": ("mass", "com"),
                 "UR10": ("mass", "com", "inertia")}


@dataclass(frozen=True)
class ArmDynamics:
    """One arm's kinematic chain and rigid-body data, n joints, SI units, joint side.

    Kinematics: ``prismatic`` (n,) bool, ``modified`` (True: Craig's modified
    DH), ``d``, ``a`` (m), ``alpha``, ``theta`` (rad; the fixed joint angle of
    a prismatic joint), ``offset`` (rad or m), ``base`` and ``tool`` (4x4:
    world <- the chain's base, last link frame <- tool).  Links: ``mass`` (kg),
    ``com`` (n, 3; m, in the link's DH frame), ``inertia`` (n, 3, 3; kg m^2
    about the centre of mass, link frame axes).  Drives at the joint:
    ``armature`` (kg m^2), ``damping`` (N m s/rad), ``coulomb`` (N m) and
    ``torque_limit`` (N m) (kg, N s/m, N, N for a prismatic joint).
    ``sources`` names, per quantity, "toolbox", "estimate" or "scenario".
    """

    prismatic: np.ndarray
    modified: bool
    d: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray
    offset: np.ndarray
    base: np.ndarray
    tool: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    damping: np.ndarray
    coulomb: np.ndarray
    torque_limit: np.ndarray
    sources: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.d)

    def without_friction(self) -> ArmDynamics:
        """The same arm with no viscous or Coulomb friction."""
        return replace(self, damping=np.zeros(self.n), coulomb=np.zeros(self.n))


def _link_vector(dyn_kin: dict, i: int) -> np.ndarray:
    """Vector (m, link frame i) from link frame i's origin to the previous frame's: the link as a segment."""
    d, a, al, off, pr, mdh = (dyn_kin[k] for k in ("d", "a", "alpha", "offset", "prismatic", "modified"))
    if mdh:  # frame i sits at joint i; its link runs to joint i+1 (the next row's a, alpha and d)
        if i + 1 < len(d):
            ca, sa = np.cos(al[i + 1]), np.sin(al[i + 1])
            return np.array([a[i + 1], -sa * d[i + 1], ca * d[i + 1]])
        return np.zeros(3)
    # standard: frame i at the link's end; the previous origin is at -Rx(alpha)^T (a, 0, 0) - Rx^T (0, 0, d)
    ca, sa = np.cos(al[i]), np.sin(al[i])
    dd = d[i] if not pr[i] else d[i] + off[i]
    return -np.array([a[i], sa * dd, ca * dd])


def slender_inertia(mass_kg: float, segment_m: np.ndarray, radius_m: float = LINK_RADIUS_M) -> np.ndarray:
    """Inertia (3x3, kg m^2, about the centre) of a solid cylinder of radius ``radius_m`` along ``segment_m``."""
    L = float(np.linalg.norm(segment_m))
    u = segment_m / L if L > 1e-9 else np.array([0.0, 0.0, 1.0])
    axial = 0.5 * mass_kg * radius_m**2
    perp = mass_kg * (3 * radius_m**2 + L**2) / 12.0
    return axial * np.outer(u, u) + perp * (np.eye(3) - np.outer(u, u))


def dynamics_from_toolbox(robot, model: str, base=None, tool=None) -> ArmDynamics:
    """An :class:`ArmDynamics` from a toolbox ``DHRobot``: its table, and its dynamics where ``model``'s are taken.

    ``model`` names the estimates to fill in (a key of the estimate table;
    any other name takes the generic ones of a custom arm).  ``base`` /
    ``tool`` (4x4) are placed outside the toolbox's own base and tool.
    """
    links = robot.links
    n = len(links)
    kin = {
        "prismatic": np.array([bool(L.isprismatic) for L in links]),
        "modified": bool(robot.mdh),
        "d": np.array([float(L.d) for L in links]),
        "a": np.array([float(L.a) for L in links]),
        "alpha": np.array([float(L.alpha) for L in links]),
        "theta": np.array([float(L.theta) for L in links]),
        "offset": np.array([float(L.offset) for L in links]),
    }
    B = np.eye(4) if base is None else np.asarray(base, dtype=float)
    Tl = np.eye(4) if tool is None else np.asarray(tool, dtype=float)
    rb = np.eye(4) if robot.base is None else np.asarray(robot.base.A, dtype=float)
    rt = np.eye(4) if robot.tool is None else np.asarray(robot.tool.A, dtype=float)
    key = model if model in _ESTIMATES else "custom"
    est = _ESTIMATES[key]
    take = _FROM_TOOLBOX.get(model, ())
    src = {}
    if "mass" in take:
        mass, src["mass"] = np.array([float(L.m) for L in links]), "toolbox"
    else:
        mass, src["mass"] = np.array(est["mass"][:n], dtype=float), "estimate"
    segs = [_link_vector(kin, i) for i in range(n)]
    if "com" in take:
        com, src["com"] = np.array([np.asarray(L.r, dtype=float).reshape(3) for L in links]), "toolbox"
    else:
        com, src["com"] = np.array([0.5 * s for s in segs]), "estimate"
    if "inertia" in take:
        inertia, src["inertia"] = np.array([np.asarray(L.I, dtype=float).reshape(3, 3) for L in links]), "toolbox"
    else:
        inertia, src["inertia"] = np.array([slender_inertia(m, s) for m, s in zip(mass, segs)]), "estimate"
    if "drive" in take:
        G = np.array([abs(float(L.G)) for L in links])
        armature = np.array([float(L.Jm) for L in links]) * G**2
        damping = np.array([float(L.B) for L in links]) * G**2
        coulomb = np.array([0.5 * (abs(float(L.Tc[0])) + abs(float(L.Tc[1]))) for L in links]) * G
        src.update(armature="toolbox", damping="toolbox", coulomb="toolbox")
    else:
        armature, damping, coulomb = (np.array(est[k][:n], dtype=float) for k in ("armature", "damping", "coulomb"))
        src.update(armature="estimate", damping="estimate", coulomb="estimate")
    src["torque_limit"] = "estimate" if key in ("IRB140", "KR5", "Stanford", "custom") else "published"
    return ArmDynamics(
        base=B @ rb, tool=rt @ Tl, mass=mass, com=com, inertia=inertia, armature=armature, damping=damping,
        coulomb=coulomb, torque_limit=np.array(est["torque_limit"][:n], dtype=float), sources=src, **kin,
    )


def arm_dynamics(arm, spec=None) -> ArmDynamics:
    """The rigid-body data of an :class:`~dualarm.robot.Arm` (placed by its base and tool), with ``spec``'s overrides.

    ``spec``: a scenario's ``DynamicsSpec`` (or None): every field given
    replaces the model's values (mass_kg, com_m, inertia_kg_m2 as principal
    moments about the link frame's axes, armature_kg_m2, damping_N_m_s_rad,
    coulomb_N_m, torque_limit_N_m).
    """
    dyn = dynamics_from_toolbox(arm._robot, arm.model, arm.base, arm.tool)
    if spec is None:
        return dyn
    kw, src = {}, dict(dyn.sources)
    for name, attr in (("mass_kg", "mass"), ("com_m", "com"), ("armature_kg_m2", "armature"), ("damping_N_m_s_rad", "damping"),
                       ("coulomb_N_m", "coulomb"), ("torque_limit_N_m", "torque_limit")):
        v = getattr(spec, name, None)
        if v is not None:
            kw[attr] = np.asarray(v, dtype=float).reshape(np.shape(getattr(dyn, attr)))
            src[attr] = "scenario"
    I = getattr(spec, "inertia_kg_m2", None)
    if I is not None:
        kw["inertia"] = np.array([np.diag(row) for row in np.asarray(I, dtype=float)])
        src["inertia"] = "scenario"
    elif "mass" in kw and dyn.sources["inertia"] == "estimate":  # re-estimate the cylinders for the new masses
        kin = {k: getattr(dyn, k) for k in ("prismatic", "modified", "d", "a", "alpha", "theta", "offset")}
        kw["inertia"] = np.array([slender_inertia(m, _link_vector(kin, i)) for i, m in enumerate(kw["mass"])])
    if np.any(kw.get("torque_limit", dyn.torque_limit) <= 0):
        raise ConfigError("every torque limit must be > 0", "dynamics.torque_limit_N_m")
    return replace(dyn, sources=src, **kw)


__all__ = ["LINK_RADIUS_M", "ArmDynamics", "arm_dynamics", "dynamics_from_toolbox", "slender_inertia"]
