# SPDX-License-Identifier: GPL-3.0-or-later
"""Rig files for bodies of the family. The solver makes a body (solver/bodies: pure numbers, no CasADi); the add-on
writes its rig file into a folder of its own and builds the armature from it like any rig, so the armature and
the solver's model come from the same numbers. No bpy."""
from __future__ import annotations

from pathlib import Path

from ..solver.bodies import Body, BodyError, body_rig
from ..solver.fileio import atomic_write_text
from .job import safe_name

__all__ = ["Body", "BodyError", "rig_file_for", "parse_bodies"]


def rig_file_for(body: Body, folder: Path) -> Path:
    """The rig file of `body` in `folder`, written (atomically) unless it is there with the same content."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{safe_name(body.name)}.toml"
    text = body_rig(body)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        atomic_write_text(path, text)
    return path


def parse_bodies(text: str) -> list[Body]:
    """A comma-separated list of bodies ("female-5,male-50,male-95"); raises BodyError naming the bad one."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise BodyError("--bodies needs at least one body, e.g. female-5,male-50,male-95")
    return [Body.from_spec(n) for n in names]
