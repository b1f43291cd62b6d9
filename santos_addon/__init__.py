# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender side of Santos Ergonomics: rig building, task panel, solver subprocess, keyed results.

No solver maths here: the solver runs out of process, one service process per session (service.py), and its
results are keyed onto the armature (keying.py); Live mode re-predicts as the task changes (live.py). The add-on reads the solver's pure modules (the task schema, rig files, atomic writes: no CasADi).
The modules without bpy (rigmap, colormap, job, taskfile) import without Blender; the rest are imported by
register(), so importing this package does not need bpy either. Where this Blender's Python has no numpy (Debian's
own Blender), register() registers only a panel that says so and how to install it (missing.py).

For scripts: bpy.ops.santos.add_rig(), bpy.ops.santos.predict(), bpy.ops.santos.cancel(); the task settings at
armature_object.santos; santos_addon.apply_result(armature_object, result) keys a result (a dict or a file path).
"""
from __future__ import annotations

from typing import Any

_MODULES = ("props", "ops", "ui", "live", "batch")
_registered: list[str] = []


def register() -> None:
    import importlib

    try:
        import numpy  # noqa: F401
    except ImportError as e:
        importlib.import_module(f"{__name__}.missing").register(str(e))
        _registered.append("missing")
        return
    for name in _MODULES:
        importlib.import_module(f"{__name__}.{name}").register()
        _registered.append(name)


def unregister() -> None:
    import importlib

    while _registered:
        importlib.import_module(f"{__name__}.{_registered.pop()}").unregister()


def apply_result(armature_object: Any, result: Any) -> None:
    """Key a solver result (a santos-result/1 dict or a file path) onto a Santos armature (see keying.py)."""
    from .keying import apply_result as _apply

    _apply(armature_object, result)
