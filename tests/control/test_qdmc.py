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
    """The issue's measurement: clipping the unconstrained move to |du| <= 0.01 rings; the QP settles."""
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
    q = QDMC(a, 10, 5, R=0.1, du_max=0.05, u_min=-0.2, u_max=0.2)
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
