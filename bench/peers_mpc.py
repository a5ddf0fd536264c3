"""MPC frameworks as peers: do-mpc (CasADi + IPOPT) and python-control's optimal control (SLSQP)."""

from __future__ import annotations

import math
import warnings

import numpy as np

from problem import DU_MAX, NAX, Q_W, R_W, U_MAX, U_MIN, P, T, axis_matrices


class DoMPC:
    """do-mpc (CasADi + IPOPT) on the linear discrete state-space model of servo + delay.

    State: the 12 plant states and the last command u(k-1) (3), input: the
    absolute command u.  Cost: sum (y - r)^2 over the horizon (stage + terminal
    term; the stage term at the current sample is fixed by the state),
    R (u_k - u_{k-1})^2 via do-mpc's rterm.  Constraints: input bounds (box)
    and nonlinear-constraint rows u - u_prev within the move limit.
    """

    name = "do-mpc"
    needs_state = True

    def __init__(self, r: np.ndarray, constrained: bool = True, ipopt_opts=None):
        import casadi as ca
        import do_mpc

        self.r = r
        Aax, Bax, Cax = axis_matrices()
        ns = Aax.shape[0]
        model = do_mpc.model.Model("discrete")
        xp = model.set_variable("_x", "xp", shape=(NAX * ns, 1))
        up = model.set_variable("_x", "u_prev", shape=(NAX, 1))
        u = model.set_variable("_u", "u", shape=(NAX, 1))
        ref = model.set_variable("_tvp", "ref", shape=(NAX, 1))
        Abig = np.kron(np.eye(NAX), Aax)
        Bbig = np.kron(np.eye(NAX), Bax[:, None])
        Cbig = np.kron(np.eye(NAX), Cax[None, :])
        model.set_rhs("xp", ca.DM(Abig) @ xp + ca.DM(Bbig) @ u)
        model.set_rhs("u_prev", u)
        e = ca.DM(Cbig) @ xp - ref
        model.set_expression("e2", ca.sumsqr(e))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        opts.update(ipopt_opts or {})
        mpc.settings.n_horizon = P
        mpc.settings.t_step = T
        mpc.settings.state_discretization = "discrete"
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts.update(opts)
        mpc.set_objective(lterm=Q_W * model.aux["e2"], mterm=Q_W * model.aux["e2"])
        mpc.set_rterm(u=R_W)
        if constrained:
            mpc.bounds["lower", "_u", "u"] = U_MIN * np.ones((NAX, 1))
            mpc.bounds["upper", "_u", "u"] = U_MAX * np.ones((NAX, 1))
            mpc.set_nl_cons("du_up", u - up, ub=DU_MAX)
            mpc.set_nl_cons("du_lo", up - u, ub=DU_MAX)
        tvp = mpc.get_tvp_template()

        def tvp_fun(t_now):
            k = int(np.rint(float(np.asarray(t_now).reshape(-1)[0]) / T))
            for i in range(P + 1):
                tvp["_tvp", i, "ref"] = self.r[min(k + i, self.r.shape[0] - 1)]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        self.mpc = mpc
        self.ns = NAX * ns
        self.reset()

    def reset(self, x0=None, u_prev=None, k=0):
        self.u = np.zeros(NAX) if u_prev is None else np.asarray(u_prev, float).copy()
        x = np.zeros(self.ns) if x0 is None else np.asarray(x0, float)
        self.mpc.reset_history()
        self.mpc.t0 = k * T
        self.mpc.x0 = np.concatenate([x, self.u])
        self.mpc.u0 = self.u.copy()
        self.mpc.set_initial_guess()
        self.last_move = np.zeros(NAX)
        self.fails = 0

    def step(self, x, ref=None):
        """``x``: the plant state (12,); the reference comes from the tvp function (preview of the same r)."""
        u = self.mpc.make_step(np.concatenate([x, self.u])).reshape(-1)
        self.last_iterations = self.mpc.solver_stats.get("iter_count")  # IPOPT's
        if not self.mpc.solver_stats.get("success", False):
            self.fails += 1
        self.last_move = u - self.u
        self.u = u
        return u


# ---------------------------------------------------------- python-control
class PyControlMPC:
    """python-control's optimal-control module (scipy.optimize) on the state-space model.

    python-control 0.10 has no compute_mpc; the nearest is
    ``control.optimal.solve_optimal_trajectory`` (shooting over the inputs,
    scipy SLSQP).  Its costs are time-invariant functions of (x, u), so the
    preview is brought in as states of the model: the state is [plant (12),
    u(k-1) (3), sin/cos oscillator (2), 1 (constant)], the input is the move
    du, and the tracking error y - r is a linear function of that state.
    """

    needs_state = True
    name = "python-control"
    how = "solve_optimal_trajectory (SLSQP), reference as oscillator states"

    def __init__(self, r, constrained=True):
        import control as ct
        import control.optimal as opt

        self.ct, self.opt = ct, opt
        Aax, Bax, Cax = axis_matrices()
        ns = Aax.shape[0]
        npl = NAX * ns
        nz = npl + NAX + 3
        th = 2 * np.pi / 2000
        Az = np.zeros((nz, nz))
        Bz = np.zeros((nz, NAX))
        Az[:npl, :npl] = np.kron(np.eye(NAX), Aax)
        Bu = np.kron(np.eye(NAX), Bax[:, None])
        Az[:npl, npl : npl + NAX] = Bu  # u(k) = u(k-1) + du(k)
        Bz[:npl] = Bu
        Az[npl : npl + NAX, npl : npl + NAX] = np.eye(NAX)
        Bz[npl : npl + NAX] = np.eye(NAX)
        o = npl + NAX
        Az[o : o + 2, o : o + 2] = [[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]]  # [sin, cos] advance
        Az[o + 2, o + 2] = 1.0
        E = np.zeros((NAX, nz))  # y - r
        E[:, :npl] = np.kron(np.eye(NAX), Cax[None, :])
        E[0, o] = -1.0
        E[1, o + 2] = 0.8
        E[2, o + 2] = -0.8
        self.nz, self.npl, self.o = nz, npl, o
        self.sys = ct.ss(Az, Bz, np.eye(nz), np.zeros((nz, NAX)), dt=T)
        Qz = Q_W * E.T @ E
        self.cost = opt.quadratic_cost(self.sys, Qz, R_W * np.eye(NAX))
        self.term = opt.quadratic_cost(self.sys, Qz, 0 * np.eye(NAX))
        self.timepts = np.arange(P + 1) * T
        self.cons = []
        if constrained:
            self.cons = [opt.input_range_constraint(self.sys, -DU_MAX * np.ones(NAX), DU_MAX * np.ones(NAX))]
            F = np.zeros((NAX, nz))
            F[:, npl : npl + NAX] = np.eye(NAX)
            # u(k+j) = u_prev(k+j) + du(k+j) in the box
            self.cons.append(opt.state_poly_constraint(self.sys, np.vstack([F, -F]), np.r_[np.full(NAX, U_MAX), np.full(NAX, -U_MIN)]))
        self.reset()

    def reset(self):
        self.u = np.zeros(NAX)
        self.k = 0
        self.last_move = np.zeros(NAX)
        self.guess = None
        self.fails = 0

    def _z0(self, x, u_prev, k):
        return np.concatenate([x, u_prev, [math.sin(2 * np.pi * k / 2000), math.cos(2 * np.pi * k / 2000), 1.0]])

    def _solve(self, x, u_prev, k):
        # the integral cost sums over all P + 1 time points: the input at the last one is free
        # (it moves nothing inside the horizon) and so comes out zero; the state cost at the first is fixed
        res = self.opt.solve_optimal_trajectory(
            self.sys, self.timepts, self._z0(x, u_prev, k), self.cost, self.cons, terminal_cost=None,
            initial_guess=self.guess, print_summary=False, minimize_method="SLSQP", minimize_options={"ftol": 1e-12, "maxiter": 500},
        )
        return res

    def first_move(self, x, u_prev, k):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.asarray(self._solve(x, u_prev, k).inputs)[:, 0]

    def step(self, x, ref=None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "unable to solve": counted below
            res = self._solve(x, self.u, self.k)
        self.last_iterations = getattr(res, "nit", None)  # SLSQP's
        if not res.success:
            self.fails += 1
        self.guess = np.hstack([res.inputs[:, 1:], np.zeros((NAX, 1))])
        du = np.asarray(res.inputs)[:, 0]
        self.last_move = du
        self.u = self.u + du
        self.k += 1
        return self.u
