"""The benchmark's one problem: 3 axes of servo + delay, the paper's reference, the DMC model, the solver settings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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
