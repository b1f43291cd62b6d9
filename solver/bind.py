# SPDX-License-Identifier: GPL-3.0-or-later
"""Binding a task to a model: the one place a task's loads, targets and start posture become solver inputs.

bind(task, model) -> BoundTask checks the task against the model (link numbers and joint names of the loads, the
grip point, the start posture's joints and limits, and that every hand target is within reach) and resolves:
- loads: solver Loads (dynamics.py), link numbers 1..n and points in that link's DH frame;
- targets: the hand's targets in time order (waypoints and samples of the path), m in the root frame;
- q_init: the fixed start posture (rad) or None;
- reach: a posture reaching each target (the reach check's), used by the start guess.
Prediction, the ergonomic assessment, the command line and the add-on's batch all use it. Errors: TaskError
naming the field, UnreachableError with the distance.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .dynamics import Load, load_parameters
from .kinematics import end_effector_position
from .model import Model, load_model
from .task import Task, TaskError

__all__ = ["BoundTask", "Targets", "UnreachableError", "bind", "model_for", "solver_loads", "initial_posture",
           "targets_of", "reach_postures"]


class UnreachableError(TaskError):
    """A hand target that the arm and spine cannot reach within the joint limits (an invalid task for this model)."""


@dataclass(frozen=True)
class Targets:
    """The hand's targets in time order: times (s), points (m, root frame), tolerances (m), labels for messages,
    whether each is a waypoint (True) or a sample of the path (False), and the span each may be met anywhere along
    (targets, 2, 3) m: its segment for a sample of a free-pace path, else the point twice. `points` lie on their
    spans (a free-pace sample's: the given pace's point, where the holding postures start)."""

    times: np.ndarray
    points: np.ndarray
    tolerances: np.ndarray
    labels: tuple[str, ...]
    waypoint: np.ndarray
    spans: np.ndarray

    @cached_property
    def directions(self) -> np.ndarray:
        """(targets, 3): each span's unit direction, zero for a point."""
        d = self.spans[:, 1] - self.spans[:, 0]
        size = np.linalg.norm(d, axis=1, keepdims=True)
        return np.divide(d, size, out=np.zeros_like(d), where=size > 1e-12)

    def nearest(self, grips: np.ndarray) -> np.ndarray:
        """(targets, 3) m: the point of each target's span nearest to its grip (grips (targets, 3), m)."""
        a, d = self.spans[:, 0], self.spans[:, 1] - self.spans[:, 0]
        length2 = np.sum(d * d, axis=1)
        s = np.divide(np.sum((grips - a) * d, axis=1), length2, out=np.zeros_like(length2), where=length2 > 1e-24)
        return a + np.clip(s, 0.0, 1.0)[:, None] * d

    def distances(self, grips: np.ndarray) -> np.ndarray:
        """(targets,) m: each grip's distance to its target's span."""
        return np.linalg.norm(grips - self.nearest(grips), axis=1)


@dataclass(frozen=True, eq=False)
class BoundTask:
    """A task checked against a model, in the model's terms (see the module docstring)."""

    task: Task
    model: Model
    loads: tuple[Load, ...]
    targets: Targets
    q_init: np.ndarray | None
    reach: tuple[np.ndarray, ...] | None      # None when bound with check_reach=False

    @property
    def structure(self) -> tuple[tuple[int, str], ...]:
        """What shapes the symbolic graph of the loads: (link, frame) per load."""
        return tuple((l.link, l.frame) for l in self.loads)

    @cached_property
    def load_parameters(self) -> np.ndarray:
        """The loads' numbers, (10, loads) (dynamics.load_parameters)."""
        return load_parameters(self.loads)


def model_for(task: Task) -> Model:
    """The model a task names: its body of the family, else its rig file, else rigs/santos21.toml."""
    if task.body is not None:
        from .bodies import body_model_of
        return body_model_of(task.body)
    return load_model(task.rig_path())


def bind(task: Task, model: Model | None = None, *, check_reach: bool = True,
         near: tuple[np.ndarray, np.ndarray] | None = None) -> BoundTask:
    """Check `task` against `model` (default: model_for(task)) and resolve it. near: a previous motion (times in
    s, postures (samples, n) in rad), a warm re-solve's, whose postures at the targets' times start the reach
    check: a few steps from there instead of searches from spread-out postures."""
    if model is None:
        model = model_for(task)
    loads = solver_loads(model, task)
    q_init = initial_posture(model, task)
    targets = targets_of(task)
    if q_init is not None:
        grip0 = end_effector_position(model, q_init)
        for t, p, tol, label in zip(targets.times, targets.points, targets.tolerances, targets.labels):
            if t < 1e-9 and np.linalg.norm(grip0 - p) > tol:
                raise TaskError(f"initial_posture puts the grip {np.linalg.norm(grip0 - p):.3f} m from {label}")
    hints = None
    if near is not None:
        times, q = near
        hints = [np.array([np.interp(t, times, q[:, j]) for j in range(model.n_dof)]) for t in targets.times]
    reach = tuple(reach_postures(model, targets, hints)) if check_reach else None
    return BoundTask(task=task, model=model, loads=loads, targets=targets, q_init=q_init, reach=reach)


def solver_loads(model: Model, task: Task) -> tuple[Load, ...]:
    """The task's loads as solver Loads: joint names to link numbers, "grip" to the model's grip point."""
    out = []
    for i, l in enumerate(task.loads):
        if isinstance(l.link, str):
            try:
                link = model.joint_index(l.link)
            except KeyError as e:
                raise TaskError(f"loads[{i}].link: {e.args[0]}") from None
        else:
            link = l.link
            if link > model.n_dof:
                raise TaskError(f"loads[{i}].link: link {link} does not exist; the model has links 1..{model.n_dof}")
        if l.point == "grip":
            if link != model.n_dof:
                raise TaskError(f"loads[{i}].point \"grip\" is only on the hand (link {model.n_dof})")
            point = tuple(model.end_effector)
        else:
            point = l.point
        out.append(Load(link=link, point=point, force=l.force, moment=l.moment, mass=l.mass, frame=l.frame))
    return tuple(out)


def initial_posture(model: Model, task: Task) -> np.ndarray | None:
    """The task's fixed start posture (n,) in rad, checked against the model's joints and limits, or None."""
    p = task.initial_posture
    if p is None:
        return None
    if isinstance(p, dict):
        unknown = sorted(set(p) - set(model.joint_names))
        if unknown:
            raise TaskError(f"initial_posture: unknown joint {unknown[0]!r}")
        missing = [n for n in model.joint_names if n not in p]
        if missing:
            raise TaskError(f"initial_posture: missing joint {missing[0]!r} (give all {model.n_dof})")
        q = np.array([p[n] for n in model.joint_names])
    else:
        if len(p) != model.n_dof:
            raise TaskError(f"initial_posture must list {model.n_dof} angles (rad), got {len(p)}")
        q = np.array(p, float)
    for j, v in zip(model.joints, q):
        if not j.lower - 1e-9 <= v <= j.upper + 1e-9:
            raise TaskError(f"initial_posture.{j.name} = {math.degrees(v):.1f} deg is outside the joint's limits "
                            f"({math.degrees(j.lower):.0f}..{math.degrees(j.upper):.0f} deg)")
    return np.clip(q, model.lower, model.upper)


def targets_of(task: Task) -> Targets:
    """The waypoints and, at every output sample within the path's times (and not already a waypoint's time), the
    path's point: in time order, each with its tolerance (the task's tolerance where none is given) and its span
    (a free-pace path's sample between two of the path's times: the segment between their points)."""
    tol = task.options.tolerance
    times, points, tols, labels, wp, spans = [], [], [], [], [], []
    for i, w in enumerate(task.waypoints):
        times.append(w.time); points.append(w.position); tols.append(w.tolerance or tol)
        labels.append(f"waypoint {i} (t = {w.time:g} s)"); wp.append(True); spans.append((w.position, w.position))
    if task.path is not None:
        path = task.path
        grid = task.times
        inside = grid[(grid >= path.times[0] - 1e-9) & (grid <= path.times[-1] + 1e-9)]
        taken = set(np.round(times, 9))
        inside = np.array([t for t in inside if round(t, 9) not in taken])
        corners = np.asarray(path.times)
        for t, p in zip(inside, path.at(inside)):
            times.append(float(t)); points.append(tuple(p)); tols.append(path.tolerance or tol)
            labels.append(f"path at t = {t:g} s"); wp.append(False)
            seg = int(np.searchsorted(corners, t)) - 1       # the segment whose times hold t (none at a corner)
            free = path.pace == "free" and np.min(np.abs(corners - t)) > 1e-9
            spans.append((path.points[seg], path.points[seg + 1]) if free else (tuple(p), tuple(p)))
    order = np.argsort(times, kind="stable")
    return Targets(np.asarray(times)[order], np.asarray(points, float)[order], np.asarray(tols)[order],
                   tuple(labels[i] for i in order), np.asarray(wp)[order], np.asarray(spans, float)[order])


def reach_postures(model: Model, targets: Targets, hints: Sequence[np.ndarray] | None = None) -> list[np.ndarray]:
    """Postures reaching each target, each searched first from its hint (if given), then from the previous
    target's posture; raises UnreachableError with the distance for the first one out of reach."""
    from .ik import closest_reach
    postures = []
    start: list[np.ndarray] = []
    for i, (label, p, tol) in enumerate(zip(targets.labels, targets.points, targets.tolerances)):
        dist, q = closest_reach(model, p, ([hints[i]] if hints is not None else []) + start)
        if dist > tol:
            who = f" for the {model.body_name} body" if model.body_name else ""
            raise UnreachableError(
                f"{label}: target ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach{who} by {dist - tol:.3f} m "
                f"(the closest the grip gets within the joint limits is {dist:.3f} m away)")
        postures.append(q)
        start = [q]
    return postures

