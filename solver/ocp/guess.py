# SPDX-License-Identifier: GPL-3.0-or-later
"""Start guesses for the prediction: control points of B-spline joint profiles (rad), from least-effort holding
postures along the hand's targets (a cold start) or from a previous result (a warm start)."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..bind import BoundTask
from ..bspline import BSpline
from ..ik import Hold, holding_posture, posture_for
from ..kinematics import end_effector_position, jacobians
from ..result import Result
from ..task import TaskError

__all__ = ["GUESS_ANCHORS", "cold_start", "warm_start_points", "pinned", "perturbed_starts", "onto_targets"]

GUESS_ANCHORS = 6      # start-guess postures per task duration between consecutive hand targets


def _stations(bound: BoundTask) -> list[tuple[float, np.ndarray, float, np.ndarray, bool, bool]]:
    """(time, hand position, tolerance, IK start, exact?, a path sample following the station before?) at each
    hand target and at points on the straight line between consecutive targets (GUESS_ANCHORS per task
    duration)."""
    targets, reach, duration = bound.targets, bound.reach, bound.task.duration
    stations = []
    for i, (t, p, tol, q_reach) in enumerate(zip(targets.times, targets.points, targets.tolerances, reach)):
        # a path's sample right after the path's previous one (no station between them): a few mm on
        follows = i > 0 and not targets.waypoint[i] and not targets.waypoint[i - 1] and \
            stations[-1][0] == targets.times[i - 1]
        stations.append((t, p, tol, q_reach, True, follows))
        if i + 1 < len(targets.times):
            t1, p1, q1 = targets.times[i + 1], targets.points[i + 1], reach[i + 1]
            k = int(round((t1 - t) / (duration / GUESS_ANCHORS)))
            for j in range(1, k):
                s = j / k
                stations.append((t + s * (t1 - t), p + s * (p1 - p), 0.01, q_reach + s * (q1 - q_reach), False, False))
    return stations


def cold_start(bound: BoundTask, spline: BSpline) -> tuple[np.ndarray, tuple[str, ...]]:
    """Control points of the start, and the joints (names, sorted) whose torque limits the loads exceed at some
    station, where they are beyond the body's static strength (its posture there then exceeds the torque limits
    least); empty where every station holds them. The postures hold the loads with the least static
    effort, at each hand target and at points on the straight line between consecutive targets, joined in time by
    the spline, which passes exactly through the targets' postures. A fixed initial posture is kept. Along a path
    (a target at every sample) each holding solve starts from the previous sample's solution and multipliers:
    8.4 s -> 1.9 s of holding solves for a 3 s path task (docs/performance.md)."""
    model, task, q_init = bound.model, bound.task, bound.q_init
    anchors: list[tuple[float, np.ndarray, bool]] = []
    beyond = False                         # the last station's loads proved beyond strength: elastic problem first
    overloaded: set[int] = set()
    last: Hold | None = None               # the last station's solve, if it was the path's previous sample
    for t, p, tol, q_reach, exact, on_path in _stations(bound):
        if q_init is not None and t < 1e-9:
            anchors.append((0.0, q_init, True))
            last = None
            continue
        hold = holding_posture(model, p, tol, bound.structure, bound.load_parameters,
                               anchors[-1][1] if anchors else q_reach, elastic_first=beyond,
                               follow=last if on_path else None)
        beyond = hold.overloaded.size > 0
        overloaded.update(int(j) for j in hold.overloaded)
        last = hold
        anchors.append((float(t), hold.q if hold.converged else posture_for(model, p, q_reach), exact))
    if q_init is not None and anchors[0][0] > 1e-9:
        anchors.insert(0, (0.0, q_init, True))
    times = task.times
    at = np.array([a[0] for a in anchors])
    aq = np.array([a[1] for a in anchors])
    qs = np.column_stack([np.interp(times, at, aq[:, j]) for j in range(model.n_dof)])
    exact = np.array([a[2] for a in anchors])
    ex_t, ex_q = at[exact], aq[exact]
    if task.options.rest_to_rest:          # rest-tied end control points: the spline's end values are P0, P(n-1)
        keep = (ex_t > 1e-9) & (ex_t < task.duration - 1e-9)
        P = spline.fit(times, qs, rest=True, exact_t=np.r_[0.0, ex_t[keep], task.duration],
                       exact_values=np.vstack([qs[0], ex_q[keep], qs[-1]]))
    else:
        P = spline.fit(times, qs, exact_t=ex_t, exact_values=ex_q)
    return pinned(P, q_init, task.options.rest_to_rest), tuple(sorted(model.joint_names[j] for j in overloaded))


def pinned(P: np.ndarray, q_init: np.ndarray | None, rest: bool) -> np.ndarray:
    """Control points P with the rest ties (first two and last two equal) and a fixed start posture applied."""
    P = P.copy()
    if rest:
        P[1], P[-2] = P[0], P[-1]
    if q_init is not None:
        P[0] = q_init
        if rest:
            P[1] = q_init
    return P


def perturbed_starts(bound: BoundTask, P0: np.ndarray) -> list[np.ndarray]:
    """P0 and options.multistart - 1 random perturbations of it (seeded by options.seed), within the joint limits."""
    model, opts = bound.model, bound.task.options
    starts = [P0]
    rng = np.random.default_rng(opts.seed)
    for _ in range(opts.multistart - 1):
        Pk = np.clip(P0 + rng.normal(0.0, 0.15, P0.shape) * (model.upper - model.lower) / 2, model.lower, model.upper)
        starts.append(pinned(Pk, bound.q_init, opts.rest_to_rest))
    return starts


def warm_start_points(warm_start: Any, spline: BSpline, times: np.ndarray, n_dof: int, rest: bool) -> np.ndarray:
    """Control points to start from: a previous Result's (refitted if its spline differs) or given ones."""
    if isinstance(warm_start, Result):
        cp = warm_start.control_points
        if cp is not None and cp.shape == (spline.n_control, n_dof) \
                and abs(warm_start.spline_duration - spline.duration) < 1e-12:
            return cp.copy()
        scaled = warm_start.times * (spline.duration / warm_start.times[-1])
        qs = np.column_stack([np.interp(times, scaled, col) for col in warm_start.q.T])
        return spline.fit(times, qs, rest=rest)
    P = np.asarray(warm_start, float)
    if P.shape != (spline.n_control, n_dof):
        raise TaskError(f"warm_start must be a Result or control points of shape ({spline.n_control}, {n_dof})")
    return P


AIM = 0.5          # onto_targets aims a path sample's grip this fraction of its tolerance inside the tolerance ball
DAMPING = 1e-6     # onto_targets' Levenberg-Marquardt damping, relative to the squared norm of the grip Jacobian


def onto_targets(bound: BoundTask, spline: BSpline, P: np.ndarray) -> np.ndarray:
    """Control points moved little so that the grip meets the bound task's targets: Gauss-Newton steps on the grip
    positions at the target times, keeping the rest ties and a fixed start posture, a step halved while it would
    leave the worst target farther out. For a warm start after a target moved or a path was edited: IPOPT then
    starts feasible for the hand.

    Waypoints alone give a few equations in many unknowns: two exact steps of least change. A path puts a target
    at every sample, more than a spline of few control points can meet exactly: undamped and aimed at the points
    themselves, the steps grew without bound there (a warm re-solve then failed). So with a path the steps are
    damped (DAMPING), up to six, and each of its samples is aimed at the nearest point AIM of its tolerance inside
    (samples already that close are left alone); a free-pace path's sample at the nearest point of its segment."""
    model, opts, targets = bound.model, bound.task.options, bound.targets
    steps, damping = (2, 0.0) if targets.waypoint.all() else (6, DAMPING)
    ncp, n = P.shape
    B = spline.basis(targets.times)                                   # (targets, ncp)
    eye = np.eye(n)
    ties = []                                   # for exact steps; damped ones keep the ties as shared unknowns
    if opts.rest_to_rest and not damping:
        for a, b in ((0, 1), (ncp - 2, ncp - 1)):
            row = np.zeros((n, ncp * n))
            row[:, a * n:(a + 1) * n], row[:, b * n:(b + 1) * n] = -eye, eye
            ties.append(row)
    if bound.q_init is not None and not damping:
        row = np.zeros((n, ncp * n))
        row[:, :n] = eye
        ties.append(row)
    aim = np.where(targets.waypoint, 0.0, AIM * targets.tolerances)

    def misses(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(grip offsets to the targets (targets, 3), m; how far each grip is beyond its aim, m)."""
        grips = end_effector_position(model, B @ P).reshape(-1, 3)
        r = targets.nearest(grips) - grips
        return r, np.linalg.norm(r, axis=1) - aim

    P = P.copy()
    r, beyond = misses(P)
    for _ in range(steps):
        if beyond.max() <= 1e-9:
            break
        scale = np.clip(beyond, 0.0, None) / np.maximum(beyond + aim, 1e-12)     # the part of each offset to close
        J = jacobians(model, B @ P, n, model.end_effector)[:, :3]       # (targets, 3, n)
        A = np.einsum("kc,kij->kicj", B, J).reshape(3 * len(B), ncp * n)  # d grip_k / d P[c, j]
        if damping:
            step = _damped_step(A, (r * scale[:, None]).ravel(), ncp, n, opts.rest_to_rest,
                                bound.q_init is not None, damping)
        else:
            size = np.linalg.norm(A, 2)
            M = np.vstack([A] + [1e3 * size * t for t in ties])     # the ties, weighted to hold (to rounding)
            rhs = np.r_[(r * scale[:, None]).ravel(), np.zeros(M.shape[0] - A.shape[0])]
            step = np.linalg.lstsq(M, rhs, rcond=None)[0].reshape(ncp, n)
        for _ in range(4):
            r_new, beyond_new = misses(P + step)
            if beyond_new.max() < beyond.max():
                break
            step = step / 2
        else:
            break
        P, r, beyond = P + step, r_new, beyond_new
    return pinned(P, bound.q_init, opts.rest_to_rest)


def _damped_step(A: np.ndarray, rhs: np.ndarray, ncp: int, n: int, rest: bool, fixed_start: bool,
                 damping: float) -> np.ndarray:
    """(ncp, n) rad: argmin |A s - rhs|^2 + damping |A|_2^2 |s|^2 over the steps s (A's columns: c * n + j) that
    keep the rest ties (control points 0 and 1 move together, and the last two) and, with a fixed start posture,
    control point 0: the ties as shared unknowns, the normal equations solved. On a 3 s path (77 targets, 18
    control points) a correction of six steps takes 0.04 s, where least squares with the ties as heavily weighted
    rows took 0.16 s, to steps within 1e-5 rad of its (docs/performance.md)."""
    group = np.arange(ncp)
    if rest:
        group[1], group[-1] = 0, ncp - 2
    groups = [g for g in np.unique(group) if not (fixed_start and g == 0)]
    A3 = A.reshape(A.shape[0], ncp, n)
    AZ = np.concatenate([A3[:, group == g, :].sum(axis=1) for g in groups], axis=1)     # (rows, groups * n)
    counts = np.repeat([np.count_nonzero(group == g) for g in groups], n).astype(float)
    G = AZ.T @ AZ
    v = np.ones(A.shape[1])
    for _ in range(30):                                       # |A|_2^2 by power iteration on A^T A
        v = A.T @ (A @ v)
        size2 = np.linalg.norm(v)
        v /= size2
    y = np.linalg.solve(G + np.diag(damping * size2 * counts), AZ.T @ rhs)
    step = np.zeros((ncp, n))
    for k, g in enumerate(groups):
        step[group == g] = y[k * n:(k + 1) * n]
    return step
