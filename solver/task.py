# SPDX-License-Identifier: GPL-3.0-or-later
"""Task files (JSON, schema "santos-task/1"): what the hand must do, under which loads, with which options, and
how the motion is repeated for its ergonomic assessment. The schema only: numpy, no CasADi, no model (bind.py
checks a task against a model).

Every field, its unit and its frame are documented in docs/formats.md. Positions are in m in the root frame (x
forward, y up, z right of the waist), times in s, forces in N, moments in N m, masses in kg, angles in rad.
Validation errors name the field and the problem.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .bspline import BSpline
from .checks import number
from .fileio import read_json

__all__ = ["TaskError", "Waypoint", "Path3", "TaskLoad", "Options", "AssessmentSettings", "Task", "SCHEMA",
           "auto_control_points"]

SCHEMA = "santos-task/1"
OBJECTIVES = ("metabolic", "effort")
HESSIANS = ("exact", "limited-memory")
PACES = ("given", "free")              # a path's pace: Path3
AUTO = "auto"                          # options.control_points chosen by the task: auto_control_points()
AUTO_CONTROL_POINTS = tuple(range(8, 41, 2))    # the counts auto_control_points() tries, fewest first
AUTO_KEEP = 1.25       # auto_control_points keeps a preferred count while its fit is within this many tolerances


class TaskError(ValueError):
    """An invalid task: the message names the field and the problem."""


def _num(v: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    return number(v, where, TaskError, positive=positive, nonneg=nonneg)


def _int(v: Any, where: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TaskError(f"{where} must be an integer, got {json.dumps(v)}")
    if v < minimum:
        raise TaskError(f"{where} must be at least {minimum}, got {v}")
    return v


def _vec3(v: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise TaskError(f"{where} must be a list of 3 numbers, got {json.dumps(v)}")
    return tuple(_num(x, f"{where}[{i}]") for i, x in enumerate(v))  # type: ignore[return-value]


def _obj(v: Any, where: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(v, dict):
        raise TaskError(f"{where} must be an object, got {json.dumps(v)[:60]}")
    unknown = sorted(set(v) - allowed)
    if unknown:
        raise TaskError(f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
    missing = sorted(required - set(v))
    if missing:
        raise TaskError(f"{where}: missing field {missing[0]!r}")
    return v


@dataclass(frozen=True)
class Waypoint:
    """The grip point must be within `tolerance` (m) of `position` (m, root frame) at `time` (s)."""

    time: float
    position: tuple[float, float, float]
    tolerance: float | None = None      # None: the task's options.tolerance


@dataclass(frozen=True)
class Path3:
    """A continuous hand path: a polyline through `points` (m) reached at `times` (s), followed within
    `tolerance` (m) at every output sample between the first and last time. `pace` "given": at each sample the grip
    is within tolerance of the polyline's point at that time (at constant speed along each segment: the paper's
    path constraint, ||x(q(t)) - p(t)|| <= eps); "free": within tolerance of the segment whose times hold the sample,
    anywhere along it (the pace between the path's points is predicted, as between waypoints)."""

    times: tuple[float, ...]
    points: tuple[tuple[float, float, float], ...]
    tolerance: float | None = None
    pace: str = "given"

    def at(self, t: np.ndarray) -> np.ndarray:
        """Target positions (len(t), 3) by linear interpolation, t within [times[0], times[-1]]."""
        p = np.asarray(self.points)
        return np.column_stack([np.interp(t, self.times, p[:, k]) for k in range(3)])


@dataclass(frozen=True)
class TaskLoad:
    """A constant load: on `link` (1..n, or the name of the joint that moves it); point in that link's DH frame or
    "grip"; force (N) and moment (N m) applied by the environment, in `frame` ("world" or "link"); mass (kg) held
    at the point."""

    link: int | str = 21
    point: tuple[float, float, float] | str = "grip"
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 0.0
    frame: str = "world"


@dataclass(frozen=True)
class Options:
    """Solver options; see docs/formats.md."""

    objective: str = "metabolic"
    control_points: int = 8                # the count used; with control_points_auto, Task.pace_control_points()
    tolerance: float = 0.001
    rest_to_rest: bool = True
    multistart: int = 1
    max_iterations: int = 1000
    hessian: str = "exact"
    seed: int = 0
    coarse_samples: int | None = None      # None: coarse_grid()'s default for the control points
    control_points_auto: bool = False      # control_points chosen by the task ("auto" in a document, its default)

    def coarse_grid(self) -> int:
        """Samples of the first solve's coarse grid (0: none): coarse_samples if given, else 11 samples per 8
        control points, at least 11. The paper's tasks (8 control points) have 11; a grid with fewer samples than
        control points leaves the spline between its samples loose, and the full grid then starts far from its
        optimum (a 5 s task with 20 control points: 113 full-grid iterations from 11 samples, 36 from 28;
        docs/performance.md)."""
        if self.coarse_samples is not None:
            return self.coarse_samples
        return max(COARSE_SAMPLES, -(-COARSE_SAMPLES * self.control_points // 8))


COARSE_SAMPLES = 11   # the coarse grid of the paper's tasks (8 control points): Options.coarse_grid()
_OPTION_FIELDS = set(Options.__dataclass_fields__) - {"control_points_auto"}


@lru_cache(maxsize=256)
def _pace_fit_error(path: Path3, duration: float, n_samples: int, n: int, rest: bool) -> float:
    """How closely a spline of n control points follows a path's time law p(t) at the task's samples that the path
    holds (m; BSpline.fit_error). Cached: Live mode builds the same task at every timer step."""
    times = np.linspace(0.0, duration, n_samples)
    t = times[(times >= path.times[0] - 1e-9) & (times <= path.times[-1] + 1e-9)]
    return BSpline(duration, n).fit_error(t, path.at(t), rest=rest)


def auto_control_points(path: Path3 | None, duration: float, n_samples: int, tolerance: float,
                        rest: bool, prefer: int | None = None) -> int:
    """Control points for a task whose document leaves them to it ("auto"): the paper's 8, or for a path at its
    given pace the fewest of AUTO_CONTROL_POINTS whose spline fits the path's own time law p(t) at the samples it
    holds (of n_samples over duration, s) within its tolerance (m), the most where none does. A spline that cannot
    follow the hand's time law in space cannot follow it through the joints either: a 3 s reach at a 5 mm
    tolerance took 1270 iterations to 696 J with 8 control points, and 95 + 30 to 401.6 J with 20
    (docs/performance.md). A free pace predicts its own time law, so it keeps the paper's count.

    `prefer` (a warm re-solve's previous count) is kept while its fit is within AUTO_KEEP tolerances and it is at
    most two steps above the fewest: a count changed by a small edit of the path would start the re-solve from the
    old motion's control points only, without its solver state."""
    if path is None or path.pace != "given":
        return AUTO_CONTROL_POINTS[0]

    def error(n: int) -> float:
        return _pace_fit_error(path, duration, n_samples, n, rest)
    fewest = next((n for n in AUTO_CONTROL_POINTS if error(n) <= tolerance), AUTO_CONTROL_POINTS[-1])
    if prefer in AUTO_CONTROL_POINTS and prefer != fewest and prefer <= fewest + 4 \
            and error(prefer) <= AUTO_KEEP * tolerance:
        return prefer
    return fewest


@dataclass(frozen=True)
class AssessmentSettings:
    """How the task is done, beyond the motion (the ergonomic assessment's inputs): repetition, shift, and RULA's
    parts the model lacks."""

    cycles_per_minute: float = 1.0     # the motion is repeated this often (the rest of each cycle is rest)
    shift_hours: float = 8.0
    neck_score: int = 1                # the model has no neck: RULA neck score assumed (1 = 0-10 deg flexion)
    legs_score: int = 1                # the model has no legs: 1 = standing balanced, supported
    static: bool = False               # the posture is held > 1 min (RULA muscle use)
    population: str | None = None      # percent capable against "female" or "male"; None: the body's own sex

    @classmethod
    def from_dict(cls, d: Any, duration: float | None = None) -> AssessmentSettings:
        """Validate an "assessment" object (None: the defaults); with the motion's `duration` (s), also check that a
        cycle leaves time for the motion. Raises TaskError naming the field."""
        if d is None:
            d = {}
        d = _obj(d, "assessment", set(cls.__dataclass_fields__))
        cpm = _num(d.get("cycles_per_minute", 1.0), "assessment.cycles_per_minute", positive=True)
        hours = _num(d.get("shift_hours", 8.0), "assessment.shift_hours", positive=True)
        if hours > 24:
            raise TaskError(f"assessment.shift_hours must be in (0, 24], got {hours:g}")
        neck, legs = d.get("neck_score", 1), d.get("legs_score", 1)
        if isinstance(neck, bool) or neck not in range(1, 7):
            raise TaskError(f"assessment.neck_score must be an integer 1..6, got {json.dumps(neck)}")
        if isinstance(legs, bool) or legs not in (1, 2):
            raise TaskError(f"assessment.legs_score must be 1 or 2, got {json.dumps(legs)}")
        static = d.get("static", False)
        if not isinstance(static, bool):
            raise TaskError("assessment.static must be true or false")
        population = d.get("population")
        if population not in (None, "female", "male"):
            raise TaskError(f"assessment.population must be \"female\" or \"male\", got {json.dumps(population)}")
        if duration is not None and 60.0 / cpm < duration - 1e-9:
            raise TaskError(f"assessment.cycles_per_minute: {cpm:g} cycles per minute leave {60.0 / cpm:g} s per "
                            f"cycle, less than the motion takes ({duration:g} s)")
        return cls(cycles_per_minute=cpm, shift_hours=hours, neck_score=int(neck), legs_score=int(legs), static=static,
                   population=population)

    def to_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class Task:
    """A motion to predict. Build with Task.from_dict / Task.from_file; `source` is the file it came from."""

    name: str
    duration: float
    time_step: float
    waypoints: tuple[Waypoint, ...]
    path: Path3 | None = None
    loads: tuple[TaskLoad, ...] = ()
    initial_posture: tuple[float, ...] | dict[str, float] | None = None
    options: Options = field(default_factory=Options)
    assessment: AssessmentSettings = field(default_factory=AssessmentSettings)
    model: str | None = None
    body: Any = None                   # a solver.bodies.Body, or None for the rig file (`model`)
    bodies: tuple = ()                 # Bodies to predict the task for, each in turn (the batch)
    description: str = ""
    source: Path | None = None

    # ---------------------------------------------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        """The output grid: 0, time_step, ..., duration (s)."""
        return np.linspace(0.0, self.duration, int(round(self.duration / self.time_step)) + 1)

    def for_body(self, body: Any) -> Task:
        """This task for one body of the family (its rig file and other bodies dropped)."""
        return replace(self, body=body, bodies=(), model=None)

    def rig_path(self) -> Path | None:
        """The rig file to use: `model` relative to the task file's folder, or None for the default rig."""
        if self.model is None:
            return None
        p = Path(self.model)
        if not p.is_absolute() and self.source is not None:
            p = self.source.parent / p
        return p

    # ---------------------------------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path) -> Task:
        """Read and validate a task file. Raises TaskError naming the problem."""
        p = Path(path)
        d = read_json(p, "task", TaskError)
        try:
            return cls.from_dict(d, source=p)
        except TaskError as e:
            raise TaskError(f"{p.name}: {e}") from None

    @classmethod
    def from_dict(cls, d: Any, source: Path | None = None) -> Task:
        """Validate a task document (the parsed JSON) and build a Task. `source`: the file it came from, against
        whose folder a relative `model` path is resolved."""
        top = {"schema", "name", "description", "model", "body", "bodies", "duration", "time_step", "waypoints",
               "path", "loads", "initial_posture", "options", "assessment"}
        d = _obj(d, "task", top, {"schema", "duration", "waypoints"})
        if d["schema"] != SCHEMA:
            raise TaskError(f"field 'schema' must be {SCHEMA!r}, got {json.dumps(d['schema'])}")
        name = d.get("name", source.stem if source else "task")
        if not isinstance(name, str) or not name.strip():
            raise TaskError("field 'name' must be a non-empty string")
        description = d.get("description", "")
        if not isinstance(description, str):
            raise TaskError("field 'description' must be a string")
        model = d.get("model")
        if model is not None and (not isinstance(model, str) or not model):
            raise TaskError("field 'model' must be a rig file path or null")
        body = _body(d.get("body"))
        if body is not None and model is not None:
            raise TaskError("give either 'body' (a body of the family) or 'model' (a rig file), not both")
        raw_bodies = d.get("bodies", [])
        if not isinstance(raw_bodies, list):
            raise TaskError("field 'bodies' must be a list of bodies (preset names or objects)")
        bodies = tuple(_body(b, f"bodies[{i}]") for i, b in enumerate(raw_bodies))
        if bodies and (body is not None or model is not None):
            raise TaskError("give 'bodies' (each predicted in turn) without 'body' or 'model'")
        duration, dt = _timing(d)
        task = cls(name=name, duration=duration, time_step=dt, waypoints=_waypoints(d["waypoints"], duration),
                   path=_path(d.get("path"), duration), loads=_loads(d.get("loads", [])),
                   initial_posture=_posture(d.get("initial_posture")), options=_options(d.get("options", {})),
                   assessment=AssessmentSettings.from_dict(d.get("assessment"), duration), model=model,
                   body=body, bodies=bodies, description=description, source=source)
        if task.options.control_points_auto:
            task = replace(task, options=replace(task.options, control_points=task.pace_control_points()))
        return task

    def pace_control_points(self, prefer: int | None = None) -> int:
        """The control points this task's path needs at its pace (auto_control_points, which keeps `prefer` while
        it follows the pace closely enough; 8 without a path)."""
        path = self.path
        tol = self.options.tolerance if path is None or path.tolerance is None else path.tolerance
        return auto_control_points(path, self.duration, len(self.times), tol, self.options.rest_to_rest, prefer)

    def keeping_control_points(self, previous: int) -> Task:
        """This task with an automatic count kept at `previous` (a warm re-solve's) where auto_control_points
        prefers it; itself otherwise."""
        if not self.options.control_points_auto:
            return self
        n = self.pace_control_points(prefer=previous)
        return self if n == self.options.control_points else replace(self, options=replace(self.options,
                                                                                           control_points=n))

    def to_dict(self) -> dict:
        """The task as a JSON-ready document (the form from_dict reads)."""
        d: dict[str, Any] = {"schema": SCHEMA, "name": self.name}
        if self.description:
            d["description"] = self.description
        d["model"] = self.model
        if self.body is not None:
            d["body"] = self.body.spec()
        if self.bodies:
            d["bodies"] = [b.spec() for b in self.bodies]
        d["duration"] = self.duration
        d["time_step"] = self.time_step
        d["waypoints"] = [{"time": w.time, "position": list(w.position),
                           **({"tolerance": w.tolerance} if w.tolerance is not None else {})} for w in self.waypoints]
        if self.path is not None:
            d["path"] = {"times": list(self.path.times), "points": [list(p) for p in self.path.points],
                         **({"tolerance": self.path.tolerance} if self.path.tolerance is not None else {}),
                         "pace": self.path.pace}
        d["loads"] = [{"link": l.link, "point": l.point if isinstance(l.point, str) else list(l.point),
                       "force": list(l.force), "moment": list(l.moment), "mass": l.mass, "frame": l.frame}
                      for l in self.loads]
        if self.initial_posture is not None:
            p = self.initial_posture
            d["initial_posture"] = dict(p) if isinstance(p, dict) else list(p)
        d["options"] = dict(self.options.__dict__)
        if d["options"].pop("control_points_auto"):
            d["options"]["control_points"] = AUTO
        d["assessment"] = self.assessment.to_dict()
        return d


# ---------------------------------------------------------------------------------------------------------
# The parts of a task document
# ---------------------------------------------------------------------------------------------------------

def _body(raw: Any, where: str = "") -> Any:
    if raw is None:
        return None
    from .bodies import Body, BodyError
    try:
        return Body.from_spec(raw)
    except BodyError as e:
        raise TaskError(f"{where}: {e}" if where else str(e)) from None


def _timing(d: dict) -> tuple[float, float]:
    duration = _num(d["duration"], "field 'duration'", positive=True)
    dt = _num(d.get("time_step", 0.04), "field 'time_step'", positive=True)
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-6 or round(steps) < 2:
        raise TaskError(f"field 'duration' ({duration:g} s) must be a whole number (at least 2) of "
                        f"'time_step' ({dt:g} s)")
    if round(steps) > 2000:
        raise TaskError(f"field 'time_step' gives {round(steps) + 1} samples; at most 2001 are supported")
    return duration, dt


def _waypoints(raw: Any, duration: float) -> tuple[Waypoint, ...]:
    if not isinstance(raw, list) or not raw:
        raise TaskError("field 'waypoints' must be a non-empty list of {time, position}")
    wps = []
    for i, w in enumerate(raw):
        where = f"waypoints[{i}]"
        w = _obj(w, where, {"time", "position", "tolerance"}, {"time", "position"})
        t = _num(w["time"], f"{where}.time", nonneg=True)
        if t > duration + 1e-9:
            raise TaskError(f"{where}.time ({t:g} s) is after the end of the task ({duration:g} s)")
        tol = _num(w["tolerance"], f"{where}.tolerance", positive=True) if "tolerance" in w else None
        wps.append(Waypoint(min(t, duration), _vec3(w["position"], f"{where}.position"), tol))
    for i in range(1, len(wps)):
        if wps[i].time <= wps[i - 1].time:
            raise TaskError(f"waypoints[{i}].time must be later than waypoints[{i - 1}].time")
    return tuple(wps)


def _path(raw: Any, duration: float) -> Path3 | None:
    if raw is None:
        return None
    pr = _obj(raw, "path", {"times", "points", "tolerance", "pace"}, {"times", "points"})
    if not isinstance(pr["times"], list) or not isinstance(pr["points"], list) or len(pr["times"]) < 2:
        raise TaskError("path: 'times' and 'points' must be lists of at least 2 entries")
    if len(pr["times"]) != len(pr["points"]):
        raise TaskError(f"path: {len(pr['times'])} times but {len(pr['points'])} points")
    times = tuple(_num(t, f"path.times[{i}]", nonneg=True) for i, t in enumerate(pr["times"]))
    if any(b <= a for a, b in zip(times, times[1:])):
        raise TaskError("path.times must increase")
    if times[-1] > duration + 1e-9:
        raise TaskError(f"path.times ends at {times[-1]:g} s, after the end of the task ({duration:g} s)")
    points = tuple(_vec3(p, f"path.points[{i}]") for i, p in enumerate(pr["points"]))
    tol = _num(pr["tolerance"], "path.tolerance", positive=True) if "tolerance" in pr else None
    pace = pr.get("pace", "given")
    if pace not in PACES:
        raise TaskError(f"path.pace must be one of {', '.join(PACES)}, got {json.dumps(pace)}")
    return Path3(times, points, tol, pace)


def _loads(raw: Any) -> tuple[TaskLoad, ...]:
    if not isinstance(raw, list):
        raise TaskError("field 'loads' must be a list")
    loads = []
    for i, l in enumerate(raw):
        where = f"loads[{i}]"
        l = _obj(l, where, {"link", "point", "force", "moment", "mass", "frame"})
        link = l.get("link", 21)
        if isinstance(link, bool) or not isinstance(link, (int, str)) or (isinstance(link, int) and link < 1):
            raise TaskError(f"{where}.link must be a link number from 1 or a joint name, got {json.dumps(link)}")
        point = l.get("point", "grip")
        if point != "grip":
            point = _vec3(point, f"{where}.point")
        frame = l.get("frame", "world")
        if frame not in ("world", "link"):
            raise TaskError(f"{where}.frame must be \"world\" or \"link\", got {json.dumps(frame)}")
        loads.append(TaskLoad(
            link=link, point=point,
            force=_vec3(l.get("force", [0, 0, 0]), f"{where}.force"),
            moment=_vec3(l.get("moment", [0, 0, 0]), f"{where}.moment"),
            mass=_num(l.get("mass", 0.0), f"{where}.mass", nonneg=True), frame=frame))
    return tuple(loads)


def _posture(raw: Any) -> tuple[float, ...] | dict[str, float] | None:
    if raw is None:
        return None
    if isinstance(raw, list):
        return tuple(_num(v, f"initial_posture[{i}]") for i, v in enumerate(raw))
    if isinstance(raw, dict):
        return {str(k): _num(v, f"initial_posture.{k}") for k, v in raw.items()}
    raise TaskError("field 'initial_posture' must be a list of joint angles (rad) or an object "
                    "joint name -> angle (rad)")


def _control_points(v: Any) -> int:
    if v == AUTO:
        return AUTO_CONTROL_POINTS[0]               # Task.from_dict sets the count: Task.pace_control_points()
    if isinstance(v, str):
        raise TaskError(f"options.control_points must be an integer or {json.dumps(AUTO)}, got {json.dumps(v)}")
    return _int(v, "options.control_points", 4)


def _options(raw: Any) -> Options:
    o = _obj(raw, "options", _OPTION_FIELDS)
    objective = o.get("objective", "metabolic")
    if objective not in OBJECTIVES:
        raise TaskError(f"options.objective must be one of {', '.join(OBJECTIVES)}, got {json.dumps(objective)}")
    hessian = o.get("hessian", "exact")
    if hessian not in HESSIANS:
        raise TaskError(f"options.hessian must be one of {', '.join(HESSIANS)}, got {json.dumps(hessian)}")
    rest = o.get("rest_to_rest", True)
    if not isinstance(rest, bool):
        raise TaskError("options.rest_to_rest must be true or false")
    return Options(
        objective=objective,
        control_points=_control_points(o.get("control_points", AUTO)),
        tolerance=_num(o.get("tolerance", 0.001), "options.tolerance", positive=True),
        rest_to_rest=rest,
        multistart=_int(o.get("multistart", 1), "options.multistart", 1),
        max_iterations=_int(o.get("max_iterations", 1000), "options.max_iterations", 1),
        hessian=hessian,
        seed=_int(o.get("seed", 0), "options.seed", 0),
        coarse_samples=None if o.get("coarse_samples") is None
        else _int(o["coarse_samples"], "options.coarse_samples", 0),
        control_points_auto=o.get("control_points", AUTO) == AUTO,
    )
