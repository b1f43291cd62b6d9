# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared fixtures: the default model (loaded once) and a seeded random generator."""
from __future__ import annotations

import numpy as np
import pytest

from solver import Model, load_model


@pytest.fixture(scope="session")
def model() -> Model:
    return load_model()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20061)
