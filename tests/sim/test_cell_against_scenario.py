"""The built cell against the scenario's own numbers, checked by means that share no code with build_cell.

Every expected value here comes from outside the code under test: the
scenario's keys (``speed_mm_s``, ``accel_mm_s2``, ``center_mm``, a DH table in
degrees, the frame transforms), closed forms, finite differences of the
plan, transforms composed by hand with NumPy, and the Robotics Toolbox's
own Puma 560 model.  Home postures are given explicitly, so the defaults of
the schema do not enter.
"""

from __future__ import annotations

import functools
import math
import tomllib
from importlib import resources

import numpy as np
import pytest
import roboticstoolbox as rtb

from dualarm import simulate
from dualarm.sim.cell import build_cell
from dualarm.task.scenario import load_scenario, scenario_from_dict

#: the Puma 560's nominal posture (deg), the toolbox's ``qn``; spelled out so the defaults of the schema do not enter
PUMA_QN_DEG = [0.0, 45.0, -180.0, 0.0, 45.0, 0.0]

#: the Puma 560's standard DH table as the Robotics Toolbox gives it (rtb.models.DH.Puma560, after Corke):
#: d (m), a (m), alpha (deg), joint limits (deg).  test_puma_table_is_the_toolboxs checks the transcription.
PUMA_DH = [
    (0.67183, 0.0, 90.0, (-160.0, 160.0)),
    (0.0, 0.4318, 0.0, (-45.0, 225.0)),
    (0.15005, 0.0203, -90.0, (-225.0, 45.0)),
    (0.4318, 0.0, 90.0, (-110.0, 170.0)),
    (0.0, 0.0, -90.0, (-100.0, 100.0)),
    (0.0, 0.0, 0.0, (-266.0, 266.0)),
]


def _rot(rpy_deg) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), the scenario's documented convention, written out by hand."""
    r, p, y = np.radians(rpy_deg)
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _T(xyz_m, rpy_deg) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot(rpy_deg)
    T[:3, 3] = xyz_m
    return T


def _puma_fk(q) -> np.ndarray:
    """The toolbox's own Puma 560 (flange in its base frame)."""
    return np.asarray(rtb.models.DH.Puma560().fkine(q).A)


def _preset_dict(name: str) -> dict:
    return tomllib.loads((resources.files("dualarm.task") / "presets" / f"{name}.toml").read_text(encoding="utf-8"))


def _merged(base: dict, **sections) -> dict:
    d = dict(base)
    for section, vals in sections.items():
        d[section] = dict(d.get(section, {}), **vals)
    return d


def _file(tmp_path, body: str):
    p = tmp_path / "s.toml"
    p.write_text(body, encoding="utf-8")
    return p


# ------------------------------------------------------------------ time law
@functools.cache
def _preset_cell(name: str):
    sc = load_scenario(name)
    return sc, build_cell(sc)


def _speed_and_tangential_accel(cell):
    """Speed |dp|/T (m/s) and its rate (m/s^2) of the planned master end, by finite differences of the plan."""
    p = cell.master_plan[: cell.samples + 1, :3, 3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / cell.period_s
    return v, np.diff(v) / cell.period_s


@pytest.mark.parametrize("preset", ["seam-line", "seam-circle"])
def test_plan_peak_speed_and_acceleration_are_the_scenarios(preset):
    """Peak speed = speed_mm_s and peak acceleration along the seam = accel_mm_s2.

    Tolerances: the move is stretched to a whole number of periods, which
    lowers the speed by less than one period over the move's duration (1 ms
    in >= 10 s: < 1e-4) and the acceleration by twice that.  The peak of the
    cosine ramp's acceleration ``A sin(pi t / T_r)`` falls between samples
    by at most half a period: relative loss <= (pi * 0.5 ms / T_r)^2 / 2 < 2e-4
    for the presets' T_r >= 0.1 s; the second difference adds ~(w p)^2 / 12
    < 1e-4.  So 1e-3 below; above, only rounding (1e-6).  On the circle the
    chord is shorter than the arc by (ds / r)^2 / 24 ~ 1e-9: negligible.
    """
    sc, cell = _preset_cell(preset)
    V, A = sc.path.speed_mm_s * 1e-3, sc.path.accel_mm_s2 * 1e-3
    v, a = _speed_and_tangential_accel(cell)
    assert V * (1 - 1e-3) <= v.max() <= V * (1 + 1e-6)
    assert A * (1 - 1e-3) <= np.abs(a).max() <= A * (1 + 1e-6)
    # rest to rest: starts from rest, ends at rest (the dwell), and travels the seam's length once
    assert v[0] < 1e-3 * V and v[-1] < 1e-9
    if preset == "seam-line":
        length = np.linalg.norm(np.subtract(sc.path.end_mm, sc.path.start_mm)) * 1e-3
    else:
        length = 2 * math.pi * sc.path.radius_mm * 1e-3
    assert np.sum(v) * cell.period_s == pytest.approx(length, rel=1e-6)


def test_line_plan_acceleration_is_the_whole_acceleration():
    """On a straight seam the full second difference of the plan (not just the speed's rate) peaks at accel_mm_s2."""
    sc, cell = _preset_cell("seam-line")
    p = cell.master_plan[: cell.samples + 1, :3, 3]
    acc = np.linalg.norm(np.diff(p, n=2, axis=0), axis=1) / cell.period_s**2
    A = sc.path.accel_mm_s2 * 1e-3
    assert A * (1 - 1e-3) <= acc.max() <= A * (1 + 1e-6)  # see the tolerances above


# ------------------------------------------------------------ arc and circle
def _seam_cell(tmp_path, path_table: str):
    """A seam-line variant with the given [path] and the Puma's nominal posture as the master's home, explicitly."""
    body = (
        'extends = "seam-line"\nname = "geom"\n[master]\nmodel = "Puma560"\nhome_q_deg = '
        + str(PUMA_QN_DEG)
        + "\n[path]\n"
        + path_table
        + "\n[frames]\n"
        + 'world_to_master_base = { xyz_m = [0.0, 0.0, 0.0], rpy_deg = [0.0, 0.0, 0.0] }\n'
        + 'master_base_to_slave_base = { xyz_m = [1.2425, -0.3001, 0.0], rpy_deg = [0.0, 0.0, 180.0] }\n'
        + 'master_end_to_slave_tool = { xyz_m = [0.0, 0.0, 0.05], rpy_deg = [180.0, 0.0, 0.0] }\n'
    )
    sc = load_scenario(_file(tmp_path, body))
    return sc, build_cell(sc)


#: geometric tolerance (mm) of the seam checks: 1e-9 m, far above the rounding of points a metre from the origin
#: (~1e-16 m) and far below any conversion or placement error (>= 1e-3 mm)
GEOM_TOL_MM = 1e-6


def _plan_in_workpiece_frame(cell) -> np.ndarray:
    """Planned master-end positions (mm) in the workpiece frame: the master's end at home, from the toolbox's FK."""
    T_w_wp = _puma_fk(np.radians(PUMA_QN_DEG))  # master base = world, no tool
    p_w = cell.master_plan[: cell.samples + 1, :3, 3]
    return (p_w - T_w_wp[:3, 3]) @ T_w_wp[:3, :3] * 1e3


def test_circle_with_an_offset_centre_lies_on_its_circle(tmp_path):
    c, r, a0 = np.array([12.0, 20.0, 0.0]), 25.0, -90.0
    sc, cell = _seam_cell(
        tmp_path, f'kind = "circle"\ncenter_mm = {c.tolist()}\nradius_mm = {r}\nstart_angle_deg = {a0}\nnormal = [0.0, 0.0, 1.0]'
    )
    p = _plan_in_workpiece_frame(cell)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=GEOM_TOL_MM)  # in the plane through the centre, normal z (mm)
    np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), r, atol=GEOM_TOL_MM)  # every sample at the radius (mm)
    np.testing.assert_allclose(p[0], c + r * np.array([math.cos(math.radians(a0)), math.sin(math.radians(a0)), 0.0]), atol=GEOM_TOL_MM)
    np.testing.assert_allclose(p[-1], p[0], atol=GEOM_TOL_MM)  # a full turn
    # counter-clockwise about the normal, once round: the unwrapped angle grows by 2 pi
    ang = np.unwrap(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    assert ang[-1] - ang[0] == pytest.approx(2 * math.pi, abs=1e-9)
    assert np.all(np.diff(ang) >= -1e-12)
    # the centre of the points (a full, evenly timed turn but for the ramps): near c; and exactly c by a circle fit
    A = np.column_stack([2 * p[:, 0], 2 * p[:, 1], np.ones(len(p))])
    sol = np.linalg.lstsq(A, p[:, 0] ** 2 + p[:, 1] ** 2, rcond=None)[0]
    np.testing.assert_allclose(sol[:2], c[:2], atol=GEOM_TOL_MM)
    assert math.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2) == pytest.approx(r, abs=GEOM_TOL_MM)


def test_arc_with_an_offset_centre_starts_ends_and_sweeps_as_given(tmp_path):
    c, r, a0, sweep = np.array([-15.0, 10.0, 0.0]), 30.0, -60.0, 120.0
    sc, cell = _seam_cell(
        tmp_path,
        f'kind = "arc"\ncenter_mm = {c.tolist()}\nradius_mm = {r}\nstart_angle_deg = {a0}\nsweep_deg = {sweep}\nnormal = [0.0, 0.0, 1.0]',
    )
    p = _plan_in_workpiece_frame(cell)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=GEOM_TOL_MM)
    np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), r, atol=GEOM_TOL_MM)
    for ang, row in ((a0, p[0]), (a0 + sweep, p[-1])):
        np.testing.assert_allclose(row, c + r * np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang)), 0.0]), atol=GEOM_TOL_MM)
    # the length travelled is the arc's r * sweep (mm)
    assert np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) == pytest.approx(r * math.radians(sweep), rel=1e-6)


# ------------------------------------------------------------ custom DH arm
def test_puma_table_is_the_toolboxs():
    """The transcription above is the toolbox's Puma 560 (so the comparisons below compare like with like)."""
    puma = rtb.models.DH.Puma560()
    for L, (d, a, alpha, qlim) in zip(puma.links, PUMA_DH):
        assert (L.d, L.a, math.degrees(L.alpha), L.offset) == pytest.approx((d, a, alpha, 0.0), abs=1e-12)
        np.testing.assert_allclose(np.degrees(L.qlim), qlim, atol=1e-9)
    np.testing.assert_allclose(np.degrees(puma.qn), PUMA_QN_DEG, atol=1e-12)


def _custom_dh_rows(offsets_deg=(0.0,) * 6) -> list[dict]:
    return [
        {"d_m": d, "a_m": a, "alpha_deg": alpha, "offset_deg": off, "qlim_deg": list(qlim)}
        for (d, a, alpha, qlim), off in zip(PUMA_DH, offsets_deg)
    ]


@pytest.mark.parametrize("offsets_deg", [(0.0,) * 6, (10.0, -20.0, 5.0, 30.0, -15.0, 40.0)], ids=["puma", "with-offsets"])
def test_custom_dh_arm_is_the_toolbox_model_it_copies(offsets_deg):
    """A custom DH arm (the Puma's table in degrees, on a placed base with a tool) against the toolbox's Puma 560.

    With joint offsets theta_0 the custom arm at q is the Puma at q + theta_0.
    """
    base_xyz, base_rpy = [1.2425, -0.3001, 0.05], [0.0, 0.0, 175.0]
    tool_xyz, tool_rpy = [0.01, -0.02, 0.15], [0.0, 30.0, 0.0]
    d = _merged(
        _preset_dict("paper"),
        slave={"model": "custom", "dh": _custom_dh_rows(offsets_deg), "home_q_deg": list(np.subtract(PUMA_QN_DEG, offsets_deg)),
               "tool": {"xyz_m": tool_xyz, "rpy_deg": tool_rpy}},
        master={"home_q_deg": PUMA_QN_DEG},
        frames={"master_base_to_slave_base": {"xyz_m": base_xyz, "rpy_deg": base_rpy}},
    )
    d["path"] = dict(d["path"], y=0.0, z=0.0)  # the tool changes the cell: a path along x only stays in reach
    d["timing"] = {"samples": 20}
    sc = scenario_from_dict(d)
    arm = build_cell(sc).slave
    puma = rtb.models.DH.Puma560()
    np.testing.assert_allclose(arm.qlim, puma.qlim, atol=1e-12)  # rad, converted from the table's degrees
    T_w_sb, tool = _T(base_xyz, base_rpy), _T(tool_xyz, tool_rpy)
    rng = np.random.default_rng(7)
    for q in rng.uniform(puma.qlim[0], puma.qlim[1], (20, 6)):
        expected = T_w_sb @ _puma_fk(q + np.radians(offsets_deg)) @ tool
        np.testing.assert_allclose(arm.fk(q), expected, atol=1e-12)


def test_custom_dh_rows_become_the_toolbox_model_without_a_reach_check():
    """The scenario's rows (deg) to an arm, before any reach check: a wrong table fails here by its FK, not by a far-off reach error.

    (``build_cell`` turns ``[slave]`` into its arm with ``dualarm.sim.cell._arm``; called directly here.)
    """
    from dualarm.sim.cell import _arm

    spec = scenario_from_dict({"slave": {"model": "custom", "dh": _custom_dh_rows()}}).slave
    arm = _arm(spec, np.eye(4), "slave")
    puma = rtb.models.DH.Puma560()
    np.testing.assert_allclose(arm.qlim, puma.qlim, atol=1e-12)
    for q in np.random.default_rng(8).uniform(puma.qlim[0], puma.qlim[1], (20, 6)):
        np.testing.assert_allclose(arm.fk(q), _puma_fk(q), atol=1e-12)


# ------------------------------------------------------------------ frames
#: a base-to-base transform that is not its own inverse (its inverse puts the slave base 0.1 m lower and turned -175 deg)
T_MB_SB = {"xyz_m": [1.2425, -0.3001, 0.05], "rpy_deg": [2.0, -3.0, 175.0]}
#: the master base away from the world's origin and turned, so that world, master-base and task frames all differ
T_W_MB = {"xyz_m": [0.3, -0.2, 0.1], "rpy_deg": [5.0, 0.0, 30.0]}
T_ME_ST = {"xyz_m": [0.0, 0.0, 0.05], "rpy_deg": [180.0, 0.0, 0.0]}


def _by_hand(spec) -> np.ndarray:
    return _T(spec["xyz_m"], spec["rpy_deg"])


def test_the_chosen_transform_is_not_its_own_inverse():
    T = _by_hand(T_MB_SB)
    assert np.abs(T @ T - np.eye(4)).max() > 0.05
    assert np.abs(_by_hand(T_W_MB) - np.eye(4)).max() > 0.05


@pytest.fixture(scope="module")
def framed_paper():
    """The paper experiment (first second, DMC) with the frames above."""
    d = _merged(
        _preset_dict("paper"),
        frames={"world_to_master_base": T_W_MB, "master_base_to_slave_base": T_MB_SB, "master_end_to_slave_tool": T_ME_ST},
        master={"home_q_deg": PUMA_QN_DEG},
        slave={"home_q_deg": PUMA_QN_DEG},
        timing={"samples": 1000},
        run={"controllers": ["dmc"]},
    )
    return simulate(scenario_from_dict(d))


def test_bases_are_where_the_transforms_say(framed_paper):
    cell = framed_paper.cell
    T_w_mb = _by_hand(T_W_MB)
    T_w_sb = T_w_mb @ _by_hand(T_MB_SB)
    q = np.radians([10.0, 30.0, -150.0, 20.0, 40.0, -30.0])
    np.testing.assert_allclose(cell.master.fk(q), T_w_mb @ _puma_fk(q), atol=1e-12)
    np.testing.assert_allclose(cell.slave.fk(q), T_w_sb @ _puma_fk(q), atol=1e-12)


def test_task_frame_and_recorded_positions_by_hand(framed_paper):
    """Task frame: the world's axes, origin at the slave tool at home; the recorded positions are the toolbox's FK there."""
    res, run = framed_paper, framed_paper["dmc"]
    T_w_mb = _by_hand(T_W_MB)
    T_w_sb = T_w_mb @ _by_hand(T_MB_SB)
    origin = (T_w_sb @ _puma_fk(np.radians(PUMA_QN_DEG)))[:3, 3]
    assert np.linalg.norm(origin) > 0.3  # not the world's origin
    np.testing.assert_allclose(res.cell.T_w_task[:3, 3], origin, atol=1e-12)
    np.testing.assert_allclose(res.cell.T_w_task[:3, :3], np.eye(3), atol=1e-15)
    idx = np.arange(0, len(run.t_s), 50)
    slave_w = np.array([(T_w_sb @ _puma_fk(run.q_slave[k]))[:3, 3] for k in idx])
    np.testing.assert_allclose(run.actual[idx], slave_w - origin, atol=1e-12)
    master_T = np.array([T_w_mb @ _puma_fk(run.q_master[k]) for k in idx])
    np.testing.assert_allclose(run.master_actual[idx], master_T[:, :3, 3] - origin, atol=1e-12)
    # the relative-pose law: the reference is the master's actual end followed by T_me_st
    ref_w = (master_T @ _by_hand(T_ME_ST))[:, :3, 3]
    np.testing.assert_allclose(run.reference[idx], ref_w - origin, atol=1e-12)
    # the paper's path in the task frame, one unit = unit_m (not in the master base's axes)
    k = np.arange(1, 1001)
    np.testing.assert_allclose(run.planned_reference[1:, 0] / res.unit_m, np.sin(2 * np.pi * k / 2000), atol=1e-12)
    np.testing.assert_allclose(run.planned_reference[1:, 1:] / res.unit_m, np.tile([-0.8, 0.8], (1000, 1)), atol=1e-12)


def test_framed_paper_still_meets_the_papers_targets(framed_paper):
    """The targets of tests/sim/test_paper.py: x within 0.005 paper units after the transient, y and z settle with < 5 % overshoot."""
    axes = framed_paper.metrics["controllers"]["dmc"]["axes"]
    assert axes["x"]["max_abs_error_after_transient"] <= 0.005
    for ax in "yz":
        assert axes[ax]["overshoot"] <= 0.05
        assert axes[ax]["settling_time_s"] is not None and axes[ax]["settling_time_s"] < 0.5


def test_framed_seam_still_meets_the_seam_targets(tmp_path):
    """A shortened seam-line with the same frames: the seam targets of tests/test_scenarios.py (0.05 mm RMS, 0.2 mm max, 0.2 deg)."""
    body = (
        'extends = "seam-line"\nname = "framed"\n[master]\nhome_q_deg = ' + str(PUMA_QN_DEG) + "\n"
        "[path]\nstart_mm = [0.0, -30.0, 0.0]\nend_mm = [0.0, 30.0, 0.0]\n[timing]\ndwell_s = 0.1\n[frames]\n"
        + "".join(
            f"{k} = {{ xyz_m = {v['xyz_m']}, rpy_deg = {v['rpy_deg']} }}\n"
            for k, v in (("world_to_master_base", T_W_MB), ("master_base_to_slave_base", T_MB_SB), ("master_end_to_slave_tool", T_ME_ST))
        )
    )
    res = simulate(load_scenario(_file(tmp_path, body)))
    T_w_sb = _by_hand(T_W_MB) @ _by_hand(T_MB_SB)
    np.testing.assert_allclose(res.cell.slave.fk(np.zeros(6)), T_w_sb @ _puma_fk(np.zeros(6)), atol=1e-12)
    m = res.metrics["controllers"]["dmc"]
    rel, rot = m["relative_position_error_mm"], m["orientation_error_deg"]
    assert rel["rms"] <= 0.05 and rel["max"] <= 0.2, rel
    assert rot["max"] <= 0.2, rot
