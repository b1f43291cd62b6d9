# SPDX-License-Identifier: GPL-3.0-or-later
"""The ergonomic assessment's data and thresholds (rigs/ergonomics.toml), and its error type. Sources in
docs/ergonomics.md."""
from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DATA", "G", "ErgonomicsError", "ergonomics_data", "fraction_mvc"]

DATA = Path(__file__).resolve().parent.parent.parent / "rigs" / "ergonomics.toml"
G = 9.81          # m/s^2: weight to mass for RULA's load in kg


class ErgonomicsError(ValueError):
    """Invalid input to an assessment (a fraction out of range, an unknown joint or region)."""


@lru_cache(maxsize=4)
def ergonomics_data(path: str | None = None) -> dict:
    """rigs/ergonomics.toml, parsed."""
    p = Path(path) if path else DATA
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ErgonomicsError(f"ergonomics data not found: {p}") from None



def fraction_mvc(f: Any, name: str = "fraction_mvc") -> np.ndarray:
    a = np.asarray(f, float)
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ErgonomicsError(f"{name} must be finite and >= 0 (a fraction of maximum voluntary contraction)")
    return a

