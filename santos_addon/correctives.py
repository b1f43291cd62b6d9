# SPDX-License-Identifier: GPL-3.0-or-later
"""Corrective shapes of the human body: where a DOF bent far folds the skin over itself, a shape key that unfolds
it, driven by that DOF's angle. No bpy (build.py makes the keys and their drivers).

The body is skinned with dual quaternions (the Armature modifier's *Preserve Volume*), which keeps the shoulder
and elbow from collapsing, but a joint bent far still turns a few faces inside out in the crease: the front of
the armpit at 130 deg of shoulder flexion, the inside of the wrist at 50 deg of flexion. For each DOF alone,
at checkpoints over its range (rest, every 32nd of the range, and 80 % of the range from either end), the posed
mesh is computed as Blender skins it; where faces turn over (their normal against the rotation
their vertices' weights blend), the skin around them is relaxed in the posed mesh (a few Laplacian steps, the
rest held) until none does, and the change, taken back through each vertex's skinning rotation into the rest
pose, is that checkpoint's shape. A shape is fully on at its checkpoint and fades to nothing at the neighbouring
checkpoints on either side, so between two checkpoints the correction is blended, and at rest there is none.
A checkpoint whose folds no relaxing undoes gets no shape and is skipped: the shapes on either side blend across
it. The midpoint of every two checkpoints is checked with the blend on, and gets a shape of its own if it folds.

Frames: the root frame at q = 0 (m, rad), as bodymesh.py.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .bodymesh import STATIC, BodyMesh
from .rigmap import Channel, RigMap

__all__ = ["Corrective", "correctives", "posed", "expected_normals", "flipped_faces", "SCAN"]

SCAN = 32                 # checkpoints over a DOF's range (and rest, and 80 % of the range from either end)
RADII = (0.04, 0.064, 0.1, 0.16)    # m: the skin relaxed around folded faces, widened until it unfolds
STEPS = 100               # smoothing steps at most per radius
RATE = 0.5
OWN, AWAY = 0.99, 0.04   # a segment's own skin (weight on its bone) away (m) from its joints is never reshaped


@dataclass(frozen=True)
class Corrective:
    """A shape of one DOF: `offsets` (root frame, rest pose, m) of `vertices`, fully on at `angle` (rad), off at
    and beyond `low` and `high` (rad; equal to `angle` on the side of a range's end, where it stays on)."""

    joint: str
    bone: str
    axis: int
    sign: float
    angle: float
    low: float
    high: float
    vertices: np.ndarray
    offsets: np.ndarray

    def weight(self, q: float) -> float:
        """How much of the shape is on at angle q (rad): the driver's expression (build.py)."""
        if q <= self.angle:
            return 1.0 if self.low == self.angle else float(np.clip((q - self.low) / (self.angle - self.low), 0, 1))
        return 1.0 if self.high == self.angle else float(np.clip((self.high - q) / (self.high - self.angle), 0, 1))

    def expression(self) -> str:
        """weight() as the shape key's driver expression, of `v`, the channel's value (sign * q): a simple
        expression, which Blender evaluates without Python (so drivers work with scripts disabled)."""
        q = "v" if self.sign > 0 else "-v"
        parts = []
        if self.low < self.angle:
            parts.append(f"({q} - {self.low!r}) / {self.angle - self.low!r}")
        if self.high > self.angle:
            parts.append(f"({self.high!r} - {q}) / {self.high - self.angle!r}")
        if not parts:
            return "1.0"
        inner = parts[0] if len(parts) == 1 else f"min({parts[0]}, {parts[1]})"
        return f"clamp({inner}, 0.0, 1.0)"


class _Mesh:
    """What the checks need of a body mesh: faces as 4 indices (a triangle repeats its last), edges, weights."""

    def __init__(self, bm: BodyMesh, rm: RigMap) -> None:
        sizes, flat = bm.face_sizes, bm.face_vertices
        starts = np.r_[0, np.cumsum(sizes)[:-1]]
        idx = np.minimum(np.arange(4)[None, :], sizes[:, None] - 1) + starts[:, None]
        self.faces = flat[idx]                                           # (F, 4)
        nxt = np.roll(flat, -1)
        last = starts + sizes - 1
        nxt[last] = flat[starts]
        self.ei, self.ej = np.r_[flat, nxt], np.r_[nxt, flat]
        self.V, self.W, self.bones = bm.vertices, bm.weights, list(bm.bones)
        self.static = bm.weights[:, self.bones.index(STATIC)] > 1 - 1e-9
        self.n_rest = self.normals(self.V)
        # each segment's own skin away from its joints, which follows its bone rigidly and is never reshaped: a
        # weight of OWN or more on the bone, and more than AWAY along it from its head and from its tail (the
        # hand's: from its head only)
        self.core = np.zeros(len(self.V), bool)
        for b in rm.bones:
            along = (self.V - b.head) @ b.rest[:, 1]
            far = along > AWAY
            if b.name != rm.grip_bone:
                far &= along < np.linalg.norm(b.tail - b.head) - AWAY
            self.core |= (bm.weights[:, self.bones.index(b.name)] >= OWN) & far

    def normals(self, X: np.ndarray, faces: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Area-weighted normals (unnormalised) of `faces` of positions X."""
        return _face_normals(X, self.faces[faces])


def _face_normals(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted normals (unnormalised) of faces F (k, 4) of positions X: the cross product of the diagonals."""
    return _cross(X[F[:, 2]] - X[F[:, 0]], X[F[:, 3]] - X[F[:, 1]])


def _turned_over(normals: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Which faces point against their expected normals."""
    return np.einsum("fi,fi->f", normals, expected) < 0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) arrays (np.cross without its per-call overhead, which dominates here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _below(rm: RigMap, bone: str) -> set[str]:
    out, todo = set(), [bone]
    while todo:
        b = todo.pop()
        out.add(b)
        todo += [c.name for c in rm.bones if c.parent == b]
    return out


def _moving_weight(mesh: _Mesh, rm: RigMap, c: Channel) -> np.ndarray:
    """(V,) each vertex's weight on the bones that channel c turns (its bone and those below it)."""
    moving = _below(rm, c.bone)
    return mesh.W[:, [k for k, b in enumerate(mesh.bones) if b in moving]].sum(axis=1)


def dq_angles(wm: np.ndarray, theta: float) -> np.ndarray:
    """(V,) the angle (rad) each vertex turns by when one DOF turns its bones by theta, skinned with dual
    quaternions as Blender's Armature modifier with Preserve Volume does: the blend of the identity and a turn about
    the bone's head is a turn about the same axis through the head, by 2 atan2(w sin(theta/2), 1 - w + w
    cos(theta/2)) for the weight w on the turning bones."""
    return 2 * np.arctan2(wm * np.sin(theta / 2), 1 - wm + wm * np.cos(theta / 2))


def posed(mesh: _Mesh, rm: RigMap, c: Channel, q: float, wm: np.ndarray, rest: np.ndarray | None = None,
          only: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The mesh (or `rest`, its positions with shapes on) with DOF c alone at angle q (rad), as Blender skins it:
    (positions (V, 3), each vertex's turn (V,), rad, about the bone's head and the DOF's axis); with `only`
    (vertex indices), only those are turned (the others are left as they are)."""
    b = rm.bone(c.bone)
    phi = dq_angles(wm, c.sign * q)
    V = (mesh.V if rest is None else rest)
    if only is None:
        return _turned(V, b.head, b.rest[:, c.axis], phi), phi
    X = V.copy()
    X[only] = _turned(V[only], b.head, b.rest[:, c.axis], phi[only])
    return X, phi


def expected_normals(mesh: _Mesh, rm: RigMap, c: Channel, q: float, wm: np.ndarray, faces: np.ndarray
                     ) -> np.ndarray:
    """The rest normals of `faces` (indices) turned by the rotation their vertices' weights blend: the polar part
    of (1 - w) I + w R(axis, q), which is the turn about the same axis by atan2(w sin q, 1 - w + w cos q)."""
    a = rm.bone(c.bone).rest[:, c.axis]
    return _rotated(mesh.n_rest[faces], a, _blend_angles(wm[mesh.faces[faces]].mean(axis=1), c.sign * q))


def _blend_angles(fw: np.ndarray, theta: float) -> np.ndarray:
    """The turn (rad) of the polar part of (1 - w) I + w R(axis, theta): atan2(w sin theta, 1 - w + w cos theta)."""
    return np.arctan2(fw * np.sin(theta), 1 - fw + fw * np.cos(theta))


def flipped_faces(mesh: _Mesh, X: np.ndarray, faces: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Which of `faces` (indices) of positions X are turned inside out: their normal against the expected one."""
    return _turned_over(mesh.normals(X, faces), expected)


def _turned(V: np.ndarray, head: np.ndarray, axis: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Every point of V turned about `head` and unit `axis` by its own angle phi (rad)."""
    return head + _rotated(V - head, axis, phi)


def _split(P: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectors P (n, 3) as their parts along unit `axis`, across it, and about it (axis x P): what a turn about
    the axis keeps, scales by cos and scales by sin."""
    along = (P @ axis)[:, None] * axis
    return along, P - along, _cross(axis, P)


def _combine(parts: tuple[np.ndarray, np.ndarray, np.ndarray], phi: np.ndarray) -> np.ndarray:
    """The vectors of _split's `parts` each turned by its angle phi (n,), rad (Rodrigues)."""
    along, across, about = parts
    return along + across * np.cos(phi)[:, None] + about * np.sin(phi)[:, None]


def _rotated(P: np.ndarray, axis: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Vectors P (n, 3) each rotated about unit `axis` by its angle phi (n,), rad."""
    return _combine(_split(P, axis), phi)


class _FoldCheck:
    """Whether the mesh without shapes folds at an angle of one DOF, fast: the turn of `faces`' vertices and
    normals split, once, into their parts along, across and about the DOF's axis (posed() and expected_normals()
    for the many checkpoints that do not fold)."""

    def __init__(self, mesh: _Mesh, rm: RigMap, c: Channel, wm: np.ndarray, faces: np.ndarray) -> None:
        b = rm.bone(c.bone)
        a = b.rest[:, c.axis]
        used, local = np.unique(mesh.faces[faces], return_inverse=True)
        self.faces, self.head = local.reshape(-1, 4), b.head
        self.p, self.n = _split(mesh.V[used] - b.head, a), _split(mesh.n_rest[faces], a)
        self.w, self.fw, self.sign = wm[used], wm[mesh.faces[faces]].mean(axis=1), c.sign

    def __call__(self, q: float) -> bool:
        """True if no face turns inside out at angle q (rad)."""
        theta = self.sign * q
        X = self.head + _combine(self.p, dq_angles(self.w, theta))
        expected = _combine(self.n, _blend_angles(self.fw, theta))
        return not _turned_over(_face_normals(X, self.faces), expected).any()


def _unfold(mesh: _Mesh, rm: RigMap, c: Channel, X: np.ndarray, rest: np.ndarray, phi: np.ndarray,
            movable: np.ndarray, faces: np.ndarray, folded: np.ndarray, expected: np.ndarray) -> np.ndarray | None:
    """X with the skin around the folded ones of `faces` relaxed until none of them is turned over, or None.
    (`faces`: those with blended skin, which skinning can fold, and their neighbours; of their vertices, only the
    `movable` ones move; `rest`: the rest positions with the shapes already on, which X is turned from by the
    angles phi.) Within a radius of the folded faces, widened until it works: first the angles by which the
    vertices turn are smoothed over the mesh (spreading the crease's turn over more skin), and where that is not
    enough, the posed positions themselves."""
    b = rm.bone(c.bone)
    head, axis = b.head, b.rest[:, c.axis]
    seeds = np.unique(mesh.faces[faces[folded]])
    inside = np.zeros(len(X), bool)
    inside[np.unique(mesh.faces[faces])] = True
    inside &= movable
    if not inside[mesh.faces[faces[folded]]].any(axis=1).all():
        return None                                  # a folded face none of whose vertices may move
    cand = np.flatnonzero(inside)
    d = np.min(np.linalg.norm(mesh.V[cand, None, :] - mesh.V[None, seeds, :], axis=2), axis=1)
    for r in RADII:
        idx = cand[d < r]                                                # the region, numbered 0..k-1
        region = np.zeros(len(X), bool)
        region[idx] = True
        local = np.full(len(X), -1)
        local[idx] = np.arange(len(idx))
        into = region[mesh.ei]
        to, frm = local[mesh.ei[into]], mesh.ej[into]
        degree = np.bincount(to, minlength=len(idx)).astype(float)
        near = faces[region[mesh.faces[faces]].any(axis=1)]              # the faces the region's moves can turn
        near_expected = expected[np.searchsorted(faces, near)]
        angles, A = phi.copy(), phi[idx]
        for step in range(STEPS):
            A = (1 - RATE) * A + RATE * np.bincount(to, weights=angles[frm], minlength=len(idx)) / degree
            angles[idx] = A
            if step % 5 == 4:
                Y = X.copy()
                Y[idx] = _turned(rest[idx], head, axis, A)
                if not flipped_faces(mesh, Y, near, near_expected).any():
                    return Y
        Y = X.copy()
        for step in range(STEPS):
            mean = np.column_stack([np.bincount(to, weights=Y[frm, k], minlength=len(idx)) for k in range(3)])
            Y[idx] = (1 - RATE) * Y[idx] + RATE * mean / degree[:, None]
            if step % 5 == 4 and not flipped_faces(mesh, Y, near, near_expected).any():
                return Y
    return None


def _checkpoints(c: Channel) -> list[float]:
    """Rest, every SCAN-th of the range and 80 % of it from either end (rad), each once."""
    lo, hi = c.lower, c.upper
    pts = [0.0, hi - 0.8 * (hi - lo), lo + 0.8 * (hi - lo)]
    pts += [lo + k * (hi - lo) / SCAN for k in range(SCAN + 1)]
    out: list[float] = []
    for p in sorted(p for p in pts if lo - 1e-12 <= p <= hi + 1e-12):
        if not out or p - out[-1] > 1e-6:
            out.append(p)
    return out


_made: OrderedDict[str, tuple[Corrective, ...]] = OrderedDict()
KEEP = 4                  # the shapes of this many bodies are kept (a rig rebuilt for its body reuses them)


def _key(bm: BodyMesh, rm: RigMap) -> str:
    """What the shapes are made from: the mesh, its weights and the rig's bones and DOFs, as a digest."""
    h = hashlib.sha256()
    for a in (bm.vertices, bm.weights, bm.face_sizes, bm.face_vertices):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((bm.bones, rm.grip_bone, [(b.name, b.parent, b.head.tolist(), b.tail.tolist(), b.rest.tolist())
                                             for b in rm.bones], rm.channels)).encode())
    return h.hexdigest()


def correctives(bm: BodyMesh, rm: RigMap) -> tuple[Corrective, ...]:
    """The corrective shapes of body mesh `bm` on rig `rm`, every DOF of the rig (made once per body: the last
    KEEP are kept)."""
    key = _key(bm, rm)
    if key in _made:
        _made.move_to_end(key)
        return _made[key]
    shapes = _correctives(bm, rm)
    _made[key] = shapes
    while len(_made) > KEEP:
        _made.popitem(last=False)
    return shapes


def _correctives(bm: BodyMesh, rm: RigMap) -> tuple[Corrective, ...]:
    mesh = _Mesh(bm, rm)
    out: list[Corrective] = []
    for c in rm.channels:
        wm = _moving_weight(mesh, rm, c)
        fw = wm[mesh.faces]
        blended = ((fw > 1e-9) & (fw < 1 - 1e-9)).any(axis=1) | (fw.max(axis=1) - fw.min(axis=1) > 0.5)
        if not blended.any():
            continue                                                     # no blended skin: nothing can fold
        core = np.zeros(len(wm), bool)
        core[np.unique(mesh.faces[blended])] = True
        faces = np.flatnonzero(core[mesh.faces].any(axis=1))             # those skinning or relaxing can turn
        axis = rm.bone(c.bone).rest[:, c.axis]
        near = np.zeros(len(wm), bool)                                   # their vertices, and one ring more
        near[np.unique(mesh.faces[faces])] = True
        near[mesh.ej[near[mesh.ei]]] = True
        only = np.flatnonzero(near)
        movable = ~mesh.static & ~mesh.core                              # the skin a shape may move
        clean = _FoldCheck(mesh, rm, c, wm, faces)

        def shape_at(q: float, base: np.ndarray | None) -> tuple[bool, np.ndarray | None]:
            """(whether the mesh at q, with `base` (the blended shapes there) on, can be made free of folds, the
            offsets that do it, or None where it has none)."""
            if base is None and clean(q):
                return True, None
            rest = mesh.V if base is None else mesh.V + base
            X, phi = posed(mesh, rm, c, q, wm, rest, only)
            expected = expected_normals(mesh, rm, c, q, wm, faces)
            folded = flipped_faces(mesh, X, faces, expected)
            if not folded.any():
                return True, None
            Y = _unfold(mesh, rm, c, X, rest, phi, movable, faces, folded, expected)
            if Y is None:
                return False, None
            delta = np.zeros_like(X)
            delta[only] = _rotated(Y[only] - X[only], axis, -phi[only])  # back into the rest pose
            return True, delta if base is None else base + delta

        # the checkpoints where the mesh is clean or has a shape anchor the blend; where neither (a fold no
        # relaxing undoes), the shapes on either side blend across it
        anchors, shapes = [0.0], {}
        for q in _checkpoints(c):
            if q != 0.0 and (done := shape_at(q, None))[0]:
                anchors.append(q)
                if done[1] is not None:
                    shapes[q] = done[1]
        anchors.sort()
        for a, b in zip(anchors[:-1], anchors[1:]):                      # between them, with the blend on
            m = 0.5 * (a + b)
            base = None
            if a in shapes or b in shapes:
                base = 0.5 * shapes.get(a, 0.0) + 0.5 * shapes.get(b, 0.0) + np.zeros_like(mesh.V)
            ok, shape = shape_at(m, base)
            if ok and shape is not None:
                shapes[m] = shape
        points = sorted({*anchors, *shapes})
        for k, q in enumerate(points):
            if q in shapes:
                moved = np.flatnonzero(np.abs(shapes[q]).max(axis=1) > 1e-6)
                low = points[k - 1] if k > 0 else q
                high = points[k + 1] if k + 1 < len(points) else q
                out.append(Corrective(c.joint, c.bone, c.axis, c.sign, q, low, high, moved, shapes[q][moved]))
    return tuple(out)
