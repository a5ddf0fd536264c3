"""The controller contract: what :func:`dualarm.simulate` needs of a slave controller.

:class:`~dualarm.control.dmc.DMC`, :class:`~dualarm.control.qdmc.QDMC` and
:class:`~dualarm.control.pid.PID` follow it, and so can any object of yours:
pass it to ``simulate(scenario, controllers=[..., obj])`` next to or instead
of the built-in names, and it runs in the same closed loop and is scored in
the same metrics, figures, time series and summary.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """A slave controller: ``reset(y0, u0)`` once, then ``step(y_measured, reference) -> u`` every sample.

    Units and frames: everything is in the task frame (its origin is the
    slave's tool at home).  With ``outputs = "position"`` (the default) ``y``
    and ``u`` are (3,) positions in m; with ``outputs = "pose"`` they are
    (6,): the position (m), then the tool's orientation as a rotation vector
    (rad, task axes) relative to its orientation at home.  ``u`` is the
    absolute Cartesian command of the slave's tool for the next sample (the
    loop solves the slave's IK for it).

    ``reset(y0, u0)``: clear every piece of state; the plant rests at output
    ``y0`` with command ``u0`` (the loop passes ``u0 = y0``).

    ``step(y_measured, reference) -> u``: ``y_measured`` is y(k), (ny,);
    ``reference`` is y_r(k+1..k+P), (P, ny) with P the scenario's
    ``dmc.P`` (row 0 is the next sample's reference).  Both are finite (the
    loop refuses a NaN or inf before it calls the controller) and are the
    controller's to keep.  Return u(k), (ny,) finite floats.

    Optional, read by :func:`dualarm.simulate` when present:

    ``name`` (str): the run's name in the result, metrics and files
    (default ``"custom"``; a repeated name gets ``-2``, ``-3``, ...).

    ``outputs`` (str): ``"position"`` (default) or ``"pose"``.

    ``setup(step_response, period_s, horizon)``: called once before
    ``reset`` with the slave's identified step response, (N, ny, ny)
    (``a[i, o, j]`` is output o at sample i + 1 after a unit step of command
    j; m/m, rad/rad), the control period (s) and the horizon P (samples).

    ``prediction`` / ``next_prediction``: if present, ``next_prediction``
    (ny,) is recorded as y(k+1|k) and ``prediction`` (P, ny) snapshots go to
    the figures, as for DMC.
    """

    def reset(self, y0: np.ndarray, u0: np.ndarray) -> None: ...

    def step(self, y_measured: np.ndarray, reference: np.ndarray) -> np.ndarray: ...


__all__ = ["Controller"]
