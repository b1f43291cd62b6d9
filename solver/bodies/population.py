# SPDX-License-Identifier: GPL-3.0-or-later
"""Stature (m) and mass (kg) of a sex's population at a percentile, and the range the tables support.

The 5th, 50th and 95th percentiles are 3DSSPP's NHANES presets. Between them, values follow the presets linearly
in the normal score z (mass in log space); beyond them, the population's own distribution (stature normal, mass
log-normal, from the NHANES mean and SD) continues from the outer preset. So every percentile 1..99 has one
value, the presets are met exactly, and stature and mass grow with the percentile.
"""
from __future__ import annotations

import math
from statistics import NormalDist

__all__ = ["SEXES", "stature_at", "mass_at", "supported_range", "percentile_of"]

SEXES = ("female", "male")
_Z = NormalDist()
ANCHORS = (5, 50, 95)


def _lognormal(mean: float, sd: float) -> tuple[float, float]:
    """mu and sigma of ln(x) for a log-normal with this mean and SD."""
    s2 = math.log(1.0 + (sd / mean) ** 2)
    return math.log(mean) - s2 / 2, math.sqrt(s2)


def _value(table: dict, kind: str, p: float) -> float:
    """The population's `kind` ("stature" or "mass") at percentile p (0 < p < 100), see the module docstring."""
    presets = {int(k): float(v) for k, v in table[f"{kind}_presets"].items()}
    if p in presets:
        return presets[int(p)]
    log = kind == "mass"
    f = math.log if log else (lambda v: v)
    finv = math.exp if log else (lambda v: v)
    sigma = _lognormal(table["mass_mean"], table["mass_sd"])[1] if log else table["stature_sd"]
    z = _Z.inv_cdf(p / 100.0)
    za = [_Z.inv_cdf(a / 100.0) for a in ANCHORS]
    ya = [f(presets[a]) for a in ANCHORS]
    if za[0] <= z <= za[-1]:
        i = 0 if z <= za[1] else 1
        t = (z - za[i]) / (za[i + 1] - za[i])
        return finv(ya[i] + t * (ya[i + 1] - ya[i]))
    edge = 0 if z < za[0] else -1                       # the population's slope beyond the outer preset
    return finv(ya[edge] + sigma * (z - za[edge]))


def stature_at(table: dict, p: float) -> float:
    return _value(table, "stature", p)


def mass_at(table: dict, p: float) -> float:
    return _value(table, "mass", p)


def supported_range(table: dict, kind: str) -> tuple[float, float]:
    """The 1st to 99th percentile of `kind` ("stature", m, or "mass", kg): what the tables support."""
    return _value(table, kind, 1.0), _value(table, kind, 99.0)


def percentile_of(table: dict, kind: str, value: float) -> float:
    """The percentile (1..99) of a stature or mass in the population, by bisection of the monotone map above."""
    lo, hi = 1.0, 99.0
    for _ in range(60):
        mid = (lo + hi) / 2
        if _value(table, kind, mid) < value:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2
