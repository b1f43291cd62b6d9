# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch predictions without a window: each task file is solved, keyed onto a new Santos rig and rendered.

One implementation behind three front ends (docs/addon.md, "Batch runs"):
- `blender --command santos predict TASK.json [...] --out DIR [--render animation|stills|none] [--blend]
  [--bodies female-5,male-50,male-95]` (registered with bpy.utils.register_cli_command);
- `blender --background [scene.blend] --python-expr "...batch.run_from_sys_argv()" -- TASK.json --out DIR`;
- `python tools/santos_batch.py TASK.json --out DIR` with the bpy module (the README's main job).

Per task, in DIR/<task name>/ (per task and body, DIR/<task name>/<body>/, for --bodies or a task's "bodies"):
result.json and result.csv (the solver's), frames/*.png, <task>.mp4 (animation), contact_sheet.png (key frames
with the colour legend and the total energy burnt in), optionally <task>.blend. DIR/summary.csv has a row per
task and body, with the body's sex, stature and mass. A failing task is reported with its reason and the others
still run; the exit code is 1 if any failed, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from ..solver.fileio import atomic_write_text
from ..solver.result import Result
from ..solver.task import Task, TaskError
from . import job as jobs
from . import service
from .bodyrig import Body, BodyError, parse_bodies, rig_file_for
from .build import build_rig
from .colormap import heat_rgb, srgb_to_linear
from .bodymesh import floor_height
from .keying import apply_result, frames_for, rigmap_of
from .rigmap import load_rigmap, to_blender
from .sheetplots import render_footer

__all__ = ["main", "run_from_sys_argv", "run_batch", "parser"]

MARKER = (1.0, 0.0, 0.85, 1.0)          # targets, path and load arrow: magenta, outside the viridis scale
FLOOR = (0.80, 0.80, 0.78, 1.0)
STILL_AA, MOVIE_AA = '8', 'FXAA'       # Workbench anti-aliasing: 8 samples for the key frames, FXAA for the movie
# the cameras' directions, in the armature's axes (Blender: -X its right, -Y its front), toward the camera
VIEWS = {"three-quarter": (-0.8, -1.0, 0.32), "side": (-1.0, -0.5, 0.3)}
KEY_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
ENGINES = {"workbench": "BLENDER_WORKBENCH", "eevee": "BLENDER_EEVEE_NEXT", "cycles": "CYCLES"}


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="blender --command santos predict",
                                 description="Predict, key and render Santos tasks without a window.")
    ap.add_argument("tasks", nargs="+", metavar="TASK.json", help="santos-task/1 files")
    ap.add_argument("--out", required=True, help="output folder (created if missing)")
    ap.add_argument("--render", choices=("animation", "stills", "none"), default="animation",
                    help="animation: every frame, an MP4 and the contact sheet (default); stills: key frames and "
                         "the contact sheet; none: results only")
    ap.add_argument("--engine", choices=sorted(ENGINES), default="workbench")
    ap.add_argument("--resolution", type=int, nargs=2, default=(960, 720), metavar=("W", "H"))
    ap.add_argument("--view", choices=sorted(VIEWS), default="three-quarter",
                    help="three-quarter: perspective from the front right (default); side: orthographic from the "
                         "right side")
    ap.add_argument("--blend", action="store_true", help="also save each task's scene as a .blend")
    ap.add_argument("--compare", action="store_true",
                    help="with several bodies: also DIR/<task>/bodies.png, the bodies side by side doing the task")
    ap.add_argument("--bodies", help="predict every task for each of these bodies, e.g. female-5,male-50,male-95 "
                                     "(default: the task's own body or bodies, else the Santos rig)")
    return ap


# ---------------------------------------------------------------------------------------------------------
# Scene set-up
# ---------------------------------------------------------------------------------------------------------

def _flat_material(name: str, rgba: tuple[float, float, float, float]) -> bpy.types.Material:
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.diffuse_color = rgba
    mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Base Color"].default_value = rgba
    return mat


def _mesh_object(name: str, verts: np.ndarray, faces: list, mat: bpy.types.Material,
                 colour: tuple[float, ...]) -> bpy.types.Object:
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(verts).tolist(), [], faces)
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    bpy.context.collection.objects.link(ob)
    ob.color = colour
    return ob


def _sphere(name: str, centre: Vector, radius: float, mat, colour) -> bpy.types.Object:
    from .build import capsule
    c = np.array(centre)
    v, f = capsule(c, c + np.array([0.0, 0.0, 1e-6]), radius, sides=12, rings=4)
    return _mesh_object(name, v, f, mat, colour)


def _arrow(name: str, tail: Vector, direction: Vector, length: float, mat, colour) -> bpy.types.Object:
    """A shaft and a cone from `tail` along `direction` (world), as one mesh."""
    from .build import capsule
    d = np.array(direction.normalized())
    t = np.array(tail)
    tip = t + length * d
    v1, f1 = capsule(t, tip - 0.25 * length * d, 0.008, sides=10, rings=1)
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    base = tip - 0.25 * length * d
    ring = [base + 0.03 * (math.cos(a) * u + math.sin(a) * w) for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    n0 = len(v1)
    verts = np.vstack([v1, ring, [tip]])
    faces = list(f1) + [(n0 + i, n0 + (i + 1) % 12, n0 + 12) for i in range(12)] + [tuple(range(n0 + 11, n0 - 1, -1))]
    return _mesh_object(name, verts, faces, mat, colour)


def setup_task_scene(task: Task, result: dict, rig_path: Path | None = None) -> bpy.types.Object:
    """A Santos rig (from `rig_path`, e.g. a body's rig file; default the bundled rig) with the task's targets, path
    and hand load in the panel and as visible markers. The loads come from the result, as the solver bound them
    (solver/bind.py): the hand's, in world axes, fill the panel."""
    ob = build_rig(bpy.context, rig_path, name="Santos")
    bpy.context.view_layer.update()                      # its matrix_world, for the markers
    st = ob.santos
    st.task_name = task.name
    st.duration, st.time_step = task.duration, task.time_step
    st.control_points_auto, st.control_points = task.options.control_points_auto, task.options.control_points
    mat = _flat_material("Santos marker", MARKER)

    def world(p) -> Vector:
        return ob.matrix_world @ Vector(to_blender(np.asarray(p, float)))

    for i, w in enumerate(task.waypoints):
        e = bpy.data.objects.new(f"target {i + 1} ({w.time:g} s)", None)
        e.empty_display_type, e.empty_display_size = 'SPHERE', 0.03
        e.location = world(w.position)
        bpy.context.collection.objects.link(e)
        item = st.targets.add()
        item.object, item.time = e, w.time
        marker = _sphere(f"target marker {i + 1}", Vector((0, 0, 0)), 0.02, mat, MARKER)
        marker.parent = e
    if task.path is not None:
        cu = bpy.data.curves.new("task path", 'CURVE')
        cu.dimensions, cu.bevel_depth = '3D', 0.006
        sp = cu.splines.new('POLY')
        sp.points.add(len(task.path.points) - 1)
        for pt, p in zip(sp.points, task.path.points):
            pt.co = (*world(p), 1.0)
        cob = bpy.data.objects.new("task path", cu)
        cu.materials.append(mat)
        cob.color = MARKER
        bpy.context.collection.objects.link(cob)
        st.path_curve, st.path_start, st.path_end = cob, task.path.times[0], task.path.times[-1]
        st.path_pace = task.path.pace.upper()
        st.path_tolerance = task.path.tolerance if task.path.tolerance is not None else task.options.tolerance
    to_world = ob.matrix_world.to_3x3()
    for load in result.get("loads", []):
        if load["at_grip"]:
            st.mass += float(load["mass"])
            if load["frame"] == "world":
                st.force = tuple(Vector(st.force) + to_world @ Vector(to_blender(np.asarray(load["force"], float))))
                st.moment = tuple(Vector(st.moment) + to_world @ Vector(to_blender(np.asarray(load["moment"], float))))
    return ob


def _grip_world(ob: bpy.types.Object) -> Vector:
    rm = rigmap_of(ob)
    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return ev.matrix_world @ ev.pose.bones[rm.grip_bone].matrix @ Vector(rm.grip_local)


def add_load_arrow(ob: bpy.types.Object) -> bpy.types.Object | None:
    """An arrow along the task's force that follows the grip point (a Copy Location constraint on the hand bone,
    so it keeps the force's world direction while the hand turns)."""
    st = ob.santos
    force = Vector(st.force)
    if force.length < 1e-9:
        return None
    rm = rigmap_of(ob)
    mat = _flat_material("Santos marker", MARKER)
    length = 0.12 + 0.18 * min(1.0, force.length / 500.0)
    arrow = _arrow("load direction", Vector((0, 0, 0)), force, length, mat, MARKER)
    c = arrow.constraints.new('COPY_LOCATION')
    c.target, c.subtarget = ob, rm.grip_bone
    c.head_tail = float(rm.grip_local[1] / rm.bone(rm.grip_bone).length)     # the grip lies on the hand bone
    return arrow


def add_floor(ob: bpy.types.Object, radius: float = 0.9, offset: Vector | None = None) -> bpy.types.Object:
    """A light grey disc under the body, at the height its feet stand on (bodymesh.floor_height), its centre
    moved by `offset` (world, m): it takes the body's contact shadow."""
    rm = rigmap_of(ob)
    centre = ob.matrix_world @ Vector(to_blender(np.array([0.0, floor_height(rm), 0.0])))
    if offset is not None:
        centre += offset
    a = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
    verts = np.column_stack([centre.x + radius * np.cos(a), centre.y + radius * np.sin(a), np.full(64, centre.z)])
    return _mesh_object("floor", verts, [tuple(range(64))], _flat_material("Santos floor", FLOOR), FLOOR)


def frame_camera(scene: bpy.types.Scene, ob: bpy.types.Object | list[bpy.types.Object], times: np.ndarray,
                 extra: list[Vector], view: str = "three-quarter") -> bpy.types.Object:
    """A camera that frames the body over the whole motion and the `extra` points (world), leaving the bottom
    15 % of the picture to the legend and the top 10 % to the caption: 'three-quarter', a perspective view
    from the front right, a little above; or 'side', orthographic from the right side, a little ahead. `ob` may
    be several rigs (side by side), seen along the first one's axes. Returns the camera."""
    rigs = ob if isinstance(ob, list) else [ob]
    ob = rigs[0]
    pts = list(extra)
    meshes = [c for r in rigs for c in r.children if "santos_segment" in c]
    for f in frames_for(scene, times[:: max(1, len(times) // 6)]):
        _set_frame(scene, float(f))
        dg = bpy.context.evaluated_depsgraph_get()
        for m in meshes:
            ev = m.evaluated_get(dg)
            pts += [ev.matrix_world @ Vector(c) for c in ev.bound_box]
    P = np.array(pts)
    toward = (ob.matrix_world.to_3x3() @ Vector(VIEWS[view])).normalized()     # from the scene to the camera
    right = np.array((-toward).cross(Vector((0, 0, 1))).normalized())
    back = np.array(toward)
    up = np.cross(right, -back)
    aspect = scene.render.resolution_x / scene.render.resolution_y
    cam_data = bpy.data.cameras.new("Santos camera")
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = (lo + hi) / 2
    rel = P - centre
    u, v, w = rel @ right, rel @ up, rel @ back
    if view == "side":
        cam_data.type = 'ORTHO'
        width, height = float(np.ptp(u)) + 0.1, float(np.ptp(v)) + 0.1
        H = max(height / 0.75, width / aspect / 0.9)            # the content in the middle 75 % of the height
        cam_data.ortho_scale = max(H * aspect, H)
        centre = centre + (u.min() + u.max()) / 2 * right + (v.min() + v.max()) / 2 * up
        cam_data.shift_y = (H * 0.35 - height / 2) / cam_data.ortho_scale
        distance = 4.0
    else:
        cam_data.type = 'PERSP'
        cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = 50.0, 36.0, 'HORIZONTAL'
        tan_h = cam_data.sensor_width / (2 * cam_data.lens)
        tan_v = tan_h / aspect
        distance = float(np.max(w + np.maximum(np.abs(u) / (0.9 * tan_h), np.abs(v) / (0.75 * tan_v)))) + 0.05
        y_img = v / ((distance - w) * 2 * tan_v)                # image heights, -0.5 (bottom) to 0.5 (top)
        # the content's middle at 52.5 % of the height (shift_y is in units of the picture's width)
        cam_data.shift_y = ((y_img.min() + y_img.max()) / 2 - 0.025) / aspect
    cam_data.clip_start, cam_data.clip_end = 0.05, 100.0
    cam = bpy.data.objects.new("Santos camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = Vector(centre.tolist()) + distance * toward
    cam.rotation_euler = (-toward).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = cam
    return cam


def add_legend(scene: bpy.types.Scene, title: str) -> bpy.types.Object:
    """The colour legend and a caption, fixed in front of the camera: 20 swatches of the heat map's scale
    (each coloured as the heat map at its position), labels, and the caption text (returned, for updates)."""
    cam = scene.camera
    # the view's width at 1 m in front of the camera, where the legend sits
    scale = cam.data.ortho_scale if cam.data.type == 'ORTHO' else cam.data.sensor_width / cam.data.lens
    aspect = scene.render.resolution_x / scene.render.resolution_y
    width, height = scale, scale / aspect
    n = 20
    y0 = -height / 2 + cam.data.shift_y * width + 0.05 * height          # the view's bottom, shifted
    x0 = -0.35 * width
    sw = 0.7 * width / n
    rgb = heat_rgb(np.linspace(0, 1, n))
    for i in range(n):
        x = x0 + i * sw
        verts = [(x, y0, -1.0), (x + sw, y0, -1.0), (x + sw, y0 + 0.025 * height, -1.0), (x, y0 + 0.025 * height, -1.0)]
        colour = (*srgb_to_linear(rgb[i]).tolist(), 1.0)       # scene-linear, as the heat materials' colours
        sq = _mesh_object(f"legend {i:02d}", verts, [(0, 1, 2, 3)], _flat_material(f"Santos legend {i:02d}", colour),
                          colour)
        sq.parent = cam
        sq.display.show_shadows = False              # (Workbench would cast its shadow into the scene)
    texts = []
    for body, x, y, size in (("0 %", x0, y0 - 0.035 * height, 0.025), ("100 % of the joint's torque limit",
                             x0 + 0.7 * width, y0 - 0.035 * height, 0.025), (title, -0.47 * width, height / 2 - 0.07 * height
                                                                            + cam.data.shift_y * width, 0.035)):
        cu = bpy.data.curves.new("legend text", 'FONT')
        cu.body, cu.size = body, size * height
        cu.align_x = 'RIGHT' if body.startswith("100") else 'LEFT'
        t = bpy.data.objects.new("legend text", cu)
        scene.collection.objects.link(t)
        t.parent = cam
        t.display.show_shadows = False
        t.location = (x, y, -1.0)
        t.color = (0.05, 0.05, 0.05, 1.0)
        cu.materials.append(_flat_material("Santos text", (0.05, 0.05, 0.05, 1.0)))
        texts.append(t)
    return texts[-1]


def configure_render(scene: bpy.types.Scene, engine: str, resolution: tuple[int, int]) -> None:
    scene.render.engine = ENGINES[engine]
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = 'Standard'          # the heat colours as they are, no tone mapping
    scene.view_settings.look = 'None' 
    world = scene.world or bpy.data.worlds.new("Santos world")
    scene.world = world
    world.color = (0.92, 0.92, 0.92)
    if engine == "workbench":
        # studio light, soft cast shadows (the contact shadow on the floor) and cavity shading for the form
        sh = scene.display.shading
        sh.light, sh.color_type, sh.studio_light = 'STUDIO', 'MATERIAL', 'paint.sl'   # soft, true colours
        sh.show_shadows, sh.shadow_intensity = True, 0.35
        sh.show_cavity, sh.cavity_type = True, 'WORLD'
        sh.show_object_outline, sh.object_outline_color = True, (0.25, 0.25, 0.25)
        scene.display.light_direction = (-0.3, 0.4, 0.87)        # from the front right, above: shadows behind
        scene.display.shadow_focus = 0.6
        scene.display.render_aa = STILL_AA
    else:
        world.use_nodes = True
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs[0].default_value = (0.92, 0.92, 0.92, 1.0)
            bg.inputs[1].default_value = 1.0
        if engine == "cycles":
            scene.cycles.samples, scene.cycles.device = 16, 'CPU'
        light = bpy.data.lights.new("Santos sun", 'SUN')
        light.angle = math.radians(12.0)                       # a soft sun: blurred contact shadows
        light.energy = 3.0
        lob = bpy.data.objects.new("Santos sun", light)
        scene.collection.objects.link(lob)
        lob.rotation_euler = (math.radians(35), 0.0, math.radians(-35))
    scene.render.image_settings.file_format = 'PNG'
    for ob in scene.objects:        # Workbench: the skinned cage, as smooth-shaded as subdivided at these sizes
        sub = ob.modifiers.get("Subdivision") if "santos_segment" in ob else None
        if sub is not None:
            sub.render_levels = 0 if engine == "workbench" else 1


def _set_frame(scene: bpy.types.Scene, frame: float) -> None:
    whole = math.floor(frame + 1e-9)
    scene.frame_set(whole, subframe=max(0.0, frame - whole))


# ---------------------------------------------------------------------------------------------------------
# Rendering and the contact sheet
# ---------------------------------------------------------------------------------------------------------

def _render_still(scene: bpy.types.Scene, path: Path) -> None:
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def _image_pixels(path: Path) -> np.ndarray:
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(img)


def contact_sheet(stills: list[Path], out: Path, columns: int = 3,
                  footer: Callable[[int], Path] | None = None) -> None:
    """Tile the key frames (each already carries the legend and the caption) into one PNG, with footer(width),
    an image of the sheet's width (the plots and the summary, sheetplots.py), below them."""
    tiles = [_image_pixels(p) for p in stills]
    h, w = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    pad = 8
    width = (w + pad) * columns + pad
    below = _image_pixels(footer(width)) if footer is not None else np.ones((0, width, 4), np.float32)
    sheet = np.ones(((h + pad) * rows + pad + below.shape[0], width, 4), np.float32)
    sheet[:below.shape[0]] = below                       # Blender's pixel rows run bottom up
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        y = sheet.shape[0] - (r + 1) * (h + pad)
        x = pad + c * (w + pad)
        sheet[y:y + h, x:x + w] = t
    img = bpy.data.images.new("contact sheet", sheet.shape[1], sheet.shape[0], alpha=True)
    try:
        img.pixels.foreach_set(sheet.ravel())
        img.filepath_raw, img.file_format = str(out), 'PNG'
        img.save()
    finally:
        bpy.data.images.remove(img)


def render_outputs(scene: bpy.types.Scene, ob: bpy.types.Object, result: dict, folder: Path, mode: str,
                   caption: bpy.types.Object, log) -> dict:
    """Key-frame stills, the contact sheet and (animation mode) every frame and an MP4. Returns the file paths."""
    times = np.asarray(result["times"])
    frames = frames_for(scene, times)
    title = caption.data.body
    out: dict = {}
    stills_dir = folder / "frames"
    stills_dir.mkdir(exist_ok=True)
    key, key_times = [], []
    for frac in KEY_FRACTIONS:
        k = int(round(frac * (len(times) - 1)))
        key_times.append(float(times[k]))
        _set_frame(scene, float(frames[k]))
        caption.data.body = f"{title}   t = {times[k]:.2f} s"
        path = stills_dir / f"key_{k:03d}.png"
        _render_still(scene, path)
        key.append(path)
    caption.data.body = title
    contact_sheet(key, folder / "contact_sheet.png",
                  footer=lambda width: render_footer(result, key_times, width, stills_dir / "plots.png"))
    out["stills"], out["contact_sheet"] = [str(p) for p in key], str(folder / "contact_sheet.png")
    log(f"  rendered {len(key)} key frames and the contact sheet")
    if mode == "animation":
        scene.frame_start, scene.frame_end = int(math.floor(frames[0])), int(math.ceil(frames[-1] - 1e-6))
        scene.render.use_stamp = True
        for flag in ("use_stamp_date", "use_stamp_render_time", "use_stamp_camera", "use_stamp_lens",
                     "use_stamp_scene", "use_stamp_filename", "use_stamp_memory", "use_stamp_hostname",
                     "use_stamp_frame", "use_stamp_marker", "use_stamp_sequencer_strip"):
            if hasattr(scene.render, flag):
                setattr(scene.render, flag, False)
        scene.render.use_stamp_time = True
        scene.render.filepath = str(stills_dir / "frame_")
        aa = scene.display.render_aa
        scene.display.render_aa = MOVIE_AA            # (Workbench) every frame at 0.3x a key frame's cost
        bpy.ops.render.render(animation=True)
        out["frames"] = sorted(str(p) for p in stills_dir.glob("frame_*.png"))
        r = scene.render
        r.image_settings.file_format = 'FFMPEG'
        r.ffmpeg.format, r.ffmpeg.codec = 'MPEG4', 'H264'
        r.ffmpeg.constant_rate_factor = 'MEDIUM'
        movie = folder / f"{jobs.safe_name(result.get('task_name', 'task'))}.mp4"
        r.filepath = str(movie)
        bpy.ops.render.render(animation=True)
        r.image_settings.file_format = 'PNG'
        r.use_stamp = False
        scene.display.render_aa = aa
        made = sorted(folder.glob(f"{movie.stem}*.mp4"))
        if made and made[0] != movie:
            os.replace(made[0], movie)
        out["movie"] = str(movie)
        log(f"  rendered {len(out['frames'])} frames and {movie.name}")
    return out


def compare_bodies(task: Task, runs: list[tuple[Body, dict, Path]], path: Path, engine: str = "workbench",
                   resolution: tuple[int, int] = (960, 720), view: str = "three-quarter",
                   fraction: float | None = None) -> Path:
    """One picture of the same task done by several bodies (body, its result, its rig file), side by side on
    one floor, left to right in the picture in the given order, each with its own targets and heat map, under
    one camera (so their sizes compare), at `fraction` of the motion, by default at the hardest moment (the
    largest torque as a share of its limit, over the bodies): PNG `path`."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    toward = Vector(VIEWS[view]).normalized()
    step = 0.85 * (-toward).cross(Vector((0.0, 0.0, 1.0))).normalized()    # the picture's left to right
    rigs = []
    for i, (body, result, rig_path) in enumerate(runs):
        rm = load_rigmap(rig_path)
        scene.cursor.location = i * step + Vector((0.0, 0.0, -floor_height(rm)))   # every body's feet at z = 0
        ob = setup_task_scene(task, result, rig_path)
        apply_result(ob, result, scene)
        rigs.append(ob)
    add_floor(rigs[0], radius=0.55 + 0.45 * (len(runs) - 1), offset=(len(runs) - 1) / 2 * step)   # under all
    configure_render(scene, engine, resolution)
    times = np.asarray(runs[0][1]["times"])
    markers = [t.object.matrix_world.translation for ob in rigs for t in ob.santos.targets if t.object]
    frame_camera(scene, rigs, times, markers, view)
    if fraction is None:
        k, when = int(np.argmax(np.max([np.max(np.asarray(r["torque_ratio"]), axis=1) for _, r, _ in runs], axis=0))), \
            " (the largest torque)"
    else:
        k, when = int(round(fraction * (len(times) - 1))), ""
    who = "   ".join(f"{b.name}: {b.stature:.2f} m, {b.mass:.0f} kg, {r['metabolic']['total_J']:.0f} J"
                     for b, r, _ in runs)
    add_legend(scene, f"{task.name}, t = {times[k]:.2f} s{when}\n{who}")
    _set_frame(scene, float(frames_for(scene, times)[k]))
    _render_still(scene, path)
    return path


# ---------------------------------------------------------------------------------------------------------
# The batch
# ---------------------------------------------------------------------------------------------------------

def _solve(svc: service.Service, task: dict, folder: Path, log) -> dict:
    """Solve `task` in the session's solver process (one for the whole batch, so built problems stay warm);
    writes FOLDER/result.json and result.csv (atomically, only on success) and returns the result dict, or raises
    RuntimeError with the solver's reason."""
    for stale in ("result.json", "result.csv"):
        (folder / stale).unlink(missing_ok=True)
    req = svc.solve(task)
    last = 0.0
    while req.poll() is None:
        if time.time() - last > 2.0 and req.iteration:
            log(f"  {req.message}")
            last = time.time()
        time.sleep(0.05)
    if req.poll() != 0:
        raise RuntimeError(req.failure())
    result = req.result()
    doc = Result.from_dict(result)
    doc.to_csv_file(folder / "result.csv")
    doc.to_file(folder / "result.json")
    return result


def _read_task(path: Path) -> Task:
    """The task file, validated by the solver's schema. Raises RuntimeError naming the problem."""
    try:
        return Task.from_file(path)
    except TaskError as e:
        raise RuntimeError(str(e)) from None


SUMMARY_FIELDS = ("task", "body", "sex", "stature_m", "mass_kg", "status", "energy_J", "peak_torque_pct", "peak_joint",
                  "min_capable_pct", "min_capable_joint", "rula_max", "rula_action_level", "l5s1_peak_N", "time_s",
                  "reason")


def _runs(task_paths: list[str], bodies: list[Body] | None) -> list[tuple[Path, Task | None, Body | None, str]]:
    """(task file, task or None if unreadable, body or None, reason) for every task and body to run."""
    out = []
    for tp in task_paths:
        path = Path(tp).resolve()
        try:
            task = _read_task(path)
        except RuntimeError as e:
            out.append((path, None, None, str(e)))
            continue
        for body in (bodies or task.bodies or [task.body]):
            out.append((path, task, body, ""))
    return out


def run_batch(task_paths: list[str], out_dir: str, render: str = "animation", engine: str = "workbench",
              resolution: tuple[int, int] = (960, 720), save_blend: bool = False, log=print,
              bodies: list[Body] | None = None, view: str = "three-quarter", compare: bool = False) -> int:
    """Predict, key and render each task (for each body: `bodies`, else the task's own); returns 0 if all
    succeeded, else 1. Writes OUT/summary.csv, a row per task and body; with `compare`, for each task done by
    several bodies, OUT/<task>/bodies.png with them side by side (compare_bodies)."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    start_file = bpy.data.filepath
    rows = []
    runs = _runs(task_paths, bodies)
    done: dict[Path, tuple[Task, str, list]] = {}       # task file -> (task, its name, [(body, result, rig)])
    svc = service.session(python_args=tuple(bpy.app.python_args), log_dir=out / ".solver")
    for i, (path, task, body, reason) in enumerate(runs, 1):
        t0 = time.time()
        row = dict.fromkeys(SUMMARY_FIELDS, "")
        row.update(task=path.stem, status="failed")
        if body is not None:
            row.update(body=body.name, sex=body.sex, stature_m=f"{body.stature:.4f}", mass_kg=f"{body.mass:.2f}")
        log(f"[{i}/{len(runs)}] {path.name}" + (f" for {body.name}" if body is not None else ""))
        try:
            if task is None:
                raise RuntimeError(reason)
            name = jobs.safe_name(task.name)
            row["task"] = name
            folder = out / name if body is None else out / name / jobs.safe_name(body.name)
            folder.mkdir(parents=True, exist_ok=True)
            doc = _solver_document(task, body)
            if start_file:
                bpy.ops.wm.open_mainfile(filepath=start_file)
            else:
                bpy.ops.wm.read_homefile(use_empty=True)
            scene = bpy.context.scene
            result = _solve(svc, doc, folder, log)
            rig = rig_file_for(body, folder / ".job") if body is not None else None
            if body is not None:
                done.setdefault(path, (task, name, []))[2].append((body, result, rig))
            ob = setup_task_scene(task, result, rig)
            apply_result(ob, result, scene)
            arrow = add_load_arrow(ob)
            energy = float(result["metabolic"]["total_J"])
            peak = np.asarray(result["peak_torque_ratio"])
            row.update(status="ok", energy_J=f"{energy:.2f}", peak_torque_pct=f"{100 * peak.max():.1f}",
                       peak_joint=result["joint_names"][int(peak.argmax())])
            erg = result.get("ergonomics")
            if erg:
                worst = min(erg["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"])
                row.update(min_capable_pct=f"{worst[1]['min']:.1f}", min_capable_joint=worst[0],
                           rula_max=str(erg["rula"]["max"]), rula_action_level=str(erg["rula"]["max_action_level"]),
                           l5s1_peak_N=f"{erg['l5s1']['peak_N']:.0f}")
            if render != "none":
                configure_render(scene, engine, resolution)
                markers = [t.object.matrix_world.translation for t in ob.santos.targets if t.object]
                if arrow is not None:
                    markers.append(_grip_world(ob) + 0.3 * Vector(ob.santos.force).normalized())
                if ob.santos.body_display == 'HUMAN':        # (the capsules have no legs to stand on it)
                    add_floor(ob)
                frame_camera(scene, ob, np.asarray(result["times"]), markers, view)
                who = f" ({body.name})" if body is not None else ""
                caption = add_legend(scene, f"{name}{who}: total metabolic energy {energy:.1f} J")
                render_outputs(scene, ob, result, folder, render, caption, log)
            if save_blend:
                bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"{name}.blend"), copy=True)
            log(f"  done: {energy:.1f} J, peak torque {row['peak_torque_pct']} % ({row['peak_joint']})")
        except Exception as e:                               # one failing task must not stop the others
            reason = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
            row["reason"] = reason
            log(f"  FAILED: {reason}")
        row["time_s"] = f"{time.time() - t0:.1f}"
        rows.append(row)
    service.stop_session()
    for task, name, solved in done.values() if compare and render != "none" else ():
        if len(solved) > 1:
            try:
                picture = compare_bodies(task, solved, out / name / "bodies.png", engine, resolution, view)
                log(f"{name}: {len(solved)} bodies side by side in {picture}")
            except Exception as e:                           # the results stand; only the picture is missing
                log(f"{name}: the side-by-side picture failed: {e}")
    _write_summary(out / "summary.csv", rows)
    log("")
    log(f"{'task':<24} {'body':<10} {'status':<7} {'energy J':>9} {'peak %':>7} {'capable %':>9} {'RULA':>4} "
        f"{'L5/S1 N':>8} {'time s':>7}  peak joint / reason")
    for r in rows:
        log(f"{r['task']:<24} {r['body'] or '-':<10} {r['status']:<7} {r['energy_J']:>9} {r['peak_torque_pct']:>7} "
            f"{r['min_capable_pct']:>9} {r['rula_max']:>4} {r['l5s1_peak_N']:>8} {r['time_s']:>7}  "
            f"{r['peak_joint'] or r['reason']}")
    log(f"summary: {out / 'summary.csv'}")
    return 0 if all(r["status"] == "ok" for r in rows) else 1


def _solver_document(task: Task, body: Body | None) -> dict:
    """The task document the solver process gets: for one body, or with its rig path made absolute."""
    if body is not None:
        return task.for_body(body).to_dict()
    doc = task.to_dict()
    if task.model is not None:
        doc["model"] = str(task.rig_path().resolve())
    return doc


def _write_summary(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SUMMARY_FIELDS), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def main(argv: list[str]) -> int:
    """Entry of every front end: argv after the command name (e.g. ["predict", "a.json", "--out", "dir"])."""
    if argv and argv[0] == "predict":
        argv = argv[1:]
    try:
        args = parser().parse_args(argv)
    except SystemExit as e:
        return 2 if e.code else 0
    try:
        bodies = parse_bodies(args.bodies) if args.bodies else None
    except BodyError as e:
        print(f"santos: {e}", file=sys.stderr)
        return 2
    return run_batch(args.tasks, args.out, args.render, args.engine, tuple(args.resolution), args.blend,
                     log=lambda s: print(s, flush=True), bodies=bodies, view=args.view, compare=args.compare)


def run_from_sys_argv() -> None:
    """For `blender --background --python-expr ... -- ARGS`: runs main on the arguments after `--` and exits."""
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    code = main(argv)
    sys.stdout.flush()
    sys.exit(code)


# ---------------------------------------------------------------------------------------------------------
# `blender --command santos ...`
# ---------------------------------------------------------------------------------------------------------

_cli_handle = None


def _cli(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: blender --command santos predict TASK.json [...] --out DIR [--render animation|stills|none] "
              "[--engine workbench|eevee|cycles] [--blend]")
        return 0 if argv else 2
    if argv[0] != "predict":
        print(f"santos: unknown command {argv[0]!r}; the command is 'predict'", file=sys.stderr)
        return 2
    return main(argv)


def register() -> None:
    global _cli_handle
    if hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("santos", _cli)


def unregister() -> None:
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None

