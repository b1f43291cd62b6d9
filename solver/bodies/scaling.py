# SPDX-License-Identifier: GPL-3.0-or-later
"""Scaling the reference rig document to a body: lengths, masses, centres of mass, radii of gyration and torque
limits, by the recipe of rigs/bodies.toml (docs/model.md, "A family of bodies"). Pure numbers on the parsed TOML;
the result is parsed and validated by solver/model.py like any rig file.

Every point is moved as  new = p + (anchor' - anchor) + (f - 1) (p - anchor)  so that a factor of exactly 1 and an
unmoved anchor leave it bit for bit unchanged: the reference body reproduces the rig file exactly.
"""
from __future__ import annotations

import copy
from statistics import NormalDist

import numpy as np

__all__ = ["scale_rig", "population_strength"]

SEX_COLUMN = {"male": 0, "female": 1}


def _ratio(data: dict, row: str, field: str, sex: str) -> float:
    pair = data["de_leva"][row][field]
    return pair[SEX_COLUMN[sex]] / pair[0]


class _Scaler:
    """The factors of one body and the mapping of the reference rig's points."""

    def __init__(self, doc: dict, data: dict, sex: str, stature: float, mass: float) -> None:
        ref = data["reference"]
        self.doc, self.data, self.sex = doc, data, sex
        self.h = stature / ref["stature"]
        self.w = mass / ref["mass"]
        self.joints = {j["name"]: np.array(j["centre"], float) for j in doc["joint"]}
        self.segments = {s["name"]: s for s in doc["segment"]}
        self.regions = data["region"]
        breadth = data["breadth"]["biacromial"]
        self.breadth = self.h * breadth[SEX_COLUMN[sex]] / breadth[0]
        self._anchors: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def factor(self, region: str) -> np.ndarray:
        """Per-axis length factor of a region (the trunk's z axis scales with the shoulder breadth)."""
        f = self.h * _ratio(self.data, self.regions[region]["row"], "length", self.sex)
        return np.array([f, f, self.breadth if region == "trunk" else f])

    def anchor(self, region: str) -> tuple[np.ndarray, np.ndarray]:
        """The region's anchor in the reference rig and in the body."""
        if region not in self._anchors:
            spec = self.regions[region]["anchor"]
            if spec == "origin":
                ref = np.zeros(3)
            elif spec.startswith("joint "):
                ref = self.joints[spec.removeprefix("joint ")]
            else:
                ref = np.array(self.segments[spec.removeprefix("segment ")]["proximal"], float)
            parent = self.regions[region].get("parent")
            new = ref if parent is None else self.point(parent, ref)
            self._anchors[region] = (ref, new)
        return self._anchors[region]

    def point(self, region: str, p: list | np.ndarray, along: float = 1.0) -> np.ndarray:
        """A point of `region` (root frame, m) in the body; `along` further scales its offset from the anchor."""
        p = np.asarray(p, float)
        ref, new = self.anchor(region)
        f = self.factor(region) * along
        return p + (new - ref) + (f - 1.0) * (p - ref)

    def mass(self, rows: dict[str, float]) -> float:
        """Mass factor of a segment spanning de Leva rows (weights): (W / W_ref) x the sex's weighted fraction."""
        col = SEX_COLUMN[self.sex]
        num = sum(w * self.data["de_leva"][r]["mass"][col] for r, w in rows.items())
        den = sum(w * self.data["de_leva"][r]["mass"][0] for r, w in rows.items())
        return self.w * num / den


def _listed(a: np.ndarray) -> list[float]:
    return [float(x) for x in a]


def scale_rig(doc: dict, data: dict, sex: str, stature: float, mass: float, torque_factor: dict[str, tuple[float, float]]
              ) -> dict:
    """The reference rig document `doc` scaled to a body of this sex, stature (m) and mass (kg), with the torque
    limits multiplied per joint by torque_factor[name] = (for torque_pos, for torque_neg)."""
    out = copy.deepcopy(doc)
    s = _Scaler(doc, data, sex, stature, mass)
    region_of_joint = {name: region for region, names in data["joints"].items() for name in names}
    region_of_bone = {name: region for region, names in data["bones"].items() for name in names}
    out["model"]["stature"] = float(stature)
    out["model"]["body_mass"] = float(mass)
    for j in out["joint"]:
        j["centre"] = _listed(s.point(region_of_joint[j["name"]], j["centre"]))
        kp, kn = torque_factor[j["name"]]
        j["torque_pos"] = float(j["torque_pos"] * kp)
        j["torque_neg"] = float(j["torque_neg"] * kn)
    for seg in out["segment"]:
        spec = data["segments"][seg["name"]]
        region = spec["region"]
        proximal_region = s.regions[region].get("parent", region)
        ref_prox = np.array(seg["proximal"], float)
        seg["proximal"] = _listed(s.point(proximal_region, ref_prox))
        seg["distal"] = _listed(s.point(region, seg["distal"]))
        along = _ratio(data, spec["com_row"], "com", sex) if "com_row" in spec else 1.0
        if along == 1.0:
            seg["com"] = _listed(s.point(region, seg["com"]))
        else:                                   # the centre of mass moves along the segment by the sex's fraction
            prox_new = np.array(seg["proximal"])
            f = s.factor(region)
            seg["com"] = _listed(prox_new + f * along * (np.array(seg["com"], float) - ref_prox))
        seg["mass"] = float(seg["mass"] * s.mass(spec["rows"]))
        g = spec["gyration"]
        f_len = float(s.factor(region)[1])
        r_trans = (np.mean([data["de_leva"][g]["r_sag"][SEX_COLUMN[sex]], data["de_leva"][g]["r_trans"][SEX_COLUMN[sex]]])
                   / np.mean([data["de_leva"][g]["r_sag"][0], data["de_leva"][g]["r_trans"][0]]))
        seg["gyration"] = [float(seg["gyration"][0] * f_len * r_trans),
                           float(seg["gyration"][1] * f_len * _ratio(data, g, "r_long", sex))]
    for b in out["bone"]:
        b["tail"] = _listed(s.point(region_of_bone[b["name"]], b["tail"]))
    out["end_effector"]["point"] = _listed(s.point(data["grip"]["region"], doc["end_effector"]["point"]))
    return out


def population_strength(doc: dict, data: dict, sex: str) -> dict[str, tuple[float, float]]:
    """The population's mean strength factor per joint (torque_pos, torque_neg) relative to the reference rig's
    limits (men's): 1 for men, the female ratios for women."""
    if sex == "male":
        return {j["name"]: (1.0, 1.0) for j in doc["joint"]}
    ratios = data["strength"]["female_ratio"]
    return {j["name"]: (float(ratios[j["name"]][0]), float(ratios[j["name"]][1])) for j in doc["joint"]}


def strength_z(percentile: float) -> float:
    """The normal score of a strength percentile."""
    return NormalDist().inv_cdf(percentile / 100.0) if percentile != 50 else 0.0


def size_factor(data: dict, stature: float, mass: float, stature50: float, mass50: float) -> float:
    """The "size" strength mode: S = (W / W50)^a (H / H50)^b, clamped (rigs/bodies.toml [strength])."""
    a, b = data["strength"]["size_exponents"]
    lo, hi = data["strength"]["size_clamp"]
    return float(min(hi, max(lo, (mass / mass50) ** a * (stature / stature50) ** b)))


