# SPDX-License-Identifier: GPL-3.0-or-later
"""Forward kinematics and Jacobians of the DH chain (paper eq. 1-5 and 29), written once in CasADi SX.

Every numeric function here evaluates a cached casadi.Function built from the same symbolic expressions that
the optimiser differentiates. Positions in m, angles in rad, all results in the root frame (docs/frames.md).
"""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .cache import cached
from .model import Model
from .params import View, layout, symbolic, values

__all__ = [
    "dh_transform", "frames_sx", "forward_kinematics", "point_position", "jacobian", "jacobians",
    "end_effector_position", "as_joint_array", "joint_centres", "link_motions", "grip_and_jacobian",
]


def as_joint_array(model: Model, x: Any, name: str = "q") -> tuple[np.ndarray, bool]:
    """Validate a joint-space array: (n,) or (samples, n), finite. Returns (2-D array, was it 1-D)."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != model.n_dof:
        raise ValueError(f"{name} must have shape ({model.n_dof},) or (samples, {model.n_dof}), got "
                         f"{np.shape(x)}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} has a non-finite value at sample {bad[0]}, joint {bad[1] + 1} "
                         f"({model.joint_names[bad[1]]})")
    return a, single


def dh_transform(theta: Any, d: float, a: float, alpha: float) -> ca.SX:
    """The standard DH transform of paper eq. 2: Rz(theta) Tz(d) Tx(a) Rx(alpha), 4x4 SX."""
    ct, st = ca.cos(theta), ca.sin(theta)
    ca_, sa = np.cos(alpha), np.sin(alpha)
    return ca.vertcat(
        ca.horzcat(ct, -st * ca_, st * sa, a * ct),
        ca.horzcat(st, ct * ca_, -ct * sa, a * st),
        ca.horzcat(0, sa, ca_, d),
        ca.horzcat(0, 0, 0, 1),
    )


def frames_sx(view: View, q: ca.SX) -> list[ca.SX]:
    """Root-to-frame transforms 0T_i for i = 0..n (paper eq. 3), frame 0 being the fixed DH base."""
    T = ca.SX(view.base)
    out = [T]
    for i in range(view.n_dof):
        T = T @ dh_transform(q[i] + view.theta_offset[i], view.d[i], view.a[i], view.alpha[i])
        out.append(T)
    return out


def _fk_function(model: Model) -> ca.Function:
    """(q, body) -> the frames, built once per layout."""
    def build() -> ca.Function:
        view, body = symbolic(model)
        q = ca.SX.sym("q", model.n_dof)
        return ca.Function("fk", [q, body], [ca.horzcat(*frames_sx(view, q))], ["q", "body"], ["frames"])
    return cached(layout(model).key, "fk", build)


def _point_function(model: Model, link: int) -> ca.Function:
    """(q, point, body) -> p and the 6 x link Jacobian of eq. 29 for a point fixed in DH frame `link`."""
    def build() -> ca.Function:
        view, body = symbolic(model)
        q = ca.SX.sym("q", model.n_dof)
        r = ca.SX.sym("r", 3)
        frames = frames_sx(view, q)
        T = frames[link]
        p = T[:3, :3] @ r + T[:3, 3]
        Jv = ca.jacobian(p, q[:link])
        Jw = ca.horzcat(*[frames[i][:3, 2] for i in range(link)])  # z_{i-1} for joints 1..link
        return ca.Function(f"point_{link}", [q, r, body], [p, ca.vertcat(Jv, Jw)], ["q", "point", "body"],
                           ["p", "J"])
    return cached(layout(model).key, ("point", link), build)


def _check_link(model: Model, link: Any) -> int:
    if isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 0 <= int(link) <= model.n_dof:
        raise ValueError(f"link must be an integer from 0 to {model.n_dof}, got {link!r}")
    return int(link)


def _check_point(point: Any) -> np.ndarray:
    p = np.asarray(point, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"point must be 3 finite numbers (m, in the link's DH frame), got {point!r}")
    return p


def _evaluate(f: ca.Function, q2: np.ndarray, *args: Any) -> list[np.ndarray]:
    """Evaluate f on each row of q2 (mapped over samples); extra arguments are the same for every row."""
    fm = f.map(q2.shape[0]) if q2.shape[0] > 1 else f
    out = fm(q2.T, *args)
    return [np.array(o) for o in (out if isinstance(out, tuple) else (out,))]


def forward_kinematics(model: Model, q: Any) -> np.ndarray:
    """Root-to-frame transforms of DH frames 0..n: (n+1, 4, 4) for q of shape (n,), or (samples, n+1, 4, 4)."""
    q2, single = as_joint_array(model, q)
    (flat,) = _evaluate(_fk_function(model), q2, values(model))
    n1 = model.n_dof + 1
    frames = flat.reshape(4, q2.shape[0], n1, 4).transpose(1, 2, 0, 3)  # horzcat per sample
    return frames[0] if single else frames


def link_motions(model: Model, q: Any) -> np.ndarray:
    """Each link's rigid motion from the reference posture q = 0, in the root frame: T_i(q) T_i(0)^-1 for links
    0..n, (samples, n+1, 4, 4). A point drawn on link i at q = 0 (root frame) moves with it."""
    q2, _ = as_joint_array(model, q)
    T = forward_kinematics(model, q2).reshape(q2.shape[0], model.n_dof + 1, 4, 4)
    return T @ np.linalg.inv(forward_kinematics(model, np.zeros(model.n_dof)))


def joint_centres(model: Model, q: Any, motions: np.ndarray | None = None) -> np.ndarray:
    """Every joint's centre (m, root frame) at postures q: (samples, n, 3). Joint i's centre rides on link i-1."""
    rel = link_motions(model, q) if motions is None else motions
    c = np.array([np.r_[j.centre, 1.0] for j in model.joints])
    return np.einsum("sjab,jb->sja", rel[:, :-1], c)[..., :3]


def point_position(model: Model, q: Any, link: int, point: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Root-frame position (m) of a point fixed in DH frame `link` (0..n): (3,) or (samples, 3)."""
    link, p = _check_link(model, link), _check_point(point)
    q2, single = as_joint_array(model, q)
    (pos, _) = _evaluate(_point_function(model, link), q2, p, values(model))
    pos = pos.T
    return pos[0] if single else pos


def jacobian(model: Model, q: Any, link: int, point: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The 6 x link Jacobian of paper eq. 29 for a point fixed in DH frame `link`, at one posture q (n,).

    Rows 0-2: d(position)/dq_i (m/rad); rows 3-5: joint axis z_{i-1} (unit), both in the root frame, so that
    [v; w] = J qdot[:link].
    """
    link, p = _check_link(model, link), _check_point(point)
    q2, single = as_joint_array(model, q)
    if not single:
        raise ValueError("jacobian takes one posture q of shape (n,)")
    _, J = _point_function(model, link)(q2[0], p, values(model))
    return np.array(J)


def jacobians(model: Model, q: Any, link: int, point: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """jacobian() at each of postures q (samples, n), in one mapped evaluation: (samples, 6, link)."""
    link, p = _check_link(model, link), _check_point(point)
    q2, _ = as_joint_array(model, q)
    (_, J) = _evaluate(_point_function(model, link), q2, p, values(model))
    return J.reshape(6, q2.shape[0], link).transpose(1, 0, 2)          # horzcat of each sample's 6 x link


def end_effector_position(model: Model, q: Any) -> np.ndarray:
    """Root-frame position (m) of the model's grip point: (3,) or (samples, 3)."""
    return point_position(model, q, model.n_dof, model.end_effector)


def grip_and_jacobian(model: Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The grip point's root-frame position (m) and its 3 x n positional Jacobian (m/rad) at one posture q (n,),
    from one evaluation (the reach check's residual and Jacobian)."""
    p, J = _point_function(model, model.n_dof)(q, model.end_effector, values(model))
    return np.array(p).ravel(), np.array(J)[:3]
