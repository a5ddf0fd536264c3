"""Pure control math: step-response models, the dynamic matrix, DMC, constrained QDMC and the PID baseline.

Every controller here, and any object a user passes to :func:`dualarm.simulate`,
follows the :class:`~dualarm.control.protocol.Controller` protocol.
"""

from dualarm.control.dmc import DMC, as_step_model, dmc_gain, dynamic_matrix
from dualarm.control.pid import PID
from dualarm.control.pid_tuning import PIDGains, simulate_linear_loop, tune_pid
from dualarm.control.protocol import Controller
from dualarm.control.qdmc import QDMC

__all__ = ["DMC", "PID", "Controller", "PIDGains", "QDMC", "as_step_model", "dmc_gain", "dynamic_matrix", "simulate_linear_loop", "tune_pid"]
