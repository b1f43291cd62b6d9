# SPDX-License-Identifier: GPL-3.0-or-later
"""Result files (JSON, schema "santos-result/1") and the per-sample CSV export.

SI units, radians; per-sample arrays are (samples, joints). docs/formats.md lists every key.
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import atomic_write_text

__all__ = ["Result", "ResultError", "RESULT_SCHEMA"]

RESULT_SCHEMA = "santos-result/1"


class ResultError(ValueError):
    """A result file that cannot be read."""


def _list(a: np.ndarray) -> Any:
    return np.asarray(a, float).tolist()


@dataclass
class Result:
    """A predicted motion with its torques, energy, hand path, constraint check and solver report."""

    data: dict = field(repr=False)
    # the solver's final state (ocp.state.SolverState: per grid the primal point and the multipliers): a warm start
    # after a small design change starts from it (solver/predictor.py). Kept in memory; in a file only as the
    # optional "solver_state" block (to_file(state=True)).
    state: Any = field(default=None, repr=False, compare=False)

    # ---- the keys scripts rely on, as arrays ------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        return np.asarray(self.data["times"])

    @property
    def joint_names(self) -> list[str]:
        return list(self.data["joint_names"])

    @property
    def q(self) -> np.ndarray:
        return np.asarray(self.data["q"])

    @property
    def qd(self) -> np.ndarray:
        return np.asarray(self.data["qd"])

    @property
    def qdd(self) -> np.ndarray:
        return np.asarray(self.data["qdd"])

    @property
    def tau(self) -> np.ndarray:
        return np.asarray(self.data["tau"])

    @property
    def metabolic(self) -> dict:
        return self.data["metabolic"]

    @property
    def total_J(self) -> float:
        return float(self.data["metabolic"]["total_J"])

    @property
    def success(self) -> bool:
        return bool(self.data["solver"]["success"])

    @property
    def solver(self) -> dict:
        return self.data["solver"]

    def failure(self) -> tuple[str, str] | None:
        """Why a failed solve failed, for people: ("beyond strength", "beyond its strength: elbow_flexion, ...")
        when torque limits could not be met (those the last iterate exceeds; else, where its start guess found the
        loads beyond the body's static strength at a hand position, the joints it found overloaded there), else
        ("infeasible", the violated constraints or IPOPT's status); None for a successful one."""
        if self.success:
            return None
        violated = self.data["constraints"]["violated"]
        limits = sorted({v.split(" exceeded")[0].removeprefix("torque limit of ") for v in violated
                         if v.startswith("torque limit")}) or \
            list(self.data.get("initial_guess", {}).get("beyond_static_strength", []))
        if limits:
            return "beyond strength", "beyond its strength: " + ", ".join(limits)
        detail = "; ".join(violated[:2]) or f"IPOPT ended with {self.solver.get('status', 'no solution')}"
        return "infeasible", "no feasible motion: " + detail

    @property
    def hand(self) -> dict:
        return self.data["hand"]

    @property
    def control_points(self) -> np.ndarray | None:
        cp = self.data.get("spline", {}).get("control_points")
        return None if cp is None else np.asarray(cp)

    @property
    def spline_duration(self) -> float:
        return float(self.data.get("spline", {}).get("duration", math.nan))

    # ---- construction ----------------------------------------------------------------------------------
    @property
    def ergonomics(self) -> dict | None:
        """The ergonomic assessment block (solver/ergonomics), or None for a result predicted without it."""
        return self.data.get("ergonomics")

    # ---- construction ----------------------------------------------------------------------------------
    @classmethod
    def build(cls, *, bound: Any, spline: Any, evaluation: Any, solver: dict, initial_guess: dict) -> Result:
        """The result document of a bound task (bind.BoundTask) and the evaluation of its best motion
        (ocp.motion.Evaluation)."""
        task, model, targets, ev = bound.task, bound.model, bound.targets, evaluation
        times, tau, energy = task.times, ev.tau, ev.energy
        ratio = np.abs(tau) / model.torque_limit(tau)
        grip = np.asarray(model.end_effector)
        data = {
            "schema": RESULT_SCHEMA,
            "task_name": task.name,
            "model": {"name": model.name, "rig_file": str(Path(model.path).resolve()), "sha256": model.sha256,
                      "fingerprint": model.fingerprint, "n_dof": model.n_dof, "body_mass_kg": model.body_mass,
                      "stature_m": model.stature, "body": model.body, "body_name": model.body_name},
            "times": _list(times),
            "joint_names": list(model.joint_names),
            "q": _list(ev.q), "qd": _list(ev.qd), "qdd": _list(ev.qdd), "tau": _list(tau),
            "metabolic": {
                "rate": _list(energy.rate), "power": _list(energy.power), "heat": _list(energy.heat),
                "basal": _list(energy.basal),
                "power_joint": _list(energy.power_joint), "heat_joint": _list(energy.heat_joint),
                "total_J": energy.total_J, "power_J": energy.power_J, "heat_J": energy.heat_J,
                "basal_J": energy.basal_J,
                "power_joint_J": _list(energy.power_joint_J), "heat_joint_J": _list(energy.heat_joint_J),
            },
            "torque_ratio": _list(ratio),
            "peak_torque_ratio": _list(ratio.max(axis=0)),
            "peak_torque_time": _list(times[ratio.argmax(axis=0)]),
            "hand": {
                "times": _list(targets.times), "target": _list(targets.nearest(ev.achieved)),
                "achieved": _list(ev.achieved), "tolerance": _list(targets.tolerances),
                "is_waypoint": [bool(b) for b in targets.waypoint], "error": _list(targets.distances(ev.achieved)),
                "path": _list(ev.hand),
            },
            "loads": [{"link": l.link, "joint": model.joint_names[l.link - 1], "point": list(l.point),
                       "at_grip": l.link == model.n_dof and bool(np.allclose(l.point, grip)),
                       "force": list(l.force), "moment": list(l.moment), "mass": l.mass, "frame": l.frame}
                      for l in bound.loads],
            "constraints": {"violations": ev.violations, "violated": ev.violated},
            "solver": solver,
            "initial_guess": initial_guess,
            "spline": {"degree": spline.degree, "duration": spline.duration, "n_control": spline.n_control,
                       "knots": _list(spline.knots), "control_points": _list(ev.P)},
            "task": task.to_dict(),
        }
        return cls(data)

    def load_model(self, rig: str | Path | None = None, near: str | Path | None = None) -> Any:
        """The model this result was predicted for, checked by content: `rig` if given, else the rig file the
        result records, else the task's `model` relative to folder `near` (the result file's), else the default
        rig. Raises ResultError if no candidate has the recorded sha256."""
        from .model import DEFAULT_RIG, RigError, load_model
        rec = self.data.get("model", {})
        want = rec.get("sha256")
        if rig is None and rec.get("body"):
            from .bodies import Body, BodyError, body_model_of
            try:
                model = body_model_of(Body.from_record(rec["body"]))
            except BodyError as e:
                raise ResultError(f"the result's body cannot be made: {e}") from None
            if want is not None and model.sha256 != want:
                raise ResultError(f"the {model.body_name} body is not the one this result was predicted for "
                                  f"(sha256 {model.sha256[:12]}, not the recorded {want[:12]}): the body data changed")
            return model
        if rig is not None:
            candidates = [Path(rig)]
        else:
            candidates = [Path(rec["rig_file"])] if rec.get("rig_file") else []
            task_model = self.data.get("task", {}).get("model")
            if task_model:
                p = Path(task_model)
                candidates.append(p if p.is_absolute() or near is None else Path(near) / p)
            else:
                candidates.append(DEFAULT_RIG)
        tried = []
        for c in candidates:
            if not c.exists():
                tried.append(f"{c} (missing)")
                continue
            try:
                model = load_model(c)
            except RigError as e:
                tried.append(f"{c} ({e})")
                continue
            if want is None or model.sha256 == want:
                return model
            tried.append(f"{c} (sha256 {model.sha256[:12]}, not the recorded {want[:12]}: the rig changed)")
        raise ResultError(f"the rig this result was predicted for cannot be found; tried {'; '.join(tried)}")

    # ---- files -----------------------------------------------------------------------------------------
    def to_json(self, state: bool = False) -> str:
        """The result document; state: with the optional "solver_state" block, where the result has a state."""
        data = self.data
        if state and self.state is not None:
            data = {**data, "solver_state": self.state.to_dict()}
        return json.dumps(data, indent=1, allow_nan=False)

    def to_file(self, path: str | Path, state: bool = False) -> None:
        """Write the result as JSON, atomically (state: with the solver state block, for --warm-start)."""
        atomic_write_text(path, self.to_json(state) + "\n")

    @classmethod
    def from_file(cls, path: str | Path) -> Result:
        p = Path(path)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ResultError(f"result file not found: {p}") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ResultError(f"{p}: not a readable result file: {e}") from None
        return cls.from_dict(d)

    @classmethod
    def from_dict(cls, d: Any) -> Result:
        if not isinstance(d, dict) or d.get("schema") != RESULT_SCHEMA:
            raise ResultError(f"not a {RESULT_SCHEMA} document")
        for key in ("times", "joint_names", "q", "qd", "qdd", "tau", "metabolic", "hand", "solver"):
            if key not in d:
                raise ResultError(f"result: missing key {key!r}")
        d = dict(d)
        block = d.pop("solver_state", None)
        state = None
        if block is not None:
            from .ocp.state import SolverState          # numpy only: no CasADi for reading a file
            try:
                state = SolverState.from_dict(block, len(d["joint_names"]))
            except ValueError as e:
                raise ResultError(str(e)) from None
        return cls(d, state)

    def to_csv(self) -> str:
        """The per-sample table: time, q/qd/qdd/tau per joint, power, heat, basal, rate, hand x/y/z."""
        names = self.joint_names
        header = (["time_s"] + [f"q_{n}_rad" for n in names] + [f"qd_{n}_rad_s" for n in names]
                  + [f"qdd_{n}_rad_s2" for n in names] + [f"tau_{n}_Nm" for n in names]
                  + ["power_W", "heat_W", "basal_W", "rate_W", "hand_x_m", "hand_y_m", "hand_z_m"])
        m = self.metabolic
        table = np.column_stack([self.times, self.q, self.qd, self.qdd, self.tau, m["power"], m["heat"],
                                 m["basal"], m["rate"], np.asarray(self.hand["path"])])
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        for row in table:
            w.writerow([f"{v:.10g}" for v in row])
        return buf.getvalue()

    def to_csv_file(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_csv())

    def summary(self) -> str:
        """A few lines for people: status, energy and its parts, worst torque ratios, hand errors."""
        s, m = self.solver, self.metabolic
        names = self.joint_names
        ratio = np.asarray(self.data["peak_torque_ratio"])
        worst = np.argsort(-ratio)[:5]
        err = np.asarray(self.hand["error"])
        lines = [
            f"task {self.data['task_name']}: {'converged' if s['success'] else 'FAILED'} ({s['status']}), "
            f"{s['iterations']} iterations, {s['wall_time_s']:.2f} s",
            f"  metabolic energy {m['total_J']:.2f} J = mechanical {m['power_J']:.2f} + maintenance heat "
            f"{m['heat_J']:.2f} + basal {m['basal_J']:.2f} J; peak rate {max(m['rate']):.1f} W",
            "  peak torque / limit: " + ", ".join(f"{names[i]} {100 * ratio[i]:.0f}%" for i in worst),
            f"  hand: largest target error {1000 * err.max():.3f} mm over {len(err)} targets",
        ]
        for v in self.data["constraints"]["violated"]:
            lines.append(f"  violated: {v}")
        return "\n".join(lines)
