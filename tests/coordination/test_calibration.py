"""Coordination calibration (eq. 2): recovery against theory, outliers, degenerate input, files.

Error bounds come from the linearised covariance of the least-squares fit, not
from trial runs.  With per-axis noise sigma on both point sets the residual of
a point, ``p_mb - R p_sb - t``, has per-axis noise ``sigma_e = sqrt(2) sigma``
(R keeps the slave set's isotropic noise isotropic).  Perturbing the estimate
as ``R' = exp([dtheta]x) R``, ``t' = t + dt`` changes the prediction of point i
by ``A_i (dtheta, dt)`` with ``A_i = [-[q_i]x, I]``, ``q_i = R p_sb_i``, so

    Cov(dtheta, dt) = sigma_e^2 (sum_i A_i^T A_i)^-1

and the error's Mahalanobis norm ``e^T Cov^-1 e`` is chi-square with 6 degrees
of freedom.  Each assertion uses the chi-square quantile at 1 - 1e-4, i.e. a
correct implementation fails one (seed, check) in 10 000.

For the documented example (noise 0.2 mm, 20 points in a 0.5 m cube about 0.67 m
from the slave base) this gives, with the actual geometry, a 1-sigma error of
about 0.31 mm in translation (the base origin lies outside the point cloud, so
the rotation error's lever arm dominates) and 0.032 deg in rotation; the
example bounds "0.5 mm, 0.05 deg" sit near the 95th percentile and would fail
one seed in 20.  A Monte Carlo of 300 seeds measured RMS errors of 0.32 mm and
0.032 deg, in line with the theory.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from dualarm.coordination.calibration import (
    COLUMNS,
    CalibrationResult,
    calibrate,
    fit_rigid,
    read_points_csv,
    result_to_json,
    result_to_toml,
    simulate_points,
    write_points_csv,
)
from dualarm.coordination.frames import is_rigid, transform
from dualarm.errors import ConfigError

Q = 1 - 1e-4  # per-check confidence of the statistical bounds
SIGMA = 0.0002  # 0.2 mm per axis on both point sets
N = 20


# ----------------------------------------------------------------- helpers
def random_H(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    H = np.eye(4)
    H[:3, :3] = Rotation.random(rng=rng).as_matrix()
    H[:3, 3] = rng.uniform(-1.5, 1.5, 3)
    return H


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fit_covariance(H, p_sb_true, sigma) -> np.ndarray:
    """Linearised 6x6 covariance of (dtheta [rad], dt [m]) of the least-squares fit (see the module docstring)."""
    Nm = np.zeros((6, 6))
    for q in p_sb_true @ H[:3, :3].T:
        A = np.hstack([-_skew(q), np.eye(3)])
        Nm += A.T @ A
    return 2 * sigma**2 * np.linalg.inv(Nm)


def error_vector(H_est, H_true) -> np.ndarray:
    dtheta = Rotation.from_matrix(H_est[:3, :3] @ H_true[:3, :3].T).as_rotvec()
    return np.r_[dtheta, H_est[:3, 3] - H_true[:3, 3]]


def assert_within_noise(H_est, H_true, cov, what=""):
    """Mahalanobis (6 dof) and marginal (3 dof each) chi-square bounds at confidence Q."""
    e = error_vector(H_est, H_true)
    d2 = float(e @ np.linalg.solve(cov, e))
    assert d2 < chi2.ppf(Q, 6), f"{what} Mahalanobis^2 {d2:.1f} >= {chi2.ppf(Q, 6):.1f}; error {e}"
    k3 = math.sqrt(chi2.ppf(Q, 3))
    t_bound = k3 * math.sqrt(np.linalg.eigvalsh(cov[3:, 3:]).max())
    r_bound = k3 * math.sqrt(np.linalg.eigvalsh(cov[:3, :3]).max())
    assert np.linalg.norm(e[3:]) < t_bound, f"{what} translation error {np.linalg.norm(e[3:]) * 1e3:.3f} mm >= {t_bound * 1e3:.3f}"
    assert np.linalg.norm(e[:3]) < r_bound, f"{what} rotation error {math.degrees(np.linalg.norm(e[:3])):.4f} deg"


def true_points(H, seed, n=N):
    """The noise-free points of simulate_points(seed): same draws, noise 0."""
    p_mb, p_sb, _ = simulate_points(H, n, 0.0, seed=seed)
    return p_mb, p_sb


# ----------------------------------------------------------------- fit_rigid
def test_fit_rigid_exact_data_recovers_transform():
    for seed in range(5):
        H = random_H(seed)
        p_mb, p_sb, _ = simulate_points(H, 10, 0.0, seed=seed)
        R, t = fit_rigid(p_sb, p_mb)
        np.testing.assert_allclose(R, H[:3, :3], atol=1e-12)
        np.testing.assert_allclose(t, H[:3, 3], atol=1e-12)
        # weights change nothing on exact data
        R2, t2 = fit_rigid(p_sb, p_mb, weights=np.linspace(0.1, 2, 10))
        np.testing.assert_allclose(R2, H[:3, :3], atol=1e-12)
        np.testing.assert_allclose(t2, H[:3, 3], atol=1e-12)


def test_fit_rigid_three_points_and_proper_rotation_for_mirrored_data():
    H = random_H(3)
    p_mb, p_sb, _ = simulate_points(H, 3, 0.0, seed=1)
    R, t = fit_rigid(p_sb, p_mb)
    np.testing.assert_allclose(R, H[:3, :3], atol=1e-10)
    # a mirrored cloud has no rotation that maps it; the fit must still return a rotation (det +1)
    rng = np.random.default_rng(0)
    a = rng.uniform(-0.3, 0.3, (12, 3))
    R, t = fit_rigid(a, a * [1, 1, -1])
    assert abs(np.linalg.det(R) - 1) < 1e-12 and np.allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_fit_rigid_weights_select_points():
    H = random_H(4)
    p_mb, p_sb, _ = simulate_points(H, 10, 0.0, seed=2)
    p_mb[7] += 0.05  # a bad point with zero weight is ignored
    w = np.ones(10)
    w[7] = 0
    R, t = fit_rigid(p_sb, p_mb, weights=w)
    np.testing.assert_allclose(t, H[:3, 3], atol=1e-10)
    with pytest.raises(ConfigError, match="weights"):
        fit_rigid(p_sb, p_mb, weights=-w)
    with pytest.raises(ConfigError, match="weights"):
        fit_rigid(p_sb, p_mb, weights=np.ones(3))


@pytest.mark.parametrize(
    ("p_sb", "match"),
    [
        (np.array([[0.0, 0, 0], [0.1, 0, 0]]), "at least 3 points"),
        (np.array([[0.0, 0, 0], [0.1, 0.1, 0], [0.2, 0.2, 0], [0.35, 0.35, 0]]), "collinear"),
        (np.array([[0.1, 0.2, 0.3]] * 5), "coincide"),
        (np.array([[0.0, 0, 0], [0.0, 0, 0], [0.3, 0.1, 0.2]]), "collinear"),  # two of three coincide
        (np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 1e-9, 0], [0.3, 0, 1e-9]]), "collinear"),  # 1 nm off a line
    ],
    ids=["two-points", "collinear", "all-coincident", "two-coincide", "nearly-collinear"],
)
def test_degenerate_geometry_is_a_clear_error(p_sb, match):
    H = random_H(5)
    p_mb = p_sb @ H[:3, :3].T + H[:3, 3]
    for f in (fit_rigid, calibrate):
        with pytest.raises(ConfigError, match=match) as ei:
            f(p_sb, p_mb)
        assert "\n" not in str(ei.value)


def test_bad_arrays_are_config_errors():
    a = np.zeros((4, 3)) + np.eye(4, 3)
    with pytest.raises(ConfigError, match="same shape"):
        fit_rigid(a, a[:3])
    with pytest.raises(ConfigError, match=r"\(N, 3\)"):
        fit_rigid(a[:, :2], a[:, :2])
    b = a.copy()
    b[2, 1] = np.nan
    with pytest.raises(ConfigError, match="point 2 .*not finite"):
        fit_rigid(a, b)
    with pytest.raises(ConfigError, match="not finite"):
        calibrate(np.where(b == 0, np.inf, b), a)
    with pytest.raises(ConfigError, match="method"):
        calibrate(a, a, method="magic")
    with pytest.raises(ConfigError, match="outlier_threshold_m"):
        calibrate(a, a, outlier_threshold_m=-1)


# ----------------------------------------------------------------- calibrate: accuracy
@pytest.mark.parametrize("seed", range(6))
def test_recovers_random_ground_truth_within_theory(seed):
    H = random_H(seed)
    p_mb, p_sb, _ = simulate_points(H, N, SIGMA, seed=100 + seed)
    _, p_sb_true = true_points(H, 100 + seed)
    res = calibrate(p_sb, p_mb, seed=seed)
    cov = fit_covariance(H, p_sb_true, SIGMA)
    assert is_rigid(res.H_mb_sb)
    assert_within_noise(res.H_mb_sb, H, cov, f"seed {seed}:")
    # the bootstrap 1-sigma estimates the same spread as the theory: sqrt(trace) of each block
    # (factor 2 either way: 20 points and 200 resamples estimate a spread to ~ +-20 %)
    t_theory_mm = math.sqrt(np.trace(cov[3:, 3:])) * 1e3
    r_theory_deg = math.degrees(math.sqrt(np.trace(cov[:3, :3])))
    assert 0.5 < res.translation_uncertainty_mm / t_theory_mm < 2
    assert 0.5 < res.rotation_uncertainty_deg / r_theory_deg < 2
    # the robust noise estimate sees sigma_e = sqrt(2) sigma (both sets noisy)
    assert 0.5 < res.noise_std_m / (math.sqrt(2) * SIGMA) < 1.5
    assert res.rms_residual_m == pytest.approx(np.sqrt(np.mean(res.residuals_m[res.inlier_mask] ** 2)))


def test_exact_data_recovers_transform_to_1e_9():
    for seed in range(4):
        H = random_H(50 + seed)
        p_mb, p_sb, _ = simulate_points(H, N, 0.0, seed=seed)
        res = calibrate(p_sb, p_mb, seed=seed)
        np.testing.assert_allclose(res.H_mb_sb, H, atol=1e-9)
        assert res.outliers == () and res.n_inliers == N
        assert res.residuals_m.max() < 1e-9 and res.rms_residual_m < 1e-9
        assert res.threshold_m == pytest.approx(1e-4)  # the floor: no noise to scale from
        assert res.translation_uncertainty_mm < 1e-9 and res.rotation_uncertainty_deg < 1e-9


def test_one_gross_outlier_is_detected_and_does_not_move_the_result():
    for seed in range(4):
        H = random_H(20 + seed)
        p_mb, p_sb, rows = simulate_points(H, N, SIGMA, n_outliers=1, outlier_size_m=0.02, seed=seed)
        clean_mb, clean_sb, _ = simulate_points(H, N, SIGMA, seed=seed)  # the same draws without the outlier
        (k,) = rows
        np.testing.assert_array_equal(np.delete(p_mb, k, 0), np.delete(clean_mb, k, 0))
        np.testing.assert_array_equal(p_sb, clean_sb)

        res = calibrate(p_sb, p_mb, seed=seed)
        assert res.outliers == (int(k),)
        assert res.residuals_m[k] > 0.015 and not res.inlier_mask[k]
        # the result is exactly the least-squares fit of the 19 good points ...
        R19, t19 = fit_rigid(np.delete(p_sb, k, 0), np.delete(p_mb, k, 0))
        np.testing.assert_allclose(res.rotation, R19, atol=1e-12)
        np.testing.assert_allclose(res.translation_m, t19, atol=1e-12)
        # ... which differs from the fit of all 20 clean points (outlier never planted) and from the
        # truth by no more than the noise allows
        _, p_sb_true = true_points(H, seed)
        cov = fit_covariance(H, p_sb_true, SIGMA)
        R20, t20 = fit_rigid(clean_sb, clean_mb)
        assert_within_noise(res.H_mb_sb, np.block([[R20, t20[:, None]], [0, 0, 0, 1]]), cov, "vs clean fit:")
        assert_within_noise(res.H_mb_sb, H, cov, "vs truth:")
        # while plain least squares is dragged far beyond it (the check above is not vacuous)
        naive = calibrate(p_sb, p_mb, method="lstsq", n_bootstrap=0)
        e = error_vector(naive.H_mb_sb, H)
        assert naive.outliers == () and e @ np.linalg.solve(cov, e) > 10 * chi2.ppf(Q, 6)


def test_many_gross_outliers_are_all_found():
    # 8 of 20 rows (40 %) wrong by 20 mm: the least-median-of-squares start tolerates up to half
    for seed in range(3):
        H = random_H(30 + seed)
        p_mb, p_sb, rows = simulate_points(H, N, SIGMA, n_outliers=8, seed=seed)
        res = calibrate(p_sb, p_mb, seed=seed)
        assert res.outliers == tuple(int(i) for i in rows)
        assert any("rejected as outliers" in w for w in res.warnings)


def test_given_threshold_and_determinism():
    H = random_H(7)
    p_mb, p_sb, rows = simulate_points(H, 30, SIGMA, n_outliers=3, outlier_size_m=0.005, seed=7)
    res = calibrate(p_sb, p_mb, outlier_threshold_m=0.003, seed=1)
    assert res.threshold_m == 0.003
    assert res.outliers == tuple(int(i) for i in rows)
    assert np.all(res.residuals_m[res.inlier_mask] < 0.003)
    again = calibrate(p_sb, p_mb, outlier_threshold_m=0.003, seed=1)
    np.testing.assert_array_equal(again.H_mb_sb, res.H_mb_sb)
    assert again.translation_uncertainty_mm == res.translation_uncertainty_mm
    # a threshold nothing meets: a clear error
    with pytest.raises(ConfigError, match="no 3 points agree"):
        calibrate(p_sb, p_mb, outlier_threshold_m=1e-7)


def test_many_points_use_random_samples():
    # more than 2000 triples: RANSAC draws samples (deterministic given the seed)
    H = random_H(8)
    p_mb, p_sb, rows = simulate_points(H, 60, SIGMA, n_outliers=5, seed=8)
    a = calibrate(p_sb, p_mb, seed=3, n_bootstrap=20)
    b = calibrate(p_sb, p_mb, seed=3, n_bootstrap=20)
    assert a.outliers == tuple(int(i) for i in rows)
    np.testing.assert_array_equal(a.H_mb_sb, b.H_mb_sb)


def test_few_points_warn_and_result_is_frozen():
    H = random_H(9)
    p_mb, p_sb, _ = simulate_points(H, 4, SIGMA, seed=9)
    res = calibrate(p_sb, p_mb)
    assert isinstance(res, CalibrationResult)
    assert any("too few to detect outliers" in w for w in res.warnings)
    assert res.n_inliers == 4 and res.threshold_m == math.inf
    with pytest.raises(AttributeError):
        res.outliers = (1,)
    with pytest.raises(ValueError):
        res.H_mb_sb[0, 0] = 2.0
    # three points: no redundancy to bootstrap, but the covariance of the 3 distinct points still gives
    # an uncertainty (at the noise's upper bound from 3 degrees of freedom), and a warning
    three = calibrate(p_sb[:3], p_mb[:3])
    assert three.translation_uncertainty_mm > 0 and three.rotation_uncertainty_deg > 0
    assert any("only 3 distinct points used" in w for w in three.warnings)
    # five points are enough to single out one gross error
    p_mb, p_sb, rows = simulate_points(H, 5, SIGMA, n_outliers=1, seed=9)
    assert calibrate(p_sb, p_mb).outliers == (int(rows[0]),)


# ----------------------------------------------------------------- simulate_points
def test_simulate_points_shapes_spread_and_validation():
    H = random_H(10)
    p_mb, p_sb, rows = simulate_points(H, 25, 0.0, n_outliers=3, outlier_size_m=0.02, seed=4)
    assert p_mb.shape == p_sb.shape == (25, 3) and len(rows) == 3 and list(rows) == sorted(rows)
    d = np.linalg.norm(p_mb - (p_sb @ H[:3, :3].T + H[:3, 3]), axis=1)
    np.testing.assert_allclose(d[rows], 0.02, atol=1e-12)
    assert np.all(np.delete(d, rows) < 1e-12)
    # well spread: every axis covers most of the 0.5 m box
    assert np.all(np.ptp(p_sb, axis=0) > 0.4)
    for kw, match in [
        (dict(n_points=2), "n_points"),
        (dict(n_outliers=18), "n_outliers"),
        (dict(noise_std_m=-1.0), "noise_std_m"),
        (dict(workspace_m=0.0), "workspace_m"),
    ]:
        with pytest.raises(ConfigError, match=match):
            simulate_points(H, **{"n_points": 20, **kw})
    with pytest.raises(ConfigError, match="rigid"):
        simulate_points(np.diag([1, 1, 2, 1.0]))


# ----------------------------------------------------------------- files
def test_points_csv_round_trip_exact(tmp_path):
    H = random_H(11)
    p_mb, p_sb, _ = simulate_points(H, 7, SIGMA, seed=11)
    f = tmp_path / "pts.csv"
    write_points_csv(f, p_mb, p_sb)
    assert f.read_text().splitlines()[0] == ",".join(COLUMNS)
    m, s = read_points_csv(f)
    np.testing.assert_array_equal(m, p_mb)
    np.testing.assert_array_equal(s, p_sb)
    assert [p.name for p in tmp_path.iterdir()] == ["pts.csv"]  # no temp file left


def test_points_csv_unknown_column_is_refused(tmp_path):
    """One behaviour for every CSV file: a column nobody reads is an error naming it (x_mm read as metres)."""
    f = tmp_path / "pts.csv"
    f.write_text(HEADER.strip() + ",x_mm\n" + GOOD.replace("\n", ",1\n"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"pts.csv: header \(line 1\) column 7: unknown column 'x_mm'"):
        read_points_csv(f)


def test_points_csv_any_column_order_extra_columns_comments(tmp_path):
    f = tmp_path / "pts.csv"
    f.write_text(
        "\ufeff# touched 2024-05-01\n"
        "label, x_sb,y_sb,z_sb,x_mb,y_mb,z_mb,note\n"
        "\n"
        "A,0.1,0,0,1.1,0,0,first\n"
        "B,0,0.2,0,1,0.2,0,\n"
        "C,0,0,0.3,1,0,0.3,last\n",
        encoding="utf-8",
    )
    m, s = read_points_csv(f)
    np.testing.assert_allclose(s, [[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3]])
    np.testing.assert_allclose(m, s + [1, 0, 0])


HEADER = ",".join(COLUMNS) + "\n"
GOOD = "0.1,0,0,0.1,0,0\n0,0.2,0,0,0.2,0\n0,0,0.3,0,0,0.3\n"


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("", ["empty file"]),
        ("\n\n", ["empty file"]),
        ("x_mb,y_mb,z_mb,x_sb,y_sb\n1,2,3,4,5\n", ["missing column 'z_sb'"]),
        (HEADER.replace("y_mb", "ymb") + GOOD, ["unknown column 'ymb'", "allowed"]),
        (HEADER + GOOD + "0.1,0.1,abc,0.1,0.1,0.1\n", ["row 4", "line 5", "column 'z_mb'", "not a number: 'abc'"]),
        (HEADER + "0.1,0.1,0.1,nan,0.1,0.1\n" + GOOD, ["row 1", "column 'x_sb'", "not a finite number"]),
        (HEADER + GOOD + "1,2,3,4,5,-inf\n", ["row 4", "column 'z_sb'", "not a finite number"]),
        (HEADER + "0.1,0.1,0.1,0.1,,0.1\n" + GOOD, ["row 1", "column 'y_sb'", "missing value"]),
        (HEADER + GOOD + "0.1,0.1,0.1\n", ["row 4", "3 values", "6 columns"]),
        (HEADER + GOOD + "1,2,3,4,5,6,7\n", ["row 4", "7 values", "6 columns"]),
        (HEADER, ["0 point(s)", "at least 3"]),
        (HEADER + "1,2,3,4,5,6\n0,0,0,1,1,1\n", ["2 point(s)", "at least 3"]),
        (HEADER.replace("z_sb", "x_mb"), ["column 'x_mb' appears 2 times"]),
        ("x_mb,x_mb,y_mb,z_mb,x_sb,y_sb,z_sb\n", ["column 'x_mb' appears 2 times"]),
    ],
    ids=[
        "empty", "blank-lines", "missing-column", "misspelt-column", "non-number", "nan", "inf",
        "empty-cell", "short-row", "long-row", "header-only", "two-points", "column-twice", "duplicate",
    ],
)
def test_malformed_csv_one_line_error_naming_file_row_column(tmp_path, text, needles):
    f = tmp_path / "bad_points.csv"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as ei:
        read_points_csv(f)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(str(f))
    for n in needles:
        assert n in msg, msg


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        read_points_csv(tmp_path / "nope.csv")
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not a UTF-8"):
        read_points_csv(tmp_path / "bin.csv")
    with pytest.raises(ConfigError, match="directory"):
        read_points_csv(tmp_path)


# ----------------------------------------------------------------- TOML / JSON
@pytest.mark.parametrize(
    "rpy_deg",
    [(1.5, -2.0, 177.0), (0.0, 0.0, 180.0), (-179.0, 89.9, 45.0), (30.0, 90.0, 0.0), (10.0, -90.0, -120.0)],
)
def test_toml_fragment_round_trips_through_frames_transform(rpy_deg):
    H = transform([1.2, -0.3, 0.02], np.radians(rpy_deg))
    p_mb, p_sb, _ = simulate_points(H, 12, 0.0, seed=1)
    res = calibrate(p_sb, p_mb, n_bootstrap=10)
    doc = tomllib.loads(result_to_toml(res))
    pose = doc["frames"]["master_base_to_slave_base"]
    assert set(pose) == {"xyz_m", "rpy_deg"}
    np.testing.assert_allclose(transform(pose["xyz_m"], np.radians(pose["rpy_deg"])), res.H_mb_sb, atol=1e-12)
    np.testing.assert_allclose(res.H_mb_sb, H, atol=1e-9)


def test_rpy_zyx_inverts_frames_transform():
    from dualarm.coordination.calibration import rpy_zyx
    from dualarm.coordination.frames import rpy

    for R in Rotation.random(200, rng=np.random.default_rng(1)).as_matrix():
        ang = rpy_zyx(R)
        np.testing.assert_allclose(transform((0, 0, 0), ang)[:3, :3], R, atol=1e-14)
        np.testing.assert_allclose(ang, rpy(np.block([[R, np.zeros((3, 1))], [0, 0, 0, 1]])), atol=1e-7)


def test_toml_fragment_loads_as_scenario_frames(tmp_path):
    from dualarm.task.scenario import load_scenario

    H = random_H(12)
    p_mb, p_sb, _ = simulate_points(H, 10, SIGMA, n_outliers=1, seed=12)
    res = calibrate(p_sb, p_mb, n_bootstrap=10)
    f = tmp_path / "calibrated.toml"
    f.write_text('extends = "paper"\n' + result_to_toml(res), encoding="utf-8")
    sc = load_scenario(f)
    np.testing.assert_allclose(sc.frames.master_base_to_slave_base.matrix(), res.H_mb_sb, atol=1e-12)


def test_json_dict_keys_and_values():
    import json

    H = random_H(13)
    p_mb, p_sb, rows = simulate_points(H, N, SIGMA, n_outliers=2, seed=13)
    res = calibrate(p_sb, p_mb, n_bootstrap=50)
    d = json.loads(json.dumps(result_to_json(res), allow_nan=False))
    for k in ("rotation", "translation_m", "rms_residual_m", "outliers", "translation_uncertainty_mm",
              "rotation_uncertainty_deg", "residuals_m", "inliers"):
        assert k in d
    np.testing.assert_allclose(d["rotation"], res.rotation)
    np.testing.assert_allclose(d["translation_m"], res.translation_m)
    assert d["outliers"] == [int(i) for i in rows] and d["inliers"] == N - 2
    assert len(d["residuals_m"]) == N and d["rms_residual_m"] == res.rms_residual_m
    np.testing.assert_allclose(d["H_mb_sb"], res.H_mb_sb)
    np.testing.assert_allclose(transform(d["translation_m"], np.radians(d["rpy_deg"])), res.H_mb_sb, atol=1e-12)
