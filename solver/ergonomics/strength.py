# SPDX-License-Identifier: GPL-3.0-or-later
"""Strength percent capable (the share of a population strong enough) and the 3DSSPP-style bands; the NIOSH bands
of L5/S1 compression."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .data import ErgonomicsError, ergonomics_data

__all__ = ["percent_capable", "strength_band", "compression_band"]

# math.erfc elementwise: the normal distribution without scipy.special, whose import (0.11 s) every
# `python -m solver predict` paid (docs/performance.md)
_erfc = np.frompyfunc(math.erfc, 1, 1)


def percent_capable(tau_required: Any, mean: Any, sd: Any) -> np.ndarray:
    """Share of the population (%) whose strength exceeds |tau_required|: 100 Phi((mean - |tau|) / sd)."""
    tau, mu, s = np.abs(np.asarray(tau_required, float)), np.asarray(mean, float), np.asarray(sd, float)
    if np.any(s <= 0) or np.any(mu <= 0):
        raise ErgonomicsError("strength mean and SD must be positive")
    z = (mu - tau) / s
    return 50.0 * np.asarray(_erfc(-z / math.sqrt(2.0)), float)   # 100 Phi(z), Phi(z) = erfc(-z / sqrt 2) / 2


def compression_band(force_N: float, data: dict | None = None) -> str:
    """L5/S1 compression against the NIOSH limits: 'ok' below the action limit (3400 N), 'action limit' up to
    the upper limit (6400 N), 'upper limit' at or above it."""
    low_back = (data or ergonomics_data())["low_back"]
    if not math.isfinite(force_N):
        raise ErgonomicsError("compression must be a finite force in N")
    if force_N < low_back["action_limit_N"]:
        return "ok"
    return "action limit" if force_N < low_back["upper_limit_N"] else "upper limit"


def strength_band(pct: float, data: dict | None = None) -> str:
    """3DSSPP-style band: 'green' at or above the design limit, 'yellow' to the upper limit, 'red' below."""
    st = (data or ergonomics_data())["strength"]
    return "green" if pct >= st["design_limit_pct"] else "yellow" if pct >= st["upper_limit_pct"] else "red"

