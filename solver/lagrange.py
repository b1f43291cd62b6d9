# SPDX-License-Identifier: GPL-3.0-or-later
"""The paper's Lagrangian equations of motion (eq. 16-29), a reference for the RNEA in dynamics.py.

O(n^3) and slow to build: it exists so that tests can check the recursive algorithm against an independent
derivation. Link inertia enters through the 4x4 pseudo-inertia ("extended inertia") of eq. 19,
J_j = integral of r r^T dm in homogeneous coordinates of DH frame j:

    M_ik = sum_{j >= max(i,k)} Tr(dT_j/dq_k  J_j  (dT_j/dq_i)^T)                        (eq. 18)
    V_i  = sum_{j >= i} Tr((sum_{k,m} d2T_j/dq_k dq_m qd_k qd_m)  J_j  (dT_j/dq_i)^T)    (eq. 23)
    G_i  = -sum_{j >= i} g~^T (dT_j/dq_i) J_j e_4                                       (eq. 20-22)
    tau  = M qdd + V + G - sum_k J_k^T [F_k; M_k] + K (q - qN)                            (eq. 28-29)

The double sum over k, m is the second directional derivative of T_j along qd, taken by forward-mode AD.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from .dynamics import LOAD_PARAMS, Load, as_states, load_parameters, load_structure
from .cache import cached
from .kinematics import frames_sx
from .model import Model
from .params import numeric

__all__ = ["pseudo_inertia", "lagrange_inverse_dynamics", "lagrange_mass_matrix"]


def pseudo_inertia(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Eq. 19: [[int r r^T dm, m c], [m c^T, m]] from mass, COM and inertia about the COM (frame j)."""
    c = np.asarray(com, float)
    I_o = np.asarray(inertia, float) + mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_o) * np.eye(3) - I_o
    J[:3, 3] = J[3, :3] = mass * c
    J[3, 3] = mass
    return J


def _lagrange_function(model: Model, structure: tuple[tuple[int, str], ...]) -> ca.Function:
    def build() -> ca.Function:
        n = model.n_dof
        q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
        P = ca.SX.sym("loads", LOAD_PARAMS, len(structure))
        s = ca.SX.sym("stiffness")
        frames = frames_sx(numeric(model), q)
        # pseudo-inertias, with held point masses added to their links
        J = [None] + [ca.SX(pseudo_inertia(l.mass, l.com, l.inertia)) for l in model.links]
        for k, (link, _) in enumerate(structure):
            ph = ca.vertcat(P[0:3, k], 1)
            J[link] = J[link] + P[9, k] * (ph @ ph.T)
        g = ca.vertcat(ca.DM(model.gravity), 0)
        M = ca.SX.zeros(n, n)
        V = ca.SX.zeros(n)
        G = ca.SX.zeros(n)
        for j in range(1, n + 1):
            Tj = ca.vec(frames[j])
            dT = ca.jacobian(Tj, q[:j])                               # 16 x j, column i = vec(dT_j/dq_i)
            dTi = [ca.reshape(dT[:, i], 4, 4) for i in range(j)]
            A = ca.reshape(ca.jtimes(ca.jtimes(Tj, q, qd), q, qd), 4, 4)  # sum_km d2T/dqk dqm qdk qdm
            for i in range(j):
                B = J[j] @ dTi[i].T
                V[i] += ca.trace(A @ B)
                G[i] -= ca.dot(g, dTi[i] @ J[j][:, 3])
                for k in range(i + 1):
                    mik = ca.trace(dTi[k] @ B)
                    M[i, k] += mik
                    if k != i:
                        M[k, i] += mik
        tau = M @ qdd + V + G
        # external forces and moments: -J_k^T [F; M] with the Jacobian of eq. 29
        for k, (link, frame) in enumerate(structure):
            T = frames[link]
            p = T[:3, :3] @ P[0:3, k] + T[:3, 3]
            F, Mo = P[3:6, k], P[6:9, k]
            if frame == "link":
                F, Mo = T[:3, :3] @ F, T[:3, :3] @ Mo
            Jv = ca.jacobian(p, q)
            Jw = ca.horzcat(*[frames[i][:3, 2] for i in range(link)], ca.SX.zeros(3, n - link))
            tau -= Jv.T @ F + Jw.T @ Mo
        tau += s * ca.DM(model.stiffness) * (q - ca.DM(model.neutral))
        return ca.Function("lagrange", [q, qd, qdd, P, s], [tau, M], ["q", "qd", "qdd", "loads", "stiffness"],
                           ["tau", "M"])
    return cached(model.fingerprint, ("lagrange", structure), build)


def lagrange_inverse_dynamics(model: Model, q: Any, qd: Any, qdd: Any, loads: Sequence[Load] = (),
                              stiffness: bool = True) -> np.ndarray:
    """Joint torques (N m) from the Lagrangian formulation; same arguments as dynamics.inverse_dynamics."""
    q2, qd2, qdd2, single = as_states(model, q, qd, qdd)
    loads = tuple(loads)
    f = _lagrange_function(model, load_structure(model, loads))
    if q2.shape[0] > 1:
        f = f.map(q2.shape[0])
    tau = np.array(f(q2.T, qd2.T, qdd2.T, load_parameters(loads), 1.0 if stiffness else 0.0)[0]).T
    return tau[0] if single else tau


def lagrange_mass_matrix(model: Model, q: Any) -> np.ndarray:
    """M(q) (n, n) in kg m^2 by the trace formula of eq. 18."""
    n = model.n_dof
    z = np.zeros(n)
    f = _lagrange_function(model, ())
    return np.array(f(np.asarray(q, float), z, z, np.zeros((LOAD_PARAMS, 0)), 0.0)[1])
