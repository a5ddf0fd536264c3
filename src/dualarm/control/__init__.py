"""Pure control math: step-response models, the dynamic matrix, DMC, constrained QDMC and the PID baseline."""

from dualarm.control.dmc import DMC, as_step_model, dmc_gain, dynamic_matrix
from dualarm.control.pid import PID, PIDGains, simulate_linear_loop, tune_pid
from dualarm.control.qdmc import QDMC

__all__ = ["DMC", "PID", "PIDGains", "QDMC", "as_step_model", "dmc_gain", "dynamic_matrix", "simulate_linear_loop", "tune_pid"]
