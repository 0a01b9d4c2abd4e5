"""The ``tcp-muscle`` command line (layer 6): :func:`main` parses the arguments and runs one
subcommand; each subcommand is a module of this package.

The command's process uses one BLAS thread unless the environment names another number
(``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``): the controllers and
estimators work on matrices of a few rows, where OpenBLAS's threads only cost their wake-up
(a 4x4 ``scipy.linalg.solve`` 2.5 ms instead of 0.03 ms on two busy cores), and campaigns run
one process per core. Set here, before NumPy loads its BLAS.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from .main import build_parser, main  # noqa: E402

__all__ = ["build_parser", "main"]
