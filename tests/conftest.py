# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared fixtures: the default model (loaded once) and a seeded random generator."""
from __future__ import annotations

import os

# One BLAS/OpenMP thread, as in the solver's own process (solver/__main__.py), and forced here: the tests assert
# which local optimum IPOPT reaches, so the linear algebra must not depend on the caller's thread settings.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from solver import Model, load_model  # noqa: E402


@pytest.fixture(scope="session")
def model() -> Model:
    return load_model()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20061)
