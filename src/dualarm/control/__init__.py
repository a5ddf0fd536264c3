"""Pure control math: step-response models, the dynamic matrix, DMC and the PID baseline."""

from dualarm.control.dmc import DMC, as_step_model, dmc_gain, dynamic_matrix

__all__ = ["DMC", "as_step_model", "dmc_gain", "dynamic_matrix"]
