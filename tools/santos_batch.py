# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch predictions with the bpy module (Blender as a Python module) or a Blender binary, from this source tree.

    python tools/santos_batch.py TASK.json [...] --out DIR [--render animation|stills|none] [--blend]
    blender --background [scene.blend] --python tools/santos_batch.py -- TASK.json [...] --out DIR

Both run santos_addon.batch.main, as `blender --command santos predict` does with the installed extension.
If the extension is not enabled in this Blender, the add-on is registered from this tree for the run: the tree is
imported as the package `santos_ergonomics`, as Blender imports the extension, so that the add-on's relative
imports of the solver (`..solver`) resolve.
"""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    import bpy  # noqa: F401  (the bpy module, or Blender's own)

    package = None
    if not hasattr(bpy.types.Object, "santos"):
        spec = importlib.util.spec_from_file_location("santos_ergonomics", os.path.join(ROOT, "__init__.py"),
                                                      submodule_search_locations=[ROOT])
        package = sys.modules["santos_ergonomics"] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(package)
        package.register()
    batch = next(m for name, m in sys.modules.items() if name.endswith("santos_addon.batch"))
    try:
        return batch.main(argv)
    finally:
        if package is not None:
            package.unregister()


if __name__ == "__main__":
    code = _run()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)          # the bpy module can hang at interpreter exit (docs/addon.md); leave at once
