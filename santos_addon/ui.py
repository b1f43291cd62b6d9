# SPDX-License-Identifier: GPL-3.0-or-later
"""The 3D View sidebar tab "Santos": rig, task, solver options, prediction progress, result and heat map."""
from __future__ import annotations


import bpy

from .build import MATERIAL
from .ops import santos_armature, task_problems


# the theme's colour sets closest to 3DSSPP's green / yellow / red
BAND_ICONS = {"green": 'COLORSET_03_VEC', "yellow": 'COLORSET_09_VEC', "red": 'COLORSET_01_VEC'}


class SANTOS_UL_targets(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "object", text="", emboss=True)
        row.prop(item, "time", text="")


class _Panel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Santos"


class _RigPanel(_Panel):
    """A sub-panel of the main one, shown when a Santos armature is active."""

    bl_parent_id = "SANTOS_PT_main"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return santos_armature(context) is not None


class SANTOS_PT_main(_Panel, bpy.types.Panel):
    bl_label = "Santos Ergonomics"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        ob = santos_armature(context)
        if ob is None:
            layout.label(text="Select a Santos rig, or add one:")
            layout.operator("santos.add_rig", icon='OUTLINER_OB_ARMATURE')
            return
        st = ob.santos
        layout.prop(st, "task_name")
        wm = context.window_manager
        if wm.santos_running:
            layout.progress(factor=wm.santos_progress, type='BAR', text=wm.santos_message or "solving")
            layout.operator("santos.cancel", icon='CANCEL')
            return
        found = task_problems(ob, context)
        if found:
            box = layout.box()
            box.label(text="Before predicting:", icon='ERROR')
            for msg in found:
                for line in _wrap(msg, 48):
                    box.label(text=line)
        row = layout.row()
        row.enabled = not found
        row.scale_y = 1.4
        row.operator("santos.predict", icon='PLAY')
        row = layout.row(align=True)
        row.prop(st, "live", toggle=True, icon='REC' if st.live else 'PLAY_SOUND')
        if st.live:
            from .live import ensure_timer
            ensure_timer()
            state = {'UP_TO_DATE': ('CHECKMARK', "up to date"), 'WAITING': ('TIME', "waiting"),
                     'SOLVING': ('SORTTIME', "solving"), 'FAILED': ('ERROR', "failed")}.get(st.live_state,
                                                                                      ('BLANK1', ""))
            row.label(text=state[1], icon=state[0])
            if st.live_message:
                for line in _wrap(st.live_message, 48):
                    layout.label(text=line)
        if st.last_error:
            box = layout.box()
            box.label(text="Last prediction failed:", icon='CANCEL')
            for line in _wrap(st.last_error, 48):
                box.label(text=line)


class SANTOS_PT_body(_RigPanel, bpy.types.Panel):
    bl_label = "Body"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        st = santos_armature(context).santos
        layout.label(text=f"Built for: {st.body_name or 'the Santos rig (man, 1.75 m, 75 kg)'}", icon='ARMATURE_DATA')
        layout.prop(st, "body_display", expand=True)
        layout.prop(st, "body_kind", text="")
        if st.body_kind != 'RIG':
            row = layout.row()
            row.prop(st, "body_sex", expand=True)
            col = layout.column(align=True)
            if st.body_kind == 'PERCENTILE':
                col.prop(st, "body_percentile")
            else:
                col.prop(st, "body_stature")
                col.prop(st, "body_mass")
        layout.operator("santos.set_body", icon='FILE_REFRESH')


class SANTOS_PT_task(_RigPanel, bpy.types.Panel):
    bl_label = "Task"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        st = santos_armature(context).santos
        col = layout.column(align=True)
        col.prop(st, "duration")
        col.prop(st, "time_step")
        layout.label(text="Hand targets (empty, time):")
        row = layout.row()
        row.template_list("SANTOS_UL_targets", "", st, "targets", st, "active_target", rows=3)
        side = row.column(align=True)
        side.operator("santos.add_target", icon='ADD', text="")
        side.operator("santos.remove_target", icon='REMOVE', text="")
        layout.prop(st, "path_curve")
        if st.path_curve is not None:
            row = layout.row(align=True)
            row.prop(st, "path_start", text="From")
            row.prop(st, "path_end", text="To")
            layout.prop(st, "path_pace", expand=True)
            layout.prop(st, "path_tolerance", text="Tolerance")
        layout.label(text="Hand load:")
        layout.prop(st, "mass")
        layout.prop(st, "force_arrow")
        if st.force_arrow is not None:
            layout.prop(st, "force_magnitude", text="Force (N)")
        layout.prop(st, "force", text="Force (N, world)")
        layout.prop(st, "moment", text="Moment (N m, world)")
        layout.prop(st, "objective")


class SANTOS_PT_options(_RigPanel, bpy.types.Panel):
    bl_label = "Solver Options"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context: bpy.types.Context) -> None:
        st = santos_armature(context).santos
        col = self.layout.column()
        col.prop(st, "control_points_auto")
        row = col.row()
        row.active = not st.control_points_auto
        row.prop(st, "control_points")
        for name in ("tolerance", "rest_to_rest", "multistart", "max_iterations"):
            col.prop(st, name)


class SANTOS_PT_result(_Panel, bpy.types.Panel):
    bl_label = "Result"
    bl_parent_id = "SANTOS_PT_main"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        ob = santos_armature(context)
        return ob is not None and ob.santos.result_text is not None

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        st = santos_armature(context).santos
        col = layout.column(align=True)
        col.label(text=f"Metabolic energy: {st.total_J:.1f} J")
        col.label(text=f"Solver: {st.status}, {st.iterations} iterations, {st.wall_time:.1f} s")
        col.label(text=f"{st.control_points_used} control points per joint")
        if st.has_ergonomics:
            box = layout.box()
            box.label(text=f"RULA maximum {st.rula_max}, action level {st.rula_action_level}")
            box.label(text=f"L5/S1 peak {st.l5s1_peak_N:.0f} N ({st.l5s1_band})",
                      icon='ERROR' if st.l5s1_band != "ok" else 'CHECKMARK')
            box.label(text="Minimum % capable:")
            col = box.column(align=True)
            for c in st.capable:
                row = col.row()
                row.label(text=c.joint, icon=BAND_ICONS.get(c.band, 'DOT'))
                row.label(text=f"{c.percent:.1f} % ({c.band})")
        layout.label(text="Peak torque, % of the joint's limit:")
        col = layout.column(align=True)
        for p in st.peaks:
            row = col.row()
            row.label(text=p.joint.replace("_", " "))
            row.label(text=f"{100 * p.ratio:.0f} % at {p.time:.2f} s")
        layout.operator("santos.load_result", icon='FILE_FOLDER')


class SANTOS_PT_heat(_RigPanel, bpy.types.Panel):
    bl_label = "Torque Heat Map"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        st = santos_armature(context).santos
        layout.prop(st, "show_heat")
        row = layout.row()
        row.enabled = st.has_ergonomics
        row.prop(st, "heat_source", expand=True)
        mat = bpy.data.materials.get(MATERIAL)
        ramp = None if mat is None or mat.node_tree is None else next(
            (n for n in mat.node_tree.nodes if n.type == 'VALTORGB'), None)
        if ramp is not None:
            layout.template_color_ramp(ramp, "color_ramp", expand=False)
        row = layout.row()
        row.label(text="0 %")
        row.alignment = 'EXPAND'
        row.label(text="|torque| / limit (viridis)" if st.heat_source == 'TORQUE' else "not capable (viridis)")
        row.label(text="100 %")


def _wrap(text: str, width: int) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if cur and len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    return lines + ([cur] if cur else [])


_classes = (SANTOS_UL_targets, SANTOS_PT_main, SANTOS_PT_body, SANTOS_PT_task, SANTOS_PT_options, SANTOS_PT_result, SANTOS_PT_heat)
register, unregister = bpy.utils.register_classes_factory(_classes)
