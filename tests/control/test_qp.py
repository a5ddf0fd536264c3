"""The dual active-set QP solver of dualarm.control._qp against daqp (the reference), on seeded random problems."""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from dualarm.control._qp import INF, INFEASIBLE, ITERLIMIT, OPTIMAL, DualQP, sparse_rows

TOL = 1e-9


def random_qp(rng, n, mg, scale=1.0):
    """Strictly convex H, bounds |x_i| <= b_i and mg general two-sided rows; an f that makes many active."""
    X = rng.normal(size=(n, n))
    H = X @ X.T + 0.1 * np.eye(n)
    A = rng.normal(size=(mg, n))
    f = rng.normal(size=n) * 3.0 * scale
    bu = np.r_[rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 2.0, mg)] * scale
    bl = -np.r_[rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 2.0, mg)] * scale
    return H, f, A, bl, bu


def daqp_solve(H, f, A, bl, bu):
    """daqp with the first n rows as simple bounds: x, exit flag, multipliers of all rows."""
    x, _, flag, info = daqp.solve(H, f, A, bu, bl, np.zeros(bu.size, dtype=np.int32))
    return np.asarray(x), flag, np.asarray(info["lam"])


def ours(H, A):
    return DualQP(H, np.vstack([np.eye(H.shape[0]), A]))


@pytest.mark.parametrize("seed", range(6))
def test_random_qps_match_daqp(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        n = int(rng.integers(1, 30))
        mg = int(rng.integers(0, 40))
        # scales where no row ends inside the solvers' primal tolerance (1e-6 on rows of unit H^-1 norm): a row
        # violated by less than that is accepted, and which such row the two paths accept may differ
        H, f, A, bl, bu = random_qp(rng, n, mg, scale=10.0 ** rng.uniform(-1, 1))
        x_ref, flag, lam_ref = daqp_solve(H, f, A, bl, bu)
        assert flag == 1
        q = ours(H, A)
        x = q.solve(f, bl, bu)
        assert q.status == OPTIMAL
        np.testing.assert_allclose(x, x_ref, atol=TOL * max(1.0, np.abs(x_ref).max()), rtol=0)
        # the same active set, with the same sides (daqp: lam > 0 at an upper bound)
        W, side = q.active
        W_ref = np.flatnonzero(lam_ref != 0.0)
        np.testing.assert_array_equal(W, W_ref)
        np.testing.assert_array_equal(side, np.sign(lam_ref[W_ref]).astype(int))
        lam = q.multipliers
        np.testing.assert_allclose(lam, lam_ref, atol=1e-7 * max(1.0, np.abs(lam_ref).max()), rtol=1e-7)


def test_warm_start_gives_the_cold_answer():
    """A sequence of related QPs (a moving linear term and bounds, as in a receding horizon): warm = cold = daqp."""
    rng = np.random.default_rng(11)
    n, mg = 25, 30
    H, f, A, bl, bu = random_qp(rng, n, mg)
    warm = ours(H, A)
    cold = ours(H, A)
    iters_warm, iters_cold = 0, 0
    for k in range(60):
        fk = f + 2.0 * np.sin(0.1 * k + np.arange(n))
        shift = 0.2 * np.sin(0.07 * k)
        blk, buk = bl + shift, bu + shift
        xw = warm.solve(fk, blk, buk)
        xc = cold.solve(fk, blk, buk, warm=False)
        x_ref, flag, lam_ref = daqp_solve(H, fk, A, blk, buk)
        assert warm.status == cold.status == OPTIMAL and flag == 1
        np.testing.assert_allclose(xw, xc, atol=TOL, rtol=0)
        np.testing.assert_allclose(xw, x_ref, atol=TOL, rtol=0)
        np.testing.assert_array_equal(warm.active[0], cold.active[0])
        np.testing.assert_array_equal(warm.active[0], np.flatnonzero(lam_ref))
        iters_warm += warm.iterations
        iters_cold += cold.iterations
    assert iters_warm < iters_cold  # the point of the warm start


def test_reset_forgets_the_working_set():
    rng = np.random.default_rng(3)
    H, f, A, bl, bu = random_qp(rng, 10, 8)
    q = ours(H, A)
    q.solve(f, bl, bu)
    assert q.active[0].size > 0
    q.reset()
    assert q.active[0].size == 0
    x = q.solve(f, bl, bu)
    np.testing.assert_allclose(x, daqp_solve(H, f, A, bl, bu)[0], atol=TOL, rtol=0)


def test_unconstrained_is_the_newton_step():
    rng = np.random.default_rng(5)
    H, f, A, _, _ = random_qp(rng, 8, 4)
    q = ours(H, A)
    x = q.solve(f, np.full(12, -INF), np.full(12, INF))
    assert q.status == OPTIMAL and q.active[0].size == 0
    np.testing.assert_allclose(x, -np.linalg.solve(H, f), atol=1e-12, rtol=0)


@pytest.mark.parametrize("case", ["sum", "contradictory rows", "empty box"])
def test_infeasible_is_reported(case):
    n = 3
    H = np.eye(n) + 0.1
    f = np.ones(n)
    bl = np.full(n, -1.0)
    bu = np.full(n, 1.0)
    if case == "sum":  # x1 + x2 + x3 >= 4 with |x_i| <= 1
        A = np.ones((1, n))
        bl, bu = np.r_[bl, 4.0], np.r_[bu, INF]
    elif case == "contradictory rows":  # x1 - x2 >= 0.5 and x2 - x1 >= 0.5
        A = np.array([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]])
        bl, bu = np.r_[bl, 0.5, 0.5], np.r_[bu, INF, INF]
    else:  # a general row x1 in [2, 3] against the bound |x1| <= 1
        A = np.array([[1.0, 0.0, 0.0]])
        bl, bu = np.r_[bl, 2.0], np.r_[bu, 3.0]
    _, flag, _ = daqp_solve(H, f, A, bl, bu)
    q = ours(H, A)
    q.solve(f, bl, bu)
    assert flag == -1
    assert q.status == INFEASIBLE


def test_degenerate_vertex_and_dependent_rows():
    """More active rows than variables, repeated and scaled rows: the primal answer is still daqp's."""
    H = np.array([[2.0, 0.3], [0.3, 1.0]])
    f = np.array([-5.0, -5.0])
    # x1 <= 1, x2 <= 1 (bounds) and x1 + x2 <= 2 through the same vertex, repeated, scaled, and a near copy
    A = np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 2.0], [1.0, 1.0 + 1e-13], [1.0, -1.0]])
    bl = np.r_[-INF, -INF, -INF, -INF, -INF, -INF, -0.5]
    bu = np.r_[1.0, 1.0, 2.0, 2.0, 4.0, 2.0, 0.5]
    x_ref, flag, _ = daqp_solve(H, f, A, bl, bu)
    q = ours(H, A)
    x = q.solve(f, bl, bu)
    assert flag == 1 and q.status == OPTIMAL
    np.testing.assert_allclose(x, [1.0, 1.0], atol=TOL)
    np.testing.assert_allclose(x, x_ref, atol=TOL)
    assert q.active[0].size <= 2  # a linearly independent working set


def test_degenerate_random_with_duplicated_rows():
    rng = np.random.default_rng(8)
    for _ in range(30):
        n = int(rng.integers(2, 12))
        H, f, A, bl, bu = random_qp(rng, n, 6)
        # duplicate some rows (the same bounds) and add scaled copies
        A2 = np.vstack([A, A[:3], 2.0 * A[3:5]])
        bl2 = np.r_[bl, bl[n : n + 3], 2.0 * bl[n + 3 : n + 5]]
        bu2 = np.r_[bu, bu[n : n + 3], 2.0 * bu[n + 3 : n + 5]]
        x_ref, flag, _ = daqp_solve(H, f, A2, bl2, bu2)
        q = ours(H, A2)
        x = q.solve(f, bl2, bu2)
        assert flag == 1 and q.status == OPTIMAL
        np.testing.assert_allclose(x, x_ref, atol=TOL, rtol=0)
        # and warm again from that (degenerate) working set
        x = q.solve(f + 0.1, bl2, bu2)
        x_ref = daqp_solve(H, f + 0.1, A2, bl2, bu2)[0]
        np.testing.assert_allclose(x, x_ref, atol=TOL, rtol=0)


def test_equality_rows():
    rng = np.random.default_rng(21)
    for _ in range(20):
        n = int(rng.integers(3, 15))
        H, f, A, bl, bu = random_qp(rng, n, 4)
        bu[n] = bl[n] = 0.05  # one equality row
        bu[0] = bl[0] = 0.0  # one fixed variable
        x_ref, flag, _ = daqp_solve(H, f, A, bl, bu)
        q = ours(H, A)
        x = q.solve(f, bl, bu)
        assert flag == 1 and q.status == OPTIMAL
        np.testing.assert_allclose(x, x_ref, atol=TOL, rtol=0)
        assert abs(A[0] @ x - 0.05) < 1e-12 and x[0] == pytest.approx(0.0, abs=1e-12)
        # warm start with the equalities in the working set, then released
        x = q.solve(f, bl - 0.01 * (np.arange(bl.size) == n), bu)
        x_ref = daqp_solve(H, f, A, bl - 0.01 * (np.arange(bl.size) == n), bu)[0]
        np.testing.assert_allclose(x, x_ref, atol=TOL, rtol=0)


def test_iteration_limit_is_reported():
    rng = np.random.default_rng(2)
    H, f, A, bl, bu = random_qp(rng, 20, 10)
    q = DualQP(H, np.vstack([np.eye(20), A]), iter_limit=2)
    q.solve(f, bl, bu)
    assert q.status == ITERLIMIT and q.iterations == 2


def test_zero_row_is_rejected():
    with pytest.raises(ValueError, match="zero"):
        DualQP(np.eye(2), np.array([[1.0, 0.0], [0.0, 0.0]]))


def test_sparse_rows_rebuild_c():
    rng = np.random.default_rng(0)
    L = np.tril(np.ones((6, 6)))
    C = np.vstack([np.eye(6), L, rng.normal(size=(3, 6))])
    chain, rptr, ccol, cval = sparse_rows(C)
    rebuilt = np.zeros_like(C)
    for i in range(C.shape[0]):
        if chain[i] >= 0:
            rebuilt[i] = rebuilt[chain[i]]
        rebuilt[i, ccol[rptr[i] : rptr[i + 1]]] += cval[rptr[i] : rptr[i + 1]]
    np.testing.assert_allclose(rebuilt, C, atol=1e-15)
    assert rptr[-1] < np.count_nonzero(C)  # the cumulative sums are chained


def test_crossed_bounds_are_infeasible_as_in_daqp():
    from dualarm.control._qp import DualQP

    H = np.array([[2.0, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 1.0]])
    qp = DualQP(H, C)
    x = qp.solve(np.zeros(2), np.array([0.5]), np.array([0.2]))
    assert qp.status == -1 and np.all(np.isnan(x))
