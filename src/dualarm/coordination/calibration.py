"""Coordination calibration: the transform of the paper's eq. (2) from touched points.

The user touches the same physical points with each robot's tool and records
every point twice, once in the master base frame (``p_mb``) and once in the
slave base frame (``p_sb``).  Calibration solves for the rigid transform
``H_mb_sb`` (master base <- slave base) with ``p_mb ~= R p_sb + t``:

* :func:`fit_rigid` -- weighted least squares (Kabsch / Umeyama, SVD with the
  determinant correction, so ``R`` is always a proper rotation).
* :func:`calibrate` -- the robust estimate: RANSAC on minimal 3-point samples
  to reject gross outliers (a mis-touched point, a swapped row), a least-squares
  refit on the inliers, per-point residuals and bootstrap uncertainties.
* :func:`read_points_csv` / :func:`write_points_csv` -- the point file.
* :func:`simulate_points` -- synthetic points from a known transform.
* :func:`result_to_toml` / :func:`result_to_json` -- the result for a scenario
  file (``[frames.master_base_to_slave_base]``) and for scripts.

Everything is SI (metres, radians) except where a name says otherwise
(``_mm``, ``_deg``).  Errors in the input are :class:`~dualarm.errors.ConfigError`
with a one-line message.

Point file format (CSV, UTF-8, optional BOM): a header row that contains the
six columns ``x_mb,y_mb,z_mb,x_sb,y_sb,z_sb`` (metres) in any order, then one
touched point per row.  Extra columns (a point label, a note) are allowed and
ignored; blank lines and lines whose first cell starts with ``#`` are skipped.
Rows are numbered from 1 for the first data row ("row 4" is the fourth point),
which is row index 3 in the arrays and in :attr:`CalibrationResult.outliers`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from dualarm.errors import ConfigError

#: the columns a point file must contain (metres)
COLUMNS = ("x_mb", "y_mb", "z_mb", "x_sb", "y_sb", "z_sb")

#: smallest allowed RMS spread (m) of the points across their second principal axis
MIN_SPREAD_M = 1e-6
#: smallest allowed ratio of the second to the first principal spread
MIN_SPREAD_RATIO = 1e-9
#: floor of the automatic inlier threshold (m): never reject below 0.1 mm
MIN_THRESHOLD_M = 1e-4
#: the automatic inlier threshold is this many robust noise sigmas (per axis)
THRESHOLD_SIGMAS = 5.0
#: most minimal samples RANSAC draws (all triples are tried when there are fewer)
MAX_RANSAC_SAMPLES = 2000

#: fewer points than this: no outlier rejection (one wrong point cannot be told from the others)
MIN_POINTS_FOR_REJECTION = 5

METHODS = ("ransac", "lstsq")


def _err(message: str, field: str | None = None) -> ConfigError:
    return ConfigError(message, field, prefix=False)


# ------------------------------------------------------------------ fitting
def _as_points(p, name: str) -> np.ndarray:
    try:
        a = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise _err(f"{name}: not an array of numbers", name) from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise _err(f"{name}: expected an (N, 3) array of points, got shape {a.shape}", name)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise _err(f"{name}: point {i} ({'xyz'[j]}) is not finite ({a[i, j]})", name)
    return a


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


def _kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Batched weighted Kabsch: a, b of shape (..., N, 3) -> R (..., 3, 3), t (..., 3) with b ~= R a + t."""
    if w is None:
        ca, cb = a.mean(axis=-2), b.mean(axis=-2)
        M = np.swapaxes(a - ca[..., None, :], -1, -2) @ (b - cb[..., None, :])
    else:
        wn = w / w.sum(axis=-1, keepdims=True)
        ca = (wn[..., None] * a).sum(axis=-2)
        cb = (wn[..., None] * b).sum(axis=-2)
        M = np.swapaxes(wn[..., None] * (a - ca[..., None, :]), -1, -2) @ (b - cb[..., None, :])
    U, _, Vt = np.linalg.svd(M)
    V = np.swapaxes(Vt, -1, -2)
    d = np.sign(np.linalg.det(V @ np.swapaxes(U, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(M.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R = V @ D @ np.swapaxes(U, -1, -2)
    t = cb - (R @ ca[..., None])[..., 0]
    return R, t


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


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated transform of eq. (2) and how well the points support it.

    ``H_mb_sb``: 4x4 master base <- slave base (m).  ``residuals_m``: residual
    norm ``|p_mb - (R p_sb + t)|`` of every point (outliers included), in data
    row order.  ``inlier_mask``: the points the final fit used.  ``outliers``:
    0-based row indices of the rejected points.  ``rms_residual_m``: RMS of the
    inliers' residual norms.  ``threshold_m``: the inlier threshold on the
    residual norm.  ``noise_std_m``: the robust per-axis noise estimate of the
    residuals (both point sets' noise combined).  ``translation_uncertainty_mm``
    and ``rotation_uncertainty_deg``: bootstrap 1-sigma (RMS over the resampled
    fits of the translation deviation's norm and of the rotation angle between
    the resampled and the nominal rotation); ``None`` when not computed (no
    bootstrap requested, or 3 inliers only).  ``warnings``: one-line notes about
    the data (too few points, many outliers, ...).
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

    @property
    def rotation(self) -> np.ndarray:
        return self.H_mb_sb[:3, :3]

    @property
    def translation_m(self) -> np.ndarray:
        return self.H_mb_sb[:3, 3]

    @property
    def n_points(self) -> int:
        return int(self.residuals_m.shape[0])

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier_mask))


def _rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of rotation matrices (..., 3, 3); atan2 form, accurate for tiny angles too."""
    s = 0.5 * np.linalg.norm(
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1),
        axis=-1,
    )
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def _bootstrap(a, b, n_bootstrap: int, R0, t0, rng) -> tuple[float | None, float | None]:
    n = a.shape[0]
    if n_bootstrap <= 0 or n < 4:
        return None, None
    idx = rng.integers(0, n, size=(n_bootstrap, n))
    A, B = a[idx], b[idx]  # (nb, n, 3)
    # drop degenerate resamples (too few distinct points to fix the rotation)
    C = A - A.mean(axis=1, keepdims=True)
    s = np.linalg.svd(C / math.sqrt(n), compute_uv=False)
    ok = (s[:, 1] > MIN_SPREAD_M) & (s[:, 1] > MIN_SPREAD_RATIO * s[:, 0])
    if np.count_nonzero(ok) < 2:
        return None, None
    R, t = _kabsch(A[ok], B[ok])
    dt = np.linalg.norm(t - t0, axis=1)
    ang = _rotation_angle(R @ R0.T)
    return float(np.sqrt(np.mean(dt**2)) * 1e3), float(np.degrees(np.sqrt(np.mean(ang**2))))


def calibrate(
    p_sb,
    p_mb,
    *,
    outlier_threshold_m: float | None = None,
    method: str = "ransac",
    n_bootstrap: int = 200,
    seed: int = 0,
    max_iterations: int = 20,
) -> CalibrationResult:
    """Robust estimate of ``H_mb_sb`` (master base <- slave base) from point pairs.

    ``method="ransac"`` (default): exact fits to minimal 3-point samples (all
    triples when there are at most 2000, else 2000 drawn with ``seed``) are the
    hypotheses.  The inlier threshold on a point's residual norm is
    ``outlier_threshold_m`` or, by default, ``max(5 sigma, 0.1 mm)`` with sigma
    the per-axis noise of the residuals, first estimated robustly from the
    least-median-of-squares hypothesis (which tolerates up to half the points
    being outliers; the MAD of a least-squares fit's residuals does not: the
    outliers drag that fit and inflate every residual, and with 8 gross
    outliers in 20 points half the calibrations failed).  RANSAC keeps the
    hypothesis with the lowest MSAC cost (sum of min(r^2, thr^2)); then the
    fit is refined by least squares on its inliers and the inliers re-selected
    until the set no longer changes, each time (automatic threshold) with sigma
    re-estimated from the inliers' residuals as the larger of 1.4826 * MAD of
    the components and their RMS (the MAD alone is inefficient: with 20 points
    it underestimates sigma by 30 % often enough to reject good points).
    ``method="lstsq"``, or fewer than 5 points (too few to tell which one is
    wrong): one least-squares fit on all points, nothing rejected.

    Uncertainties: ``n_bootstrap`` least-squares refits on inliers resampled
    with replacement (``seed``); 0 skips them.  Deterministic for a given seed.
    """
    a, b = _check_pair(p_sb, p_mb)
    if method not in METHODS:
        raise _err(f"method: must be one of {', '.join(METHODS)}, got {method!r}", "method")
    if outlier_threshold_m is not None:
        thr = float(outlier_threshold_m)
        if not math.isfinite(thr) or thr <= 0:
            raise _err(f"outlier_threshold_m: must be a positive number of metres, got {outlier_threshold_m}", "outlier_threshold_m")
    if isinstance(n_bootstrap, bool) or int(n_bootstrap) != n_bootstrap or n_bootstrap < 0:
        raise _err(f"n_bootstrap: must be a non-negative integer, got {n_bootstrap}", "n_bootstrap")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise _err(f"seed: must be a non-negative integer, got {seed}", "seed")
    rng = np.random.default_rng(int(seed))
    n = a.shape[0]
    R, t = fit_rigid(a, b)  # also rejects degenerate geometry of the whole set
    auto = outlier_threshold_m is None
    mask = np.ones(n, dtype=bool)

    reject = method == "ransac" and n >= MIN_POINTS_FOR_REJECTION
    if reject:
        Rh, th = _hypotheses(a, b, rng)
        if auto:
            sigma = _lmeds_sigma(a, b, Rh, th)
            threshold = max(THRESHOLD_SIGMAS * sigma, MIN_THRESHOLD_M)
        else:
            threshold = thr
        mask = _msac(a, b, Rh, th, threshold)
        seen = set()
        for it in range(max_iterations + 1):
            if np.count_nonzero(mask) < 3:
                raise _err(
                    f"no 3 points agree with one rigid transform within {threshold * 1e3:.3g} mm; "
                    "check the point file or raise the outlier threshold",
                    "points",
                )
            try:
                R, t = fit_rigid(a[mask], b[mask])
            except ConfigError as exc:
                raise _err(f"the points that agree with one rigid transform: {exc}", "points") from None
            if it == max_iterations:
                break  # not converged: keep the last fit and the set it used
            res = _residuals(R, t, a, b)
            new = np.linalg.norm(res, axis=1) < threshold
            if auto:
                # re-estimate the noise from this fit, then re-select with the new threshold
                sigma = max(_robust_sigma(res[mask]), _rms_sigma(res[mask]))
                threshold = max(THRESHOLD_SIGMAS * sigma, MIN_THRESHOLD_M)
                new = np.linalg.norm(res, axis=1) < threshold
            if np.array_equal(new, mask) or new.tobytes() in seen:
                break  # converged (or cycling between sets: keep the current one)
            seen.add(mask.tobytes())
            mask = new
    else:
        threshold = math.inf

    res = _residuals(R, t, a, b)
    r = np.linalg.norm(res, axis=1)
    sigma = max(_robust_sigma(res[mask]), _rms_sigma(res[mask]))
    rms = float(np.sqrt(np.mean(r[mask] ** 2)))
    tu, ru = _bootstrap(a[mask], b[mask], int(n_bootstrap), R, t, rng)
    outliers = tuple(int(i) for i in np.flatnonzero(~mask))
    n_in = int(np.count_nonzero(mask))

    warnings = []
    if method == "ransac" and not reject:
        warnings.append(
            f"only {n} points: too few to detect outliers (need {MIN_POINTS_FOR_REJECTION}), all are used; touch at least 6"
        )
    if n_in < 6:
        warnings.append(f"only {n_in} points used: the fit has little redundancy and the uncertainties are unreliable")
    if len(outliers) * 3 > n:
        warnings.append(f"{len(outliers)} of {n} points rejected as outliers: check the point file (swapped rows, units)")
    if n_bootstrap > 0 and tu is None:
        warnings.append("uncertainties not computed: too few distinct inliers to resample")

    H = _homogeneous(R, t)
    for arr in (H, r, mask):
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
    )


# ------------------------------------------------------------------ files
def _atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same directory and os.replace."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise _err(f"{path}: cannot write ({exc.strerror or exc})", "out") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise _err(f"{path}: cannot write ({exc.strerror or exc})", "out") from None
        raise


def read_points_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a point file (see the module docstring) -> ``(p_mb, p_sb)``, each (N, 3) in metres.

    Extra columns are ignored.  Raises ConfigError with a one-line message naming
    the file, the data row (1-based, with its line number) and the column for:
    a missing file, an empty file, a missing or duplicated column, a missing or
    non-numeric value, NaN or infinity, a row with more values than the header,
    and fewer than 3 points.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise _err(f"{p}: no such file", "points") from None
    except IsADirectoryError:
        raise _err(f"{p}: is a directory, not a CSV file", "points") from None
    except UnicodeDecodeError:
        raise _err(f"{p}: not a UTF-8 text file", "points") from None
    except OSError as exc:
        raise _err(f"{p}: cannot read ({exc.strerror or exc})", "points") from None
    lines = []  # (line number where the row starts, cells) of the non-blank, non-comment rows
    reader = csv.reader(io.StringIO(text))
    start = 1
    try:
        for row in reader:
            if any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
                lines.append((start, row))
            start = reader.line_num + 1
    except csv.Error as exc:
        raise _err(f"{p}: line {reader.line_num}: not valid CSV ({exc})", "points") from None
    if not lines:
        raise _err(f"{p}: empty file (expected a header with the columns {','.join(COLUMNS)})", "points")
    header_line, header = lines[0]
    names = [h.strip() for h in header]
    for c in COLUMNS:
        if c not in names:
            raise _err(
                f"{p}: missing column {c} (the header must contain {','.join(COLUMNS)}; found {','.join(names)})",
                c,
            )
    col = {}
    for c in COLUMNS:
        where = [j for j, h in enumerate(names) if h == c]
        if len(where) > 1:
            raise _err(f"{p}: column {c} appears {len(where)} times in the header", c)
        col[c] = where[0]
    data = np.empty((len(lines) - 1, 6))
    for k, (line, row) in enumerate(lines[1:]):
        where = f"{p}: row {k + 1} (line {line})"
        if len(row) > len(names):
            raise _err(f"{where}: {len(row)} values but the header has {len(names)} columns", "points")
        for j, c in enumerate(COLUMNS):
            i = col[c]
            cell = row[i].strip() if i < len(row) else ""
            if not cell:
                raise _err(f"{where}, column {c}: missing value", c)
            try:
                v = float(cell)
            except ValueError:
                raise _err(f"{where}, column {c}: {cell!r} is not a number", c) from None
            if not math.isfinite(v):
                raise _err(f"{where}, column {c}: {cell!r} is not a finite number", c)
            data[k, j] = v
    if data.shape[0] < 3:
        raise _err(f"{p}: {data.shape[0]} point(s), need at least 3 (not on one line)", "points")
    return data[:, :3].copy(), data[:, 3:].copy()


def points_csv_text(p_mb, p_sb) -> str:
    """The CSV text of a point file (full float precision, round-trips exactly)."""
    b = _as_points(p_mb, "p_mb")
    a = _as_points(p_sb, "p_sb")
    if a.shape != b.shape:
        raise _err(f"p_sb and p_mb must have the same shape, got {a.shape} and {b.shape}", "p_mb")
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(COLUMNS)
    for pm, ps in zip(b, a, strict=True):
        w.writerow([repr(float(v)) for v in (*pm, *ps)])
    return out.getvalue()


def write_points_csv(path, p_mb, p_sb) -> None:
    """Write a point file readable by :func:`read_points_csv` (atomically: temp file + os.replace)."""
    _atomic_write_text(path, points_csv_text(p_mb, p_sb))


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


# ------------------------------------------------------------------ output
def rpy_zyx(R) -> np.ndarray:
    """Roll, pitch, yaw (rad) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, the convention of
    :func:`dualarm.coordination.frames.transform`, accurate up to and at gimbal lock.

    Pitch comes from atan2 (not asin, which loses half the digits near +-90 deg),
    yaw from the first column, and roll from what is left, ``Ry(p)^T Rz(y)^T R``,
    so ``transform(0, rpy_zyx(R))`` reproduces R to rounding even where yaw and
    roll are not separately determined (there roll absorbs yaw's error).
    """
    R = np.asarray(R, dtype=float)[:3, :3]
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    yaw = math.atan2(R[1, 0], R[0, 0])
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    M = Ry.T @ Rz.T @ R  # ~ Rx(roll)
    roll = math.atan2(M[2, 1] - M[1, 2], M[1, 1] + M[2, 2])
    return np.array([roll, pitch, yaw])


def _rpy_deg(H) -> np.ndarray:
    return np.degrees(rpy_zyx(H))


def _fmt(v: float) -> str:
    """A float for TOML: shortest repr that round-trips, no '-0.0'."""
    v = float(v)
    return repr(0.0 if v == 0 else v)


def result_to_toml(result: CalibrationResult) -> str:
    """A TOML fragment for a scenario: the ``[frames.master_base_to_slave_base]`` table.

    ``xyz_m`` is the translation (m), ``rpy_deg`` roll, pitch, yaw (deg) in the
    convention of :func:`dualarm.coordination.frames.transform`
    (``Rz(yaw) Ry(pitch) Rx(roll)``), so
    ``transform(xyz_m, radians(rpy_deg)) == H_mb_sb``.  Paste it into a scenario
    in place of its ``master_base_to_slave_base`` (or start the fragment's file
    with ``extends = "paper"`` to use it as a scenario of its own).
    """
    xyz = result.translation_m
    ang = _rpy_deg(result.H_mb_sb)
    tu, ru = result.translation_uncertainty_mm, result.rotation_uncertainty_deg
    unc = (
        f"# bootstrap 1-sigma: translation {tu:.3g} mm, rotation {ru:.3g} deg\n"
        if tu is not None and ru is not None
        else "# uncertainties not computed\n"
    )
    out = "" if not result.outliers else (
        f"# outliers rejected (data rows, 1-based): {', '.join(str(i + 1) for i in result.outliers)}\n"
    )
    return (
        "# Coordination calibration (dualarm calibrate): master base <- slave base, eq. (2).\n"
        f"# {result.n_inliers} of {result.n_points} points used, RMS residual {result.rms_residual_m * 1e3:.3g} mm\n"
        + out
        + unc
        + "[frames.master_base_to_slave_base]\n"
        + f"xyz_m = [{', '.join(_fmt(v) for v in xyz)}]\n"
        + f"rpy_deg = [{', '.join(_fmt(v) for v in ang)}]\n"
    )


def result_to_json(result: CalibrationResult) -> dict:
    """The result as a JSON-ready dict (lists and floats; SI units unless a key says otherwise).

    Keys: ``rotation`` (3x3), ``translation_m``, ``rpy_deg``, ``H_mb_sb`` (4x4),
    ``rms_residual_m``, ``residuals_m`` (every point, row order), ``outliers``
    (0-based row indices), ``inliers`` (count), ``points`` (count),
    ``threshold_m``, ``noise_std_m``, ``translation_uncertainty_mm``,
    ``rotation_uncertainty_deg`` (null when not computed), ``method``,
    ``n_bootstrap``, ``warnings``.
    """
    return {
        "rotation": [[float(v) for v in row] for row in result.rotation],
        "translation_m": [float(v) for v in result.translation_m],
        "rpy_deg": [float(v) for v in _rpy_deg(result.H_mb_sb)],
        "H_mb_sb": [[float(v) for v in row] for row in result.H_mb_sb],
        "rms_residual_m": float(result.rms_residual_m),
        "residuals_m": [float(v) for v in result.residuals_m],
        "outliers": [int(i) for i in result.outliers],
        "inliers": result.n_inliers,
        "points": result.n_points,
        "threshold_m": float(result.threshold_m) if math.isfinite(result.threshold_m) else None,
        "noise_std_m": float(result.noise_std_m),
        "translation_uncertainty_mm": result.translation_uncertainty_mm,
        "rotation_uncertainty_deg": result.rotation_uncertainty_deg,
        "method": result.method,
        "n_bootstrap": result.n_bootstrap,
        "warnings": list(result.warnings),
    }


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
