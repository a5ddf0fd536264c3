"""Dynamic Matrix Control (DMC), the step-response MPC of the paper's section 2.

Two layers, after spatialmath's ``base`` functions and thin classes:

* plain functions on arrays: :func:`as_step_model`, :func:`dynamic_matrix`,
  :func:`dmc_gain`;
* the :class:`DMC` class that holds the controller state and does only the
  per-sample work in :meth:`DMC.step` (gains are built once, in ``__init__``).

Stacked vectors over a horizon are time-major: element ``(i, o)`` of a
(P, ny) block sits at index ``i * ny + o``.

Notation (paper eq. 4-10):

``a[i, o, j]``
    response of output ``o`` at sample ``i + 1`` after a unit step on input
    ``j`` applied at sample 0 (the paper's dynamic coefficients a_1..a_N).
``A``
    the (P*ny, M*nu) dynamic matrix of eq. (6).  The paper prints its last
    row as ``a_P ... a_{P+M-1}``; the correct row is ``a_P ... a_{P-M+1}``.
``h``
    the correction vector of eq. (10), h_1 = 1.
"""

from __future__ import annotations

import numpy as np

from dualarm.control._kernels import (
    HAVE_NUMBA,
    STEP_NON_FINITE,
    dmc_workspace,
    dmc_ws_step,
    time_major,
    workspace_layout,
)
from dualarm.errors import ConfigError, MeasurementError

# Two fast implementations of one kernel, on purpose: the fused loop calls the numba kernel
# (control/_kernels.py) from compiled code, where a C call would cost as much; a call of
# DMC.step from Python pays numba's argument handling (~0.75 us of a 3.6 us step, measured),
# which the C extension avoids (1.9 us).  They do the same arithmetic in the same order and the
# tests hold their workspaces equal bit for bit (tests/control/test_dmc.py).
try:  # the optional C extension (setup.py); the numba kernel does the same arithmetic
    from dualarm.control._cdmc import step as _c_step
except ImportError:  # pragma: no cover - built by every install with a C compiler
    _c_step = None


def as_step_model(step_response) -> tuple[np.ndarray, bool]:
    """Return the step response as a float (N, ny, nu) array and whether it was SISO.

    ``step_response`` is (N,) for one input and one output, or (N, ny, nu).
    """
    a = np.asarray(step_response, dtype=float)
    siso = a.ndim == 1
    if siso:
        a = a[:, None, None]
    if a.ndim != 3:
        raise ConfigError(f"must have shape (N,) or (N, ny, nu), got {a.shape}", "step_response")
    if a.shape[0] < 1 or a.shape[1] < 1 or a.shape[2] < 1:
        raise ConfigError(f"must not be empty, got shape {a.shape}", "step_response")
    if not np.all(np.isfinite(a)):
        raise ConfigError("contains a non-finite value", "step_response")
    return a, siso


def dynamic_matrix(a, P: int, M: int) -> np.ndarray:
    """The dynamic matrix of eq. (6): shape (P*ny, M*nu).

    Block (i, j) (output sample k+i+1, move at k+j) is ``a[i - j]`` for
    ``i >= j`` and zero above the diagonal.  ``a`` is (N,) or (N, ny, nu) with
    ``N >= P``.
    """
    a, _ = as_step_model(a)
    N, ny, nu = a.shape
    _check_horizons(N, P, M)
    A = np.zeros((P * ny, M * nu))
    for j in range(M):
        # column block j: moves at k+j reach outputs k+j+1 .. k+P
        A[j * ny :, j * nu : (j + 1) * nu] = a[: P - j].reshape((P - j) * ny, nu)
    return A


def _expand_weight(w, n: int, horizon: int, name: str) -> np.ndarray:
    """Scalar or per-channel weight -> diagonal of length horizon * n (time-major)."""
    w = np.asarray(w, dtype=float)
    if w.ndim == 0:
        w = np.full(n, float(w))
    if w.shape == (n,):
        w = np.tile(w, horizon)
    elif w.shape != (horizon * n,):
        raise ConfigError(
            f"must be a scalar, {n} per-channel values or {horizon * n} per-sample values, got shape {w.shape}",
            name,
        )
    if not np.all(np.isfinite(w)):
        raise ConfigError("must be finite", name)
    return w


def dmc_gain(A: np.ndarray, Q, R) -> np.ndarray:
    """Unconstrained minimiser of eq. (8): ``dU = K (w - y_P0)``.

    ``Q`` and ``R`` are the diagonals (or full matrices) of the error and move
    weights.  Returns K with shape (M*nu, P*ny).  Solved with a Cholesky
    factorisation of the (symmetric positive definite) Hessian.
    """
    A = np.asarray(A, dtype=float)
    Qm = np.diag(Q) if np.ndim(Q) == 1 else np.asarray(Q, dtype=float)
    Rm = np.diag(R) if np.ndim(R) == 1 else np.asarray(R, dtype=float)
    H = A.T @ Qm @ A + Rm
    try:
        c = np.linalg.cholesky(H)
    except np.linalg.LinAlgError as exc:  # only with R = 0 and a rank-deficient A
        raise ConfigError("Hessian A'QA + R is not positive definite; increase R", "R") from exc
    rhs = A.T @ Qm
    z = np.linalg.solve(c, rhs)
    return np.linalg.solve(c.T, z)


def _check_horizons(N: int, P: int, M: int) -> None:
    for name, v in (("P", P), ("M", M)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ConfigError(f"must be a positive integer, got {v!r}", name)
    if P < M:
        raise ConfigError(f"prediction horizon P={P} must be >= control horizon M={M}", "P")
    if N < P:
        raise ConfigError(f"step-response length N={N} must be >= prediction horizon P={P}", "step_response")


class DMC:
    """Unconstrained Dynamic Matrix Controller (multi-input, multi-output).

    Parameters
    ----------
    step_response:
        (N,) for SISO or (N, ny, nu): ``a[i, o, j]`` is output ``o`` at sample
        ``i + 1`` after a unit step on input ``j``.  Output and input units are
        those of ``y`` and ``u`` (m in this package).
    P, M:
        prediction and control horizons in samples, ``M <= P <= N``.
    Q:
        error weight: scalar or one value per output (ny,), or (P*ny,).
    R:
        move weight: scalar or one value per input (nu,), or (M*nu,).  Must be
        > 0.  The default 1.0 is a moderate move penalty relative to Q = 1.
    h:
        correction vector of eq. (10): scalar, (N,) or (N, ny); ``h[0]`` must
        be 1.  Default all ones (a constant output disturbance).
    alpha:
        reference softening factor in [0, 1), scalar or per output; 0 (the
        default, the paper's controller) uses the reference as given.  With
        alpha > 0 the controller aims at ``w(k+i) - alpha**i * e0`` where
        ``e0 = w(k) - y(k)``: a large error (a set-point step) is closed
        along a first-order path of time constant ``-T / ln(alpha)`` instead
        of in one jump, while a reference already being tracked (e0 = 0) is
        used exactly, so preview tracking loses nothing.  ``w(k)`` is
        extrapolated from the preview as ``2 w(k+1) - w(k+2)`` (exact for a
        ramp), so a moving reference tracked with zero error is not
        mistaken for an error.

    du_max:
        move limit ``|du(k)| <= du_max`` per sample (units of u), scalar or
        per input; None (the default) for none.  The first move is clipped to
        it and the clipped move is the one applied and carried in the
        prediction (so the model stays that of the commands actually given;
        the optimum under the limit is QDMC's).
    backend:
        ``"auto"`` (default): the compiled sample, in C
        (:mod:`dualarm.control._cdmc`, when the extension was built) else
        the numba kernel; ``"numba"``: the numba kernel; ``"numpy"``: always
        the NumPy reference code.  The C and numba kernels leave the same
        workspace to the last bit, the NumPy code gives the same moves to
        1e-12 (tested).  :attr:`kernel` says which one runs (numba, not C,
        with a move limit).

    Contract: :meth:`reset` clears every piece of state; :meth:`step` takes
    the measured output y(k) and the reference y_r(k+1..k+P) and returns the
    absolute command u(k).  ``reset(); run`` twice gives identical outputs.
    A measurement or reference with a NaN or inf raises
    :class:`~dualarm.errors.MeasurementError` and changes nothing (every
    backend checks before it touches the state), so the next good sample
    continues as if the bad one had never come.
    """

    def __init__(self, step_response, P: int, M: int, Q=1.0, R=1.0, h=None, alpha=0.0, backend: str = "auto", du_max=None):
        a, siso = as_step_model(step_response)
        N, ny, nu = a.shape
        _check_horizons(N, P, M)
        self.N, self.ny, self.nu, self.P, self.M = N, ny, nu, int(P), int(M)
        self._siso = siso
        self.a = a
        q = _expand_weight(Q, ny, P, "Q")
        r = _expand_weight(R, nu, M, "R")
        if np.any(q < 0) or not np.any(q > 0):
            raise ConfigError("must be >= 0 and not all zero", "Q")
        if np.any(r <= 0):
            raise ConfigError("must be > 0", "R")
        self.Q_diag, self.R_diag = q, r
        self.A = dynamic_matrix(a, P, M)
        self.K = dmc_gain(self.A, q, r)
        # only the first move is applied: its gain row block, contiguous
        self._K1 = np.ascontiguousarray(self.K[:nu])
        if h is None:
            hv = np.ones((N, ny))
        else:
            hv = np.asarray(h, dtype=float)
            if hv.ndim == 0:
                hv = np.full((N, ny), float(hv))
            elif hv.shape == (N,):
                hv = np.repeat(hv[:, None], ny, axis=1)
            elif hv.shape != (N, ny):
                raise ConfigError(f"must be a scalar, ({N},) or ({N}, {ny}), got {hv.shape}", "h")
            if not np.all(np.isfinite(hv)):
                raise ConfigError("must be finite", "h")
            if not np.allclose(hv[0], 1.0):
                raise ConfigError("first element h_1 must be 1", "h")
        self.h = hv
        al = np.broadcast_to(np.asarray(alpha, dtype=float), (ny,)) if np.ndim(alpha) <= 1 else None
        if al is None or al.shape != (ny,) or not np.all(np.isfinite(al)) or np.any(al < 0) or np.any(al >= 1):
            raise ConfigError(f"must be in [0, 1), scalar or one per output, got {alpha!r}", "alpha")
        self.alpha = al.copy()
        # alpha**i for i = 1..P, time-major (P*ny,); empty when softening is off
        self._alpha_pow = (al[None, :] ** np.arange(1, P + 1)[:, None]).reshape(P * ny) if np.any(al > 0) else np.zeros(0)
        #: the move limit (nu,) or None (QDMC keeps its own limits)
        self.move_limit = None
        if du_max is not None:
            dm = np.asarray(du_max, dtype=float)
            if dm.ndim > 1 or dm.size not in (1, nu) or not np.all(dm > 0) or not np.all(np.isfinite(dm)):
                raise ConfigError(f"must be > 0 and finite, scalar or one per input, got {du_max!r}", "du_max")
            self.move_limit = np.broadcast_to(dm, (nu,)).copy()
        # response of the N-sample prediction to the first move: (N*ny, nu)
        self._a_flat = a.reshape(N * ny, nu).copy()
        self._h_flat = np.ascontiguousarray(hv.reshape(N * ny))
        if backend not in ("auto", "numba", "numpy"):
            raise ConfigError(f"must be 'auto', 'numba' or 'numpy', got {backend!r}", "backend")
        self.backend = "numba" if (backend != "numpy" and HAVE_NUMBA) else "numpy"
        PN = P * ny
        self._ws = None
        if self.backend == "numba":
            # one flat workspace holds the compiled kernel's constants and state
            self._ws = dmc_workspace(a, self._K1, hv, self._alpha_pow, P, self.move_limit)
            self._bind_views()
            # load (or compile) the kernel now, not in the first control sample
            dmc_ws_step(self._ws.copy(), np.zeros((P, ny)), np.zeros(ny))
        self._c_step = _c_step if (backend == "auto" and self._ws is not None and self.move_limit is None) else None
        #: which code runs a sample: "c", "numba" or "numpy"
        self.kernel = "c" if self._c_step is not None else self.backend
        self.reset()

    def _bind_views(self) -> None:
        """Views into the workspace (after construction, and again after a copy or unpickling)."""
        lay = workspace_layout(self.N, self.ny, self.nu, self.P)
        ws = self._ws
        self._v_pred = ws[lay["pred"]]
        self._v_e, self._v_u, self._v_du = ws[lay["e"]], ws[lay["u"]], ws[lay["du"]]
        self._v_free, self._v_err = ws[lay["free"]], ws[lay["err"]]
        self._buf_slice = slice(lay["e"].start, lay["err"].stop)  # the state; du_max after it stays

    def __setstate__(self, state) -> None:
        # pickle and copy store views as separate arrays: point them into the workspace again
        self.__dict__.update(state)
        if self.__dict__.get("_ws") is not None:
            self._bind_views()

    # ------------------------------------------------------------------ state
    def reset(self, y0=None, u0=None) -> None:
        """Clear all state: the plant is at rest at output ``y0`` with input ``u0``.

        Both default to zeros; scalars are accepted for SISO.
        """
        y0v = np.zeros(self.ny) if y0 is None else np.broadcast_to(np.asarray(y0, dtype=float), (self.ny,))
        u0v = np.zeros(self.nu) if u0 is None else np.broadcast_to(np.asarray(u0, dtype=float), (self.nu,))
        if not (np.all(np.isfinite(y0v)) and np.all(np.isfinite(u0v))):
            raise ConfigError("initial output and input must be finite", "reset")
        # predictions y(k+1|k) .. y(k+N|k) after the applied move, (N*ny,)
        self._pred = np.tile(y0v, self.N)
        self._u = u0v.copy()
        if self._ws is not None:
            self._ws[self._buf_slice] = 0.0
            self._v_u[:] = self._u
            self._v_pred[:] = np.repeat(y0v, self.N)  # output-major rings
            self._ws[5] = 0.0  # ring start
        self._free = self._pred[: self.P * self.ny].copy()
        self._err = np.zeros(self.P * self.ny)
        self._du = np.zeros(self.nu)
        self._last_corr = np.zeros(self.ny)
        self.k = 0

    @property
    def u(self):
        """The last absolute command u(k) (copy)."""
        if self._ws is not None:
            return self._out(self._v_u.copy(), self.nu)
        return self._out(self._u.copy(), self.nu)

    @property
    def last_move(self):
        """The last applied move du(k)."""
        if self._ws is not None:
            return self._out(self._v_du.copy() if self.k else self._du.copy(), self.nu)
        return self._out(self._du.copy(), self.nu)

    def _sync(self) -> None:
        """After compiled steps, expose the kernel's buffer as the NumPy path's state."""
        if self.backend == "numba" and self.k:
            self._u = self._v_u.copy()
            P, ny = self.P, self.ny
            self._free, self._err = time_major(self._v_free, P, ny), time_major(self._v_err, P, ny)
            self._du = self._v_du.copy()
            self._last_corr = self._v_e.copy()

    @property
    def last_correction(self) -> np.ndarray:
        """The last feedback correction e(k) = y(k) - y(k|k-1), (ny,)."""
        self._sync()
        return self._last_corr.copy()

    @property
    def prediction(self) -> np.ndarray:
        """Predicted output y(k+1..k+P | k) with all M planned moves, shape (P, ny).

        This is the paper's "predictive trajectory" (eq. 6, Fig. 5): the free
        response plus the effect of the whole optimal move sequence.  Before
        the first step it is the rest prediction.
        """
        self._sync()
        dU = self.K @ self._err
        y = self._free + self.A @ dU
        return y.reshape(self.P, self.ny)

    @property
    def next_prediction(self) -> np.ndarray:
        """y(k+1|k), the first row of :attr:`prediction`, cheaply: only the applied move reaches k+1, (ny,)."""
        self._sync()
        return self._free[: self.ny] + self.a[0] @ self._du

    @property
    def free_response(self) -> np.ndarray:
        """Corrected free response y_P0(k+1..k+P) used at the last step, (P, ny)."""
        self._sync()
        return self._free.reshape(self.P, self.ny).copy()

    # ------------------------------------------------------------------- step
    def _out(self, v: np.ndarray, n: int):
        return float(v[0]) if (self._siso and n == 1) else v

    def _measurement(self, y_measured) -> np.ndarray:
        """y(k) as a float (ny,) array, checked (shape, then finite: MeasurementError)."""
        y = y_measured
        if not (type(y) is np.ndarray and y.shape == (self.ny,) and y.dtype == np.float64):
            y = np.asarray(y_measured, dtype=float).reshape(-1)
            if y.shape != (self.ny,):
                raise ConfigError(f"must have {self.ny} elements, got {y.size}", "y_measured")
        if not np.isfinite(y).all():
            MeasurementError.check("y_measured", y_measured)
        return y

    def _refuse(self, y_measured, reference):
        """A kernel found a value that is not finite: raise the error that names it (nothing was changed)."""
        self._measurement(y_measured)
        self._reference(reference)
        raise MeasurementError("y_measured or reference is not finite")  # pragma: no cover - named above

    def _free_response(self, y: np.ndarray) -> np.ndarray:
        """Feedback correction (eq. 9-10) and shift for the checked y(k); returns the full free response (N*ny,)."""
        ny = self.ny
        pred = self._pred
        # e(k) = y(k) - y(k|k-1): the first block is the prediction for now
        e = y - pred[:ny]
        self._last_corr = e
        cor = pred + self._h_flat * np.tile(e, self.N)
        # shift one sample: y(k+1..k+N | k), last value held
        free = np.empty_like(cor)
        free[:-ny] = cor[ny:]
        free[-ny:] = cor[-ny:]
        return free

    def _reference(self, reference) -> np.ndarray:
        """y_r(k+1..k+P) as a time-major (P*ny,) array, checked (shape, then finite: MeasurementError)."""
        r = np.asarray(reference, dtype=float)
        P, ny = self.P, self.ny
        if r.shape == (P, ny) or (ny == 1 and r.shape == (P,)):
            out = r.reshape(P * ny)
        elif r.shape == (ny,) or r.ndim == 0:  # a constant set point
            out = np.tile(np.broadcast_to(r, (ny,)), P)
        else:
            raise ConfigError(f"must have shape ({P}, {ny}), got {r.shape}", "reference")
        if not np.isfinite(r).all():
            MeasurementError.check("reference", r)
        return out

    def step(self, y_measured, reference):
        """One control sample: returns the absolute command u(k).

        ``y_measured`` is y(k), shape (ny,) or scalar; ``reference`` is
        y_r(k+1..k+P), shape (P, ny) or (P,) (a (ny,) set point is repeated).
        A NaN or inf in either raises :class:`~dualarm.errors.MeasurementError`
        (``y_measured[2] is nan``) and leaves the controller as it was.
        """
        ws = self._ws
        if ws is not None:
            c_step = self._c_step
            if c_step is not None:
                # u; None: not float64 C arrays of the right shapes; False: not finite (nothing changed)
                u = c_step(ws, reference, y_measured)
                if u is not None:
                    if u is not False:
                        self.k += 1
                        return float(u[0]) if self._siso else u
                    self._refuse(y_measured, reference)
            # the compiled sample (see dualarm.control._kernels); float64 (P, ny)
            # reference and (ny,) measurement go straight in, the rest is converted
            try:
                rc = dmc_ws_step(ws, reference, y_measured)
            except TypeError:
                rc = -1
            if rc:
                if rc == STEP_NON_FINITE:
                    self._refuse(y_measured, reference)
                # fresh writeable copies: numba's signature takes no read-only arrays (both checked: shape, finite)
                y = np.array(self._measurement(y_measured), dtype=float)
                r = np.array(self._reference(reference), dtype=float, order="C").reshape(self.P, self.ny)
                dmc_ws_step(ws, r, y)
            self.k += 1
            u = self._v_u.copy()
            return float(u[0]) if self._siso else u
        # every check before any state changes
        y = self._measurement(y_measured)
        w = self._reference(reference)
        free = self._free_response(y)
        self._free = free[: self.P * self.ny]
        self._err = self._soften(w, y) - self._free
        du = self._K1 @ self._err
        if self.move_limit is not None:
            du = np.clip(du, -self.move_limit, self.move_limit)
        self._apply(free, du)
        return self._out(self._u.copy(), self.nu)

    def _soften(self, w: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reference softening (see ``alpha``) with the checked y(k): ``w(k+i) - alpha**i * (w(k) - y(k))``."""
        if not self._alpha_pow.size:
            return w
        ny = self.ny
        w_now = 2.0 * w[:ny] - w[ny : 2 * ny] if self.P > 1 else w[:ny]
        e0 = w_now - y
        return w - self._alpha_pow * np.tile(e0, self.P)

    def _apply(self, free: np.ndarray, du: np.ndarray) -> None:
        """Apply the first move: update command and the N-sample prediction."""
        self._du = du
        self._u = self._u + du
        self._pred = free + self._a_flat @ du
        self.k += 1
