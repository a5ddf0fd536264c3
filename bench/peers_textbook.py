"""The textbook DMC in NumPy: the unconstrained peer every formulation is checked against."""

from __future__ import annotations

import numpy as np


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
