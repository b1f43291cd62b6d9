# SPDX-License-Identifier: GPL-3.0-or-later
"""Run inside Blender's full GUI (tools/real_blender.py gui_screenshot): once the window is up, add the Santos rig,
key the result file $SANTOS_GUI_RESULT onto it, go to its frame of highest torque, open the sidebar on the
"Santos" tab with the heat map showing, and touch $SANTOS_GUI_READY. Without $SANTOS_GUI_RESULT (a Blender without
numpy, where the tab only says what is missing) it just opens the sidebar on the Santos tab."""
import json
import os
import sys

import addon_utils
import bpy

MODULE = "bl_ext.user_default.santos_ergonomics"


def _view3d():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                region = next(r for r in area.regions if r.type == 'WINDOW')
                return window, area, region
    raise RuntimeError("no 3D View")


def _setup():
    if not os.environ.get("SANTOS_GUI_RESULT"):
        _, area, _ = _view3d()
        area.spaces.active.show_region_ui = True
        area.tag_redraw()
        return None
    import numpy as np
    if not hasattr(bpy.types.Object, "santos"):
        addon_utils.enable(MODULE, default_set=True)
    santos_addon = sys.modules[MODULE + ".santos_addon"]
    batch = sys.modules[MODULE + ".santos_addon.batch"]
    window, area, region = _view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        for ob in list(bpy.data.objects):
            bpy.data.objects.remove(ob)
        result = json.loads(open(os.environ["SANTOS_GUI_RESULT"], encoding="utf-8").read())
        task = sys.modules[MODULE + ".solver.task"].Task.from_dict(result["task"])
        ob = batch.setup_task_scene(task, result)
        santos_addon.apply_result(ob, result)
        batch.add_load_arrow(ob)
        peak = int(np.argmax(np.max(np.asarray(result["torque_ratio"]), axis=1)))
        scene = bpy.context.scene
        scene.frame_set(int(round(scene.frame_start + result["times"][peak] * scene.render.fps)))
        space = area.spaces.active
        space.show_region_ui = True
        space.shading.type = 'SOLID'
        space.shading.color_type = 'MATERIAL'        # the heat materials' keyed viewport colours
        space.overlay.show_floor = True
        bpy.ops.view3d.view_axis(type='LEFT')           # from the character's right side (-X)
        bpy.ops.view3d.view_all(center=False)
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode='POSE')            # bone colours show in Pose mode
        bpy.ops.pose.select_all(action='DESELECT')
        area.tag_redraw()
    return None


def _santos_tab():
    """Bring the sidebar's "Santos" tab to the front (once the sidebar has been drawn)."""
    _, area, _ = _view3d()
    ui = next(r for r in area.regions if r.type == 'UI')
    ui.active_panel_category = "Santos"
    area.tag_redraw()
    print("SANTOS_GUI_TAB", ui.active_panel_category, "MISSING_NUMPY_PANEL",
          hasattr(bpy.types, "SANTOS_PT_missing_numpy"), flush=True)


def _ready():
    try:
        _santos_tab()
    except Exception as e:
        print("SANTOS_GUI_TAB_FAILED", repr(e), flush=True)
    bpy.app.timers.register(_touch, first_interval=2.0)
    return None


def _touch():
    with open(os.environ["SANTOS_GUI_READY"], "w") as fh:
        fh.write("ready\n")
    return None


def _start():
    try:
        _setup()
    except Exception as e:                          # reported in the log the test reads
        import traceback
        traceback.print_exc()
        print("SANTOS_GUI_FAILED", e, flush=True)
        return None
    bpy.app.timers.register(_ready, first_interval=3.0)   # after a few redraws
    return None


bpy.app.timers.register(_start, first_interval=2.0)
