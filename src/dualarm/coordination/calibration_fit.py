"""Rigid fit of the coordination calibration: p_mb = R p_sb + t by weighted Kabsch, with degeneracy checks (m)."""

from __future__ import annotations

import numpy as np

from dualarm.coordination.calibration_files import _as_points, _err
from dualarm.coordination.calibration_geometry import MIN_SPREAD_M, MIN_SPREAD_RATIO
from dualarm.coordination.calibration_geometry import kabsch as _kabsch


def _check_pair(p_sb, p_mb) -> tuple[np.ndarray, np.ndarray]:
    a = _as_points(p_sb, "p_sb")
    b = _as_points(p_mb, "p_mb")
    if a.shape != b.shape:
        raise _err(f"p_sb and p_mb must have the same shape, got {a.shape} and {b.shape}", "p_mb")
    if a.shape[0] < 3:
        raise _err(f"need at least 3 points (not on one line), got {a.shape[0]}", "p_sb")
    return a, b


def _check_spread(p: np.ndarray, w: np.ndarray, what: str) -> None:
    """Raise if the weighted cloud is coincident or collinear (rotation not determined)."""
    W = w.sum()
    c = (w[:, None] * p).sum(axis=0) / W
    s = np.linalg.svd(np.sqrt(w / W)[:, None] * (p - c), compute_uv=False)  # RMS spreads (m)
    if s[0] < MIN_SPREAD_M:
        raise _err(
            f"degenerate geometry: the {what} coincide (spread {s[0]:.3g} m); "
            "touch at least 3 points not on one line",
            "points",
        )
    if s[1] < MIN_SPREAD_M or s[1] < MIN_SPREAD_RATIO * s[0]:
        raise _err(
            f"degenerate geometry: the {what} are collinear (spread {s[0]:.3g} m along the line, "
            f"{s[1]:.3g} m across it); touch at least 3 points not on one line",
            "points",
        )


def fit_rigid(p_sb, p_mb, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform ``(R, t)`` with ``p_mb ~= R @ p_sb + t``.

    ``p_sb``, ``p_mb``: (N, 3) arrays of the same points in the slave and the
    master base frame (m).  ``weights``: optional non-negative per-point
    weights (at least 3 positive).  Minimises ``sum w_i |p_mb_i - R p_sb_i - t|^2``
    over proper rotations (Kabsch/Umeyama via SVD, det(R) = +1 always).

    Raises ConfigError for fewer than 3 points, non-finite values, mismatched
    shapes and degenerate geometry (coincident or collinear points, for which
    the rotation is not determined).
    """
    a, b = _check_pair(p_sb, p_mb)
    if weights is None:
        w = np.ones(a.shape[0])
    else:
        try:
            w = np.asarray(weights, dtype=float)
        except (TypeError, ValueError):
            raise _err("weights: not an array of numbers", "weights") from None
        if w.shape != (a.shape[0],):
            raise _err(f"weights: expected shape ({a.shape[0]},), got {w.shape}", "weights")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise _err("weights: must be finite and non-negative", "weights")
        if np.count_nonzero(w) < 3:
            raise _err(f"weights: need at least 3 positive weights, got {np.count_nonzero(w)}", "weights")
    _check_spread(a, w, "slave-base points")
    _check_spread(b, w, "master-base points")
    return _kabsch(a, b, None if weights is None else w)


def _residuals(R, t, a, b) -> np.ndarray:
    """Residual vectors b - (R a + t); R (..., 3, 3), t (..., 3) broadcast over a, b (N, 3)."""
    return b - (a @ np.swapaxes(R, -1, -2) + t[..., None, :])


def _homogeneous(R, t) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = t
    return H


