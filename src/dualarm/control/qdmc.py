"""Quadratic DMC (QDMC): the DMC of :mod:`dualarm.control.dmc` with constraints.

Every sample the rolling optimisation of eq. (8) is solved as a quadratic
program over the whole control horizon (moves k .. k+M-1)::

    min  1/2 dU' (A'QA + R) dU - dU' A'Q (w - y_P0) + 1/2 rho ||s||^2
    s.t. -du_max <= du(k+j) <= du_max                 (move limits)
         u_min <= u(k-1) + du(k) + ... + du(k+j) <= u_max   (command box)
         y_min - s <= y_P0 + A dU <= y_max + s,  s >= 0    (soft output limits)
         -g <= G du(k+j) <= g                              (e.g. joint speeds)

with one slack per output shared over the horizon, so the problem is always
feasible when the move and command limits are.

Solver: daqp, a dense dual active-set solver.  The problem is small and dense
(M*nu = 150 variables for the paper) and its Hessian and constraint matrix
never change, which is exactly the case dual active-set methods are made for;
the workspace (``daqp.Model``) is set up once and each sample only updates
the linear term and the bounds (and the constraint matrix when the joint map
G changes), warm-started from the previous sample's active set.  Measured
here on the benchmark problem (3 axes, P = M = 50, move and box limits;
bench/RESULTS.md, one run): re-solving from scratch with ``daqp.solve``
470 us a step (median; p99 6.7 ms), the persistent workspace 192 us (p99
411 us), OSQP with warm start 756 us, cvxpy + OSQP 6 ms; almost all of
QDMC.step (187 us) is daqp's own work.
A status other than optimal is never ignored: the controller applies a safe
move (the unconstrained move clipped to the move and command limits), counts
the event in :attr:`QDMC.fallbacks` and keeps the last status in
:attr:`QDMC.last_status`.
"""

from __future__ import annotations

import daqp
import numpy as np

from dualarm.control.dmc import DMC
from dualarm.errors import ConfigError

#: daqp exit flags that mean "solved" (1: optimal; 2: optimal with soft constraints violated)
_SOLVED = (1, 2)
_INF = 1e30


def _limit(v, n: int, name: str, *, positive: bool = False) -> np.ndarray | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ConfigError(f"must be a scalar or {n} values, got shape {a.shape}", name)
    if np.any(np.isnan(a)):
        raise ConfigError("must not be NaN", name)
    if positive and np.any(a <= 0):
        raise ConfigError(f"must be > 0, got {a.tolist()}", name)
    return a


class QDMC(DMC):
    """Constrained DMC with the same contract as :class:`~dualarm.control.dmc.DMC`.

    Extra keyword arguments (None = no limit; scalars or per-input / per-output
    arrays; units those of u and y, m in this package):

    du_max: move limit per sample, > 0 (e.g. Cartesian speed limit x period).
    u_min, u_max: absolute command box (a workspace box).
    y_min, y_max: soft output limits, violated only at a cost ``slack_weight``
        per squared unit of slack (> 0).
    move_matrix, move_matrix_limit: a (nc, nu) matrix G and limits g (nc,) >
        0 with ``|G du(k+j)| <= g`` for every move of the horizon.  G may be
        changed every sample with :meth:`update_move_matrix` (the closed loop
        passes the slave's inverse Jacobian, so that ``g`` is the joint move
        limit: joint speed limit x period).
    """

    def __init__(
        self,
        step_response,
        P: int,
        M: int,
        Q=1.0,
        R=1.0,
        h=None,
        alpha=0.0,
        *,
        du_max=None,
        u_min=None,
        u_max=None,
        y_min=None,
        y_max=None,
        slack_weight: float = 1e4,
        move_matrix=None,
        move_matrix_limit=None,
    ):
        super().__init__(step_response, P, M, Q=Q, R=R, h=h, alpha=alpha, backend="numpy")
        nu, ny = self.nu, self.ny
        self.du_max = _limit(du_max, nu, "du_max", positive=True)
        self.u_min = _limit(u_min, nu, "u_min")
        self.u_max = _limit(u_max, nu, "u_max")
        self.y_min = _limit(y_min, ny, "y_min")
        self.y_max = _limit(y_max, ny, "y_max")
        for lo, hi, name in ((self.u_min, self.u_max, "u_min"), (self.y_min, self.y_max, "y_min")):
            if lo is not None and hi is not None and np.any(lo > hi):
                raise ConfigError(f"must not exceed its maximum ({lo.tolist()} > {hi.tolist()})", name)
        if not (np.isfinite(slack_weight) and slack_weight > 0):
            raise ConfigError(f"must be > 0, got {slack_weight}", "slack_weight")
        self.slack_weight = float(slack_weight)
        if (move_matrix is None) != (move_matrix_limit is None):
            raise ConfigError("move_matrix and move_matrix_limit go together", "move_matrix")
        self._G = None
        self._g = None
        if move_matrix is not None:
            G = np.asarray(move_matrix, dtype=float)
            if G.ndim != 2 or G.shape[1] != nu or not np.all(np.isfinite(G)):
                raise ConfigError(f"must be a finite (nc, {nu}) matrix, got shape {G.shape}", "move_matrix")
            self._G = G.copy()
            self._g = _limit(move_matrix_limit, G.shape[0], "move_matrix_limit", positive=True)
        self._build_qp()
        self.reset()

    # ------------------------------------------------------------ QP set-up
    def _build_qp(self) -> None:
        M, P, nu, ny = self.M, self.P, self.nu, self.ny
        nx = M * nu
        self._has_ylim = self.y_min is not None or self.y_max is not None
        ns = ny if self._has_ylim else 0
        self._n = nx + ns
        Hd = self.A.T @ (self.Q_diag[:, None] * self.A) + np.diag(self.R_diag)
        H = np.zeros((self._n, self._n))
        H[:nx, :nx] = Hd
        if ns:
            H[nx:, nx:] = np.eye(ns) * self.slack_weight
        self._H = np.ascontiguousarray(H)
        self._AtQ = self.A.T * self.Q_diag[None, :]
        rows = []
        # command box rows: cumulative sums of the moves, per input
        self._has_box = self.u_min is not None or self.u_max is not None
        if self._has_box:
            L = np.kron(np.tril(np.ones((M, M))), np.eye(nu))
            rows.append(np.hstack([L, np.zeros((nx, ns))]))
        if ns:
            S = np.kron(np.ones((P, 1)), np.eye(ny))
            rows.append(np.hstack([self.A, -S]))  # y <= y_max + s
            rows.append(np.hstack([self.A, S]))  # y >= y_min - s
        self._C_fixed = np.vstack(rows) if rows else np.zeros((0, self._n))
        self._C = self._assemble()
        # simple bounds on [dU; s]
        lb = np.full(self._n, -_INF)
        ub = np.full(self._n, _INF)
        if self.du_max is not None:
            ub[:nx] = np.tile(self.du_max, M)
            lb[:nx] = -ub[:nx]
        if ns:
            lb[nx:] = 0.0
        self._lb_simple, self._ub_simple = lb, ub
        # the parts of the bounds that never change
        self._inf_y = np.full(P * ny, _INF)
        self._g_tiled = None if self._G is None else np.tile(self._g, M)
        self._umin_off = np.full(nu, -_INF) if self.u_min is None else None
        self._umax_off = np.full(nu, _INF) if self.u_max is None else None
        self._active = self.du_max is not None or self._has_box or self._has_ylim or self._G is not None
        self._sense = np.zeros(self._n + self._C.shape[0], dtype=np.int32)

    def _assemble(self) -> np.ndarray:
        if self._G is None:
            return np.ascontiguousarray(self._C_fixed)
        nx = self.M * self.nu
        GG = np.zeros((self.M * self._G.shape[0], self._n))
        GG[:, :nx] = np.kron(np.eye(self.M), self._G)
        return np.ascontiguousarray(np.vstack([self._C_fixed, GG]))

    def update_move_matrix(self, G) -> None:
        """Replace G of ``|G du(k+j)| <= g`` (same shape), e.g. the Jacobian at the current joints."""
        if self._G is None:
            raise ConfigError("this controller was built without a move_matrix", "move_matrix")
        G = np.asarray(G, dtype=float)
        if G.shape != self._G.shape or not np.all(np.isfinite(G)):
            raise ConfigError(f"must be a finite {self._G.shape} matrix, got {G.shape}", "move_matrix")
        self._G = G.copy()
        self._C = self._assemble()
        self._C_changed = True

    def reset(self, y0=None, u0=None) -> None:
        super().reset(y0, u0)
        if hasattr(self, "_n"):
            self._dU = np.zeros(self.M * self.nu)
            # a fresh solver workspace: reset() must forget the old active set
            self._model = None
            self._C_changed = False
            self.fallbacks = 0
            self.last_status = 1
            self.solves = 0
            self.last_iterations = 0

    # ------------------------------------------------------------------ step
    @property
    def planned_moves(self) -> np.ndarray:
        """The move sequence du(k..k+M-1) of the last step, (M, nu)."""
        return self._dU.reshape(self.M, self.nu).copy()

    @property
    def prediction(self) -> np.ndarray:
        y = self._free + self.A @ self._dU
        return y.reshape(self.P, self.ny)

    @property
    def next_prediction(self) -> np.ndarray:
        return self._free[: self.ny] + self.a[0] @ self._dU[: self.nu]

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        M, P, nu, ny = self.M, self.P, self.nu, self.ny
        lo, hi = [self._lb_simple], [self._ub_simple]
        if self._has_box:
            umin = self._umin_off if self.u_min is None else self.u_min - self._u
            umax = self._umax_off if self.u_max is None else self.u_max - self._u
            lo.append(np.tile(umin, M))
            hi.append(np.tile(umax, M))
        if self._has_ylim:
            inf = self._inf_y
            ymax = inf if self.y_max is None else np.tile(self.y_max, P) - self._free
            ymin = -inf if self.y_min is None else np.tile(self.y_min, P) - self._free
            lo.append(-inf)
            hi.append(ymax)
            lo.append(ymin)
            hi.append(inf)
        if self._G is not None:
            lo.append(-self._g_tiled)
            hi.append(self._g_tiled)
        return np.concatenate(lo), np.concatenate(hi)

    def _safe_move(self) -> np.ndarray:
        du = self._K1 @ self._err
        if self.du_max is not None:
            du = np.clip(du, -self.du_max, self.du_max)
        if self._G is not None:
            # scale the move down until |G du| <= g holds
            r = np.abs(self._G @ du) / self._g
            if r.max() > 1.0:
                du = du / r.max()
        u = self._u + du
        if self.u_min is not None:
            u = np.maximum(u, self.u_min)
        if self.u_max is not None:
            u = np.minimum(u, self.u_max)
        return u - self._u

    def step(self, y_measured, reference):
        """One sample: the constrained first move, applied; returns u(k)."""
        free = self._free_response(y_measured)
        self._free = free[: self.P * self.ny]
        w = self._reference(reference)
        self._err = self._soften(w, y_measured) - self._free
        nx = self.M * self.nu
        if not self._active:
            dU = self.K @ self._err
        else:
            f = np.zeros(self._n)
            f[:nx] = -self._AtQ @ self._err
            lo, hi = self._bounds()
            if self._model is None:
                self._model = daqp.Model()
                self._model.setup(self._H, f, self._C, hi, lo, self._sense)
            elif self._C_changed:
                self._model.update(f=f, A=self._C, bupper=hi, blower=lo)
            else:
                # the active set of the last solve is the warm start
                self._model.update(f=f, bupper=hi, blower=lo)
            self._C_changed = False
            x, _, flag, info = self._model.solve()
            self.solves += 1
            self.last_status = int(flag)
            self.last_iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
            if flag in _SOLVED and np.all(np.isfinite(x)):
                dU = np.asarray(x[:nx], dtype=float)
            else:
                self.fallbacks += 1
                dU = np.zeros(nx)
                dU[: self.nu] = self._safe_move()
        self._dU = dU
        self._apply(free, dU[: self.nu].copy())
        return self._out(self._u.copy(), self.nu)


__all__ = ["QDMC"]
