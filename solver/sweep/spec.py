# SPDX-License-Identifier: GPL-3.0-or-later
"""The sweep file (santos-sweep/1, docs/formats.md): a base task, bodies and axes, and the cases they make.

An axis changes one field of the task, named by its path in the task document's full form (Task.to_dict()), for
example `waypoints[-1].position[1]`, `loads[0].mass` or `duration`. Changing `duration` scales the waypoint and
path times with it (the same motion, faster or slower). Axes combine as a full grid (default) or zipped; every
design point (one value per axis) is done by every body. Each case has an id made from its content (the case's
whole task document), so the same case always has the same id. No CasADi here: reading and planning are instant.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..fileio import read_json
from ..task import AUTO, SCHEMA as TASK_SCHEMA
from ..task import Task, TaskError

__all__ = ["SCHEMA", "SweepError", "Sweep", "Case", "Accommodation", "parse_path", "case_id"]

SCHEMA = "santos-sweep/1"
COMBINE = ("grid", "zip")
# Fields an axis may not change: the task's identity and its body, which the sweep's "bodies" give.
FIXED = {"schema", "name", "description", "body", "bodies", "model"}
_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(-?\d+)\]")


class SweepError(ValueError):
    """An invalid sweep file: the message names the field, axis or value and the problem."""


@dataclass(frozen=True)
class Accommodation:
    """What a body must meet for the task to accommodate it: a feasible motion, the worst percent capable in
    `strength_band` or better (green: at or above the design limit, SDL), the peak L5/S1 compression below
    `l5s1_below` ("action limit": 3400 N, or "upper limit": 6400 N), and a RULA action level of at most
    `max_rula_action_level`."""

    strength_band: str = "green"
    l5s1_below: str = "action limit"
    max_rula_action_level: int = 2

    @classmethod
    def from_dict(cls, d: Any) -> Accommodation:
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise SweepError("field 'accommodation' must be an object")
        unknown = set(d) - {"strength_band", "l5s1_below", "max_rula_action_level"}
        if unknown:
            raise SweepError(f"accommodation: unknown field(s) {', '.join(sorted(unknown))}")
        band = d.get("strength_band", "green")
        if band not in ("green", "yellow"):
            raise SweepError(f"accommodation.strength_band must be 'green' or 'yellow', got {json.dumps(band)}")
        l5s1 = d.get("l5s1_below", "action limit")
        if l5s1 not in ("action limit", "upper limit"):
            raise SweepError("accommodation.l5s1_below must be 'action limit' or 'upper limit', got "
                             f"{json.dumps(l5s1)}")
        level = d.get("max_rula_action_level", 2)
        if isinstance(level, bool) or not isinstance(level, int) or not 1 <= level <= 4:
            raise SweepError(f"accommodation.max_rula_action_level must be 1..4, got {json.dumps(level)}")
        return cls(band, l5s1, level)

    def to_dict(self) -> dict:
        return {"strength_band": self.strength_band, "l5s1_below": self.l5s1_below,
                "max_rula_action_level": self.max_rula_action_level}

    def problems(self, outcomes: dict | None) -> list[str]:
        """Why a case's outcomes do not accommodate its body (empty if they do); None: no feasible motion."""
        if outcomes is None:
            return ["no feasible motion"]
        out = []
        ok_bands = ("green",) if self.strength_band == "green" else ("green", "yellow")
        if outcomes["min_capable_band"] not in ok_bands:
            out.append(f"{outcomes['min_capable_joint']} {outcomes['min_capable_pct']:.1f} % capable "
                       f"({outcomes['min_capable_band']})")
        ok_l5s1 = ("ok",) if self.l5s1_below == "action limit" else ("ok", "action limit")
        if outcomes["l5s1_band"] not in ok_l5s1:
            out.append(f"L5/S1 {outcomes['l5s1_peak_N']:.0f} N ({outcomes['l5s1_band']})")
        if outcomes["rula_action_level"] > self.max_rula_action_level:
            out.append(f"RULA action level {outcomes['rula_action_level']}")
        return out


@dataclass(frozen=True)
class Case:
    """One prediction of a sweep: a body at a design point. `task` is the case's whole task document."""

    id: str
    index: int                        # its place in the sweep (design point major, body minor)
    point: int                        # its design point's index
    body: str                         # the body's name ("female-5"), or the rig's for a task without a body
    values: tuple                     # one value per axis, in the sweep's axis order
    task: dict
    shape: tuple                      # what shapes its NLP: cases of one shape reuse one built problem

    @property
    def samples(self) -> int:
        return int(round(self.task["duration"] / self.task["time_step"])) + 1

    @property
    def control_points(self) -> int:
        """Its spline's control points: the task's, or those its path's pace needs ("auto": task.py)."""
        return self.shape[1]


@dataclass(frozen=True)
class Sweep:
    """A parsed, validated sweep: every case's task has been read by the task schema."""

    name: str
    description: str
    base: dict                        # the base task's full document (Task.to_dict())
    bodies: tuple                     # solver.bodies.Body, or (None,) for the base task's own body or rig
    axes: tuple[tuple[str, tuple], ...]
    combine: str
    accommodation: Accommodation
    cases: tuple[Case, ...]
    source: Path | None = None

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.axes)

    @property
    def points(self) -> list[tuple]:
        """The design points: one value per axis each, in order."""
        seen: dict[int, tuple] = {}
        for c in self.cases:
            seen.setdefault(c.point, c.values)
        return [seen[k] for k in sorted(seen)]

    @property
    def body_names(self) -> list[str]:
        return list(dict.fromkeys(c.body for c in self.cases))

    def to_dict(self) -> dict:
        """The sweep as a self-contained document (the base task inline)."""
        d = {"schema": SCHEMA, "name": self.name, "task": self.base,
             "bodies": [b.spec() for b in self.bodies if b is not None],
             "axes": {name: list(values) for name, values in self.axes}, "combine": self.combine,
             "accommodation": self.accommodation.to_dict()}
        if self.description:
            d["description"] = self.description
        return d

    # ---------------------------------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path) -> Sweep:
        """Read and validate a sweep file (its base task may be a path relative to it). Raises SweepError."""
        p = Path(path)
        d = read_json(p, "sweep", SweepError, parse_constant=_no_constant)
        try:
            return cls.from_dict(d, source=p)
        except SweepError as e:
            raise SweepError(f"{p.name}: {e}") from None

    @classmethod
    def from_dict(cls, d: Any, source: Path | None = None) -> Sweep:
        if not isinstance(d, dict):
            raise SweepError("a sweep file must be a JSON object")
        unknown = set(d) - {"schema", "name", "description", "task", "bodies", "axes", "combine", "accommodation"}
        if unknown:
            raise SweepError(f"unknown field(s) {', '.join(sorted(unknown))}")
        for key in ("schema", "task", "axes"):
            if key not in d:
                raise SweepError(f"missing field {key!r}")
        if d["schema"] != SCHEMA:
            raise SweepError(f"field 'schema' must be {SCHEMA!r}, got {json.dumps(d['schema'])}")
        base_task = _base_task(d["task"], source)
        name = d.get("name", source.stem if source else base_task.name)
        if not isinstance(name, str) or not name.strip():
            raise SweepError("field 'name' must be a non-empty string")
        description = d.get("description", "")
        if not isinstance(description, str):
            raise SweepError("field 'description' must be a string")
        bodies = _bodies(d.get("bodies", []), base_task)
        combine = d.get("combine", "grid")
        if combine not in COMBINE:
            raise SweepError(f"field 'combine' must be one of {', '.join(COMBINE)}, got {json.dumps(combine)}")
        base = base_task.to_dict()
        if base_task.model is not None:                 # a rig path relative to the task file, made absolute
            base["model"] = str(base_task.rig_path().resolve())
        axes = _axes(d["axes"], base, combine)
        accommodation = Accommodation.from_dict(d.get("accommodation"))
        cases = _cases(base, bodies, axes, combine, base_task)
        return cls(name=name, description=description, base=base, bodies=bodies, axes=axes, combine=combine,
                   accommodation=accommodation, cases=cases, source=source)


# ---------------------------------------------------------------------------------------------------------
# Axis paths
# ---------------------------------------------------------------------------------------------------------

def parse_path(path: str) -> list[str | int]:
    """`waypoints[-1].position[1]` -> ["waypoints", -1, "position", 1]. Raises SweepError if malformed."""
    if not isinstance(path, str) or not path:
        raise SweepError(f"an axis path must be a non-empty string, got {json.dumps(path)}")
    tokens: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if m is None or (pos == 0 and path.startswith(".")) or (pos > 0 and m.group(1) and path[pos] != "."):
            raise SweepError(f"axis {path!r}: not a field path (names and [index] parts, e.g. "
                             "'waypoints[-1].position[1]'), at character {pos + 1}")
        tokens.append(m.group(1) if m.group(1) else int(m.group(2)))
        pos = m.end()
    if not isinstance(tokens[0], str):
        raise SweepError(f"axis {path!r} must start with a field name")
    return tokens


def _locate(doc: dict, path: str) -> tuple[Any, str | int]:
    """The container holding the field `path` names in task document `doc`, and its key; SweepError if the path
    names no field of the document."""
    tokens = parse_path(path)
    if tokens[0] in FIXED:
        raise SweepError(f"axis {path!r}: {tokens[0]!r} cannot be an axis"
                         + (" (list the bodies in the sweep's 'bodies')" if tokens[0] in ("body", "bodies") else ""))
    node: Any = doc
    where = ""
    for i, tok in enumerate(tokens):
        last = i == len(tokens) - 1
        if isinstance(tok, str):
            if not isinstance(node, dict):
                raise SweepError(f"axis {path!r}: {where or 'the task'} is not an object, it has no field {tok!r}")
            if tok not in node:
                raise SweepError(f"axis {path!r}: {where or 'the task'} has no field {tok!r} (fields: "
                                 f"{', '.join(sorted(node))})")
        else:
            if not isinstance(node, list):
                raise SweepError(f"axis {path!r}: {where} is not a list, it has no index [{tok}]")
            if not -len(node) <= tok < len(node):
                raise SweepError(f"axis {path!r}: {where} has {len(node)} entries, no index [{tok}]")
        if last:
            return node, tok
        node = node[tok]
        where += f"[{tok}]" if isinstance(tok, int) else (f".{tok}" if where else tok)
    raise AssertionError("unreachable")


def _apply(base: dict, axes: tuple[tuple[str, tuple], ...], values: tuple) -> dict:
    """The base task document with each axis set to its value; `duration` first, scaling the task's times."""
    doc = copy.deepcopy(base)
    for (path, _), value in sorted(zip(axes, values), key=lambda av: av[0][0] != "duration"):
        if path == "duration" and isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            scale = value / doc["duration"]
            for w in doc["waypoints"]:
                w["time"] = w["time"] * scale
            if doc.get("path"):
                doc["path"]["times"] = [t * scale for t in doc["path"]["times"]]
        node, key = _locate(doc, path)
        node[key] = copy.deepcopy(value)
    return doc


# ---------------------------------------------------------------------------------------------------------
# The parts of a sweep file
# ---------------------------------------------------------------------------------------------------------

def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number a sweep can use")


def _base_task(raw: Any, source: Path | None) -> Task:
    if isinstance(raw, str):
        p = Path(raw)
        if not p.is_absolute() and source is not None:
            p = source.parent / p
        try:
            task = Task.from_file(p)
        except TaskError as e:
            raise SweepError(f"task: {e}") from None
    elif isinstance(raw, dict):
        doc = {"schema": TASK_SCHEMA, **raw} if "schema" not in raw else raw
        try:
            task = Task.from_dict(doc, source=source)
        except TaskError as e:
            raise SweepError(f"task: {e}") from None
    else:
        raise SweepError("field 'task' must be a task object or the path of a task file")
    if task.bodies:
        raise SweepError("task: give the bodies in the sweep's 'bodies', not in its task")
    return task


def _bodies(raw: Any, base: Task) -> tuple:
    from ..bodies import Body, BodyError
    if not isinstance(raw, list):
        raise SweepError("field 'bodies' must be a list of bodies (preset names such as 'female-5', or objects)")
    out = []
    for i, spec in enumerate(raw):
        try:
            out.append(Body.from_spec(spec))
        except BodyError as e:
            raise SweepError(f"bodies[{i}]: {e}") from None
    names = [b.name for b in out]
    if len(set(names)) != len(names):
        raise SweepError(f"field 'bodies' lists a body twice: {', '.join(n for n in names if names.count(n) > 1)}")
    if out and base.model is not None:
        raise SweepError("the task names a rig file ('model'), so it cannot be done by the sweep's bodies: drop one")
    return tuple(out) if out else (base.body,)


def _axes(raw: Any, base: dict, combine: str) -> tuple[tuple[str, tuple], ...]:
    if not isinstance(raw, dict):
        raise SweepError("field 'axes' must be an object: {\"field path\": [value, ...], ...}")
    if not raw:
        raise SweepError("field 'axes' is empty: give at least one axis, e.g. {\"loads[0].mass\": [1, 5, 10]}")
    axes = []
    for path, values in raw.items():
        _locate(base, path)
        if not isinstance(values, list):
            raise SweepError(f"axis {path!r}: its values must be a list, got {json.dumps(values)}")
        if not values:
            raise SweepError(f"axis {path!r} has no values")
        canon = [json.dumps(v, sort_keys=True) for v in values]
        if len(set(canon)) != len(canon):
            twice = sorted({c for c in canon if canon.count(c) > 1})
            raise SweepError(f"axis {path!r} lists a value twice: {', '.join(twice)}")
        for v in values:
            _check_value(path, v, base)
        axes.append((path, tuple(values)))
    if combine == "zip":
        lengths = {p: len(v) for p, v in axes}
        if len(set(lengths.values())) > 1:
            raise SweepError("zipped axes must have as many values each: "
                             + ", ".join(f"{p} has {n}" for p, n in lengths.items()))
    paths = [p for p, _ in axes]
    for a, b in itertools.combinations(paths, 2):
        ta, tb = _normalised(a, base), _normalised(b, base)
        if ta[:len(tb)] == tb or tb[:len(ta)] == ta:
            raise SweepError(f"axes {a!r} and {b!r} change the same field")
    return tuple(axes)


def _normalised(path: str, base: dict) -> list:
    """The path's tokens with negative indices made positive (so that two names of one field compare equal)."""
    out, node = [], base
    for tok in parse_path(path):
        if isinstance(tok, int):
            tok = tok % len(node)
        out.append(tok)
        node = node[tok]
    return out


def _check_value(path: str, value: Any, base: dict) -> None:
    """A value must be of the kind the field holds (the task schema checks the rest, per case)."""
    node, key = _locate(base, path)
    old = node[key]
    number = (int, float)
    if isinstance(value, float) and not math.isfinite(value):
        raise SweepError(f"axis {path!r}: value {value} is not a finite number")
    if isinstance(old, bool) or isinstance(value, bool):
        ok = isinstance(old, bool) == isinstance(value, bool)
    elif isinstance(old, number):
        ok = isinstance(value, number) or value == AUTO and path == "options.control_points"
    elif isinstance(old, list) and old and all(isinstance(o, number) and not isinstance(o, bool) for o in old):
        ok = isinstance(value, list) and len(value) == len(old) and all(
            isinstance(v, number) and not isinstance(v, bool) for v in value)
    else:                               # strings, objects, mixed lists: the task schema checks them per case
        ok = True
    if not ok:
        raise SweepError(f"axis {path!r}: value {json.dumps(value)} is not of the field's kind (it holds "
                         f"{json.dumps(old)})")


def case_id(task_doc: dict) -> str:
    """A case's id: the first 16 hex digits of the SHA-256 of its task document in canonical JSON."""
    text = json.dumps(task_doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _shape(task: Task) -> tuple:
    o = task.options
    return (len(task.times), o.control_points, tuple(w.time for w in task.waypoints),
            None if task.path is None else len(task.path.times),
            tuple((l.link, l.frame) for l in task.loads), o.objective, o.rest_to_rest, task.initial_posture is None)


def _cases(base: dict, bodies: tuple, axes: tuple, combine: str, base_task: Task) -> tuple[Case, ...]:
    names = [p for p, _ in axes]
    values = [v for _, v in axes]
    points = list(itertools.product(*values)) if combine == "grid" else list(zip(*values))
    cases, ids = [], {}
    for k, point in enumerate(points):
        doc = _apply(base, axes, point)
        where = ", ".join(f"{n} = {json.dumps(v)}" for n, v in zip(names, point))
        try:
            task = Task.from_dict(doc, source=base_task.source)
        except TaskError as e:
            raise SweepError(f"the case with {where}: {e}") from None
        for body in bodies:
            one = task.for_body(body) if body is not None else task
            tdoc = one.to_dict()
            if one.model is not None:
                tdoc["model"] = doc["model"]
            cid = case_id(tdoc)
            if cid in ids:
                raise SweepError(f"the case with {where} is the same task as case {ids[cid]}")
            ids[cid] = f"{len(cases)}"
            label = body.name if body is not None else Path(one.model or "santos21").stem
            cases.append(Case(id=cid, index=len(cases), point=k, body=label, values=tuple(point), task=tdoc,
                              shape=_shape(one)))
    return tuple(cases)
