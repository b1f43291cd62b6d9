# SPDX-License-Identifier: GPL-3.0-or-later
"""Postures for hand targets within the joint limits: the reach check, and start guesses for prediction.

Positions in m (root frame), angles in rad. closest_reach uses the exact Jacobian of kinematics.py with scipy's
bounded trust-region least squares; holding_posture solves a small IPOPT problem with the same inverse dynamics
as the predictor.
"""
from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from .dynamics import LOAD_PARAMS, inverse_dynamics_sx
from .kinematics import cached, end_effector_position, frames_sx, jacobian
from .model import Model

__all__ = ["closest_reach", "posture_for", "holding_posture"]


def _solve(model: Model, target: np.ndarray, start: np.ndarray, reg: float, q_ref: np.ndarray) -> np.ndarray:
    n = model.n_dof
    w = np.sqrt(reg)

    def residual(q: np.ndarray) -> np.ndarray:
        return np.r_[end_effector_position(model, q) - target, w * (q - q_ref)]

    def jac(q: np.ndarray) -> np.ndarray:
        return np.r_[jacobian(model, q, n, model.end_effector)[:3], w * np.eye(n)]

    lo, hi = model.lower, model.upper
    x0 = np.clip(start, lo + 1e-9, hi - 1e-9) if np.all(hi > lo) else np.clip(start, lo, hi)
    return least_squares(residual, x0, jac=jac, bounds=(lo, hi + 1e-12), xtol=1e-12, ftol=1e-12, gtol=1e-12,
                         max_nfev=200).x


def _starts(model: Model) -> list[np.ndarray]:
    """A few spread-out starting postures: neutral, trunk flexed, arm forward, arm raised."""
    mid = np.clip(model.neutral, model.lower, model.upper)
    starts = [mid + 0.05 * (model.upper - model.lower) * np.sign(np.arange(model.n_dof) % 2 - 0.5)]
    for fraction in (0.3, 0.6):
        starts.append(model.lower + fraction * (model.upper - model.lower))
    return [np.clip(s, model.lower, model.upper) for s in starts]


def closest_reach(model: Model, target: Sequence[float], starts: Sequence[np.ndarray] = ()) -> tuple[float, np.ndarray]:
    """The smallest grip-to-target distance (m) found within the joint limits, and that posture."""
    target = np.asarray(target, float)
    best = (np.inf, model.neutral)
    for s in list(starts) + _starts(model):
        q = _solve(model, target, s, 0.0, model.neutral)
        d = float(np.linalg.norm(end_effector_position(model, q) - target))
        if d < best[0]:
            best = (d, q)
        if d < 1e-6:
            break
    return best


def posture_for(model: Model, target: Sequence[float], start: np.ndarray, q_ref: np.ndarray | None = None,
                reg: float = 1e-4) -> np.ndarray:
    """A posture placing the grip at `target`, close to `q_ref` (default: the neutral posture)."""
    q_ref = model.neutral if q_ref is None else q_ref
    q = _solve(model, np.asarray(target, float), start, reg, q_ref)
    return _solve(model, np.asarray(target, float), q, reg * 1e-4, q_ref)


def _holding_solver(model: Model, structure: tuple[tuple[int, str], ...]) -> ca.Function:
    def build() -> ca.Function:
        n = model.n_dof
        q = ca.SX.sym("q", n)
        par = ca.SX.sym("p", 4 + LOAD_PARAMS * len(structure) + n)
        target, inv_tol2 = par[:3], par[3]
        L = ca.reshape(par[4:4 + LOAD_PARAMS * len(structure)], LOAD_PARAMS, len(structure))
        q_ref = par[4 + LOAD_PARAMS * len(structure):]
        zero = ca.SX.zeros(n)
        tau = inverse_dynamics_sx(model, q, zero, zero, structure, L, 1.0)
        tmax = 0.5 * (ca.DM(model.torque_pos) + ca.DM(model.torque_neg))
        T = frames_sx(model, q)[-1]
        grip = T[:3, :3] @ ca.DM(model.end_effector) + T[:3, 3]
        f = ca.sumsqr(tau / tmax) + 1e-3 * ca.sumsqr(q - q_ref)
        g = ca.vertcat(ca.sumsqr(grip - target) * inv_tol2, tau)
        return ca.nlpsol("holding", "ipopt", {"x": q, "p": par, "f": f, "g": g},
                         {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 200,
                                                         "tol": 1e-6}})
    return cached(model, ("holding", structure), build)


def holding_posture(model: Model, target: Sequence[float], tolerance: float, structure: tuple[tuple[int, str], ...],
                    load_params: np.ndarray, start: np.ndarray, q_ref: np.ndarray | None = None
                    ) -> tuple[np.ndarray, bool, str]:
    """The posture that holds the loads still with the least static effort sum (tau / tau_max)^2, with the grip
    within `tolerance` of `target` and the torques within their limits. Returns (posture, converged, IPOPT's status);
    "Infeasible_Problem_Detected" means the loads are beyond the model's static strength there."""
    solver = _holding_solver(model, structure)
    q_ref = model.neutral if q_ref is None else q_ref
    p = np.r_[np.asarray(target, float), 1.0 / tolerance ** 2, np.asarray(load_params).T.ravel(), q_ref]
    sol = solver(x0=np.clip(start, model.lower, model.upper), p=p, lbx=model.lower, ubx=model.upper,
                 lbg=np.r_[-np.inf, -model.torque_neg], ubg=np.r_[1.0, model.torque_pos])
    stats = solver.stats()
    return np.array(sol["x"]).ravel(), bool(stats["success"]), str(stats["return_status"])
