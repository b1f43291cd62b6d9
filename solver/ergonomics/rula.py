# SPDX-License-Identifier: GPL-3.0-or-later
"""RULA (McAtamney & Corlett 1993), right side: the tables, the component scores and the grand score. Scores take
degrees, as RULA defines them (tables as transcribed and cross-checked in the research note, docs/ergonomics.md)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .data import ErgonomicsError

__all__ = ["rula_table_a", "rula_table_b", "rula_table_c", "rula_grand_score", "rula_action_level",
           "rula_force_score", "rula_upper_arm_score", "rula_lower_arm_score", "rula_wrist_score", "rula_trunk_score"]

def _deg(angle: float) -> float:
    """An angle (deg) rounded to 1e-9 deg before it meets a band edge: angles from the kinematics carry rounding
    noise (90 deg of flexion comes out as 90.00000000000001 on some CPUs), and RULA's bands include their edges."""
    return round(float(angle), 9)


# Table A: rows (upper arm 1-6, lower arm 1-3), columns wrist 1-4, each (wrist twist 1, wrist twist 2)
_TABLE_A = {
    (1, 1): ((1, 2), (2, 2), (2, 3), (3, 3)), (1, 2): ((2, 2), (2, 2), (3, 3), (3, 3)),
    (1, 3): ((2, 3), (3, 3), (3, 3), (4, 4)), (2, 1): ((2, 3), (3, 3), (3, 4), (4, 4)),
    (2, 2): ((3, 3), (3, 3), (3, 4), (4, 4)), (2, 3): ((3, 4), (4, 4), (4, 4), (5, 5)),
    (3, 1): ((3, 3), (4, 4), (4, 4), (5, 5)), (3, 2): ((3, 4), (4, 4), (4, 4), (5, 5)),
    (3, 3): ((4, 4), (4, 4), (4, 5), (5, 5)), (4, 1): ((4, 4), (4, 4), (4, 5), (5, 5)),
    (4, 2): ((4, 4), (4, 4), (4, 5), (5, 5)), (4, 3): ((4, 4), (4, 5), (5, 5), (6, 6)),
    (5, 1): ((5, 5), (5, 5), (5, 6), (6, 7)), (5, 2): ((5, 6), (6, 6), (6, 7), (7, 7)),
    (5, 3): ((6, 6), (6, 7), (7, 7), (7, 8)), (6, 1): ((7, 7), (7, 7), (7, 8), (8, 9)),
    (6, 2): ((8, 8), (8, 8), (8, 9), (9, 9)), (6, 3): ((9, 9), (9, 9), (9, 9), (9, 9)),
}
# Table B: rows neck 1-6, columns trunk 1-6, each (legs 1, legs 2)
_TABLE_B = {
    1: ((1, 3), (2, 3), (3, 4), (5, 5), (6, 6), (7, 7)), 2: ((2, 3), (2, 3), (4, 5), (5, 5), (6, 7), (7, 7)),
    3: ((3, 3), (3, 4), (4, 5), (5, 6), (6, 7), (7, 7)), 4: ((5, 5), (5, 6), (6, 7), (7, 7), (7, 7), (8, 8)),
    5: ((7, 7), (7, 7), (7, 8), (8, 8), (8, 8), (8, 8)), 6: ((8, 8), (8, 8), (8, 8), (8, 9), (9, 9), (9, 9)),
}
# Table C: rows score C 1-8 (8 = 8+), columns score D 1-7 (7 = 7+)
_TABLE_C = ((1, 2, 3, 3, 4, 5, 5), (2, 2, 3, 4, 4, 5, 5), (3, 3, 3, 4, 4, 5, 6), (3, 3, 3, 4, 5, 6, 6),
            (4, 4, 4, 5, 6, 7, 7), (4, 4, 5, 6, 6, 7, 7), (5, 5, 6, 6, 7, 7, 7), (5, 5, 6, 7, 7, 7, 7))


def _int_in(v: Any, lo: int, hi: int, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= int(v) <= hi:
        raise ErgonomicsError(f"RULA {name} score must be an integer {lo}..{hi}, got {v!r}")
    return int(v)


def rula_table_a(upper_arm: int, lower_arm: int, wrist: int, wrist_twist: int) -> int:
    ua, la = _int_in(upper_arm, 1, 6, "upper arm"), _int_in(lower_arm, 1, 3, "lower arm")
    w, t = _int_in(wrist, 1, 4, "wrist"), _int_in(wrist_twist, 1, 2, "wrist twist")
    return _TABLE_A[(ua, la)][w - 1][t - 1]


def rula_table_b(neck: int, trunk: int, legs: int) -> int:
    n, t, lg = _int_in(neck, 1, 6, "neck"), _int_in(trunk, 1, 6, "trunk"), _int_in(legs, 1, 2, "legs")
    return _TABLE_B[n][t - 1][lg - 1]


def rula_table_c(score_c: int, score_d: int) -> int:
    c, d = _int_in(score_c, 1, 99, "C"), _int_in(score_d, 1, 99, "D")
    return _TABLE_C[min(c, 8) - 1][min(d, 7) - 1]


def rula_grand_score(upper_arm: int, lower_arm: int, wrist: int, wrist_twist: int, neck: int, trunk: int, legs: int,
                     muscle_use: int, force_load: int) -> int:
    """RULA grand score (1-7) from the component scores after their adjustments; muscle use (0/1) and force/load
    (0-3) are added to both the arm-wrist (A) and the neck-trunk-leg (B) posture scores."""
    m, f = _int_in(muscle_use, 0, 1, "muscle use"), _int_in(force_load, 0, 3, "force/load")
    c = rula_table_a(upper_arm, lower_arm, wrist, wrist_twist) + m + f
    d = rula_table_b(neck, trunk, legs) + m + f
    return rula_table_c(c, d)


def rula_action_level(grand: int) -> int:
    """1: acceptable (1-2); 2: investigate further (3-4); 3: investigate and change soon (5-6); 4: change now (7)."""
    g = _int_in(grand, 1, 7, "grand")
    return 1 if g <= 2 else 2 if g <= 4 else 3 if g <= 6 else 4


def rula_force_score(load_kg: float, static_or_repeated: bool, shock: bool = False) -> int:
    """0: < 2 kg intermittent; 1: 2-10 kg intermittent; 2: 2-10 kg static or repeated, or > 10 kg intermittent;
    3: > 10 kg static or repeated, or shocks."""
    if not math.isfinite(load_kg) or load_kg < 0:
        raise ErgonomicsError("RULA load must be a mass >= 0 kg")
    if shock:
        return 3
    if load_kg < 2.0:
        return 0
    if load_kg <= 10.0:
        return 2 if static_or_repeated else 1
    return 3 if static_or_repeated else 2


def rula_upper_arm_score(flexion_deg: float, abducted: bool = False, shoulder_raised: bool = False,
                         supported: bool = False) -> int:
    """Upper arm vs. the trunk: 20 deg extension to 20 deg flexion 1; > 20 ext or 20-45 flex 2; 45-90 3; > 90 4;
    +1 abducted, +1 shoulder raised, -1 supported (flexion positive, extension negative)."""
    a = _deg(flexion_deg)
    s = 1 if -20 <= a <= 20 else 2 if a < -20 or a <= 45 else 3 if a <= 90 else 4
    return max(1, s + int(abducted) + int(shoulder_raised) - int(supported))


def rula_lower_arm_score(elbow_flexion_deg: float, across_or_out: bool = False) -> int:
    """Lower arm: 60-100 deg flexion 1, otherwise 2; +1 working across the midline or out to the side."""
    return (1 if 60 <= _deg(elbow_flexion_deg) <= 100 else 2) + int(across_or_out)


def rula_wrist_score(flexion_deg: float, deviated: bool = False, neutral_deg: float = 5.0) -> int:
    """Wrist: neutral 1; up to 15 deg flexion or extension 2; more 3; +1 bent from the midline (deviation)."""
    a = abs(_deg(flexion_deg))
    return (1 if a < neutral_deg else 2 if a <= 15 else 3) + int(deviated)


def rula_trunk_score(flexion_deg: float, twisted: bool = False, side_bent: bool = False,
                     upright_deg: float = 5.0) -> int:
    """Trunk: upright 1; 0-20 deg flexion 2; 20-60 3; > 60 4; extension scored 2 (docs/ergonomics.md);
    +1 twisted, +1 side-bent."""
    a = _deg(flexion_deg)
    s = 1 if abs(a) < upright_deg else 2 if a < 0 or a <= 20 else 3 if a <= 60 else 4
    return s + int(twisted) + int(side_bent)

