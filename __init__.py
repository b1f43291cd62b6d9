# SPDX-License-Identifier: GPL-3.0-or-later
"""Santos Ergonomics: the Blender extension's entry point.

Deliberately lazy: nothing is imported at module level, so the solver, its tests and any plain Python process can
import this package without Blender. Blender calls register() and unregister().
"""


def register() -> None:
    from . import santos_addon

    santos_addon.register()


def unregister() -> None:
    from . import santos_addon

    santos_addon.unregister()
