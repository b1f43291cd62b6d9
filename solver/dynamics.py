# SPDX-License-Identifier: GPL-3.0-or-later
"""Inverse dynamics by the recursive Newton-Euler algorithm (O(n)), written once in CasADi SX.

Sign convention (docs/dynamics.md), paper eq. 28:

    tau = M(q) qdd + V(q, qd) + G(q) - sum_k J_k^T [F_k; M_k] + K (q - qN)

tau is the joint actuator (muscle) torque in N m; F_k, M_k are what the environment applies to the body. A mass
held at a point adds its weight and its (point-mass) inertia. Velocities in rad/s, accelerations in rad/s^2.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .cache import cached
from .kinematics import as_joint_array, dh_transform, forward_kinematics, frames_sx
from .model import Model
from .params import View, layout, symbolic, values

__all__ = [
    "Load", "LOAD_PARAMS", "inverse_dynamics", "inverse_dynamics_sx", "inverse_dynamics_function",
    "load_structure", "load_parameters", "load_wrenches", "as_states", "mass_matrix", "gravity_torque", "kinetic_energy",
    "potential_energy",
]

FRAMES = ("world", "link")
LOAD_PARAMS = 10  # per load: point (3), force (3), moment (3), mass (1)


def _vec3(v: Any, name: str) -> tuple[float, float, float]:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Load.{name} must be 3 numbers, got {v!r}") from None
    if a.shape != (3,):
        raise ValueError(f"Load.{name} must be 3 numbers, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"Load.{name} is not finite: {v!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Load:
    """An external load on link `link` (1..n, the paper's numbering).

    point: application point (m) in that link's DH frame; force (N) and moment (N m): what the environment
    applies to the body, in `frame` ("world" = the root frame, or "link" = the link's DH frame, which then
    turns with the link); mass (kg): a point mass held at `point` (its weight and its inertia).
    """

    link: int = 21
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 0.0
    frame: str = field(default="world")

    def __post_init__(self) -> None:
        if isinstance(self.link, bool) or not isinstance(self.link, (int, np.integer)) or self.link < 1:
            raise ValueError(f"Load.link must be a link number from 1, got {self.link!r}")
        object.__setattr__(self, "link", int(self.link))
        for name in ("point", "force", "moment"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        try:
            mass = float(self.mass)
        except (TypeError, ValueError):
            raise ValueError(f"Load.mass must be a number (kg), got {self.mass!r}") from None
        if not math.isfinite(mass) or mass < 0.0:
            raise ValueError(f"Load.mass must be finite and not negative (kg), got {self.mass!r}")
        object.__setattr__(self, "mass", mass)
        if self.frame not in FRAMES:
            raise ValueError(f"Load.frame must be one of {FRAMES}, got {self.frame!r}")


def load_structure(model: Model, loads: Sequence[Load]) -> tuple[tuple[int, str], ...]:
    """The part of a load list that shapes the symbolic graph: (link, frame) per load."""
    out = []
    for k, load in enumerate(loads):
        if not isinstance(load, Load):
            raise ValueError(f"loads[{k}] must be a solver.Load, got {type(load).__name__}")
        if load.link > model.n_dof:
            raise ValueError(f"loads[{k}]: link {load.link} does not exist; the model has links 1..{model.n_dof}")
        out.append((load.link, load.frame))
    return tuple(out)


def load_parameters(loads: Sequence[Load]) -> np.ndarray:
    """The numeric part of a load list: a (10, len(loads)) matrix, one column per load."""
    cols = [np.r_[l.point, l.force, l.moment, l.mass] for l in loads]
    return np.column_stack(cols) if cols else np.zeros((LOAD_PARAMS, 0))


def load_wrenches(model: Model, loads: Sequence[Load], q: Any) -> tuple[np.ndarray, np.ndarray]:
    """What each load applies to the body, in the root frame, at postures q (samples, n): forces (samples, loads, 3)
    in N, a held mass counting as its weight (mass x gravity), and moments (samples, loads, 3) in N m. Forces and
    moments given in a link's frame turn with that link."""
    q2, _ = as_joint_array(model, q)
    load_structure(model, loads)
    S, K = q2.shape[0], len(loads)
    forces, moments = np.zeros((S, K, 3)), np.zeros((S, K, 3))
    frames = forward_kinematics(model, q2).reshape(S, model.n_dof + 1, 4, 4) if any(
        l.frame == "link" for l in loads) else None
    for k, load in enumerate(loads):
        F, M = np.asarray(load.force), np.asarray(load.moment)
        if load.frame == "link":
            R = frames[:, load.link, :3, :3]
            forces[:, k], moments[:, k] = R @ F, R @ M
        else:
            forces[:, k], moments[:, k] = F, M
        forces[:, k] += load.mass * model.gravity
    return forces, moments


def inverse_dynamics_sx(view: View, q: Any, qd: Any, qdd: Any, structure: Sequence[tuple[int, str]] = (),
                        params: Any = None, stiffness: Any = 1.0, gravity: bool = True) -> Any:
    """Symbolic joint torques (n x 1) by recursive Newton-Euler in link frames.

    view: the model's numbers (params.symbolic or params.numeric); q, qd, qdd: n x 1 symbols or expressions;
    structure: (link, frame) per load; params: 10 x len(structure) load parameters (see load_parameters);
    stiffness: factor on the spring term K (q - qN).
    """
    n = view.n_dof
    z = ca.DM([0.0, 0.0, 1.0])
    Rbase = ca.DM(view.base[:3, :3])
    g0 = Rbase.T @ ca.DM(view.gravity) if gravity else ca.DM.zeros(3)
    w, wd, acc = ca.DM.zeros(3), ca.DM.zeros(3), -g0          # gravity as an upward base acceleration
    R0 = Rbase                                                # root rotation of the current frame
    Rs, rs, ws, wds, accs, R0s = [], [], [], [], [], []
    for i in range(n):
        d, a, alpha = view.d[i], view.a[i], view.alpha[i]
        R = dh_transform(q[i] + view.theta_offset[i], d, a, alpha)[:3, :3]
        r = ca.vertcat(a, d * math.sin(alpha), d * math.cos(alpha))  # origin i-1 -> i, in frame i
        wd = R.T @ (wd + z * qdd[i] + ca.cross(w, z * qd[i]))
        w = R.T @ (w + z * qd[i])
        acc = R.T @ acc + ca.cross(wd, r) + ca.cross(w, ca.cross(w, r))
        R0 = R0 @ R
        Rs.append(R); rs.append(r); ws.append(w); wds.append(wd); accs.append(acc); R0s.append(R0)

    # external loads, per link, in the link frame: force and moment about the link's frame origin
    f_ext = [ca.SX.zeros(3) for _ in range(n)]
    m_ext = [ca.SX.zeros(3) for _ in range(n)]
    for k, (link, frame) in enumerate(structure):
        i = link - 1
        p, F, M, mass = params[0:3, k], params[3:6, k], params[6:9, k], params[9, k]
        if frame == "world":
            F, M = R0s[i].T @ F, R0s[i].T @ M
        a_p = accs[i] + ca.cross(wds[i], p) + ca.cross(ws[i], ca.cross(ws[i], p))  # includes -g
        F = F - mass * a_p
        f_ext[i] = f_ext[i] + F
        m_ext[i] = m_ext[i] + ca.cross(p, F) + M

    tau = [None] * n
    f_next, n_next, R_next = ca.SX.zeros(3), ca.SX.zeros(3), ca.DM.eye(3)
    for i in reversed(range(n)):
        m, c, I = view.mass[i], view.com[i], view.inertia[i]
        ac = accs[i] + ca.cross(wds[i], c) + ca.cross(ws[i], ca.cross(ws[i], c))
        Rf = R_next @ f_next
        f = Rf + m * ac - f_ext[i]
        nm = (I @ wds[i] + ca.cross(ws[i], I @ ws[i]) + ca.cross(rs[i], Rf) + ca.cross(rs[i] + c, m * ac)
              + R_next @ n_next - ca.cross(rs[i], f_ext[i]) - m_ext[i])
        tau[i] = ca.dot(nm, Rs[i].T @ z)
        f_next, n_next, R_next = f, nm, Rs[i]
    out = ca.vertcat(*tau)
    spring = ca.DM(view.stiffness) * (q - ca.DM(view.neutral))
    return out + stiffness * spring


def inverse_dynamics_function(model: Model, structure: tuple[tuple[int, str], ...] = ()) -> ca.Function:
    """Cached casadi.Function (q, qd, qdd, loads, stiffness, body) -> tau for one load structure, shared by every
    model of the layout (body: params.values(model))."""
    def build() -> ca.Function:
        view, body = symbolic(model)
        n = model.n_dof
        q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
        P = ca.SX.sym("loads", LOAD_PARAMS, len(structure))
        s = ca.SX.sym("stiffness")
        tau = inverse_dynamics_sx(view, q, qd, qdd, structure, P, s)
        return ca.Function("inverse_dynamics", [q, qd, qdd, P, s, body], [tau],
                           ["q", "qd", "qdd", "loads", "stiffness", "body"], ["tau"])
    return cached(layout(model).key, ("rnea", structure), build)


def as_states(model: Model, q: Any, qd: Any, qdd: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    q2, single = as_joint_array(model, q, "q")
    qd2, _ = as_joint_array(model, qd, "qd")
    qdd2, _ = as_joint_array(model, qdd, "qdd")
    if not q2.shape == qd2.shape == qdd2.shape:
        raise ValueError(f"q, qd and qdd must have the same shape, got {np.shape(q)}, {np.shape(qd)}, "
                         f"{np.shape(qdd)}")
    return q2, qd2, qdd2, single


def inverse_dynamics(model: Model, q: Any, qd: Any, qdd: Any, loads: Sequence[Load] = (),
                     stiffness: bool = True) -> np.ndarray:
    """Joint actuator torques (N m) for joint angles, velocities and accelerations (rad, rad/s, rad/s^2).

    q, qd, qdd: (n,) or (samples, n); returns the same shape. `stiffness` includes the joint springs.
    """
    q2, qd2, qdd2, single = as_states(model, q, qd, qdd)
    loads = tuple(loads)
    f = inverse_dynamics_function(model, load_structure(model, loads))
    if q2.shape[0] > 1:
        f = f.map(q2.shape[0])
    tau = np.array(f(q2.T, qd2.T, qdd2.T, load_parameters(loads), 1.0 if stiffness else 0.0, values(model))).T
    return tau[0] if single else tau


def _mass_matrix_function(model: Model) -> ca.Function:
    def build() -> ca.Function:
        view, body = symbolic(model)
        n = model.n_dof
        q, qdd = ca.SX.sym("q", n), ca.SX.sym("qdd", n)
        tau = inverse_dynamics_sx(view, q, ca.SX.zeros(n), qdd, stiffness=0.0, gravity=False)
        return ca.Function("mass_matrix", [q, body], [ca.jacobian(tau, qdd)], ["q", "body"], ["M"])
    return cached(layout(model).key, "mass_matrix", build)


def mass_matrix(model: Model, q: Any) -> np.ndarray:
    """Joint-space mass matrix M(q) (n, n) in kg m^2, the exact derivative of the RNEA torques by qdd."""
    q2, single = as_joint_array(model, q)
    if not single:
        raise ValueError("mass_matrix takes one posture q of shape (n,)")
    return np.array(_mass_matrix_function(model)(q2[0], values(model)))


def gravity_torque(model: Model, q: Any) -> np.ndarray:
    """G(q): the torques (N m) that hold the unloaded body still against gravity, springs excluded."""
    q2, _ = as_joint_array(model, q)
    zero = np.zeros_like(q2)
    tau = inverse_dynamics(model, q2, zero, zero, stiffness=False)
    return tau[0] if np.ndim(q) == 1 else tau


def _energy_function(model: Model) -> ca.Function:
    def build() -> ca.Function:
        view, body = symbolic(model)
        n = model.n_dof
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        frames = frames_sx(view, q)
        potential = 0
        kinetic = 0
        g = ca.DM(view.gravity)
        for i in range(1, n + 1):
            mass, c, I = view.mass[i - 1], view.com[i - 1], view.inertia[i - 1]
            if isinstance(mass, float) and mass == 0.0:
                continue
            T = frames[i]
            com = T[:3, :3] @ c + T[:3, 3]
            potential -= mass * ca.dot(g, com)
            v = ca.jtimes(com, q, qd)                          # d(com)/dt
            R = T[:3, :3]
            Rdot = ca.reshape(ca.jtimes(ca.vec(R), q, qd), 3, 3)
            W = R.T @ Rdot                                     # skew(omega) in the link frame
            w = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
            kinetic += 0.5 * mass * ca.dot(v, v) + 0.5 * ca.dot(w, I @ w)
        return ca.Function("energy", [q, qd, body], [kinetic, potential], ["q", "qd", "body"],
                           ["kinetic", "potential"])
    return cached(layout(model).key, "energy", build)


def kinetic_energy(model: Model, q: Any, qd: Any) -> np.ndarray | float:
    """Kinetic energy (J) of the body's links, from their COM velocities and angular velocities."""
    q2, single = as_joint_array(model, q, "q")
    qd2, _ = as_joint_array(model, qd, "qd")
    f = _energy_function(model)
    if q2.shape[0] > 1:
        f = f.map(q2.shape[0])
    ke = np.array(f(q2.T, qd2.T, values(model))[0]).ravel()
    return float(ke[0]) if single else ke


def potential_energy(model: Model, q: Any) -> np.ndarray | float:
    """Gravitational potential energy (J) of the body's links, zero at the root frame's origin height."""
    q2, single = as_joint_array(model, q, "q")
    f = _energy_function(model)
    if q2.shape[0] > 1:
        f = f.map(q2.shape[0])
    pe = np.array(f(q2.T, np.zeros_like(q2).T, values(model))[1]).ravel()
    return float(pe[0]) if single else pe
