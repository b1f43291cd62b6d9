# SPDX-License-Identifier: GPL-3.0-or-later
"""The immutable human model: joints, links and body data loaded from a rig file in rigs/.

Frames and units follow docs/frames.md: SI units, radians; link i's data are in DH frame i.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .checks import number
from .rig import RigError, derive_dh, link_inertias

__all__ = ["Joint", "Link", "Segment", "Model", "RigError", "load_model", "read_rig", "parse_model", "DEFAULT_RIG"]

DEFAULT_RIG = Path(__file__).resolve().parent.parent / "rigs" / "santos21.toml"
SCHEMA = "santos-rig/1"


def _frozen(a: Any, dtype=float) -> np.ndarray:
    """A read-only float copy of `a`."""
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Joint:
    """One revolute DOF. Angles in rad, stiffness in N m/rad, torques in N m (both limits positive)."""

    index: int               # 1..n, the paper's numbering
    name: str
    centre: np.ndarray       # (3,) m, root frame, reference posture q = 0
    axis: np.ndarray         # (3,) unit vector, root frame, q = 0
    lower: float
    upper: float
    neutral: float
    stiffness: float
    torque_pos: float        # largest actuator torque driving q up
    torque_neg: float        # largest actuator torque driving q down (magnitude)


@dataclass(frozen=True, eq=False)
class Link:
    """Rigid link i (moved by joint i): mass in kg, com (3,) in m and inertia (3, 3) in kg m^2 about the
    centre of mass, both in DH frame i. Massless links (inside multi-DOF joints) have mass 0."""

    index: int
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    segments: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Segment:
    """A body segment as the rig file gives it: a rod from `proximal` to `distal` (m, root frame, q = 0) carried by
    link `link`, with its mass (kg), centre of mass (m, root frame) and transverse and longitudinal radii of
    gyration (m) about it."""

    name: str
    link: int
    mass: float
    proximal: np.ndarray
    distal: np.ndarray
    com: np.ndarray
    gyration: np.ndarray


@dataclass(frozen=True, eq=False)
class Model:
    """A serial chain of revolute joints with standard DH kinematics (paper eq. 2). Immutable.

    Compared by identity; built CasADi functions are shared between models with the same numbers through
    `fingerprint` (solver/cache.py), so they never keep a model alive.
    """

    name: str
    description: str
    path: Path
    sha256: str              # hash of the rig file's bytes
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    dh: np.ndarray           # (n, 4): theta_offset, d, a, alpha (rad, m, m, rad); theta_i = q_i + theta_offset_i
    base: np.ndarray         # (4, 4): root frame -> DH frame 0
    gravity: np.ndarray      # (3,) m/s^2, root frame
    end_effector: np.ndarray  # (3,) m, grip point in the last DH frame
    body_mass: float         # kg, whole body (for the basal metabolic rate)
    stature: float           # m
    heat_scale: float        # W; h_m,i = heat_scale / tau_max,i
    segments: tuple[Segment, ...] = ()
    body: dict | None = None                # the body of the family it was made for (solver/bodies), if any
    grip_rest: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(3)))   # (3,) m, the grip point in the root frame at q = 0

    @property
    def body_name(self) -> str | None:
        """The body's name ("female-5", ...) for a body of the family, else None."""
        return self.body.get("name") if self.body is not None else None

    @cached_property
    def fingerprint(self) -> str:
        """sha256 of every number that shapes the model's functions (DH table, base, gravity, grip, links' mass,
        COM and inertia, joint limits, springs and strengths, body mass, stature, heat scale): models with equal
        numbers share their built CasADi functions, whatever their file or name."""
        h = hashlib.sha256()
        for a in (self.dh, self.base, self.gravity, self.end_effector,
                  [self.body_mass, self.stature, self.heat_scale, self.n_dof]):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        for link in self.links:
            h.update(np.r_[link.mass, link.com, link.inertia.ravel()].astype(float).tobytes())
        for f in ("lower", "upper", "neutral", "stiffness", "torque_pos", "torque_neg"):
            h.update(self.per_joint(f).tobytes())
        return h.hexdigest()

    @property
    def n_dof(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def per_joint(self, field: str) -> np.ndarray:
        """One Joint attribute for all joints, as an (n,) array (e.g. "lower", "torque_pos")."""
        return np.array([getattr(j, field) for j in self.joints], dtype=float)

    lower = property(lambda self: self.per_joint("lower"), doc="Lower joint limits (n,), rad.")
    upper = property(lambda self: self.per_joint("upper"), doc="Upper joint limits (n,), rad.")
    neutral = property(lambda self: self.per_joint("neutral"), doc="Spring neutral angles qN (n,), rad.")
    stiffness = property(lambda self: self.per_joint("stiffness"), doc="Joint stiffness k (n,), N m/rad.")
    torque_pos = property(lambda self: self.per_joint("torque_pos"), doc="Max actuator torque driving q up, N m.")
    torque_neg = property(lambda self: self.per_joint("torque_neg"), doc="Max actuator torque driving q down, N m.")

    def torque_limit(self, tau: np.ndarray) -> np.ndarray:
        """The actuator torque limit (N m, positive) in the direction of each torque; tau is (..., n)."""
        return np.where(np.asarray(tau) >= 0, self.torque_pos, self.torque_neg)

    @property
    def moving_mass(self) -> float:
        """Total mass carried by the chain's links, kg."""
        return float(sum(link.mass for link in self.links))

    def joint_index(self, name: str) -> int:
        """The 1-based index of the joint called `name`."""
        for j in self.joints:
            if j.name == name:
                return j.index
        raise KeyError(f"unknown joint {name!r}; the model's joints are: {', '.join(self.joint_names)}")


# --------------------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------------------

def _number(table: dict, key: str, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if key not in table:
        raise RigError(f"{where}: missing field '{key}'")
    return number(table[key], f"{where}: field '{key}'", RigError, positive=positive, nonneg=nonneg)


def _vector(table: dict, key: str, where: str, size: int = 3, *, unit: bool = False) -> np.ndarray:
    if key not in table:
        raise RigError(f"{where}: missing field '{key}'")
    v = table[key]
    if not isinstance(v, list) or len(v) != size:
        raise RigError(f"{where}: field '{key}' must be a list of {size} numbers, got {v!r}")
    arr = np.array([number(x, f"{where}: field '{key}'[{i}]", RigError) for i, x in enumerate(v)])
    if unit:
        norm = float(np.linalg.norm(arr))
        if norm < 1e-9:
            raise RigError(f"{where}: field '{key}' must be a non-zero direction")
        arr = arr / norm
    return arr


def _string(table: dict, key: str, where: str) -> str:
    if key not in table:
        raise RigError(f"{where}: missing field '{key}'")
    v = table[key]
    if not isinstance(v, str) or not v:
        raise RigError(f"{where}: field '{key}' must be a non-empty string, got {v!r}")
    return v


def _table(doc: dict, key: str, where: str) -> dict:
    v = doc.get(key)
    if not isinstance(v, dict):
        raise RigError(f"{where}: missing table [{key}]")
    return v


def _parse_joint(index: int, t: Any) -> Joint:
    if not isinstance(t, dict):
        raise RigError(f"joint {index}: must be a table")
    where = f"joint {index}"
    name = _string(t, "name", where)
    if not name.isidentifier() or name != name.lower():
        raise RigError(f"joint {index} ({name!r}): field 'name' must be a snake_case identifier")
    where = f"joint {index} ({name})"
    lower = math.radians(_number(t, "lower", where))
    upper = math.radians(_number(t, "upper", where))
    if lower > upper:
        raise RigError(f"{where}: lower limit {math.degrees(lower):g} deg is above upper limit "
                       f"{math.degrees(upper):g} deg")
    neutral = math.radians(_number(t, "neutral", where))
    if not lower <= neutral <= upper:
        raise RigError(f"{where}: neutral angle {math.degrees(neutral):g} deg lies outside its limits")
    return Joint(
        index=index,
        name=name,
        centre=_frozen(_vector(t, "centre", where)),
        axis=_frozen(_vector(t, "axis", where, unit=True)),
        lower=lower,
        upper=upper,
        neutral=neutral,
        stiffness=_number(t, "stiffness", where, nonneg=True),
        torque_pos=_number(t, "torque_pos", where, positive=True),
        torque_neg=_number(t, "torque_neg", where, positive=True),
    )


def _parse_segment(k: int, t: Any, joint_names: list[str]) -> Segment:
    if not isinstance(t, dict):
        raise RigError(f"segment {k}: must be a table")
    name = _string(t, "name", f"segment {k}")
    where = f"segment {k} ({name})"
    joint = _string(t, "joint", where)
    if joint not in joint_names:
        raise RigError(f"{where}: field 'joint' names unknown joint {joint!r}")
    proximal = _vector(t, "proximal", where)
    distal = _vector(t, "distal", where)
    if np.linalg.norm(distal - proximal) < 1e-9:
        raise RigError(f"{where}: 'proximal' and 'distal' coincide")
    gyration = _vector(t, "gyration", where, size=2)
    if np.any(gyration < 0):
        raise RigError(f"{where}: field 'gyration' must not be negative, got {gyration.tolist()}")
    return Segment(name=name, link=joint_names.index(joint) + 1, mass=_number(t, "mass", where, positive=True),
                   proximal=_frozen(proximal), distal=_frozen(distal), com=_frozen(_vector(t, "com", where)),
                   gyration=_frozen(gyration))


def parse_model(doc: dict, path: Path, sha256: str = "") -> Model:
    """Build a Model from a parsed rig document; raises RigError naming the joint and field at fault."""
    if doc.get("schema") != SCHEMA:
        raise RigError(f"field 'schema' must be {SCHEMA!r}, got {doc.get('schema')!r}")
    m = _table(doc, "model", "rig")
    ee = _table(doc, "end_effector", "rig")
    joints_raw = doc.get("joint")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise RigError("rig: no [[joint]] entries")
    n_expected = _number(m, "n_dof", "[model]", positive=True)
    if n_expected != len(joints_raw):
        raise RigError(f"[model]: n_dof is {n_expected:g} but the file has {len(joints_raw)} joints")
    joints = tuple(_parse_joint(i + 1, t) for i, t in enumerate(joints_raw))
    names = [j.name for j in joints]
    dupes = sorted({x for x in names if names.count(x) > 1})
    if dupes:
        raise RigError(f"rig: duplicate joint names: {', '.join(dupes)}")
    segments_raw = doc.get("segment")
    if not isinstance(segments_raw, list) or not segments_raw:
        raise RigError("rig: no [[segment]] entries")
    segments = [_parse_segment(k + 1, t, names) for k, t in enumerate(segments_raw)]

    gravity = _vector(m, "gravity", "[model]")
    base_x = _vector(m, "base_x_axis", "[model]", unit=True)
    grip = _vector(ee, "point", "[end_effector]")
    tip_x = _vector(ee, "x_axis", "[end_effector]", unit=True)
    frames, dh = derive_dh([j.centre for j in joints], [j.axis for j in joints], base_x, tip_x, names)
    base = frames[0]
    last = frames[-1]
    end_effector = last[:3, :3].T @ (grip - last[:3, 3])
    links = tuple(
        Link(index=i + 1, mass=mass, com=_frozen(com), inertia=_frozen(inertia), segments=segs)
        for i, (mass, com, inertia, segs) in enumerate(link_inertias(frames, segments, len(joints)))
    )
    return Model(
        name=_string(m, "name", "[model]"),
        description=str(m.get("description", "")),
        path=path,
        sha256=sha256,
        joints=joints,
        links=links,
        dh=_frozen(dh),
        base=_frozen(base),
        gravity=_frozen(gravity),
        end_effector=_frozen(end_effector),
        body_mass=_number(m, "body_mass", "[model]", positive=True),
        stature=_number(m, "stature", "[model]", positive=True),
        heat_scale=_number(m, "heat_scale", "[model]", nonneg=True),
        segments=tuple(segments),
        grip_rest=_frozen(grip),
        body=dict(m["body"]) if isinstance(m.get("body"), dict) else None,
    )


def read_rig(path: str | Path | None = None) -> tuple[dict, Path, str]:
    """A rig file's parsed TOML document, its path and the sha256 of its bytes (default: rigs/santos21.toml).
    Raises RigError for a missing, unreadable or malformed file; parse_model validates the content."""
    p = Path(path) if path is not None else DEFAULT_RIG
    raw = _rig_bytes(p)
    return _rig_doc(raw, p), p, hashlib.sha256(raw).hexdigest()


def _rig_bytes(p: Path) -> bytes:
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise RigError(f"rig file not found: {p}") from None
    except OSError as e:
        raise RigError(f"cannot read rig file {p}: {e.strerror}") from None


def _rig_doc(raw: bytes, p: Path) -> dict:
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise RigError(f"{p}: not a valid TOML file: {e}") from None


_loaded: dict[tuple[str, str], Model] = {}     # (path, sha256 of its bytes) -> the Model parsed from them
_LOADED_MAX = 16


def load_model(path: str | Path | None = None) -> Model:
    """Load and validate a rig file (default: rigs/santos21.toml). Raises RigError (a ValueError).

    The file is read every time; a file whose bytes were parsed before (by their sha256) gives the same immutable
    Model again, so a warm re-solve in a long-lived process does not parse its rig anew (15-20 ms)."""
    p = Path(path) if path is not None else DEFAULT_RIG
    raw = _rig_bytes(p)
    sha = hashlib.sha256(raw).hexdigest()
    found = _loaded.get((str(p), sha))
    if found is not None:
        return found
    try:
        model = parse_model(_rig_doc(raw, p), p, sha)
    except RigError as e:
        raise RigError(f"{p.name}: {e}") from None
    if len(_loaded) >= _LOADED_MAX:
        _loaded.clear()
    _loaded[(str(p), sha)] = model
    return model
