# SPDX-License-Identifier: GPL-3.0-or-later
"""The task settings and the result summary, on the armature object (`armature_object.santos`, saved with the
.blend), and the transient progress of a running prediction on the window manager (not saved).

Units: SI in the properties (s, kg, N, N m, m); Blender shows lengths in the scene's units and angles in degrees.
"""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)


BODY_KINDS = [
    ('RIG', "Santos rig", "The rig file as it is (the bundled Santos: a 50th-percentile man, 1.75 m, 75 kg)"),
    ('PERCENTILE', "Sex and percentile", "A body of the family at a stature and mass percentile of its sex"),
    ('SIZE', "Sex, stature and mass", "A body of the family of a given stature and mass"),
]


BODY_DISPLAYS = [
    ('HUMAN', "Human", "MakeHuman's CC0 body, shaped to the body and skinned to the bones"),
    ('SIMPLE', "Simple", "One capsule per segment: fast, for old machines"),
]


PATH_PACES = [          # the task file's path "pace" (docs/formats.md)
    ('GIVEN', "Given pace", "Constant speed along the curve from its start to its end time"),
    ('FREE', "Free pace", "Along the curve at the pace the prediction chooses, segment by segment (the curve thinned "
                          "to its straight runs within a quarter of the tolerance): faster to solve"),
]


def _display_changed(self: "SANTOS_PG_task", context: bpy.types.Context) -> None:
    ob = self.id_data
    if ob is None or not self.is_rig or ob.santos.get("body_display_built") == self.body_display:
        return
    from .build import build_body
    build_body(context, ob, display=self.body_display)


def _is_empty(_self: bpy.types.PropertyGroup, ob: bpy.types.Object) -> bool:
    return ob.type == 'EMPTY'


def _is_curve(_self: bpy.types.PropertyGroup, ob: bpy.types.Object) -> bool:
    return ob.type == 'CURVE'


def _heat_toggled(self: "SANTOS_PG_task", context: bpy.types.Context) -> None:
    from .keying import show_heat
    show_heat(self.id_data, self.show_heat)


class SANTOS_PG_target(bpy.types.PropertyGroup):
    """A hand target: an empty the grip point must reach at a time."""

    object: PointerProperty(name="Target", type=bpy.types.Object, poll=_is_empty,
                            description="Empty whose location the grip point reaches")
    time: FloatProperty(name="Time", unit='TIME_ABSOLUTE', min=0.0, default=0.0, precision=2,
                        description="When the grip point reaches the target (s from the start of the motion)")


class SANTOS_PG_peak(bpy.types.PropertyGroup):
    """One joint's peak torque as a fraction of its limit (the result summary)."""

    joint: StringProperty(name="Joint")
    ratio: FloatProperty(name="Peak torque", subtype='FACTOR')
    time: FloatProperty(name="At", unit='TIME_ABSOLUTE')


class SANTOS_PG_capable(bpy.types.PropertyGroup):
    """One joint's minimum strength percent capable over the motion, with its 3DSSPP band."""

    joint: StringProperty(name="Joint")
    percent: FloatProperty(name="Percent capable", subtype='PERCENTAGE', min=0.0, max=100.0)
    band: StringProperty(name="Band", description="green (>= design limit), yellow (>= upper limit) or red")


def _live_toggled(self: "SANTOS_PG_task", context: bpy.types.Context) -> None:
    from .live import toggled
    toggled(self.id_data)


LIVE_STATES = [
    ('OFF', "Off", "Live mode is off"),
    ('UP_TO_DATE', "Up to date", "The keyed motion is the prediction of the current set-up"),
    ('WAITING', "Waiting", "A change was made; the re-prediction starts when it settles"),
    ('SOLVING', "Solving", "Re-predicting (a coarse preview and a full-grid draft are keyed first)"),
    ('FAILED', "Failed", "The set-up cannot be predicted (see the message); the last good motion stays keyed"),
]


def _heat_source_changed(self: "SANTOS_PG_task", context: bpy.types.Context) -> None:
    from .keying import switch_heat_source
    switch_heat_source(self.id_data)


class SANTOS_PG_task(bpy.types.PropertyGroup):
    """A Santos armature's task and its last result."""

    is_rig: BoolProperty(name="Santos rig", default=False, options={'HIDDEN'})
    rig_id: StringProperty(name="Rig id", options={'HIDDEN'},
                           description="Identifies the rig while a prediction runs, whatever it is renamed to")
    rig_file: StringProperty(name="Rig file", subtype='FILE_PATH', description="Model the armature was built from")
    # ---- the body (a body of the family, solver/bodies; 'RIG': the rig file as it is) -------------------
    body_kind: EnumProperty(name="Body", default='RIG', items=BODY_KINDS,
                            description="Which body the rig has; Apply Body rebuilds it")
    body_sex: EnumProperty(name="Sex", default='female', items=[('female', "Female", ""), ('male', "Male", "")])
    body_percentile: FloatProperty(name="Percentile", min=1.0, max=99.0, default=50.0, precision=0,
                                   description="Stature and mass percentile of the sex (5, 50, 95: NHANES presets)")
    body_stature: FloatProperty(name="Stature", unit='LENGTH', min=1.2, max=2.2, default=1.75, precision=3)
    body_mass: FloatProperty(name="Mass", unit='MASS', min=30.0, max=200.0, default=75.0, precision=1)
    body_display: EnumProperty(name="Display", default='HUMAN', items=BODY_DISPLAYS, update=_display_changed,
                               description="How the body is drawn")
    body_name: StringProperty(name="Built body", description="The body the armature was built for")
    body_spec: StringProperty(options={'HIDDEN'}, description="The built body as the task file gives it (JSON)")
    task_name: StringProperty(name="Task", default="task", description="Name of the task and its action")
    targets: CollectionProperty(type=SANTOS_PG_target)
    active_target: IntProperty(default=0)
    path_curve: PointerProperty(name="Path", type=bpy.types.Object, poll=_is_curve,
                                description="Optional curve the grip follows between the path's start and end")
    path_pace: EnumProperty(name="Pace", default='GIVEN', items=PATH_PACES,
                            description="How fast the grip moves along the path")
    path_tolerance: FloatProperty(name="Path tolerance", unit='LENGTH', min=1e-4, max=0.05, default=0.005,
                                  precision=4, description="How close the grip must follow the path")
    path_start: FloatProperty(name="Path start", unit='TIME_ABSOLUTE', min=0.0, default=0.0)
    path_end: FloatProperty(name="Path end", unit='TIME_ABSOLUTE', min=0.0, default=2.0)
    duration: FloatProperty(name="Duration", unit='TIME_ABSOLUTE', min=0.0, default=2.0, precision=2)
    time_step: FloatProperty(name="Output step", unit='TIME_ABSOLUTE', min=0.001, default=0.04, precision=3,
                             description="Time between output samples; every constraint holds at each sample")
    mass: FloatProperty(name="Held mass", unit='MASS', min=0.0, default=0.0, description="Mass held in the hand (kg)")
    force: FloatVectorProperty(name="Force", size=3, default=(0.0, 0.0, 0.0),
                               description="Constant force on the hand, world axes (N)")
    force_arrow: PointerProperty(name="Direction", type=bpy.types.Object, poll=_is_empty,
                                 description="Optional empty whose Z axis gives the force's direction")
    force_magnitude: FloatProperty(name="Magnitude", min=0.0, default=0.0,
                                   description="Force along the direction empty's Z axis (N)")
    moment: FloatVectorProperty(name="Moment", size=3, default=(0.0, 0.0, 0.0),
                                description="Constant moment on the hand, world axes (N m)")
    objective: EnumProperty(name="Objective", default='metabolic', items=[
        ('metabolic', "Metabolic energy", "Minimise the metabolic energy of the motion (Kim et al. 2006)"),
        ('effort', "Effort", "Minimise the integral of the squared torques as fractions of their limits"),
    ])
    show_options: BoolProperty(name="Solver options", default=False)
    control_points_auto: BoolProperty(
        name="Automatic control points", default=True,
        description="8 control points, or more where a path at the given pace needs them to be followed within "
                    "its tolerance (the solver chooses)")
    control_points: IntProperty(name="Control points", min=4, max=40, default=8,
                                description="B-spline control points per joint")
    tolerance: FloatProperty(name="Hand tolerance", unit='LENGTH', min=1e-5, max=0.05, default=0.001, precision=4,
                             description="How close the grip point must get to each target")
    rest_to_rest: BoolProperty(name="Rest to rest", default=True, description="Start and end at rest")
    multistart: IntProperty(name="Starts", min=1, max=20, default=1,
                            description="Solve from this many perturbed starts and keep the best")
    max_iterations: IntProperty(name="Iteration limit", min=10, max=100000, default=3000)

    # ---- result summary (filled by apply_result) -------------------------------------------------------
    result_text: PointerProperty(name="Result", type=bpy.types.Text,
                                 description="The solver's result file, stored in the .blend")
    total_J: FloatProperty(name="Metabolic energy", description="Total metabolic energy of the motion (J)")
    status: StringProperty(name="Status")
    wall_time: FloatProperty(name="Solve time", unit='TIME_ABSOLUTE')
    iterations: IntProperty(name="Iterations")
    control_points_used: IntProperty(name="Control points used",
                                     description="The B-spline control points per joint of the last prediction")
    peaks: CollectionProperty(type=SANTOS_PG_peak)
    show_heat: BoolProperty(name="Torque heat map", default=True, update=_heat_toggled,
                            description="Colour bones and body by torque as a fraction of the joint's limit")
    heat_source: EnumProperty(name="Colour by", default='TORQUE', update=_heat_source_changed, items=[
        ('TORQUE', "Torque / limit", "Worst |torque| as a fraction of the joint's limit"),
        ('CAPABLE', "Percent capable", "Share of the population not strong enough: (100 - percent capable) / 100"),
    ])
    has_ergonomics: BoolProperty(default=False)
    capable: CollectionProperty(type=SANTOS_PG_capable)
    rula_max: IntProperty(name="RULA maximum")
    rula_action_level: IntProperty(name="RULA action level")
    l5s1_peak_N: FloatProperty(name="L5/S1 compression peak", description="Peak L5/S1 compression (N)")
    l5s1_band: StringProperty(name="L5/S1 band")
    last_error: StringProperty(name="Last error")
    # ---- Live mode (live.py) ----------------------------------------------------------------------------
    live: BoolProperty(name="Live", default=False, update=_live_toggled,
                       description="Re-predict automatically after every change to the task (targets, path, "
                                   "load, timing), warm from the last result: a coarse preview first, then a "
                                   "full-grid draft, then the full motion")
    live_state: EnumProperty(name="Live state", items=LIVE_STATES, default='OFF')
    live_message: StringProperty(name="Live message")


_classes = (SANTOS_PG_target, SANTOS_PG_peak, SANTOS_PG_capable, SANTOS_PG_task)
_register, _unregister = bpy.utils.register_classes_factory(_classes)


def register() -> None:
    _register()
    bpy.types.Object.santos = PointerProperty(type=SANTOS_PG_task)
    wm = bpy.types.WindowManager
    wm.santos_progress = FloatProperty(subtype='FACTOR', min=0.0, max=1.0, options={'SKIP_SAVE'})
    wm.santos_message = StringProperty(options={'SKIP_SAVE'})
    wm.santos_running = BoolProperty(default=False, options={'SKIP_SAVE'})


def unregister() -> None:
    wm = bpy.types.WindowManager
    for name in ("santos_running", "santos_message", "santos_progress"):
        delattr(wm, name)
    del bpy.types.Object.santos
    _unregister()
