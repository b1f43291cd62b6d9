# SPDX-License-Identifier: GPL-3.0-or-later
"""`python -m solver`: see solver/cli.py.

The solver's own process runs BLAS and OpenMP single-threaded: the per-sample CasADi kernels already use every
core (predict.THREADS), and nested threads only contend (docs/performance.md). Set before numpy is imported.
"""
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402

from .cli import main  # noqa: E402

sys.exit(main())
