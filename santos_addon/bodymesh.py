# SPDX-License-Identifier: GPL-3.0-or-later
"""The human body mesh of a Santos rig: MakeHuman's CC0 body (data/body_mesh.npz, tools/build_body_mesh.py)
shaped for a body of the family and fitted to the rig's joint centres, with weights on the Santos bones. No bpy.

All positions are in the root frame at q = 0 (m; docs/frames.md). The fit:
1. The six templates (female and male at MakeHuman's minimum, average and maximum weight) are blended by sex and
   body mass index, then scaled uniformly to the body's stature.
2. Each region gets a transform from MakeHuman's landmarks to the rig: the legs and pelvis (static: they never
   move) stretch so that the feet stand on the floor at the body's standing height below the waist; the trunk,
   head and left arm stretch so that MakeHuman's neck lands on the rig's neck; the right clavicle, upper arm,
   forearm and hand each map MakeHuman's bone onto the rig's (rotation, stretch along the bone), which also
   takes the arm from MakeHuman's A-pose to the rig's hanging arm, thumb forward. The left arm swings down about
   its shoulder to hang beside the body.
3. The transforms are blended per vertex by the Santos weights with dual quaternions (no collapse at the
   shoulder and elbow), smoothed further over the mesh around the right shoulder (so that taking the arm down
   from the A-pose folds no face in the armpit); the stretch along each bone is blended linearly.
Weights: the right arm's regions go to their Santos bones by MakeHuman's own weights; the trunk, neck and head
go to the four trunk bones by height, blended over BLEND m around each spine joint; the left arm rides on the
upper thorax; the legs and everything below the waist joint (less BLEND) are static. Then they are smoothed
over the mesh (smoothed_weights) around the right shoulder and across the waist, where the skin folds most.
Each face shows the segment its vertices' weights favour before that smoothing (BodyMesh.face_bones).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .rigmap import RigMap

__all__ = ["BodyMesh", "BodyMeshError", "DATA", "body_mesh", "mesh_data", "weight_level", "floor_height", "STATIC"]

DATA = Path(__file__).resolve().parent / "data" / "body_mesh.npz"
BLEND = 0.03            # m: half-width of the weight blend around each spine joint and the waist
STATIC = "static"       # the weight column of vertices that never move (pelvis, legs)
SMOOTH_SHOULDER = 0.20  # m: the weights are smoothed within this distance of the right shoulder joint,
SMOOTH_WAIST = 0.08     # m: and within this height of the waist joint,
SMOOTH_ITERATIONS = 40   # this many times (smoothed_weights)
FIT_SHOULDER = 0.15     # m, and
FIT_ITERATIONS = 40     # times: the smoothing of the weights that blend the fit around the right shoulder
# the grip: flexion (rad) of each finger's three joints, base to tip, toward the grip point (finger 1 the thumb)
GRIP_FLEXION = {1: (0.35, 0.55, 0.45), 2: (1.05, 1.35, 0.75), 3: (1.05, 1.40, 0.75), 4: (1.05, 1.40, 0.75),
                5: (1.05, 1.35, 0.70)}
TRUNK = ("lumbar", "lower_thorax", "middle_thorax", "upper_thorax")     # segment names, root upward
ARM = {"r_clavicle": "right_shoulder_girdle", "r_upper_arm": "right_upper_arm", "r_forearm": "right_forearm",
       "r_hand": "right_hand"}                                          # region -> segment


class BodyMeshError(RuntimeError):
    """The body mesh data is missing or does not fit this rig."""


@dataclass(frozen=True)
class BodyMesh:
    vertices: np.ndarray        # (V, 3) root frame, q = 0, m
    face_sizes: np.ndarray      # (F,) vertices per face
    face_vertices: np.ndarray   # (sum of face_sizes,) vertex indices, face after face
    bones: tuple[str, ...]      # weight columns: the rig's bone names, then STATIC
    weights: np.ndarray         # (V, len(bones)), rows sum to 1
    face_bones: np.ndarray      # (F,) per face, the column of `bones` whose segment it shows (its heat colour)


@lru_cache(maxsize=2)
def mesh_data(path: str | None = None) -> dict[str, np.ndarray]:
    """The arrays of data/body_mesh.npz (built by tools/build_body_mesh.py, `make extension`)."""
    p = Path(path) if path else DATA
    if not p.exists():
        raise BodyMeshError(f"{p} is missing: run `python tools/build_body_mesh.py` (make extension does)")
    with np.load(p) as d:
        return {k: d[k] for k in d.files}


def weight_level(stature: float, mass: float) -> float:
    """MakeHuman's weight slider (0 minimum, 0.5 average, 1 maximum) for a body mass index: 17 -> 0, 22.5 -> 0.5,
    32 -> 1, linear between and clipped."""
    bmi = mass / stature ** 2
    if bmi >= 22.5:
        return float(0.5 + 0.5 * np.clip((bmi - 22.5) / 9.5, 0.0, 1.0))
    return float(0.5 - 0.5 * np.clip((22.5 - bmi) / 5.5, 0.0, 1.0))


def floor_height(rm: RigMap) -> float:
    """The height (m, root frame y) of the floor the rig's body stands on: its stature below the head's top."""
    head = next((s for s in rm.segments if s.name == "head_neck"), None)
    if head is None:
        raise BodyMeshError("the rig has no segment head_neck: the body mesh needs the Santos segments")
    return float(head.distal[1] - rm.stature)


def _blend_templates(d: dict, sex: str, level: float) -> tuple[np.ndarray, np.ndarray]:
    sexes = [str(s) for s in d["sexes"]]
    if sex not in sexes:
        raise BodyMeshError(f"no body mesh for sex {sex!r} (one of {', '.join(sexes)})")
    i = sexes.index(sex)
    lo, w = (0, level * 2.0) if level <= 0.5 else (1, level * 2.0 - 1.0)
    V = (1 - w) * d["templates"][i, lo].astype(float) + w * d["templates"][i, lo + 1].astype(float)
    L = (1 - w) * d["landmarks"][i, lo].astype(float) + w * d["landmarks"][i, lo + 1].astype(float)
    return V, L


def _skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix of v: _skew(v) @ x == v x x."""
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least rotation taking unit vector a to unit vector b."""
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = _skew(v)
    return np.eye(3) + K + K @ K / (1 + c)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


class _Fit:
    """One region's transform: v -> origin_to + R (S (v - origin_from)), S a stretch along axis_from."""

    def __init__(self, origin_from: np.ndarray, origin_to: np.ndarray, R: np.ndarray = np.eye(3),
                 axis_from: np.ndarray | None = None, stretch: float = 1.0) -> None:
        self.o0, self.o1, self.R = origin_from, origin_to, R
        a = np.zeros(3) if axis_from is None else _unit(axis_from)
        self.S = np.eye(3) + (stretch - 1.0) * np.outer(a, a)

    @staticmethod
    def bone(h0: np.ndarray, t0: np.ndarray, h1: np.ndarray, t1: np.ndarray, side0: np.ndarray | None = None,
             side1: np.ndarray | None = None, stretch: bool = True) -> "_Fit":
        """Maps the bone h0 -> t0 onto h1 -> t1; with sides, also turns about the bone so that side0 (a direction
        across the bone) goes to side1."""
        a0, a1 = _unit(t0 - h0), _unit(t1 - h1)
        R = _rotation_between(a0, a1)
        if side0 is not None and side1 is not None:
            s0 = R @ side0
            s0, s1 = _unit(s0 - (s0 @ a1) * a1), _unit(side1 - (side1 @ a1) * a1)
            R = _rotation_between(s0, s1) @ R if abs(s0 @ s1) < 1 - 1e-12 else R
        k = np.linalg.norm(t1 - h1) / np.linalg.norm(t0 - h0) if stretch else 1.0
        return _Fit(h0, h1, R, t0 - h0, k)


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products of (..., 4) arrays."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _blend(V: np.ndarray, W: np.ndarray, fits: list[_Fit]) -> np.ndarray:
    """Per-vertex blend of the fits by weights W (V, len(fits)): stretch linearly, then the rigid parts as dual
    quaternions."""
    stretched = np.einsum("vk,kij,vkj->vi", W, np.array([f.S for f in fits]),
                          V[:, None, :] - np.array([f.o0 for f in fits])[None])
    # rigid part of fit k: x -> R_k x + o1_k (x relative to its own o0, already subtracted above)
    qr = np.array([_quat(f.R) for f in fits])
    ref = qr[np.argmax(W, axis=1)]
    sign = np.sign(np.einsum("vi,ki->vk", ref, qr))
    sign[sign == 0] = 1.0
    t = np.array([np.r_[0.0, f.o1] for f in fits])
    qd = 0.5 * _qmul(t, qr)
    b_r = np.einsum("vk,ki->vi", W * sign, qr)
    b_d = np.einsum("vk,ki->vi", W * sign, qd)
    norm = np.linalg.norm(b_r, axis=1, keepdims=True)
    b_r, b_d = b_r / norm, b_d / norm
    conj = b_r * np.array([1.0, -1.0, -1.0, -1.0])
    trans = 2.0 * _qmul(b_d, conj)[:, 1:]
    p = np.concatenate([np.zeros((len(V), 1)), stretched], axis=1)
    rotated = _qmul(_qmul(b_r, p), conj)[:, 1:]
    return rotated + trans


def _face_columns(W: np.ndarray, face_sizes: np.ndarray, face_vertices: np.ndarray) -> np.ndarray:
    """(F,) per face, the weight column largest summed over its vertices: the segment the face shows. Taken from
    the weights before smoothing, so that every segment (the clavicle's shoulder cap too) keeps its own faces."""
    face_of = np.repeat(np.arange(len(face_sizes)), face_sizes)
    sums = np.zeros((len(face_sizes), W.shape[1]))
    np.add.at(sums, face_of, W[face_vertices])
    return sums.argmax(axis=1)


def smoothed_weights(W: np.ndarray, face_sizes: np.ndarray, face_vertices: np.ndarray, movable: np.ndarray,
                     iterations: int = SMOOTH_ITERATIONS, rate: float = 0.5) -> np.ndarray:
    """W with the rows of `movable` vertices relaxed toward their mesh neighbours' mean `iterations` times (the
    other rows held), rows summing to 1."""
    starts = np.r_[0, np.cumsum(face_sizes)[:-1]]
    nxt = np.roll(face_vertices, -1)                     # each face's edges: vertex -> the next one round it
    last = starts + face_sizes - 1
    nxt[last] = face_vertices[starts]
    i, j = np.r_[face_vertices, nxt], np.r_[nxt, face_vertices]
    degree = np.bincount(i, minlength=len(W)).astype(float)
    W = W.copy()
    rows = np.flatnonzero(movable & (degree > 0))
    inv = 1.0 / np.maximum(degree, 1.0)
    local = np.full(len(W), -1)
    local[rows] = np.arange(len(rows))
    edge = local[i] >= 0                                  # only the edges into the relaxed rows matter
    to, frm = local[i[edge]], j[edge]
    for _ in range(iterations):
        mean = np.column_stack([np.bincount(to, weights=W[frm, c], minlength=len(rows))
                                for c in range(W.shape[1])])
        W[rows] = (1 - rate) * W[rows] + rate * (mean * inv[rows, None])
    return W / W.sum(axis=1, keepdims=True)


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by `angle` (rad) about unit `axis` (Rodrigues)."""
    K = _skew(axis)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def close_hand(V: np.ndarray, lm: dict[str, np.ndarray], finger_weights: np.ndarray, grip: np.ndarray,
               flexion: dict[int, tuple[float, float, float]] = GRIP_FLEXION) -> np.ndarray:
    """V (template frame, m) with the right hand's fingers closed about `grip` (the same frame): each finger's
    chain of three bones (MakeHuman's finger joints lm["r_finger<k>_<j>"], j = 1..4) turns at each joint by
    flexion[k] about the axis across the finger that takes it toward the grip point; vertices follow by
    MakeHuman's finger weights (linear blend; columns finger<k>-<j> in FINGER order)."""
    out = V.copy()
    for k, angles in flexion.items():
        J = [lm[f"r_finger{k}_{j}"] for j in range(1, 5)]
        axis = np.cross(J[1] - J[0], grip - J[0])
        if np.linalg.norm(axis) < 1e-12:
            continue
        axis = axis / np.linalg.norm(axis)
        R_acc, t_acc = np.eye(3), np.zeros(3)          # the chain's transform so far: x -> R_acc x + t_acc
        for j in range(3):
            Rj = _axis_rotation(axis, angles[j])
            # rotate about joint j (its rest position), after the proximal joints' motion
            R_acc, t_acc = R_acc @ Rj, R_acc @ (J[j] - Rj @ J[j]) + t_acc
            w = finger_weights[:, 3 * (k - 1) + j]
            moved = V @ R_acc.T + t_acc
            out += w[:, None] * (moved - V)
    return out


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def body_mesh(rm: RigMap, data: dict | None = None) -> BodyMesh:
    """The body mesh of `rm`'s rig, for the body it was made for (its sex, stature and mass)."""
    d = mesh_data() if data is None else data
    names = [str(n) for n in d["landmark_names"]]
    regions = [str(r) for r in d["region_names"]]
    seg = {s.name: s for s in rm.segments}
    if "finger_weights" not in d:
        raise BodyMeshError("the body mesh data predates the grip (no finger weights): run "
                            "`python tools/build_body_mesh.py`")
    missing = [s for s in (*TRUNK, *ARM.values(), "head_neck") if s not in seg]
    if missing:
        raise BodyMeshError(f"the rig has no segment {', '.join(missing)}: the body mesh needs the Santos segments")
    stature = rm.stature
    V, L = _blend_templates(d, rm.sex, weight_level(stature, rm.mass))
    lm = dict(zip(names, L))
    k = stature / (lm["head_top"][1] - lm["ground"][1])          # uniform: the body's stature
    V = (V - lm["spine4"]) * k
    lm = {n: (p - lm["spine4"]) * k for n, p in lm.items()}

    root = seg["lumbar"].proximal
    neck = seg["head_neck"].proximal
    head_top = seg["head_neck"].distal
    floor_y = floor_height(rm)
    bone_of = {s: seg[s].bone for s in (*TRUNK, *ARM.values())}
    bones = tuple(b.name for b in rm.bones) + (STATIC,)
    col = {b: i for i, b in enumerate(bones)}

    a = (neck[1] - root[1]) / lm["neck"][1]                      # the trunk's stretch: MakeHuman's neck on the rig's

    # ---- weights on the Santos bones ----
    R = d["regions"].astype(float)
    rid = {r: i for i, r in enumerate(regions)}
    W = np.zeros((len(V), len(bones)))
    heights = [seg[s].proximal[1] for s in TRUNK]
    y = V[:, 1] * a + root[1]                                    # height on the rig's trunk
    above = [_smoothstep((y - h + BLEND) / (2 * BLEND)) for h in heights]
    W[:, col[STATIC]] += R[:, rid["rest"]] * (1 - above[0]) + R[:, rid["legs"]]
    for i, s in enumerate(TRUNK):
        part = above[i] - (above[i + 1] if i + 1 < len(TRUNK) else 0.0)
        W[:, col[bone_of[s]]] += R[:, rid["rest"]] * part
    W[:, col[bone_of["upper_thorax"]]] += R[:, rid["l_shoulder"]] + R[:, rid["l_arm"]]    # the left arm rides on it
    for region, s in ARM.items():
        W[:, col[bone_of[s]]] += R[:, rid[region]]
    W /= W.sum(axis=1, keepdims=True)
    sizes, flat = d["face_sizes"].astype(int), d["face_vertices"].astype(int)
    face_bones = _face_columns(W, sizes, flat)
    # smoother weights where the skin folds most: around the right shoulder and across the waist (the static
    # vertices stay fully static, so they hold the waist's blend in place)
    near = (np.linalg.norm(V - lm["shoulder"], axis=1) < SMOOTH_SHOULDER) | \
        ((np.abs(V[:, 1]) < SMOOTH_WAIST) & (R[:, rid["rest"]] > 0.5))          # (not the hands beside it)
    W = smoothed_weights(W, sizes, flat,
                         near & (W[:, col[STATIC]] < 1.0 - 1e-9))

    # ---- fits per weight column ----
    # above the neck, MakeHuman's head is stretched first so that the trunk's stretch puts its top on the rig's
    b = (head_top[1] - neck[1]) / (lm["head_top"][1] - lm["neck"][1])
    high = V[:, 1] > lm["neck"][1]
    V = V.copy()
    V[high, 1] = lm["neck"][1] + (V[high, 1] - lm["neck"][1]) * b / a
    trunk = _Fit(np.zeros(3), root, np.eye(3), np.array([0.0, 1.0, 0.0]), a)
    legs = _Fit(np.zeros(3), root, np.eye(3), np.array([0.0, 1.0, 0.0]), (floor_y - root[1]) / lm["ground"][1])
    sh, el, wr, hd, th = (lm[n] for n in ("shoulder", "elbow", "wrist", "hand", "thumb"))
    clav_s, ua, fa, hand = (seg[ARM[r]] for r in ("r_clavicle", "r_upper_arm", "r_forearm", "r_hand"))
    forward = np.array([1.0, 0.0, 0.0])
    thumb_dir = th - wr
    fits: dict[str, _Fit] = {b: trunk for b in bones}
    fits[STATIC] = legs
    fits[bone_of["right_shoulder_girdle"]] = _Fit.bone(lm["clavicle"], sh, clav_s.proximal, ua.proximal)
    fits[bone_of["right_upper_arm"]] = _Fit.bone(sh, el, ua.proximal, ua.distal, wr - el, forward)
    fits[bone_of["right_forearm"]] = _Fit.bone(el, wr, fa.proximal, fa.distal, thumb_dir, forward)
    fits[bone_of["right_hand"]] = _Fit.bone(wr, hd, hand.proximal, hand.distal, thumb_dir, forward, stretch=False)
    # the left arm: MakeHuman's limb swung down about its shoulder, beside the body (a rigid part of the trunk)
    l_sh, l_el = lm["l_shoulder"], lm["l_elbow"]
    swing = _rotation_between(_unit(l_el - l_sh), _unit(np.array([0.0, -1.0, -0.08])))
    column_fits = [fits[b] for b in bones]
    # the right hand closes about the grip point (the rig's, brought back through the hand's fit: no stretch)
    hand_fit = fits[bone_of["right_hand"]]
    grip = hand_fit.o0 + hand_fit.R.T @ (rm.grip_rest - hand_fit.o1)
    V = close_hand(V, lm, d["finger_weights"].astype(float), grip)
    # the fit takes the arm down from MakeHuman's A-pose: blended over a wider armpit, so that it does not fold
    W_fit = smoothed_weights(W, sizes, flat,
                             (np.linalg.norm(V - lm["shoulder"], axis=1) < FIT_SHOULDER) & (W[:, col[STATIC]] < 1e-9),
                             FIT_ITERATIONS)
    Vf = _blend(V, W_fit, column_fits)
    limb = R[:, rid["l_arm"]]
    if limb.any():
        swung = _blend((V - l_sh) @ swing.T + l_sh, W_fit, column_fits)
        Vf = Vf + limb[:, None] * (swung - Vf)
    return BodyMesh(Vf, sizes, flat, bones, W, face_bones)
