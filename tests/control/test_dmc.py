"""DMC math: dynamic matrix, closed-form first move, offset-free tracking, state contract."""

from __future__ import annotations

import shutil
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from dualarm.control import DMC, dmc_gain, dynamic_matrix
from dualarm.control.pid import simulate_linear_loop
from dualarm.errors import ConfigError


def first_order(N: int, tau_samples: float, gain: float = 1.0) -> np.ndarray:
    """Exact unit step response of a first-order lag sampled at k = 1..N."""
    return gain * (1.0 - np.exp(-np.arange(1, N + 1) / tau_samples))


def random_mimo(rng, N=40, ny=2, nu=2) -> np.ndarray:
    a = np.zeros((N, ny, nu))
    for o in range(ny):
        for j in range(nu):
            g = rng.uniform(0.2, 1.5) if o == j else rng.uniform(-0.3, 0.3)
            a[:, o, j] = first_order(N, rng.uniform(2, 8), g)
    return a


def c_extension():
    """The optional C kernel (dualarm.control._cdmc).

    Where ``make`` should have built it (a C compiler and Python's headers
    are here) its absence is a failure, not a skip: a silently missing build
    would leave the C path untested.  Elsewhere the test is skipped.
    """
    try:
        from dualarm.control import _cdmc
    except ImportError as exc:
        cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
        if shutil.which(cc) and Path(sysconfig.get_paths()["include"], "Python.h").is_file():
            pytest.fail(f"dualarm.control._cdmc is missing although {cc} and Python.h are here: `make install` should have built it ({exc})")
        pytest.skip("no C compiler or no Python headers here: the optional C extension cannot be built")
    return _cdmc


def test_c_extension_is_built_and_used_where_it_can_be():
    c_extension()
    assert DMC(first_order(30, 3.0), 10, 3).kernel == "c"


def test_dynamic_matrix_siso_entries():
    a = np.arange(1.0, 11.0)  # a_1..a_10 = 1..10
    A = dynamic_matrix(a, P=5, M=3)
    expected = np.array(
        [
            [1, 0, 0],
            [2, 1, 0],
            [3, 2, 1],
            [4, 3, 2],
            [5, 4, 3],  # last row a_P .. a_{P-M+1} (the paper misprints it)
        ],
        dtype=float,
    )
    np.testing.assert_array_equal(A, expected)


def test_dynamic_matrix_mimo_blocks():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(12, 3, 2))
    P, M = 7, 4
    A = dynamic_matrix(a, P, M)
    assert A.shape == (P * 3, M * 2)
    for i in range(P):
        for j in range(M):
            block = A[i * 3 : (i + 1) * 3, j * 2 : (j + 1) * 2]
            if i >= j:
                np.testing.assert_array_equal(block, a[i - j])
            else:
                assert not block.any()


def test_first_move_equals_closed_form():
    """u(0) from DMC == first element of argmin ||w - y0 - A du||_Q^2 + ||du||_R^2, solved by least squares."""
    rng = np.random.default_rng(7)
    a = random_mimo(rng, N=40, ny=2, nu=2)
    P, M = 15, 6
    Q = np.array([1.0, 2.5])
    R = np.array([0.3, 0.7])
    y0 = np.array([0.1, -0.2])
    u0 = np.array([0.05, 0.0])
    w = rng.normal(size=(P, 2))
    c = DMC(a, P, M, Q=Q, R=R)
    c.reset(y0, u0)
    u = c.step(y0, w)
    # independent formulation: stacked least squares with explicit convolution
    A = np.zeros((P * 2, M * 2))
    for i in range(P):
        for j in range(i + 1):
            if j < M:
                A[2 * i : 2 * i + 2, 2 * j : 2 * j + 2] = a[i - j]
    sq = np.sqrt(np.tile(Q, P))
    sr = np.sqrt(np.tile(R, M))
    lhs = np.vstack([sq[:, None] * A, np.diag(sr)])
    rhs = np.concatenate([sq * (w.reshape(-1) - np.tile(y0, P)), np.zeros(M * 2)])
    du = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    np.testing.assert_allclose(u, u0 + du[:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.last_move, du[:2], atol=1e-12)
    # and the full predicted trajectory is y0 + A du (eq. 6)
    np.testing.assert_allclose(c.prediction.reshape(-1), np.tile(y0, P) + A @ du, atol=1e-12)


def test_gain_matches_normal_equations():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(20, 6))
    q = rng.uniform(0.5, 2, 20)
    r = rng.uniform(0.1, 1, 6)
    K = dmc_gain(A, q, r)
    K_ref = np.linalg.solve(A.T @ np.diag(q) @ A + np.diag(r), A.T @ np.diag(q))
    np.testing.assert_allclose(K, K_ref, atol=1e-12)


def test_first_order_plant_zero_offset():
    a = first_order(60, 5.0, gain=2.0)
    c = DMC(a, P=20, M=5, Q=1.0, R=0.1)
    r = np.full(300, 1.5)
    y = simulate_linear_loop(a, c, r)
    assert abs(y[-1] - 1.5) < 1e-9


def test_offset_free_under_constant_disturbance_and_model_error():
    """Plant gain 30 % off the model and an output disturbance: h = 1 still removes the offset."""
    N = 80
    model = first_order(N, 6.0, 1.0)
    true = first_order(N, 9.0, 1.3)
    c = DMC(model, P=30, M=4, Q=1.0, R=0.5)
    c.reset(0.0, 0.0)
    du_hist = []
    y = 0.0
    for k in range(600):
        u = c.step(y, np.full(30, 1.0))
        du_hist.append(c.last_move)
        d = np.array(du_hist[::-1])
        n = min(len(d), N)
        y = float(true[:n] @ d[:n] + true[-1] * d[n:].sum()) + (0.2 if k > 300 else 0.0)
    assert abs(y - 1.0) < 1e-6


def test_reset_twice_identical():
    rng = np.random.default_rng(5)
    a = random_mimo(rng, N=50, ny=3, nu=3)
    c = DMC(a, 20, 10, Q=1.0, R=0.2, alpha=0.9)

    def run():
        c.reset(np.zeros(3), np.zeros(3))
        y = np.zeros(3)
        out = []
        for k in range(50):
            u = c.step(y, np.ones((20, 3)) * np.sin(k / 10))
            y = 0.9 * y + 0.1 * u
            out.append(np.concatenate([u, c.prediction[0]]))
        return np.array(out)

    r1, r2 = run(), run()
    np.testing.assert_array_equal(r1, r2)


def test_siso_scalar_api():
    a = first_order(30, 3.0)
    c = DMC(a, 10, 3, R=0.1)
    c.reset(0.0, 0.0)
    u = c.step(0.0, np.ones(10))
    assert isinstance(u, float)
    assert c.prediction.shape == (10, 1)


def test_correction_uses_prediction_for_now():
    """e(k) = y(k) - y(k|k-1): feeding back exactly the prediction leaves last_correction zero."""
    a = first_order(30, 3.0)
    c = DMC(a, 10, 3, R=0.1)
    c.reset(0.0, 0.0)
    c.step(0.0, np.ones(10))
    y_pred = c.prediction[0, 0]
    c.step(y_pred, np.ones(10))
    assert abs(c.last_correction[0]) < 1e-15
    y_pred = c.prediction[0, 0]
    c.step(y_pred + 0.3, np.ones(10))  # 0.3 more than predicted
    assert c.last_correction[0] == pytest.approx(0.3, abs=1e-12)


def test_alpha_zero_is_the_paper_controller_and_alpha_slows_a_step():
    a = first_order(60, 5.0)
    r = np.ones(800)
    y0 = simulate_linear_loop(a, DMC(a, 20, 5, R=0.1), r)
    y_zero = simulate_linear_loop(a, DMC(a, 20, 5, R=0.1, alpha=0.0), r)
    np.testing.assert_array_equal(y0, y_zero)
    y_soft = simulate_linear_loop(a, DMC(a, 20, 5, R=0.1, alpha=0.95), r)
    assert y_soft[10] < y0[10]  # slower approach
    assert abs(y_soft[-1] - 1.0) < 1e-6  # same destination


def test_alpha_does_not_lag_a_tracked_ramp():
    """A ramp already tracked with zero error is used as given: alpha changes nothing."""
    a = first_order(60, 5.0)
    P = 20
    plain = DMC(a, P, 5, R=0.1)
    soft = DMC(a, P, 5, R=0.1, alpha=0.95)
    for c in (plain, soft):
        c.reset(0.0, 0.0)
    ramp = 0.01 * np.arange(1, P + 1)
    np.testing.assert_allclose(soft.step(0.0, ramp), plain.step(0.0, ramp), atol=1e-15)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(P=5, M=6), "P"),
        (dict(P=0, M=1), "P"),
        (dict(P=50, M=5), "step_response"),
        (dict(P=5, M=2, R=0.0), "R"),
        (dict(P=5, M=2, R=-1.0), "R"),
        (dict(P=5, M=2, Q=0.0), "Q"),
        (dict(P=5, M=2, h=np.full(30, 0.5)), "h"),
        (dict(P=5, M=2, alpha=1.0), "alpha"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=f"^{field}:"):
        DMC(first_order(30, 3.0), **kwargs)


def test_bad_step_shapes():
    with pytest.raises(ConfigError, match="step_response"):
        DMC(np.ones((10, 2)), 5, 2)
    with pytest.raises(ConfigError, match="step_response"):
        DMC([1.0, np.nan, 1.0], 2, 1)
    c = DMC(first_order(30, 3.0), 5, 2)
    with pytest.raises(ConfigError, match="reference"):
        c.step(0.0, np.ones(7))


@pytest.mark.parametrize("alpha", [0.0, 0.9])
def test_compiled_kernel_equals_numpy_reference(alpha):
    """The numba kernel and the NumPy path give the same moves and predictions."""
    from dualarm.control._kernels import HAVE_NUMBA

    rng = np.random.default_rng(8)
    a = random_mimo(rng, N=60, ny=3, nu=3)
    h = np.linspace(1.0, 0.5, 60)
    ref = DMC(a, 20, 8, Q=[1, 2, 3], R=0.3, h=h, alpha=alpha, backend="numpy")
    fast = DMC(a, 20, 8, Q=[1, 2, 3], R=0.3, h=h, alpha=alpha)
    assert fast.backend == ("numba" if HAVE_NUMBA else "numpy")
    for c in (ref, fast):
        c.reset(np.zeros(3), np.zeros(3))
    y = np.zeros(3)
    for k in range(120):
        w = np.tile([np.sin(k / 9), -0.3, 0.2], (20, 1)) + rng.normal(0, 0.01, (20, 3))
        u1 = ref.step(y, w)
        u2 = fast.step(y, w)
        np.testing.assert_allclose(u2, u1, atol=1e-12)
        np.testing.assert_allclose(fast.prediction, ref.prediction, atol=1e-12)
        np.testing.assert_allclose(fast.last_correction, ref.last_correction, atol=1e-12)
        y = 0.8 * y + 0.2 * u1 + rng.normal(0, 1e-3, 3)


def test_next_prediction_is_the_first_row_of_prediction():
    rng = np.random.default_rng(12)
    a = random_mimo(rng, N=40, ny=3, nu=3)
    for be in ("numpy", "auto"):
        c = DMC(a, 15, 6, R=0.2, backend=be)
        c.reset(np.zeros(3), np.zeros(3))
        y = np.zeros(3)
        for k in range(30):
            c.step(y, np.tile([np.cos(k / 7), 0.2, -0.1], (15, 1)))
            np.testing.assert_allclose(c.next_prediction, c.prediction[0], atol=1e-14)
            y = y + 0.1 * rng.normal(size=3)


@pytest.mark.parametrize(
    "case",
    [
        dict(ny=3, nu=3, N=60, P=20, M=8, coupled=True, h="ramp", alpha=0.9),
        dict(ny=3, nu=3, N=40, P=40, M=5, coupled=False, h="ones", alpha=0.0),  # P = N: the ring wraps inside the horizon
        dict(ny=2, nu=4, N=50, P=15, M=6, coupled=True, h="ones", alpha=0.5),
        dict(ny=1, nu=1, N=30, P=10, M=3, coupled=True, h="ramp", alpha=0.0),
        dict(ny=6, nu=6, N=35, P=12, M=4, coupled=False, h="ramp", alpha=0.7),
    ],
)
def test_c_kernel_leaves_the_numba_kernels_workspace_bit_for_bit(case):
    """The C sample (dualarm.control._cdmc) and the numba kernel: identical workspaces and commands, every sample."""
    c_ext = c_extension()
    from dualarm.control._kernels import dmc_ws_step, workspace_layout

    rng = np.random.default_rng(31)
    ny, nu, N, P = case["ny"], case["nu"], case["N"], case["P"]
    a = random_mimo(rng, N=N, ny=ny, nu=nu)
    if not case["coupled"]:
        a = a * np.eye(ny, nu)[None]
    h = np.linspace(1.0, 0.4, N) if case["h"] == "ramp" else None
    ctrl = DMC(a, P, case["M"], R=0.2, h=h, alpha=case["alpha"])
    assert ctrl.kernel == "c"
    ws_c, ws_n = ctrl._ws.copy(), ctrl._ws.copy()
    y = np.zeros(ny)
    for k in range(3 * N):
        w = np.ascontiguousarray(np.sin(k / 7.0 + np.arange(ny))[None, :] + rng.normal(0, 0.01, (P, ny)))
        u = c_ext.step(ws_c, w, y)
        assert dmc_ws_step(ws_n, w, y) == 0
        np.testing.assert_array_equal(ws_c, ws_n)
        np.testing.assert_array_equal(u, ws_n[workspace_layout(N, ny, nu, P)["u"]])
        y = 0.7 * y + 0.3 * u[:ny]
    # what the fast path does not take is handed back untouched
    before = ws_c.copy()
    assert c_ext.step(ws_c, w.astype(np.float32), y) is None
    assert c_ext.step(ws_c, np.ones((2 * P, ny))[::2], y) is None  # not contiguous
    assert c_ext.step(ws_c, w, np.zeros(ny + 1)) is None
    assert c_ext.step(ws_c, w[:-1], y) is None
    np.testing.assert_array_equal(ws_c, before)


def test_backends_agree_through_the_public_step():
    rng = np.random.default_rng(5)
    a = random_mimo(rng, N=50, ny=3, nu=3)
    ctrls = [DMC(a, 15, 5, R=0.3, alpha=0.8, backend=b) for b in ("auto", "numba", "numpy")]
    assert ctrls[1].kernel == "numba" and ctrls[2].kernel == "numpy"
    y = np.zeros(3)
    for k in range(100):
        w = np.tile([np.cos(k / 9), 0.1, -0.2], (15, 1))
        us = [c.step(y, w) for c in ctrls]
        np.testing.assert_array_equal(us[0], us[1])
        np.testing.assert_allclose(us[0], us[2], atol=1e-12)
        y = 0.8 * y + 0.2 * us[0]


def test_c_kernel_refuses_a_workspace_that_is_not_a_dmc_layout():
    c_ext = c_extension()
    ctrl = DMC(first_order(30, 3.0), 10, 3)
    w, y = np.zeros((10, 1)), np.zeros(1)
    for slot, bad in ((0, np.nan), (0, 0.0), (1, -3.0), (3, 31.0), (5, 30.0), (5, -1.0)):
        ws = ctrl._ws.copy()
        ws[slot] = bad
        assert c_ext.step(ws, w, y) is None, (slot, bad)
    assert c_ext.step(ctrl._ws[:20].copy(), w, y) is None  # too short for its header
    assert c_ext.step(ctrl._ws.copy(), w, y) is not None


def test_read_only_and_foreign_byte_order_inputs_give_the_numpy_answer():
    """Inputs the compiled kernels do not take directly are converted, never misread."""
    from dualarm.control.qdmc import QDMC

    a = random_mimo(np.random.default_rng(2), N=40, ny=3, nu=3)
    ref = np.full((10, 3), 0.5)
    ref.flags.writeable = False
    y = np.array([0.1, -0.2, 0.05])
    y.flags.writeable = False
    for make in (lambda be: DMC(a, 10, 3, backend=be), lambda be: QDMC(a, 10, 3, du_max=0.05, solver="dual" if be != "numpy" else "daqp")):
        want = make("numpy").step(y, ref)
        for be in ("auto", "numba"):
            np.testing.assert_allclose(make(be).step(y, ref), want, atol=1e-12)
            np.testing.assert_allclose(make(be).step(y.astype(">f8"), ref.astype(">f8")), want, atol=1e-12)


@pytest.mark.parametrize("kind", ["dmc", "dmc-numba", "qdmc-dual"])
def test_pickled_and_copied_controllers_carry_on_exactly(kind):
    import copy
    import pickle

    from dualarm.control.qdmc import QDMC

    a = random_mimo(np.random.default_rng(9), N=40, ny=3, nu=3)
    make = {
        "dmc": lambda: DMC(a, 10, 3, R=0.5),
        "dmc-numba": lambda: DMC(a, 10, 3, R=0.5, backend="numba"),
        "qdmc-dual": lambda: QDMC(a, 10, 3, R=0.5, du_max=0.02, solver="dual"),
    }[kind]
    c = make()
    ref = np.tile([0.5, -0.3, 0.2], (10, 1))
    y = np.zeros(3)
    for _ in range(5):
        c.step(y, ref)
    clones = [pickle.loads(pickle.dumps(c)), copy.deepcopy(c)]
    for k in range(30):
        y = y + 0.01 * np.array([1.0, -1.0, 0.5])
        want = c.step(y, ref)
        for d in clones:
            np.testing.assert_array_equal(d.step(y, ref), want)
    for d in clones:  # reset reaches the clone's own state
        d.reset()
        np.testing.assert_array_equal(d.u, np.zeros(3))


def test_move_limit_clips_the_applied_move_and_predicts_with_it():
    """du_max: the applied moves equal a textbook DMC's on its own past moves (free response
    y(k) + sum_l (a_{i+l} - a_l) du(k-l), first move K1 (w - free) clipped to the limit) to 1e-12, compiled and NumPy;
    every move within the limit, the first ones at it, and the step still closed without offset."""
    from dualarm.control._kernels import HAVE_NUMBA

    N, P, M, lim = 60, 20, 5, 0.02
    a = first_order(N, 6.0, 1.5)
    ctrls = [DMC(a, P, M, R=0.1, du_max=lim, backend=b) for b in ("auto", "numpy")]
    assert ctrls[0].kernel == ("numba" if HAVE_NUMBA else "numpy")  # not the C sample, which has no limit
    K1 = DMC(a, P, M, R=0.1)._K1[0]
    ext = np.concatenate([a, np.full(P + 400, a[-1])])  # a_j, held at a_N beyond N (ext[j - 1] = a_j)
    for c in ctrls:
        c.reset(0.0, 0.0)
    past, y, u_prev, w = [], 0.0, 0.0, np.ones(P)
    i = np.arange(1, P + 1)
    moves = []
    for k in range(300):
        free = np.full(P, y)
        for l, d in enumerate(past, start=1):
            free += (ext[i + l - 1] - ext[l - 1]) * d
        du = float(np.clip(K1 @ (w - free), -lim, lim))
        us = [c.step(y, w) for c in ctrls]
        for u in us:
            assert abs((u - u_prev) - du) < 1e-12, k
        u_prev = us[1]
        past.insert(0, du)
        moves.append(du)
        y = float(sum(ext[l - 1] * d for l, d in enumerate(past, start=1)))  # the plant is the model
    moves = np.abs(moves)
    assert moves.max() <= lim * (1 + 1e-12) and np.all(moves[:10] == lim)
    assert abs(y - 1.0) < 1e-9
    unlimited = DMC(a, P, M, R=0.1)
    unlimited.reset(0.0, 0.0)
    assert abs(unlimited.step(0.0, w)) > 5 * lim  # the limit is what held the first move


def test_move_limit_must_be_positive():
    from dualarm import load_scenario

    with pytest.raises(ConfigError, match="du_max"):
        DMC(first_order(30, 3.0), 10, 3, du_max=0.0)
    with pytest.raises(ConfigError, match=r"dmc\.max_speed_m_s"):
        load_scenario("paper").with_overrides({"dmc.max_speed_m_s": -1.0})
