# SPDX-License-Identifier: GPL-3.0-or-later
"""The ergonomic assessment of a motion: strength percent capable, RULA per sample, endurance and fatigue over the
shift, and L5/S1 compression. The input is typed (Motion: the model, the motion's arrays and the bound loads; the
task's AssessmentSettings); the output is the result file's "ergonomics" block (docs/formats.md).

Inputs are SI (s, rad, N m) in the root frame of docs/frames.md; data and thresholds come from
rigs/ergonomics.toml, their sources are in docs/ergonomics.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dynamics import Load, inverse_dynamics, load_wrenches
from ..energy import trapezoid_weights
from ..kinematics import end_effector_position, link_motions
from ..model import Model
from ..task import AssessmentSettings
from .data import G, ergonomics_data
from .endurance import fatigue_over_shift, frey_law_endurance_s, joint_region, potvin_mae, rohmert_endurance_min
from .posture import joint_groups, posture_angles
from .rula import (rula_action_level, rula_force_score, rula_grand_score, rula_lower_arm_score, rula_trunk_score,
                   rula_upper_arm_score, rula_wrist_score)
from .strength import compression_band, percent_capable, strength_band

__all__ = ["Motion", "assess", "external_load"]


@dataclass(frozen=True, eq=False)
class Motion:
    """A motion to assess: sample times (s), joint angles q and actuator torques tau (samples, n; rad, N m) of
    `model`, under `loads` (solver Loads, as bind() resolves them)."""

    model: Model
    times: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    loads: tuple[Load, ...] = ()

    def __post_init__(self) -> None:
        n, S = self.model.n_dof, len(np.asarray(self.times))
        for name in ("times", "q", "tau"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), float))
        if self.q.shape != (S, n) or self.tau.shape != (S, n) or S < 2:
            raise ValueError(f"a Motion needs q and tau of shape (samples, {n}) with samples = len(times) >= 2; got "
                             f"times {self.times.shape}, q {self.q.shape}, tau {self.tau.shape}")
        if not all(np.all(np.isfinite(a)) for a in (self.times, self.q, self.tau)):
            raise ValueError("a Motion's times, q and tau must be finite")


@dataclass(frozen=True)
class ExternalLoad:
    """The loads as a person feels them, per sample: the net force on the body in the root frame (N, held masses'
    weight included), the summed moment magnitudes (N m), the held mass (kg) and RULA's load in kg."""

    force: np.ndarray          # (samples, 3) N
    moment: np.ndarray         # (samples,) N m, sum of |M_k|
    mass: float                # kg
    rula_kg: np.ndarray        # (samples,) |force| / g + moment / (g * lever)


def external_load(motion: Motion, data: dict | None = None) -> ExternalLoad:
    """Every load, whatever its frame: forces given in a link's frame are turned with the link at each sample; a
    pure moment M counts for RULA as the grip force |M| / rula.moment_lever_m of a couple across the hand."""
    data = data or ergonomics_data()
    forces, moments = load_wrenches(motion.model, motion.loads, motion.q)
    force = forces.sum(axis=1)
    moment = np.linalg.norm(moments, axis=2).sum(axis=1)
    rula_kg = np.linalg.norm(force, axis=1) / G + moment / (G * data["rula"]["moment_lever_m"])
    return ExternalLoad(force=force, moment=moment, mass=float(sum(l.mass for l in motion.loads)), rula_kg=rula_kg)


def assess(motion: Motion, settings: AssessmentSettings | None = None, data: dict | None = None) -> dict:
    """The ergonomics block of a result: per-sample series and their summaries."""
    data = data or ergonomics_data()
    settings = settings or AssessmentSettings()
    motions = link_motions(motion.model, motion.q)
    load = external_load(motion, data)
    population, mean = _population_strength(motion, settings, data)
    return {
        "settings": settings.to_dict(),
        "population": population,
        **_strength(motion, mean, data),
        "rula": _rula(motion, motions, load, settings, data),
        **_endurance_and_fatigue(motion, settings, data),
        "l5s1": _low_back(motion, motions, load, data),
        "external_load": {"rula_load_kg_max": float(load.rula_kg.max()), "held_mass_kg": load.mass,
                          "net_force_N_max": float(np.linalg.norm(load.force, axis=1).max()),
                          "moment_Nm_max": float(load.moment.max())},
    }


def _fraction_of_strength(motion: Motion) -> np.ndarray:
    """|tau| as a fraction of the body's own strength in its direction (its torque limits): the effort that
    endurance and fatigue depend on."""
    return np.abs(motion.tau) / motion.model.torque_limit(motion.tau)


def _population_strength(motion: Motion, settings: AssessmentSettings, data: dict) -> tuple[str, np.ndarray]:
    """Whose strength percent capable is against, and that population's mean strength in each torque's direction
    (samples, n; N m): the sex of settings.population, else the body's own sex (solver/bodies: the sex's mean,
    whatever the body's size); a rig that is no body of the family is its own population (its torque limits)."""
    model = motion.model
    sex = settings.population or (model.body or {}).get("sex")
    if sex is None:
        return data["strength"]["population"], model.torque_limit(motion.tau)
    from ..bodies import population_strength_limits
    pos, neg = population_strength_limits(model, sex)
    return sex, np.where(motion.tau >= 0, pos, neg)


def _strength(motion: Motion, mean: np.ndarray, data: dict) -> dict:
    """Percent capable per sample and DOF against a population of this mean strength (SD a fixed fraction)."""
    pct = percent_capable(motion.tau, mean, data["strength"]["sd_fraction"] * mean)
    min_pct = pct.min(axis=0)
    by_joint = {group: float(min(min_pct[i] for i in members))
                for group, members in joint_groups(motion.model).items()}
    return {"percent_capable": pct.tolist(), "percent_capable_min": min_pct.tolist(),
            "percent_capable_by_joint": {k: {"min": v, "band": strength_band(v, data)} for k, v in by_joint.items()}}


def _rula(motion: Motion, motions: np.ndarray, load: ExternalLoad, settings: AssessmentSettings, data: dict) -> dict:
    """RULA's grand score and action level per sample, right side; neck and legs as the settings assume."""
    rl, model = data["rula"], motion.model
    names = list(model.joint_names)
    ang = posture_angles(model, motion.q, motions)
    pron = model.joints[names.index("forearm_pronation")]
    mid, half = (pron.lower + pron.upper) / 2, (pron.upper - pron.lower) / 2 * rl["twist_mid_fraction"]
    grip = end_effector_position(model, motion.q)
    shoulder_z = model.joints[names.index("shoulder_flexion")].centre[2]
    repeated = settings.cycles_per_minute >= 4.0
    muscle = int(settings.static or repeated)
    force_score = rula_force_score(float(load.rula_kg.max()), settings.static or repeated)
    grand, level, parts = [], [], []
    for k in range(len(motion.times)):
        ua = rula_upper_arm_score(ang["upper_arm_flexion"][k], ang["upper_arm_abduction"][k] > rl["abducted_deg"],
                                  ang["clavicle_elevation"][k] > rl["shoulder_raised_deg"])
        la = rula_lower_arm_score(ang["elbow_flexion"][k],
                                  grip[k, 2] < 0.0 or grip[k, 2] - shoulder_z > rl["out_to_side_m"])
        wr = rula_wrist_score(ang["wrist_flexion"][k], abs(ang["wrist_deviation"][k]) > rl["deviation_deg"],
                              rl["upright_deg"])
        tw = 1 if abs(math.radians(ang["forearm_rotation"][k]) - mid) <= half else 2
        tr = rula_trunk_score(ang["trunk_flexion"][k], abs(ang["trunk_twist"][k]) > rl["twist_deg"],
                              abs(ang["trunk_side_bend"][k]) > rl["side_bend_deg"], rl["upright_deg"])
        g = rula_grand_score(min(ua, 6), min(la, 3), min(wr, 4), tw, settings.neck_score, min(tr, 6),
                             settings.legs_score, muscle, force_score)
        grand.append(g)
        level.append(rula_action_level(g))
        parts.append([ua, la, wr, tw, tr])
    return {"grand": grand, "action_level": level, "max": int(max(grand)), "max_action_level": int(max(level)),
            "components": parts, "component_names": ["upper_arm", "lower_arm", "wrist", "wrist_twist", "trunk"],
            "neck": settings.neck_score, "legs": settings.legs_score, "muscle_use": muscle, "force_load": force_score,
            "load_kg": float(load.rula_kg.max())}


def _endurance_and_fatigue(motion: Motion, settings: AssessmentSettings, data: dict) -> dict:
    """Endurance of each DOF's peak effort (Rohmert, Frey-Law), and the motion repeated over the shift through the
    three-compartment model, with Potvin's limit for its duty cycle."""
    times = motion.times
    fraction = _fraction_of_strength(motion)
    regions = [joint_region(n, data) for n in motion.model.joint_names]
    f_peak = fraction.max(axis=0)
    roh = rohmert_endurance_min(np.minimum(f_peak, 1.0))
    frey = np.array([float(frey_law_endurance_s(r, min(f, 1.0))) for r, f in zip(regions, f_peak)])
    fat = fatigue_over_shift(times, fraction, regions, settings.cycles_per_minute, settings.shift_hours, data)
    mean_fraction = trapezoid_weights(times) @ fraction / (times[-1] - times[0])
    mae = float(potvin_mae(fat["duty_cycle"]))
    return {
        "endurance": {"peak_fraction_mvc": f_peak.tolist(), "mean_fraction_mvc": mean_fraction.tolist(),
                      "rohmert_min": [None if math.isinf(x) else float(x) for x in roh],
                      "frey_law_s": [None if math.isinf(x) else float(x) for x in frey],
                      "regions": regions},
        "fatigue": {"residual_capacity_min": fat["residual_capacity_min"].tolist(),
                    "duty_cycle": fat["duty_cycle"], "potvin_mae": mae,
                    "mean_effort_exceeds_mae": [bool(x > mae) for x in mean_fraction],
                    "cycles_simulated": fat["cycles_simulated"], "cycles_in_shift": fat["cycles_in_shift"]},
    }


def _low_back(motion: Motion, motions: np.ndarray, load: ExternalLoad, data: dict) -> dict:
    """L5/S1 compression (N): the sagittal moment at the lowest spine joint over a single equivalent muscle's arm,
    plus the upper body's weight and the external loads' net force along the lumbar axis. Dynamic from the
    predicted torques; static from the same postures held still."""
    low_back, model = data["low_back"], motion.model
    i_flex = model.joint_names.index("spine1_flexion")
    axis = motions[:, i_flex + 1, :3, 1]                                   # lumbar long axis (root frame)
    along = -np.einsum("sa,sa->s", axis, model.moving_mass * model.gravity + load.force)   # compressive part
    zero = np.zeros_like(motion.q)
    tau_static = inverse_dynamics(model, motion.q, zero, zero, motion.loads)
    arm = low_back["moment_arm_m"]
    dynamic = np.abs(motion.tau[:, i_flex]) / arm + along
    static = np.abs(tau_static[:, i_flex]) / arm + along
    return {"compression_N": dynamic.tolist(), "compression_static_N": static.tolist(),
            "peak_N": float(dynamic.max()), "peak_static_N": float(static.max()),
            "band": compression_band(float(dynamic.max()), data),
            "action_limit_N": low_back["action_limit_N"], "upper_limit_N": low_back["upper_limit_N"]}
