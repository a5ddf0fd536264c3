"""Calibration that does not overstate itself: repeated touches, few points, points near a line.

The uncertainty a calibration reports must describe its real error.  Three
cases, each with a known transform and seeded noise:

* **3 distinct points, each recorded 11 times.**  A point's touch error
  (0.2 mm per axis, both frames) is drawn once and shared by its repeats,
  which add only a 0.02 mm jitter: repeats do not average the error away.
  Counting rows, the fit used to report "33 of 33 used" and ~0.1 mm while the
  error was ~1.4 mm, and in most seeds RANSAC threw away a whole point and
  returned a transform off by up to a metre, without a warning.  Now the rows
  are grouped into 3 points, and the uncertainty follows from those: a 3-point
  fit has 3 residual degrees of freedom, so the noise is taken at its 95 %
  upper confidence bound (x 2.92).  For a 1-sigma figure "never smaller than
  the error" can only hold statistically: the error's norm exceeds it with
  probability ~ P(F(3, 3) > 2.92^2) ~ 6 %; measured over 300 seeds: covered
  in 91 % (translation and rotation).  The tests require 80 % of 40 seeds
  (binomial: a correct implementation falls below in ~1 % of seed sets) and
  never less than a third of the error.
* **The same with independent noise on every repeat** (0.2 mm): the repeats do
  average, and the estimate of the distinct points' noise sees that (covered in
  94 % / 93 % of 300 seeds).
* **12 points near a line** (0.5 m long, ~5 mm across): the rotation about the
  line is poorly determined.  A warning must say so, the covariance's weakest
  rotation axis must be that line, and the rotation uncertainty must cover the
  error as a 1-sigma of a (mostly one-dimensional) Gaussian does: the factor
  1.28 of the 30-dof noise bound makes that P(|z| < 1.28) ~ 80 % (measured 80 %
  over 300 seeds); the tests require 65 % of 40 seeds (~1 % false alarm) and
  an error never beyond 3.5 times the uncertainty.

And the good case stays honest: 20 distinct, well-spread points with 0.2 mm
noise report 1.19 times the theoretical 1-sigma on average (the noise's upper
bound at 54 dof; lowest 0.996 x over 100 seeds) and not inflated beyond that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from dualarm.coordination.calibration import calibrate, fit_rigid, simulate_points
from dualarm.coordination.calibration_geometry import (
    cluster_bootstrap,
    distinct_means,
    fit_covariance,
    group_repeats,
    kabsch,
    noise_bound,
    principal_spreads,
)
from dualarm.coordination.frames import transform
from dualarm.errors import ConfigError

SIGMA = 0.0002  # 0.2 mm per axis
H = transform((1.2, -0.3, 0.02), np.radians((1.5, -2.0, 177.0)))
SEEDS = range(40)


# ----------------------------------------------------------------- helpers
def errors(res, H_true=H) -> tuple[float, float]:
    """(translation error mm, rotation error deg) of a calibration against the truth."""
    dt = float(np.linalg.norm(res.H_mb_sb[:3, 3] - H_true[:3, 3])) * 1e3
    dr = math.degrees(Rotation.from_matrix(res.H_mb_sb[:3, :3] @ H_true[:3, :3].T).magnitude())
    return dt, dr


def repeated_points(seed, k=3, m=11, point_sigma=SIGMA, repeat_sigma=2e-5):
    """k well-spread points, each recorded m times: a touch error drawn once per point (point_sigma),
    plus a jitter per row (repeat_sigma), in both frames -> (p_sb, p_mb, true point of every row)."""
    rng = np.random.default_rng(1000 + seed)
    p_mb0, p_sb0, _ = simulate_points(H, k, 0.0, seed=seed)
    pm = np.repeat(p_mb0 + rng.normal(0, point_sigma, p_mb0.shape), m, 0) + rng.normal(0, repeat_sigma, (k * m, 3))
    ps = np.repeat(p_sb0 + rng.normal(0, point_sigma, p_sb0.shape), m, 0) + rng.normal(0, repeat_sigma, (k * m, 3))
    return ps, pm, np.repeat(np.arange(k), m)


def line_points(seed, n=12, across=5e-3):
    """n points along a 0.5 m line (direction d, slave frame) with `across` m of scatter, 0.2 mm noise."""
    rng = np.random.default_rng(2000 + seed)
    d = np.array([1.0, 0.4, 0.2]) / np.linalg.norm([1.0, 0.4, 0.2])
    ps0 = np.array([0.6, 0.0, 0.3]) + np.linspace(-0.25, 0.25, n)[:, None] * d + rng.normal(0, across, (n, 3))
    pm0 = ps0 @ H[:3, :3].T + H[:3, 3]
    return ps0 + rng.normal(0, SIGMA, (n, 3)), pm0 + rng.normal(0, SIGMA, (n, 3)), d


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ----------------------------------------------------------------- grouping
def test_group_repeats_labels_in_first_appearance_order_and_complete_linkage():
    rng = np.random.default_rng(0)
    a = rng.uniform(-0.3, 0.3, (5, 3))
    b = a @ H[:3, :3].T + H[:3, 3]
    order = rng.permutation(np.repeat(np.arange(5), 4))  # 5 points x 4 repeats, shuffled
    ra = a[order] + rng.normal(0, 1e-4, (20, 3))
    rb = b[order] + rng.normal(0, 1e-4, (20, 3))
    lab = group_repeats(ra, rb, 1e-3)
    # the same partition as the truth, numbered by first appearance
    _, first = np.unique(order, return_index=True)
    expect = np.argsort(np.argsort(first))[order]
    np.testing.assert_array_equal(lab, expect)
    assert lab[0] == 0 and set(lab) == set(range(5))
    # distinct rows: labels 0..N-1 in row order
    np.testing.assert_array_equal(group_repeats(a, b, 1e-3), np.arange(5))
    # complete linkage: a chain of rows 0.6 mm apart (1.8 mm end to end) is not one point at 1 mm
    chain = np.arange(4)[:, None] * np.array([6e-4, 0.0, 0.0])
    assert group_repeats(chain, chain, 1e-3).max() >= 1
    # a row close in one frame only is a different point
    b2 = b.copy()
    b2[1] = b[0] + 0.05
    a2 = a.copy()
    a2[1] = a[0] + 1e-5
    assert len(set(group_repeats(a2, b2, 1e-3))) == 5


def test_distinct_means_and_spreads():
    a = np.array([[0.0, 0, 0], [0.0, 0, 0.002], [1.0, 0, 0]])
    A, B, counts = distinct_means(a, 2 * a, np.array([0, 0, 1]))
    np.testing.assert_allclose(A, [[0, 0, 0.001], [1, 0, 0]])
    np.testing.assert_allclose(B, 2 * A)
    np.testing.assert_array_equal(counts, [2, 1])
    # RMS spreads of a 2 x 1 rectangle's corners: 1 and 0.5 along its axes, 0 across
    rect = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [2, 1, 0]], dtype=float)
    np.testing.assert_allclose(principal_spreads(rect), [1.0, 0.5, 0.0], atol=1e-12)


# ----------------------------------------------------------------- noise bound and covariance
def test_noise_bound_closed_form_and_coverage():
    res = np.full((3, 3), 1e-4)
    s, up, dof = noise_bound(res)
    assert dof == 3 and s == pytest.approx(math.sqrt(9e-8 / 3))
    assert up / s == pytest.approx(math.sqrt(3 / chi2.ppf(0.05, 3)))  # 2.92
    assert up / s == pytest.approx(2.920, abs=1e-3)
    assert noise_bound(np.ones((20, 3)))[1] / noise_bound(np.ones((20, 3)))[0] == pytest.approx(1.19, abs=0.005)
    # the bound is >= the true sigma (1) in 95 % of draws: 3 points leave 3 dof, i.e. residuals whose
    # squares sum to chi2(3); 10 000 draws estimate 95 % to +-0.7 % at 3 sigma
    rng = np.random.default_rng(1)
    res = np.zeros((10_000, 3, 3))
    res[:, 0, :] = rng.normal(0.0, 1.0, (10_000, 3))
    cover = np.mean([noise_bound(r)[1] >= 1.0 for r in res])
    assert abs(cover - 0.95) < 0.007
    assert noise_bound(np.zeros((2, 3))) == (0.0, 0.0, 0)


def test_fit_covariance_matches_finite_differences_of_the_weighted_fit():
    """Independent formulation: perturb each distinct point of the weighted Kabsch fit and
    propagate; the covariance is sigma^2 G G^T with G the numerical Jacobian."""
    rng = np.random.default_rng(3)
    A = rng.uniform(-0.3, 0.3, (7, 3)) + [0.6, 0, 0.3]
    B = A @ H[:3, :3].T + H[:3, 3]
    w = np.array([1.0, 11, 3, 1, 5, 2, 1])
    R0, t0 = kabsch(A, B, w)
    G = np.zeros((6, B.size))
    h = 1e-7
    for j in range(B.size):
        Bp = B.copy().ravel()
        Bp[j] += h
        R1, t1 = kabsch(A, Bp.reshape(B.shape), w)
        G[:3, j] = Rotation.from_matrix(R1 @ R0.T).as_rotvec() / h
        G[3:, j] = (t1 - t0) / h
    sigma = 3e-4
    np.testing.assert_allclose(fit_covariance(R0, A, w, sigma), sigma**2 * G @ G.T, rtol=1e-5, atol=1e-16)
    # equal weights: sigma^2 (sum J^T J)^-1
    Nm = sum(np.hstack([-_skew(q), np.eye(3)]).T @ np.hstack([-_skew(q), np.eye(3)]) for q in A @ R0.T)
    np.testing.assert_allclose(fit_covariance(R0, A, np.ones(7), sigma), sigma**2 * np.linalg.inv(Nm), rtol=1e-10)
    # repeats weight a point but do not shrink its error: 11 identical weights change nothing
    np.testing.assert_allclose(fit_covariance(R0, A, 11 * np.ones(7), sigma), fit_covariance(R0, A, np.ones(7), sigma))


def test_cluster_bootstrap_resamples_points_not_rows():
    # 3 distinct points x 11: every non-degenerate resample has the 3 points, so the fits are all one
    ps, pm, truth = repeated_points(0)
    A, B, counts = distinct_means(ps, pm, truth)
    R, t = fit_rigid(ps, pm)
    assert cluster_bootstrap(A, B, counts, R, t, 200, np.random.default_rng(0)) == (None, None)  # k < 4
    # 20 distinct points: the spread of the refits matches the covariance's within the bootstrap's error
    p_mb, p_sb, _ = simulate_points(H, 20, SIGMA, seed=4)
    R, t = fit_rigid(p_sb, p_mb)
    tb, rb = cluster_bootstrap(p_sb, p_mb, np.ones(20), R, t, 400, np.random.default_rng(0))
    cov = fit_covariance(R, p_sb, np.ones(20), math.sqrt(2) * SIGMA)
    assert 0.6 < tb / math.sqrt(np.trace(cov[3:, 3:])) < 1.5
    assert 0.6 < rb / math.sqrt(np.trace(cov[:3, :3])) < 1.5


# ----------------------------------------------------------------- 3 points x 11 repeats
def test_three_points_repeated_eleven_times_are_three_points():
    ps, pm, truth = repeated_points(3)
    res = calibrate(ps, pm)
    assert res.n_points == 33 and res.n_inliers == 33 and res.n_distinct == 3
    np.testing.assert_array_equal(res.point_ids, truth)
    assert any("only 3 distinct points used (33 rows" in w for w in res.warnings)
    assert any("too few to detect outliers" in w for w in res.warnings)
    # shuffling the rows changes nothing but the numbering
    perm = np.random.default_rng(0).permutation(33)
    res2 = calibrate(ps[perm], pm[perm])
    np.testing.assert_allclose(res2.H_mb_sb, res.H_mb_sb, atol=1e-12)
    assert res2.translation_uncertainty_mm == pytest.approx(res.translation_uncertainty_mm, rel=1e-9)
    assert res2.n_distinct == 3


@pytest.mark.parametrize("independent", [False, True], ids=["shared-touch-error", "independent-repeats"])
def test_three_points_repeated_eleven_times_do_not_overstate(independent):
    kw = {"point_sigma": 0.0, "repeat_sigma": SIGMA} if independent else {}
    cover_t = cover_r = 0
    for seed in SEEDS:
        ps, pm, _ = repeated_points(seed, **kw)
        res = calibrate(ps, pm, seed=seed)
        et, er = errors(res)
        tu, ru = res.translation_uncertainty_mm, res.rotation_uncertainty_deg
        # every row kept (no point thrown away), a warning, and never far below the real error
        assert res.n_inliers == 33 and res.n_distinct == 3, f"seed {seed}: {res.outliers}"
        assert any("only 3 distinct points" in w for w in res.warnings)
        assert et < 3 * tu and er < 3 * ru, f"seed {seed}: {et:.3f} mm vs {tu:.3f}, {er:.4f} deg vs {ru:.4f}"
        cover_t += tu >= et
        cover_r += ru >= er
    n = len(SEEDS)
    assert cover_t >= 0.8 * n and cover_r >= 0.8 * n, (cover_t, cover_r)


def test_two_distinct_points_are_an_error_not_a_guess():
    # 2 points x 11 with jitter: the rows span a thin sliver, but the rotation about the line is unknown
    ps, pm, _ = repeated_points(1, k=3)
    keep = np.repeat([True, True, False], 11)
    with pytest.raises(ConfigError, match="only 2 distinct point"):
        calibrate(ps[keep], pm[keep])
    # exact copies of 3 points: grouped even at radius 0
    p_mb, p_sb, _ = simulate_points(H, 3, SIGMA, seed=2)
    res = calibrate(np.repeat(p_sb, 5, 0), np.repeat(p_mb, 5, 0), repeat_radius_m=0.0)
    assert res.n_distinct == 3 and res.n_inliers == 15
    one = calibrate(p_sb, p_mb)
    np.testing.assert_allclose(res.H_mb_sb, one.H_mb_sb, atol=1e-12)
    assert res.translation_uncertainty_mm == pytest.approx(one.translation_uncertainty_mm, rel=1e-9)


def test_gross_error_in_one_repeat_is_rejected_alone():
    # 8 points x 4 repeats; one row of point 2 off by 20 mm in the master frame
    ps, pm, truth = repeated_points(5, k=8, m=4)
    pm[9] += [0.02, 0.0, 0.0]
    res = calibrate(ps, pm)
    assert res.outliers == (9,)
    assert res.n_distinct == 8 and res.n_inliers == 31
    assert not any("distinct points used" in w for w in res.warnings)


def test_repeat_radius_widens_with_the_noise():
    # 0.5 mm per axis on every repeat: two touches of one point differ by up to ~3 mm, beyond the 1 mm start
    ps, pm, truth = repeated_points(7, k=8, m=5, point_sigma=0.0, repeat_sigma=5e-4)
    res = calibrate(ps, pm)
    assert res.n_distinct == 8 and res.repeat_radius_m > 2e-3
    np.testing.assert_array_equal(res.point_ids, truth)
    # a radius given by the caller is used as is: 0 makes every row its own point
    alone = calibrate(ps, pm, repeat_radius_m=0.0)
    assert alone.n_distinct == 40 and alone.repeat_radius_m == 0.0
    for bad in (-1.0, math.nan, "wide", True):
        with pytest.raises(ConfigError, match="repeat_radius_m"):
            calibrate(ps, pm, repeat_radius_m=bad)


# ----------------------------------------------------------------- points near a line
def test_points_near_a_line_warn_and_rotation_uncertainty_covers_the_error():
    cover = 0
    for seed in SEEDS:
        ps, pm, d = line_points(seed)
        res = calibrate(ps, pm, seed=seed)
        assert any("near a line" in w and "rotation about that line" in w for w in res.warnings), res.warnings
        et, er = errors(res)
        ru = res.rotation_uncertainty_deg
        assert er < 3.5 * ru and et < 3.5 * res.translation_uncertainty_mm, f"seed {seed}"
        cover += ru >= er
        # the weakest rotation axis is the line (in the master frame, where the rotation vector lives)
        w, v = np.linalg.eigh(res.covariance[:3, :3])
        axis = H[:3, :3] @ d
        assert abs(v[:, -1] @ axis) > math.cos(math.radians(5))
        assert w[-1] > 50 * w[-2]
    assert cover >= 0.65 * len(SEEDS), cover


def test_well_spread_points_do_not_warn():
    p_mb, p_sb, _ = simulate_points(H, 8, SIGMA, seed=1)
    assert calibrate(p_sb, p_mb).warnings == ()


# ----------------------------------------------------------------- the good case stays honest
def test_twenty_well_spread_points_match_theory_without_needless_inflation():
    """20 distinct points, 0.2 mm: the reported 1-sigma over theory's (true-noise covariance) is the
    noise bound's factor 1.19 on average (measured 1.0 .. 1.53 over 100 seeds, mean 1.196)."""
    ratios = []
    for seed in range(30):
        Rr = Rotation.random(rng=np.random.default_rng(seed)).as_matrix()
        Hs = np.eye(4)
        Hs[:3, :3] = Rr
        Hs[:3, 3] = np.random.default_rng(seed + 1).uniform(-1.5, 1.5, 3)
        p_mb, p_sb, _ = simulate_points(Hs, 20, SIGMA, seed=100 + seed)
        _, p_true, _ = simulate_points(Hs, 20, 0.0, seed=100 + seed)
        res = calibrate(p_sb, p_mb, seed=seed)
        assert res.warnings == () and res.n_distinct == 20 - len(res.outliers)
        cov = fit_covariance(Rr, p_true, np.ones(20), math.sqrt(2) * SIGMA)
        rt = res.translation_uncertainty_mm / (math.sqrt(np.trace(cov[3:, 3:])) * 1e3)
        rr = res.rotation_uncertainty_deg / math.degrees(math.sqrt(np.trace(cov[:3, :3])))
        assert 0.85 < rt < 1.7 and 0.85 < rr < 1.7, (seed, rt, rr)
        ratios.append((rt, rr))
    mean = np.mean(ratios, axis=0)
    assert np.all((1.05 < mean) & (mean < 1.35)), mean
