# SPDX-License-Identifier: GPL-3.0-or-later
"""Ergonomic assessment along a predicted motion: strength percent capable, RULA, endurance and fatigue, L5/S1
compression. One module per method; the data and thresholds live in rigs/ergonomics.toml, their sources in
docs/ergonomics.md.

    from solver.ergonomics import Motion, assess
    block = assess(Motion(model, times, q, tau, bound.loads), task.assessment)
"""
from .assess import ExternalLoad, Motion, assess, external_load
from .data import ErgonomicsError, ergonomics_data
from .endurance import (endurance_3cc_s, fatigue_over_shift, frey_law_endurance_s, held_endurance_s, joint_region,
                        potvin_mae, rohmert_endurance_min, sustained_endurance_s, three_compartment)
from .posture import joint_groups, posture_angles
from .report import report
from .rula import (rula_action_level, rula_force_score, rula_grand_score, rula_lower_arm_score, rula_table_a,
                   rula_table_b, rula_table_c, rula_trunk_score, rula_upper_arm_score, rula_wrist_score)
from .strength import compression_band, percent_capable, strength_band

__all__ = [
    "ErgonomicsError", "ExternalLoad", "Motion", "assess", "external_load", "ergonomics_data", "percent_capable",
    "strength_band", "compression_band", "rula_table_a", "rula_table_b", "rula_table_c", "rula_grand_score",
    "rula_action_level", "rula_force_score", "rula_upper_arm_score", "rula_lower_arm_score", "rula_wrist_score",
    "rula_trunk_score", "rohmert_endurance_min", "frey_law_endurance_s", "endurance_3cc_s", "sustained_endurance_s",
    "held_endurance_s", "potvin_mae", "three_compartment", "fatigue_over_shift", "joint_region", "joint_groups",
    "posture_angles", "report",
]
