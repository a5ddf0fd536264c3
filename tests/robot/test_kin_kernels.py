"""The compiled kinematics (numba) against the toolbox path of Arm, number for number.

``kin_table(arm, exact=True)`` keeps the toolbox's elements one by one and must
agree with the toolbox's C++ bit for bit (FK, Jacobian, every IK outcome,
including the random q it returns on failure); the default table, with runs of
constants merged, agrees to rounding.
"""

from __future__ import annotations

import ctypes
import types

import numpy as np
import pytest
from numba import njit
from roboticstoolbox import ET, ETS
from roboticstoolbox.ets.fknm import _c_Angle_Axis, _c_ETS_fkine, _c_ETS_jacob0, _c_IK_LM_c
from scipy.spatial.transform import Rotation

from dualarm.coordination.frames import transform
from dualarm.errors import UnreachableTarget
from dualarm.robot import MODEL_NAMES, Arm, DHJoint
from dualarm.robot import _kin_kernels as kk
from dualarm.robot._kin_ik import _ik_lm_chan, arm_ik_warm_ws, arm_ik_ws, ik_work_size

_srand = ctypes.CDLL(None).srand  # the generator behind the C++ solver's random restart

BASE = transform([0.3, -0.2, 0.1], [0.1, -0.2, 0.5])
TOOL = transform([0.01, 0.02, 0.05], [0.3, 0.2, 0.1])
ARMS = [*MODEL_NAMES, "custom"]
CUSTOM_DH = [
    DHJoint(0.30, 0.05, np.pi / 2, 0.1, (-2.5, 2.5)),
    DHJoint(0.00, 0.40, 0.0, -0.3, (-2.0, 2.0)),
    DHJoint(0.02, 0.05, np.pi / 2, 0.0, (-2.8, 2.8)),
    DHJoint(0.35, 0.00, -np.pi / 2, 0.2, (-3.0, 3.0)),
    DHJoint(0.00, 0.00, np.pi / 2, 0.0, (-2.0, 2.0)),
    DHJoint(0.08, 0.00, 0.0, 0.5, (-np.pi, np.pi)),
]


def _arm(name, base=BASE, tool=TOOL):
    if name == "custom":
        return Arm(dh=CUSTOM_DH, base=base, tool=tool)
    return Arm(name, base=base, tool=tool)


def _flip_arm():
    """Not an Arm: an ETS with flipped joints and every axis kind, 6 joints."""
    ets = ETS(
        [
            ET.SE3(BASE),
            ET.Rx(flip=True, qlim=[-2.0, 2.0]),
            ET.tz(0.2),
            ET.Ry(qlim=[-2.0, 2.0]),
            ET.tx(0.3),
            ET.ty(flip=True, qlim=[-0.5, 0.5]),
            ET.Ry(0.3),
            ET.Rz(flip=True, qlim=[-3.0, 3.0]),
            ET.tx(flip=True, qlim=[-0.2, 0.4]),
            ET.Rz(qlim=[-3.0, 3.0]),
            ET.tz(0.1),
            ET.SE3(TOOL),
        ]
    )
    return types.SimpleNamespace(_ets=ets, _fknm=ets._fknm, name="flip", qlim=ets.qlim)


# --------------------------------------------------------------------------- table
def test_kin_table_layout():
    arm = _arm("Stanford")
    consts, jtype, qlim = kk.kin_table(arm)
    assert consts.shape == (7, 4, 4) and jtype.shape == (6,) and qlim.shape == (2, 6)
    assert consts.dtype == np.float64 and jtype.dtype == np.int64 and qlim.dtype == np.float64
    assert consts.flags.c_contiguous and qlim.flags.c_contiguous
    assert jtype.tolist() == [2, 2, 5, 2, 2, 2]  # Rz Rz tz Rz Rz Rz
    np.testing.assert_array_equal(consts[0], BASE)  # the DH chain starts with a joint
    np.testing.assert_array_equal(qlim, arm.qlim)
    # consts[0] @ E(q0) @ consts[1] @ ... is the pose, with the elementary transforms of the toolbox
    q = np.array([0.3, -0.4, 0.8, 0.2, -0.1, 0.6])
    T = consts[0].copy()
    for k, code in enumerate(jtype):
        T = T @ ET.Rz(q[k]).A() if code == 2 else T @ ET.tz(q[k]).A()
        T = T @ consts[k + 1]
    np.testing.assert_allclose(T, arm.fk(q), atol=1e-14)

    consts_x, jtype_x, qlim_x = kk.kin_table(arm, exact=True)
    assert consts_x.shape == (jtype_x.shape[0] + 1, 4, 4) and jtype_x.shape[0] > 6
    assert jtype_x[jtype_x >= 0].tolist() == jtype.tolist() and set(jtype_x[jtype_x < 0]) == {kk.NO_JOINT}
    np.testing.assert_array_equal(qlim_x, qlim)
    assert kk.kin_table(_flip_arm())[1].tolist() == [0 + 8, 1, 4 + 8, 2 + 8, 3 + 8, 2]


def test_kin_table_rejects_what_it_does_not_support():
    offset_joint = ET.Rz()
    offset_joint.offset = 0.1
    with pytest.raises(NotImplementedError, match="offset"):
        kk.kin_table(types.SimpleNamespace(_ets=ETS([ET.Rz(), ET.tx(0.3), offset_joint]), name="o"))
    with pytest.raises(NotImplementedError, match="index order"):
        kk.kin_table(types.SimpleNamespace(_ets=ETS([ET.Rz(jindex=1), ET.tx(0.3), ET.Rz(jindex=0)]), name="j"))
    with pytest.raises(NotImplementedError, match="no joints"):
        kk.kin_table(types.SimpleNamespace(_ets=ETS([ET.tx(0.3)]), name="c"))
    consts, jtype, _ = kk.kin_table(_arm("UR5"))
    with pytest.raises(ValueError, match="do not fit"):
        kk.fk_into(consts, jtype, np.zeros(5), np.empty((4, 4)))
    with pytest.raises(ValueError, match="do not fit"):
        kk.jacob0_into(consts, jtype, np.zeros(6), np.empty((6, 5)))


# --------------------------------------------------------------------------- FK, Jacobian
@pytest.mark.parametrize("name", ARMS)
def test_fk_and_jacobian_equal_the_toolbox(name):
    rng = np.random.default_rng(sum(map(ord, name)))
    for placed in (False, True):
        arm = _arm(name) if placed else _arm(name, None, None)
        exact = kk.kin_table(arm, exact=True)
        merged = kk.kin_table(arm)
        np.testing.assert_array_equal(exact[2], arm.qlim)
        lo, hi = arm.qlim
        out = np.empty((4, 4))
        J = np.empty((6, 6))
        err_fk = err_j = 0.0
        for _ in range(200):
            q = rng.uniform(lo - 0.5, hi + 0.5)  # beyond the limits too
            T, Jt = arm.fk(q), arm.jacobian(q)
            kk.fk_into(exact[0], exact[1], q, out)
            kk.jacob0_into(exact[0], exact[1], q, J)
            assert np.array_equal(out, T) and np.array_equal(J, Jt)
            kk.fk_into(merged[0], merged[1], q, out)
            kk.jacob0_into(merged[0], merged[1], q, J)
            err_fk = max(err_fk, np.abs(out - T).max())
            err_j = max(err_j, np.abs(J - Jt).max())
        assert err_fk <= 1e-13 and err_j <= 1e-13


def test_flipped_joints_and_all_axes_equal_the_toolbox():
    arm = _flip_arm()
    rng = np.random.default_rng(8)
    out, J = np.empty((4, 4)), np.empty((6, 6))
    for table in (kk.kin_table(arm, exact=True), kk.kin_table(arm)):
        consts, jtype, qlim = table
        np.testing.assert_array_equal(qlim, arm.qlim)
        for _ in range(100):
            q = rng.uniform(-2, 2, 6)
            kk.fk_into(consts, jtype, q, out)
            kk.jacob0_into(consts, jtype, q, J)
            np.testing.assert_allclose(out, _c_ETS_fkine(arm._fknm, q, None, None, False), rtol=0, atol=1e-14)
            np.testing.assert_allclose(J, _c_ETS_jacob0(arm._fknm, q, None), rtol=0, atol=1e-14)
    consts, jtype, qlim = kk.kin_table(arm, exact=True)
    for _ in range(30):
        q = rng.uniform(-1, 1, 6) * 0.3
        T = _c_ETS_fkine(arm._fknm, q + rng.normal(0, 0.1, 6), None, None, False)
        _srand(7)
        ref = _c_IK_LM_c(arm._fknm, T, q, 60, 1, 0.5e-18, True, None, 1.0, "chan")
        _srand(7)
        q_out = np.empty(6)
        assert kk.ik_lm_chan(consts, jtype, qlim, T, q, 60, 0.5e-18, 1.0, q_out) == (bool(ref[1]), ref[4], ref[2])
        assert np.array_equal(q_out, ref[0])


def test_angle_axis_error_equals_the_toolbox():
    """Both branches: atan2 of the skew part, and Eigen's AngleAxisd near 0 and pi (incl. stableNorm)."""
    rng = np.random.default_rng(4)
    e = np.empty(6)
    flip_x = np.diag([1.0, -1.0, -1.0])
    for k in range(2000):
        Te = np.eye(4)
        Te[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        Te[:3, 3] = rng.normal(size=3)
        Tep = Te.copy()
        kind = k % 5
        if kind == 1:  # small, down to below machine precision
            Tep[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 10.0 ** rng.uniform(-18, -5)).as_matrix() @ Te[:3, :3]
        elif kind == 2:  # near a half turn
            axis = rng.normal(size=3)
            angle = np.pi - 10.0 ** rng.uniform(-12, -5)
            Tep[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() @ Te[:3, :3]
        elif kind == 3:  # an exact half turn about a frame axis, and a general rotation
            Tep[:3, :3] = Te[:3, :3] @ flip_x if k % 2 else Rotation.from_rotvec(rng.normal(size=3) * 2).as_matrix()
        Tep[:3, 3] += rng.normal(size=3) * 1e-3
        kk.angle_axis_into(Te, Tep, e)
        assert np.array_equal(e, _c_Angle_Axis(Te, Tep)), k


# --------------------------------------------------------------------------- IK
def _ik_cases(arm, rng, count):
    """(T, q0, kind) of every kind the solver meets."""
    lo, hi = arm.qlim
    revolute = [j for j in range(6) if arm._robot.links[j].isrevolute]
    kinds = ["solved", "tiny", "small", "medium", "large", "far", "unreachable", "half-turn", "beyond-limit", "wrapped"]
    cases = []
    for k in range(count):
        q = rng.uniform(lo, hi) * 0.9
        kind = kinds[k % len(kinds)]
        q0 = q.copy()
        if kind == "solved":
            T = arm.fk(q)
        elif kind in ("tiny", "small", "medium", "large"):
            T = arm.fk(q + rng.normal(0, {"tiny": 1e-7, "small": 1e-3, "medium": 0.05, "large": 0.4}[kind], 6))
        elif kind == "far":
            T = arm.fk(rng.uniform(lo, hi))
        elif kind == "unreachable":
            T = arm.fk(q)
            T[:3, 3] += rng.normal(size=3) * 2.0
        elif kind == "half-turn":
            axis = rng.normal(size=3)
            T = arm.fk(q)
            T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(axis / np.linalg.norm(axis) * (np.pi - 1e-9)).as_matrix()
        elif kind == "beyond-limit":  # the solution lies outside the limits (rejected)
            j = rng.integers(6)
            q[j] = hi[j] + 0.2 if rng.random() < 0.5 else lo[j] - 0.2
            T = arm.fk(q)
            q0 = q + rng.normal(0, 1e-3, 6)
        else:  # a seed a whole turn away (normalised back into the limits)
            T = arm.fk(q)
            j = revolute[rng.integers(len(revolute))]
            q0[j] += 2 * np.pi if q[j] < 0 else -2 * np.pi
            q0 += rng.normal(0, 1e-4, 6)
        cases.append((np.ascontiguousarray(T), q0, kind))
    return cases


def test_ik_lm_chan_equals_the_toolbox_solver():
    rng = np.random.default_rng(21)
    seen = {"success": 0, "iteration limit": 0, "joint limits": 0, "normalised": 0}
    merged_dq = 0.0
    q_out = np.empty(6)
    for name in ARMS:
        arm = _arm(name)
        exact = kk.kin_table(arm, exact=True)
        merged = kk.kin_table(arm)
        for i, (T, q0, kind) in enumerate(_ik_cases(arm, rng, 40)):
            ilimit, tol, lam = [(60, 0.5e-18, 1.0), (240, 0.5e-12, 1.0), (8, 0.5e-18, 0.1)][i % 3]
            seed = int(rng.integers(1 << 30))
            _srand(seed)
            q_ref, ok_ref, it_ref, _search, res_ref = _c_IK_LM_c(arm._fknm, T, q0, ilimit, 1, tol, True, None, lam, "chan")
            _srand(seed)
            ok, res, it = kk.ik_lm_chan(*exact, T, q0, ilimit, tol, lam, q_out)
            # bit for bit, the random restart drawn on failure included
            assert (ok, it, res) == (bool(ok_ref), it_ref, res_ref), (name, kind)
            assert np.array_equal(q_out, q_ref), (name, kind)
            if ok:
                seen["success"] += 1
                seen["normalised"] += kind == "wrapped" and bool(np.any(np.abs(q_out - q0) > 6))
            else:
                seen["iteration limit" if it == ilimit + 1 else "joint limits"] += 1
            # merged constants: same decisions, the same q to rounding
            ok_m, res_m, it_m = kk.ik_lm_chan(*merged, T, q0, ilimit, tol, lam, q_out)
            assert (ok_m, it_m) == (ok, it), (name, kind)
            if ok:
                merged_dq = max(merged_dq, np.abs(q_out - q_ref).max())
                assert res_m < tol
    assert min(seen.values()) > 0, seen
    assert merged_dq < 1e-10


def test_arm_ik_into_equals_arm_ik():
    rng = np.random.default_rng(5)
    seen = {"first": 0, "retry": 0, "fail": 0}
    q_out = np.empty(6)
    work, piv = np.empty(ik_work_size(6)), np.empty(6, dtype=np.int64)
    for name in ARMS:
        arm = _arm(name)
        table = kk.kin_table(arm, exact=True)
        lo, hi = arm.qlim
        for k in range(24):
            q = rng.uniform(lo, hi) * 0.9
            tol_m, iters = (1e-9, 30) if k % 2 else (3e-7, 12)
            if k % 4 == 0:
                T = arm.fk(q + rng.normal(0, 0.05, 6))  # tracking
            else:
                T = arm.fk(rng.uniform(lo, hi) * 0.9)  # far: some need the second attempt
            if k % 8 == 7:
                T[:3, 3] += [3.0, 0.0, 0.0]  # unreachable
            try:
                q_ref = arm.ik(T, q, tol_m=tol_m, max_iterations=iters)
            except UnreachableTarget:
                q_ref = None
            ok, res = kk.arm_ik_into(*table, T, q, tol_m, iters, q_out)
            assert ok == (q_ref is not None), (name, k)
            if ok:
                assert np.array_equal(q_out, q_ref), (name, k)
            q_inout = q.copy()  # the seed array may receive the answer
            assert kk.arm_ik_into(*table, T, q_inout, tol_m, iters, q_inout) == (ok, res)
            if ok:
                assert np.array_equal(q_inout, q_ref)
            # given the tool pose at the seed (the closed loop's measurement), the same answer to the bit
            T0 = np.empty((4, 4))
            kk.fk_into(table[0], table[1], q, T0)
            q_from = np.full(6, np.nan)
            assert kk.arm_ik_from_into(*table, T, q, T0, True, tol_m, iters, q_from) == (ok, res)
            if ok:
                assert np.array_equal(q_from, q_ref)
            # on the caller's scratch (the closed loop's), left dirty by the last call and poisoned: the same to the bit
            work[: work.size // 2] = np.nan
            q_ws = np.full(6, np.nan)
            assert arm_ik_ws(*table, T, q, T0, True, tol_m, iters, q_ws, work, piv) == (ok, res)
            if ok:
                assert np.array_equal(q_ws, q_ref)
            # the pose given is the one used: the seed's own pose as the target is solved at the first check,
            # a wrong pose (T) takes steps
            tol_E = 0.5 * tol_m**2
            assert _ik_lm_chan(*table, T0, q, iters, tol_E, 1.0, q_from, T0, True)[2] == 1
            assert _ik_lm_chan(*table, T0, q, iters, tol_E, 1.0, q_from, T, True)[2] > 1, (name, k)
            # the residual is the one of the last attempt
            tol_E = 0.5 * tol_m**2
            _q1, ok1, res1 = arm._ik_lm(T, q, iters, tol_E)
            if ok1:
                seen["first"] += 1
                assert res == res1
            else:
                _q2, ok2, res2 = arm._ik_lm(T, q + 1e-3, 4 * iters, tol_E)
                seen["retry" if ok2 else "fail"] += 1
                assert ok == ok2 and res == res2
    assert min(seen.values()) > 0, seen


@njit
def _track(consts, jtype, qlim, Ts, q0, tol_m, iters, qs, oks, poses, jacobians):
    """A little closed loop in one njit function: IK from the previous solution, then FK and J there."""
    q = q0.copy()
    for i in range(Ts.shape[0]):
        ok, _res = kk.arm_ik_into(consts, jtype, qlim, Ts[i], q, tol_m, iters, qs[i])
        oks[i] = ok
        if ok:
            q[:] = qs[i]
        kk.fk_into(consts, jtype, q, poses[i])
        kk.jacob0_into(consts, jtype, q, jacobians[i])


def test_kernels_compose_inside_njit_code():
    arm = _arm("Puma560")
    table = kk.kin_table(arm, exact=True)
    t = np.linspace(0.0, 1.0, 60)
    path = arm.q_nominal + 0.3 * np.sin(2 * np.pi * np.outer(t, [1.0, 0.5, 0.7, 1.3, 0.9, 1.1]))
    Ts = np.ascontiguousarray([arm.fk(p) for p in path])
    Ts[30, :3, 3] += [3.0, 0.0, 0.0]  # one unreachable sample: the loop keeps the last q
    n = len(t)
    qs, oks = np.empty((n, 6)), np.zeros(n, dtype=np.bool_)
    poses, jacobians = np.empty((n, 4, 4)), np.empty((n, 6, 6))
    _track(*table, Ts, path[0], 1e-9, 60, qs, oks, poses, jacobians)
    q = path[0].copy()
    for i in range(n):
        try:
            q = arm.ik(Ts[i], q)
            assert oks[i] and np.array_equal(qs[i], q)
        except UnreachableTarget:
            assert not oks[i] and i == 30
        assert np.array_equal(poses[i], arm.fk(q)) and np.array_equal(jacobians[i], arm.jacobian(q))


def test_kin_table_is_built_once_per_ets_and_each_call_gets_copies():
    from dualarm.robot import _kin_tables as kt

    arm = _arm("UR5")
    for exact in (False, True):
        first = kk.kin_table(arm, exact=exact)
        fresh = kt._build_table(arm._ets, arm.name, exact)
        again = kk.kin_table(arm, exact=exact)
        for a, b, c in zip(first, fresh, again):
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(c, b)
            assert a.dtype == b.dtype and a.flags.c_contiguous and c is not a
        first[0][:] = 0.0  # a caller's copy: the next call does not see it
        np.testing.assert_array_equal(kk.kin_table(arm, exact=exact)[0], fresh[0])
    # another chain (another ETS object) gets its own tables
    flip = kk.kin_table(_flip_arm())
    assert flip[1].tolist() == [0 + 8, 1, 4 + 8, 2 + 8, 3 + 8, 2]
    assert kk.kin_table(arm)[1].tolist() != flip[1].tolist()


def test_kin_table_is_built_anew_when_the_joint_limits_change_in_place(monkeypatch):
    from dualarm.robot import _kin_tables as kt

    builds = []
    real = kt._build_table
    monkeypatch.setattr(kt, "_build_table", lambda *a: builds.append(a) or real(*a))
    base = BASE.copy()
    base[:3, 3] += [0.0123, -0.0456, 0.0789]  # a placement no other test uses: an ETS of its own (arms of one placement share one)
    arm = _arm("custom", base=base)
    first = kk.kin_table(arm)
    kk.kin_table(arm)
    assert len(builds) == 1  # the second call from the cache
    qlim = arm._ets.qlim.copy()
    try:
        arm._ets.qlim = qlim * 0.5
        halved = kk.kin_table(arm)
    finally:
        arm._ets.qlim = qlim
    assert len(builds) == 2
    np.testing.assert_array_equal(halved[2], first[2] * 0.5)
    np.testing.assert_array_equal(halved[0], first[0])


def test_arm_ik_warm_ws_is_the_toolbox_solver_from_the_seed_then_arm_ik():
    """The warm-started IK: with a seed, the toolbox's C++ LM from that seed (bit for bit: q, residual), accepted when it
    converges within the limits; without one, or when that search fails (a NaN seed), Arm.ik from q0 to the bit."""
    rng = np.random.default_rng(11)
    work, piv = np.empty(ik_work_size(6)), np.empty(6, dtype=np.int64)
    for name in ARMS:
        arm = _arm(name)
        table = kk.kin_table(arm, exact=True)
        lo, hi = arm.qlim
        for k in range(8):
            q0 = lo + (hi - lo) * rng.uniform(0.15, 0.85, 6)  # inside the limits (a prismatic joint's too)
            q_star = q0 + rng.normal(0, 0.02, 6)
            T = arm.fk(q_star)
            seed = q_star + rng.normal(0, 1e-6, 6)  # what the loop's extrapolation gives: ~1e-6 rad from the answer
            T0 = np.empty((4, 4))
            kk.fk_into(table[0], table[1], q0, T0)
            q_w = np.full(6, np.nan)
            ok, res, warm = arm_ik_warm_ws(*table, T, seed, True, q0, T0, True, 1e-9, 60, q_w, work, piv)
            q_ref, ok_ref, res_ref = arm._ik_lm(T, seed, 60, 0.5 * 1e-9**2)  # the toolbox's C++ from the seed
            assert ok and warm and ok_ref, (name, k)
            assert np.array_equal(q_w, q_ref) and res == res_ref, (name, k)
            np.testing.assert_allclose(arm.fk(q_w), T, atol=2e-9, rtol=0)
            # no seed, or a seed whose search fails: Arm.ik from q0
            want = arm.ik(T, q0)
            for has, s in ((False, seed), (True, np.full(6, np.nan))):
                q_c = np.full(6, np.nan)
                ok, _res, warm = arm_ik_warm_ws(*table, T, s, has, q0, T0, True, 1e-9, 60, q_c, work, piv)
                assert ok and not warm and np.array_equal(q_c, want), (name, k, has)


def test_arm_ik_warm_search_is_capped_then_arm_ik_takes_over():
    """A seed far from the answer: the warm search gets WARM_ITERATIONS iterations (the toolbox's LM from the seed with
    that limit, to the bit, when it converges), otherwise Arm.ik from q0 answers; at least one case needs more than the cap."""
    from dualarm.robot._kin_ik import WARM_ITERATIONS

    rng = np.random.default_rng(5)
    work, piv = np.empty(ik_work_size(6)), np.empty(6, dtype=np.int64)
    arm = _arm("Puma560")
    table = kk.kin_table(arm, exact=True)
    lo, hi = arm.qlim
    tol_E = 0.5 * 1e-9**2
    capped = 0
    for k in range(12):
        q0 = lo + (hi - lo) * rng.uniform(0.3, 0.7, 6)
        T = arm.fk(q0 + rng.normal(0, 0.02, 6))
        seed = q0 + rng.normal(0, 0.4, 6)  # far: the loop's extrapolation after a jump
        T0 = np.empty((4, 4))
        kk.fk_into(table[0], table[1], q0, T0)
        q_w = np.full(6, np.nan)
        ok, _res, warm = arm_ik_warm_ws(*table, T, seed, True, q0, T0, True, 1e-9, 60, q_w, work, piv)
        q_cap, ok_cap, _ = arm._ik_lm(T, seed, WARM_ITERATIONS, tol_E)
        _q60, ok_60, _ = arm._ik_lm(T, seed, 60, tol_E)
        assert ok and warm == ok_cap, k
        assert np.array_equal(q_w, q_cap if ok_cap else arm.ik(T, q0)), k
        capped += ok_60 and not ok_cap
    assert capped >= 1
