# SPDX-License-Identifier: GPL-3.0-or-later
"""A candidate motion (B-spline control points) evaluated on the output grid: joint profiles, torques, metabolic
energy, the hand's path, and every constraint's violation, as people read them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..bind import BoundTask
from ..bspline import BSpline
from ..dynamics import inverse_dynamics
from ..energy import Metabolic, metabolic, trapezoid_weights
from ..kinematics import end_effector_position

__all__ = ["Evaluation", "evaluate", "JOINT_SLACK", "TORQUE_SLACK", "REST_SLACK", "HAND_SLACK"]

# Accepted residuals of a converged solution (beyond IPOPT's own tolerances these are reported as violations)
JOINT_SLACK = 1e-6      # rad
TORQUE_SLACK = 1e-4     # N m
REST_SLACK = 1e-6       # rad/s
HAND_SLACK = 1e-6       # m beyond the tolerance


@dataclass
class Evaluation:
    """The motion of control points P (n_control, n): q, qd, qdd (rad, rad/s, rad/s^2) and tau (N m) per output
    sample, its energy, the grip's path and its positions at the target times (m, root frame), the objective's
    value, the violated constraints in words and the largest violation of each kind."""

    P: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    energy: Metabolic
    hand: np.ndarray
    achieved: np.ndarray
    objective_value: float
    violated: list[str]
    violations: dict
    solver: dict = field(default_factory=dict)     # filled in by the predictor: status, iterations, start


def evaluate(bound: BoundTask, spline: BSpline, P: np.ndarray) -> Evaluation:
    """Evaluate control points P for the bound task (its objective, rest option and tolerances)."""
    model, task, targets = bound.model, bound.task, bound.targets
    times = task.times
    q, qd, qdd = (spline.basis(times, k) @ P for k in range(3))
    tau = inverse_dynamics(model, q, qd, qdd, bound.loads)
    energy = metabolic(model, times, tau, qd)
    hand = end_effector_position(model, q)
    qt = spline.basis(targets.times) @ P
    achieved = end_effector_position(model, qt).reshape(-1, 3)
    dist = targets.distances(achieved)             # to the point, or along a free-pace path to its segment
    v_joint = np.maximum(model.lower - q, q - model.upper).max(axis=0)
    v_torque = np.maximum(-model.torque_neg - tau, tau - model.torque_pos).max(axis=0)
    rest = task.options.rest_to_rest
    v_rest = max(float(np.abs(qd[0]).max()), float(np.abs(qd[-1]).max())) if rest else 0.0
    violated = []
    for j, v in zip(model.joints, v_joint):
        if v > JOINT_SLACK:
            violated.append(f"joint limit of {j.name} exceeded by {math.degrees(v):.3f} deg")
    for j, v in zip(model.joints, v_torque):
        if v > TORQUE_SLACK:
            violated.append(f"torque limit of {j.name} exceeded by {v:.3f} N m")
    for label, d, tol in zip(targets.labels, dist, targets.tolerances):
        if d > tol + HAND_SLACK:
            violated.append(f"grip at {label} is {1000 * d:.2f} mm from its target (tolerance {1000 * tol:.2f} mm)")
    if v_rest > REST_SLACK:
        violated.append(f"rest at the start or end violated by a joint speed of {v_rest:.2e} rad/s")
    if task.options.objective == "metabolic":
        value = energy.total_J
    else:
        value = float(trapezoid_weights(times) @ np.sum((tau / model.torque_limit(tau)) ** 2, axis=1))
    return Evaluation(
        P=P, q=q, qd=qd, qdd=qdd, tau=tau, energy=energy, hand=hand, achieved=achieved, objective_value=value,
        violated=violated,
        violations={"joint_limit_rad": max(0.0, float(v_joint.max())),
                    "torque_limit_Nm": max(0.0, float(v_torque.max())),
                    "hand_m": max(0.0, float(np.max(dist - targets.tolerances))),
                    "rest_rad_s": v_rest})
