"""The geometry behind a calibration's uncertainty: distinct points, their spread, the fit's covariance.

A touched point recorded several times (the operator touches it again, or the
controller logs the same pose twice) is one point of the geometry, not several:
its repeats share most of their error (the robot's kinematic error at that pose,
where the tool tip met the feature), so they add rows but not information about
the rotation.  Counting rows as independent points made a fit on 3 points
repeated 11 times claim 0.1 mm where the error was 1.4 mm.  This module groups
the rows into distinct points and computes the uncertainty from those:

* :func:`group_repeats` -- rows within a radius of each other in both frames
  (complete linkage: every pair of a group within the radius) are one point.
* :func:`distinct_means` -- each group's mean in both frames and its row count.
* :func:`principal_spreads` -- RMS spread of a cloud along its principal axes.
* :func:`noise_bound` -- per-axis noise of a distinct point from the residuals
  of the distinct points (3K - 6 degrees of freedom) and its upper confidence
  bound, which is what the uncertainties use: with 3 points there are only 3
  degrees of freedom and the estimate alone is often several times too small.
* :func:`fit_covariance` -- linearised covariance of the fit's (rotation vector,
  translation) from the distinct geometry and that noise level.
* :func:`cluster_bootstrap` -- the spread of refits on distinct points drawn
  with replacement (groups, not rows).
* :func:`kabsch` -- the batched weighted least-squares rigid fit they share
  with :mod:`dualarm.coordination.calibration`.

SI units throughout: metres, radians.
"""

from __future__ import annotations

import math

import numpy as np

#: smallest RMS spread (m) across the second principal axis for a fit to be determined
MIN_SPREAD_M = 1e-6
#: smallest ratio of the second to the first principal spread for a fit to be determined
MIN_SPREAD_RATIO = 1e-9


def kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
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


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of rotation matrices (..., 3, 3); atan2 form, accurate for tiny angles too."""
    s = 0.5 * np.linalg.norm(
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1),
        axis=-1,
    )
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def group_repeats(a: np.ndarray, b: np.ndarray, radius_m: float) -> np.ndarray:
    """Distinct-point label of every row: rows ``i, j`` with ``max(|a_i - a_j|, |b_i - b_j|) <= radius_m``
    for every pair of a group are repeats of one point (complete linkage, so a chain of
    close rows does not grow into one long group).

    ``a``, ``b``: (N, 3) the same rows in the two frames (m).  Returns (N,) int labels
    0..K-1 numbered in order of each group's first row, so N distinct rows get
    labels ``0..N-1`` in row order.  Memory O(N^2): meant for point files of up to a
    few thousand rows.
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import pdist

    n = a.shape[0]
    if n < 2:
        return np.zeros(n, dtype=int)
    d = np.maximum(pdist(a), pdist(b))
    raw = fcluster(linkage(d, method="complete"), t=float(radius_m), criterion="distance")
    _, first, inverse = np.unique(raw, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # group -> rank of its first row
    return order[inverse].astype(int)


def distinct_means(a: np.ndarray, b: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, counts): each group's mean in both frames (K, 3) (m) and its number of rows (K,)."""
    k = int(labels.max()) + 1 if labels.size else 0
    counts = np.bincount(labels, minlength=k).astype(float)
    A = np.zeros((k, 3))
    B = np.zeros((k, 3))
    np.add.at(A, labels, a)
    np.add.at(B, labels, b)
    return A / counts[:, None], B / counts[:, None], counts


def principal_spreads(p: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """RMS spread (m) of the (weighted) cloud ``p`` (N, 3) along its principal axes, largest first."""
    w = np.ones(p.shape[0]) if w is None else np.asarray(w, dtype=float)
    wn = w / w.sum()
    c = (wn[:, None] * p).sum(axis=0)
    return np.linalg.svd(np.sqrt(wn)[:, None] * (p - c), compute_uv=False)


def noise_bound(res: np.ndarray, confidence: float = 0.95) -> tuple[float, float, int]:
    """Per-axis noise of a distinct point from the residual vectors ``res`` (K, 3) of K distinct points
    -> ``(sigma_m, sigma_bound_m, dof)``.

    ``sigma_m = sqrt(sum |res|^2 / dof)`` with ``dof = 3K - 6`` (6 fitted parameters) is
    the usual estimate; ``sigma_bound_m = sigma_m * sqrt(dof / chi2.ppf(1 - confidence, dof))``
    its one-sided upper confidence bound (the noise is at most this with probability
    ``confidence``): x 2.92 for 3 points, x 1.61 for 6, x 1.19 for 20 at 95 %.
    """
    from scipy.stats import chi2

    dof = 3 * res.shape[0] - 6
    if dof <= 0:
        return 0.0, 0.0, 0
    s = math.sqrt(float(np.sum(res**2)) / dof)
    return s, s * math.sqrt(dof / float(chi2.ppf(1.0 - confidence, dof))), dof


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def fit_covariance(R: np.ndarray, A: np.ndarray, weights: np.ndarray, sigma_m: float) -> np.ndarray:
    """Linearised 6x6 covariance of ``(dtheta [rad], dt [m])`` of the weighted least-squares fit
    ``B ~= R A + t`` to K distinct points, each with isotropic per-axis residual noise ``sigma_m``.

    Perturbing the estimate as ``R' = exp([dtheta]x) R``, ``t' = t + dt`` moves the
    prediction of point k by ``J_k (dtheta, dt)``, ``J_k = [-[R A_k]x, I]``.  With the fit's
    weights ``w_k`` (its row counts) the estimate's covariance is the sandwich
    ``sigma^2 N^-1 (sum w_k^2 J_k^T J_k) N^-1``, ``N = sum w_k J_k^T J_k``: the repeats of
    a point weight it but do not shrink its error (equal weights give ``sigma^2 N^-1``).
    Returns an all-infinite matrix when the points do not determine the fit.
    """
    q = A @ R.T
    J = np.concatenate([-_skew(q), np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))], axis=-1)  # (K, 3, 6)
    JtJ = np.swapaxes(J, -1, -2) @ J  # (K, 6, 6)
    w = np.asarray(weights, dtype=float)
    N = np.tensordot(w, JtJ, axes=1)
    M = np.tensordot(w**2, JtJ, axes=1)
    try:
        Ni = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    cov = sigma_m**2 * (Ni @ M @ Ni)
    return 0.5 * (cov + cov.T)


def rms_from_covariance(cov: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation rad): RMS of the error vectors' norms, sqrt of each block's trace."""
    return math.sqrt(max(float(np.trace(cov[3:, 3:])), 0.0)), math.sqrt(max(float(np.trace(cov[:3, :3])), 0.0))


def cluster_bootstrap(
    A: np.ndarray,
    B: np.ndarray,
    counts: np.ndarray,
    R0: np.ndarray,
    t0: np.ndarray,
    n_bootstrap: int,
    rng: np.random.Generator,
) -> tuple[float | None, float | None]:
    """Bootstrap over distinct points -> (translation m, rotation rad) RMS deviation of the refits from
    ``(R0, t0)``; ``(None, None)`` when fewer than 2 resamples determine a fit.

    Each resample draws K of the K distinct points with replacement; a drawn point
    brings all its rows (weight: its row count times the times it was drawn).
    Resamples whose drawn points are collinear are dropped.
    """
    k = A.shape[0]
    if n_bootstrap <= 0 or k < 4:
        return None, None
    idx = rng.integers(0, k, size=(n_bootstrap, k))
    mult = np.zeros((n_bootstrap, k))
    np.add.at(mult, (np.arange(n_bootstrap)[:, None], idx), 1.0)
    w = mult * counts  # (nb, K)
    wn = w / w.sum(axis=1, keepdims=True)
    c = np.einsum("bk,kj->bj", wn, A)
    s = np.linalg.svd(np.sqrt(wn)[..., None] * (A[None] - c[:, None, :]), compute_uv=False)
    ok = (s[:, 1] > MIN_SPREAD_M) & (s[:, 1] > MIN_SPREAD_RATIO * s[:, 0])
    if np.count_nonzero(ok) < 2:
        return None, None
    Ab = np.broadcast_to(A, (int(np.count_nonzero(ok)),) + A.shape)
    Bb = np.broadcast_to(B, Ab.shape)
    R, t = kabsch(Ab, Bb, w[ok])
    dt = np.linalg.norm(t - t0, axis=1)
    ang = rotation_angle(R @ R0.T)
    return float(np.sqrt(np.mean(dt**2))), float(np.sqrt(np.mean(ang**2)))


__all__ = [
    "MIN_SPREAD_M",
    "MIN_SPREAD_RATIO",
    "cluster_bootstrap",
    "distinct_means",
    "fit_covariance",
    "group_repeats",
    "kabsch",
    "noise_bound",
    "principal_spreads",
    "rms_from_covariance",
    "rotation_angle",
]
