# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: add the rig, edit targets, predict (out of process; modal in the UI, blocking in background mode and
for scripts), cancel, load a result file."""
from __future__ import annotations

import json
import tempfile
import uuid
from pathlib import Path

import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty, StringProperty
from mathutils import Vector

from . import job as jobs
from . import service
from .build import build_rig
from .keying import ResultMismatch, apply_result, rigmap_of
from .bodyrig import Body, BodyError, rig_file_for
from .props import BODY_DISPLAYS, BODY_KINDS
from .rigmap import RigMapError, from_blender
from .taskfile import Target, TaskSettings, build_task, problems

ADDON_ID = __package__.rpartition(".")[0]       # the extension's root package (bl_ext.<repo>.santos_ergonomics)


def user_folder(sub: str) -> Path:
    """A folder for files the add-on writes: the extension's user folder, or a temporary one outside it."""
    try:
        return Path(bpy.utils.extension_path_user(ADDON_ID, path=sub, create=True))
    except (ValueError, TypeError):
        p = Path(tempfile.gettempdir()) / "santos_ergonomics" / sub
        p.mkdir(parents=True, exist_ok=True)
        return p


def santos_armature(context: bpy.types.Context) -> bpy.types.Object | None:
    ob = context.active_object
    return ob if ob is not None and ob.type == 'ARMATURE' and ob.santos.is_rig else None


def _root(ob: bpy.types.Object, world: Vector) -> np.ndarray:
    """A world-space point (Blender) in the solver's root frame (m), through the armature's transform."""
    return from_blender(np.array(ob.matrix_world.inverted() @ world))


def _root_vector(ob: bpy.types.Object, world: Vector) -> np.ndarray:
    """A world-space direction in the solver's root frame (rotation of the armature only)."""
    return from_blender(np.array(ob.matrix_world.to_3x3().normalized().inverted() @ world))


def task_settings(ob: bpy.types.Object, depsgraph: bpy.types.Depsgraph | None = None) -> TaskSettings:
    """The armature's task as plain values in the solver's frame."""
    st = ob.santos
    targets = []
    for i, t in enumerate(st.targets):
        label = t.object.name if t.object is not None else f"#{i + 1}"
        pos = _root(ob, t.object.matrix_world.translation) if t.object is not None else None
        targets.append(Target(label, round(t.time, 6), pos))      # Blender floats are 32-bit
    path_points = None
    if st.path_curve is not None:
        curve = st.path_curve
        if depsgraph is not None:
            curve = curve.evaluated_get(depsgraph)
        me = curve.to_mesh()
        try:
            pts = [curve.matrix_world @ v.co for v in me.vertices]
            order = _polyline_order(me)
            path_points = np.array([_root(ob, pts[i]) for i in order]) if order else np.zeros((0, 3))
        finally:
            curve.to_mesh_clear()
    force = np.array(st.force, float)
    if st.force_arrow is not None and st.force_magnitude > 0:
        direction = st.force_arrow.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))
        force = force + st.force_magnitude * _root_vector(ob, direction.normalized())
    else:
        force = _root_vector(ob, Vector(force)) if np.any(force) else force
    moment = np.array(st.moment, float)
    moment = _root_vector(ob, Vector(moment)) if np.any(moment) else moment
    return TaskSettings(
        name=st.task_name or "task", duration=round(st.duration, 6), time_step=round(st.time_step, 6),
        targets=targets,
        path_points=path_points, path_times=(round(st.path_start, 6), round(st.path_end, 6)),
        path_pace=st.path_pace.lower(), path_tolerance=round(st.path_tolerance, 9), mass=st.mass, force=force,
        moment=moment, objective=st.objective,
        control_points="auto" if st.control_points_auto else st.control_points, tolerance=round(st.tolerance, 9),
        rest_to_rest=st.rest_to_rest, multistart=st.multistart, max_iterations=st.max_iterations,
        rig=None if st.body_name else st.rig_file or None, body=built_body(ob))


def _polyline_order(me: bpy.types.Mesh) -> list[int]:
    """Vertex indices of a curve's mesh in order along its edges (one open polyline)."""
    if not me.edges:
        return list(range(len(me.vertices)))
    nbr: dict[int, list[int]] = {}
    for e in me.edges:
        a, b = e.vertices
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    start = next((v for v, n in nbr.items() if len(n) == 1), next(iter(nbr)))
    order, prev = [start], None
    while True:
        nxt = [v for v in nbr[order[-1]] if v != prev and v not in order[-2:]]
        if not nxt or nxt[0] == start:
            break
        prev = order[-1]
        order.append(nxt[0])
    return order


def built_body(ob: bpy.types.Object) -> dict | None:
    """The task-file form of the body the armature was built for (None for a plain rig file)."""
    return json.loads(ob.santos.body_spec) if ob.santos.body_spec else None


def rig_by_id(rig_id: str) -> bpy.types.Object | None:
    """The Santos armature with this rig id (it may have been renamed since), or None if it is gone."""
    return next((o for o in bpy.data.objects if o.type == 'ARMATURE' and o.santos.is_rig and o.santos.rig_id == rig_id),
                None)


def ensure_rig_id(ob: bpy.types.Object) -> str:
    """The armature's rig id, made (or made unique, for a duplicated rig) if needed."""
    st = ob.santos
    if not st.rig_id or any(o is not ob and o.type == 'ARMATURE' and o.santos.rig_id == st.rig_id
                            for o in bpy.data.objects):
        st.rig_id = uuid.uuid4().hex
    return st.rig_id


def solver_service() -> service.Service:
    """This Blender session's solver process (santos_addon/service.py), with Blender's Python."""
    return service.session(python_args=tuple(bpy.app.python_args), log_dir=user_folder("service"))


def start_prediction(context: bpy.types.Context, ob: bpy.types.Object, warm_start: service.Request | None = None,
                     preview: bool = False) -> tuple[service.Request, str]:
    """Send the armature's task to the session's solver; returns the request and the rig id it runs for.
    Raises ValueError with the set-up's problems in plain words (service.ServiceError if no solver starts)."""
    found = task_problems(ob, context)
    if found:
        raise ValueError(" ".join(found))
    task = build_task(task_settings(ob, context.evaluated_depsgraph_get()))
    key = ensure_rig_id(ob)
    if (running := jobs.ACTIVE.pop(key, None)) is not None:
        running.cancel()
    job = solver_service().solve(task, warm_start=warm_start, preview=preview)
    jobs.ACTIVE[key] = job
    ob.santos.last_error = ""
    return job, key


def finish_prediction(context: bpy.types.Context, job: service.Request, key: str) -> tuple[bool, str]:
    """Key a finished request's result onto its armature (found by rig id, so a rename during the solve is
    harmless). Returns (success, message); a failed or cancelled request, or a rig deleted meanwhile, changes
    nothing."""
    if jobs.ACTIVE.get(key) is job:
        jobs.ACTIVE.pop(key)
    ob = rig_by_id(key)
    if job.cancelled or job.poll() != 0:
        why = job.failure()
        if ob is not None:
            ob.santos.last_error = why
        return False, why
    if ob is None:
        return False, "the Santos armature was deleted during the prediction; its result was not keyed"
    try:
        apply_result(ob, job.result(), context.scene)
    except (ResultMismatch, OSError, ValueError) as e:
        ob.santos.last_error = str(e)
        return False, str(e)
    st = ob.santos
    return True, f"{st.total_J:.1f} J, {st.status}, {st.wall_time:.1f} s"


def task_problems(ob: bpy.types.Object, context: bpy.types.Context) -> list[str]:
    try:
        rm = rigmap_of(ob)
    except RigMapError as e:
        return [f"The rig file cannot be read: {e}"]
    return problems(task_settings(ob, context.evaluated_depsgraph_get()), rm.reach_bound())


# ---------------------------------------------------------------------------------------------------------

def body_of(kind: str, sex: str, percentile: float, stature: float, mass: float) -> Body | None:
    """The body of the family these settings name (None for 'RIG'); raises BodyError with the valid range."""
    if kind == 'RIG':
        return None
    if kind == 'PERCENTILE':
        return Body.make(sex, percentile=round(percentile, 3))
    return Body.make(sex, stature=round(stature, 4), mass=round(mass, 3))


def build_body_rig(context: bpy.types.Context, body: Body | None, rig_file: str | None = None,
                   name: str = "Santos", display: str = 'HUMAN') -> bpy.types.Object:
    """A new Santos armature for `body` (its rig file written into the add-on's user folder), or from `rig_file`
    (default: the bundled rig) when body is None; its body settings filled in."""
    path = rig_file_for(body, user_folder("bodies")) if body is not None else rig_file
    ob = build_rig(context, path, name=name, display=display)
    st = ob.santos
    st.body_name = body.name if body is not None else ""
    st.body_spec = json.dumps(body.spec()) if body is not None else ""
    if body is not None:
        st.body_kind = 'PERCENTILE' if body.percentile is not None else 'SIZE'
        st.body_sex = body.sex
        if body.percentile is not None:
            st.body_percentile = body.percentile
        st.body_stature, st.body_mass = body.stature, body.mass
    return ob


def _copy_settings(src: bpy.types.PropertyGroup, dst: bpy.types.PropertyGroup, skip: set[str]) -> None:
    """Copy every editable property of one property group to another (collections item by item)."""
    for prop in src.bl_rna.properties:
        key = prop.identifier
        if key in skip or key == "rna_type" or prop.is_readonly and prop.type != 'COLLECTION':
            continue
        if prop.type == 'COLLECTION':
            target = getattr(dst, key)
            target.clear()
            for item in getattr(src, key):
                _copy_settings(item, target.add(), set())
        else:
            setattr(dst, key, getattr(src, key))


RESULT_FIELDS = {"result_text", "total_J", "status", "wall_time", "iterations", "control_points_used", "peaks",
                 "has_ergonomics", "capable", "rula_max", "rula_action_level", "l5s1_peak_N", "l5s1_band", "last_error"}


def rebuild_for_body(context: bpy.types.Context, ob: bpy.types.Object, body: Body | None) -> bpy.types.Object:
    """Rebuild the armature `ob` and its body meshes for `body` (None: the bundled rig), in place: same name,
    transform and rig id, its targets, path, loads and settings kept; its result, which was another body's, not."""
    name, matrix = ob.name, ob.matrix_world.copy()
    context.scene.cursor.location = matrix.translation
    new = build_body_rig(context, body, name=name + " (rebuilt)", display=ob.santos.body_display)
    _copy_settings(ob.santos, new.santos, RESULT_FIELDS | {"is_rig", "rig_file", "body_name", "body_spec", "body_kind",
                                                           "body_display",
                                                           "body_sex", "body_percentile", "body_stature", "body_mass"})
    new.matrix_world = matrix
    for child in [c for c in bpy.data.objects if c.parent == ob]:
        bpy.data.objects.remove(child)
    bpy.data.objects.remove(ob)
    new.name = name
    context.view_layer.objects.active = new
    new.select_set(True)
    return new


class SANTOS_OT_add_rig(bpy.types.Operator):
    """Add the Santos digital human (21 DOF, waist to right hand) at the 3D cursor, as the bundled rig or as a body
    of the family (a sex and a percentile, or a stature and mass)"""

    bl_idname = "santos.add_rig"
    bl_label = "Santos Rig"
    bl_options = {'REGISTER', 'UNDO'}

    rig_file: StringProperty(name="Rig file", subtype='FILE_PATH', default="",
                             description="A santos-rig/1 file (empty: the bundled Santos)")
    body: EnumProperty(name="Body", default='RIG', items=BODY_KINDS)
    sex: EnumProperty(name="Sex", default='female', items=[('female', "Female", ""), ('male', "Male", "")])
    percentile: FloatProperty(name="Percentile", min=1.0, max=99.0, default=50.0, precision=0)
    stature: FloatProperty(name="Stature", unit='LENGTH', min=1.2, max=2.2, default=1.75, precision=3)
    mass: FloatProperty(name="Mass", unit='MASS', min=30.0, max=200.0, default=75.0, precision=1)
    display: EnumProperty(name="Display", default='HUMAN', items=BODY_DISPLAYS)

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            body = body_of(self.body, self.sex, self.percentile, self.stature, self.mass)
            build_body_rig(context, body, self.rig_file or None, display=self.display)
        except (RigMapError, BodyError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class SANTOS_OT_set_body(bpy.types.Operator):
    """Rebuild the selected Santos rig for the body set in the panel, keeping its targets, loads and settings"""

    bl_idname = "santos.set_body"
    bl_label = "Apply Body"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return santos_armature(context) is not None and not context.window_manager.santos_running

    def execute(self, context: bpy.types.Context) -> set[str]:
        ob = santos_armature(context)
        st = ob.santos
        try:
            body = body_of(st.body_kind, st.body_sex, st.body_percentile, st.body_stature, st.body_mass)
            rebuild_for_body(context, ob, body)
        except (RigMapError, BodyError) as e:
            st.last_error = str(e)
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class SANTOS_OT_add_target(bpy.types.Operator):
    """Add a hand target: an empty at the current grip point (or at the last target) for you to move"""

    bl_idname = "santos.add_target"
    bl_label = "Add Target"
    bl_options = {'REGISTER', 'UNDO'}

    time: FloatProperty(name="Time", min=0.0, default=-1.0, description="Time in s (-1: after the last target)")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return santos_armature(context) is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        ob = santos_armature(context)
        st = ob.santos
        rm = rigmap_of(ob)
        t = self.time
        if t < 0:
            t = 0.0 if len(st.targets) == 0 else min(st.duration, max(x.time for x in st.targets) + 0.5 * st.duration)
        pb = ob.pose.bones[rm.grip_bone]
        grip = ob.matrix_world @ pb.matrix @ Vector(rm.grip_local)
        if len(st.targets) > 0 and st.targets[-1].object is not None:
            grip = st.targets[-1].object.matrix_world.translation + Vector((0.0, -0.1, 0.1))
        empty = bpy.data.objects.new(f"{ob.name} target {len(st.targets) + 1}", None)
        empty.empty_display_type = 'SPHERE'
        empty.empty_display_size = 0.03
        empty.location = grip
        context.collection.objects.link(empty)
        item = st.targets.add()
        item.object, item.time = empty, t
        st.active_target = len(st.targets) - 1
        return {'FINISHED'}


class SANTOS_OT_remove_target(bpy.types.Operator):
    """Remove the selected hand target (its empty stays in the scene)"""

    bl_idname = "santos.remove_target"
    bl_label = "Remove Target"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        ob = santos_armature(context)
        return ob is not None and len(ob.santos.targets) > 0

    def execute(self, context: bpy.types.Context) -> set[str]:
        st = santos_armature(context).santos
        st.targets.remove(st.active_target)
        st.active_target = max(0, min(st.active_target, len(st.targets) - 1))
        return {'FINISHED'}


class SANTOS_OT_predict(bpy.types.Operator):
    """Predict the energy-minimising motion for this task and key it onto the rig (Esc cancels)"""

    bl_idname = "santos.predict"
    bl_label = "Predict Motion"
    bl_options = {'REGISTER', 'UNDO'}

    _job: service.Request | None = None
    _timer = None
    _key = ""

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if santos_armature(context) is None:
            cls.poll_message_set("Select a Santos armature")
            return False
        if context.window_manager.santos_running:
            cls.poll_message_set("A prediction is running")
            return False
        return True

    def _start(self, context: bpy.types.Context) -> bool:
        ob = santos_armature(context)
        try:
            self._job, self._key = start_prediction(context, ob)
        except (ValueError, service.ServiceError) as e:
            ob.santos.last_error = str(e)
            self.report({'ERROR'}, str(e))
            return False
        wm = context.window_manager
        wm.santos_running, wm.santos_progress, wm.santos_message = True, 0.0, "starting the solver"
        return True

    def _finish(self, context: bpy.types.Context) -> set[str]:
        wm = context.window_manager
        wm.santos_running, wm.santos_progress, wm.santos_message = False, 0.0, ""
        ok, message = finish_prediction(context, self._job, self._key)
        if not ok:
            self.report({'WARNING'} if self._job.cancelled else {'ERROR'}, f"Santos: {message}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Santos: {message}")
        return {'FINISHED'}

    def execute(self, context: bpy.types.Context) -> set[str]:
        """Blocking: background mode, scripts and tests."""
        if not self._start(context):
            return {'CANCELLED'}
        self._job.wait()
        return self._finish(context)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        if not self._start(context):
            return {'CANCELLED'}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0.0, 1.0)
        return {'RUNNING_MODAL'}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if event.type == 'ESC' and event.value == 'PRESS':
            self._job.cancel()
        if event.type != 'TIMER' and not self._job.cancelled:
            return {'PASS_THROUGH'}
        rc = self._job.poll()
        wm = context.window_manager
        wm.santos_progress, wm.santos_message = self._job.fraction, self._job.message
        wm.progress_update(self._job.fraction)
        context.workspace.status_text_set(f"Santos: {self._job.message} (Esc to cancel)")
        for area in context.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
        if rc is None and not self._job.cancelled:
            return {'PASS_THROUGH'}
        self._cleanup(context)
        return self._finish(context)

    def cancel(self, context: bpy.types.Context) -> None:
        """Blender calls this when the window closes or a file loads during the solve."""
        if self._job is not None:
            self._job.cancel()
            jobs.ACTIVE.pop(self._key, None)
        context.window_manager.santos_running = False
        self._cleanup(context)

    def _cleanup(self, context: bpy.types.Context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


class SANTOS_OT_cancel(bpy.types.Operator):
    """Stop the running prediction; the rig stays as it was"""

    bl_idname = "santos.cancel"
    bl_label = "Cancel Prediction"

    def execute(self, context: bpy.types.Context) -> set[str]:
        if not jobs.ACTIVE:
            self.report({'INFO'}, "No prediction is running")
            return {'CANCELLED'}
        jobs.cancel_all()
        context.window_manager.santos_running = False
        return {'FINISHED'}


class SANTOS_OT_load_result(bpy.types.Operator):
    """Key a result file computed elsewhere (python -m solver predict) onto the selected Santos rig"""

    bl_idname = "santos.load_result"
    bl_label = "Load Result"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(subtype='FILE_PATH')
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return santos_armature(context) is not None

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            apply_result(santos_armature(context), self.filepath, context.scene)
        except ResultMismatch as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


def _add_menu(self: bpy.types.Menu, context: bpy.types.Context) -> None:
    self.layout.operator(SANTOS_OT_add_rig.bl_idname, icon='OUTLINER_OB_ARMATURE')


_classes = (SANTOS_OT_add_rig, SANTOS_OT_set_body, SANTOS_OT_add_target, SANTOS_OT_remove_target, SANTOS_OT_predict,
            SANTOS_OT_cancel, SANTOS_OT_load_result)
_register, _unregister = bpy.utils.register_classes_factory(_classes)


def register() -> None:
    _register()
    bpy.types.VIEW3D_MT_add.append(_add_menu)


def unregister() -> None:
    jobs.cancel_all()
    service.stop_session()
    bpy.types.VIEW3D_MT_add.remove(_add_menu)
    _unregister()
