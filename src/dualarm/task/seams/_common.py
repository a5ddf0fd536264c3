"""Constants and argument checks shared by the seam modules (SI units)."""

from __future__ import annotations

import math

import numpy as np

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
