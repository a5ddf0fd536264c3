"""Seam geometry, the seam time law and the torch offset (dualarm.task.seams)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm.coordination.frames import is_rigid, transform
from dualarm.errors import ConfigError
from dualarm.task.seams import (
    PolylineSeam,
    SplineSeam,
    arc_seam,
    circle_seam,
    line_seam,
    polyline_seam_from_csv,
    seam_poses,
    spline_seam,
    time_law,
    time_law_profile,
    torch_offset,
    torch_poses,
)


def assert_frames_ok(T):
    """Every frame rigid, right-handed, x = tangent direction orthogonal to z = normal."""
    T = np.asarray(T)
    for F in T.reshape(-1, 4, 4):
        assert is_rigid(F, tol=1e-9)
        np.testing.assert_allclose(np.cross(F[:3, 0], F[:3, 1]), F[:3, 2], atol=1e-12)


def speed_along(seam, n=4001, h=1e-7):
    """|dp/ds| by central differences on a grid inside (0, L)."""
    s = np.linspace(h, seam.length_m - h, n)
    return np.linalg.norm(seam.point(s + h) - seam.point(s - h), axis=1) / (2 * h)


# ---------------------------------------------------------------- line


def test_line_length_points_and_frame_exact():
    seam = line_seam([0.1, 0.2, 0.3], [0.4, 0.6, 0.3])
    assert seam.length_m == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_allclose(seam.point(0.0), [0.1, 0.2, 0.3], atol=1e-15)
    np.testing.assert_allclose(seam.point(0.5), [0.4, 0.6, 0.3], atol=1e-15)
    np.testing.assert_allclose(seam.point(0.25), [0.25, 0.4, 0.3], atol=1e-15)
    np.testing.assert_allclose(seam.tangent(0.1), [0.6, 0.8, 0.0], atol=1e-15)
    np.testing.assert_allclose(seam.normal(0.1), [0.0, 0.0, 1.0], atol=1e-15)
    F = seam.frame(np.linspace(0, 0.5, 7))
    assert F.shape == (7, 4, 4)
    assert_frames_ok(F)


def test_line_normal_is_made_orthogonal():
    seam = line_seam([0, 0, 0], [1, 0, 0], normal=[1, 0, 2])
    np.testing.assert_allclose(seam.normal(0.3), [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(start_m=[0, 0, 0], end_m=[0, 0, 0]), "end_m"),
        (dict(start_m=[0, 0, 0], end_m=[0, 0, 1]), "normal"),  # normal along the line
        (dict(start_m=[0, 0, math.nan], end_m=[1, 0, 0]), "start_m"),
        (dict(start_m=[0, 0], end_m=[1, 0, 0]), "start_m"),
        (dict(start_m=[0, 0, 0], end_m=[1, 0, 0], normal=[0, 0, 0]), "normal"),
    ],
)
def test_line_errors(kwargs, field):
    with pytest.raises(ConfigError) as e:
        line_seam(**kwargs)
    assert e.value.field == field


def test_s_out_of_range():
    seam = line_seam([0, 0, 0], [1, 0, 0])
    with pytest.raises(ConfigError, match="outside") as e:
        seam.point(1.1)
    assert e.value.field == "s_m"
    with pytest.raises(ConfigError):
        seam.point(math.nan)
    np.testing.assert_allclose(seam.point(1.0 + 1e-12), [1, 0, 0])  # rounding is clipped


# ---------------------------------------------------------------- arc / circle


@pytest.mark.parametrize("normal", [(0, 0, 1), (0, 0, -1), (1, 0, 0), (1, 2, -0.5)])
@pytest.mark.parametrize("sweep", [1.3, -2.0])
def test_arc_radius_length_tangent(normal, sweep):
    c = np.array([0.2, -0.1, 0.5])
    seam = arc_seam(c, 0.08, 0.4, sweep, normal=normal)
    nz = np.asarray(normal, float) / np.linalg.norm(normal)
    assert seam.length_m == pytest.approx(0.08 * abs(sweep), rel=1e-15)
    s = np.linspace(0, seam.length_m, 101)
    p, t, n = seam.point(s), seam.tangent(s), seam.normal(s)
    np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), 0.08, rtol=1e-13)
    np.testing.assert_allclose((p - c) @ nz, 0.0, atol=1e-15)  # in the plane orthogonal to normal
    np.testing.assert_allclose(np.sum(t * (p - c), axis=1), 0.0, atol=1e-15)  # tangent _|_ radius
    np.testing.assert_allclose(t @ nz, 0.0, atol=1e-15)  # tangent _|_ normal
    np.testing.assert_allclose(n, np.broadcast_to(nz, n.shape), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(speed_along(seam, 501), 1.0, atol=1e-6)
    # sense of rotation: (p - c) x t is along +normal for positive sweep
    np.testing.assert_allclose(np.cross(p - c, t) @ nz / 0.08, math.copysign(1.0, sweep), rtol=1e-13)
    assert_frames_ok(seam.frame(s))


def test_arc_start_angle_in_xy_plane():
    seam = arc_seam([0, 0, 0], 2.0, math.pi / 2, math.pi / 2)
    np.testing.assert_allclose(seam.point(0.0), [0, 2, 0], atol=1e-15)
    np.testing.assert_allclose(seam.point(seam.length_m), [-2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(seam.tangent(0.0), [-1, 0, 0], atol=1e-15)
    seam2 = arc_seam([0, 0, 0], 1.0, 0.0, 1.0, zero_dir=[0, 1, 0])
    np.testing.assert_allclose(seam2.point(0.0), [0, 1, 0], atol=1e-15)


def test_circle_closes():
    seam = circle_seam([1, 2, 3], 0.05, normal=(0, 1, 0), start_angle_rad=0.3)
    assert seam.length_m == pytest.approx(2 * math.pi * 0.05, rel=1e-15)
    np.testing.assert_allclose(seam.point(0.0), seam.point(seam.length_m), atol=1e-15)
    np.testing.assert_allclose(seam.tangent(0.0), seam.tangent(seam.length_m), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(seam.point(np.linspace(0, seam.length_m, 50)) - [1, 2, 3], axis=1), 0.05)


@pytest.mark.parametrize(
    "args, field",
    [
        (([0, 0, 0], 0.0, 0.0, 1.0), "radius_m"),
        (([0, 0, 0], -1.0, 0.0, 1.0), "radius_m"),
        (([0, 0, 0], 1.0, 0.0, 0.0), "sweep_rad"),
        (([0, 0, 0], 1.0, math.inf, 1.0), "start_angle_rad"),
        (([0, 0, 0], math.nan, 0.0, 1.0), "radius_m"),
    ],
)
def test_arc_errors(args, field):
    with pytest.raises(ConfigError) as e:
        arc_seam(*args)
    assert e.value.field == field


def test_circle_zero_radius():
    with pytest.raises(ConfigError) as e:
        circle_seam([0, 0, 0], 0.0)
    assert e.value.field == "radius_m"


# ---------------------------------------------------------------- spline


POINTS = np.array([[0.0, 0.0, 0.0], [0.1, 0.05, 0.0], [0.2, 0.0, 0.01], [0.32, -0.06, 0.0], [0.4, 0.0, 0.02]])


def test_spline_through_points_uniform_speed():
    seam = spline_seam(POINTS)
    assert isinstance(seam, SplineSeam)
    np.testing.assert_allclose(seam.point(seam.knot_s_m), POINTS, atol=1e-12)
    assert seam.knot_s_m[0] == 0.0 and seam.knot_s_m[-1] == seam.length_m
    # longer than the polyline through the same points, yet not by much
    chord = np.sum(np.linalg.norm(np.diff(POINTS, axis=0), axis=1))
    assert chord < seam.length_m < 1.2 * chord
    v = speed_along(seam)
    assert np.max(np.abs(v - 1.0)) < 1e-3
    s = np.linspace(0, seam.length_m, 301)
    np.testing.assert_allclose(np.linalg.norm(seam.tangent(s), axis=1), 1.0, rtol=1e-13)
    np.testing.assert_allclose(np.sum(seam.tangent(s) * seam.normal(s), axis=1), 0.0, atol=1e-14)
    assert_frames_ok(seam_poses(seam, s))
    # tangent agrees with the derivative of the point
    h = 1e-6
    s_in = s[1:-1]
    d = (seam.point(s_in + h) - seam.point(s_in - h)) / (2 * h)
    np.testing.assert_allclose(d, seam.tangent(s_in), atol=1e-5)


def test_spline_two_points_is_the_line():
    seam = spline_seam([[0, 0, 0], [0.3, 0.4, 0]])
    assert seam.length_m == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(seam.point(0.25), [0.15, 0.2, 0], atol=1e-12)


def test_closed_spline_is_periodic():
    th = np.linspace(0, 2 * np.pi, 9)
    P = np.c_[np.cos(th), np.sin(th), np.zeros_like(th)] * 0.1
    seam = spline_seam(P)
    assert seam.closed
    assert seam.length_m == pytest.approx(2 * np.pi * 0.1, rel=2e-3)
    np.testing.assert_allclose(seam.tangent(0.0), seam.tangent(seam.length_m), atol=1e-12)
    assert np.max(np.abs(speed_along(seam) - 1.0)) < 1e-3


@pytest.mark.parametrize(
    "points, field",
    [
        ([[0, 0, 0]], "points_m"),
        ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], "points_m"),
        ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]], "points_m[2]"),
        ([[0, 0, 0], [1, 0, math.nan]], "points_m[1]"),
        ([[0, 0], [1, 0]], "points_m"),
        ([[0, 0, 0], [0, 0, 1]], "normal"),  # vertical line, normal z
    ],
)
def test_spline_errors(points, field):
    with pytest.raises(ConfigError) as e:
        spline_seam(points)
    assert e.value.field == field


# ---------------------------------------------------------------- CSV


def write(tmp_path, text, name="seam.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_xyz_polyline(tmp_path):
    p = write(tmp_path, "x,y,z\n0,0,0\n0.3,0,0\n\n0.3,0.4,0\n")
    seam = polyline_seam_from_csv(p)
    assert isinstance(seam, PolylineSeam)
    assert seam.length_m == pytest.approx(0.7, abs=1e-15)
    np.testing.assert_allclose(seam.knot_s_m, [0, 0.3, 0.7], atol=1e-15)
    np.testing.assert_allclose(seam.point(0.15), [0.15, 0, 0], atol=1e-15)
    np.testing.assert_allclose(seam.point(0.5), [0.3, 0.2, 0], atol=1e-15)
    np.testing.assert_allclose(seam.tangent(0.3), [0, 1, 0])  # right-continuous at the vertex
    np.testing.assert_allclose(seam.tangent(0.7), [0, 1, 0])
    np.testing.assert_allclose(seam.normal(np.linspace(0, 0.7, 9)), np.tile([0, 0, 1.0], (9, 1)))
    assert_frames_ok(seam.frame(np.linspace(0, 0.7, 9)))


def test_csv_frame_and_smooth(tmp_path):
    p = write(tmp_path, " X , Y ,Z\n0,0,0\n0.1,0.05,0\n0.2,0,0\n")
    F = transform([1.0, 2.0, 3.0], [0.0, 0.0, np.pi / 2])
    seam = polyline_seam_from_csv(p, frame=F)
    np.testing.assert_allclose(seam.point(0.0), [1, 2, 3], atol=1e-15)
    np.testing.assert_allclose(seam.point(seam.length_m), [1.0, 2.2, 3.0], atol=1e-12)
    smooth = polyline_seam_from_csv(p, frame=F, smooth=True)
    assert isinstance(smooth, SplineSeam)
    np.testing.assert_allclose(smooth.point(smooth.knot_s_m), seam.points_m, atol=1e-12)
    assert smooth.length_m > seam.length_m
    with pytest.raises(ConfigError) as e:
        polyline_seam_from_csv(p, frame=np.diag([2.0, 1, 1, 1]))
    assert e.value.field == "frame"


def test_csv_rpy_overrides_normal_and_slerps(tmp_path):
    # a straight seam along x whose surface tilts from +z to +y (roll about x from 0 to -90 deg)
    p = write(tmp_path, "x,y,z,roll,pitch,yaw\n0,0,0,0,0,0\n0.2,0,0,-90,0,0\n")
    seam = polyline_seam_from_csv(p, normal=(0, 1, 0))  # normal ignored when rpy are given
    np.testing.assert_allclose(seam.normal(0.0), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(seam.normal(0.2), [0, 1, 0], atol=1e-12)
    half = np.sqrt(0.5)
    np.testing.assert_allclose(seam.normal(0.1), [0, half, half], atol=1e-12)  # slerp: half way
    # the rpy convention is that of frames.transform; yaw about z keeps the z axis
    p2 = write(tmp_path, "yaw,pitch,roll,x,y,z\n30,20,10,0,0,0\n30,20,10,0.1,0,0.01\n", "b.csv")
    seam2 = polyline_seam_from_csv(p2)
    z = transform([0, 0, 0], np.radians([10, 20, 30]))[:3, 2]
    t = seam2.tangent(0.05)
    expect = z - (z @ t) * t
    np.testing.assert_allclose(seam2.normal(0.05), expect / np.linalg.norm(expect), atol=1e-12)
    assert_frames_ok(seam2.frame(np.linspace(0, seam2.length_m, 5)))
    smooth = polyline_seam_from_csv(p, smooth=True)
    np.testing.assert_allclose(smooth.normal(smooth.length_m), [0, 1, 0], atol=1e-9)


@pytest.mark.parametrize(
    "text, pieces",
    [
        ("x,y\n0,0\n1,0\n", ["header", "missing column 'z'"]),
        ("x,y,z,roll\n0,0,0,0\n1,0,0,0\n", ["header", "pitch, yaw"]),
        ("x,y,z,w\n0,0,0,0\n1,0,0,0\n", ["header", "column 4", "unknown column 'w'"]),
        ("x,y,z,x\n0,0,0,0\n1,0,0,0\n", ["column 'x' appears 2 times"]),
        ("x,y,z\n0,0,0\n1,abc,0\n", ["data row 2", "line 3", "column 'y'", "not a number: 'abc'"]),
        ("x,y,z\n0,0,0\n1,,0\n", ["data row 2", "column 'y'", "missing value"]),
        ("x,y,z\n0,0,nan\n1,0,0\n", ["data row 1", "line 2", "column 'z'", "not a finite number"]),
        ("x,y,z,roll,pitch,yaw\n0,0,0,0,0,0\n1,0,0,0,inf,0\n", ["data row 2", "column 'pitch'", "not a finite number"]),
        ("x,y,z\n0,0,0\n1,0\n", ["data row 2", "2 values but the header has 3 columns"]),
        ("x,y,z\n0,0,0\n", ["at least 2", "found 1"]),
        ("x,y,z\n", ["at least 2", "found 0"]),
        ("", ["empty file"]),
        ("x,y,z\n1,1,1\n1,1,1\n1,1,1\n", ["zero total length"]),
        ("x,y,z\n0,0,0\n1,0,0\n1,0,0\n", ["data row 3", "repeats the previous point"]),
        ("x,y,z\n0,0,0\n1,0,0\n1,0,1\n", ["parallel", "data row 3"]),
        ("x,y,z,roll,pitch,yaw\n0,0,0,0,-90,0\n1,0,0,0,-90,0\n", ["data rows 1-2", "parallel to the segment"]),
    ],
)
def test_csv_malformed(tmp_path, text, pieces):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        polyline_seam_from_csv(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(str(p))
    assert e.value.field == str(p)
    for piece in pieces:
        assert piece in msg


def test_csv_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file") as e:
        polyline_seam_from_csv(tmp_path / "nope.csv")
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------- time law


@pytest.mark.parametrize(
    "L, v, a, T",
    [(0.5, 0.01, 0.1, 1e-3), (0.2, 0.05, 0.2, 4e-3), (0.003, 0.02, 0.1, 1e-3), (0.1, 0.01, 0.05, 0.0037)],
)
def test_time_law_limits(L, v, a, T):
    prof = time_law_profile(L, v, a, T)
    s = time_law(L, v, a, T)
    np.testing.assert_array_equal(s, prof.s_m)
    assert s[0] == 0.0 and s[-1] == L  # exactly
    assert prof.v_m_s[0] == 0.0 and prof.v_m_s[-1] == 0.0
    assert prof.a_m_s2[0] == 0.0 and prof.a_m_s2[-1] == 0.0
    np.testing.assert_allclose(prof.t_s, np.arange(s.size) * T)
    assert prof.duration_s == pytest.approx((s.size - 1) * T)
    assert np.all(np.diff(s) >= 0.0)
    vf = np.diff(s) / T
    af = np.diff(s, 2) / T**2
    assert vf.max() <= v * (1 + 1e-9)
    assert prof.v_m_s.max() <= v * (1 + 1e-12)
    assert np.abs(af).max() <= a * (1 + 1e-6) + 1e-9
    assert np.abs(prof.a_m_s2).max() <= a * (1 + 1e-12)
    # starts and ends at rest: the first and last steps are tiny compared with the cruise step
    assert vf[0] < 0.05 * prof.cruise_speed_m_s and vf[-1] < 0.05 * prof.cruise_speed_m_s
    # the profile's own speed matches the finite differences
    np.testing.assert_allclose(vf, 0.5 * (prof.v_m_s[1:] + prof.v_m_s[:-1]), atol=a * T)
    # cruise: constant speed after the ramp
    cr = prof.cruise
    if cr.stop > cr.start:
        np.testing.assert_allclose(prof.v_m_s[cr], prof.cruise_speed_m_s, rtol=1e-12)
        assert prof.cruise_speed_m_s == pytest.approx(v, rel=T / prof.duration_s + 1e-12)
        assert prof.ramp_s == pytest.approx(math.pi * v / (2 * a), rel=T / prof.duration_s + 1e-12)
        assert prof.t_s[prof.ramp_end_index] >= prof.ramp_s - 1e-12
        assert prof.t_s[prof.ramp_end_index - 1] < prof.ramp_s


def test_time_law_short_seam_has_no_cruise():
    prof = time_law_profile(0.001, 0.1, 0.1, 1e-3)
    assert prof.cruise_speed_m_s < 0.1
    assert prof.cruise_speed_m_s == pytest.approx(math.sqrt(2 * 0.1 * 0.001 / math.pi), rel=1e-2)
    assert prof.s_m[-1] == 0.001


@pytest.mark.parametrize(
    "args, field",
    [
        ((0.5, 0.0, 0.1, 1e-3), "speed_m_s"),
        ((0.5, -0.01, 0.1, 1e-3), "speed_m_s"),
        ((0.5, 0.01, 0.0, 1e-3), "accel_m_s2"),
        ((0.5, 0.01, -1.0, 1e-3), "accel_m_s2"),
        ((0.5, 0.01, 0.1, 0.0), "period_s"),
        ((0.0, 0.01, 0.1, 1e-3), "length_m"),
        ((math.inf, 0.01, 0.1, 1e-3), "length_m"),
        ((0.5, math.nan, 0.1, 1e-3), "speed_m_s"),
        ((0.5, 0.01, math.inf, 1e-3), "accel_m_s2"),
        ((0.5, 0.01, 0.1, 1e-12), "period_s"),  # far too many samples
    ],
)
def test_time_law_errors(args, field):
    with pytest.raises(ConfigError) as e:
        time_law(*args)
    assert e.value.field == field


# ---------------------------------------------------------------- torch


def test_torch_offset_zero_angles():
    T = torch_offset(0.015, 0.0, 0.0)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.015], atol=1e-15)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-15)  # points at the seam point
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-15)  # x along the tangent
    assert is_rigid(T, tol=1e-12)


@pytest.mark.parametrize("work, travel", [(0.0, 0.0), (0.4, 0.0), (0.0, -0.3), (0.5, 0.25), (-1.2, 1.0)])
def test_torch_offset_geometry(work, travel):
    d = 0.012
    T = torch_offset(d, work, travel)
    assert is_rigid(T, tol=1e-12)
    origin, z = T[:3, 3], T[:3, 2]
    # the seam point (origin of the seam frame) is on the approach line at distance d
    np.testing.assert_allclose(origin + d * z, 0.0, atol=1e-15)
    assert np.linalg.norm(origin) == pytest.approx(d, rel=1e-14)
    tilt = math.acos(np.clip(z @ [0, 0, -1.0], -1, 1))  # angle between torch axis and -n
    assert tilt == pytest.approx(math.acos(math.cos(work) * math.cos(travel)), abs=1e-12)
    a = -z  # seam point -> torch
    # travel angle: angle between torch axis and the plane orthogonal to the tangent
    assert math.asin(a[0]) == pytest.approx(travel, abs=1e-12)
    # work angle: angle of the axis projected onto the y-z plane from the normal
    assert math.atan2(-a[1], a[2]) == pytest.approx(work, abs=1e-12)


def test_torch_single_angles_and_signs():
    for ang in (0.1, 0.35, -0.6):
        zw = torch_offset(0.01, ang, 0.0)[:3, 2]
        zt = torch_offset(0.01, 0.0, ang)[:3, 2]
        assert math.acos(-zw[2]) == pytest.approx(abs(ang), abs=1e-12)
        assert math.acos(-zt[2]) == pytest.approx(abs(ang), abs=1e-12)
        assert zw[0] == pytest.approx(0.0, abs=1e-15)  # work angle stays in the plane _|_ tangent
        assert zt[1] == pytest.approx(0.0, abs=1e-15)  # travel angle stays in the x-z plane
    # positive travel angle: torch ahead of the point (along +t), pointing back (drag)
    T = torch_offset(0.01, 0.0, 0.3)
    assert T[0, 3] > 0 and T[0, 2] < 0
    # positive work angle: torch leans towards -y
    assert torch_offset(0.01, 0.3, 0.0)[1, 3] < 0


@pytest.mark.parametrize(
    "args, field",
    [
        ((-0.01, 0.0, 0.0), "stand_off_m"),
        ((math.nan, 0.0, 0.0), "stand_off_m"),
        ((0.01, math.pi / 2, 0.0), "work_angle_rad"),
        ((0.01, 0.0, -2.0), "travel_angle_rad"),
        ((0.01, 0.0, math.inf), "travel_angle_rad"),
    ],
)
def test_torch_offset_errors(args, field):
    with pytest.raises(ConfigError) as e:
        torch_offset(*args)
    assert e.value.field == field


def test_torch_poses_along_arc():
    seam = arc_seam([0.5, 0, 0.2], 0.1, 0.0, math.pi, normal=(0, 1, 1))
    s = time_law(seam.length_m, 0.02, 0.2, 2e-3)
    F = seam_poses(seam, s)
    assert F.shape == (s.size, 4, 4)
    assert_frames_ok(F[::50])
    d = 0.015
    P = torch_poses(F, torch_offset(d, 0.2, -0.15))
    assert P.shape == F.shape
    # every torch approach line hits its seam point at the stand-off
    np.testing.assert_allclose(P[:, :3, 3] + d * P[:, :3, 2], F[:, :3, 3], atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(P[:, :3, 3] - F[:, :3, 3], axis=1), d, rtol=1e-12)
    # the relative pose is constant
    rel = np.linalg.inv(F) @ P
    np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-12)
    assert seam_poses(seam, 0.05).shape == (1, 4, 4)
    with pytest.raises(ConfigError) as e:
        torch_poses(F, np.eye(3))
    assert e.value.field == "offset"
