# SPDX-License-Identifier: GPL-3.0-or-later
"""Posture angles for RULA: segment angles (deg) from the model's joint centres and link rotations, not DH angles.
Root frame of docs/frames.md (x forward, y up, z right)."""
from __future__ import annotations

import numpy as np

from ..kinematics import joint_centres, link_motions
from ..model import Model

__all__ = ["posture_angles", "joint_groups"]


def posture_angles(model: Model, q: np.ndarray, motions: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per sample (deg): upper-arm flexion and sideways elevation vs. the thorax, elbow flexion, wrist flexion and
    deviation, trunk flexion and side bend vs. vertical, trunk twist, clavicle elevation, forearm rotation.
    motions: link_motions(model, q), if already computed."""
    q = np.atleast_2d(q)
    idx = {j.name: i for i, j in enumerate(model.joints)}
    motions = link_motions(model, q) if motions is None else motions
    centres, rot = joint_centres(model, q, motions), motions[..., :3, :3]
    thorax = rot[:, idx["spine4_axial_rotation"] + 1]                      # the upper thorax's rotation
    arm = centres[:, idx["elbow_flexion"]] - centres[:, idx["shoulder_flexion"]]
    v = np.einsum("sba,sb->sa", thorax, arm)                               # in thorax axes (x fwd, y up, z right)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    elevation = np.degrees(np.arccos(np.clip(-v[:, 1], -1, 1)))
    behind = (v[:, 0] < 0) & (np.abs(v[:, 0]) > np.abs(v[:, 2]))
    flexion = np.where(behind, -elevation, elevation)
    sideways = np.degrees(np.arcsin(np.clip(v[:, 2], -1, 1)))             # out of the sagittal plane, to the right
    up = thorax[:, :, 1]                                                   # thorax long axis in the root frame
    deg = np.degrees
    return {
        "upper_arm_flexion": flexion, "upper_arm_abduction": sideways,
        "elbow_flexion": deg(q[:, idx["elbow_flexion"]]),
        "wrist_flexion": deg(q[:, idx["wrist_flexion"]]), "wrist_deviation": deg(q[:, idx["wrist_abduction"]]),
        "forearm_rotation": deg(q[:, idx["forearm_pronation"]]),
        "clavicle_elevation": deg(q[:, idx["clavicle_abduction"]]),
        "trunk_flexion": deg(np.arctan2(up[:, 0], up[:, 1])), "trunk_side_bend": deg(np.arctan2(up[:, 2], up[:, 1])),
        "trunk_twist": deg(sum(q[:, idx[f"spine{k}_axial_rotation"]] for k in range(1, 5))),
    }



def joint_groups(model: Model) -> dict[str, list[int]]:
    """Joints as people name them: consecutive DOFs sharing a centre (spine1..4, clavicle, shoulder, elbow,
    wrist), named by their DOFs' common prefix or the first DOF's first word; values are DOF indices."""
    groups: list[list[int]] = []
    for i, j in enumerate(model.joints):
        if groups and np.allclose(model.joints[groups[-1][0]].centre, j.centre):
            groups[-1].append(i)
        else:
            groups.append([i])
    out = {}
    for g in groups:
        names = [model.joints[i].name for i in g]
        prefix = names[0].split("_")[0]
        out[prefix] = g
    return out

