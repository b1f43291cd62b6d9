# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender add-on with the real bpy module (Blender 4.5 as a Python module), installed from the built zip:
rig, task, out-of-process prediction, keyed motion, heat map, save and reload, cancel, failures, clean unregister.
"""
from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from mathutils import Vector  # noqa: E402

from solver import end_effector_position, joint_centres  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXT_MODULE = "bl_ext.user_default.santos_ergonomics"      # as in conftest.py

CURL = [(0.0, (0.40, -0.15, 0.30)), (2.0, (0.15, 0.40, 0.30))]      # the paper's curl, root frame (m)


def addon(santos, name: str):
    return sys.modules[f"{EXT_MODULE}.santos_addon.{name}"] if name else sys.modules[f"{EXT_MODULE}.santos_addon"]


def add_santos(santos, location=(0.3, -0.2, 0.1), yaw_deg: float = 30.0, display: str = 'HUMAN') -> bpy.types.Object:
    """A Santos rig at the cursor, turned about Z so the object transform matters."""
    bpy.context.scene.cursor.location = location
    assert bpy.ops.santos.add_rig(display=display) == {'FINISHED'}
    ob = bpy.context.active_object
    ob.rotation_euler = (0.0, 0.0, math.radians(yaw_deg))
    bpy.context.view_layer.update()
    return ob


def world(ob: bpy.types.Object, santos, p_root) -> Vector:
    to_blender = addon(santos, "rigmap").to_blender
    return ob.matrix_world @ Vector(to_blender(np.asarray(p_root, float)))


def set_targets(ob, santos, targets=CURL, mass=1.0, name="curl") -> list[bpy.types.Object]:
    st = ob.santos
    empties = []
    for i, (t, p) in enumerate(targets):
        e = bpy.data.objects.new(f"target {i}", None)
        bpy.context.collection.objects.link(e)
        e.location = world(ob, santos, p)
        item = st.targets.add()
        item.object, item.time = e, t
        empties.append(e)
    st.mass, st.task_name, st.duration, st.time_step = mass, name, 2.0, 0.04
    bpy.context.view_layer.update()
    return empties


def snapshot(ob) -> dict:
    """What a cancelled or failed prediction must leave untouched."""
    ad = ob.animation_data
    return {"action": ad.action.name if ad and ad.action else None,
            "actions": sorted(a.name for a in bpy.data.actions), "texts": sorted(t.name for t in bpy.data.texts),
            "total": ob.santos.total_J, "result": ob.santos.result_text.name if ob.santos.result_text else None,
            "pose": [tuple(pb.rotation_euler) for pb in ob.pose.bones], "frame_end": bpy.context.scene.frame_end}


# ---------------------------------------------------------------------------------------------------------
# Packaging
# ---------------------------------------------------------------------------------------------------------

def _blender_ext() -> tuple[str, str]:
    scripts = bpy.utils.system_resource('SCRIPTS')
    return (str(Path(scripts) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"),
            str(Path(scripts) / "modules" / "_bpy_internal" / "extensions" / "tags.py"))


def test_manifest_and_built_zip_validate(extension_zip):
    import subprocess
    cli, tags = _blender_ext()
    for target in (str(ROOT), str(extension_zip)):
        r = subprocess.run([sys.executable, cli, "validate", "--valid-tags", tags, target], capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stdout + r.stderr
    names = zipfile.ZipFile(extension_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "rigs/santos21.toml" in names
    assert any(n.startswith("wheels/casadi-") for n in names) and any(n.startswith("wheels/scipy-") for n in names)
    assert not any(n.startswith("wheels/numpy") for n in names)           # Blender brings numpy
    for bad in ("tests/", "docs/", "bench/", "tools/", ".git", "__pycache__", ".egg-info", "pyproject.toml",
                "solver/sweep/"):                                  # the Dask sweep does not run in Blender
        assert not any(bad in n for n in names), bad
    assert not any(w in n for n in names for w in ("dask", "distributed", "tqdm", "matplotlib"))


def test_unregister_leaves_nothing_behind(santos):
    import addon_utils
    assert hasattr(bpy.types.Object, "santos") and hasattr(bpy.types, "SANTOS_OT_predict")
    addon_utils.disable(EXT_MODULE, default_set=True)
    try:
        assert not hasattr(bpy.types.Object, "santos")
        for name in ("santos_progress", "santos_message", "santos_running"):
            assert not hasattr(bpy.types.WindowManager, name)
        assert not [c for c in dir(bpy.types) if c.startswith("SANTOS_")]
        assert not [f for f in bpy.types.VIEW3D_MT_add._dyn_ui_initialize() if "santos" in repr(f).lower()]
        assert not bpy.app.timers.is_registered(addon(santos, "live").tick)
        assert addon(santos, "service")._session is None          # the session's solver process was stopped
    finally:
        assert addon_utils.enable(EXT_MODULE, default_set=True) is not None
    assert hasattr(bpy.types, "SANTOS_OT_predict")


# ---------------------------------------------------------------------------------------------------------
# The rig
# ---------------------------------------------------------------------------------------------------------

def test_rig_maps_every_dof_to_one_channel_and_matches_solver_fk_at_rest(santos, scene, model):
    ob = add_santos(santos)
    rm = addon(santos, "keying").rigmap_of(ob)
    assert [c.joint for c in rm.channels] == list(model.joint_names)
    assert len({(c.bone, c.axis) for c in rm.channels}) == model.n_dof          # one channel each
    for b in rm.bones:
        pb = ob.pose.bones[b.name]
        assert pb.rotation_mode == b.rotation_mode
        assert [not pb.lock_rotation[a] for a in range(3)] == [a in {c.axis for c in b.channels} for a in range(3)]
    bodies = [c for c in ob.children if "santos_segment" in c]        # the human body: one skinned mesh
    assert len(bodies) == 1 and bodies[0].type == 'MESH' and bodies[0].modifiers[0].object == ob
    body = bodies[0]
    shown = [m.get("santos_bone") for m in body.data.materials]
    assert sorted(b for b in shown if b) == sorted(b.name for b in rm.bones)      # a heat material per bone, and skin
    assert sorted(vg.name for vg in body.vertex_groups) == sorted([b.name for b in rm.bones] + ["santos_static"])
    used = {body.data.materials[p.material_index].get("santos_bone") for p in body.data.polygons}
    assert used == set(shown)                                           # every bone shows on some faces
    ob.santos.body_display = 'SIMPLE'                                   # the capsules instead
    segs = [c for c in ob.children if "santos_segment" in c]
    assert len(segs) == len(rm.segments) and all(c.parent_type == 'BONE' and c.type == 'MESH' for c in segs)
    assert all(c.data.materials[0]["santos_bone"] == c.parent_bone for c in segs)
    ob.santos.body_display = 'HUMAN'
    assert len([c for c in ob.children if "santos_segment" in c]) == 1
    # a random posture set through the channels: bone heads and the grip equal the solver's FK
    assert _pose_matches_fk(ob, santos, model, rng_seed=3) < 1e-6


# ---------------------------------------------------------------------------------------------------------
# Predict, key, colour, save
# ---------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def predicted(santos, tmp_path_factory):
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    ob = add_santos(santos)
    empties = set_targets(ob, santos)
    assert bpy.ops.santos.predict() == {'FINISHED'}
    path = tmp_path_factory.mktemp("res") / "curl.json"          # for later tests, which start from a new scene
    path.write_text(ob.santos.result_text.as_string())
    return ob, empties, path


def test_prediction_keys_the_motion_on_every_sample(predicted, model):
    ob, _, _ = predicted
    scene = bpy.context.scene
    res = json.loads(ob.santos.result_text.as_string())
    assert res["solver"]["success"] and ob.santos.total_J == pytest.approx(res["metabolic"]["total_J"])
    assert ob.santos.control_points_used == res["solver"]["control_points"] == 8       # automatic: waypoints only
    action = ob.animation_data.action
    assert action.name == "curl"
    fps = scene.render.fps / scene.render.fps_base
    frames = scene.frame_start + np.asarray(res["times"]) * fps
    keyed = {round(k.co[0], 3) for fc in action_fcurves(ob) for k in fc.keyframe_points}
    assert keyed == {round(float(f), 3) for f in frames}
    assert scene.frame_end >= frames[-1] - 1e-6
    paths = {fc.data_path for fc in action_fcurves(ob)}
    assert 'pose.bones["forearm"]["tau_elbow_flexion"]' in paths and '["santos_metabolic_rate_W"]' in paths
    # the panel's summary: peak torque ratios worst first
    peaks = [p.ratio for p in ob.santos.peaks]
    assert len(peaks) == model.n_dof and peaks == sorted(peaks, reverse=True)


def action_fcurves(ob) -> list:
    action = ob.animation_data.action
    if hasattr(action, "layers") and action.layers:
        return list(action.layers[0].strips[0].channelbag(ob.animation_data.action_slot).fcurves)
    return list(action.fcurves)


def _set_frame(scene, frame: float) -> None:
    whole = math.floor(frame + 1e-9)
    scene.frame_set(whole, subframe=max(0.0, frame - whole))


def test_blender_fk_equals_solver_fk_at_every_keyed_frame(predicted, model, santos):
    ob, _, _ = predicted
    scene = bpy.context.scene
    res = json.loads(ob.santos.result_text.as_string())
    rm = addon(santos, "keying").rigmap_of(ob)
    frames = addon(santos, "keying").frames_for(scene, np.asarray(res["times"]))
    q_all = np.asarray(res["q"])
    worst = 0.0
    for f, q in zip(frames, q_all):
        _set_frame(scene, float(f))
        ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
        centres = joint_centres(model, q)[0]
        for c in rm.channels:
            head = ev.matrix_world @ ev.pose.bones[c.bone].matrix.translation
            worst = max(worst, (head - world(ob, santos, centres[c.index])).length)
        grip = ev.matrix_world @ ev.pose.bones[rm.grip_bone].matrix @ Vector(rm.grip_local)
        worst = max(worst, (grip - world(ob, santos, end_effector_position(model, q))).length)
    assert worst < 1e-3, f"largest Blender-vs-solver FK difference {1000 * worst:.3f} mm"


def test_hand_reaches_the_target_empties(predicted, santos):
    ob, empties, _ = predicted
    scene = bpy.context.scene
    rm = addon(santos, "keying").rigmap_of(ob)
    for e, (t, _) in zip(empties, CURL):
        _set_frame(scene, float(addon(santos, "keying").frames_for(scene, [t])[0]))
        ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
        grip = ev.matrix_world @ ev.pose.bones[rm.grip_bone].matrix @ Vector(rm.grip_local)
        assert (grip - e.matrix_world.translation).length < ob.santos.tolerance + 1e-5


def test_heat_map_colours_follow_the_torques(predicted, santos):
    ob, _, _ = predicted
    scene = bpy.context.scene
    res = json.loads(ob.santos.result_text.as_string())
    heat_rgb = addon(santos, "colormap").heat_rgb
    ratio = np.asarray(res["torque_ratio"])[:, res["joint_names"].index("elbow_flexion")]
    frames = addon(santos, "keying").frames_for(scene, np.asarray(res["times"]))
    lo, hi = int(np.argmin(ratio)), int(np.argmax(ratio))
    assert ratio[hi] > ratio[lo] + 0.05
    seen = {}
    body = next(c for c in ob.children if "santos_segment" in c)
    material = next(m for m in body.data.materials if m.get("santos_bone") == "forearm")
    srgb_to_linear = addon(santos, "colormap").srgb_to_linear
    for k in (lo, hi):
        _set_frame(scene, float(frames[k]))
        dg = bpy.context.evaluated_depsgraph_get()
        pb = ob.evaluated_get(dg).pose.bones["forearm"]
        colour = np.array(pb.color.custom.normal)
        bone_ratio = forearm_ratio(res, k)
        assert colour == pytest.approx(heat_rgb(bone_ratio), abs=2e-3)
        assert body.evaluated_get(dg)["santos_heat_forearm"] == pytest.approx(bone_ratio, abs=1e-5)
        # Workbench's Material colour: the bone's material, keyed in scene-linear colour
        assert np.array(material.diffuse_color)[:3] == pytest.approx(srgb_to_linear(heat_rgb(bone_ratio)), abs=3e-3)
        seen[k] = colour
    assert np.abs(seen[hi] - seen[lo]).max() > 0.05
    assert pb.color.palette == 'CUSTOM'
    ob.santos.show_heat = False
    assert all(p.color.palette == 'DEFAULT' for p in ob.pose.bones)
    assert bpy.data.materials["Santos heat map"].node_tree.nodes["Heat map on"].outputs[0].default_value == 0.0
    assert material.node_tree.nodes["Heat map on"].outputs[0].default_value == 0.0
    _set_frame(scene, float(frames[hi]))
    assert tuple(material.diffuse_color) == pytest.approx(addon(santos, "build").SKIN)     # plain skin in Workbench
    ob.santos.show_heat = True
    assert all(p.color.palette == 'CUSTOM' for p in ob.pose.bones)
    _set_frame(scene, float(frames[hi]))
    assert np.array(material.diffuse_color)[:3] == pytest.approx(srgb_to_linear(heat_rgb(forearm_ratio(res, hi))),
                                                                 abs=3e-3)


def forearm_ratio(res: dict, k: int) -> float:
    """The forearm bone's heat value at sample k: its worst torque ratio."""
    return max(np.asarray(res["torque_ratio"])[k, [res["joint_names"].index(j)
                                                   for j in ("elbow_flexion", "forearm_pronation")]])


def test_ergonomics_in_the_panel_keyed_and_as_heat_source(predicted, santos):
    """The result's ergonomics block: summary in Object.santos, RULA and L5/S1 keyed, percent capable per bone,
    and the heat map switching to percent capable."""
    ob, _, _ = predicted
    st = ob.santos
    res = json.loads(st.result_text.as_string())
    erg = res["ergonomics"]
    assert st.has_ergonomics and st.rula_max == erg["rula"]["max"] and st.l5s1_peak_N == pytest.approx(erg["l5s1"]["peak_N"])
    assert [c.joint for c in st.capable][0] == min(erg["percent_capable_by_joint"], key=lambda k: erg["percent_capable_by_joint"][k]["min"])
    paths = {fc.data_path for fc in action_fcurves(ob)}
    assert {'["santos_rula"]', '["santos_l5s1_compression_N"]', 'pose.bones["forearm"]["santos_percent_capable"]'} <= paths
    scene = bpy.context.scene
    frames = addon(santos, "keying").frames_for(scene, np.asarray(res["times"]))
    k = int(np.argmax(erg["l5s1"]["compression_N"]))
    _set_frame(scene, float(frames[k]))
    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    assert ev["santos_l5s1_compression_N"] == pytest.approx(erg["l5s1"]["compression_N"][k], rel=1e-5)
    heat_rgb = addon(santos, "colormap").heat_rgb
    pct = np.asarray(erg["percent_capable"])[k, [res["joint_names"].index(j) for j in ("elbow_flexion", "forearm_pronation")]]
    st.heat_source = 'CAPABLE'
    try:
        _set_frame(scene, float(frames[k]))
        pb = ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose.bones["forearm"]
        assert np.array(pb.color.custom.normal) == pytest.approx(heat_rgb((100 - pct.min()) / 100), abs=2e-3)
    finally:
        st.heat_source = 'TORQUE'
    _set_frame(scene, float(frames[k]))
    pb = ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose.bones["forearm"]
    ratio = np.asarray(res["torque_ratio"])[k, [res["joint_names"].index(j) for j in ("elbow_flexion", "forearm_pronation")]]
    assert np.array(pb.color.custom.normal) == pytest.approx(heat_rgb(ratio.max()), abs=2e-3)


def test_result_survives_save_and_reload(predicted, tmp_path):
    ob, _, _ = predicted
    name, total = ob.name, ob.santos.total_J
    path = tmp_path / "santos.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    try:
        back = bpy.data.objects[name]
        assert back.santos.is_rig and back.santos.total_J == pytest.approx(total)
        assert json.loads(back.santos.result_text.as_string())["metabolic"]["total_J"] == pytest.approx(total, rel=1e-6)
        assert back.animation_data.action.name == "curl" and len(back.santos.peaks) == 21
        assert len(back.santos.targets) == 2 and back.santos.targets[1].object is not None
    finally:
        bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)


# ---------------------------------------------------------------------------------------------------------
# Cancel, failures, bad set-ups
# ---------------------------------------------------------------------------------------------------------

def test_cancel_stops_the_solve_and_leaves_the_rig_unchanged(santos, scene):
    jobs = addon(santos, "job")
    ob = add_santos(santos)
    set_targets(ob, santos, targets=[(0.0, (0.60, 0.10, 0.30)), (2.0, (0.20, 0.10, 0.30))], mass=0.0, name="lever")
    ob.santos.force = (0.0, 0.0, 0.0)
    before = snapshot(ob)
    started: list = []

    def cancel_when_solving() -> None:              # what the Cancel button or Esc does, from outside the loop
        deadline = time.time() + 60
        while time.time() < deadline:
            job = next(iter(jobs.ACTIVE.values()), None)
            if job is not None and job.iteration > 0:
                started.append(job)
                jobs.cancel_all()
                return
            time.sleep(0.05)

    th = threading.Thread(target=cancel_when_solving)
    th.start()
    assert bpy.ops.santos.predict() == {'CANCELLED'}
    th.join()
    assert started, "the solver never reported an iteration"
    assert started[0].wait(timeout=60) == -1                 # the service answered: cancelled
    assert started[0].service.alive                           # and lives on for the next request
    assert snapshot(ob) == before
    assert ob.santos.last_error == "the prediction was cancelled"
    assert bpy.ops.santos.cancel() == {'CANCELLED'}          # nothing left to cancel


def test_renaming_the_armature_during_a_solve_keys_the_result_on_it(santos, scene):
    """A solve in flight follows its rig by id, not name: renamed meanwhile, the rig still gets the result; a
    duplicate of the rig gets an id of its own; a rig deleted meanwhile gives a plain error."""
    ops = addon(santos, "ops")
    ob = add_santos(santos)
    set_targets(ob, santos, targets=[(0.0, (0.30, 0.0, 0.30)), (1.0, (0.35, 0.25, 0.25))], name="renamed reach")
    ob.santos.duration, ob.santos.time_step, ob.santos.control_points = 1.0, 0.05, 6
    ob.santos.control_points_auto = False
    job, key = ops.start_prediction(bpy.context, ob)
    ob.name = "Santos renamed while solving"
    job.wait()
    ok, message = ops.finish_prediction(bpy.context, job, key)
    assert ok, message
    assert ob.santos.result_text is not None and ob.animation_data.action.name == "renamed reach"
    twin = ob.copy()
    bpy.context.collection.objects.link(twin)
    assert ops.ensure_rig_id(twin) != ops.ensure_rig_id(ob)
    job, key = ops.start_prediction(bpy.context, twin)
    bpy.data.objects.remove(twin)
    job.wait()
    ok, message = ops.finish_prediction(bpy.context, job, key)
    assert not ok and "deleted during the prediction" in message


def test_cancel_operator_stops_a_running_request(santos, scene):
    jobs, ops = addon(santos, "job"), addon(santos, "ops")
    task = json.loads((ROOT / "solver" / "examples" / "lever_pull_500N.json").read_text())
    req = ops.solver_service().solve(task)
    jobs.ACTIVE["test"] = req
    deadline = time.time() + 60
    while req.poll() is None and req.iteration == 0 and time.time() < deadline:
        time.sleep(0.05)
    assert bpy.ops.santos.cancel() == {'FINISHED'}
    assert req.wait(timeout=60) == -1 and not jobs.ACTIVE


def test_one_solver_process_per_session_restarted_after_it_dies(santos, scene):
    """Predictions share the session's solver process; killed, it is reported in plain words and the next
    prediction starts a new one; unregistering the add-on ends it."""
    import signal
    ops = addon(santos, "ops")
    ob = add_santos(santos)
    set_targets(ob, santos, targets=[(0.0, (0.30, 0.0, 0.30)), (1.0, (0.35, 0.25, 0.25))], name="reach")
    ob.santos.duration, ob.santos.time_step, ob.santos.control_points = 1.0, 0.05, 6
    ob.santos.control_points_auto = False
    assert bpy.ops.santos.predict() == {'FINISHED'}
    svc = ops.solver_service()
    pid, starts = svc.proc.pid, svc.starts
    assert bpy.ops.santos.predict() == {'FINISHED'}
    assert (svc.proc.pid, svc.starts) == (pid, starts)       # the same process answered both
    job, key = ops.start_prediction(bpy.context, ob)
    while job.poll() is None and job.iteration == 0:
        time.sleep(0.02)
    os.kill(pid, signal.SIGKILL)
    job.wait(timeout=30)
    ok, message = ops.finish_prediction(bpy.context, job, key)
    assert not ok and "solver process ended unexpectedly" in message and ob.santos.last_error == message
    assert bpy.ops.santos.predict() == {'FINISHED'}          # restarted
    assert svc.starts == starts + 1 and svc.proc.pid != pid and ob.santos.last_error == ""


def _tick_until(santos, ob, done, timeout: float = 300.0, step: float = 0.02) -> None:
    """Run Live mode's timer (what Blender's event loop does) until done() or the timeout."""
    live = addon(santos, "live")
    deadline = time.time() + timeout
    while time.time() < deadline:
        live.tick()
        if done():
            return
        time.sleep(step)
    raise AssertionError(f"Live mode stuck in {ob.santos.live_state}: {ob.santos.live_message}")


def _keyed_grip_at_end(ob, santos) -> Vector:
    scene = bpy.context.scene
    rm = addon(santos, "keying").rigmap_of(ob)
    _set_frame(scene, float(scene.frame_end))
    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return ev.matrix_world @ ev.pose.bones[rm.grip_bone].matrix @ Vector(rm.grip_local)


def test_live_mode_repredicts_when_a_target_moves(santos, scene):
    """Live on: the set-up is predicted; moving the end target re-predicts warm after the pause, a preview
    keyed first (the coarse one, then the full-grid draft, or only the newer of the two where both arrived
    between two timer steps), and the keyed hand reaches the moved empty. A second move during a solve supersedes it."""
    live = addon(santos, "live")
    ob = add_santos(santos)
    empties = set_targets(ob, santos, targets=[(0.0, (0.30, 0.0, 0.30)), (1.0, (0.35, 0.25, 0.25))], name="live")
    ob.santos.duration, ob.santos.time_step, ob.santos.control_points = 1.0, 0.05, 6
    ob.santos.control_points_auto = False
    ob.santos.live = True
    assert ob.santos.live_state == 'WAITING' and bpy.app.timers.is_registered(live.tick)
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'UP_TO_DATE')
    first = live.LIVE[ob.santos.rig_id].good
    assert (_keyed_grip_at_end(ob, santos) - empties[1].matrix_world.translation).length < ob.santos.tolerance + 1e-5

    empties[1].location.z += 0.03                              # the designer drags the target
    bpy.context.view_layer.update()
    lv = live.LIVE[ob.santos.rig_id]
    previews = lv.previews
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'SOLVING')
    assert lv.request is not None and lv.request is not first
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'UP_TO_DATE')
    assert previews + 1 <= lv.previews <= previews + 2          # a preview was keyed before the motion
    result = json.loads(ob.santos.result_text.as_string())
    assert "preview" not in result["solver"]
    assert result["solver"]["iterations_best_start"].keys() == {"coarse", "draft", "full"}
    assert (_keyed_grip_at_end(ob, santos) - empties[1].matrix_world.translation).length < ob.santos.tolerance + 1e-5

    empties[1].location.z += 0.03                              # a move, then another during its solve
    bpy.context.view_layer.update()
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'SOLVING')
    superseded = lv.request
    empties[1].location.x -= 0.03
    bpy.context.view_layer.update()
    _tick_until(santos, ob, lambda: lv.request is not superseded and lv.request is not None)
    assert superseded.wait(timeout=60) == -1                   # cancelled by the newer request
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'UP_TO_DATE')
    assert (_keyed_grip_at_end(ob, santos) - empties[1].matrix_world.translation).length < ob.santos.tolerance + 1e-5

    good = json.loads(ob.santos.result_text.as_string())
    empties[1].location.z -= 3.0                              # out of reach: failed, the last motion kept
    bpy.context.view_layer.update()
    _tick_until(santos, ob, lambda: ob.santos.live_state == 'FAILED')
    assert "reach" in ob.santos.live_message
    assert json.loads(ob.santos.result_text.as_string())["q"] == good["q"]
    ob.santos.live = False
    assert ob.santos.live_state == 'OFF' and ob.santos.rig_id not in live.LIVE
    assert live.tick() is None                                 # no rig is live: the timer stops


def test_unreachable_target_reports_the_solvers_message_and_changes_nothing(santos, scene):
    ob = add_santos(santos)
    set_targets(ob, santos, targets=[(0.0, (0.40, -0.15, 0.30)), (2.0, (0.0, -0.90, 0.30))])   # 0.31 m too low
    assert addon(santos, "ops").task_problems(ob, bpy.context) == []      # within the quick bound
    before = snapshot(ob)
    with pytest.raises(RuntimeError, match="out of reach by"):
        bpy.ops.santos.predict()
    assert "out of reach by" in ob.santos.last_error
    assert snapshot(ob) == before


def test_invalid_setups_are_reported_in_plain_words_before_solving(santos, scene):
    ops = addon(santos, "ops")
    ob = add_santos(santos)
    found = ops.task_problems(ob, bpy.context)
    assert any("Add a start and an end target" in m for m in found)
    set_targets(ob, santos, targets=[(0.0, (0.40, -0.15, 0.30)), (2.0, (2.0, 0.4, 0.3))])
    ob.santos.duration = 0.0
    found = ops.task_problems(ob, bpy.context)
    assert any("duration must be longer than 0 s" in m for m in found)
    ob.santos.duration = 2.0
    assert any("the hand reaches at most" in m for m in ops.task_problems(ob, bpy.context))
    before = snapshot(ob)
    with pytest.raises(RuntimeError, match="reaches at most"):
        bpy.ops.santos.predict()
    assert snapshot(ob) == before


def test_apply_result_refuses_a_result_of_another_shape(santos, scene, predicted_result_file):
    ob = add_santos(santos)
    before = snapshot(ob)
    apply_result = addon(santos, "").apply_result
    bad = json.loads(predicted_result_file.read_text())
    bad["q"] = bad["q"][:-1]
    with pytest.raises(ValueError, match="shape"):
        apply_result(ob, bad)
    with pytest.raises(ValueError, match="not found"):
        apply_result(ob, "/nonexistent/result.json")
    assert snapshot(ob) == before
    apply_result(ob, str(predicted_result_file))                  # a result computed elsewhere
    assert ob.animation_data.action is not None and ob.santos.total_J > 0


@pytest.fixture(scope="module")
def predicted_result_file(predicted) -> Path:
    return predicted[2]


def test_path_curve_and_force_direction_become_solver_inputs(santos, scene):
    """A curve path is sampled in order into root-frame points with constant-speed times (the pace the panel
    chose goes with it), and a force along a direction empty's Z axis arrives in the root frame, through the
    armature's own rotation."""
    ops, taskfile = addon(santos, "ops"), addon(santos, "taskfile")
    ob = add_santos(santos, yaw_deg=40.0)
    set_targets(ob, santos, targets=[(0.0, (0.40, -0.15, 0.30))])
    pts_root = [(0.40, -0.15, 0.30), (0.35, 0.05, 0.30), (0.25, 0.25, 0.30), (0.15, 0.40, 0.30)]
    cu = bpy.data.curves.new("path", 'CURVE')
    cu.dimensions = '3D'
    spline = cu.splines.new('POLY')
    spline.points.add(len(pts_root) - 1)
    for p, r in zip(spline.points, pts_root):
        p.co = (*world(ob, santos, r), 1.0)
    curve = bpy.data.objects.new("path", cu)
    bpy.context.collection.objects.link(curve)
    st = ob.santos
    st.path_curve, st.path_start, st.path_end = curve, 0.0, 2.0
    arrow = bpy.data.objects.new("pull", None)
    bpy.context.collection.objects.link(arrow)
    forward = ob.matrix_world.to_3x3() @ Vector(addon(santos, "rigmap").to_blender(np.array([1.0, 0.0, 0.0])))
    arrow.rotation_euler = Vector((0.0, 0.0, 1.0)).rotation_difference(forward).to_euler()
    st.force_arrow, st.force_magnitude = arrow, 50.0
    bpy.context.view_layer.update()
    s = ops.task_settings(ob, bpy.context.evaluated_depsgraph_get())
    assert np.allclose(s.path_points, pts_root, atol=1e-5)
    assert np.allclose(s.force, [50.0, 0.0, 0.0], atol=1e-4)
    assert ops.task_problems(ob, bpy.context) == []
    task = taskfile.build_task(s)
    assert task["path"]["times"][0] == 0.0 and task["path"]["times"][-1] == pytest.approx(2.0)
    assert np.all(np.diff(task["path"]["times"]) > 0)
    from solver import Task
    t = Task.from_dict(task)                  # the solver accepts it
    assert t.path is not None and len(t.loads) == 2 and t.path.pace == "given"
    st.path_pace = 'FREE'                     # the panel's pace reaches the task file
    free = taskfile.build_task(ops.task_settings(ob, bpy.context.evaluated_depsgraph_get()))
    assert Task.from_dict(free).path.pace == "free"
    # the control points: left to the solver by default (as many as the given pace needs), or the panel's count
    assert task["options"]["control_points"] == "auto" and t.options.control_points_auto
    # the path's own tolerance (5 mm by default), apart from the targets' (1 mm)
    assert task["path"]["tolerance"] == pytest.approx(0.005) and task["options"]["tolerance"] == pytest.approx(0.001)
    st.control_points_auto, st.control_points = False, 11
    fixed = taskfile.build_task(ops.task_settings(ob, bpy.context.evaluated_depsgraph_get()))
    assert fixed["options"]["control_points"] == 11 and Task.from_dict(fixed).options.control_points == 11


def test_unregister_removes_handlers_and_menus(santos):
    for handlers in (bpy.app.handlers.frame_change_post, bpy.app.handlers.load_post, bpy.app.handlers.depsgraph_update_post):
        assert not [h for h in handlers if "santos" in getattr(h, "__module__", "")]


def test_blender_loads_only_the_solvers_pure_modules(predicted, santos):
    """The add-on reads the solver's schema, rig reader and atomic write, never its maths: after a prediction,
    Blender's process holds no kinematics, dynamics, OCP or predictor module of the extension's solver."""
    loaded = {m.removeprefix(f"{EXT_MODULE}.solver.") for m in sys.modules if m.startswith(f"{EXT_MODULE}.solver.")}
    assert {"task", "model", "fileio"} <= loaded
    assert not loaded & {"kinematics", "dynamics", "predictor", "bind", "ocp", "ocp.nlp", "ergonomics", "ik"}, loaded


def test_batch_predicts_renders_and_reports_each_task(santos, tmp_path, capsys):
    """The batch implementation behind `blender --command santos predict` (here in the bpy module, rendering
    with Cycles): one good task rendered as stills with a contact sheet, one unreachable task reported, exit
    code 1, summary CSV."""
    import csv
    batch = addon(santos, "batch")
    bad = json.loads((ROOT / "solver" / "examples" / "biceps_curl_1kg.json").read_text())
    bad["name"] = "too_low"
    bad["waypoints"][1]["position"] = [0.0, -0.9, 0.3]
    (tmp_path / "too_low.json").write_text(json.dumps(bad))
    out = tmp_path / "out"
    code = batch.main(["predict", str(ROOT / "solver" / "examples" / "lever_pull_10N.json"),
                       str(tmp_path / "too_low.json"), "--out", str(out), "--render", "stills",
                       "--resolution", "320", "240", "--engine", "cycles"])    # Workbench: the real-Blender tier
    printed = capsys.readouterr().out
    assert code == 1
    assert "[1/2] lever_pull_10N.json" in printed and "[2/2] too_low.json" in printed and "out of reach by" in printed
    folder = out / "lever_pull_10N"
    assert json.loads((folder / "result.json").read_text())["solver"]["success"]
    assert (folder / "result.csv").exists() and len(list((folder / "frames").glob("key_*.png"))) == 5
    sheet = bpy.data.images.load(str(folder / "contact_sheet.png"))
    px = np.empty(sheet.size[0] * sheet.size[1] * 4, np.float32)
    sheet.pixels.foreach_get(px)
    assert sheet.size[0] > 3 * 320 and px.reshape(-1, 4)[:, :3].std() > 0.05          # tiled and not blank
    plots = addon(santos, "sheetplots")
    assert sheet.size[1] == 2 * (240 + 8) + 8 + plots.FOOTER_HEIGHT                     # two rows of tiles, the plots
    footer = px.reshape(sheet.size[1], sheet.size[0], 4)[:plots.FOOTER_HEIGHT, :, :3]  # (rows run bottom up)
    assert (footer.min(axis=2) < 0.3).mean() > 0.002 and footer.std() > 0.05          # curves, axes and text drawn
    result = json.loads((folder / "result.json").read_text())
    rows = dict((label, value) for label, value, _ in plots.summary_rows(result))
    erg = result["ergonomics"]
    assert rows["Total metabolic energy"] == f"{result['metabolic']['total_J']:.1f} J"
    assert rows["RULA maximum"].startswith(f"{erg['rula']['max']} (action level {erg['rula']['max_action_level']})")
    assert rows["L5/S1 compression peak"].startswith(f"{erg['l5s1']['peak_N']:.0f} N")
    assert list(plots.nice_ticks(0.0, 7.3)) == [0.0, 2.0, 4.0, 6.0, 8.0]
    assert all(band is None or band in plots.BANDS for _, _, band in plots.summary_rows(result))   # every band coloured
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [(r["task"], r["status"]) for r in rows] == [("lever_pull_10N", "ok"), ("too_low", "failed")]
    assert "out of reach by" in rows[1]["reason"] and float(rows[0]["energy_J"]) > 0
    assert int(rows[0]["rula_max"]) >= 1 and 0 < float(rows[0]["min_capable_pct"]) <= 100
    assert float(rows[0]["l5s1_peak_N"]) > 0 and rows[1]["rula_max"] == ""
    assert not (out / "too_low" / "result.json").exists()
    assert batch.main(["predict", "--out", str(out)]) == 2                                 # no task given



def test_the_demo_script_runs_the_batch_from_the_source_tree(tmp_path):
    """`make demo`'s command: tools/santos_batch.py with the bpy module registers the add-on from this tree (not an
    installed extension) and runs the batch (here without rendering)."""
    import subprocess
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "santos_batch.py"),
                        str(ROOT / "solver" / "examples" / "lever_pull_10N.json"), "--out", str(tmp_path),
                        "--render", "none"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    result = json.loads((tmp_path / "lever_pull_10N" / "result.json").read_text())
    assert result["metabolic"]["total_J"] == pytest.approx(200.82, rel=0.005) and result["ergonomics"]
    import csv
    (row,) = csv.DictReader((tmp_path / "summary.csv").open())
    assert (row["task"], row["body"], row["status"]) == ("lever_pull_10N", "", "ok")


# ---------------------------------------------------------------------------------------------------------
# Bodies of the family
# ---------------------------------------------------------------------------------------------------------

def _pose_matches_fk(ob, santos, body_model, rng_seed: int = 4) -> float:
    """Set a random posture through the channels; the largest distance (m) of a bone head or the grip from the
    solver's FK of `body_model`."""
    rm = addon(santos, "keying").rigmap_of(ob)
    q = np.random.default_rng(rng_seed).uniform(body_model.lower, body_model.upper)
    for c in rm.channels:
        pb = ob.pose.bones[c.bone]
        e = list(pb.rotation_euler)
        e[c.axis] = c.sign * q[c.index]
        pb.rotation_euler = e
    bpy.context.view_layer.update()
    centres = joint_centres(body_model, q)[0]
    worst = max((ob.matrix_world @ ob.pose.bones[c.bone].matrix.translation
                 - world(ob, santos, centres[c.index])).length for c in rm.channels)
    grip = ob.matrix_world @ ob.pose.bones[rm.grip_bone].matrix @ Vector(rm.grip_local)
    return max(worst, (grip - world(ob, santos, end_effector_position(body_model, q))).length)


def _face_normals(X: np.ndarray, faces: list[np.ndarray]) -> np.ndarray:
    """Newell normals (area-weighted, unnormalised) of the faces (index arrays) of vertex positions X."""
    out = np.zeros((len(faces), 3))
    for k in {len(f) for f in faces}:
        rows = [i for i, f in enumerate(faces) if len(f) == k]
        P = X[np.array([faces[i] for i in rows])]                     # (faces, k, 3)
        out[rows] = np.cross(P, np.roll(P, -1, axis=1)).sum(axis=1)
    return out


def test_skinning_holds_in_poses_at_80_percent_of_every_dof(santos, scene, model):
    """Each DOF alone at 80 % of its range, from either end (so the shoulder flexes to 132 deg, the elbow to 120
    deg): the static pelvis and legs do not move, and every segment's own skin (weight >= 0.99 on its bone), more
    than 4 cm along the bone from its joints, follows the segment's rigid motion within 3 mm. And at every tenth
    of each DOF's range from 10 % to 90 %, with the corrective shape keys their drivers set, no face of the body
    turns inside out (against the rotation its vertices' weights blend)."""
    ob = add_santos(santos)
    body = next(c for c in ob.children if "santos_segment" in c)
    body.modifiers["Subdivision"].show_viewport = False            # the skinned cage itself
    keys = body.data.shape_keys
    assert len(keys.key_blocks) > 5 and all(fc.driver.is_simple_expression for fc in keys.animation_data.drivers)
    rm = addon(santos, "keying").rigmap_of(ob)
    bones = [b.name for b in rm.bones]
    names = [vg.name for vg in body.vertex_groups]

    def coords() -> np.ndarray:
        bpy.context.view_layer.update()
        me = body.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        c = np.empty(3 * len(me.vertices))
        me.vertices.foreach_get("co", c)
        return c.reshape(-1, 3)

    rest = coords()
    base = np.empty(3 * len(rest))
    body.data.vertices.foreach_get("co", base)
    assert all(kb.value == 0.0 for kb in keys.key_blocks)              # at rest every corrective is off
    assert np.abs(rest - base.reshape(-1, 3)).max() < 1e-6
    W = np.zeros((len(rest), len(names)))
    for v in body.data.vertices:
        for g in v.groups:
            W[v.index, g.group] = g.weight
    static = W[:, names.index("santos_static")] > 1 - 1e-6
    rest_of = {b: np.array(ob.data.bones[b].matrix_local) for b in bones}
    core = {}
    for b in bones:                                   # each segment's own skin, away from its joints
        head, axis, length = rest_of[b][:3, 3], rest_of[b][:3, 1], ob.data.bones[b].length
        s = (rest - head) @ axis
        core[b] = (W[:, names.index(b)] >= 0.99) & (s > 0.04) & ((s < length - 0.04) if b != rm.grip_bone else True)
    assert static.sum() > 500 and sum(core[b].sum() > 5 for b in bones) >= 5
    faces = [np.array(p.vertices) for p in body.data.polygons]
    n_rest = _face_normals(rest, faces)
    face_w = np.array([W[f].mean(axis=0) for f in faces])
    cols = [names.index(b) for b in bones]
    worst_static, worst_rigid, folds = 0.0, {}, {}
    for c in rm.channels:
        lo, hi = model.lower[c.index], model.upper[c.index]
        for f in np.linspace(0.1, 0.9, 9):
            q = lo + f * (hi - lo)
            for pb in ob.pose.bones:
                pb.rotation_euler = (0.0, 0.0, 0.0)
            e = [0.0, 0.0, 0.0]
            e[c.axis] = c.sign * q
            ob.pose.bones[c.bone].rotation_euler = e
            X = coords()
            motion = {b: np.array(ob.pose.bones[b].matrix) @ np.linalg.inv(rest_of[b]) for b in bones}
            if round(f, 6) in (0.2, 0.8):
                worst_static = max(worst_static, float(np.abs(X[static] - rest[static]).max()))
                for b in bones:
                    if core[b].any():
                        M = motion[b]
                        err = np.linalg.norm(X[core[b]] - (rest[core[b]] @ M[:3, :3].T + M[:3, 3]), axis=1).max()
                        worst_rigid[b] = max(worst_rigid.get(b, 0.0), float(err))
            # the rotation each face's weights blend (static: none), against the face's own turn
            A = np.einsum("fk,kij->fij", face_w[:, cols], np.array([motion[b][:3, :3] for b in bones]))
            A += face_w[:, names.index("santos_static")][:, None, None] * np.eye(3)
            U, _, Vt = np.linalg.svd(A)
            expected = np.einsum("fij,fj->fi", U @ Vt, n_rest)
            flipped = np.einsum("fi,fi->f", _face_normals(X, faces), expected) < 0
            if flipped.any():
                folds[(c.joint, round(math.degrees(q)))] = int(flipped.sum())
    assert worst_static == 0.0, f"static vertices moved by up to {worst_static:.2e} m"
    assert max(worst_rigid.values()) < 3e-3, {b: f"{1000 * v:.2f} mm" for b, v in worst_rigid.items()}
    assert not folds, folds                          # (DOF, deg) -> faces turned inside out
    # the shapes were made on a model of Blender's skinning (santos_addon/correctives.py): it is Blender's
    cm, rigmap = addon(santos, "correctives"), addon(santos, "rigmap")
    bm = addon(santos, "bodymesh").body_mesh(rm)
    mesh, fixes = cm._Mesh(bm, rm), cm.correctives(bm, rm)
    for joint, deg in (("shoulder_flexion", 132.0), ("wrist_flexion", 50.0), ("spine1_flexion", 30.0)):
        c = next(c for c in rm.channels if c.joint == joint)
        q = math.radians(deg)
        for pb in ob.pose.bones:
            pb.rotation_euler = (0.0, 0.0, 0.0)
        e = [0.0, 0.0, 0.0]
        e[c.axis] = c.sign * q
        ob.pose.bones[c.bone].rotation_euler = e
        d = np.zeros_like(bm.vertices)
        for f in fixes:
            if f.joint == joint:
                d[f.vertices] += f.weight(q) * f.offsets
        X, _ = cm.posed(mesh, rm, c, q, cm._moving_weight(mesh, rm, c), bm.vertices + d)
        assert np.abs(coords() - rigmap.to_blender(X)).max() < 1e-5, joint


def test_a_5th_percentile_woman_rig_matches_the_solvers_body(santos, scene):
    from solver.bodies import body_model
    bpy.context.scene.cursor.location = (0.2, 0.1, 0.0)
    assert bpy.ops.santos.add_rig(body='PERCENTILE', sex='female', percentile=5.0, display='SIMPLE') == {'FINISHED'}
    ob = bpy.context.active_object
    st = ob.santos
    assert st.body_name == "female-5" and json.loads(st.body_spec) == {"sex": "female", "percentile": 5.0}
    assert _pose_matches_fk(ob, santos, body_model("female", percentile=5)) < 1e-3
    heads = [ob.pose.bones[b].head.z for b in ("upper_arm", "hand")]
    assert heads[0] - heads[1] < 0.52                 # her upper arm and forearm: 0.240 + 0.230 m
    seg = next(c for c in ob.children if c.get("santos_segment") == "right_upper_arm")
    # the body mesh is built to her size too: a capsule of her upper arm's length (0.2401 m) plus its two caps
    assert seg.dimensions.y == pytest.approx(0.2401 + seg.dimensions.x, abs=1e-3)


def test_changing_the_body_rebuilds_the_rig_and_keeps_the_task(santos, scene):
    from solver.bodies import body_model
    ob = add_santos(santos)
    empties = set_targets(ob, santos, mass=2.0, name="reach for all")
    ob.santos.objective, ob.santos.control_points, ob.santos.force = 'effort', 7, (0.0, 5.0, 0.0)
    ob.santos.control_points_auto = False
    rig_id, name = ob.santos.rig_id, ob.name
    st = ob.santos
    st.body_kind, st.body_sex, st.body_percentile = 'PERCENTILE', 'male', 95.0
    assert bpy.ops.santos.set_body() == {'FINISHED'}
    new = bpy.context.active_object
    assert new.name == name and new.santos.rig_id == rig_id and name in bpy.data.objects
    st = new.santos
    assert st.body_name == "male-95" and [t.object for t in st.targets] == empties
    assert (st.mass, st.objective, st.control_points, st.task_name) == (2.0, 'effort', 7, "reach for all")
    assert not st.control_points_auto
    assert tuple(st.force) == pytest.approx((0.0, 5.0, 0.0))
    bodies = [c for c in bpy.data.objects if c.parent == new]        # the human body: one mesh, a material per bone
    assert len(bodies) == 1 and sorted(m["santos_bone"] for m in bodies[0].data.materials if "santos_bone" in m) == \
        sorted(b.name for b in addon(santos, "keying").rigmap_of(new).bones)
    assert _pose_matches_fk(new, santos, body_model("male", percentile=95)) < 1e-3
    task = addon(santos, "taskfile").build_task(addon(santos, "ops").task_settings(new))
    assert task["body"] == {"sex": "male", "percentile": 95.0} and task["model"] is None
    st.body_kind = 'SIZE'
    st.body_stature, st.body_mass = 2.1, 80.0
    with pytest.raises(RuntimeError, match="stature 2.1 m is outside what the male population tables support"):
        bpy.ops.santos.set_body()                                 # refused, the rig unchanged
    assert bpy.context.active_object == new and new.santos.body_name == "male-95"


def test_batch_predicts_each_task_for_each_body(santos, tmp_path):
    import csv
    batch = addon(santos, "batch")
    bodies = addon(santos, "bodyrig").parse_bodies("female-5,male-95")
    code = batch.run_batch([str(ROOT / "solver" / "examples" / "lever_pull_10N.json")], str(tmp_path), render="stills",
                           resolution=(240, 180), log=lambda s: None, bodies=bodies, compare=True)
    assert code == 0
    result = json.loads((tmp_path / "lever_pull_10N" / "female-5" / "result.json").read_text())
    assert result["model"]["body_name"] == "female-5" and result["ergonomics"]["population"] == "female"
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [(r["task"], r["body"], r["sex"], r["stature_m"], r["mass_kg"], r["status"]) for r in rows][0] == \
        ("lever_pull_10N", "female-5", "female", "1.5144", "50.84", "ok")
    assert [r["body"] for r in rows] == ["female-5", "male-95"]
    # both side by side in one picture under one camera: the taller body spans more of the picture's height
    img = bpy.data.images.load(str(tmp_path / "lever_pull_10N" / "bodies.png"))
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(img.size[1], img.size[0], 4)[:, :, :3]
    assert tuple(img.size) == (240, 180) and px.std() > 0.05
    skin = (px[:, :, 0] > px[:, :, 2] + 0.1) & (px[:, :, 0] > 0.5)                    # the legs' plain skin
    cols = np.flatnonzero(skin.any(axis=0))
    left, right = skin[:, cols[cols < cols.mean()]], skin[:, cols[cols >= cols.mean()]]
    assert np.flatnonzero(right.any(axis=1)).ptp() > np.flatnonzero(left.any(axis=1)).ptp()
    assert batch.main(["predict", "x.json", "--out", str(tmp_path), "--bodies", "robot-3"]) == 2
