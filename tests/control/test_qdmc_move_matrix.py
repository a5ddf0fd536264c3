"""QDMC with a move matrix G that changes every sample (the joint-speed limit): the compiled dual solver against daqp."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm.control import QDMC
from tests.control.test_qdmc import LinearPlant, bench_reference, servo_delay_model


def rotating_G(k: int) -> np.ndarray:
    """A well-conditioned 6x3 matrix that turns with the sample (an inverse Jacobian along a path, in spirit)."""
    c, s = np.cos(0.003 * k), np.sin(0.003 * k)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([[3.0, 0.5, 0.1], [0.2, 2.5, 0.3], [0.1, 0.4, 4.0], [1.0, -1.0, 0.5], [0.3, 0.8, -1.2], [2.0, 0.1, 0.2]])
    return B @ R


def dual_and_daqp_closed_loop(a, kw, samples: int = 300):
    """Both solvers on the same closed loop, G changed before every step; yields (G, dual, daqp) after each step.

    The plant takes the dual solver's moves, so the two see the same measurements every sample.
    """
    ctrls = {s: QDMC(a, solver=s, **kw) for s in ("dual", "daqp")}
    assert ctrls["dual"].solver == "dual"
    plant = LinearPlant(a)
    for c in ctrls.values():
        c.reset(np.zeros(3), np.zeros(3))
    ref = bench_reference(kw["P"])
    for k in range(samples):
        G = rotating_G(k)
        y = plant.output()
        for c in ctrls.values():
            c.update_move_matrix(G)
            c.step(y, ref(k))
        yield G, ctrls["dual"], ctrls["daqp"]
        plant.moves.append(ctrls["dual"].last_move.copy())


@pytest.mark.parametrize("moves", [None, 5])
def test_changing_move_matrix_dual_equals_daqp(moves):
    """Closed loop, 300 samples, G changed before every step: the same moves as daqp to 1e-8, the G rows binding."""
    a = servo_delay_model(N=200, coupling=0.02)
    kw = dict(P=40, M=40, Q=1.0, R=0.01, du_max=0.01, u_min=-1.2, u_max=1.2,
              move_matrix=rotating_G(0), move_matrix_limit=np.full(6, 0.02), move_matrix_moves=moves)
    worst, binding, excess = 0.0, 0, 0.0
    for G, d, q in dual_and_daqp_closed_loop(a, kw):
        worst = max(worst, float(np.abs(d.planned_moves - q.planned_moves).max()))
        if np.any(np.abs(G @ d.planned_moves[0]) > 0.02 - 1e-12):
            binding += 1
        excess = max(excess, float(np.abs(G @ d.planned_moves[: moves or kw["M"]].T).max() - 0.02))
    assert binding > 20  # the joint rows shape the start-up
    assert worst < 1e-8, worst
    assert excess < 1e-9, excess  # the primal tolerance (1e-10 on rows of unit H^-1 norm)
    assert d.fallbacks == 0 and q.fallbacks == 0


def test_move_matrix_moves_limits_only_the_first_moves():
    """With move_matrix_moves = 2 the later planned moves may exceed |G du| <= g; the first two never do."""
    a = servo_delay_model(N=200)
    G = rotating_G(0)
    q = QDMC(a, 40, 40, R=0.01, du_max=0.05, move_matrix=G, move_matrix_limit=np.full(6, 0.02), move_matrix_moves=2)
    q.reset(np.zeros(3), np.zeros(3))
    q.step(np.zeros(3), bench_reference(40)(0))
    r = np.abs(G @ q.planned_moves.T).max(axis=0)
    assert np.all(r[:2] <= 0.02 * (1 + 1e-9)) and r[2:].max() > 0.021


BLOCKS = (1, 1, 1, 2, 3, 4, 6, 8, 14)  # 40 moves in 9 blocks


def test_move_blocking_dual_equals_daqp_on_the_blocked_qp():
    """Move blocking: both solvers get the blocked QP (one move per block and input); closed loop, G changed every sample.

    The same planned moves to 1e-8, equal within every block, and every limit (move, command box, |G du| <= g) holds on
    every move of the horizon, not only on the blocks' first.
    """
    a = servo_delay_model(N=200, coupling=0.02)
    kw = {"P": 40, "M": 40, "Q": 1.0, "R": 0.01, "du_max": 0.01, "u_min": -0.3, "u_max": 0.3, "move_matrix": rotating_G(0),
          "move_matrix_limit": np.full(6, 0.02), "move_blocks": BLOCKS}
    starts = np.r_[0, np.cumsum(BLOCKS)[:-1]]
    worst, binding, box_binding, excess = 0.0, 0, 0, 0.0
    for G, d, q in dual_and_daqp_closed_loop(a, kw):
        plan = d.planned_moves
        worst = max(worst, float(np.abs(plan - q.planned_moves).max()))
        np.testing.assert_array_equal(plan, np.repeat(plan[starts], BLOCKS, axis=0))
        binding += bool(np.any(np.abs(G @ plan[0]) > 0.02 - 1e-12))
        u_plan = d.u - plan[0] + np.cumsum(plan, axis=0)  # u(k-1) + du(k) + ... + du(k+i)
        box_binding += bool(np.any(np.abs(u_plan) > 0.3 - 1e-9))
        excess = max(excess, float(np.abs(G @ plan.T).max() - 0.02), float(np.abs(plan).max() - 0.01),
                     float(np.abs(u_plan).max() - 0.3))
    assert binding > 20 and box_binding > 20  # the joint rows and the box shape the run
    assert worst < 1e-8, worst
    assert excess < 1e-9, excess
    assert d.fallbacks == 0 and q.fallbacks == 0


def test_move_blocking_unconstrained_is_the_least_squares_plan():
    """No limit binding: the blocked plan is T z with z the least-squares minimiser of |Q^1/2 (A T z - e)|^2 + |R^1/2 T z|^2."""
    a = servo_delay_model(N=200, coupling=0.02)
    P, M, R = 40, 40, 0.5
    q = QDMC(a, P, M, Q=1.0, R=R, du_max=10.0, move_blocks=BLOCKS)
    q.reset(np.zeros(3), np.zeros(3))
    r = bench_reference(P)(3)
    q.step(np.zeros(3), r)
    assert q.last_iterations == 1  # the move limit is far away
    nb, nu = len(BLOCKS), 3
    Tb = np.zeros((M, nb))
    Tb[np.arange(M), np.repeat(np.arange(nb), BLOCKS)] = 1.0
    T = np.kron(Tb, np.eye(nu))
    e = r.reshape(-1)  # at rest at 0: the free response is 0
    z = np.linalg.lstsq(np.vstack([q.A @ T, np.sqrt(R) * T]), np.r_[e, np.zeros(M * nu)], rcond=None)[0]
    np.testing.assert_allclose(q.planned_moves.reshape(-1), T @ z, rtol=0, atol=1e-12)


@pytest.mark.parametrize("blocks", [(1, 2), (0, 40), (20.5, 19.5), "x"])
def test_bad_move_blocks_are_refused(blocks):
    from dualarm.errors import ConfigError

    with pytest.raises(ConfigError, match="^move_blocks:"):
        QDMC(servo_delay_model(N=60), 40, 40, du_max=0.01, move_blocks=blocks)
