"""Robust estimation for the coordination calibration: RANSAC over distinct points, MSAC scoring, LMedS noise level."""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from dualarm.coordination.calibration_files import _err
from dualarm.coordination.calibration_fit import _check_spread, _residuals, fit_rigid
from dualarm.coordination.calibration_geometry import MIN_SPREAD_M, distinct_means
from dualarm.coordination.calibration_geometry import kabsch as _kabsch
from dualarm.errors import ConfigError

#: floor of the automatic inlier threshold (m): never reject below 0.1 mm
MIN_THRESHOLD_M = 1e-4
#: the automatic inlier threshold is this many robust noise sigmas (per axis)
THRESHOLD_SIGMAS = 5.0
#: most minimal samples RANSAC draws (all triples are tried when there are fewer)
MAX_RANSAC_SAMPLES = 2000

#: fewer points than this: no outlier rejection (one wrong point cannot be told from the others)
MIN_POINTS_FOR_REJECTION = 5



def _robust_sigma(res: np.ndarray) -> float:
    """Robust per-axis noise sigma (m) of residual vectors (N, 3): 1.4826 * MAD of the components.

    Scaled by sqrt(3N / (3N - 6)) for the 6 fitted parameters (a fit's residuals
    are smaller than the errors); 0 when there is no redundancy (N = 3).
    """
    n = res.shape[0]
    if 3 * n <= 6:
        return 0.0
    e = res.ravel()
    mad = float(np.median(np.abs(e - np.median(e))))
    return 1.4826 * mad * math.sqrt(3 * n / (3 * n - 6))


def _rms_sigma(res: np.ndarray) -> float:
    """Per-axis noise sigma (m) from the RMS of a fit's residual vectors (N, 3), 6 fitted parameters."""
    n = res.shape[0]
    return math.sqrt(float(np.sum(res**2)) / (3 * n - 6)) if 3 * n > 6 else 0.0


def _hypotheses(a, b, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Exact fits to minimal 3-point samples: all triples when there are at most
    MAX_RANSAC_SAMPLES, else that many drawn with ``rng``; near-degenerate triangles skipped."""
    n = a.shape[0]
    if math.comb(n, 3) <= MAX_RANSAC_SAMPLES:
        idx = np.array(list(combinations(range(n), 3)), dtype=int)
    else:
        idx = np.array([rng.choice(n, 3, replace=False) for _ in range(MAX_RANSAC_SAMPLES)], dtype=int)
    A, B = a[idx], b[idx]  # (K, 3, 3)
    # skip (near-)degenerate triangles: the rotation about their line is arbitrary
    area2 = np.linalg.norm(np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0]), axis=1)
    edge2 = np.maximum(np.sum((A[:, 1] - A[:, 0]) ** 2, axis=1), np.sum((A[:, 2] - A[:, 0]) ** 2, axis=1))
    ok = (area2 > MIN_SPREAD_M**2) & (area2 > 1e-6 * edge2)
    if not np.any(ok):
        raise _err("degenerate geometry: no 3 of the points span a triangle; the points are collinear", "points")
    return _kabsch(A[ok], B[ok])


def _best(a, b, R, t, cost) -> tuple[float, np.ndarray]:
    """(cost, squared residual norms) of the hypothesis with the lowest ``cost(r2)`` (r2: (k, N) -> (k,))."""
    n = a.shape[0]
    best_cost, best_r2 = np.inf, None
    chunk = max(1, 2_000_000 // max(n, 1))
    for s in range(0, len(R), chunk):
        r2 = np.sum(_residuals(R[s : s + chunk], t[s : s + chunk], a, b) ** 2, axis=-1)  # (k, N)
        c = cost(r2)
        k = int(np.argmin(c))
        if c[k] < best_cost:
            best_cost, best_r2 = float(c[k]), r2[k]
    return best_cost, best_r2


def _lmeds_sigma(a, b, R, t) -> float:
    """Least-median-of-squares scale: per-axis sigma from the hypothesis with the smallest
    h-th smallest squared residual norm, ``h = N // 2 + 2`` (Rousseeuw's choice for 3-point
    samples: robust to just under half the points being outliers).

    A sample's 3 points fit it exactly, so the h-th value is the (h - 3)-th of the other
    N - 3; it is scaled by that quantile of chi-square(3).  The exact fit through only 3
    points makes the others' residuals larger than the noise, so this tends to
    overestimate sigma -- the refinement in :func:`calibrate` re-estimates it.
    """
    from scipy.stats import chi2

    n = a.shape[0]
    if n <= 3:
        return 0.0
    h = min(n // 2 + 2, n)
    q2, _ = _best(a, b, R, t, lambda r2: np.partition(r2, h - 1, axis=1)[:, h - 1])
    return math.sqrt(q2 / float(chi2.ppf((h - 3.5) / (n - 3), 3)))


def _msac(a, b, R, t, threshold: float) -> np.ndarray:
    """Inlier mask of the hypothesis with the lowest MSAC cost, sum of min(r^2, thr^2)."""
    thr2 = threshold**2
    _, r2 = _best(a, b, R, t, lambda r2: np.minimum(r2, thr2).sum(axis=1))
    return r2 < thr2


def _check_distinct(A: np.ndarray, B: np.ndarray, n_rows: int, radius_m: float) -> None:
    """Raise unless the distinct points (K, 3) determine a rigid fit: 3 or more, not on one line."""
    k = A.shape[0]
    if k < 3:
        raise _err(
            f"only {k} distinct point(s) in {n_rows} rows (rows within {radius_m * 1e3:.3g} mm of each other "
            "in both frames are one point touched again); touch at least 3 points not on one line",
            "points",
        )
    ones = np.ones(k)
    _check_spread(A, ones, "distinct slave-base points")
    _check_spread(B, ones, "distinct master-base points")


def _robust_fit(a, b, labels, radius_m, method, threshold_m, rng, max_iterations):
    """The fit on rows, its outlier rejection on distinct points -> (R, t, kept points mask (K,), threshold, rejected?).

    RANSAC draws its triples from the distinct points (means of their repeats), scores
    and re-selects distinct points, and refits on the rows of the kept ones: a point
    touched 11 times is one vote, and a pair of repeats is never a "triangle".
    """
    A, B, _ = distinct_means(a, b, labels)
    _check_distinct(A, B, a.shape[0], radius_m)
    k = A.shape[0]
    keep = np.ones(k, dtype=bool)
    if not (method == "ransac" and k >= MIN_POINTS_FOR_REJECTION):
        R, t = fit_rigid(a, b)
        return R, t, keep, math.inf, False
    auto = threshold_m is None
    Rh, th = _hypotheses(A, B, rng)
    threshold = max(THRESHOLD_SIGMAS * _lmeds_sigma(A, B, Rh, th), MIN_THRESHOLD_M) if auto else threshold_m
    keep = _msac(A, B, Rh, th, threshold)
    seen = set()
    for it in range(max_iterations + 1):
        if np.count_nonzero(keep) < 3:
            raise _err(
                f"no 3 points agree with one rigid transform within {threshold * 1e3:.3g} mm; "
                "check the point file or raise the outlier threshold",
                "points",
            )
        rows = keep[labels]
        try:
            _check_distinct(A[keep], B[keep], int(np.count_nonzero(rows)), radius_m)
            R, t = fit_rigid(a[rows], b[rows])
        except ConfigError as exc:
            raise _err(f"the points that agree with one rigid transform: {exc}", "points") from None
        if it == max_iterations:
            break  # not converged: keep the last fit and the set it used
        res = _residuals(R, t, A, B)
        if auto:
            # re-estimate the noise from this fit, then re-select with the new threshold
            sigma = max(_robust_sigma(res[keep]), _rms_sigma(res[keep]))
            threshold = max(THRESHOLD_SIGMAS * sigma, MIN_THRESHOLD_M)
        new = np.linalg.norm(res, axis=1) < threshold
        if np.array_equal(new, keep) or new.tobytes() in seen:
            break  # converged (or cycling between sets: keep the current one)
        seen.add(keep.tobytes())
        keep = new
    return R, t, keep, threshold, True


