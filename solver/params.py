# SPDX-License-Identifier: GPL-3.0-or-later
"""A model's numbers as inputs of its CasADi functions, so that a body of the family changes numbers, not graphs.

Every function built from a model (kinematics.py, dynamics.py, ik.py, ocp/) takes the model's parameter vector,
values(model), as an input, and is shared by all models of one layout (layout(model).key): what stays the same
across the family of bodies: the number of joints, the DH twists alpha, the base frame, gravity, the springs
(stiffness, neutral angles), and which numbers are structurally zero. The parameters are the DH theta offsets
(rad) and non-zero DH lengths d and a (m), each link's mass (kg), non-zero centre-of-mass entries (m, DH frame)
and inertia entries (kg m^2, upper triangle, about the centre of mass), the grip point's non-zero entries (m, last
DH frame) and the torque limits torque_pos, torque_neg (N m). Zeros stay constant zeros in the graphs, so the
kernels cost what the model-specific ones did (research note on speed levers).
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .model import Model

__all__ = ["Layout", "View", "layout", "values", "symbolic", "numeric"]

_TRIU = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


@dataclass(frozen=True)
class Layout:
    """Which of a model's numbers are inputs: boolean masks over its DH lengths, link masses, COMs, inertias and
    grip point; `key` hashes them with the structural constants."""

    key: str
    n: int
    d: np.ndarray          # (n,) bool
    a: np.ndarray          # (n,) bool
    mass: np.ndarray       # (n,) bool: massless links (inside multi-DOF joints) stay 0
    com: np.ndarray        # (n, 3) bool
    inertia: np.ndarray    # (n, 6) bool, upper triangle xx, xy, xz, yy, yz, zz
    grip: np.ndarray       # (3,) bool

    @property
    def size(self) -> int:
        """Length of the parameter vector."""
        return int(3 * self.n + self.d.sum() + self.a.sum() + self.mass.sum() + self.com.sum() + self.inertia.sum()
                   + self.grip.sum())


_layouts: dict[str, Layout] = {}
_lock = threading.Lock()


def _inertia6(I: np.ndarray) -> np.ndarray:
    return np.array([I[i, j] for i, j in _TRIU])


ZERO = 1e-12       # |entry| below this (m, kg, kg m^2) is a structural zero: rounding noise of the scaling


def _structure(model: Model) -> bytes:
    """What must be equal for two models to share a layout: DH twists, base frame, gravity, springs, joints."""
    return b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in
                    (model.dh[:, 3], model.base, model.gravity, model.stiffness, model.neutral, [model.n_dof]))


def _masks(model: Model) -> dict[str, np.ndarray]:
    nz = lambda a: np.abs(np.asarray(a, float)) > ZERO                            # noqa: E731
    return dict(d=nz(model.dh[:, 1]), a=nz(model.dh[:, 2]), mass=nz([l.mass for l in model.links]),
                com=nz([l.com for l in model.links]), inertia=nz([_inertia6(l.inertia) for l in model.links]),
                grip=nz(model.end_effector))


_family: list = []
# what the family's outer bodies are made from: their union of masks is kept on disk under a hash of these files'
# bytes (making the six bodies is 0.15-0.25 s of every process's first layout; docs/performance.md). A stale file
# could only split the family into more layouts (more kernels to build), never give wrong numbers: layout() always
# adds the model's own masks
_FAMILY_SOURCES = ("rigs/santos21.toml", "rigs/bodies.toml", "solver/bodies/__init__.py",
                   "solver/bodies/population.py", "solver/bodies/scaling.py", "solver/bodies/rigfile.py",
                   "solver/model.py", "solver/rig.py", "solver/params.py")
_FAMILY_VERSION = 1


def _family_file() -> Path | None:
    """The disk file of the family's masks (in the user cache folder, beside the compiled kernels), or None
    where a source is missing."""
    from .ocp.compiled import cache_dir
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256(f"santos-family-masks/{_FAMILY_VERSION}".encode())
    for name in _FAMILY_SOURCES:
        try:
            h.update((root / name).read_bytes())
        except OSError:
            return None
    return cache_dir().parent / "layouts" / f"family-{h.hexdigest()[:32]}.json"


def _read_family(path: Path | None) -> tuple[bytes, dict[str, np.ndarray]] | None:
    if path is None or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        union = {k: np.array(v, dtype=bool) for k, v in doc["masks"].items()}
        return bytes.fromhex(doc["structure"]), union
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None                          # unreadable: made again and written anew


def _write_family(path: Path | None, structure: bytes, union: dict[str, np.ndarray]) -> None:
    """Written atomically; where the cache folder cannot be written, kept in memory only."""
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_text(json.dumps({"structure": structure.hex(), "masks": {k: v.tolist() for k, v in union.items()}}))
        os.replace(tmp, path)
    except OSError:
        pass


def _family_masks(model: Model) -> dict[str, np.ndarray] | None:
    """The union of the masks of the family's outer bodies (smallest and largest of each sex), where the model
    shares their structure: so that every body of the family has one layout, whichever entries its scaling
    happens to leave at zero. Made once per machine and source version (_family_file), then read."""
    if not _family:
        path = _family_file()
        found = _read_family(path)
        if found is None:
            from .bodies import body_model
            outer = [body_model(sex, percentile=p) for sex in ("female", "male") for p in (1, 50, 99)]
            union = _masks(outer[0])
            for m in outer[1:]:
                union = {k: union[k] | v for k, v in _masks(m).items()}
            found = (_structure(outer[0]), union)
            _write_family(path, *found)
        _family.append(found)
    structure, union = _family[0]
    return union if _structure(model) == structure else None


def layout(model: Model) -> Layout:
    """The model's layout (kept per fingerprint: models with equal numbers share it)."""
    with _lock:
        found = _layouts.get(model.fingerprint)
    if found is not None:
        return found
    masks = _masks(model)
    family = _family_masks(model)
    if family is not None:
        masks = {k: masks[k] | family[k] for k in masks}
    h = hashlib.sha256(_structure(model))
    for m in masks.values():
        h.update(np.ascontiguousarray(m).tobytes())
    found = Layout(key=h.hexdigest(), n=model.n_dof, **masks)
    with _lock:
        if len(_layouts) > 256:
            _layouts.clear()
        _layouts[model.fingerprint] = found
    return found


def values(model: Model) -> np.ndarray:
    """The model's parameter vector, in the order symbolic() reads it (entries outside the layout's masks, zeros
    or rounding noise below ZERO, are left out)."""
    L = layout(model)
    masses = np.array([l.mass for l in model.links])[L.mass]
    coms = np.array([l.com for l in model.links])[L.com]              # row by row, as symbolic() takes them
    inertias = np.array([_inertia6(l.inertia) for l in model.links])[L.inertia]
    return np.concatenate([model.dh[:, 0], model.dh[L.d, 1], model.dh[L.a, 2], masses, coms, inertias,
                           np.asarray(model.end_effector)[L.grip], model.torque_pos, model.torque_neg])


@dataclass
class View:
    """A model's numbers as the function builders read them: CasADi expressions (entries of the parameter vector,
    or constant zeros) or plain numbers. Frames and units as in Model."""

    n_dof: int
    theta_offset: list
    d: list
    a: list
    alpha: np.ndarray
    base: np.ndarray
    gravity: np.ndarray
    stiffness: np.ndarray
    neutral: np.ndarray
    mass: list
    com: list            # per link a 3-vector
    inertia: list        # per link a 3 x 3 matrix
    end_effector: Any    # 3-vector
    torque_pos: Any      # n-vector
    torque_neg: Any


def symbolic(model: Model) -> tuple[View, ca.SX]:
    """The view of the model's layout with its numbers as SX symbols, and the SX parameter vector (values()'s
    order)."""
    L = layout(model)
    P = ca.SX.sym("body", L.size)
    it = iter(ca.vertsplit(P))
    take = lambda mask: [next(it) if m else 0.0 for m in mask]                   # noqa: E731
    theta = [next(it) for _ in range(L.n)]
    d, a, mass = take(L.d), take(L.a), take(L.mass)
    com = [ca.vertcat(*take(row)) for row in L.com]
    inertia = []
    for row in L.inertia:
        e = take(row)
        I = ca.SX(3, 3)
        for (i, j), v in zip(_TRIU, e):
            I[i, j] = v
            I[j, i] = v
        inertia.append(I)
    grip = ca.vertcat(*take(L.grip))
    tpos = ca.vertcat(*[next(it) for _ in range(L.n)])
    tneg = ca.vertcat(*[next(it) for _ in range(L.n)])
    view = View(n_dof=L.n, theta_offset=theta, d=d, a=a, alpha=model.dh[:, 3], base=model.base, gravity=model.gravity,
                stiffness=model.stiffness, neutral=model.neutral, mass=mass, com=com, inertia=inertia,
                end_effector=grip, torque_pos=tpos, torque_neg=tneg)
    return view, P


def numeric(model: Model) -> View:
    """The view with the model's own numbers (for the references and tests that build per model)."""
    return View(n_dof=model.n_dof, theta_offset=list(model.dh[:, 0]), d=list(model.dh[:, 1]), a=list(model.dh[:, 2]),
                alpha=model.dh[:, 3], base=model.base, gravity=model.gravity, stiffness=model.stiffness,
                neutral=model.neutral, mass=[l.mass for l in model.links], com=[ca.DM(l.com) for l in model.links],
                inertia=[ca.DM(l.inertia) for l in model.links], end_effector=ca.DM(model.end_effector),
                torque_pos=ca.DM(model.torque_pos), torque_neg=ca.DM(model.torque_neg))
