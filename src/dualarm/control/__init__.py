"""Pure control math: step-response models, the dynamic matrix, DMC and the PID baseline."""

from dualarm.control.dmc import DMC, as_step_model, dmc_gain, dynamic_matrix
from dualarm.control.pid import PID, PIDGains, simulate_linear_loop, tune_pid

__all__ = ["DMC", "PID", "PIDGains", "as_step_model", "dmc_gain", "dynamic_matrix", "simulate_linear_loop", "tune_pid"]
