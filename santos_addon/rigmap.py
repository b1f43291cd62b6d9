# SPDX-License-Identifier: GPL-3.0-or-later
"""The armature's layout, derived from the rig file: bones, rest frames, and which Euler channel of which bone
carries each DOF. No bpy, so it is tested without Blender; the one place frames are converted (docs/frames.md).

Root frame (solver): x forward, y up, z right, origin at the waist. Armature space (Blender): (X, Y, Z) =
(-z, -x, y), so the character faces -Y with Z up. Positions in m, angles in rad.

A bone's rest frame has its joints' axes as its local axes: local Y along the bone and X, Z normal to it. Each joint
is one channel (X, Y or Z) of the bone's Euler rotation; its sign is +1 except where the joint's axis points
from the bone's tail to its head (the long-axis rotations of the spine, upper arm and forearm), where the channel
holds -q. The bone's Euler order composes its joints in chain order, as the DH chain does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..solver.model import RigError, parse_model, read_rig

__all__ = ["B", "to_blender", "from_blender", "RigMap", "BoneMap", "Channel", "SegmentMap", "load_rigmap",
           "RigMapError"]

# root frame -> armature space: (X, Y, Z) = (-z, -x, y)
B = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
AXES = "XYZ"


class RigMapError(ValueError):
    """A rig file whose [[bone]] tables do not describe a valid armature."""


def to_blender(v: np.ndarray) -> np.ndarray:
    """Root-frame vectors (..., 3) to armature space."""
    return np.asarray(v, float) @ B.T


def from_blender(v: np.ndarray) -> np.ndarray:
    """Armature-space vectors (..., 3) to the root frame."""
    return np.asarray(v, float) @ B


@dataclass(frozen=True)
class Channel:
    """One DOF on one bone: joint index (0-based, solver order), Euler channel (0 = X, 1 = Y, 2 = Z) and sign
    (the channel holds sign * q)."""

    joint: str
    index: int
    bone: str
    axis: int
    sign: float
    torque_pos: float       # N m
    torque_neg: float       # N m
    lower: float            # rad: the joint's range
    upper: float


@dataclass(frozen=True)
class BoneMap:
    name: str
    parent: str | None
    head: np.ndarray        # (3,) root frame, m
    tail: np.ndarray        # (3,) root frame, m (head + length * the local Y axis)
    rest: np.ndarray        # (3, 3) root frame: columns are the local X, Y, Z axes
    rotation_mode: str      # Blender Euler order, e.g. "YXZ"
    channels: tuple[Channel, ...]

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.tail - self.head))

    def rest_matrix_blender(self) -> np.ndarray:
        """(4, 4) rest matrix in armature space (Bone.matrix_local)."""
        M = np.eye(4)
        M[:3, :3] = B @ self.rest
        M[:3, 3] = B @ self.head
        return M


@dataclass(frozen=True)
class SegmentMap:
    name: str
    bone: str
    proximal: np.ndarray    # (3,) root frame, m
    distal: np.ndarray
    mass: float             # kg


@dataclass(frozen=True)
class RigMap:
    name: str
    path: Path
    bones: tuple[BoneMap, ...]
    channels: tuple[Channel, ...]         # in solver joint order
    segments: tuple[SegmentMap, ...]
    grip_bone: str
    grip_local: np.ndarray                # (3,) the grip point in the grip bone's local frame, m
    grip_rest: np.ndarray                 # (3,) root frame at q = 0, m
    sex: str = "male"                     # the body the rig was made for ([model] body; santos21: a male stand-in)
    stature: float = 1.75                 # m
    mass: float = 75.0                    # kg

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(c.joint for c in self.channels)

    def bone(self, name: str) -> BoneMap:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"no bone {name!r}")

    def reach_bound(self) -> float:
        """An upper bound of the grip's distance from the waist (m): the summed lengths along the chain."""
        points = [np.zeros(3)] + [b.head for b in self.bones] + [self.grip_rest]
        return float(sum(np.linalg.norm(p1 - p0) for p0, p1 in zip(points, points[1:])))


def _vec(t: dict, key: str, where: str) -> np.ndarray:
    v = t.get(key)
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v)):
        raise RigMapError(f"{where}: {key} must be a list of 3 numbers")
    return np.array(v, float)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _bone_frame(name: str, head: np.ndarray, tail: np.ndarray, axes: list[np.ndarray]
                ) -> tuple[np.ndarray, list[tuple[int, float]]]:
    """Rest frame (columns X, Y, Z) and per joint (channel, sign) for joint axes `axes` at `head`."""
    d = _unit(tail - head)
    for i in range(len(axes)):
        for j in range(i + 1, len(axes)):
            if abs(float(axes[i] @ axes[j])) > 1e-3:
                raise RigMapError(f"bone {name}: its joints' axes must be perpendicular")
    cosines = [abs(float(a @ d)) for a in axes]
    k = int(np.argmax(cosines))
    if cosines[k] > math.cos(math.radians(45)):           # a joint along the bone: its long-axis rotation
        y = axes[k] * math.copysign(1.0, float(axes[k] @ d))
        along = {k: (1, float(axes[k] @ y))}
        others = [i for i in range(len(axes)) if i != k]
    elif len(axes) == 2:
        y = _unit(np.cross(axes[0], axes[1]))
        y = y * math.copysign(1.0, float(y @ d))
        along, others = {}, [0, 1]
    elif len(axes) == 1:                                   # a hinge: Y is the bone's direction normal to the axis
        y = _unit(d - float(d @ axes[0]) * axes[0])
        along, others = {}, [0]
    else:
        raise RigMapError(f"bone {name}: one of its three joint axes must run along the bone (head to tail)")
    out: dict[int, tuple[int, float]] = dict(along)
    if len(others) == 2:
        a, b = others
        if float(np.cross(axes[a], y) @ axes[b]) < 0:     # X x Y = Z must hold with both signs +1
            a, b = b, a
        x, z = axes[a], axes[b]
        out[a], out[b] = (0, 1.0), (2, 1.0)
    elif len(others) == 1:
        x = axes[others[0]]
        z = np.cross(x, y)
        out[others[0]] = (0, 1.0)
    else:
        x = _unit(np.cross(y, np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])))
        z = np.cross(x, y)
    R = np.column_stack([x, y, z])
    if abs(np.linalg.det(R) - 1.0) > 1e-6:
        raise RigMapError(f"bone {name}: joint axes give no right-handed frame")
    return R, [out[i] for i in range(len(axes))]


def load_rigmap(path: str | Path | None = None) -> RigMap:
    """The armature of a rig file (schema santos-rig/1; default rigs/santos21.toml): its joints, segments and grip
    point as the solver reads and validates them (solver/model.py), and its [[bone]] tables."""
    try:
        doc, path, sha = read_rig(path)
        model = parse_model(doc, path, sha)
    except RigError as e:
        raise RigMapError(str(e)) from None
    by_name = {j.name: (j.index - 1, np.asarray(j.centre), np.asarray(j.axis), j.torque_pos, j.torque_neg,
                        j.lower, j.upper) for j in model.joints}
    bones_raw = doc.get("bone")
    if not isinstance(bones_raw, list) or not bones_raw:
        raise RigMapError(f"{path}: no [[bone]] tables: the armature cannot be built")
    bones: list[BoneMap] = []
    channels: dict[int, Channel] = {}
    expected = 0
    for k, t in enumerate(bones_raw):
        name = t.get("name")
        where = f"bone {k + 1} ({name})"
        names = t.get("joints")
        if not isinstance(name, str) or not isinstance(names, list) or not names:
            raise RigMapError(f"{where}: needs a name and a non-empty list of joints")
        info = []
        for jn in names:
            if jn not in by_name:
                raise RigMapError(f"{where}: unknown joint {jn!r}")
            info.append(by_name[jn])
        idx = [i for i, *_ in info]
        if idx != list(range(expected, expected + len(idx))):
            raise RigMapError(f"{where}: its joints must be the next ones in the chain (joint {expected + 1} onward)")
        expected += len(idx)
        head = info[0][1]
        if any(np.linalg.norm(c - head) > 1e-9 for _, c, *_ in info):
            raise RigMapError(f"{where}: its joints must share one centre")
        guide = _vec(t, "tail", where)
        if np.linalg.norm(guide - head) < 1e-3:
            raise RigMapError(f"{where}: tail is at the head")
        R, assign = _bone_frame(name, head, guide, [a for _, _, a, *_ in info])
        tail = head + np.linalg.norm(guide - head) * R[:, 1]
        chans = tuple(Channel(jn, i, name, ax, sg, tp, tn, lo, hi)
                      for jn, (i, _, _, tp, tn, lo, hi), (ax, sg) in zip(names, info, assign))
        used = [c.axis for c in chans]
        order = [a for a in range(3) if a not in used] + used[::-1]     # last letter = first joint (outermost)
        mode = "".join(AXES[a] for a in order)
        bones.append(BoneMap(name, bones[-1].name if bones else None, head, tail, R, mode, chans))
        for c in chans:
            channels[c.index] = c
    if expected != model.n_dof:
        raise RigMapError(f"{path}: the bones carry {expected} of the {model.n_dof} joints")
    bone_of = {c.joint: c.bone for c in channels.values()}
    segments = tuple(SegmentMap(s.name, bone_of[model.joints[s.link - 1].name], np.asarray(s.proximal),
                                np.asarray(s.distal), s.mass) for s in model.segments)
    grip = np.asarray(model.grip_rest)
    last = bones[-1]
    body = doc.get("model", {}).get("body")
    sex = body.get("sex") if isinstance(body, dict) and body.get("sex") in ("female", "male") else "male"
    return RigMap(name=model.name, path=path, bones=tuple(bones),
                  channels=tuple(channels[i] for i in range(model.n_dof)), segments=segments,
                  grip_bone=last.name, grip_local=last.rest.T @ (grip - last.head), grip_rest=grip,
                  sex=sex, stature=float(model.stature), mass=float(model.body_mass))
