# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-sample CasADi SX kernels of the prediction: the constraint rows of one output sample, their Jacobian and
Hessian, the effort objective, and the hand-target distance, as functions of one sample's variables
w = [q, qd, qdd, y] (rad, rad/s, rad/s^2; y the split variables of the metabolic objective, ocp/nlp.py) and of
the body: the model's numbers (params.values), an input like the loads.

Built once per layout (every body of the family shares them), load structure and objective, and shared by the
coarse and full grids.
"""
from __future__ import annotations

from typing import NamedTuple

import casadi as ca

from ..cache import cached
from ..dynamics import LOAD_PARAMS, inverse_dynamics_sx
from ..kinematics import frames_sx
from ..model import Model
from ..params import layout, symbolic

__all__ = ["SampleKernels", "sample_kernels"]


class SampleKernels(NamedTuple):
    """node_val (w, loads, body) -> c; node_jac -> (c, dc/dw); node_hess (w, loads, mu, sw, body) -> Hessian of
    mu.c + sw e; node_obj -> (e, de/dw) the effort; tau (w, loads, body) -> joint torques; hand_jac
    (q, target, body) -> (d, dd/dq) and hand_hess (q, target, lam, body) -> lam d2d/dq2 with d the squared
    grip-target distance over the squared tolerance."""

    node_val: ca.Function
    node_jac: ca.Function
    node_hess: ca.Function
    node_obj: ca.Function
    tau: ca.Function
    hand_jac: ca.Function
    hand_hess: ca.Function


def sample_kernels(model: Model, structure: tuple[tuple[int, str], ...], objective: str) -> SampleKernels:
    """The kernels for `model`, loads of `structure` ((link, frame) per load) and `objective`."""
    return cached(layout(model).key, ("kernels", structure, objective), lambda: _build(model, structure, objective))


def _build(model: Model, structure: tuple[tuple[int, str], ...], objective: str) -> SampleKernels:
    view, body = symbolic(model)
    n, nl = model.n_dof, len(structure)
    metab = objective == "metabolic"
    ny = 4 * n if metab else 0
    m = 2 * n if metab else n
    w = ca.SX.sym("w", 3 * n + ny)
    q, qd, qdd, y = w[:n], w[n:2 * n], w[2 * n:3 * n], w[3 * n:]
    loads = ca.SX.sym("loads", LOAD_PARAMS, nl)
    tau = inverse_dynamics_sx(view, q, qd, qdd, structure, loads, 1.0)
    if metab:
        t_pos, t_neg, p_pos, p_neg = y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:]
        c = ca.vertcat(tau - (t_pos - t_neg), (t_pos - t_neg) * qd - (p_pos - p_neg))
        effort = ca.SX(0)
    else:
        c = tau
        tmax = ca.if_else(tau >= 0, view.torque_pos, view.torque_neg)
        effort = ca.sumsqr(tau / tmax)
    mu, sw = ca.SX.sym("mu", m), ca.SX.sym("sw")
    q_hand, target, lam = ca.SX.sym("q", n), ca.SX.sym("target", 4), ca.SX.sym("lam")
    T = frames_sx(view, q_hand)[-1]
    grip = T[:3, :3] @ view.end_effector + T[:3, 3]
    d = ca.sumsqr(grip - target[:3]) * target[3]              # squared distance / tolerance^2
    return SampleKernels(
        node_val=ca.Function("node_val", [w, loads, body], [c]),
        node_jac=ca.Function("node_jac", [w, loads, body], [c, ca.jacobian(c, w)]),
        node_hess=ca.Function("node_hess", [w, loads, mu, sw, body],
                              [ca.hessian(ca.dot(mu, c) + sw * effort, w)[0]]),
        node_obj=ca.Function("node_obj", [w, loads, body], [effort, ca.gradient(effort, w)]),
        tau=ca.Function("tau", [w, loads, body], [tau]),
        hand_jac=ca.Function("hand_jac", [q_hand, target, body], [d, ca.gradient(d, q_hand).T]),
        hand_hess=ca.Function("hand_hess", [q_hand, target, lam, body], [lam * ca.hessian(d, q_hand)[0]]))
