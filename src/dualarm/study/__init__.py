"""Sweeps and Monte-Carlo studies: a sweep file, its runs on a local pool or a Dask cluster, result tables.

```python
from dualarm import sweep
table = sweep("sweeps/latency.toml", out="results/latency", workers=2)   # a pyarrow Table
```

Modules: :mod:`~dualarm.study.spec` (the file, its validation),
:mod:`~dualarm.study.seeds`, :mod:`~dualarm.study.worker` (one run, the
per-worker cache), :mod:`~dualarm.study.executors` (this process, a process
pool, Dask), :mod:`~dualarm.study.store` (the directory, resume, tables),
:mod:`~dualarm.study.summary`, :mod:`~dualarm.study.runner`.
"""

from __future__ import annotations

from dualarm.study.runner import SweepIncomplete, sweep
from dualarm.study.spec import SweepSpec, load_sweep

__all__ = ["SweepIncomplete", "SweepSpec", "load_sweep", "sweep"]
