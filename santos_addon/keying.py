# SPDX-License-Identifier: GPL-3.0-or-later
"""Keys a solver result (santos-result/1) onto a Santos armature, and switches the torque heat map.

Keyed on every output sample, time t (s) at frame  scene.frame_start + t * fps:
- joint angles: each DOF's Euler channel (rigmap.py; the channel holds sign * q, rad);
- per pose bone, custom properties  tau_<joint>  (N m) for each of its DOFs and  santos_torque_ratio  (the worst
  |tau| / tau_max over its DOFs), and its viewport colour (viridis of that ratio, colormap.py);
- on the armature object  santos_metabolic_rate_W, santos_power_W, santos_heat_W, santos_basal_W;
- on each body object, per bone it shows, the heat value  santos_heat_<bone>  (read by the bone's heat material,
  build.py), and on that material its viewport colour (what Workbench shows in Material colour).
The result file is kept in the .blend as a text block, and the panel's summary is filled in.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import bpy
import numpy as np

from .build import BODY_PROP, HEAT_SWITCH, RATIO_PROP, SKIN, body_objects, heat_materials, heat_prop
from .colormap import heat_rgb, srgb_to_linear
from .rigmap import RigMap, load_rigmap

__all__ = ["apply_result", "show_heat", "switch_heat_source", "key_heat", "heat_values", "rigmap_of", "frames_for",
           "ResultMismatch"]

CAPABLE_PROP = "santos_percent_capable"     # per pose bone: the worst percent capable over its DOFs

RESULT_SCHEMA = "santos-result/1"
OBJECT_SERIES = {"santos_metabolic_rate_W": "rate", "santos_power_W": "power", "santos_heat_W": "heat",
                 "santos_basal_W": "basal"}


class ResultMismatch(ValueError):
    """A result that does not fit this armature (another model, missing keys, wrong shapes)."""


def _enum_value(struct: Any, prop: str, item: str) -> int:
    return struct.bl_rna.properties[prop].enum_items[item].value


def rigmap_of(ob: bpy.types.Object) -> RigMap:
    """The layout of the rig the armature was built from."""
    return load_rigmap(ob.santos.rig_file or None)


def frames_for(scene: bpy.types.Scene, times: np.ndarray) -> np.ndarray:
    """Scene frames (fractional) for times in s from the start of the motion."""
    fps = scene.render.fps / scene.render.fps_base
    return scene.frame_start + np.asarray(times, float) * fps


def _load(result: Any) -> dict:
    if isinstance(result, (str, Path)):
        try:
            return json.loads(Path(result).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ResultMismatch(f"result file not found: {result}") from None
        except ValueError as e:
            raise ResultMismatch(f"{result}: not a result file ({e})") from None
    if hasattr(result, "data") and isinstance(result.data, dict):       # a solver.Result
        return result.data
    if isinstance(result, dict):
        return result
    raise ResultMismatch("a result must be a santos-result/1 dict, a solver Result or a file path")


def _checked(d: dict, rm: RigMap) -> dict[str, np.ndarray]:
    """The arrays keying needs, after checking the result fits the rig; raises ResultMismatch, changes nothing."""
    if d.get("schema") != RESULT_SCHEMA:
        raise ResultMismatch(f"not a {RESULT_SCHEMA} result (schema {d.get('schema')!r})")
    names = list(d.get("joint_names", []))
    if names != list(rm.joint_names):
        raise ResultMismatch(f"the result's joints ({len(names)}) are not this rig's ({rm.name}, {len(rm.joint_names)})")
    try:
        times = np.asarray(d["times"], float)
        out = {"times": times, "q": np.asarray(d["q"], float), "tau": np.asarray(d["tau"], float),
               "ratio": np.asarray(d["torque_ratio"], float)}
        for key in OBJECT_SERIES.values():
            out[key] = np.asarray(d["metabolic"][key], float)
    except (KeyError, TypeError, ValueError) as e:
        raise ResultMismatch(f"the result lacks or garbles {e}") from None
    out["capable"] = None
    if isinstance(d.get("ergonomics"), dict):
        try:
            out["capable"] = np.asarray(d["ergonomics"]["percent_capable"], float)
        except (KeyError, TypeError, ValueError) as e:
            raise ResultMismatch(f"the result's ergonomics block lacks or garbles {e}") from None
    n = len(times)
    for key in ("q", "tau", "ratio") + (("capable",) if out["capable"] is not None else ()):
        if out[key].shape != (n, len(names)):
            raise ResultMismatch(f"result key {key!r} has shape {out[key].shape}, expected ({n}, {len(names)})")
    for key in OBJECT_SERIES.values():
        if out[key].shape != (n,):
            raise ResultMismatch(f"result key metabolic.{key!r} has {out[key].shape} values, expected {n}")
    if n < 2 or not all(np.all(np.isfinite(a)) for a in out.values() if a is not None):
        raise ResultMismatch("the result has too few samples or non-finite numbers")
    return out


class _Keyer:
    """Bulk F-curve writer for one ID's action, on the slotted-action API (4.4+) or Action.fcurves (4.2, 4.3)."""

    def __init__(self, owner: bpy.types.ID, action_name: str | None) -> None:
        """A new action named action_name on owner (replacing a same-named one only it uses), or None: add to the
        owner's current action."""
        self.owner = owner
        ad = owner.animation_data or owner.animation_data_create()
        if action_name is not None:
            old = ad.action
            if old is not None and old.name == action_name and old.users <= 1:
                ad.action = None
                bpy.data.actions.remove(old)
            ad.action = bpy.data.actions.new(action_name)
        self.action = ad.action
        self.linear = _enum_value(bpy.types.Keyframe, "interpolation", "LINEAR")
        self.bezier = _enum_value(bpy.types.Keyframe, "interpolation", "BEZIER")
        self.auto = _enum_value(bpy.types.Keyframe, "handle_left_type", "AUTO_CLAMPED")

    def _fcurve(self, path: str, index: int, group: str) -> bpy.types.FCurve:
        if not hasattr(self.action, "fcurve_ensure_for_datablock"):        # Blender 4.2, 4.3
            return self.action.fcurves.new(path, index=index, action_group=group)
        fc = self.action.fcurve_ensure_for_datablock(self.owner, path, index=index)
        if group:                                   # channel groups (one per bone) live in the slot's channelbag
            bag = _channelbag(self.owner)
            grp = bag.groups.get(group) or bag.groups.new(group)
            fc.group = grp
        return fc

    def key(self, path: str, index: int, frames: np.ndarray, values: np.ndarray, group: str = "",
            smooth: bool = False) -> None:
        fc = self._fcurve(path, index, group)
        kp = fc.keyframe_points
        kp.add(len(frames))
        co = np.empty(2 * len(frames), np.float32)
        co[0::2], co[1::2] = frames, values
        kp.foreach_set("co", co)
        kp.foreach_set("interpolation", [self.bezier if smooth else self.linear] * len(frames))
        if smooth:
            kp.foreach_set("handle_left_type", [self.auto] * len(frames))
            kp.foreach_set("handle_right_type", [self.auto] * len(frames))
        fc.update()


def apply_result(ob: bpy.types.Object, result: Any, scene: bpy.types.Scene | None = None) -> None:
    """Key `result` (a santos-result/1 dict, a solver Result or a file path) onto the Santos armature `ob`.
    Raises ResultMismatch (naming the problem) before changing anything if the result does not fit."""
    if ob is None or ob.type != 'ARMATURE' or not ob.santos.is_rig:
        raise ResultMismatch("apply_result needs a Santos armature (add one with santos.add_rig)")
    scene = scene or bpy.context.scene
    d = _load(result)
    rm = rigmap_of(ob)
    a = _checked(d, rm)
    frames = frames_for(scene, a["times"])
    name = str(d.get("task_name") or ob.santos.task_name or "Santos motion")

    keyer = _Keyer(ob, name)
    for b in rm.bones:
        pb = ob.pose.bones[b.name]
        pb.rotation_mode = b.rotation_mode
        pb.rotation_euler = (0.0, 0.0, 0.0)
        for c in b.channels:
            keyer.key(f'pose.bones["{b.name}"].rotation_euler', c.axis, frames, c.sign * a["q"][:, c.index],
                      group=b.name, smooth=True)
            prop = f"tau_{c.joint}"
            pb[prop] = 0.0
            keyer.key(f'pose.bones["{b.name}"]["{prop}"]', 0, frames, a["tau"][:, c.index], group=b.name)
        ratio = np.max(a["ratio"][:, [c.index for c in b.channels]], axis=1)
        pb[RATIO_PROP] = 0.0
        keyer.key(f'pose.bones["{b.name}"]["{RATIO_PROP}"]', 0, frames, ratio, group=b.name)
        if a["capable"] is not None:
            capable = np.min(a["capable"][:, [c.index for c in b.channels]], axis=1)
            pb[CAPABLE_PROP] = 0.0
            keyer.key(f'pose.bones["{b.name}"]["{CAPABLE_PROP}"]', 0, frames, capable, group=b.name)
    for prop, key in OBJECT_SERIES.items():
        ob[prop] = 0.0
        keyer.key(f'["{prop}"]', 0, frames, a[key], group="Metabolic rate")
    erg = d.get("ergonomics")
    if erg is not None:
        for prop, series in (("santos_rula", erg["rula"]["grand"]), ("santos_l5s1_compression_N",
                                                                      erg["l5s1"]["compression_N"])):
            ob[prop] = 0.0
            keyer.key(f'["{prop}"]', 0, frames, np.asarray(series, float), group="Ergonomics")
    st = ob.santos
    if st.heat_source == 'CAPABLE' and a["capable"] is None:
        st["heat_source"] = 0                         # (no assessment in this result: torque ratio)
    key_heat(ob, d, rm, frames, name, st.heat_source)

    scene.frame_end = max(scene.frame_start + 1, int(math.ceil(frames[-1] - 1e-6)))
    text_name = f"santos_result {name}"
    text = bpy.data.texts.get(text_name) or bpy.data.texts.new(text_name)
    text.from_string(json.dumps(d))
    st = ob.santos
    st.result_text = text
    solver = d.get("solver", {})
    st.total_J = float(d.get("metabolic", {}).get("total_J", float("nan")))
    st.status = str(solver.get("status", ""))
    st.wall_time = float(solver.get("wall_time_s", 0.0))
    st.iterations = int(solver.get("iterations", 0))
    st.control_points_used = int(solver.get("control_points", 0))
    st.last_error = ""
    st.peaks.clear()
    peak = np.max(a["ratio"], axis=0)
    when = a["times"][np.argmax(a["ratio"], axis=0)]
    for i in np.argsort(-peak):
        item = st.peaks.add()
        item.joint, item.ratio, item.time = rm.joint_names[i], float(peak[i]), float(when[i])
    st.capable.clear()
    st.has_ergonomics = erg is not None
    if erg is not None:
        for joint, v in sorted(erg["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"]):
            item = st.capable.add()
            item.joint, item.percent, item.band = joint, float(v["min"]), v["band"]
        st.rula_max, st.rula_action_level = int(erg["rula"]["max"]), int(erg["rula"]["max_action_level"])
        st.l5s1_peak_N, st.l5s1_band = float(erg["l5s1"]["peak_N"]), str(erg["l5s1"]["band"])
    show_heat(ob, st.show_heat)
    scene.frame_set(scene.frame_current)


def heat_values(d: dict, rm: RigMap, source: str) -> dict[str, np.ndarray]:
    """Per bone and sample, the heat map's value in [0, 1]: the worst |tau| / tau_max over the bone's DOFs
    ('TORQUE'), or the share of the population NOT capable, (100 - worst percent capable) / 100 ('CAPABLE')."""
    if source == 'CAPABLE':
        pct = np.asarray(d["ergonomics"]["percent_capable"], float)
        return {b.name: (100.0 - np.min(pct[:, [c.index for c in b.channels]], axis=1)) / 100.0 for b in rm.bones}
    ratio = np.asarray(d["torque_ratio"], float)
    return {b.name: np.max(ratio[:, [c.index for c in b.channels]], axis=1) for b in rm.bones}


def _channelbag(owner: bpy.types.ID):
    """The channel bag of owner's slot in its (slotted, 4.4+) action."""
    ad = owner.animation_data
    return ad.action.layers[0].strips[0].channelbag(ad.action_slot)


def _action_fcurves(owner: bpy.types.ID):
    """The F-curves of owner's action (slotted actions on 4.4+, Action.fcurves before)."""
    action = owner.animation_data.action
    if hasattr(action, "layers") and action.layers:
        return _channelbag(owner).fcurves
    return action.fcurves


def _drop_fcurves(owner: bpy.types.ID, keep: callable) -> None:
    ad = owner.animation_data
    if ad is None or ad.action is None:
        return
    curves = _action_fcurves(owner)
    for fc in [fc for fc in curves if not keep(fc.data_path)]:
        curves.remove(fc)


def key_heat(ob: bpy.types.Object, d: dict, rm: RigMap, frames: np.ndarray, name: str, source: str) -> None:
    """(Re)key the heat map from `source`: bone colours in the armature's action; each body object's heat values
    (its own action) and each heat material's viewport colour (the material's action)."""
    values = heat_values(d, rm, source)
    _drop_fcurves(ob, lambda path: ".color.custom." not in path)
    keyer = _Keyer(ob, None)
    for b in rm.bones:
        rgb = heat_rgb(values[b.name])
        for which in ("normal", "select", "active"):
            for k in range(3):
                shade = rgb[:, k] if which == "normal" else np.minimum(1.0, rgb[:, k] * 0.6 + 0.4)
                keyer.key(f'pose.bones["{b.name}"].color.custom.{which}', k, frames, shade, group=b.name)
    for body in body_objects(ob):
        bones = [m[BODY_PROP] for m in body.data.materials if m is not None and m.get(BODY_PROP) in values]
        body_keys = _Keyer(body, f"{name} {body['santos_segment']}")
        for bone in bones:
            body[heat_prop(bone)] = 0.0
            body_keys.key(f'["{heat_prop(bone)}"]', 0, frames, values[bone], group=bone)
    for mat in heat_materials(ob):
        v = values.get(mat.get(BODY_PROP))
        if v is None:
            continue
        linear = srgb_to_linear(heat_rgb(v))           # the material colour is scene-linear, as the ramp's stops
        mat_keys = _Keyer(mat, f"{name} {mat[BODY_PROP]}")
        for k in range(3):
            mat_keys.key("diffuse_color", k, frames, linear[:, k])
        mat_keys.key("diffuse_color", 3, frames, np.ones_like(v))


def switch_heat_source(ob: bpy.types.Object) -> None:
    """Re-key the heat map from the stored result after the panel's heat source changed."""
    st = ob.santos
    if st.result_text is None:
        return
    d = json.loads(st.result_text.as_string())
    if st.heat_source == 'CAPABLE' and not isinstance(d.get("ergonomics"), dict):
        return
    scene = bpy.context.scene
    key_heat(ob, d, rigmap_of(ob), frames_for(scene, np.asarray(d["times"], float)),
             str(d.get("task_name") or st.task_name), st.heat_source)
    show_heat(ob, st.show_heat)
    scene.frame_set(scene.frame_current)


def show_heat(ob: bpy.types.Object, on: bool) -> None:
    """Switch the armature's bones and body between the torque heat map and their plain colours (in the shaded
    materials by their switch node; in Workbench by muting the keyed viewport colours)."""
    if ob is None or ob.type != 'ARMATURE':
        return
    for pb in ob.pose.bones:
        pb.color.palette = 'CUSTOM' if on else 'DEFAULT'
    for mat in heat_materials(None):
        if mat.node_tree is not None and HEAT_SWITCH in mat.node_tree.nodes:
            mat.node_tree.nodes[HEAT_SWITCH].outputs[0].default_value = 1.0 if on else 0.0
    for mat in heat_materials(ob):
        ad = mat.animation_data
        curves = _action_fcurves(mat) if ad is not None and ad.action is not None else []
        for fc in curves:
            fc.mute = not on
        if not on:
            mat.diffuse_color = SKIN
