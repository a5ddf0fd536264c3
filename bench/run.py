"""Benchmark our DMC / QDMC against the tools a user would otherwise pick (`make bench`).

One process run measures every entry on the same problem, prints one table and
writes bench/results.json and bench/RESULTS.md (``--smoke``: a few steps of
every entry whose library is importable, nothing written).

The problem (identical for every entry)
    3 independent axes, each a second-order servo (8 Hz, damping 0.7, exact
    ZOH discretisation at 1 ms) followed by a 2-sample measurement delay.
    Reference (paper preset, paper units): x = sin(2 pi k / 2000), y = -0.8,
    z = 0.8; the controller at sample k gets r(k+1..k+P).  P = M = 50,
    Q = 1, R = 0.01, plant and controller start at rest at 0.  DMC model:
    N = 300 samples of the unit step response of servo + delay, diagonal.
    Constrained variant: |du| <= 0.01 per sample and axis, -1.2 <= u <= 1.2,
    over the whole control horizon.

Timing: time.perf_counter_ns around the controller call only (for the peers
the call includes their own prediction update, as ours does).  The closed-loop
wall time also includes the plant simulation and the bookkeeping.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dualarm.control import DMC, QDMC
from dualarm.robot import servo_discretisation

HERE = Path(__file__).resolve().parent

# ----------------------------------------------------------------- problem
T = 1e-3
WN = 2 * np.pi * 8.0
ZETA = 0.7
DELAY = 2
NAX = 3
N_MODEL = 300
P = M = 50
Q_W = 1.0
R_W = 0.01
DU_MAX = 0.01
U_MIN, U_MAX = -1.2, 1.2
SAMPLES = 2000
DOMPC_SAMPLES = 100
PYCONTROL_SAMPLES = 2
MID = 1000  # the mid-run state of the equivalence check
UNCON_TOL = 1e-6
OSQP_TOL = 1e-4
# OSQP settings of the timed entries, the same for cvxpy and the direct API: tight enough that
# the closed loop stays within 1e-4 of ours (eps 1e-6 and polishing; polishing alone at
# eps 1e-5 picks wrong active sets in the saturated start-up)
OSQP_SETTINGS = dict(eps_abs=1e-6, eps_rel=1e-6, max_iter=20000, polishing=True, verbose=False)
# what cvxpy passes to OSQP by default (and it does not polish a warm-started re-solve)
OSQP_CVXPY_DEFAULTS = dict(eps_abs=1e-5, eps_rel=1e-5, max_iter=10000, polishing=False, verbose=False)
# untimed equivalence solves: tight
OSQP_TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True, verbose=False)
BIG = 1e30


def axis_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One axis: state [q, q', q(k-1), q(k-2)], y(k) = q(k-2).  Returns A (4x4), B (4,), C (4,)."""
    phi, gam = servo_discretisation(WN, ZETA, T)
    n = 2 + DELAY
    A = np.zeros((n, n))
    A[:2, :2] = phi
    A[2, 0] = 1.0
    for i in range(3, n):
        A[i, i - 1] = 1.0
    B = np.zeros(n)
    B[:2] = gam
    C = np.zeros(n)
    C[-1] = 1.0
    return A, B, C


class Plant:
    """The 3 axes, exact: x(k+1) = A x(k) + B u(k), y(k) = C x(k)."""

    def __init__(self):
        self.A, self.B, self.C = axis_matrices()
        self.X = np.zeros((NAX, self.A.shape[0]))

    def reset(self):
        self.X[:] = 0.0

    @property
    def y(self) -> np.ndarray:
        return self.X @ self.C

    @property
    def state(self) -> np.ndarray:
        return self.X.reshape(-1).copy()

    def step(self, u) -> None:
        self.X = self.X @ self.A.T + np.asarray(u, dtype=float)[:, None] * self.B[None, :]


def step_model(n: int = N_MODEL) -> np.ndarray:
    """(n, 3, 3) diagonal unit step response of servo + delay: a[i] = y(i+1)."""
    A, B, C = axis_matrices()
    x = np.zeros(A.shape[0])
    s = np.empty(n)
    for i in range(n):
        x = A @ x + B
        s[i] = C @ x
    a = np.zeros((n, NAX, NAX))
    for i in range(NAX):
        a[:, i, i] = s
    return a


def reference(n: int) -> np.ndarray:
    """Rows r(0) .. r(n + P): r(k) = (sin(2 pi k / 2000), -0.8, 0.8) (extended past 2000)."""
    k = np.arange(n + P + 1)
    r = np.empty((k.size, NAX))
    r[:, 0] = np.sin(2 * np.pi * k / 2000)
    r[:, 1] = -0.8
    r[:, 2] = 0.8
    return r


def free_from_state(x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """Exact free response y(k+1..k+P) (time-major, (P*3,)) from plant state x(k) with u held at u(k-1)."""
    A, B, C = axis_matrices()
    X = x.reshape(NAX, -1).copy()
    out = np.empty((P, NAX))
    for i in range(P):
        X = X @ A.T + u_prev[:, None] * B[None, :]
        out[i] = X @ C
    return out.reshape(-1)


def free_response_maps() -> tuple[np.ndarray, np.ndarray]:
    """free_from_state as matrices: free = Ox @ x + Gu @ u_prev."""
    nx = NAX * axis_matrices()[0].shape[0]
    Ox = np.column_stack([free_from_state(e, np.zeros(NAX)) for e in np.eye(nx)])
    Gu = np.column_stack([free_from_state(np.zeros(nx), e) for e in np.eye(NAX)])
    return Ox, Gu


# ----------------------------------------------------- the textbook DMC
def textbook_dynamic_matrix(a: np.ndarray, P: int, M: int) -> np.ndarray:
    N, ny, nu = a.shape
    A = np.zeros((P * ny, M * nu))
    for i in range(P):
        for j in range(min(i + 1, M)):
            A[i * ny : (i + 1) * ny, j * nu : (j + 1) * nu] = a[i - j]
    return A


class TextbookDMC:
    """Plain-numpy DMC as a typical user writes it: gain precomputed, prediction vector rolled."""

    name = "textbook"

    def __init__(self, a, P, M, Q, R):
        self.N, self.ny, self.nu = a.shape
        self.P, self.M = P, M
        self.A = textbook_dynamic_matrix(a, P, M)
        Qm = Q * np.eye(P * self.ny)
        Rm = R * np.eye(M * self.nu)
        self.H = self.A.T @ Qm @ self.A + Rm
        self.AtQ = self.A.T @ Qm
        K = np.linalg.solve(self.H, self.AtQ)
        self.K1 = K[: self.nu]
        self.S = a.reshape(self.N * self.ny, self.nu)
        self.reset()

    def reset(self):
        self.pred = np.zeros(self.N * self.ny)
        self.u = np.zeros(self.nu)
        self.last_move = np.zeros(self.nu)

    def free_response(self, y):
        """Correct with the measurement, shift one sample (last value held); returns y_P0 (P*ny,)."""
        ny = self.ny
        e = y - self.pred[:ny]
        pred = np.roll(self.pred + np.tile(e, self.N), -ny)
        pred[-ny:] = pred[-2 * ny : -ny]
        self.pred = pred
        return pred[: self.P * ny]

    def apply(self, du):
        self.pred = self.pred + self.S @ du
        self.u = self.u + du
        self.last_move = du
        return self.u

    def step(self, y, ref):
        free = self.free_response(y)
        du = self.K1 @ (ref.reshape(-1) - free)
        return self.apply(du)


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
        x, _, flag, _ = self._solve(self.H, f, self.L, np.concatenate([self.ub, hi]), np.concatenate([self.lb, lo]), self.sense)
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
        x, _, flag, _ = self.model.solve()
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
        return self.dU.value

    def step(self, y, ref):
        free = self.free_response(y)
        dU = self.solve_at(free, ref.reshape(-1), self.u)
        return self.apply(np.asarray(dU[: self.nu]).copy())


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
        if not self.mpc.solver_stats.get("success", False):
            self.fails += 1
        self.last_move = u - self.u
        self.u = u
        return u


# ------------------------------------------------------------ the runner
def close_loop(ctrl, n: int, r: np.ndarray) -> dict:
    """Closed loop on the exact plant; returns per-step controller times (us) and the trajectories."""
    plant = Plant()
    if isinstance(ctrl, DMC):
        ctrl.reset(np.zeros(NAX), np.zeros(NAX))  # ours: at rest at y0 = 0 with u0 = 0
    else:
        ctrl.reset()
    needs_state = getattr(ctrl, "needs_state", False)
    times = np.empty(n)
    du = np.empty((n, NAX))
    u_hist = np.empty((n, NAX))
    y_hist = np.empty((n + 1, NAX))
    t_total = time.perf_counter()
    for k in range(n):
        y = plant.y
        y_hist[k] = y
        arg = plant.state if needs_state else y
        ref = r[k + 1 : k + 1 + P]
        t0 = time.perf_counter_ns()
        u = ctrl.step(arg, ref)
        times[k] = (time.perf_counter_ns() - t0) * 1e-3
        du[k] = ctrl.last_move
        u_hist[k] = u
        plant.step(u)
    y_hist[n] = plant.y
    total = time.perf_counter() - t_total
    err = y_hist[1:] - r[1 : n + 1]
    return {
        "times": times,
        "du": du,
        "u": u_hist,
        "y": y_hist,
        "closed_loop_s": total,
        "rms": float(np.sqrt(np.mean(err**2))),
        "rms_axes": np.sqrt(np.mean(err**2, axis=0)).tolist(),
    }


def stats(times: np.ndarray) -> dict:
    return {
        "median_us": float(np.median(times)),
        "p99_us": float(np.percentile(times, 99)),
        "max_us": float(times.max()),
        "max_after_first_us": float(times[1:].max()) if times.size > 1 else float("nan"),
        "worst_sample": int(np.argmax(times)),
    }


def have(mod: str) -> bool:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features on import
            importlib.import_module(mod)
        return True
    except Exception:
        return False


def version(mod: str) -> str | None:
    try:
        from importlib.metadata import version as v

        return v(mod)
    except Exception:
        return None


# ------------------------------------------------------------ equivalence
class quiet_stdout:
    """Silence C-level prints on fd 1 (OSQP's polishing message ignores verbose=False)."""

    def __enter__(self):
        import os

        sys.stdout.flush()
        self._os = os
        self._saved = os.dup(1)
        self._null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._null, 1)

    def __exit__(self, *exc):
        os = self._os
        os.dup2(self._saved, 1)
        os.close(self._saved)
        os.close(self._null)
        return False


def unconstrained_first_moves(a: np.ndarray, r: np.ndarray, names: list[str], mid: int) -> dict:
    """First move of every unconstrained formulation at two states, against ours.

    State 1: rest at 0, sample 0.  State 2: sample ``mid`` of our DMC's closed
    loop.  The DMC-form peers (textbook, cvxpy, OSQP, daqp) get our free
    response at that sample; the state-space ones (do-mpc) get the plant
    state and are compared with our first-move gain applied to the exact free
    response of that state (our closed-loop move differs from it only by the
    N = 300 model truncation, reported separately).
    """
    ours = DMC(a, P, M, Q=Q_W, R=R_W)
    txt = TextbookDMC(a, P, M, Q_W, R_W)
    states = []
    plant = Plant()
    ours.reset(np.zeros(NAX), np.zeros(NAX))
    txt.reset()
    u_prev = np.zeros(NAX)
    max_txt = 0.0
    max_trunc, k_trunc = 0.0, 0
    Ox, Gu = free_response_maps()
    for k in range(mid + 1):
        y = plant.y
        ref = r[k + 1 : k + 1 + P]
        x = plant.state
        u = ours.step(y, ref)
        txt.step(y, ref)
        max_txt = max(max_txt, float(np.max(np.abs(ours.last_move - txt.last_move))))
        # what ours' gain does with the exact free response of this state (an exact-model MPC)
        du_ex = ours._K1 @ (ref.reshape(-1) - (Ox @ x + Gu @ u_prev))
        dt = float(np.max(np.abs(ours.last_move - du_ex)))
        if dt > max_trunc:
            max_trunc, k_trunc = dt, k
        if k in (0, mid):
            w = ref.reshape(-1)
            free = ours.free_response.reshape(-1)
            du = ours.last_move.copy()
            du_exact = ours._K1 @ (w - free_from_state(x, u_prev))
            states.append({"k": k, "x": x, "u_prev": u_prev.copy(), "free": free, "w": w, "du": du,
                           "du_exact": du_exact, "du_text": txt.last_move.copy()})
        u_prev = np.asarray(u, float).copy()
        plant.step(u)
    out: dict = {"states": [s["k"] for s in states], "peers": {}}
    out["peers"]["textbook numpy DMC"] = {
        "max_abs_diff": max(float(np.max(np.abs(s["du_text"] - s["du"]))) for s in states),
        "max_abs_diff_closed_loop": max_txt,
        "how": f"same closed loop, all {mid + 1} samples",
    }
    out["model_truncation"] = {"at_mid": float(np.max(np.abs(states[-1]["du"] - states[-1]["du_exact"]))), "max_closed_loop": max_trunc, "worst_sample": k_trunc}
    H = txt.H
    AtQ = txt.AtQ
    n = M * NAX

    def record(name, fn, how, exact=False, only_first=False):
        diffs = []
        for s in states[:1] if only_first else states:
            du = np.asarray(fn(s), float)
            ref_du = s["du_exact"] if exact else s["du"]
            diffs.append(float(np.max(np.abs(du - ref_du))))
        out["peers"][name] = {"max_abs_diff": max(diffs), "per_state": diffs, "how": how}

    if "daqp" in names or "daqp-model" in names:
        import daqp

        def f_daqp(s):
            x, _, flag, _ = daqp.solve(H, -AtQ @ (s["w"] - s["free"]), np.zeros((0, n)), np.full(n, BIG), np.full(n, -BIG), np.zeros(n, dtype=np.int32))
            return np.asarray(x)[:NAX]

        record("daqp (no constraints)", f_daqp, "daqp.solve, bounds +-1e30")
    if "osqp" in names and have("osqp"):
        import osqp
        import scipy.sparse as sp

        def f_osqp(s):
            solver = osqp.OSQP()
            solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), -AtQ @ (s["w"] - s["free"]), sp.eye(n, format="csc"),
                         np.full(n, -np.inf), np.full(n, np.inf), **OSQP_TIGHT)
            with quiet_stdout():
                return solver.solve().x[:NAX]

        record("OSQP (no constraints)", f_osqp, "osqp API, eps 1e-10, polished")
    if "cvxpy" in names and have("cvxpy") and have("osqp"):
        cv = CvxpyOSQP(a, P, M, Q_W, R_W, settings=OSQP_TIGHT)

        def f_cv(s):
            with quiet_stdout():
                return cv.solve_at(s["free"], s["w"], s["u_prev"])[:NAX]

        record("cvxpy + OSQP (no constraints)", f_cv, "cvxpy, OSQP eps 1e-10, polished")
    if "do-mpc" in names and have("do_mpc"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dm = DoMPC(r, constrained=False, ipopt_opts={"ipopt.tol": 1e-12})

        def f_dm(s):
            dm.reset(s["x"], s["u_prev"], s["k"])
            dm.step(s["x"])
            return dm.last_move

        record("do-mpc / IPOPT (no constraints)", f_dm, "state-space model, exact state; vs ours' gain on the exact free response", exact=True)
    if "python-control" in names and have("control"):
        pc = PyControlMPC(r, constrained=False)
        record("python-control (no constraints)", lambda s: pc.first_move(s["x"], s["u_prev"], s["k"]), pc.how + "; at rest only (35 s a solve)",
               exact=True, only_first=True)
    return out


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
        if not res.success:
            self.fails += 1
        self.guess = np.hstack([res.inputs[:, 1:], np.zeros((NAX, 1))])
        du = np.asarray(res.inputs)[:, 0]
        self.last_move = du
        self.u = self.u + du
        self.k += 1
        return self.u


# ------------------------------------------------------------ the paper scenario
def paper_scenario() -> dict:
    from dualarm import load_scenario, simulate
    from dualarm.report.metrics import without_timing
    from dualarm.sim.cell import build_cell
    from dualarm.sim.closed_loop import make_controller, run_loop
    from dualarm.sim.identify import identify_step_response

    sc = load_scenario("paper")
    sim_s = sc.samples * sc.timing.period_s
    from dualarm.control import tune_pid

    # the first run loads numba's cached kernels and tunes the PID (remembered per model after it)
    t0 = time.perf_counter()
    first = simulate(sc)
    wall_first = time.perf_counter() - t0
    a00 = np.ascontiguousarray(first.step_response[:, 0, 0])
    t0 = time.perf_counter()
    tune_pid(a00, sc.timing.period_s)
    tune_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_default = simulate(sc)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_python = simulate(sc, engine="python")
    wall_py = time.perf_counter() - t0
    d = sc.dmc
    t0 = time.perf_counter()
    cell = build_cell(sc)
    t1 = time.perf_counter()
    a = identify_step_response(cell.slave_plant(), cell.q_slave_home, d.model_length, d.identification_step_mm * 1e-3, cell.T_w_task[:3, :3],
                               outputs="position", step_rad=math.radians(d.identification_step_deg))
    t2 = time.perf_counter()
    loops = {}
    for engine in ("python", "compiled"):
        walls, runs = [], []
        for _ in range(1 if engine == "python" else 5):
            ctrl = make_controller("dmc", cell, a)
            t3 = time.perf_counter()
            runs.append(run_loop(cell, ctrl, "dmc", sc.seed, "position", engine=engine))
            walls.append(time.perf_counter() - t3)
        st = np.asarray(runs[-1].step_time_s) * 1e6
        loop = float(np.median(walls))
        loops[engine] = {
            "repeats": len(walls),
            "loop_wall_s": loop,
            "loop_realtime": sim_s / loop,
            "loop_per_sample_us": loop / st.size * 1e6,
            "controller_in_loop": stats(st),
            "controller_share_of_loop": float(st.sum() * 1e-6 / loop),
            "run": runs[-1],
        }
    rp, rc = loops["python"].pop("run"), loops["compiled"].pop("run")
    fields = ("reference", "actual", "predicted", "command", "q_slave", "q_master", "deviation_estimate", "orientation_error_rad")
    max_diff = max(float(np.nanmax(np.abs(getattr(rp, f) - getattr(rc, f)))) for f in fields)

    def rel_diff(x, y):
        if isinstance(x, dict):
            return max([rel_diff(x[k], y[k]) for k in x] or [0.0])
        if isinstance(x, float):
            return abs(x - y) / max(abs(y), 1e-12)
        return 0.0

    metrics_diff = rel_diff(without_timing(res_default.metrics), without_timing(res_python.metrics))
    return {
        "simulated_s": sim_s,
        "controllers": list(sc.run.controllers),
        "end_to_end_first_wall_s": wall_first,
        "pid_tuning_s": tune_s,
        "end_to_end_wall_s": wall,
        "end_to_end_realtime": sim_s / wall,
        "end_to_end_python_wall_s": wall_py,
        "build_cell_s": t1 - t0,
        "identify_s": t2 - t1,
        "engines": loops,
        "speedup_compiled": loops["python"]["loop_wall_s"] / loops["compiled"]["loop_wall_s"],
        "max_abs_diff_runs": max_diff,
        "max_rel_diff_metrics": metrics_diff,
    }


# ------------------------------------------------------------------ main
ENTRIES = ["dmc", "textbook", "qdmc", "daqp", "daqp-model", "osqp", "osqp-loose", "cvxpy", "do-mpc", "python-control", "paper"]
LIB = {"osqp": ["osqp"], "osqp-loose": ["osqp"], "cvxpy": ["cvxpy", "osqp"], "do-mpc": ["do_mpc", "casadi"], "python-control": ["control"], "daqp": ["daqp"], "daqp-model": ["daqp"]}
LABEL = {
    "dmc": "ours DMC.step",
    "textbook": "textbook numpy DMC",
    "qdmc": "ours QDMC.step",
    "daqp": "daqp.solve from scratch",
    "daqp-model": "daqp.Model persistent",
    "osqp": "OSQP direct (update, warm)",
    "osqp-loose": "OSQP direct, cvxpy's default eps",
    "cvxpy": "cvxpy + OSQP (DPP, warm)",
    "do-mpc": "do-mpc (CasADi + IPOPT)",
    "python-control": "python-control optimal (SLSQP)",
}
CONSTRAINED = {"qdmc", "daqp", "daqp-model", "osqp", "osqp-loose", "cvxpy", "do-mpc", "python-control"}


def build(name: str, a: np.ndarray, r: np.ndarray):
    lim = (DU_MAX, U_MIN, U_MAX)
    if name == "dmc":
        return DMC(a, P, M, Q=Q_W, R=R_W)
    if name == "qdmc":
        return QDMC(a, P, M, Q=Q_W, R=R_W, du_max=DU_MAX, u_min=U_MIN, u_max=U_MAX)
    if name == "textbook":
        return TextbookDMC(a, P, M, Q_W, R_W)
    if name == "daqp":
        return DaqpSolve(a, P, M, Q_W, R_W, *lim)
    if name == "daqp-model":
        return DaqpModel(a, P, M, Q_W, R_W, *lim)
    if name == "osqp":
        return OSQPDirect(a, P, M, Q_W, R_W, *lim)
    if name == "osqp-loose":
        return OSQPDirect(a, P, M, Q_W, R_W, *lim, settings=OSQP_CVXPY_DEFAULTS)
    if name == "cvxpy":
        return CvxpyOSQP(a, P, M, Q_W, R_W, *lim)
    if name == "do-mpc":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return DoMPC(r, constrained=True)
    if name == "python-control":
        return PyControlMPC(r, constrained=True)
    raise ValueError(name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=SAMPLES, help="closed-loop samples per entry (default 2000)")
    ap.add_argument("--smoke", action="store_true", help="a few steps of every importable entry; writes nothing")
    ap.add_argument("--only", nargs="+", choices=ENTRIES, metavar="NAME", help=f"run only these entries: {', '.join(ENTRIES)}")
    args = ap.parse_args(argv)
    # every matrix here is small: BLAS threads only add latency (threaded OpenBLAS
    # took milliseconds for a 3x3 LAPACK call on this busy 2-core machine); the
    # same single thread for every entry
    with threadpool_limits(limits=1, user_api="blas"):
        return _main(args)


def _main(args) -> int:
    smoke = args.smoke
    names = list(args.only) if args.only else list(ENTRIES)
    if smoke and not args.only:
        names.remove("paper")
        names.remove("python-control")  # 35 s a step
    n = 5 if smoke else args.samples
    missing = {}
    for nm in list(names):
        libs = [m for m in LIB.get(nm, []) if not have(m)]
        if libs:
            names.remove(nm)
            missing[nm] = ", ".join(libs)
    if smoke:
        missing = {}  # smoke: skip silently
    a = step_model()
    assert a[0, 0, 0] == 0.0 and a[1, 0, 0] == 0.0 and a[2, 0, 0] > 0.0
    r = reference(max(n, MID + 1) + P + 2)
    entry_samples = {nm: n for nm in names}
    if "do-mpc" in entry_samples:
        entry_samples["do-mpc"] = min(n, 3 if smoke else DOMPC_SAMPLES)
    if "python-control" in entry_samples:
        entry_samples["python-control"] = min(n, 2 if smoke else PYCONTROL_SAMPLES)

    runs: dict = {}
    setup_s: dict = {}
    DMC(a, P, M, Q=Q_W, R=R_W).step(np.zeros(NAX), r[1 : 1 + P])  # warm-up (first LAPACK calls), so set-up times compare
    for nm in [x for x in names if x != "paper"]:
        t0 = time.perf_counter()
        ctrl = build(nm, a, r)
        setup_s[nm] = time.perf_counter() - t0
        with quiet_stdout():  # OSQP prints "Polishing not needed" whatever verbose says
            runs[nm] = close_loop(ctrl, entry_samples[nm], r)
        runs[nm]["fails"] = int(getattr(ctrl, "fails", 0) or getattr(ctrl, "fallbacks", 0))
        if nm == "qdmc":
            runs[nm]["fallbacks"] = ctrl.fallbacks
        if getattr(ctrl, "solver_times", None):
            runs[nm]["inner_solver_median_us"] = float(np.median(ctrl.solver_times) * 1e6)

    eq = unconstrained_first_moves(a, r, names, min(MID, max(n - 1, 1)) if not smoke else 3)

    # constrained closed loops against ours
    if "qdmc" in runs:
        base = runs["qdmc"]
        for nm in [x for x in ENTRIES if x in CONSTRAINED and x != "qdmc"]:
            if nm in runs:
                k = entry_samples[nm]
                d = float(np.max(np.abs(runs[nm]["du"][:k] - base["du"][:k])))
                e_b = runs["qdmc"]["y"][1 : k + 1] - r[1 : k + 1]
                rms_b = float(np.sqrt(np.mean(e_b**2)))
                runs[nm]["vs_ours"] = {"max_du_diff": d, "rms": runs[nm]["rms"], "rms_ours_same_samples": rms_b, "rms_diff": abs(runs[nm]["rms"] - rms_b)}
    paper = paper_scenario() if "paper" in names else None

    # -------------------------------------------------------------- report
    rows = []
    for nm in runs:
        ours = "qdmc" if nm in CONSTRAINED else "dmc"
        st = stats(runs[nm]["times"])
        ratio = st["median_us"] / stats(runs[ours]["times"])["median_us"] if ours in runs else None
        rows.append({"entry": nm, "label": LABEL[nm], "constrained": nm in CONSTRAINED, "samples": entry_samples[nm], **st,
                     "closed_loop_s": runs[nm]["closed_loop_s"], "setup_s": setup_s[nm], "x_ours": ratio, "ours": ours,
                     "rms": runs[nm]["rms"], "solver_failures": runs[nm]["fails"],
                     **({"inner_solver_median_us": runs[nm]["inner_solver_median_us"]} if "inner_solver_median_us" in runs[nm] else {}), **({"vs_ours": runs[nm]["vs_ours"]} if "vs_ours" in runs[nm] else {})})
    lines = table(rows)
    print("\n".join(lines))
    print()
    eq_lines = equivalence_lines(eq, runs)
    print("\n".join(eq_lines))
    if paper:
        print()
        print("\n".join(paper_lines(paper)))
    for nm, libs in missing.items():
        print(f"skipped {nm}: {libs} not importable")
    vers = versions()
    print()
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items() if v))
    if smoke:
        return 0
    meta = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor(),
            "samples": n, "do_mpc_samples": entry_samples.get("do-mpc"), "python_control_samples": entry_samples.get("python-control"),
            "P": P, "M": M, "N": N_MODEL, "Q": Q_W, "R": R_W, "du_max": DU_MAX, "u_box": [U_MIN, U_MAX],
            "osqp_settings": OSQP_SETTINGS, "entries": names, "skipped": missing, "versions": vers}
    out = {"meta": meta, "results": rows, "equivalence": eq, "paper_scenario": paper}
    (HERE / "results.json").write_text(json.dumps(out, indent=2, default=float) + "\n")
    (HERE / "RESULTS.md").write_text(results_md(meta, lines, eq_lines, paper, missing, rows, eq) + "\n")
    print(f"\nwrote {HERE / 'results.json'} and {HERE / 'RESULTS.md'}")
    import sweep_bench  # the sweep entries: a section of their own in RESULTS.md (rerun on a full run, else kept)

    sweep_bench.after_bench(rerun=not args.only)
    return 0


def table(rows) -> list[str]:
    head = (f"{'entry':34s} {'problem':7s} {'samples':>7s} {'median us':>11s} {'p99 us':>11s} {'max us':>11s} {'max k>0':>11s} "
            f"{'loop s':>7s} {'x ours':>9s} {'RMS err':>8s} {'fails':>5s}")
    out = [head, "-" * len(head)]
    for r in rows:
        x = f"{r['x_ours']:9.2f}" if r["x_ours"] is not None else "        -"
        prob = "constr" if r["constrained"] else "uncon"
        out.append(f"{r['label']:34s} {prob:7s} {r['samples']:7d} {r['median_us']:11.1f} {r['p99_us']:11.1f} {r['max_us']:11.1f} "
                   f"{r['max_after_first_us']:11.1f} {r['closed_loop_s']:7.2f} {x} {r['rms']:8.5f} {r['solver_failures']:5d}")
    out.append("x ours: median over ours' median (DMC.step for unconstrained rows, QDMC.step for constrained rows); "
               "max k>0: worst sample but the first; fails: solves not reported optimal (ours: fallbacks).")
    return out


def equivalence_lines(eq, runs) -> list[str]:
    out = [f"Equivalence, unconstrained: largest |first move - ours| at samples {eq['states']} (bound {UNCON_TOL:g})"]
    for nm, d in eq["peers"].items():
        extra = f", closed loop {d['max_abs_diff_closed_loop']:.2e}" if "max_abs_diff_closed_loop" in d else ""
        ok = "ok" if d["max_abs_diff"] <= UNCON_TOL else "FAIL"
        out.append(f"  {nm:34s} {d['max_abs_diff']:.2e}{extra}  {ok}   ({d['how']})")
    mt = eq["model_truncation"]
    out.append(f"  model truncation (N = {N_MODEL}): ours' move vs ours' gain on the exact free response of the plant state: "
               f"{mt['at_mid']:.2e} at sample {eq['states'][-1]}, {mt['max_closed_loop']:.2e} max over samples 0..{eq['states'][-1]} "
               f"(at sample {mt['worst_sample']})")
    cons = [(nm, r["vs_ours"]) for nm, r in runs.items() if "vs_ours" in r]
    if cons:
        out.append("Equivalence, constrained closed loops vs ours QDMC.step: largest |du - du_ours| over the run, RMS tracking error")
        for nm, v in cons:
            bound = f"(bound {OSQP_TOL:g})" if nm in ("osqp", "osqp-loose", "cvxpy") else ""
            out.append(f"  {LABEL[nm]:34s} max |ddu| {v['max_du_diff']:.2e}  RMS {v['rms']:.6f} vs ours {v['rms_ours_same_samples']:.6f} "
                       f"(diff {v['rms_diff']:.1e}) {bound}")
    return out


def paper_lines(p) -> list[str]:
    py, cp = p["engines"]["python"], p["engines"]["compiled"]
    out = [
        f"Paper scenario (two Puma 560, IK every sample, {p['simulated_s']:.1f} s simulated = 2000 samples):",
        f"  simulate() end to end ({' + '.join(p['controllers'])}, incl. building the cell, identification, metrics): "
        f"{p['end_to_end_wall_s']:.3f} s wall = {p['end_to_end_realtime']:.1f} simulated s per wall s "
        f"(Python loop: {p['end_to_end_python_wall_s']:.2f} s); the first run in a process also loads numba's cached kernels "
        f"and tunes the PID ({p['pid_tuning_s']:.2f} s, remembered per model): {p['end_to_end_first_wall_s']:.2f} s",
        f"  set-up: build_cell {p['build_cell_s']:.3f} s, identify {p['identify_s']:.3f} s",
    ]
    for name, e in (("Python loop", py), ("compiled loop", cp)):
        c = e["controller_in_loop"]
        out.append(
            f"  {name:14s} DMC: {1e3 * e['loop_wall_s']:.1f} ms (median of {e['repeats']}) = {e['loop_realtime']:.1f}x real time, "
            f"{e['loop_per_sample_us']:.1f} us a sample; DMC step inside: median {c['median_us']:.2f} us, p99 {c['p99_us']:.2f}, "
            f"max {c['max_us']:.1f} ({100 * e['controller_share_of_loop']:.0f} % of the loop)"
        )
    out.append(f"  compiled / Python: {p['speedup_compiled']:.0f}x faster; results: largest |difference| of the recorded arrays "
               f"{p['max_abs_diff_runs']:.1e} (m, rad), of the metrics {p['max_rel_diff_metrics']:.1e} relative")
    return out


def versions() -> dict:
    mods = ["numpy", "scipy", "daqp", "osqp", "cvxpy", "do-mpc", "casadi", "control"]
    v = {"python": platform.python_version()}
    for m in mods:
        v[m] = version(m)
    return v


def results_md(meta, lines, eq_lines, paper, missing, rows, eq) -> str:
    from textwrap import dedent

    md = [
        "# Benchmark: our DMC / QDMC against the usual tools",
        "",
        f"Written by `make bench` (`bench/run.py`), one process run, Python {meta['python']} on {meta['machine']}. "
        "All figures below come from that one run.",
        "",
        "## The problem (identical for every entry)",
        "",
        "- 3 independent axes, each a second-order servo (8 Hz, damping 0.7, exact ZOH at 1 ms) followed by a 2-sample measurement delay.",
        "- Reference (paper preset, paper units): x = sin(2 pi k / 2000), y = -0.8, z = 0.8; the controller at sample k gets r(k+1..k+50).",
        f"- P = M = {P}, Q = {Q_W:g}, R = {R_W:g}; plant and controller start at rest at 0; {meta['samples']} closed-loop samples on the exact plant.",
        f"- DMC model: N = {N_MODEL} samples of the unit step response of servo + delay (a_1 = a_2 = 0), diagonal (300, 3, 3).",
        f"- Constrained variant: |du| <= {DU_MAX:g} per sample and axis, {U_MIN:g} <= u <= {U_MAX:g}, over the whole control horizon (150 variables, 300 two-sided constraints).",
        "",
        "Per-step times: `time.perf_counter_ns` around the controller call only (for the peers the call includes their own "
        "prediction update, as ours does). \"loop s\": closed-loop wall time including the plant simulation. "
        "\"x ours\": median over ours' median, against `DMC.step` for unconstrained rows and `QDMC.step` for constrained rows.",
        "",
        "## Results",
        "",
        "| entry | problem | samples | median (us) | p99 (us) | max (us) | max k>0 (us) | loop (s) | set-up (s) | x ours | RMS error | fails |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        x = f"{r['x_ours']:.2f}" if r["x_ours"] is not None else "-"
        md.append(f"| {r['label']} | {'constrained' if r['constrained'] else 'unconstrained'} | {r['samples']} | {r['median_us']:.1f} | "
                  f"{r['p99_us']:.1f} | {r['max_us']:.1f} | {r['max_after_first_us']:.1f} | {r['closed_loop_s']:.2f} | {r['setup_s']:.2f} | {x} | "
                  f"{r['rms']:.5f} | {r['solver_failures']} |")
    md += ["", "RMS error: of y(k) - r(k) over the samples run, all three axes (the y and z steps of 0.8 dominate it).", ""]
    md += ["## Equivalence check", "", "```", *eq_lines, "```", ""]
    md += [
        "Unconstrained: every formulation solved once at the same state (rest at sample 0, and a mid-run state of our DMC's closed loop). "
        "The DMC-form QPs (daqp, OSQP, cvxpy) get our free response; the state-space formulations get the plant state and are compared with "
        "our first-move gain `_K1` applied to the exact free response of that state. The textbook DMC runs in the same closed loop as ours "
        "and is compared at every sample. Constrained: each entry's own closed loop, compared with ours sample by sample.",
        "",
    ]
    if paper:
        md += ["## The paper scenario end to end", "", "```", *paper_lines(paper), "```", ""]
    md += ["## Notes", ""]
    md += notes(meta, rows, eq, missing, paper)
    md += ["", "## Versions", "", ", ".join(f"{k} {v}" for k, v in meta["versions"].items() if v), ""]
    return "\n".join(md)


def notes(meta, rows, eq, missing, paper) -> list[str]:
    by = {r["entry"]: r for r in rows}
    peers = eq["peers"]
    out = []
    mt = eq["model_truncation"]
    out.append(f"- Model truncation: with N = {N_MODEL} the step response has not settled (a_300 = 1 + 3.4e-5: the 4.6 % overshoot of "
               "damping 0.7 decays as exp(-35 t)), and with R = 0.01 the first moves are large (6.2 in y and z at sample 0). Our "
               "closed-loop move therefore differs from an exact-model MPC (our gain `_K1` on the exact free response of the plant "
               f"state) by up to {mt['max_closed_loop']:.1e} (sample {mt['worst_sample']}, when the first big moves leave the model "
               f"window), {mt['at_mid']:.1e} at sample {eq['states'][-1]}. The DMC-form peers share the model and do not see it; the "
               "state-space peers (do-mpc, python-control) do, which is why they are compared with `_K1` on the exact free response. "
               "With N = 450 the largest difference is 1.6e-6, with N = 600 7.9e-9 (checked by hand, not part of this run).")
    if "osqp" in by or "cvxpy" in by:
        loose = by.get("osqp-loose", {}).get("vs_ours", {}).get("max_du_diff")
        txt = f" (the \"cvxpy's default eps\" row: {loose:.1e})" if loose is not None else ""
        out.append("- OSQP, direct and through cvxpy, runs with eps_abs = eps_rel = 1e-6, polishing on, max_iter 20000. With the settings "
                   "cvxpy passes by default (eps 1e-5, and no polishing of a warm-started re-solve) the applied moves stray from ours by "
                   f"more than 1e-4 in the saturated start-up{txt}; polishing alone at eps 1e-5 made it worse (wrong active sets). "
                   "The median hardly depends on the settings; the p99 and max do (the start-up samples).")
    out.append("- The untimed unconstrained equivalence solves use OSQP eps 1e-10 with polishing and IPOPT tol 1e-12.")
    if "cvxpy" in by:
        inner = by["cvxpy"].get("inner_solver_median_us")
        itxt = (f" Of its median {by['cvxpy']['median_us']:.0f} us, OSQP's own solve time (cvxpy's solver_stats) is {inner:.0f} us "
                "(cvxpy's canonical form of the sum of squares is larger than the direct QP); the rest is cvxpy.") if inner else ""
        out.append("- cvxpy: the move limit is written as two-sided bounds. Written as `cp.abs(dU) <= du_max` it is canonicalised with "
                   "150 more variables, and OSQP at eps 1e-6 then stopped at max_iter in 46 start-up samples (up to 0.9 s each; checked "
                   "by hand, not part of this run).")
        out.append("- cvxpy compiles the problem once (DPP, parameters for the free response, the reference and the last command); "
                   "each call still maps the parameters into OSQP's data and the solution back." + itxt)
    if "do-mpc" in by:
        out.append(f"- do-mpc is run for {by['do-mpc']['samples']} samples only (IPOPT on 50 stages x 18 variables every sample is slow); "
                   "its per-step times are what matter. It is formulated the way do-mpc offers: a discrete linear model (12 plant states "
                   "plus u(k-1)), absolute input u with the native `rterm` penalty on u_k - u_(k-1), input bounds for the box and two "
                   "nonlinear-constraint rows u - u_prev for the move limit (do-mpc has no move limits). The state is measured exactly. "
                   "Its moves and RMS error are compared with ours over the same first samples; the difference is IPOPT's (interior-point) "
                   "tolerance, default tol 1e-8 (these samples are inside the model window, so no truncation effect).")
    if "python-control" in by:
        pc = peers.get("python-control (no constraints)", {}).get("max_abs_diff")
        pctxt = f"; its unconstrained first move is off by {pc:.1e} (finite-difference gradients), so it fails the 1e-6 bound" if pc is not None else ""
        out.append(f"- python-control 0.10 has no `compute_mpc`. The nearest is `control.optimal.solve_optimal_trajectory` (single "
                   f"shooting over the 153 inputs, scipy SLSQP with finite-difference gradients): tens of seconds a step, so it is run for "
                   f"{by['python-control']['samples']} samples only and checked at rest only{pctxt}. Its costs are time-invariant "
                   "functions of (x, u), so the reference is generated by extra states of the model (a sin/cos oscillator and a constant) "
                   "and the move is the input (u(k-1) an extra state). SLSQP reported failure in both closed-loop samples (\"positive "
                   "directional derivative for linesearch\"), though its moves, on the move limit there, match ours. Its 'max k>0' "
                   "and RMS over 2 samples say little.")
    out.append("- Ours QDMC.step runs its own compiled dual active-set solver (`solver=\"dual\"`, the default without a joint-speed "
               "move matrix; the method daqp uses). The problem splits into one QP per axis (3 x 50 variables, 100 rows) whose "
               "constant factors are computed once; the working set and its factorisation carry over between samples, and the whole "
               "sample is one compiled call. daqp.Model persistent is the same QP in one piece through daqp's Python API "
               "(`QDMC(..., solver=\"daqp\")` does that; it stays the tests' reference). daqp.solve from scratch pays the set-up "
               "(factorisation of the 150 x 150 Hessian) and a cold active set every sample.")
    out.append("- Worst case: the first sample includes one-off work (ours: a cold working set, about 250 iterations), hence the "
               "'max k>0' column. "
               "The p99 of the constrained entries comes from the start-up, where the 0.8 steps in y and z saturate the move limit "
               "for about 100 samples and the active set is large; after it only the sine is tracked (at most 3.1e-3 a sample).")
    out.append("- BLAS runs single-threaded for every entry (threadpoolctl): the matrices are small, and threaded OpenBLAS "
               "turned some 3 x 3 LAPACK calls into milliseconds while the machine was busy.")
    out.append("- Timings vary by 20-30 % from run to run on this 2-core machine (the same entry run twice); compare ratios within "
               "one run, and treat single max values as noisy (the garbage collector and the scheduler are not switched off).")
    if paper:
        out.append("- Paper scenario: the loop alone excludes building the cell (IK of the master plan) and the step-response "
                   "identification; `simulate` also computes the metrics. The compiled loop (`engine=\"compiled\"`, the default for "
                   "DMC and PID) runs kinematics, IK, servos, sensor, estimator and controller in one numba function; the Python "
                   "loop is the reference it is checked against.")
    for nm, libs in missing.items():
        out.append(f"- {nm} left out: {libs} not importable here.")
    return out


if __name__ == "__main__":
    sys.exit(main())
