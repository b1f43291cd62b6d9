# SPDX-License-Identifier: GPL-3.0-or-later
"""A family of bodies: the Santos rig scaled to a sex and either a percentile or a stature and mass, with the
sex's own strength (docs/model.md, "A family of bodies"; data in rigs/bodies.toml).

    from solver.bodies import body_model
    model = body_model("female", percentile=5)                    # the 5th-percentile woman
    model = body_model("male", stature=1.80, mass=82)             # any stature and mass the tables support
    model.body                                                    # what it was made from (recorded in results)

(male, 1.75 m, 75 kg) reproduces rigs/santos21.toml exactly: the same numbers, so the same fingerprint, FK,
inverse dynamics and optima. No CasADi here.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..model import DEFAULT_RIG, Model, parse_model, read_rig
from .population import SEXES, mass_at, stature_at, supported_range
from .rigfile import rig_toml
from .scaling import population_strength, scale_rig, size_factor, strength_z

__all__ = ["Body", "BodyError", "body_model", "body_model_of", "body_rig", "PRESETS", "STRENGTH_MODES", "BODIES_DATA",
           "population_strength_limits"]

BODIES_DATA = Path(__file__).resolve().parent.parent.parent / "rigs" / "bodies.toml"
STRENGTH_MODES = ("population", "size")
PRESETS = tuple(f"{sex}-{p}" for sex in SEXES for p in (5, 50, 95))


class BodyError(ValueError):
    """A body that cannot be made: the message names the field and the valid range."""


@lru_cache(maxsize=2)
def bodies_data(path: str | None = None) -> dict:
    """rigs/bodies.toml, parsed, with the strength SD over mean of rigs/ergonomics.toml as ["strength"]["cv"]."""
    data = tomllib.loads(Path(path or BODIES_DATA).read_text(encoding="utf-8"))
    ergonomics = tomllib.loads((BODIES_DATA.parent / "ergonomics.toml").read_text(encoding="utf-8"))
    data["strength"]["cv"] = ergonomics["strength"]["sd_fraction"]
    return data


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise BodyError(f"body {what} must be a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Body:
    """A body of the family: sex, stature (m), mass (kg), the percentile they came from (None for a stature and
    mass given directly), the strength mode ("population": the sex's mean strength whatever the size, as 3DSSPP
    does; "size": scaled by mass and stature) and the strength percentile (1..99, 50 the mean)."""

    sex: str
    stature: float
    mass: float
    percentile: float | None = None
    strength: str = "population"
    strength_percentile: float = 50.0

    @property
    def name(self) -> str:
        """"female-5" for a percentile body, "male-1.80m-82kg" for one given by stature and mass."""
        if self.percentile is not None:
            base = f"{self.sex}-{self.percentile:g}"
        else:
            base = f"{self.sex}-{self.stature:.2f}m-{self.mass:g}kg"
        extra = "" if self.strength == "population" else f"-{self.strength}-strength"
        extra += "" if self.strength_percentile == 50 else f"-strength{self.strength_percentile:g}"
        return base + extra

    @classmethod
    def make(cls, sex: str, *, percentile: float | None = None, stature: float | None = None,
             mass: float | None = None, strength: str = "population", strength_percentile: float = 50.0) -> Body:
        """Validate and complete a body: a percentile gives both stature and mass; otherwise both are needed and
        must lie within the sex's 1st to 99th percentile. Raises BodyError with the valid range."""
        if sex not in SEXES:
            raise BodyError(f"body sex must be one of {', '.join(SEXES)}, got {sex!r}")
        table = bodies_data()["population"][sex]
        if strength not in STRENGTH_MODES:
            raise BodyError(f"body strength must be one of {', '.join(STRENGTH_MODES)}, got {strength!r}")
        sp = _number(strength_percentile, "strength_percentile")
        if not 1 <= sp <= 99:
            raise BodyError(f"body strength_percentile must be within 1..99, got {sp:g}")
        if percentile is not None:
            if stature is not None or mass is not None:
                raise BodyError("give a body either a percentile or a stature and mass, not both")
            p = _number(percentile, "percentile")
            if not 1 <= p <= 99:
                raise BodyError(f"body percentile must be within 1..99, got {p:g}")
            return cls(sex, stature_at(table, p), mass_at(table, p), p, strength, sp)
        if stature is None or mass is None:
            raise BodyError("a body needs a percentile, or both a stature (m) and a mass (kg)")
        h, w = _number(stature, "stature"), _number(mass, "mass")
        for value, kind, unit in ((h, "stature", "m"), (w, "mass", "kg")):
            lo, hi = supported_range(table, kind)
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise BodyError(f"body {kind} {value:g} {unit} is outside what the {sex} population tables support: "
                                f"{lo:.3g}..{hi:.3g} {unit} (the 1st to 99th percentile)")
        return cls(sex, h, w, None, strength, sp)

    @classmethod
    def from_spec(cls, spec: Any) -> Body:
        """A body from a task file's "body" field: a preset name ("female-5", "male-95", ...) or an object
        {"sex", "percentile"} / {"sex", "stature", "mass"}, optionally "strength" and "strength_percentile"."""
        if isinstance(spec, str):
            sex, _, p = spec.partition("-")
            if sex not in SEXES or not p.replace(".", "", 1).isdigit():
                raise BodyError(f"unknown body {spec!r}; presets: {', '.join(PRESETS)} (or any SEX-PERCENTILE, "
                                f"percentile 1..99)")
            return cls.make(sex, percentile=float(p))
        if not isinstance(spec, dict):
            raise BodyError(f"body must be a preset name or an object, got {spec!r}")
        allowed = {"sex", "percentile", "stature", "mass", "strength", "strength_percentile"}
        unknown = sorted(set(spec) - allowed)
        if unknown:
            raise BodyError(f"body: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
        if "sex" not in spec:
            raise BodyError("body: missing field 'sex'")
        return cls.make(spec["sex"], percentile=spec.get("percentile"), stature=spec.get("stature"),
                        mass=spec.get("mass"), strength=spec.get("strength", "population"),
                        strength_percentile=spec.get("strength_percentile", 50.0))

    @classmethod
    def from_record(cls, d: dict) -> Body:
        """The body a Model or result records (to_dict's form)."""
        spec = {k: v for k, v in d.items() if k in ("sex", "strength", "strength_percentile")}
        if d.get("percentile") is not None:
            spec["percentile"] = d["percentile"]
        else:
            spec["stature"], spec["mass"] = d["stature"], d["mass"]
        return cls.from_spec(spec)

    def to_dict(self) -> dict:
        d = {"sex": self.sex, "stature": self.stature, "mass": self.mass}
        if self.percentile is not None:
            d["percentile"] = self.percentile
        if self.strength != "population":
            d["strength"] = self.strength
        if self.strength_percentile != 50:
            d["strength_percentile"] = self.strength_percentile
        return d

    def spec(self) -> dict:
        """The shortest task-file form that makes this body again."""
        d: dict = {"sex": self.sex}
        if self.percentile is not None:
            d["percentile"] = self.percentile
        else:
            d["stature"], d["mass"] = self.stature, self.mass
        if self.strength != "population":
            d["strength"] = self.strength
        if self.strength_percentile != 50:
            d["strength_percentile"] = self.strength_percentile
        return d


def _torque_factors(body: Body, doc: dict, data: dict) -> dict[str, tuple[float, float]]:
    """Per joint (torque_pos, torque_neg) factor on the reference limits: the sex's mean ratio, times the size
    factor ("size" mode), times (1 + z(strength percentile) cv)."""
    base = population_strength(doc, data, body.sex)
    S = 1.0
    if body.strength == "size":
        table = data["population"][body.sex]
        S = size_factor(data, body.stature, body.mass, stature_at(table, 50), mass_at(table, 50))
    k = S * (1.0 + strength_z(body.strength_percentile) * data["strength"]["cv"])     # > 0 for percentiles 1..99
    return {name: (kp * k, kn * k) for name, (kp, kn) in base.items()}


def body_rig(body: Body) -> str:
    """The rig file (TOML text) of a body, scaled from rigs/santos21.toml."""
    doc = _reference_doc()
    data = bodies_data()
    scaled = scale_rig(doc, data, body.sex, body.stature, body.mass, _torque_factors(body, doc, data))
    scaled["model"]["name"] = f"santos21 {body.name}"
    scaled["model"]["description"] = (f"Santos 21-DOF upper body scaled to a {body.sex} of {body.stature:.4g} m and "
                                      f"{body.mass:.4g} kg (solver/bodies, rigs/bodies.toml)")
    scaled["model"]["body"] = {**body.to_dict(), "name": body.name}
    return rig_toml(scaled, header=f"Santos body {body.name}: generated by solver/bodies from rigs/santos21.toml.\n"
                                   "Regenerate rather than edit: python -m solver body ... -o FILE.toml")


@lru_cache(maxsize=32)
def body_model_of(body: Body) -> Model:
    """The Model of a Body (made once per body and kept for the next 32)."""
    text = body_rig(body)
    return parse_model(tomllib.loads(text), DEFAULT_RIG, hashlib.sha256(text.encode("utf-8")).hexdigest())


def body_model(sex: str, *, percentile: float | None = None, stature: float | None = None, mass: float | None = None,
               strength: str = "population", strength_percentile: float = 50.0) -> Model:
    """The Model of a body of the family (see Body.make for the arguments and their ranges)."""
    return body_model_of(Body.make(sex, percentile=percentile, stature=stature, mass=mass, strength=strength,
                            strength_percentile=strength_percentile))


@lru_cache(maxsize=1)
def _reference_doc() -> dict:
    return read_rig(DEFAULT_RIG)[0]


def population_strength_limits(model: Model, sex: str) -> tuple[Any, Any]:
    """The mean strength (torque_pos, torque_neg arrays, N m) of the sex's population, for the model's joints:
    the reference rig's limits times the sex's ratios, independent of the body's size (3DSSPP's convention)."""
    doc = _reference_doc()
    factors = population_strength(doc, bodies_data(), sex)
    ref = {j["name"]: (j["torque_pos"], j["torque_neg"]) for j in doc["joint"]}
    pos = np.array([ref[n][0] * factors[n][0] for n in model.joint_names])
    neg = np.array([ref[n][1] * factors[n][1] for n in model.joint_names])
    return pos, neg
