"""QDMC: equal to DMC when no limit is active; limits hold over the whole horizon; fallbacks are counted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualarm.control import DMC
from dualarm.control.qdmc import QDMC
from dualarm.errors import ConfigError

TOL = 1e-6  # solver primal tolerance


def first_order(N, tau, gain=1.0):
    return gain * (1.0 - np.exp(-np.arange(1, N + 1) / tau))


def second_order_mimo(N=120, ny=3):
    """Three decoupled servo axes (8 Hz, 0.7, 1 ms), as in the paper's problem."""
    from dualarm.robot import servo_discretisation

    phi, gam = servo_discretisation(2 * np.pi * 8, 0.7, 1e-3)
    x = np.zeros(2)
    s = []
    for _ in range(N):
        x = phi @ x + gam
        s.append(x[0])
    a = np.zeros((N, ny, ny))
    for i in range(ny):
        a[:, i, i] = s
    return a


class LinearPlant:
    """Exact plant of a step-response model: y(k) = sum_i a_i du(k-i), tail held."""

    def __init__(self, a):
        self.a = a if a.ndim == 3 else a[:, None, None]
        self.moves = []

    def output(self):
        N = self.a.shape[0]
        if not self.moves:
            return np.zeros(self.a.shape[1])
        d = np.array(self.moves[::-1])
        n = min(len(d), N)
        y = np.einsum("ioj,ij->o", self.a[:n], d[:n])
        if len(d) > N:
            y += self.a[-1] @ d[N:].sum(0)
        return y


def run(ctrl, a, ref, steps):
    plant = LinearPlant(a)
    ctrl.reset(np.zeros(ctrl.ny), np.zeros(ctrl.nu))
    us, ys = [], []
    for k in range(steps):
        y = plant.output()
        u = np.atleast_1d(ctrl.step(y, ref(k)))
        plant.moves.append(np.atleast_1d(ctrl.last_move))
        us.append(u.copy())
        ys.append(y.copy())
    return np.array(us), np.array(ys)


def test_no_active_constraint_equals_dmc():
    a = second_order_mimo()
    P = M = 20
    ref = lambda k: np.tile([0.01 * np.sin(k / 50), -0.004, 0.004], (P, 1))  # noqa: E731
    d = DMC(a, P, M, R=3.0)
    q = QDMC(a, P, M, R=3.0, du_max=1.0, u_min=-10.0, u_max=10.0, y_min=-10.0, y_max=10.0, slack_weight=1e3)
    ud, _ = run(d, a, ref, 150)
    uq, _ = run(q, a, ref, 150)
    np.testing.assert_allclose(uq, ud, atol=1e-8)
    np.testing.assert_allclose(q.prediction, d.prediction, atol=1e-8)
    assert q.fallbacks == 0 and q.solves == 150


def test_move_limit_settles_where_clipping_oscillates():
    """The measured case: clipping the unconstrained move to |du| <= 0.01 rings; the QP settles."""
    a = second_order_mimo(N=150)
    P = M = 50
    target = np.array([0.1, -0.08, 0.08])
    ref = lambda k: np.tile(target, (P, 1))  # noqa: E731

    class Clipped(DMC):
        def _apply(self, free, du):
            super()._apply(free, np.clip(du, -0.01, 0.01))

    uc, yc = run(Clipped(a, P, M, R=0.01, backend="numpy"), a, ref, 1500)
    uq, yq = run(QDMC(a, P, M, R=0.01, du_max=0.01), a, ref, 1500)
    err_q = np.abs(yq[-300:] - target).max()
    err_c = np.abs(yc[-300:] - target).max()
    assert err_q < 1e-6
    assert err_c > 100 * err_q
    assert np.abs(np.diff(uq, axis=0)).max() <= 0.01 + TOL


def test_soft_output_limit_is_respected_when_feasible():
    a = first_order(60, 8.0)
    P, M = 30, 10
    q = QDMC(a, P, M, R=0.01, y_max=0.7, slack_weight=1e6)
    _, y = run(q, a, lambda k: np.ones(P), 300)
    assert y.max() <= 0.7 + 1e-3
    d = DMC(a, P, M, R=0.01)
    _, yd = run(d, a, lambda k: np.ones(P), 300)
    assert yd.max() > 0.99  # the unconstrained controller goes to the set point


def test_fallback_is_counted_and_safe(monkeypatch):
    import dualarm.control.qdmc as mod

    a = first_order(40, 4.0)
    q = QDMC(a, 10, 5, R=0.1, du_max=0.05, u_min=-0.2, u_max=0.2, solver="daqp")
    q.reset(0.0, 0.0)
    class Failing:
        def setup(self, *args, **kw):
            return 0, 0.0

        def update(self, *args, **kw):
            return 0

        def solve(self):
            return np.full(q._n, np.nan), 0.0, -1, {}

    monkeypatch.setattr(mod.daqp, "Model", Failing)
    u = q.step(0.0, np.ones(10))
    assert q.fallbacks == 1 and q.last_status == -1
    assert u == pytest.approx(0.05)  # the clipped unconstrained move


def test_dual_solver_iteration_limit_falls_back():
    from dualarm.control import _qp

    a = first_order(40, 4.0)
    q = QDMC(a, 10, 5, R=0.1, du_max=0.05, u_min=-0.2, u_max=0.2)
    assert q.solver == "dual"
    q.reset(0.0, 0.0)
    q._pack.I[_qp._H_ITLIM] = 1  # one iteration: not enough once a limit is active
    u = q.step(0.0, np.ones(10))
    assert q.fallbacks == 1 and q.last_status == _qp.ITERLIMIT and q.solves == 1
    assert u == pytest.approx(0.05)
    np.testing.assert_array_equal(q.planned_moves[1:], 0.0)
    assert q.last_move == pytest.approx(0.05)


@pytest.mark.parametrize("solver", ["dual", "daqp"])
def test_infeasible_falls_back_to_the_safe_move(solver):
    """Started outside the box with a move limit too small to get back in: infeasible, safe move, counted."""
    a = first_order(40, 4.0)
    q = QDMC(a, 10, 5, R=0.1, du_max=0.05, u_min=-0.2, u_max=0.2, solver=solver)
    q.reset(0.0, 1.0)
    u = q.step(0.0, np.ones(10))
    assert q.fallbacks == 1 and q.last_status == -1
    assert u == pytest.approx(0.2)  # the command is clipped into the box, whatever the move limit says
    assert q.last_move == pytest.approx(-0.8)
    # the next sample is feasible again (u = 0.2 is in the box)
    q.step(0.0, np.ones(10))
    assert q.fallbacks == 1 and q.last_status == 1


def test_bad_solver_name():
    with pytest.raises(ConfigError, match="^solver:"):
        QDMC(first_order(30, 3.0), 10, 5, du_max=0.1, solver="osqp")
    q = QDMC(second_order_mimo(N=30), 10, 5, move_matrix=np.eye(3), move_matrix_limit=np.ones(3))
    assert q.solver == "dual"  # the move matrix's rows are rebuilt in the kernel when it changes
    with pytest.raises(ConfigError, match="^move_matrix_moves:"):
        QDMC(second_order_mimo(N=30), 10, 5, move_matrix=np.eye(3), move_matrix_limit=np.ones(3), move_matrix_moves=6)
    assert QDMC(first_order(30, 3.0), 10, 5, du_max=0.1).solver == "dual"


# ------------------------------------------------------- the dual solver against daqp, closed loop
def servo_delay_model(N=300, ny=3, delay=2, coupling=0.0):
    """The benchmark's axes: servo (8 Hz, 0.7, exact ZOH at 1 ms) + a 2-sample delay; optional cross-coupling."""
    from dualarm.robot import servo_discretisation

    phi, gam = servo_discretisation(2 * np.pi * 8, 0.7, 1e-3)
    x = np.zeros(2)
    s = np.zeros(N)
    for i in range(N - delay):
        x = phi @ x + gam
        s[i + delay] = x[0]
    a = np.zeros((N, ny, ny))
    for o in range(ny):
        for j in range(ny):
            a[:, o, j] = s if o == j else coupling * (o + 1 - 2 * j) * s
    return a


def bench_reference(P):
    return lambda k: np.column_stack(  # noqa: E731
        [np.sin(2 * np.pi * np.arange(k + 1, k + 1 + P) / 2000), np.full(P, -0.8), np.full(P, 0.8)]
    )


def run_both(a, ref, steps, check_every=25, **kw):
    """The same closed loop with solver='dual' and 'daqp', sample by sample; returns the largest differences."""
    ctrls = {s: QDMC(a, solver=s, **kw) for s in ("dual", "daqp")}
    assert ctrls["dual"].solver == "dual" and ctrls["daqp"].solver == "daqp"
    plants = {s: LinearPlant(a) for s in ctrls}
    for c in ctrls.values():
        c.reset(np.zeros(c.ny), np.zeros(c.nu))
    worst = {"move": 0.0, "plan": 0.0, "prediction": 0.0, "y_limit_samples": 0}
    active = 0
    for k in range(steps):
        for s, c in ctrls.items():
            c.step(plants[s].output(), ref(k))
            plants[s].moves.append(np.atleast_1d(c.last_move))
        d, q = ctrls["dual"], ctrls["daqp"]
        worst["move"] = max(worst["move"], float(np.abs(d.last_move - q.last_move).max()))
        if k % check_every == 0:
            worst["plan"] = max(worst["plan"], float(np.abs(d.planned_moves - q.planned_moves).max()))
            worst["prediction"] = max(worst["prediction"], float(np.abs(d.prediction - q.prediction).max()))
            np.testing.assert_allclose(d.next_prediction, q.next_prediction, atol=1e-9)
            np.testing.assert_allclose(d.free_response, q.free_response, atol=1e-9)
            np.testing.assert_allclose(d.last_correction, q.last_correction, atol=1e-9)
            np.testing.assert_allclose(d.u, q.u, atol=1e-9)
        du_max = kw.get("du_max")
        if du_max is not None and np.any(np.isclose(np.abs(d.planned_moves), du_max, rtol=0, atol=1e-12)):
            active += 1
        pred = d.prediction
        if kw.get("y_max") is not None and np.any(pred >= np.asarray(kw["y_max"]) - 1e-9):
            worst["y_limit_samples"] += 1
    for c in ctrls.values():
        assert c.fallbacks == 0 and c.solves == steps
    return worst, active


def test_benchmark_loop_dual_equals_daqp():
    """The benchmark problem (3 axes, P = M = 50, move and box limits), 400 samples: the same moves to 1e-9."""
    a = servo_delay_model()
    P = M = 50
    worst, active = run_both(a, bench_reference(P), 400, P=P, M=M, Q=1.0, R=0.01, du_max=0.01, u_min=-1.2, u_max=1.2)
    assert active > 100  # the move limit is active in the start-up
    assert worst["move"] < 1e-9 and worst["plan"] < 1e-9 and worst["prediction"] < 1e-9, worst


@pytest.fixture
def tight_daqp(monkeypatch):
    """daqp with the dual solver's primal tolerance (1e-10 instead of its default 1e-6).

    At 1e-6 (on rows scaled to unit H^-1 norm) daqp accepts rows violated by
    that much, and with soft output limits (many nearly parallel rows over
    the horizon, a cost that is flat along them) this moves its answer by up
    to ~1e-3: its own warm and cold solves of one such QP differ by 5e-4.  At
    the same tolerance the two solvers agree to ~1e-11.
    """
    import daqp

    import dualarm.control.qdmc as mod
    from dualarm.control import _qp

    class Tight(daqp.Model):
        def setup(self, *args, **kw):
            out = super().setup(*args, **kw)
            s = self.settings
            s["primal_tol"] = _qp.PRIMAL_TOL
            self.settings = s
            return out

    monkeypatch.setattr(mod.daqp, "Model", Tight)


def test_coupled_loop_with_soft_output_limits_dual_equals_daqp(tight_daqp):
    """Cross-coupled axes (one block), soft output limits with slack, move limits and a box: the same moves."""
    a = servo_delay_model(N=120, coupling=0.15)
    P, M = 30, 10
    ref = lambda k: np.tile([0.3 * np.sin(k / 40), -0.5, 0.5], (P, 1))  # noqa: E731
    worst, active = run_both(
        a, ref, 250, P=P, M=M, Q=[1.0, 2.0, 1.0], R=0.1, du_max=0.02, u_min=-0.6, u_max=[0.6, 0.7, 0.45],
        y_min=[-0.25, -0.45, -1.0], y_max=[0.25, 1.0, 0.42], slack_weight=1e2,
    )
    assert active > 20 and worst["y_limit_samples"] > 50  # move limits and soft output limits both bind
    assert worst["move"] < 1e-9 and worst["plan"] < 1e-9 and worst["prediction"] < 1e-8, worst


def test_partly_coupled_blocks_and_softening_dual_equals_daqp(tight_daqp):
    """Outputs 0, 1 coupled, output 2 alone (two blocks), an input no output sees, softening, one-sided limits."""
    base = servo_delay_model(N=80)
    a = np.zeros((80, 3, 4))
    a[:, :, :3] = base
    a[:, 0, 1] = 0.2 * base[:, 0, 0]
    P, M = 20, 8
    q = QDMC(a, P, M, du_max=0.01)
    # outputs 0, 1 with inputs 0, 1; output 2 with input 2; input 3 drives nothing (a block of its own limits)
    assert sorted((o, i) for o, i in q._components()) == [([], [3]), ([0, 1], [0, 1]), ([2], [2])]
    ref = lambda k: np.tile([0.2, -0.3, 0.25], (P, 1))  # noqa: E731
    worst, _ = run_both(
        a, ref, 150, P=P, M=M, R=[0.05, 0.05, 0.05, 1.0], alpha=0.9, du_max=0.004, u_max=0.28, y_max=0.22,
        slack_weight=1e4,
    )
    assert worst["move"] < 1e-9 and worst["plan"] < 1e-9 and worst["y_limit_samples"] > 20, worst


def test_reset_forgets_the_active_set():
    """reset() drops the dual solver's working set: a second run repeats the first, iteration counts included."""
    a = servo_delay_model(N=100)
    q = QDMC(a, 30, 30, R=0.01, du_max=0.01, u_min=-1.2, u_max=1.2)
    ref = bench_reference(30)

    def loop():
        plant = LinearPlant(a)
        q.reset(np.zeros(3), np.zeros(3))
        out = []
        for k in range(60):
            q.step(plant.output(), ref(k))
            plant.moves.append(q.last_move)
            out.append((q.last_move.copy(), q.last_iterations))
        return out

    r1, r2 = loop(), loop()
    for (m1, i1), (m2, i2) in zip(r1, r2):
        np.testing.assert_array_equal(m1, m2)
        assert i1 == i2
    assert r1[0][1] > 10  # the cold start of the first sample


def test_list_inputs_and_siso_float():
    """Plain lists and scalars are converted (the fast path takes float64 arrays as they are)."""
    a = first_order(30, 3.0)
    q = QDMC(a, 10, 5, R=0.1, du_max=0.05)
    u = q.step(0.0, [1.0] * 10)
    assert isinstance(u, float) and u == pytest.approx(0.05)
    u = q.step(np.array([0.01]), np.ones(10))
    assert isinstance(u, float)
    with pytest.raises(ConfigError, match="reference"):
        q.step(0.0, np.ones(7))
    with pytest.raises(ConfigError, match="y_measured"):
        q.step([0.0, 1.0], np.ones(10))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(u_min=1.0, u_max=0.0), "u_min"),
        (dict(du_max=-0.1), "du_max"),
        (dict(du_max=0.0), "du_max"),
        (dict(y_min=2.0, y_max=1.0), "y_min"),
        (dict(slack_weight=0.0), "slack_weight"),
        (dict(u_max=[1.0, 2.0]), "u_max"),
    ],
)
def test_bad_limits_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=f"^{field}:"):
        QDMC(first_order(30, 3.0), 10, 5, **kwargs)


def test_reset_twice_identical():
    a = second_order_mimo(N=60)
    q = QDMC(a, 15, 5, R=0.1, du_max=0.002, u_min=-0.05, u_max=0.05)
    ref = lambda k: np.tile([0.1, -0.1, 0.02], (15, 1))  # noqa: E731
    u1, _ = run(q, a, ref, 80)
    u2, _ = run(q, a, ref, 80)
    np.testing.assert_array_equal(u1, u2)


@st.composite
def problems(draw):
    ny = draw(st.integers(1, 3))
    N = draw(st.integers(20, 60))
    P = draw(st.integers(2, min(N, 25)))
    M = draw(st.integers(1, P))
    a = np.zeros((N, ny, ny))
    for o in range(ny):
        for j in range(ny):
            tau = draw(st.floats(1.0, 10.0))
            g = draw(st.floats(0.5, 2.0)) if o == j else draw(st.floats(-0.2, 0.2))
            a[:, o, j] = first_order(N, tau, g)
    du_max = draw(st.floats(0.005, 0.5))
    box = draw(st.floats(0.1, 2.0))
    R = draw(st.floats(1e-3, 1.0))
    target = np.array([draw(st.floats(-3.0, 3.0)) for _ in range(ny)])
    return a, P, M, du_max, box, R, target


@settings(max_examples=40, deadline=None)
@given(problems())
def test_limits_hold_over_the_whole_horizon(problem):
    a, P, M, du_max, box, R, target = problem
    ny = a.shape[1]
    q = QDMC(a, P, M, R=R, du_max=du_max, u_min=-box, u_max=box)
    plant = LinearPlant(a)
    q.reset(np.zeros(ny), np.zeros(ny))
    for k in range(40):
        u_prev = q.u.copy() if ny > 1 else np.atleast_1d(q.u)
        q.step(plant.output(), np.tile(target, (P, 1)))
        plant.moves.append(np.atleast_1d(q.last_move))
        plan = q.planned_moves
        assert np.all(np.abs(plan) <= du_max + TOL)
        cum = u_prev + np.cumsum(plan, axis=0)
        assert np.all(cum <= box + TOL) and np.all(cum >= -box - TOL)
    assert q.fallbacks == 0


def test_move_matrix_limits_every_move():
    """|G du| <= g over the horizon (G: a joint map), and G can change between samples."""
    a = second_order_mimo(N=80)
    rng = np.random.default_rng(4)
    G = rng.normal(size=(6, 3))
    g = np.full(6, 0.002)
    q = QDMC(a, 20, 10, R=0.01, move_matrix=G, move_matrix_limit=g)
    plant = LinearPlant(a)
    q.reset(np.zeros(3), np.zeros(3))
    for k in range(60):
        if k == 30:
            G = rng.normal(size=(6, 3))
            q.update_move_matrix(G)
        q.step(plant.output(), np.tile([0.05, -0.05, 0.02], (20, 1)))
        plant.moves.append(q.last_move)
        assert np.all(np.abs(q.planned_moves @ G.T) <= g + TOL)
    assert q.fallbacks == 0
    with pytest.raises(ConfigError, match="move_matrix"):
        q.update_move_matrix(np.ones((5, 3)))


def test_next_prediction_matches_prediction():
    a = second_order_mimo(N=60)
    q = QDMC(a, 15, 5, R=0.1, du_max=0.002)
    q.reset(np.zeros(3), np.zeros(3))
    q.step(np.zeros(3), np.ones((15, 3)))
    np.testing.assert_allclose(q.next_prediction, q.prediction[0], atol=1e-14)
