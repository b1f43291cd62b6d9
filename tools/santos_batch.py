# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch predictions with the bpy module (Blender as a Python module) or a Blender binary, from this source tree.

    python tools/santos_batch.py TASK.json [...] --out DIR [--render animation|stills|none] [--blend]
    blender --background [scene.blend] --python tools/santos_batch.py -- TASK.json [...] --out DIR

Both run santos_addon.batch.main, as `blender --command santos predict` does with the installed extension.
If the extension is not enabled in this Blender, the add-on is registered from this tree for the run.
"""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    import bpy  # noqa: F401  (the bpy module, or Blender's own)

    registered = False
    if not hasattr(bpy.types.Object, "santos"):
        sys.path.insert(0, ROOT)
        import santos_addon
        santos_addon.register()
        registered = True
        from santos_addon import batch
    else:
        batch = next(m for name, m in sys.modules.items() if name.endswith("santos_addon.batch"))
    try:
        return batch.main(argv)
    finally:
        if registered:
            santos_addon.unregister()


if __name__ == "__main__":
    code = _run()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)          # the bpy module can hang at interpreter exit (docs/addon.md); leave at once
