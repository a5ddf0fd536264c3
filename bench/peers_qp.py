"""Constrained peers that solve the QDMC problem as a QP: daqp (from scratch and persistent), OSQP, cvxpy + OSQP."""

from __future__ import annotations

import warnings

import numpy as np

from peers_textbook import TextbookDMC
from problem import OSQP_SETTINGS


def _iterations(info) -> int | None:
    """daqp's iteration count from its info dict (None if it has none)."""
    it = info.get("iterations") if isinstance(info, dict) else None
    return None if it is None else int(it)


# ------------------------------------------------ constrained QP peers
class _QPPeer(TextbookDMC):
    """The textbook prediction plus a QP over dU (M*nu): the same problem as our QDMC."""

    def __init__(self, a, P, M, Q, R, du_max, u_min, u_max):
        super().__init__(a, P, M, Q, R)
        n = M * self.nu
        self.n = n
        self.du_max, self.u_min, self.u_max = du_max, u_min, u_max
        # cumulative sums of the moves: u(k+j) = u(k-1) + L_j dU
        self.L = np.kron(np.tril(np.ones((M, M))), np.eye(self.nu))
        self.lb = np.full(n, -du_max)
        self.ub = np.full(n, du_max)

    def box(self):
        return np.tile(self.u_min - self.u, self.M), np.tile(self.u_max - self.u, self.M)

    def step(self, y, ref):
        free = self.free_response(y)
        dU = self.solve(ref.reshape(-1) - free)
        return self.apply(dU[: self.nu].copy())


class DaqpSolve(_QPPeer):
    """daqp.solve from scratch every sample (dense dual active set)."""

    def __init__(self, *args):
        super().__init__(*args)
        import daqp

        self._solve = daqp.solve
        self.sense = np.zeros(2 * self.n, dtype=np.int32)
        self.fails = 0

    def solve(self, err):
        f = -self.AtQ @ err
        lo, hi = self.box()
        x, _, flag, info = self._solve(self.H, f, self.L, np.concatenate([self.ub, hi]), np.concatenate([self.lb, lo]), self.sense)
        self.last_iterations = _iterations(info)
        if flag not in (1, 2):
            self.fails += 1
        return np.asarray(x)


class DaqpModel(_QPPeer):
    """daqp.Model set up once, updated each sample (warm start from the last active set)."""

    def __init__(self, *args):
        super().__init__(*args)
        import daqp

        self._daqp = daqp
        self.sense = np.zeros(2 * self.n, dtype=np.int32)
        self.model = None
        self.fails = 0

    def reset(self):
        super().reset()
        self.model = None

    def solve(self, err):
        f = -self.AtQ @ err
        lo, hi = self.box()
        bu, bl = np.concatenate([self.ub, hi]), np.concatenate([self.lb, lo])
        if self.model is None:
            self.model = self._daqp.Model()
            self.model.setup(self.H, f, self.L, bu, bl, self.sense)
        else:
            self.model.update(f=f, bupper=bu, blower=bl)
        x, _, flag, info = self.model.solve()
        self.last_iterations = _iterations(info)
        if flag not in (1, 2):
            self.fails += 1
        return np.asarray(x)


class OSQPDirect(_QPPeer):
    """OSQP's own API: set up once, update(q, l, u) each sample, warm-started."""

    def __init__(self, *args, settings=None):
        super().__init__(*args)
        import osqp
        import scipy.sparse as sp

        self._osqp, self._sp = osqp, sp
        self.settings = dict(OSQP_SETTINGS if settings is None else settings)
        self.Pm = sp.triu(sp.csc_matrix(self.H), format="csc")
        self.Am = sp.vstack([sp.eye(self.n), sp.csc_matrix(self.L)], format="csc")
        self.fails = 0
        self.reset()

    def reset(self):
        super().reset()
        if not hasattr(self, "Pm"):
            return  # called by the base __init__; set up below
        lo, hi = self.box()
        self.solver = self._osqp.OSQP()
        self.solver.setup(self.Pm, np.zeros(self.n), self.Am, np.concatenate([self.lb, lo]), np.concatenate([self.ub, hi]), **self.settings)

    def solve(self, err):
        lo, hi = self.box()
        self.solver.update(q=-self.AtQ @ err, l=np.concatenate([self.lb, lo]), u=np.concatenate([self.ub, hi]))
        res = self.solver.solve(raise_error=False)
        self.last_iterations = int(res.info.iter)  # ADMM iterations
        if res.info.status_val != 1:
            self.fails += 1
        return np.asarray(res.x)


class CvxpyOSQP(TextbookDMC):
    """The problem written in cvxpy (parameters: free response, reference, last command), solved by OSQP."""

    def __init__(self, a, P, M, Q, R, du_max=None, u_min=None, u_max=None, settings=None):
        super().__init__(a, P, M, Q, R)
        import cvxpy as cp

        self.cp = cp
        nu, n = self.nu, M * self.nu
        self.settings = dict(OSQP_SETTINGS if settings is None else settings)
        self.dU = cp.Variable(n)
        self.free_p = cp.Parameter(P * self.ny)
        self.w_p = cp.Parameter(P * self.ny)
        self.u_p = cp.Parameter(nu)
        cost = Q * cp.sum_squares(self.A @ self.dU + self.free_p - self.w_p) + R * cp.sum_squares(self.dU)
        cons = []
        if du_max is not None:
            # two-sided bounds: `cp.abs(dU) <= du_max` is canonicalised with 150 extra variables, and OSQP then
            # failed to converge in 46 start-up samples at eps 1e-6
            cons += [self.dU <= du_max, self.dU >= -du_max]
        if u_min is not None:
            L = np.kron(np.tril(np.ones((M, M))), np.eye(nu))
            E = np.tile(np.eye(nu), (M, 1))
            u_seq = L @ self.dU + E @ self.u_p
            cons += [u_seq <= u_max, u_seq >= u_min]
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()
        self.fails = 0

    def reset(self):
        super().reset()
        self.solver_times = []
        if hasattr(self, "problem"):
            # a fresh problem object: drop the solver cache of the last run
            self.problem = self.cp.Problem(self.problem.objective, self.problem.constraints)

    def solve_at(self, free, w, u_prev):
        self.free_p.value = free
        self.w_p.value = w
        self.u_p.value = u_prev
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "Solution may be inaccurate": counted below
            self.problem.solve(solver="OSQP", warm_start=True, **self.settings)
        if self.problem.status != "optimal":
            self.fails += 1
        self.solver_times.append(self.problem.solver_stats.solve_time or 0.0)
        self.last_iterations = self.problem.solver_stats.num_iters
        return self.dU.value

    def step(self, y, ref):
        free = self.free_response(y)
        dU = self.solve_at(free, ref.reshape(-1), self.u)
        return self.apply(np.asarray(dU[: self.nu]).copy())
