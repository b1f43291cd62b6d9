# SPDX-License-Identifier: GPL-3.0-or-later
"""From the panel's values to a solver task (the solver's own schema, solver/task.py; docs/formats.md), and the
checks a designer sees before solving. No bpy: positions arrive already in the solver's root frame (m), times in s.

The solver checks the task again, including the exact reach of every target; these checks only catch, in plain
words, what can be seen without solving.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solver.task import SCHEMA, Task

__all__ = ["Target", "TaskSettings", "problems", "build_task"]


@dataclass
class Target:
    label: str
    time: float                       # s
    position: np.ndarray | None       # (3,) m, root frame; None when the target has no object


@dataclass
class TaskSettings:
    name: str
    duration: float                   # s
    time_step: float                  # s
    targets: list[Target]
    path_points: np.ndarray | None = None      # (k, 3) m, root frame: a curve followed between path_times
    path_times: tuple[float, float] = (0.0, 0.0)
    path_pace: str = "given"          # "given": constant speed along the curve; "free": along each segment, predicted
    path_tolerance: float = 0.005     # m: how close the grip follows the path
    mass: float = 0.0                 # kg, held in the grip
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))     # N, root frame, at the grip
    moment: np.ndarray = field(default_factory=lambda: np.zeros(3))    # N m, root frame
    objective: str = "metabolic"
    control_points: int | str = "auto"       # a count, or "auto": the solver's choice (8, more for a given pace)
    tolerance: float = 0.001          # m
    rest_to_rest: bool = True
    multistart: int = 1
    max_iterations: int = 3000
    rig: str | None = None            # rig file path; None: the solver's default
    body: dict | None = None          # a body of the family (the task file's "body"), instead of a rig file


def _finite(v: object) -> bool:
    return bool(np.all(np.isfinite(np.asarray(v, float))))


def problems(s: TaskSettings, reach_m: float) -> list[str]:
    """What stops this task from being solved, in words a designer understands (empty: ready to predict).
    reach_m: how far from the waist the grip can possibly get (m)."""
    out: list[str] = []
    if not (_finite(s.duration) and s.duration > 0):
        out.append("The duration must be longer than 0 s.")
    elif not (_finite(s.time_step) and 0 < s.time_step <= s.duration):
        out.append(f"The output step must be longer than 0 s and at most the duration ({s.duration:g} s).")
    elif abs(s.duration / s.time_step - round(s.duration / s.time_step)) > 1e-6:
        out.append(f"The duration ({s.duration:g} s) must be a whole number of output steps ({s.time_step:g} s).")
    placed = [t for t in s.targets if t.position is not None]
    for t in s.targets:
        if t.position is None:
            out.append(f"Target '{t.label}' has no object: pick an empty for it or remove it.")
    has_path = s.path_points is not None and len(s.path_points) >= 2
    if len(placed) < 2 and not (placed and has_path):
        out.append("Add a start and an end target (two targets with their times), or a target and a path.")
    for t in placed:
        if not _finite(t.time) or not _finite(t.position):
            out.append(f"Target '{t.label}' has an invalid time or position.")
            continue
        if _finite(s.duration) and s.duration > 0 and not -1e-9 <= t.time <= s.duration + 1e-9:
            out.append(f"Target '{t.label}' is at {t.time:g} s, outside the motion (0 to {s.duration:g} s).")
        dist = float(np.linalg.norm(t.position))
        if dist > reach_m:
            out.append(f"Target '{t.label}' is {dist:.2f} m from Santos's waist; the hand reaches at most "
                       f"{reach_m:.2f} m. Move it closer.")
    times = sorted((t.time, t.label) for t in placed if _finite(t.time))
    for (t0, a), (t1, b) in zip(times, times[1:]):
        if t1 - t0 < 1e-6:
            out.append(f"Targets '{a}' and '{b}' are both at {t0:g} s: give each its own time.")
    if s.path_points is not None:
        if len(s.path_points) < 2:
            out.append("The path curve has fewer than two points.")
        elif not _finite(s.path_points):
            out.append("The path curve has invalid points.")
        else:
            t0, t1 = s.path_times
            if not (0 <= t0 < t1 <= s.duration + 1e-9):
                out.append(f"The path's start and end times ({t0:g} s, {t1:g} s) must increase and lie within "
                           f"the motion (0 to {s.duration:g} s).")
            far = float(np.max(np.linalg.norm(s.path_points, axis=1)))
            if far > reach_m:
                out.append(f"The path goes {far:.2f} m from Santos's waist; the hand reaches at most {reach_m:.2f} m.")
    if not (_finite(s.mass) and s.mass >= 0):
        out.append("The held mass must be 0 kg or more.")
    if not (_finite(s.force) and _finite(s.moment)):
        out.append("The hand force and moment must be numbers.")
    if not 0 < s.tolerance < 0.1:
        out.append("The hand tolerance must be between 0 and 100 mm.")
    if s.path_points is not None and not 0 < s.path_tolerance < 0.1:
        out.append("The path tolerance must be between 0 and 100 mm.")
    return out


# at a free pace the curve's points are thinned to those that keep the polyline within this fraction of the
# tolerance of the curve, and the tolerance sent shrinks by as much: the grip stays within the tolerance of the
# drawn curve, and the longer segments leave it more room to choose its pace (a free pace is free along a segment)
FREE_PACE_SIMPLIFY = 0.25


def _simplified(pts: np.ndarray, eps: float) -> np.ndarray:
    """Indices of the points that keep the polyline within eps (m) of all of `pts` (Ramer-Douglas-Peucker)."""
    keep = np.zeros(len(pts), bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, d = pts[i], pts[j] - pts[i]
        inner = pts[i + 1:j] - a
        s = np.clip(inner @ d / max(float(d @ d), 1e-24), 0.0, 1.0)
        dist = np.linalg.norm(inner - s[:, None] * d, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > eps:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return np.flatnonzero(keep)


def _path(s: TaskSettings) -> dict | None:
    if s.path_points is None:
        return None
    pts = np.asarray(s.path_points, float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-9]                 # drop repeated points
    pts = pts[keep]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    t0, t1 = s.path_times
    times = t0 + (t1 - t0) * arc / arc[-1]        # constant speed along the curve
    tolerance = s.path_tolerance
    if s.path_pace == "free":
        kept = _simplified(pts, FREE_PACE_SIMPLIFY * tolerance)
        pts, times, tolerance = pts[kept], times[kept], (1.0 - FREE_PACE_SIMPLIFY) * tolerance
    return {"times": [float(t) for t in times], "points": pts.tolist(), "tolerance": tolerance, "pace": s.path_pace}


def build_task(s: TaskSettings) -> dict:
    """The task document for these settings, validated by the solver's schema (call problems() first)."""
    loads = []
    if s.mass > 0:
        loads.append({"link": 21, "point": "grip", "mass": float(s.mass)})
    if np.any(np.asarray(s.force) != 0) or np.any(np.asarray(s.moment) != 0):
        loads.append({"link": 21, "point": "grip", "force": [float(x) for x in s.force],
                      "moment": [float(x) for x in s.moment], "frame": "world"})
    placed = sorted((t for t in s.targets if t.position is not None), key=lambda t: t.time)
    task = {
        "schema": SCHEMA,
        "name": s.name,
        "description": "set up in Blender with the Santos Ergonomics add-on",
        "model": s.rig,
        **({"body": s.body} if s.body is not None else {}),
        "duration": float(s.duration),
        "time_step": float(s.time_step),
        "waypoints": [{"time": float(t.time), "position": [float(x) for x in t.position]} for t in placed],
        "loads": loads,
        "options": {"objective": s.objective,
                    "control_points": s.control_points if s.control_points == "auto" else int(s.control_points),
                    "tolerance": float(s.tolerance), "rest_to_rest": bool(s.rest_to_rest),
                    "multistart": int(s.multistart), "max_iterations": int(s.max_iterations)},
    }
    path = _path(s)
    if path is not None:
        task["path"] = path
    return Task.from_dict(task).to_dict()          # validated by the solver's schema (TaskError, a ValueError)
