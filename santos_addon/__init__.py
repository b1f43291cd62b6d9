# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender side of Santos Ergonomics: rig building, task panel, solver subprocess, keyed results.

No solver maths here. The operators, panels and properties arrive with the add-on issue; until then the
extension registers nothing.
"""
import bpy

_classes: tuple[type, ...] = ()

register, unregister = bpy.utils.register_classes_factory(_classes)
