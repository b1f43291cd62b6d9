# SPDX-License-Identifier: GPL-3.0-or-later
"""Running predictions by rig, and small file helpers. No bpy.

The solves themselves go to this session's solver process (service.py); ACTIVE maps each armature's rig id to
its request in flight, so santos.cancel (and unregistering, or loading a file) can stop them.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..solver.fileio import atomic_write_text

__all__ = ["ACTIVE", "cancel_all", "safe_name", "write_json_atomic"]

# requests in flight (service.Request) by a key of the caller's choosing (the armature's rig id)
ACTIVE: dict[str, Any] = {}


def write_json_atomic(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def safe_name(name: str) -> str:
    """A file-name-safe form of a task or object name."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name)).strip("_") or "task"


def cancel_all() -> None:
    """Cancel every request in flight (santos.cancel, unregister, file load); does not wait."""
    for key in list(ACTIVE):
        ACTIVE.pop(key).cancel()
