"""Seam geometries: line, arc, circle, arc-length parameterised spline, polyline; the seam frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from dualarm.errors import ConfigError
from dualarm.task.seams._common import (
    _EPS_M,
    _MIN_NORMAL_SIN,
    _SPEED_TOL,
    _check_normal_vs_tangents,
    _finite_float,
    _frozen,
    _orthogonal_normal,
    _unit3,
    _vec3,
)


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
