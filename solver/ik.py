# SPDX-License-Identifier: GPL-3.0-or-later
"""Postures for hand targets within the joint limits: the reach check, and start guesses for prediction.

Positions in m (root frame), angles in rad. closest_reach uses the exact Jacobian of kinematics.py: a few damped
least-squares steps where they put the grip on the target, else scipy's bounded trust-region least squares;
holding_posture solves a small IPOPT problem with the same inverse dynamics as the predictor.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import casadi as ca
import numpy as np

from .dynamics import LOAD_PARAMS, inverse_dynamics_sx
from .cache import SolverPool, cached
from .kinematics import end_effector_position, frames_sx, grip_and_jacobian, jacobian
from .ocp import compiled
from .model import Model
from .params import layout, symbolic, values

__all__ = ["closest_reach", "posture_for", "holding_posture", "Hold"]


def _solve(model: Model, target: np.ndarray, start: np.ndarray, reg: float, q_ref: np.ndarray) -> np.ndarray:
    # imported here: scipy.optimize takes 0.25-0.45 s to import, which a process that checks no reach (the solver
    # service before its first task, a sweep's scheduler) need not pay
    from scipy.optimize import least_squares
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


REACH_STEPS = 25           # _onto's steps at most
REACH_DISTANCE = 1e-10     # m: _onto's grip this close to its target is on it


def _onto(model: Model, target: np.ndarray, start: np.ndarray) -> tuple[float, np.ndarray]:
    """(grip-to-target distance in m, posture): a posture within the joint limits near `start` with the grip on
    `target` (m, root frame), where a few steps find one: a projected Levenberg-Marquardt on the exact Jacobian
    (joints at a limit that the gradient pushes beyond it held there, each step clipped into the limits and kept
    only where it brings the grip closer). Ends with the grip within REACH_DISTANCE of the target, or after
    REACH_STEPS steps, or where no step gets closer (the caller then asks _solve). A path's next sample, or a
    target near a start posture, takes 3-10 steps in numpy where _solve imports scipy.optimize (0.25-0.45 s) and
    takes 10-30 ms (docs/performance.md)."""
    lo, hi = model.lower, model.upper
    q = np.clip(start, lo, hi)
    p, J = grip_and_jacobian(model, q)
    r = p - target
    cost = float(r @ r)
    scale = max(float(np.max(np.sum(J * J, axis=0))), 1e-12)     # Levenberg's damping relative to this
    damping = 1e-6
    for _ in range(REACH_STEPS):
        if cost <= REACH_DISTANCE ** 2:
            break
        g = J.T @ r
        free = ~(((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0)))
        A = J[:, free]
        while True:
            # the damped least-squares step on the free joints, through the 3 x 3 system (3 residuals)
            step = np.zeros_like(q)
            step[free] = -A.T @ np.linalg.solve(A @ A.T + damping * scale * np.eye(3), r)
            q_new = np.clip(q + step, lo, hi)
            p, J_new = grip_and_jacobian(model, q_new)
            r_new = p - target
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                break
            damping *= 10.0
            if damping > 1e2:
                return float(np.sqrt(cost)), q        # no step gets closer: _solve decides
        q, r, J, cost = q_new, r_new, J_new, cost_new
        damping = max(damping / 10.0, 1e-9)
    return float(np.sqrt(cost)), q


def _starts(model: Model) -> list[np.ndarray]:
    """A few spread-out starting postures: neutral, trunk flexed, arm forward, arm raised."""
    mid = np.clip(model.neutral, model.lower, model.upper)
    starts = [mid + 0.05 * (model.upper - model.lower) * np.sign(np.arange(model.n_dof) % 2 - 0.5)]
    for fraction in (0.3, 0.6):
        starts.append(model.lower + fraction * (model.upper - model.lower))
    return [np.clip(s, model.lower, model.upper) for s in starts]


def closest_reach(model: Model, target: Sequence[float], starts: Sequence[np.ndarray] = ()) -> tuple[float, np.ndarray]:
    """The smallest grip-to-target distance (m) found within the joint limits, and that posture: from `starts`,
    then from a few spread-out postures, first by _onto's steps (a posture on the target ends the search), then,
    where none gets there (a target out of reach or at its edge), by scipy's bounded least squares from each."""
    target = np.asarray(target, float)
    tries = list(starts) + _starts(model)
    for s in tries:                                    # a few steps from one of them usually get there
        d, q = _onto(model, target, s)
        if d <= REACH_DISTANCE:
            return d, q
    best = (np.inf, model.neutral)
    for s in tries:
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


HOLD_ITERATIONS = 150     # a holding solve that has not converged by then is checked for overload
ELASTIC_PRICE = 100.0     # objective units per unit of normalised torque overload (an exact penalty: > the multipliers)
# the grip within this fraction of the tolerance of the target along each root axis: a box inside the tolerance
# ball, as three rows linear in the grip. The ball as one row |grip - target|^2 / tol^2 <= 1 (1e6 m^-2 for a 1 mm
# tolerance) made IPOPT overshoot: the 5th-percentile woman's first curl posture took 134 iterations on one CPU
# and hit the limit on another, so her predicted motion depended on the machine (docs/performance.md)
BOX = 1.0 / np.sqrt(3.0)
OVERLOAD = 1e-6           # normalised overload above which a posture cannot hold the loads


# IPOPT settings for a holding solve that starts from a neighbouring station's solution and multipliers (a path's
# next sample): little barrier and little push off the bounds, so it starts where the neighbour ended
WARM_HOLD = {"warm_start_init_point": "yes", "mu_init": 1e-5, "warm_start_bound_push": 1e-6,
             "warm_start_bound_frac": 1e-6, "warm_start_slack_bound_push": 1e-6, "warm_start_slack_bound_frac": 1e-6,
             "warm_start_mult_bound_push": 1e-6}


# IPOPT's derivatives of a holding problem, made by the same factory calls as CasADi's nlpsol makes them itself
# (so the same numbers): nlpsol option -> (name, inputs, outputs, aux). Given to nlpsol, they come compiled from
# the kernels' disk cache where ocp/compiled.py has them: making them symbolically took 100-130 ms of every process's
# first holding solve (docs/performance.md)
DERIVATIVES = {"grad_f": ("grad_f", ["x", "p"], ["f", "grad:f:x"], {}),
               "jac_g": ("jac_g", ["x", "p"], ["g", "jac:g:x"], {}),
               "hess_lag": ("hess_l", ["x", "p", "lam:f", "lam:g"], ["triu:hess:gamma:x:x"], {"gamma": ["f", "g"]})}


class _HoldingProblem(NamedTuple):
    """A holding NLP in SX: its decision vector, parameters (with the body last), objective and constraints, and
    the derivative kernels IPOPT wants ({name: (recipe, build, None)} for compiled.kernels; by nlpsol option in
    DERIVATIVES' order)."""

    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    wanted: dict[str, tuple[str, Callable[[], ca.Function], None]]


def _holding_problem(model: Model, structure: tuple[tuple[int, str], ...], elastic: bool) -> _HoldingProblem:
    """The holding NLP of _holding_solver, built once per layout, load structure and kind."""
    def build() -> _HoldingProblem:
        view, body = symbolic(model)
        n, nl = model.n_dof, len(structure)
        q, s = ca.SX.sym("q", n), ca.SX.sym("s", n)
        par = ca.SX.sym("p", 4 + LOAD_PARAMS * nl + n)
        target, inv_tol = par[:3], par[3]
        L = ca.reshape(par[4:4 + LOAD_PARAMS * nl], LOAD_PARAMS, nl)
        q_ref = par[4 + LOAD_PARAMS * nl:]
        zero = ca.SX.zeros(n)
        tau = inverse_dynamics_sx(view, q, zero, zero, structure, L, 1.0)
        tpos, tneg = view.torque_pos, view.torque_neg
        T = frames_sx(view, q)[-1]
        grip = T[:3, :3] @ view.end_effector + T[:3, 3]
        f = ca.sumsqr(tau / (0.5 * (tpos + tneg))) + 1e-3 * ca.sumsqr(q - q_ref)
        reach = (grip - target) * inv_tol
        if elastic:
            x, f, g = ca.vertcat(q, s), f + ELASTIC_PRICE * ca.sum1(s), ca.vertcat(reach, tau / tpos - s, tau / tneg + s)
        else:
            x, g = q, ca.vertcat(reach, tau)
        p_all = ca.vertcat(par, body)
        oracle = ca.Function("holding", [x, p_all], [f, g], ["x", "p"], ["f", "g"])
        recipe, prefix = oracle.serialize(), "holding_elastic" if elastic else "holding"

        def derivative(name: str, spec: tuple) -> Callable[[], ca.Function]:
            return lambda: oracle.factory(name, spec[1], spec[2], spec[3])
        wanted = {f"{prefix}_{spec[0]}": (recipe + repr(spec), derivative(f"{prefix}_{spec[0]}", spec), None)
                  for spec in DERIVATIVES.values()}
        return _HoldingProblem(x, p_all, f, g, wanted)
    return cached(layout(model).key, ("holding problem", structure, elastic), build)


def _holding_solver(model: Model, structure: tuple[tuple[int, str], ...], elastic: bool,
                    warm: bool = False) -> SolverPool:
    """IPOPT on x = q (hard torque limits) or, elastic, x = [q, s] with the torque limits relaxed by s >= 0
    (fractions of tau_pos, tau_neg) at a price: that problem is always feasible, and an exact penalty: where the
    loads can be held, its solution has s = 0 and is the least-effort posture of the hard problem. The model's
    numbers are parameters (params.py), so one build serves every body of the layout. IPOPT's derivatives are
    compiled C where the kernels' disk cache has them (compiled.kernels: in "auto" mode those missing compile in
    the background, and the next build after they land uses them), else made as nlpsol makes them."""
    problem = _holding_problem(model, structure, elastic)
    found = compiled.kernels(problem.wanted)

    def build() -> SolverPool:
        given = {option: found[name] if name in found else problem.wanted[name][1]()
                 for option, name in zip(DERIVATIVES, problem.wanted)}
        ipopt = {"print_level": 0, "sb": "yes", "max_iter": HOLD_ITERATIONS, "tol": 1e-6, **(WARM_HOLD if warm else {})}
        return SolverPool(lambda: ca.nlpsol("holding", "ipopt", {"x": problem.x, "p": problem.p, "f": problem.f,
                                                                 "g": problem.g},
                                            {"print_time": False, "ipopt": ipopt, **given}))
    return cached(layout(model).key, ("holding", structure, elastic, warm, tuple(sorted(found))), build)


class Hold(NamedTuple):
    """A holding solve's answer: the posture (rad), whether it holds the loads within the torque limits, whether
    IPOPT converged, the solution it ended at (elastic?, x, lam_x, lam_g), from which a neighbouring station's
    solve may start (holding_posture's `follow`), and the IPOPT iterations it took."""

    q: np.ndarray
    held: bool
    converged: bool
    solution: tuple[bool, np.ndarray, np.ndarray, np.ndarray]
    iterations: int

    @property
    def overloaded(self) -> np.ndarray:
        """Indexes of the joints whose torque limits the posture exceeds (a converged least-overload posture's
        overloads above OVERLOAD); empty where the loads are held."""
        elastic, x = self.solution[:2]
        if self.held or not self.converged or not elastic:
            return np.zeros(0, int)
        return np.flatnonzero(x[len(self.q):] > OVERLOAD)


def holding_posture(model: Model, target: Sequence[float], tolerance: float, structure: tuple[tuple[int, str], ...],
                    load_params: np.ndarray, start: np.ndarray, q_ref: np.ndarray | None = None,
                    elastic_first: bool = False, follow: Hold | None = None) -> Hold:
    """The posture that holds the loads still with the least static effort sum (tau / tau_max)^2, with the grip
    within `tolerance` of `target` (m; within BOX * tolerance along each root axis) and the torques within their
    limits. Where the loads are beyond the model's static strength, the posture that exceeds the torque limits
    least (sum of the overloads as fractions of the limits) instead. held is False for a least-overload posture,
    converged False if neither problem converged (the posture is then only IPOPT's last iterate). elastic_first:
    skip the hard problem (for a station next to one whose loads could not be held: the hard problem would only
    spend its iteration limit finding that out again). follow: a converged neighbouring station's Hold (a path's
    previous sample, a few mm away): the solve of its kind starts from its solution and multipliers with a small
    barrier (WARM_HOLD), instead of `start`."""
    n = model.n_dof
    q_ref = model.neutral if q_ref is None else q_ref
    p = np.r_[np.asarray(target, float), 1.0 / tolerance, np.asarray(load_params).T.ravel(), q_ref, values(model)]
    box = np.full(3, BOX)
    bounds = {"lbx": model.lower, "ubx": model.upper, "lbg": np.r_[-box, -model.torque_neg],
              "ubg": np.r_[box, model.torque_pos]}
    q0 = np.clip(start, model.lower, model.upper)
    warm = follow.solution if follow is not None and follow.converged else None
    iterations = 0

    def run(elastic: bool, x0: np.ndarray, box: dict) -> tuple[bool, tuple]:
        nonlocal iterations
        use = warm is not None and warm[0] == elastic
        start = {"x0": warm[1], "lam_x0": warm[2], "lam_g0": warm[3]} if use else {"x0": x0}
        with _holding_solver(model, structure, elastic, use).checkout() as solver:
            sol = solver(p=p, **start, **box)
            stats = solver.stats()
        iterations += int(stats["iter_count"])
        return bool(stats["success"]), (elastic, *(np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g")))

    if not elastic_first:
        held, solution = run(False, q0, bounds)
        if held:
            return Hold(solution[1], True, True, solution, iterations)
    # infeasible, slow or stuck: the elastic problem tells whether the loads can be held at all
    converged, solution = run(True, np.r_[q0, np.zeros(n)], {
        "lbx": np.r_[model.lower, np.zeros(n)], "ubx": np.r_[model.upper, np.full(n, np.inf)],
        "lbg": np.r_[-box, np.full(n, -np.inf), -np.ones(n)], "ubg": np.r_[box, np.ones(n), np.full(n, np.inf)]})
    x = solution[1]
    return Hold(x[:n], converged and float(x[n:].max()) <= OVERLOAD, converged, solution, iterations)
