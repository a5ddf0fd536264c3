"""Build of the optional C extension (everything else is in pyproject.toml).

``dualarm.control._cdmc`` is DMC's per-sample kernel in C (see its source).
It is optional: where it cannot be compiled the install goes on and DMC uses
the numba kernel, which does the same arithmetic.
"""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "dualarm.control._cdmc",
            ["src/dualarm/control/_cdmc.c"],
            include_dirs=[numpy.get_include()],
            # the numba kernel's rounding: no fused multiply-adds, no reordering
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-fast-math"],
            optional=True,
        )
    ]
)
