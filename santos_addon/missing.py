# SPDX-License-Identifier: GPL-3.0-or-later
"""What the add-on shows when this Blender's Python lacks numpy (Debian's and Ubuntu's own Blender packages do not
pull in python3-numpy): the Santos tab explains it and how to get numpy, and `blender --command santos` says the
same, instead of a registration error nobody sees. Needs nothing but bpy."""
from __future__ import annotations

import sys

import bpy

MESSAGE = ("Santos Ergonomics needs numpy, which this Blender's Python does not have ({error}). On Debian or "
           "Ubuntu, install it with: sudo apt install python3-numpy, then restart Blender.")
_error = ""


class SANTOS_PT_missing_numpy(bpy.types.Panel):
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Santos"
    bl_label = "Santos Ergonomics"

    def draw(self, context: bpy.types.Context) -> None:
        box = self.layout.box()
        box.label(text="numpy is missing", icon='ERROR')
        for line in ("Santos Ergonomics needs numpy, which", "this Blender's Python does not have.",
                     "On Debian or Ubuntu, install it:", "  sudo apt install python3-numpy", "then restart Blender."):
            box.label(text=line)


def _cli(argv: list[str]) -> int:
    print(MESSAGE.format(error=_error), file=sys.stderr)
    return 1


_cli_handle = None
_register, _unregister = bpy.utils.register_classes_factory((SANTOS_PT_missing_numpy,))


def register(error: str) -> None:
    global _cli_handle, _error
    _error = error
    _register()
    if hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("santos", _cli)
    print(f"Santos Ergonomics: {MESSAGE.format(error=error)}", file=sys.stderr)


def unregister() -> None:
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    _unregister()
