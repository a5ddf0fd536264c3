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

Solvers (``solver=``).  Both are dense dual active-set methods, warm-started
from the previous sample's active set: the problem is small and dense
(M*nu = 150 variables for the paper), its Hessian never changes and its
constraint matrix only with G, which is the case such methods are made for.

* ``"dual"``: :mod:`dualarm.control._qp`, compiled with numba.  Without a
  move matrix the problem splits into one QP per independent block of
  inputs and outputs (the connected components of the step response's
  coupling; the weights are diagonal and every limit acts on one input or
  one output, a soft limit's slack on one output): the benchmark's three
  axes are three QPs of 50 variables and 100 rows instead of one of 150 and
  300.  Per block, the constant parts (H^-1, the rows' Gram matrix, the
  cumulative-sum rows of the box as chained sparse rows) are computed once;
  the working set and its factorisation carry over between samples.  The
  whole sample (correction, free response, the QPs, the prediction update)
  is one compiled call.  Soft output limits and cross-coupled models are
  covered (a coupled model is one block).
  A move matrix G (the joint-speed limit, changed every sample by
  :meth:`update_move_matrix`) joins every input into one block; its rows
  ``|G du(k+i)| <= g`` (i < ``move_matrix_moves``, default M: the whole
  horizon, daqp's formulation) are dynamic rows: when G changes the kernel
  rewrites their values, normalisation and bounds (nu^2 per row) and drops
  them from the working set; a row's H^-1 row and Gram entries are formed
  only when it enters the working set.  Measured on paper-orientation
  (6D pose, its 50 moves in 15 blocks, ``move_blocks``: 90 variables, 180
  rows): equal to daqp to 6.8e-13 in every planned move over the closed
  loop; 1 iteration in 98 % of the samples, p99 5, 31 at most after the
  first sample (75 in the cold first one; without blocking, 300 variables
  and 600 rows: 59 and 201).
* ``"daqp"``: daqp's persistent workspace (``daqp.Model``), set up once,
  each sample updating the linear term and the bounds (and the constraint
  matrix when G changes).  The reference the tests compare with.
* ``"auto"`` (default): ``"dual"`` (``"daqp"`` only if numba is missing).

Measured on the benchmark problem (bench/run.py's: 3 axes, servo + 2-sample
delay, N = 300, P = M = 50, Q = 1, R = 0.01, |du| <= 0.01, |u| <= 1.2, 2000
closed-loop samples, time.perf_counter_ns around QDMC.step; both solvers in
one process run, this 2-core machine): ``"dual"`` 13.4 us median, p99 42.7
us, max 530 us (the cold first sample; 64.5 us after it); ``"daqp"`` 179 us
median, p99 351 us (max 13.9 ms, 2.8 ms after the first sample: the
scheduler).  The two closed loops agree to 4.9e-11 in every move (first
move 4.8e-13).  The p99 comes from the start-up, where the y and z axes
hold the move limit over most of the horizon (about 45 active rows each)
and a sample takes 5-25 solver iterations (all blocks); after it no limit
is active and a sample is the unconstrained move plus the check of the 300
rows.  The dual solver's primal tolerance is 1e-10 on rows of unit H^-1
norm, daqp's default 1e-6: on the benchmark this changes nothing, with
soft output limits daqp's looser tolerance moves its answer by up to ~1e-3
(see :mod:`dualarm.control._qp`).
Earlier figures (bench/RESULTS.md, one run): ``daqp.solve`` from scratch
470 us (p99 6.7 ms), OSQP with warm start 756 us, cvxpy + OSQP 6 ms.
A measurement or reference that is not finite never reaches a solver: it
raises :class:`~dualarm.errors.MeasurementError` before anything changes
(the dual kernel checks first; the daqp path checks in Python), so the
working set of the warm start stays as it was.
A status other than optimal is never ignored: the controller applies a safe
move (the unconstrained move clipped to the move and command limits), counts
the event in :attr:`QDMC.fallbacks` and keeps the last status in
:attr:`QDMC.last_status`.
"""

from __future__ import annotations

import daqp
import numpy as np

from dualarm.control import _qp
from dualarm.control.dmc import DMC
from dualarm.control.qdmc_qp import (  # noqa: F401 - _INF as before
    _INF,
    assemble,
    blocks,
    build_qp,
    components,
    set_blocks,
)
from dualarm.errors import ConfigError

#: daqp exit flags that mean "solved" (1: optimal; 2: optimal with soft constraints violated)
_SOLVED = (1, 2)
_SOLVERS = ("auto", "dual", "daqp")
_kernel = _qp.qdmc_kernel
_BAD_INPUT = _qp.BAD_INPUT
_NON_FINITE = _qp.NON_FINITE
_IT_SLOT = _qp._H_ITER  # where the kernel leaves its iteration count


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
        limit: joint speed limit x period).  ``move_matrix_moves``: the
        rows on the first moves only (default M, every move).
    move_blocks: move blocking, the M moves in blocks of equal moves
        (lengths that sum to M; None, the default: every move free).  The QP
        has one variable per block and input and is the full one restricted
        to such move sequences (:func:`dualarm.control.qdmc_qp.set_blocks`):
        every limit still holds on every move; both solvers take it.
    solver: ``"auto"`` (default), ``"dual"`` or ``"daqp"`` (see the module
        docstring); :attr:`solver` tells which one is used.  ``"dual"`` does
        not take a move matrix.

    After each :meth:`step`: :attr:`last_status` (1 optimal, else the
    solver's exit code and the safe move was applied), :attr:`fallbacks`,
    :attr:`solves`, :attr:`last_iterations`; :meth:`reset` forgets the
    active set.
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
        move_matrix_moves: int | None = None,
        move_blocks=None,
        solver: str = "auto",
    ):
        if solver not in _SOLVERS:
            raise ConfigError(f"must be one of {', '.join(map(repr, _SOLVERS))}, got {solver!r}", "solver")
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
        if move_matrix_moves is None:
            move_matrix_moves = self.M
        if isinstance(move_matrix_moves, bool) or not isinstance(move_matrix_moves, (int, np.integer)) or not 1 <= move_matrix_moves <= self.M:
            raise ConfigError(f"must be an integer in 1..M={self.M}, got {move_matrix_moves!r}", "move_matrix_moves")
        self.move_matrix_moves = int(move_matrix_moves)
        self._set_blocks(move_blocks)
        self._build_qp()
        use_dual = solver == "dual" or (solver == "auto" and _qp.HAVE_NUMBA)
        self.solver = "dual" if use_dual else "daqp"
        self._pack = None
        self._F = self._I = None
        if use_dual:
            self._pack = _qp.QDMCPack(self.N, ny, nu, self.P, self.M, self._a_flat, self._h_flat, self._alpha_pow, self._K1,
                                      self.du_max, self.u_min, self.u_max, self._blocks(), move_limit=self._g,
                                      move_source=None if self._T is None else self._block_start[self._move_block])
            if self._G is not None:
                self._pack.set_move_matrix(self._G)
            self._F, self._I = self._pack.F, self._pack.I
            self._warm_up()
        self.reset()

    # ------------------------------------------------------------ QP set-up
    def _set_blocks(self, move_blocks) -> None:
        """Move blocking (:func:`dualarm.control.qdmc_qp.set_blocks`): the QP's variables, one move per block and input."""
        set_blocks(self, move_blocks)

    def _build_qp(self) -> None:
        """The QP of the daqp path and the bounds' constant parts (:func:`dualarm.control.qdmc_qp.build_qp`)."""
        build_qp(self)

    def _components(self) -> list[tuple[list[int], list[int]]]:
        """Independent blocks (outputs, inputs) (:func:`dualarm.control.qdmc_qp.components`)."""
        return components(self)

    def _blocks(self) -> list[dict]:
        """One QP per independent block (:func:`dualarm.control.qdmc_qp.blocks`)."""
        return blocks(self)

    def _warm_up(self) -> None:
        """Load (or compile) the kernel now, not in the first control sample; on copies, so no state changes."""
        p = self._pack
        _qp.qdmc_kernel(p.F.copy(), p.I.copy(), np.zeros((self.P, self.ny)), np.zeros(self.ny))

    def _assemble(self) -> np.ndarray:
        """The constraint matrix of the daqp path, the move matrix's rows included (:func:`dualarm.control.qdmc_qp.assemble`)."""
        return assemble(self)

    def update_move_matrix(self, G) -> None:
        """Replace G of ``|G du(k+j)| <= g`` (same shape), e.g. the Jacobian at the current joints."""
        if self._G is None:
            raise ConfigError("this controller was built without a move_matrix", "move_matrix")
        G = np.asarray(G, dtype=float)
        if G.shape != self._G.shape or not np.all(np.isfinite(G)):
            raise ConfigError(f"must be a finite {self._G.shape} matrix, got {G.shape}", "move_matrix")
        self._G = G.copy()
        if self._pack is not None:
            self._pack.set_move_matrix(self._G)
            return
        self._C = self._assemble()
        self._C_changed = True

    def reset(self, y0=None, u0=None) -> None:
        super().reset(y0, u0)
        if hasattr(self, "_n"):
            self._dU = np.zeros(self.M * self.nu)
            # a fresh solver workspace: reset() must forget the old active set
            self._model = None
            p = getattr(self, "_pack", None)
            self._packed = p is not None
            if p is not None:
                # the state lives in the kernel's pack; the attributes the base class reads become views of it
                p.reset()
                p.pred[:] = self.__dict__["_pred_tm"].reshape(self.N, self.ny).T.reshape(-1)  # output-major in the pack
                p.free[:] = self._free
                p.err[:] = self._err
                p.dU[:] = 0.0
                p.du[:] = self._du
                p.u[:] = self._u
                p.corr[:] = self._last_corr
                self._free, self._err, self._dU = p.free, p.err, p.dU
                self._du, self._u, self._last_corr = p.du, p.u, p.corr
            self._C_changed = False
            self.fallbacks = 0
            self.last_status = 1
            self.solves = 0
            self.last_iterations = 0

    def __setstate__(self, state) -> None:
        super().__setstate__(state)  # the pack re-binds its own views when it is unpickled
        p = self.__dict__.get("_pack")
        if p is not None:
            self._F, self._I = p.F, p.I
            if self.__dict__.get("_packed", False):
                self._free, self._err, self._dU = p.free, p.err, p.dU
                self._du, self._u, self._last_corr = p.du, p.u, p.corr

    # ------------------------------------------------------------------ step
    @property
    def _pred(self) -> np.ndarray:
        """The N-sample prediction y(k+1..k+N|k), time-major (N*ny,) (with the dual solver: a copy out of its pack)."""
        p = self.__dict__.get("_pack")
        if p is not None and self.__dict__.get("_packed", False):
            return p.pred.reshape(self.ny, self.N).T.reshape(-1)
        return self.__dict__["_pred_tm"]

    @_pred.setter
    def _pred(self, v) -> None:
        self.__dict__["_pred_tm"] = v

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
        p = self.__dict__.get("_pack")
        if p is not None and self.__dict__.get("_packed", False):
            return p.pred[:: self.N].copy()  # y(k+1|k), updated with the move in the kernel
        return self._free[: self.ny] + self.a[0] @ self._dU[: self.nu]

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        P = self.P
        lo, hi = [self._lb_simple], [self._ub_simple]
        if self._has_box:
            umin = self._umin_off if self.u_min is None else self.u_min - self._u
            umax = self._umax_off if self.u_max is None else self.u_max - self._u
            lo.append(np.tile(umin, self._nv))
            hi.append(np.tile(umax, self._nv))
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
        """One sample: the constrained first move, applied; returns u(k).

        ``y_measured``: y(k), (ny,) (m); ``reference``: y_r(k+1..k+P), (P, ny) (m).
        A NaN or inf in either raises :class:`~dualarm.errors.MeasurementError`
        and changes nothing (no solve, no fallback counted).
        """
        F = self._F
        if F is None:
            return self._step_daqp(y_measured, reference)
        I = self._I
        try:
            st = _kernel(F, I, reference, y_measured)
        except TypeError:  # not C-contiguous float64 arrays: converted below
            st = _BAD_INPUT
        if st == _NON_FINITE:
            self._refuse(y_measured, reference)
        if st == _BAD_INPUT:
            # fresh writeable copies: the kernel's signature takes no read-only arrays (both checked: shape, finite)
            y = np.array(self._measurement(y_measured), dtype=float)
            r = np.array(self._reference(reference), dtype=float, order="C").reshape(self.P, self.ny)
            st = _kernel(F, I, r, y)
        self.k += 1
        self.solves += 1
        self.last_status = st
        self.last_iterations = int(I[_IT_SLOT])
        if st != 1:
            self.fallbacks += 1  # the kernel applied the safe move
        u = self._u.copy()
        return float(u[0]) if self._siso else u

    def _step_daqp(self, y_measured, reference):
        # every check before any state changes
        y = self._measurement(y_measured)
        w = self._reference(reference)
        free = self._free_response(y)
        self._free = free[: self.P * self.ny]
        self._err = self._soften(w, y) - self._free
        nx = self.M * self.nu
        nv = self._nv * self.nu  # the QP's move variables (nx without move blocking)
        if not self._active:
            dU = self.K @ self._err
        else:
            f = np.zeros(self._n)
            f[:nv] = -self._AtQ @ self._err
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
                dU = np.asarray(x[:nv], dtype=float)
                if self._T is not None:
                    dU = self._T @ dU  # one move per block: the moves of the horizon
            else:
                self.fallbacks += 1
                dU = np.zeros(nx)
                dU[: self.nu] = self._safe_move()
        self._dU = dU
        self._apply(free, dU[: self.nu].copy())
        return self._out(self._u.copy(), self.nu)


__all__ = ["QDMC"]
