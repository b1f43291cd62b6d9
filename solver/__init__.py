# SPDX-License-Identifier: GPL-3.0-or-later
"""Santos Ergonomics solver: the human model, its kinematics and dynamics, energy-minimising motion prediction
(Kim et al. 2006) and the ergonomic assessment. No bpy, ever.

    from solver import load_model, inverse_dynamics, Load, Task, predict
    model = load_model()                                  # rigs/santos21.toml
    tau = inverse_dynamics(model, q, qd, qdd, loads=[Load(link=21, mass=1.0)])
    result = predict(Task.from_file("solver/examples/biceps_curl_1kg.json"))

Lazy: each name is imported from its module on first use, so `import solver.task` or `solver.model` loads neither
CasADi nor scipy.optimize (the Blender add-on reads the task schema and rig files through them).
"""
from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_NAMES = {
    "dynamics": ("Load", "gravity_torque", "inverse_dynamics", "kinetic_energy", "load_wrenches", "mass_matrix",
                 "potential_energy"),
    "kinematics": ("end_effector_position", "forward_kinematics", "jacobian", "joint_centres", "link_motions",
                   "point_position"),
    "model": ("DEFAULT_RIG", "Joint", "Link", "Model", "RigError", "Segment", "load_model"),
    "bind": ("BoundTask", "UnreachableError", "bind"),
    "bodies": ("Body", "BodyError", "body_model"),
    "predictor": ("PredictionCancelled", "PredictionError", "Predictor", "predict"),
    "result": ("Result", "ResultError"),
    "task": ("AssessmentSettings", "Task", "TaskError"),
}
_WHERE = {name: module for module, names in _NAMES.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'solver' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
