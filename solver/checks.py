# SPDX-License-Identifier: GPL-3.0-or-later
"""Input checks shared by the rig and task loaders: one wording for every "this field is not a valid number"."""
from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["number"]


def number(v: Any, label: str, error: type[Exception], *, positive: bool = False, nonneg: bool = False) -> float:
    """`v` as a finite float, else `error` naming `label` (e.g. "joint 18 (elbow_flexion): field 'stiffness'")."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise error(f"{label} must be a number, got {json.dumps(v) if isinstance(v, (str, list, dict)) else v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise error(f"{label} must be finite, got {v}")
    if positive and v <= 0.0:
        raise error(f"{label} must be positive, got {v:g}")
    if nonneg and v < 0.0:
        raise error(f"{label} must not be negative, got {v:g}")
    return v
