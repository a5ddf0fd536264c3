"""Seeds of a sweep: every run's randomness comes from the master seed and the run's index.

``numpy.random.SeedSequence(master, spawn_key=(run, stream))``: stream 0
gives the scenario's integer seed (the laser's noise and dropouts, the
master's drift), stream 1 the generator that draws the run's ``[random]``
values.  Nothing depends on which process or machine runs the run, so a
sweep gives the same numbers serially, on a local pool or on a cluster.
"""

from __future__ import annotations

import numpy as np

SCENARIO_STREAM = 0
DRAW_STREAM = 1


def run_seed(master_seed: int, run: int) -> int:
    """The scenario seed of run ``run`` (a non-negative 32-bit integer)."""
    ss = np.random.SeedSequence(int(master_seed), spawn_key=(int(run), SCENARIO_STREAM))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def draw_rng(master_seed: int, run: int) -> np.random.Generator:
    """The generator that draws run ``run``'s random values."""
    return np.random.default_rng(np.random.SeedSequence(int(master_seed), spawn_key=(int(run), DRAW_STREAM)))


__all__ = ["draw_rng", "run_seed"]
