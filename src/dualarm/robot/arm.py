"""The one adapter over the Robotics Toolbox for Python.

Only this module imports :mod:`roboticstoolbox`.  Everything else in the
package sees an :class:`Arm`: forward kinematics, the geometric Jacobian and
inverse kinematics, on plain ndarrays, in SI units (m, rad).

The arm is the toolbox's DH model turned into an elementary transform sequence
(``.ets()``) with the base placement and the tool offset folded in, so the
toolbox's C++ routines (``eval``, ``jacob0``, ``ik_LM``) do all the work.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import roboticstoolbox as rtb
from roboticstoolbox import ET, ETS

try:  # the toolbox's compiled kernels, called without its per-call Python checks (5x faster)
    from roboticstoolbox.ets.fknm import _c_ETS_fkine, _c_ETS_jacob0, _c_IK_LM_c
except ImportError:  # pragma: no cover - a toolbox without the compiled extension
    _c_ETS_fkine = _c_ETS_jacob0 = _c_IK_LM_c = None

from dualarm.errors import ConfigError, UnreachableTarget
from dualarm.robot.models import HOME_POSTURES_DEG, MODEL_NAMES


@dataclass(frozen=True)
class DHJoint:
    """One revolute joint of a standard DH table (m, rad)."""

    d_m: float
    a_m: float
    alpha_rad: float
    offset_rad: float = 0.0
    qlim_rad: tuple[float, float] = (-np.pi, np.pi)


@lru_cache(maxsize=32)
def _toolbox_model(name: str | None, dh: tuple[DHJoint, ...] | None):
    """(the toolbox's DH robot, its ETS) per model name or DH table, built once per process.

    Building them is most of an :class:`Arm`'s cost (about 20 ms for the
    Puma 560, deep copies of the elementary transforms); a cell builds two
    arms and a study many cells of the same models.  Both are only read
    afterwards (the kinematics go through the ETS's compiled handle), so the
    arms of one model share them.
    """
    robot = _dh_robot(name, list(dh) if dh is not None else None)
    return robot, robot.ets()


@lru_cache(maxsize=64)
def _placed_ets(name: str | None, dh: tuple[DHJoint, ...] | None, base: bytes, tool: bytes):
    """(base * ETS * tool, base * ETS) for an arm placed at ``base`` with ``tool`` (4x4 float64 bytes), built once."""
    _, ets = _toolbox_model(name, dh)
    B = ET.SE3(np.frombuffer(base, dtype=float).reshape(4, 4).copy())
    Tt = ET.SE3(np.frombuffer(tool, dtype=float).reshape(4, 4).copy())
    return ETS(B) * ets * ETS(Tt), ETS(B) * ets


def _dh_robot(name: str | None, dh: list[DHJoint] | None) -> "rtb.DHRobot":
    if dh is not None:
        links = [
            rtb.RevoluteDH(d=j.d_m, a=j.a_m, alpha=j.alpha_rad, offset=j.offset_rad, qlim=np.array(j.qlim_rad))
            for j in dh
        ]
        return rtb.DHRobot(links, name="custom")
    if name not in MODEL_NAMES:
        raise ConfigError(f"unknown robot model {name!r}; choose one of {', '.join(MODEL_NAMES)}", "model")
    return getattr(rtb.models.DH, name)()


class Arm:
    """A serial arm placed in the world: ``T_world_tool(q) = base @ fk_dh(q) @ tool``.

    Parameters
    ----------
    model:
        name of a toolbox DH model (see :data:`MODEL_NAMES`), ignored when
        ``dh`` is given.
    base:
        4x4 pose of the arm's base in the world frame (m).
    tool:
        4x4 pose of the tool frame in the flange frame (m).
    dh:
        optional custom DH table (list of :class:`DHJoint`), revolute joints.
    """

    def __init__(self, model: str = "Puma560", base=None, tool=None, dh: list[DHJoint] | None = None, name: str = ""):
        key = (None, tuple(dh)) if dh is not None else (model, None)
        try:
            hash(key)
        except TypeError:  # a DH row with unhashable fields (a list of limits): built for this arm alone
            key = None
        robot, robot_ets = _toolbox_model(*key) if key else _toolbox_model.__wrapped__(None, tuple(dh))
        if robot.n != 6:
            raise ConfigError(f"model {model!r} has {robot.n} joints; a 6-DOF arm is required", "model")
        self.model = "custom" if dh is not None else model
        self.name = name or self.model
        self.base = np.eye(4) if base is None else np.array(base, dtype=float)
        self.tool = np.eye(4) if tool is None else np.array(tool, dtype=float)
        # the toolbox's objects per model and placement, shared by arms built alike (see _toolbox_model)
        if key:
            self._ets, self._base_only = _placed_ets(*key, np.ascontiguousarray(self.base).tobytes(),
                                                     np.ascontiguousarray(self.tool).tobytes())
        else:
            self._ets = ETS(ET.SE3(self.base)) * robot_ets * ETS(ET.SE3(self.tool))
            self._base_only = ETS(ET.SE3(self.base)) * robot_ets
        self.n = 6
        self.qlim = np.array(robot.qlim, dtype=float)  # (2, n) rad
        self.q_nominal = np.asarray(getattr(robot, "qn", np.zeros(6)), dtype=float)
        #: which joints are prismatic (their values are in m, not rad)
        self.prismatic = np.array([bool(L.isprismatic) for L in robot.links])
        self._q_home: np.ndarray | None = None
        self._reach_m: float | None = None
        # link geometry for drawing: frame origins of every joint (see link_points)
        self._robot = robot
        # fast path: the same C++ routines as ets.eval / jacob0 / ik_LM, minus
        # the argument handling of the Python wrappers (checked equal in the tests)
        self._fknm = getattr(self._ets, "_fknm", None)
        self.fast = self._fknm is not None and _c_ETS_fkine is not None

    # ------------------------------------------------------------- postures
    @property
    def q_home(self) -> np.ndarray:
        """Default home posture (rad; m for prismatic joints).

        A named model's documented posture (:data:`~dualarm.robot.models.HOME_POSTURES_DEG`);
        for a custom DH table the best-conditioned posture found by
        :func:`~dualarm.robot.postures.well_conditioned_posture`.
        """
        if self._q_home is None:
            if self.model in HOME_POSTURES_DEG:
                self._q_home = self.posture_from_edge(HOME_POSTURES_DEG[self.model])
            else:
                from dualarm.robot.postures import well_conditioned_posture

                self._q_home = well_conditioned_posture(self)
        return self._q_home.copy()

    def posture_from_edge(self, values) -> np.ndarray:
        """Joint values from deg (revolute) and mm (prismatic) to SI (rad, m)."""
        v = np.asarray(values, dtype=float)
        return np.where(self.prismatic, v * 1e-3, np.radians(v))

    def posture_to_edge(self, q) -> np.ndarray:
        """Joint values from SI (rad, m) to deg (revolute) and mm (prismatic)."""
        q = np.asarray(q, dtype=float)
        return np.where(self.prismatic, q * 1e3, np.degrees(q))

    # ------------------------------------------------------------ kinematics
    def fk(self, q) -> np.ndarray:
        """Tool pose in the world frame, 4x4 homogeneous transform (m)."""
        q = np.ascontiguousarray(q, dtype=float)
        if self.fast:
            return _c_ETS_fkine(self._fknm, q, None, None, False)
        return self._ets.eval(q)

    def jacobian(self, q) -> np.ndarray:
        """Geometric Jacobian of the tool in the world frame, (6, n): [v (m/s); w (rad/s)] per rad/s."""
        q = np.ascontiguousarray(q, dtype=float)
        if self.fast:
            return _c_ETS_jacob0(self._fknm, q, None)
        return self._ets.jacob0(q)

    def _ik_lm(self, T, q0, ilimit: int, tol_E: float):
        """(q, success, residual) from the toolbox's LM solver, one search from q0, joint limits on."""
        if self.fast:
            q, ok, _it, _se, res = _c_IK_LM_c(self._fknm, T, q0, ilimit, 1, tol_E, True, None, 1.0, "chan")
            return np.asarray(q, dtype=float), bool(ok), float(res)
        sol = self._ets.ik_LM(T, q0=q0, ilimit=ilimit, slimit=1, tol=tol_E, joint_limits=True)
        return np.asarray(sol.q, dtype=float), bool(sol.success), float(sol.residual)

    def manipulability(self, q) -> float:
        """Yoshikawa manipulability sqrt(det(J J^T)) of the full 6x6 Jacobian."""
        J = self.jacobian(q)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def within_limits(self, q, margin_rad: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.qlim[0] + margin_rad) and np.all(q <= self.qlim[1] - margin_rad))

    def limit_margin(self, q) -> np.ndarray:
        """Distance of each joint to its nearer limit (rad; m for prismatic joints), negative outside."""
        q = np.asarray(q, dtype=float)
        return np.minimum(q - self.qlim[0], self.qlim[1] - q)

    @property
    def reach_m(self) -> float:
        """Largest distance (m) from the shoulder (the first joint's frame) to the tool, within the limits."""
        if self._reach_m is None:
            from dualarm.robot.postures import reach

            self._reach_m = reach(self)
        return self._reach_m

    def shoulder(self, q) -> np.ndarray:
        """World position (m) of the shoulder: the origin of the first joint's frame."""
        T = self.base @ np.asarray(self._robot.links[0].A(float(np.asarray(q, dtype=float)[0])))
        return T[:3, 3]

    def why_unreachable(self, T_world, q0) -> str:
        """How far (mm) the closest pose found from ``q0`` is from ``T_world``, and what stopped it.

        See :func:`dualarm.robot.postures.reach_diagnosis`.
        """
        from dualarm.robot.postures import reach_diagnosis

        return reach_diagnosis(self, T_world, q0)

    def ik(self, T_world, q0, tol_m: float = 1e-9, max_iterations: int = 60, explain: bool = False) -> np.ndarray:
        """Joint angles (rad) that put the tool at ``T_world``, seeded from ``q0``.

        Uses the toolbox's C++ Levenberg-Marquardt solver from the seed only
        (no random restarts, so the solution stays on the seed's branch) with
        joint limits respected.  Raises :class:`UnreachableTarget` if no
        solution within ``tol_m`` (position, and the same number in rad for
        orientation) is found; with ``explain`` its message says how far off
        the target is and why (:meth:`why_unreachable`, a few ms).
        """
        T = np.ascontiguousarray(T_world, dtype=float)
        q0 = np.ascontiguousarray(q0, dtype=float)
        if T.shape != (4, 4) or q0.shape != (self.n,):
            raise ConfigError(f"need a 4x4 target and {self.n} seed angles, got {T.shape} and {q0.shape}", "ik")
        # the toolbox's tolerance is on E = 0.5 e'e
        tol_E = 0.5 * tol_m**2
        q, ok, res = self._ik_lm(T, q0, max_iterations, tol_E)
        if not ok:
            # one more attempt with a larger budget and a slightly perturbed seed
            q, ok, res = self._ik_lm(T, q0 + 1e-3, 4 * max_iterations, tol_E)
        if not ok:
            why = f": {self.why_unreachable(T, q0)}" if explain else ""
            raise UnreachableTarget(
                f"{self.name}: no IK solution within joint limits for target position "
                f"{np.round(T[:3, 3], 4).tolist()} m (residual {res:.2e}){why}"
            )
        return q

    def link_points(self, q) -> np.ndarray:
        """World positions (m) of the base, every joint frame and the tool: (n + 2, 3), for drawing."""
        q = np.asarray(q, dtype=float)
        frames = self._robot.fkine_all(q)  # base frame, then one per link
        pts = [self.base @ np.asarray(T) for T in frames.A]
        out = [p[:3, 3] for p in pts]
        out.append(self.fk(q)[:3, 3])
        return np.array(out)


__all__ = ["Arm", "DHJoint", "MODEL_NAMES"]
