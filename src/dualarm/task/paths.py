"""Master paths in the task frame: the paper's (section 3); seams live in task/seams."""

from __future__ import annotations

import numpy as np


def paper_reference(k: np.ndarray, x_amplitude: float, x_period_samples: float, y: float, z: float) -> np.ndarray:
    """The paper's reference at samples ``k`` in paper units, shape (len(k), 3).

    X = A sin(2 pi k / period), Y and Z constant.
    """
    k = np.asarray(k, dtype=float)
    out = np.empty((k.size, 3))
    out[:, 0] = x_amplitude * np.sin(2.0 * np.pi * k / x_period_samples)
    out[:, 1] = y
    out[:, 2] = z
    return out
