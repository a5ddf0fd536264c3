"""Weld-seam geometry, its time law, and the torch's pose relative to the seam.

The master arm holds the workpiece and its end follows a seam; the slave arm
holds the torch, which must keep a fixed pose relative to the current seam
point.  Everything here is a pure function of arrays in SI units (m, rad, s);
only the CSV reader takes degrees, as its column names say.

Seam frame
    At arc length ``s`` (m, ``0 <= s <= length_m``) a seam has a point
    ``p(s)`` (m), a unit tangent ``t(s)`` (direction of travel) and a unit
    surface normal ``n(s)`` orthogonal to ``t(s)``.  The seam frame is the
    right-handed frame ``x = t``, ``y = n x t``, ``z = n`` at ``p(s)``
    (:meth:`Seam.frame`, :func:`seam_poses`).  Where a seam is given a fixed
    ``normal`` vector, ``n(s)`` is that vector with its component along
    ``t(s)`` removed, renormalised (a normal parallel to the tangent is a
    :class:`~dualarm.errors.ConfigError`).

Geometries
    :func:`line_seam`, :func:`arc_seam`, :func:`circle_seam`,
    :func:`spline_seam` (arc-length parameterised cubic spline) and
    :func:`polyline_seam_from_csv` (piecewise linear, or spline-smoothed on
    request; optional per-point roll-pitch-yaw orientation).

Time law
    :func:`time_law` / :func:`time_law_profile`: arc length at each sample
    ``k * period_s`` for a rest-to-rest move with cosine-blended ramps
    (continuous acceleration, bounded jerk).

Torch
    :func:`torch_offset` gives the torch pose in the seam frame from stand-off,
    work angle and travel angle; :func:`torch_poses` applies it to sampled
    seam frames.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from dualarm.errors import ConfigError

#: two points closer than this (m) are the same point; a seam shorter than this has zero length
_EPS_M = 1e-9
#: sine of the smallest accepted angle between a fixed normal and the seam tangent
_MIN_NORMAL_SIN = 1e-3
#: spline arc-length reparameterisation: accepted deviation of |dp/ds| from 1
_SPEED_TOL = 1e-5
#: refuse time laws with more samples than this (a typo in period_s, most likely)
_MAX_SAMPLES = 50_000_000


# ---------------------------------------------------------------------------
# validation helpers


def _finite_float(value, field: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"must be a number, got {value!r}", field) from None
    if not math.isfinite(x):
        raise ConfigError(f"must be finite, got {x!r}", field)
    return x


def _vec3(value, field: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"must be 3 numbers, got {value!r}", field) from None
    if v.shape != (3,):
        raise ConfigError(f"must be 3 numbers, got shape {v.shape}", field)
    if not np.all(np.isfinite(v)):
        raise ConfigError(f"must be finite, got {v.tolist()}", field)
    return v


def _unit3(value, field: str) -> np.ndarray:
    v = _vec3(value, field)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise ConfigError("must be a non-zero direction", field)
    return v / n


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _orthogonal_normal(z: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rows of ``z`` with their component along the rows of unit ``t`` removed, renormalised."""
    n = z - np.sum(z * t, axis=1, keepdims=True) * t
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ConfigError("the surface normal is parallel to the seam tangent", "normal")
    return n / norm


def _check_normal_vs_tangents(normal: np.ndarray, tangents: np.ndarray, where: str) -> None:
    """ConfigError if ``normal`` is (nearly) parallel to any row of unit ``tangents``."""
    sin = np.linalg.norm(np.cross(tangents, normal), axis=1)
    if sin.size and float(sin.min()) < _MIN_NORMAL_SIN:
        raise ConfigError(
            f"{normal.tolist()} is parallel to the seam tangent {where} "
            f"(angle {math.degrees(math.asin(min(1.0, float(sin.min())))):.3g} deg)",
            "normal",
        )


# ---------------------------------------------------------------------------
# normal fields


@dataclass(frozen=True, eq=False)
class _ConstNormal:
    """A fixed surface-normal direction (unit, task frame)."""

    direction: np.ndarray

    def z_axes(self, s: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.direction, (s.size, 3))


@dataclass(frozen=True, eq=False)
class _SlerpNormal:
    """Normals from orientations given at knot arc lengths (z axis of the slerped rotation)."""

    slerp: Slerp

    def z_axes(self, s: np.ndarray) -> np.ndarray:
        return self.slerp(s).as_matrix()[:, :, 2]


# ---------------------------------------------------------------------------
# seams


@dataclass(frozen=True, eq=False)
class Seam:
    """A weld seam parameterised by arc length ``s`` in ``[0, length_m]`` (m).

    Every method accepts a scalar ``s_m`` (returning one value) or an array of
    shape (K,) (returning K stacked values).  ``s_m`` outside ``[0, length_m]``
    (beyond a relative 1e-9 rounding allowance, which is clipped) or non-finite
    is a :class:`~dualarm.errors.ConfigError` on field ``s_m``.
    """

    #: total arc length (m)
    length_m: float

    # -- public evaluation -------------------------------------------------
    def point(self, s_m) -> np.ndarray:
        """Seam point p(s) (m), shape (3,) or (K, 3)."""
        return self._public(s_m, 0)

    def tangent(self, s_m) -> np.ndarray:
        """Unit tangent t(s) = dp/ds (direction of travel), shape (3,) or (K, 3)."""
        return self._public(s_m, 1)

    def normal(self, s_m) -> np.ndarray:
        """Unit surface normal n(s), orthogonal to t(s), shape (3,) or (K, 3)."""
        return self._public(s_m, 2)

    def frame(self, s_m) -> np.ndarray:
        """Seam frame (x = t, y = n x t, z = n) at p(s) (m), 4x4 or (K, 4, 4)."""
        scalar = np.ndim(s_m) == 0
        s = self._check_s(s_m)
        p, t, n = self._evaluate(s)
        T = np.zeros((s.size, 4, 4))
        T[:, :3, 0] = t
        T[:, :3, 1] = np.cross(n, t)
        T[:, :3, 2] = n
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return T[0] if scalar else T

    # -- internals -----------------------------------------------------------
    def _public(self, s_m, which: int) -> np.ndarray:
        scalar = np.ndim(s_m) == 0
        out = self._evaluate(self._check_s(s_m))[which]
        return out[0] if scalar else out

    def _check_s(self, s_m) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        if s.ndim != 1:
            raise ConfigError(f"arc lengths must be a scalar or a 1-D array, got shape {s.shape}", "s_m")
        if not np.all(np.isfinite(s)):
            raise ConfigError("arc lengths must be finite", "s_m")
        slack = 1e-9 * max(self.length_m, 1.0)
        if s.size and (s.min() < -slack or s.max() > self.length_m + slack):
            raise ConfigError(
                f"arc length outside [0, {self.length_m:.9g}] m (got {s.min():.9g} .. {s.max():.9g} m)", "s_m"
            )
        return np.clip(s, 0.0, self.length_m)

    def _evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points, unit tangents, unit normals), each (K, 3), at clipped arc lengths ``s``."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class LineSeam(Seam):
    """Straight seam from ``start_m`` to ``end_m`` (m)."""

    start_m: np.ndarray
    direction: np.ndarray
    surface_normal: np.ndarray

    @property
    def end_m(self) -> np.ndarray:
        """End point (m)."""
        return self.start_m + self.length_m * self.direction

    def _evaluate(self, s):
        p = self.start_m + s[:, None] * self.direction
        t = np.broadcast_to(self.direction, p.shape).copy()
        n = np.broadcast_to(self.surface_normal, p.shape).copy()
        return p, t, n


@dataclass(frozen=True, eq=False)
class ArcSeam(Seam):
    """Circular arc in the plane orthogonal to ``surface_normal``.

    Angle ``theta`` is measured about ``surface_normal`` (right-hand rule) from
    the in-plane unit vector ``u``; ``v = surface_normal x u``.  The point at
    ``s`` is ``center + r (cos theta u + sin theta v)`` with
    ``theta = start_angle_rad + sign(sweep) * s / r``.
    """

    center_m: np.ndarray
    radius_m: float
    start_angle_rad: float
    sweep_rad: float
    surface_normal: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def _evaluate(self, s):
        sign = 1.0 if self.sweep_rad > 0 else -1.0
        th = self.start_angle_rad + sign * s / self.radius_m
        c, si = np.cos(th)[:, None], np.sin(th)[:, None]
        p = self.center_m + self.radius_m * (c * self.u + si * self.v)
        t = sign * (-si * self.u + c * self.v)
        n = np.broadcast_to(self.surface_normal, p.shape).copy()
        return p, t, n


@dataclass(frozen=True, eq=False)
class SplineSeam(Seam):
    """Cubic spline through ``points_m``, re-parameterised by arc length.

    ``knot_s_m[i]`` is the arc length (m) at which the seam passes through
    ``points_m[i]``.  ``curve`` is the chord-length-parameterised
    :class:`~scipy.interpolate.CubicSpline`; ``u_of_s`` maps arc length to its
    parameter (cubic Hermite on a dense grid, speed |dp/ds| = 1 within 1e-5).
    """

    points_m: np.ndarray
    knot_s_m: np.ndarray
    closed: bool
    curve: CubicSpline
    u_of_s: CubicHermiteSpline
    normals: _ConstNormal | _SlerpNormal

    def _evaluate(self, s):
        u = np.clip(self.u_of_s(s), self.curve.x[0], self.curve.x[-1])
        p = self.curve(u)
        d = self.curve(u, 1)
        t = d / np.linalg.norm(d, axis=1, keepdims=True)
        return p, t, _orthogonal_normal(self.normals.z_axes(s), t)


@dataclass(frozen=True, eq=False)
class PolylineSeam(Seam):
    """Piecewise-linear seam through ``points_m`` (m), passing ``points_m[i]`` at ``knot_s_m[i]``.

    The tangent is constant on each segment; at an interior vertex it is that
    of the segment starting there (right-continuous), at ``length_m`` that of
    the last segment.  Normals: a fixed direction, or the z axes of
    orientations slerped over arc length, made orthogonal to the tangent.
    """

    points_m: np.ndarray
    knot_s_m: np.ndarray
    normals: _ConstNormal | _SlerpNormal

    def _evaluate(self, s):
        P, ks = self.points_m, self.knot_s_m
        i = np.clip(np.searchsorted(ks, s, side="right") - 1, 0, len(ks) - 2)
        seg = P[i + 1] - P[i]
        seg_len = ks[i + 1] - ks[i]
        frac = (s - ks[i]) / seg_len
        p = P[i] + frac[:, None] * seg
        t = seg / seg_len[:, None]
        return p, t, _orthogonal_normal(self.normals.z_axes(s), t)


# ---------------------------------------------------------------------------
# seam constructors


def line_seam(start_m, end_m, normal=(0.0, 0.0, 1.0)) -> LineSeam:
    """Straight seam from ``start_m`` to ``end_m`` (m) with surface normal ``normal``.

    ``normal`` need not be unit nor orthogonal to the line: its component along
    the line is removed.  ``start_m == end_m`` (zero length) or a normal
    parallel to the line is a ConfigError (fields ``end_m`` / ``normal``).
    """
    a = _vec3(start_m, "start_m")
    b = _vec3(end_m, "end_m")
    nz = _unit3(normal, "normal")
    length = float(np.linalg.norm(b - a))
    if length < _EPS_M:
        raise ConfigError("equals start_m: zero-length seam", "end_m")
    d = (b - a) / length
    _check_normal_vs_tangents(nz, d[None, :], "of the line")
    n = _orthogonal_normal(nz[None, :], d[None, :])[0]
    return LineSeam(length_m=length, start_m=_frozen(a), direction=_frozen(d), surface_normal=_frozen(n))


def _plane_basis(n: np.ndarray, zero_dir, field: str) -> tuple[np.ndarray, np.ndarray]:
    """In-plane unit vectors (u, v = n x u) of the plane orthogonal to unit ``n``."""
    if zero_dir is None:
        ref = np.array([1.0, 0.0, 0.0])
        if np.linalg.norm(np.cross(n, ref)) < 1e-6:
            ref = np.array([0.0, 1.0, 0.0])
    else:
        ref = _unit3(zero_dir, field)
        if np.linalg.norm(np.cross(n, ref)) < _MIN_NORMAL_SIN:
            raise ConfigError("is parallel to the normal; it must have a component in the arc's plane", field)
    u = ref - np.dot(ref, n) * n
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def arc_seam(
    center_m, radius_m: float, start_angle_rad: float, sweep_rad: float, normal=(0.0, 0.0, 1.0), zero_dir=None
) -> ArcSeam:
    """Circular-arc seam (m, rad) in the plane orthogonal to ``normal``, which is its surface normal.

    Angles are measured about ``normal`` (right-hand rule) from the in-plane
    direction ``u``: ``zero_dir`` projected onto the plane when given, else the
    world x axis projected onto the plane (world y when ``normal`` is parallel
    to x).  For ``normal = (0, 0, 1)`` that is the usual x-y plane angle.  The
    seam starts at ``start_angle_rad`` and sweeps ``sweep_rad`` (negative:
    clockwise about ``normal``); length ``radius_m * |sweep_rad|``.
    ``radius_m <= 0`` or ``sweep_rad == 0`` is a ConfigError naming the field.
    """
    c = _vec3(center_m, "center_m")
    r = _finite_float(radius_m, "radius_m")
    if r <= _EPS_M:
        raise ConfigError(f"must be > 0 m, got {r!r}: zero-length seam", "radius_m")
    a0 = _finite_float(start_angle_rad, "start_angle_rad")
    sweep = _finite_float(sweep_rad, "sweep_rad")
    if r * abs(sweep) < _EPS_M:
        raise ConfigError(f"must be non-zero, got {sweep!r}: zero-length seam", "sweep_rad")
    n = _unit3(normal, "normal")
    u, v = _plane_basis(n, zero_dir, "zero_dir")
    return ArcSeam(
        length_m=r * abs(sweep),
        center_m=_frozen(c),
        radius_m=r,
        start_angle_rad=a0,
        sweep_rad=sweep,
        surface_normal=_frozen(n),
        u=_frozen(u),
        v=_frozen(v),
    )


def circle_seam(center_m, radius_m: float, normal=(0.0, 0.0, 1.0), start_angle_rad: float = 0.0, zero_dir=None) -> ArcSeam:
    """Full-circle seam (m, rad): :func:`arc_seam` with ``sweep_rad = 2 pi`` (counter-clockwise about ``normal``)."""
    return arc_seam(center_m, radius_m, start_angle_rad, 2.0 * math.pi, normal=normal, zero_dir=zero_dir)


def _points_array(points_m, field: str) -> np.ndarray:
    try:
        P = np.asarray(points_m, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("must be an (N, 3) array of numbers", field) from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise ConfigError(f"must be an (N, 3) array, got shape {P.shape}", field)
    if P.shape[0] < 2:
        raise ConfigError(f"needs at least 2 points, got {P.shape[0]}", field)
    bad = np.argwhere(~np.isfinite(P))
    if bad.size:
        raise ConfigError("must be finite", f"{field}[{bad[0][0]}]")
    if float(np.max(np.linalg.norm(P - P[0], axis=1))) < _EPS_M:
        raise ConfigError("all points are equal: zero-length seam", field)
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
    rep = np.flatnonzero(chord < _EPS_M)
    if rep.size:
        raise ConfigError("repeats the previous point", f"{field}[{rep[0] + 1}]")
    return P


def _arc_length_map(curve: CubicSpline, u_knots: np.ndarray, field: str):
    """Arc length of ``curve`` over its knots and the Hermite map s -> u (speed uniform within _SPEED_TOL)."""
    d1 = curve.derivative()
    xg, wg = np.polynomial.legendre.leggauss(8)
    m = 16
    while True:
        nodes = np.concatenate(
            [np.linspace(u_knots[i], u_knots[i + 1], m + 1)[:-1] for i in range(len(u_knots) - 1)] + [u_knots[-1:]]
        )
        a, b = nodes[:-1], nodes[1:]
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        uq = mid[:, None] + half[:, None] * xg[None, :]
        speed_q = np.linalg.norm(d1(uq.ravel()), axis=1).reshape(uq.shape)
        s_nodes = np.concatenate([[0.0], np.cumsum(half * (speed_q @ wg))])
        speed_nodes = np.linalg.norm(d1(nodes), axis=1)
        if float(speed_nodes.min()) < 1e-9 * float(speed_nodes.max()):
            raise ConfigError("the spline through these points has a cusp (zero speed)", field)
        u_of_s = CubicHermiteSpline(s_nodes, nodes, 1.0 / speed_nodes)
        # check |dp/ds| = |c'(u(s))| u'(s) at interior points of every interval
        frac = np.array([0.25, 0.5, 0.75])
        s_chk = (s_nodes[:-1, None] + (s_nodes[1:] - s_nodes[:-1])[:, None] * frac[None, :]).ravel()
        dev = np.abs(np.linalg.norm(d1(u_of_s(s_chk)), axis=1) * u_of_s(s_chk, 1) - 1.0)
        if float(dev.max()) < _SPEED_TOL:
            return s_nodes, u_of_s, m
        if m >= 4096:
            raise ConfigError("could not re-parameterise the spline by arc length (near-cusp)", field)
        m *= 2


def _slerp_normals(knot_s: np.ndarray, rotations: Rotation) -> _SlerpNormal:
    return _SlerpNormal(Slerp(knot_s, rotations))


def spline_seam(points_m, normal=(0.0, 0.0, 1.0)) -> SplineSeam:
    """Smooth seam through ``points_m`` (N >= 2 points, m, shape (N, 3)), with surface normal ``normal``.

    A :class:`~scipy.interpolate.CubicSpline` over the chord-length parameter
    ("not-a-knot" ends; "periodic" when the last point equals the first, a
    closed seam with a continuous tangent), re-parameterised by arc length:
    arc length by 8-point Gauss-Legendre quadrature on a grid of at least 16
    intervals per span, refined until |dp/ds| is 1 within 1e-5 everywhere it
    is checked.  The seam passes ``points_m[i]`` at ``knot_s_m[i]``.  The normal
    at s is ``normal`` made orthogonal to the tangent.  Errors (ConfigError):
    fewer than 2 points, non-finite values, all points equal (zero length), a
    point repeating the previous one (field ``points_m[i]``), a normal
    (nearly) parallel to the tangent somewhere, a cusp.
    """
    return _spline(_points_array(points_m, "points_m"), "points_m", _unit3(normal, "normal"), None, "normal")


def _spline(P: np.ndarray, field: str, nz: np.ndarray, orientations: Rotation | None, normal_field: str) -> SplineSeam:
    """Spline seam through validated points ``P``; normals from ``orientations`` at the points, else ``nz``."""
    closed = P.shape[0] >= 3 and float(np.linalg.norm(P[-1] - P[0])) < _EPS_M
    if closed:
        P = P.copy()
        P[-1] = P[0]
    u_knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    curve = CubicSpline(u_knots, P, axis=0, bc_type="periodic" if closed else "not-a-knot")
    s_nodes, u_of_s, m = _arc_length_map(curve, u_knots, field)
    knot_s = s_nodes[::m].copy()
    normals = _ConstNormal(_frozen(nz)) if orientations is None else _slerp_normals(knot_s, orientations)
    d = curve(u_of_s(s_nodes), 1)
    t = d / np.linalg.norm(d, axis=1, keepdims=True)
    sin = np.linalg.norm(np.cross(t, normals.z_axes(s_nodes)), axis=1)
    if float(sin.min()) < _MIN_NORMAL_SIN:
        k = int(np.argmin(sin))
        raise ConfigError(f"the surface normal is parallel to the spline's tangent at s = {s_nodes[k]:.6g} m", normal_field)
    return SplineSeam(
        length_m=float(s_nodes[-1]),
        points_m=_frozen(P),
        knot_s_m=_frozen(knot_s),
        closed=closed,
        curve=curve,
        u_of_s=u_of_s,
        normals=normals,
    )


# ---------------------------------------------------------------------------
# CSV


_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")


def polyline_seam_from_csv(path, frame=None, *, normal=(0.0, 0.0, 1.0), smooth: bool = False) -> Seam:
    """Seam through the points of a CSV file (m), piecewise linear, or a spline when ``smooth``.

    The file has a header row naming the columns ``x,y,z`` (metres) and
    optionally all three of ``roll,pitch,yaw`` (degrees, the convention of
    :func:`dualarm.coordination.frames.transform`: R = Rz(yaw) Ry(pitch)
    Rx(roll)); column order is free, names are case-insensitive, other
    columns are errors (nothing is silently ignored); blank lines are skipped.
    Without rpy the surface normal is ``normal``; with rpy the orientation of
    each row is interpolated over arc length with :class:`~scipy.spatial.
    transform.Slerp` and its z axis, made orthogonal to the tangent, is the
    surface normal (the seam x axis always follows the path tangent, so the
    orientation contributes the roll about the tangent).

    ``frame`` (optional 4x4 rigid transform, task <- CSV) maps points,
    orientations and ``normal`` (which is given in the CSV frame) to task
    coordinates.  ``smooth=False`` gives a :class:`PolylineSeam`,
    ``smooth=True`` a :class:`SplineSeam` through the same points.

    Errors are :class:`~dualarm.errors.ConfigError` with a one-line message
    naming the file and, for a bad value, the 1-based data row (the first row
    after the header is data row 1; the file line is given too) and column:
    unreadable or empty file, missing/unknown/duplicate column, a row with the
    wrong number of fields, a non-number, NaN or inf, fewer than 2 data rows,
    a row repeating the previous point, zero total length, a normal parallel
    to a segment.
    """
    path = Path(path)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cannot read the seam file ({type(e).__name__}: {e})".replace("\n", " "), where) from None

    rows = [(line_no, r) for line_no, r in _csv_rows(text) if any(c.strip() for c in r)]
    if not rows:
        raise ConfigError("empty file: expected a header row with columns x,y,z", where)
    header_line, header = rows[0]
    names = [c.strip().lower() for c in header]
    for i, name in enumerate(names):
        if name not in _XYZ + _RPY:
            raise ConfigError(
                f"header (line {header_line}) column {i + 1}: unknown column {header[i].strip()!r} "
                "(allowed: x, y, z, roll, pitch, yaw)",
                where,
            )
        if names.index(name) != i:
            raise ConfigError(f"header (line {header_line}) column {i + 1}: duplicate column {name!r}", where)
    for name in _XYZ:
        if name not in names:
            raise ConfigError(f"header (line {header_line}): missing column {name!r} (found: {', '.join(names)})", where)
    given_rpy = [n for n in _RPY if n in names]
    if given_rpy and len(given_rpy) != 3:
        missing = [n for n in _RPY if n not in names]
        raise ConfigError(
            f"header (line {header_line}): columns {', '.join(given_rpy)} need {', '.join(missing)} too "
            "(roll, pitch, yaw go together)",
            where,
        )
    has_rpy = bool(given_rpy)
    cols = list(_XYZ + (_RPY if has_rpy else ()))
    idx = [names.index(c) for c in cols]

    values = np.empty((len(rows) - 1, len(cols)))
    for k, (line_no, r) in enumerate(rows[1:]):
        row_id = f"data row {k + 1} (line {line_no})"
        if len(r) != len(names):
            raise ConfigError(f"{row_id}: expected {len(names)} fields, found {len(r)}", where)
        for j, (col, i) in enumerate(zip(cols, idx)):
            cell = r[i].strip()
            try:
                x = float(cell)
            except ValueError:
                raise ConfigError(f"{row_id}, column {col!r}: not a number: {cell!r}", where) from None
            if not math.isfinite(x):
                raise ConfigError(f"{row_id}, column {col!r}: not finite: {cell!r}", where)
            values[k, j] = x
    if values.shape[0] < 2:
        raise ConfigError(f"needs at least 2 data rows (points), found {values.shape[0]}", where)

    P = values[:, :3]
    if float(np.max(np.linalg.norm(P - P[0], axis=1))) < _EPS_M:
        raise ConfigError("all points are equal: zero total length", where)
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
    rep = np.flatnonzero(chord < _EPS_M)
    if rep.size:
        k = int(rep[0]) + 1  # 0-based index of the repeating data row
        raise ConfigError(f"data row {k + 1} (line {rows[k + 1][0]}): repeats the previous point", where)

    R = Rotation.from_euler("ZYX", values[:, [5, 4, 3]], degrees=True) if has_rpy else None
    nz = _unit3(normal, "normal")
    if frame is not None:
        F = np.asarray(frame, dtype=float)
        if F.shape != (4, 4) or not np.all(np.isfinite(F)):
            raise ConfigError(f"must be a finite 4x4 transform, got shape {F.shape}", "frame")
        Rf = F[:3, :3]
        if not (np.allclose(Rf.T @ Rf, np.eye(3), atol=1e-9) and abs(np.linalg.det(Rf) - 1.0) < 1e-9
                and np.allclose(F[3], [0, 0, 0, 1], atol=1e-9)):
            raise ConfigError("must be a rigid transform (orthonormal rotation, last row 0 0 0 1)", "frame")
        P = P @ Rf.T + F[:3, 3]
        nz = Rf @ nz
        if R is not None:
            R = Rotation.from_matrix(Rf) * R

    if smooth:
        return _spline(P, where, nz, R, where)

    knot_s = np.concatenate([[0.0], np.cumsum(chord)])
    if R is None:
        seg_t = np.diff(P, axis=0) / chord[:, None]
        sin = np.linalg.norm(np.cross(seg_t, nz), axis=1)
        bad = np.flatnonzero(sin < _MIN_NORMAL_SIN)
        if bad.size:
            raise ConfigError(
                f"normal {nz.tolist()} is parallel to the segment ending at data row {int(bad[0]) + 2}", where
            )
        normals: _ConstNormal | _SlerpNormal = _ConstNormal(_frozen(nz))
    else:
        normals = _slerp_normals(knot_s, R)
        _check_slerp_normals(normals, knot_s, P, chord, rows, where)
    return PolylineSeam(length_m=float(knot_s[-1]), points_m=_frozen(P), knot_s_m=_frozen(knot_s), normals=normals)


def _csv_rows(text: str):
    reader = csv.reader(text.splitlines())
    for r in reader:
        yield reader.line_num, r


def _check_slerp_normals(normals: _SlerpNormal, knot_s, P, chord, rows, where: str) -> None:
    """ConfigError if an orientation's z axis is (nearly) along a segment anywhere on it (checked at 17 points each)."""
    frac = np.linspace(0.0, 1.0, 17)
    for i in range(len(chord)):
        s = knot_s[i] + frac * chord[i]
        z = normals.z_axes(s)
        t = (P[i + 1] - P[i]) / chord[i]
        if float(np.min(np.linalg.norm(np.cross(z, t), axis=1))) < _MIN_NORMAL_SIN:
            raise ConfigError(
                f"data rows {i + 1}-{i + 2} (lines {rows[i + 1][0]}-{rows[i + 2][0]}): the orientation's z axis "
                "(surface normal) is parallel to the segment",
                where,
            )


# ---------------------------------------------------------------------------
# time law


@dataclass(frozen=True, eq=False)
class SeamTiming:
    """A sampled rest-to-rest move along a seam (see :func:`time_law_profile`).

    Arrays have one entry per sample ``k = 0 .. K-1`` at ``t_s[k] = k * period_s``.
    """

    t_s: np.ndarray
    #: arc length (m); ``s_m[0] == 0``, ``s_m[-1] == length_m`` exactly
    s_m: np.ndarray
    #: speed along the seam (m/s), exact profile value at each sample
    v_m_s: np.ndarray
    #: acceleration along the seam (m/s^2), exact profile value at each sample
    a_m_s2: np.ndarray
    period_s: float
    length_m: float
    #: speed reached after the start ramp (m/s); <= the requested speed
    cruise_speed_m_s: float
    #: duration of the start ramp, equal to that of the stop ramp (s)
    ramp_s: float
    #: total duration (s) = (K - 1) * period_s
    duration_s: float

    @property
    def ramp_end_index(self) -> int:
        """First sample index at or after the end of the start ramp."""
        return int(math.ceil(self.ramp_s / self.period_s - 1e-9))

    @property
    def stop_ramp_start_index(self) -> int:
        """Last sample index at or before the start of the stop ramp."""
        return int(math.floor((self.duration_s - self.ramp_s) / self.period_s + 1e-9))

    @property
    def cruise(self) -> slice:
        """Samples between the ramps (constant speed ``cruise_speed_m_s``); empty if the seam is too short to cruise."""
        a, b = self.ramp_end_index, self.stop_ramp_start_index
        return slice(a, max(a, b + 1))


def time_law_profile(length_m: float, speed_m_s: float, accel_m_s2: float, period_s: float) -> SeamTiming:
    """Rest-to-rest arc-length profile over a seam of ``length_m`` (m), sampled every ``period_s`` (s).

    Profile: cosine-blended ramps.  During the start ramp of duration
    ``T_r = pi V / (2 A)`` the speed is ``v(t) = V/2 (1 - cos(pi t / T_r))``,
    so the acceleration ``A sin(pi t / T_r)`` starts and ends at zero (it is
    continuous; the jerk is bounded by ``2 A^2 / V``); then constant speed
    ``V``; the stop ramp mirrors the start.  ``V = speed_m_s`` and
    ``A = accel_m_s2`` are the peak speed and acceleration.  When the seam is
    too short to reach ``V`` (``L < pi V^2 / (2 A)``) the peak speed is lowered
    to ``sqrt(2 A L / pi)`` and there is no cruise.

    Sampling: the profile duration ``T`` is stretched to the next whole number
    of periods ``N * period_s`` (speeds scale by ``T / (N period_s) <= 1``,
    accelerations by its square), so the last of the ``N + 1`` samples is
    exactly at rest at ``length_m``.  Speed and acceleration therefore never
    exceed the limits, neither as profile values nor as finite differences of
    the samples.  ``cruise_speed_m_s`` and ``ramp_s`` are the stretched values.

    ConfigError (naming the field): non-finite values, ``length_m``,
    ``speed_m_s``, ``accel_m_s2`` or ``period_s`` <= 0, or more than 5e7 samples.
    """
    L = _finite_float(length_m, "length_m")
    V = _finite_float(speed_m_s, "speed_m_s")
    A = _finite_float(accel_m_s2, "accel_m_s2")
    p = _finite_float(period_s, "period_s")
    for name, x, unit in (("length_m", L, "m"), ("speed_m_s", V, "m/s"), ("accel_m_s2", A, "m/s^2"), ("period_s", p, "s")):
        if x <= 0.0:
            raise ConfigError(f"must be > 0 {unit}, got {x!r}", name)

    V = min(V, math.sqrt(2.0 * A * L / math.pi))  # short seam: no cruise
    Tr = math.pi * V / (2.0 * A)
    d_r = 0.5 * V * Tr  # distance of one ramp
    Tc = max(0.0, (L - 2.0 * d_r) / V)
    T = 2.0 * Tr + Tc
    n_float = T / p
    if n_float > _MAX_SAMPLES:
        raise ConfigError(f"{p!r} s gives {n_float:.3g} samples for a {T:.6g} s move (limit {_MAX_SAMPLES:.0e})", "period_s")
    N = max(1, math.ceil(n_float))
    f = T / (N * p)  # time stretch factor <= 1

    tau = np.arange(N + 1) * (T / N)  # profile time of each sample
    w = math.pi / Tr

    def ramp(t):  # distance, speed, acceleration of the start ramp at 0 <= t <= Tr
        return 0.5 * V * (t - np.sin(w * t) / w), 0.5 * V * (1.0 - np.cos(w * t)), 0.5 * V * w * np.sin(w * t)

    s = np.empty(N + 1)
    v = np.empty(N + 1)
    a = np.zeros(N + 1)
    up = tau <= Tr
    down = tau >= Tr + Tc
    mid = ~(up | down)
    s[up], v[up], a[up] = ramp(tau[up])
    s[mid], v[mid] = d_r + V * (tau[mid] - Tr), V
    sd, vd, ad = ramp(T - tau[down])
    s[down], v[down], a[down] = L - sd, vd, -ad
    s = np.clip(s, 0.0, L)
    s[0], s[-1], v[0], v[-1], a[0], a[-1] = 0.0, L, 0.0, 0.0, 0.0, 0.0
    return SeamTiming(
        t_s=_frozen(np.arange(N + 1) * p),
        s_m=_frozen(s),
        v_m_s=_frozen(v * f),
        a_m_s2=_frozen(a * f * f),
        period_s=p,
        length_m=L,
        cruise_speed_m_s=V * f,
        ramp_s=Tr / f,
        duration_s=N * p,
    )


def time_law(length_m: float, speed_m_s: float, accel_m_s2: float, period_s: float) -> np.ndarray:
    """Arc length (m) at each sample ``k * period_s`` (s) of a rest-to-rest move, shape (K,).

    The samples of :func:`time_law_profile` (cosine-blended ramps, peak speed
    ``speed_m_s`` m/s, peak acceleration ``accel_m_s2`` m/s^2), from 0 to
    exactly ``length_m``; use :func:`time_law_profile` for the speed, the
    acceleration and the ramp duration (``ramp_s``, ``ramp_end_index``).
    """
    return time_law_profile(length_m, speed_m_s, accel_m_s2, period_s).s_m


# ---------------------------------------------------------------------------
# torch


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def torch_offset(stand_off_m: float, work_angle_rad: float = 0.0, travel_angle_rad: float = 0.0) -> np.ndarray:
    """Pose (4x4, m) of the torch (slave tool) in the seam frame (x = tangent, y = n x t, z = normal n).

    Convention: with both angles zero the torch sits at ``stand_off_m`` along
    +z of the seam frame, its z axis (approach direction) is -n, pointing at
    the seam point, and its x axis is the seam tangent.  The tilt is
    ``R_tilt = Rx(work_angle_rad) @ Ry(travel_angle_rad)`` (seam-frame axes)::

        a      = R_tilt @ [0, 0, 1]          # unit vector seam point -> torch
        origin = stand_off_m * a
        R      = R_tilt @ Rx(pi)             # torch z axis = -a

    so the seam point is on the torch's approach line at distance
    ``stand_off_m`` for any angles, and the angle between the torch axis and
    -n is ``acos(cos(work) cos(travel))``.  The angles are the welding ones:
    the travel angle is exactly the angle between the torch axis and the plane
    orthogonal to the seam (positive: the torch leans forward along +t and
    points back at the weld, i.e. drag / backhand; negative: push /
    forehand); the work angle is exactly the angle of the torch axis,
    projected onto that plane, from the normal (positive: right-hand rotation
    about +t, the torch leans towards -y).  ``stand_off_m`` must be >= 0
    (0: the tool frame is at the seam point), each angle within (-pi/2, pi/2).
    """
    d = _finite_float(stand_off_m, "stand_off_m")
    if d < 0.0:
        raise ConfigError(f"must be >= 0 m, got {d!r}", "stand_off_m")
    alpha = _finite_float(work_angle_rad, "work_angle_rad")
    beta = _finite_float(travel_angle_rad, "travel_angle_rad")
    for name, x in (("work_angle_rad", alpha), ("travel_angle_rad", beta)):
        if not abs(x) < math.pi / 2.0:
            raise ConfigError(f"must be within (-pi/2, pi/2) rad, got {x!r}", name)
    R_tilt = _rx(alpha) @ _ry(beta)
    T = np.eye(4)
    T[:3, :3] = R_tilt @ np.diag([1.0, -1.0, -1.0])  # Rx(pi), exactly
    T[:3, 3] = d * R_tilt[:, 2]
    return T


def seam_poses(seam: Seam, s_samples) -> np.ndarray:
    """Seam frames (K, 4, 4) in task coordinates (m) at arc lengths ``s_samples`` (m, shape (K,))."""
    return seam.frame(np.atleast_1d(np.asarray(s_samples, dtype=float)))


def torch_poses(seam_frames, offset) -> np.ndarray:
    """Torch poses (K, 4, 4) in task coordinates (m): each seam frame (K, 4, 4) composed with ``offset`` (4x4)."""
    F = np.asarray(seam_frames, dtype=float)
    O = np.asarray(offset, dtype=float)
    if O.shape != (4, 4):
        raise ConfigError(f"must be a 4x4 transform, got shape {O.shape}", "offset")
    if F.ndim == 2:
        F = F[None]
    if F.ndim != 3 or F.shape[1:] != (4, 4):
        raise ConfigError(f"must be (K, 4, 4) transforms, got shape {np.shape(seam_frames)}", "seam_frames")
    return F @ O


__all__ = [
    "ArcSeam",
    "LineSeam",
    "PolylineSeam",
    "Seam",
    "SeamTiming",
    "SplineSeam",
    "arc_seam",
    "circle_seam",
    "line_seam",
    "polyline_seam_from_csv",
    "seam_poses",
    "spline_seam",
    "time_law",
    "time_law_profile",
    "torch_offset",
    "torch_poses",
]
