"""Coordination calibration: the transform of the paper's eq. (2) from touched points.

The user touches the same physical points with each robot's tool and records
every point twice, once in the master base frame (``p_mb``) and once in the
slave base frame (``p_sb``).  Calibration solves for the rigid transform
``H_mb_sb`` (master base <- slave base) with ``p_mb ~= R p_sb + t``:

* :func:`fit_rigid` -- weighted least squares (Kabsch / Umeyama, SVD with the
  determinant correction, so ``R`` is always a proper rotation).
* :func:`calibrate` -- the robust estimate: repeated touches of one point
  grouped into distinct points, RANSAC on minimal samples of 3 distinct points
  to reject gross outliers (a mis-touched point, a swapped row), a
  least-squares refit on the inliers, per-row residuals, and uncertainties
  from the distinct geometry (:mod:`~dualarm.coordination.calibration_geometry`),
  with warnings when fewer than 6 distinct points or points near a line are used.
* :func:`read_points_csv` / :func:`write_points_csv` -- the point file.
* :func:`simulate_points` -- synthetic points from a known transform.
* :func:`result_to_toml` / :func:`result_to_json` -- the result for a scenario
  file (``[frames.master_base_to_slave_base]``) and for scripts.

The file and output functions live in
:mod:`~dualarm.coordination.calibration_files` and are re-exported here.

Everything is SI (metres, radians) except where a name says otherwise
(``_mm``, ``_deg``).  Errors in the input are :class:`~dualarm.errors.ConfigError`
with a one-line message.

Point file format (CSV, UTF-8, optional BOM): a header row that contains the
six columns ``x_mb,y_mb,z_mb,x_sb,y_sb,z_sb`` (metres) in any order, then one
touched point per row.  Other columns are refused, except the annotation
columns ``label`` and ``note`` (:mod:`dualarm.csvtable`, the one reader of every
CSV file); blank lines and lines whose first cell starts with ``#`` are skipped.
Rows are numbered from 1 for the first data row ("row 4" is the fourth point),
which is row index 3 in the arrays and in :attr:`CalibrationResult.outliers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualarm.coordination.calibration_files import (  # noqa: F401  (_atomic_write_text: for the command line)
    COLUMNS,
    _as_points,
    _atomic_write_text,
    _err,
    points_csv_text,
    read_points_csv,
    result_to_json,
    result_to_toml,
    rpy_zyx,
    write_points_csv,
)
from dualarm.coordination.calibration_fit import (  # noqa: F401
    _check_pair,
    _check_spread,
    _homogeneous,
    _residuals,
    fit_rigid,
)
from dualarm.coordination.calibration_geometry import (
    cluster_bootstrap,
    distinct_means,
    fit_covariance,
    group_repeats,
    noise_bound,
    principal_spreads,
    rms_from_covariance,
)
from dualarm.coordination.calibration_robust import (  # noqa: F401
    MAX_RANSAC_SAMPLES,
    MIN_POINTS_FOR_REJECTION,
    MIN_THRESHOLD_M,
    THRESHOLD_SIGMAS,
    _check_distinct,
    _lmeds_sigma,
    _msac,
    _rms_sigma,
    _robust_fit,
    _robust_sigma,
)
from dualarm.errors import ConfigError

METHODS = ("ransac", "lstsq")



#: rows within this distance (m) of each other in both frames are one point touched again,
#: before the noise is known (the radius then grows with the noise, see :func:`calibrate`)
REPEAT_RADIUS_M = 1e-3
#: the automatic repeat radius is this many per-axis residual sigmas (two touches of one point
#: differ by at most about 6.5 sigma at 1 - 1e-4) ...
REPEAT_SIGMAS = 8.0
#: ... and at most this (m): points further apart are always distinct
MAX_REPEAT_RADIUS_M = 5e-3
#: fewer distinct points than this: a warning (little redundancy, outliers hard to see)
MIN_DISTINCT_POINTS = 6
#: points whose second principal spread is below this fraction of the first lie "near a line"
WELL_SPREAD_RATIO = 0.2
#: confidence of the upper bound on the noise level that the uncertainties use
NOISE_CONFIDENCE = 0.95


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated transform of eq. (2) and how well the points support it.

    ``H_mb_sb``: 4x4 master base <- slave base (m).  ``residuals_m``: residual
    norm ``|p_mb - (R p_sb + t)|`` of every row (outliers included), in data
    row order.  ``inlier_mask``: the rows the final fit used.  ``outliers``:
    0-based indices of the rejected rows.  ``rms_residual_m``: RMS of the
    used rows' residual norms.  ``threshold_m``: the inlier threshold on a
    distinct point's residual norm.  ``noise_std_m``: the robust per-axis noise
    estimate of the used rows' residuals (both point sets' noise combined).
    ``point_ids``: the distinct point of every row (rows within
    ``repeat_radius_m`` of each other in both frames are one point touched
    again), numbered from 0 in order of first appearance.
    ``point_noise_bound_m``: the per-axis noise of a distinct point that the
    uncertainties use, the 95 % upper confidence bound from the distinct
    points' residuals.  ``covariance``: the linearised 6x6 covariance of the
    error ``(rotation vector [rad], translation [m])`` from the distinct
    geometry at that noise level.  ``translation_uncertainty_mm`` and
    ``rotation_uncertainty_deg``: 1-sigma (RMS of the translation error's norm
    and of the rotation error's angle), the larger of the covariance's and of a
    bootstrap over the distinct points (6 or more); ``None`` when the points
    do not determine them.  ``warnings``: one-line notes about the data (too
    few distinct points, points near a line, many outliers, ...).
    """

    H_mb_sb: np.ndarray
    residuals_m: np.ndarray
    inlier_mask: np.ndarray
    outliers: tuple[int, ...]
    rms_residual_m: float
    threshold_m: float
    noise_std_m: float
    translation_uncertainty_mm: float | None
    rotation_uncertainty_deg: float | None
    method: str = "ransac"
    n_bootstrap: int = 0
    warnings: tuple[str, ...] = ()
    point_ids: np.ndarray | None = None
    repeat_radius_m: float = 0.0
    point_noise_bound_m: float = 0.0
    covariance: np.ndarray | None = None

    @property
    def rotation(self) -> np.ndarray:
        return self.H_mb_sb[:3, :3]

    @property
    def translation_m(self) -> np.ndarray:
        return self.H_mb_sb[:3, 3]

    @property
    def n_points(self) -> int:
        """Number of rows (touched points, repeats included)."""
        return int(self.residuals_m.shape[0])

    @property
    def n_inliers(self) -> int:
        """Number of rows the fit used."""
        return int(np.count_nonzero(self.inlier_mask))

    @property
    def n_distinct(self) -> int:
        """Number of distinct points among the rows the fit used."""
        if self.point_ids is None:
            return self.n_inliers
        return int(np.unique(self.point_ids[self.inlier_mask]).size)


def calibrate(
    p_sb,
    p_mb,
    *,
    outlier_threshold_m: float | None = None,
    method: str = "ransac",
    n_bootstrap: int = 200,
    seed: int = 0,
    max_iterations: int = 20,
    repeat_radius_m: float | None = None,
) -> CalibrationResult:
    """Robust estimate of ``H_mb_sb`` (master base <- slave base) from point pairs.

    Repeats first: rows within ``repeat_radius_m`` of each other in both frames
    (every pair of a group) are one distinct point touched again.  By default
    the radius is 1 mm, widened after a first fit to 8 residual sigmas (at
    most 5 mm) when the noise is larger.  Outlier rejection, the noise level
    and the uncertainties work on distinct points; the least-squares fit uses
    every row of the kept points.

    ``method="ransac"`` (default): exact fits to minimal samples of 3 distinct
    points (all triples when there are at most 2000, else 2000 drawn with
    ``seed``) are the hypotheses.  The inlier threshold on a distinct point's
    residual norm is ``outlier_threshold_m`` or, by default,
    ``max(5 sigma, 0.1 mm)`` with sigma the per-axis noise of the residuals,
    first estimated robustly from the least-median-of-squares hypothesis
    (which tolerates up to half the points being outliers; the MAD of a
    least-squares fit's residuals does not: the outliers drag that fit and
    inflate every residual, and with 8 gross outliers in 20 points half the
    calibrations failed).  RANSAC keeps the hypothesis with the lowest MSAC
    cost (sum of min(r^2, thr^2)); then the fit is refined by least squares on
    its inliers and the inliers re-selected until the set no longer changes,
    each time (automatic threshold) with sigma re-estimated from the inliers'
    residuals as the larger of 1.4826 * MAD of the components and their RMS
    (the MAD alone is inefficient: with 20 points it underestimates sigma by
    30 % often enough to reject good points).  ``method="lstsq"``, or fewer
    than 5 distinct points (too few to tell which one is wrong): one
    least-squares fit on all rows, nothing rejected.

    Uncertainties come from the K distinct points used, never from the row
    count: the noise of a distinct point is estimated from their residuals
    (3K - 6 degrees of freedom) and taken at its 95 % upper confidence bound
    (x 2.92 for 3 points, x 1.19 for 20), the linearised covariance of the fit
    follows from the distinct geometry (repeats weight a point but do not
    shrink its error), and with 6 or more distinct points ``n_bootstrap``
    refits on distinct points resampled with replacement (``seed``) give a
    second estimate; the larger is reported.  Deterministic for a given seed.
    Raises ConfigError when fewer than 3 distinct points, or distinct points on
    one line, remain.
    """
    a, b = _check_pair(p_sb, p_mb)
    if method not in METHODS:
        raise _err(f"method: must be one of {', '.join(METHODS)}, got {method!r}", "method")
    thr = None
    if outlier_threshold_m is not None:
        thr = float(outlier_threshold_m)
        if not math.isfinite(thr) or thr <= 0:
            raise _err(f"outlier_threshold_m: must be a positive number of metres, got {outlier_threshold_m}", "outlier_threshold_m")
    if repeat_radius_m is not None:
        try:
            rr = float(repeat_radius_m)
        except (TypeError, ValueError):
            rr = math.nan
        if isinstance(repeat_radius_m, bool) or not math.isfinite(rr) or rr < 0:
            raise _err(f"repeat_radius_m: must be a non-negative number of metres, got {repeat_radius_m!r}", "repeat_radius_m")
    if isinstance(n_bootstrap, bool) or int(n_bootstrap) != n_bootstrap or n_bootstrap < 0:
        raise _err(f"n_bootstrap: must be a non-negative integer, got {n_bootstrap}", "n_bootstrap")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise _err(f"seed: must be a non-negative integer, got {seed}", "seed")
    rng = np.random.default_rng(int(seed))
    n = a.shape[0]
    fit_rigid(a, b)  # rejects degenerate geometry of the whole set
    radius = REPEAT_RADIUS_M if repeat_radius_m is None else float(repeat_radius_m)
    labels = group_repeats(a, b, radius)
    R, t, keep, threshold, reject = _robust_fit(a, b, labels, radius, method, thr, rng, max_iterations)
    res = _residuals(R, t, a, b)
    mask = keep[labels]
    sigma = max(_robust_sigma(res[mask]), _rms_sigma(res[mask]))
    if repeat_radius_m is None:
        # repeats scatter with the noise: widen the radius to the noise found, refit if that merges rows
        wider = min(max(REPEAT_SIGMAS * sigma, REPEAT_RADIUS_M), MAX_REPEAT_RADIUS_M)
        if wider > radius:
            labels2 = group_repeats(a, b, wider)
            if labels2.max() == labels.max():
                radius = wider  # the same points at the wider radius
            else:
                try:
                    R, t, keep, threshold, reject = _robust_fit(a, b, labels2, wider, method, thr, rng, max_iterations)
                except ConfigError:
                    pass  # the wider radius leaves too little: keep the first grouping
                else:
                    labels, radius = labels2, wider
                    res = _residuals(R, t, a, b)
                    mask = keep[labels]
                    sigma = max(_robust_sigma(res[mask]), _rms_sigma(res[mask]))

    r = np.linalg.norm(res, axis=1)
    rms = float(np.sqrt(np.mean(r[mask] ** 2)))
    outliers = tuple(int(i) for i in np.flatnonzero(~mask))
    n_in = int(np.count_nonzero(mask))

    # uncertainties from the distinct points used
    A, B, counts = distinct_means(a, b, labels)
    A, B, counts = A[keep], B[keep], counts[keep]
    k = A.shape[0]
    _, sigma_point, _ = noise_bound(_residuals(R, t, A, B), NOISE_CONFIDENCE)
    cov = fit_covariance(R, A, counts, sigma_point)
    tu = ru = None
    if np.all(np.isfinite(cov)):
        t_m, r_rad = rms_from_covariance(cov)
        if k >= MIN_DISTINCT_POINTS:
            tb, rb = cluster_bootstrap(A, B, counts, R, t, int(n_bootstrap), rng)
            t_m, r_rad = max(t_m, tb or 0.0), max(r_rad, rb or 0.0)
        tu, ru = t_m * 1e3, math.degrees(r_rad)

    warnings = []
    if k < MIN_DISTINCT_POINTS:
        why = (
            f"too few to detect outliers (need {MIN_POINTS_FOR_REJECTION}) and the fit has little redundancy"
            if method == "ransac" and not reject
            else "the fit has little redundancy"
        )
        warnings.append(
            f"only {k} distinct points used ({n_in} rows; repeated touches of a point count once): {why}; "
            f"touch at least {MIN_DISTINCT_POINTS} distinct, well-spread points"
        )
    s = principal_spreads(A)
    if s[1] < WELL_SPREAD_RATIO * s[0]:
        warnings.append(
            f"the {k} distinct points lie near a line (RMS spread {s[0] * 1e3:.0f} mm along it, {s[1] * 1e3:.1f} mm "
            "across): the rotation about that line is poorly determined; spread the points in two directions"
        )
    if len(outliers) * 3 > n:
        warnings.append(f"{len(outliers)} of {n} rows rejected as outliers: check the point file (swapped rows, units)")
    if tu is None:
        warnings.append("uncertainties not computed: the distinct points do not determine them")

    H = _homogeneous(R, t)
    for arr in (H, r, mask, labels, cov):
        arr.flags.writeable = False
    return CalibrationResult(
        H_mb_sb=H,
        residuals_m=r,
        inlier_mask=mask,
        outliers=outliers,
        rms_residual_m=rms,
        threshold_m=float(threshold),
        noise_std_m=float(sigma),
        translation_uncertainty_mm=tu,
        rotation_uncertainty_deg=ru,
        method=method,
        n_bootstrap=int(n_bootstrap),
        warnings=tuple(warnings),
        point_ids=labels,
        repeat_radius_m=float(radius),
        point_noise_bound_m=float(sigma_point),
        covariance=cov,
    )


# ------------------------------------------------------------------ simulation
def simulate_points(
    H_mb_sb,
    n_points: int = 20,
    noise_std_m: float = 0.0002,
    n_outliers: int = 0,
    outlier_size_m: float = 0.02,
    workspace_m: float = 0.5,
    seed: int = 0,
    *,
    centre_sb_m=(0.6, 0.0, 0.3),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic touched points from a known ``H_mb_sb`` -> ``(p_mb, p_sb, outlier_rows)``.

    The true points are spread over a cube of edge ``workspace_m`` centred at
    ``centre_sb_m`` in the slave base frame (Latin hypercube: every axis evenly
    covered), mapped to the master base by ``H_mb_sb``; both sets then get
    independent Gaussian noise of ``noise_std_m`` per axis.  ``n_outliers``
    rows (0-based indices returned sorted) get a gross error of length
    ``outlier_size_m`` in a random direction added to ``p_mb``.
    """
    from dualarm.coordination.frames import is_rigid

    H = np.asarray(H_mb_sb, dtype=float)
    if H.shape != (4, 4) or not is_rigid(H, tol=1e-6):
        raise _err("H_mb_sb: must be a 4x4 rigid transform", "H_mb_sb")
    n_points, n_outliers = int(n_points), int(n_outliers)
    if n_points < 3:
        raise _err(f"n_points: need at least 3, got {n_points}", "n_points")
    if not 0 <= n_outliers <= n_points - 3:
        raise _err(f"n_outliers: must be between 0 and n_points - 3 = {n_points - 3}, got {n_outliers}", "n_outliers")
    for name, v in (("noise_std_m", noise_std_m), ("outlier_size_m", outlier_size_m)):
        if not math.isfinite(v) or v < 0:
            raise _err(f"{name}: must be a non-negative number, got {v}", name)
    if not math.isfinite(workspace_m) or workspace_m <= 0:
        raise _err(f"workspace_m: must be positive, got {workspace_m}", "workspace_m")
    rng = np.random.default_rng(int(seed))
    # Latin hypercube in [0, 1)^3: one point per slab along each axis
    u = (np.stack([rng.permutation(n_points) for _ in range(3)], axis=1) + rng.random((n_points, 3))) / n_points
    p_sb_true = np.asarray(centre_sb_m, dtype=float) + (u - 0.5) * workspace_m
    p_mb_true = p_sb_true @ H[:3, :3].T + H[:3, 3]
    p_sb = p_sb_true + rng.normal(0.0, noise_std_m, p_sb_true.shape) if noise_std_m > 0 else p_sb_true.copy()
    p_mb = p_mb_true + rng.normal(0.0, noise_std_m, p_mb_true.shape) if noise_std_m > 0 else p_mb_true.copy()
    rows = np.sort(rng.choice(n_points, n_outliers, replace=False)) if n_outliers else np.zeros(0, dtype=int)
    if n_outliers:
        d = rng.normal(size=(n_outliers, 3))
        p_mb[rows] += outlier_size_m * d / np.linalg.norm(d, axis=1, keepdims=True)
    return p_mb, p_sb, rows.astype(int)


__all__ = [
    "COLUMNS",
    "CalibrationResult",
    "calibrate",
    "fit_rigid",
    "points_csv_text",
    "read_points_csv",
    "result_to_json",
    "result_to_toml",
    "rpy_zyx",
    "simulate_points",
    "write_points_csv",
]
