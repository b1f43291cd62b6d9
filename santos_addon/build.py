# SPDX-License-Identifier: GPL-3.0-or-later
"""Builds the Santos armature and its body from the rig file (through rigmap.py), at the 3D cursor.

One bone per joint group (rigmap), Euler rotation mode per bone so that each channel is one DOF, unused channels
locked, and a bone that never moves (STATIC_BONE) for the pelvis and legs. The body, either:
- 'HUMAN' (default): MakeHuman's CC0 body shaped and fitted to the rig (bodymesh.py), one mesh skinned to the
  bones with an Armature modifier (preserve volume) and one subdivision level. Each face takes the material of
  its vertices' main bone, so the heat colours follow the segments on one continuous surface (no cracks, no
  seams); the static faces are plain skin.
- 'SIMPLE': one capsule per body segment, parented to its bone, sized from the segment's mass (a cylinder of
  density 1000 kg/m^3): fast, for old machines.
Both colour their bones' parts with the rig's own heat material per bone (bone_material): a copy of the shared
heat map reading the body object's santos_heat_<bone> (Eevee, Cycles), with the colour keyed as the material's
viewport colour too (Workbench's Material colour); keying.py keys both.
"""
from __future__ import annotations

import math
import uuid
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .colormap import STOPS, srgb_to_linear
from .rigmap import RigMap, load_rigmap, to_blender

__all__ = ["build_rig", "build_body", "body_objects", "heat_material", "bone_material", "heat_materials", "heat_prop",
           "capsule", "MATERIAL", "RATIO_PROP", "HEAT_SWITCH", "STATIC_BONE", "BODY_PROP", "RIG_PROP", "DISPLAYS",
           "SKIN"]

MATERIAL = "Santos heat map"
RATIO_PROP = "santos_torque_ratio"     # per pose bone: worst |tau| / tau_max over its DOFs, keyed per frame
HEAT_PROP = "santos_heat"              # heat_prop(bone): per body object, the bone's heat value in [0, 1] (keying.py)
HEAT_SWITCH = "Heat map on"            # the material's value node: 1 heat colours, 0 plain
SKIN = (0.80, 0.62, 0.50, 1.0)
SKIN_MATERIAL = "Santos skin"          # plain skin: the body's static piece
STATIC_BONE = "santos_static"          # a bone that never moves: the pelvis and legs deform with it
BODY_PROP = "santos_bone"              # per heat material: the bone whose heat colours it
RIG_PROP = "santos_rig"                # per heat material: the rig_id of the armature that owns it
DISPLAYS = ('HUMAN', 'SIMPLE')


def capsule(p0: np.ndarray, p1: np.ndarray, radius: float, sides: int = 16, rings: int = 4
            ) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Vertices (k, 3) and quad/triangle faces of a capsule from p0 to p1 (any frame, m)."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    w = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    u = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    # latitude rings: the bottom cap from the pole up to the equator, then the top cap
    lat = [(-math.pi / 2 + math.pi / 2 * k / rings, p0) for k in range(1, rings + 1)]
    lat += [(math.pi / 2 * k / rings, p1) for k in range(0, rings)]
    verts = [p0 - radius * w]
    for phi, c in lat:
        for s in range(sides):
            a = 2 * math.pi * s / sides
            verts.append(c + radius * (math.cos(phi) * (math.cos(a) * u + math.sin(a) * v) + math.sin(phi) * w))
    verts.append(p1 + radius * w)
    faces: list[tuple[int, ...]] = []
    n_rings = len(lat)
    for s in range(sides):
        faces.append((0, 1 + (s + 1) % sides, 1 + s))
    for r in range(n_rings - 1):
        a0, a1 = 1 + r * sides, 1 + (r + 1) * sides
        for s in range(sides):
            faces.append((a0 + s, a0 + (s + 1) % sides, a1 + (s + 1) % sides, a1 + s))
    top, last = len(verts) - 1, 1 + (n_rings - 1) * sides
    for s in range(sides):
        faces.append((last + s, last + (s + 1) % sides, top))
    return np.array(verts), faces


def heat_prop(bone: str) -> str:
    """The body object's custom property holding `bone`'s heat value in [0, 1], read by its heat material."""
    return f"{HEAT_PROP}_{bone}"


def heat_material() -> bpy.types.Material:
    """The shared heat map: an object's keyed santos_heat through the viridis ramp, or plain skin (the template
    of every bone's material, the panel's colour scale and the renders' legend)."""
    mat = bpy.data.materials.get(MATERIAL)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL)
    mat.diffuse_color = SKIN
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == 'BSDF_PRINCIPLED')
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.name = attr.label = "Heat value"
    attr.attribute_type, attr.attribute_name = 'OBJECT', HEAT_PROP
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.name = ramp.label = "Heat (viridis)"
    els = ramp.color_ramp.elements
    while len(els) > 1:
        els.remove(els[-1])
    for i, (pos, rgb) in enumerate(STOPS):
        el = els[0] if i == 0 else els.new(pos)
        el.position = pos
        el.color = (*srgb_to_linear(np.array(rgb)).tolist(), 1.0)
    switch = nt.nodes.new("ShaderNodeValue")
    switch.name = switch.label = HEAT_SWITCH
    switch.outputs[0].default_value = 1.0
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = 'RGBA'
    ins = {s.identifier: s for s in mix.inputs}
    ins["A_Color"].default_value = SKIN
    nt.links.new(switch.outputs[0], ins["Factor_Float"])
    nt.links.new(attr.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], ins["B_Color"])
    out = {s.identifier: s for s in mix.outputs}
    nt.links.new(out["Result_Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.6
    for node, x in ((attr, -900), (ramp, -650), (switch, -650), (mix, -300)):
        node.location = (x, 300 if node is not switch else 0)
    return mat


def bone_material(ob: bpy.types.Object, bone: str) -> bpy.types.Material:
    """The armature `ob`'s own heat material for `bone` (made on first use): the heat map reading the body
    object's heat_prop(bone), its viewport colour skin until keyed."""
    rig = ob.santos.rig_id
    for mat in bpy.data.materials:
        if mat.get(RIG_PROP) == rig and mat.get(BODY_PROP) == bone:
            return mat
    mat = heat_material().copy()
    mat.name = f"{ob.name} heat {bone}"
    mat[RIG_PROP], mat[BODY_PROP] = rig, bone
    mat.node_tree.nodes["Heat value"].attribute_name = heat_prop(bone)
    mat.node_tree.nodes[HEAT_SWITCH].outputs[0].default_value = \
        heat_material().node_tree.nodes[HEAT_SWITCH].outputs[0].default_value
    mat.diffuse_color = SKIN
    return mat


def heat_materials(ob: bpy.types.Object | None = None) -> list[bpy.types.Material]:
    """The heat materials of armature `ob` (every rig's, and the shared template, for None)."""
    if ob is None:
        return [m for m in bpy.data.materials if m.name == MATERIAL or RIG_PROP in m]
    return [m for m in bpy.data.materials if m.get(RIG_PROP) == ob.santos.rig_id]


def _segment_radius(mass: float, length: float) -> float:
    """Radius (m) of a water-density cylinder of this mass and length, within 2-15 cm."""
    return float(np.clip(math.sqrt(mass / (1000.0 * math.pi * max(length, 0.05))), 0.02, 0.15))


def skin_material() -> bpy.types.Material:
    mat = bpy.data.materials.get(SKIN_MATERIAL)
    if mat is None:
        mat = bpy.data.materials.new(SKIN_MATERIAL)
        mat.diffuse_color = SKIN
        mat.use_nodes = True
        bsdf = next(n for n in mat.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')
        bsdf.inputs["Base Color"].default_value = SKIN
    return mat


def build_rig(context: bpy.types.Context, rig_path: str | Path | None = None, name: str = "Santos",
              display: str = 'HUMAN') -> bpy.types.Object:
    """A new Santos armature with its body (display 'HUMAN' or 'SIMPLE') at the 3D cursor; it becomes the active
    object (in Object mode)."""
    rm: RigMap = load_rigmap(rig_path)
    arm = bpy.data.armatures.new(name)
    arm.display_type = 'OCTAHEDRAL'
    ob = bpy.data.objects.new(name, arm)
    context.collection.objects.link(ob)
    ob.location = context.scene.cursor.location
    ob.show_in_front = True
    view_layer = context.view_layer
    if context.object is not None and context.object.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    for other in context.selected_objects:
        other.select_set(False)
    view_layer.objects.active = ob
    ob.select_set(True)

    bpy.ops.object.mode_set(mode='EDIT')
    try:
        for b in rm.bones:
            eb = arm.edit_bones.new(b.name)
            eb.head = Vector(to_blender(b.head))
            eb.tail = Vector(to_blender(b.tail))
            eb.align_roll(Vector(to_blender(b.rest[:, 2])))
            eb.use_deform = True
            if b.parent is not None:
                eb.parent = arm.edit_bones[b.parent]
                eb.use_connect = False
        eb = arm.edit_bones.new(STATIC_BONE)         # no parent, no channels: the pelvis and legs
        root = rm.bones[0].head
        eb.head, eb.tail = Vector(to_blender(root)), Vector(to_blender(root - np.array([0.0, 0.1, 0.0])))
        eb.use_deform = True
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')

    pb = ob.pose.bones[STATIC_BONE]
    pb.lock_rotation, pb.lock_location, pb.lock_scale = (True,) * 3, (True,) * 3, (True,) * 3
    pb.lock_rotation_w = True
    ob.data.bones[STATIC_BONE].hide = True
    for b in rm.bones:
        pb = ob.pose.bones[b.name]
        pb.rotation_mode = b.rotation_mode
        used = {c.axis for c in b.channels}
        pb.lock_rotation = [a not in used for a in range(3)]
        pb.lock_location = (True, True, True)
        pb.lock_scale = (True, True, True)

    st = ob.santos
    st.is_rig = True
    st.rig_id = uuid.uuid4().hex
    st.rig_file = str(rm.path)
    build_body(context, ob, rm, display)
    return ob


def body_objects(ob: bpy.types.Object) -> list[bpy.types.Object]:
    """The body objects (the human mesh, or the capsules) of a Santos armature."""
    return [c for c in ob.children if "santos_segment" in c]


def build_body(context: bpy.types.Context, ob: bpy.types.Object, rm: RigMap | None = None,
               display: str = 'HUMAN') -> str:
    """(Re)build the armature's body as `display`; returns the display built ('SIMPLE' where the human mesh data
    is missing: bodymesh.BodyMeshError's message goes to the console)."""
    rm = rm or load_rigmap(ob.santos.rig_file or None)
    for child in body_objects(ob):
        me = child.data
        bpy.data.objects.remove(child)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)
    where = ob.users_collection[0] if ob.users_collection else context.collection
    if display == 'HUMAN':
        from .bodymesh import BodyMeshError, body_mesh
        try:
            bm = body_mesh(rm)
        except BodyMeshError as e:
            print(f"Santos: {e}; showing the simple body")
            display = 'SIMPLE'
        else:
            from .correctives import correctives
            _human(ob, bm, where, correctives(bm, rm))
    if display == 'SIMPLE':
        _capsules(ob, rm, where)
    ob.santos["body_display_built"] = display      # what is built: the display property's update compares with it
    ob.santos.body_display = display
    return display


def _corrective_keys(body: bpy.types.Object, ob: bpy.types.Object, V: np.ndarray, fixes: tuple) -> None:
    """A shape key per corrective shape (its offsets on the rest mesh V, armature space) with its driver."""
    if not fixes:
        return
    body.shape_key_add(name="Basis", from_mix=False)
    for fix in fixes:
        key = body.shape_key_add(name=f"fix {fix.joint} {math.degrees(fix.angle):.0f}", from_mix=False)
        co = V.copy()
        co[fix.vertices] += to_blender(fix.offsets)
        key.data.foreach_set("co", co.ravel())
        drv = key.driver_add("value").driver
        drv.type = 'SCRIPTED'
        var = drv.variables.new()
        var.name, var.type = "v", 'SINGLE_PROP'
        var.targets[0].id = ob
        var.targets[0].data_path = f'pose.bones["{fix.bone}"].rotation_euler[{fix.axis}]'
        drv.expression = fix.expression()


def _capsules(ob: bpy.types.Object, rm: RigMap, where: bpy.types.Collection) -> None:
    name = ob.name
    for s in rm.segments:
        bone = rm.bone(s.bone)
        length = float(np.linalg.norm(s.distal - s.proximal))
        radius = _segment_radius(s.mass, length)
        verts, faces = capsule(s.proximal, s.distal, radius)
        local = (verts - bone.head) @ bone.rest        # bone-local coordinates: rest^T (v - head)
        me = bpy.data.meshes.new(f"{name} {s.name}")
        me.from_pydata(local.tolist(), [], faces)
        me.materials.append(bone_material(ob, s.bone))
        me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
        seg = bpy.data.objects.new(f"{name} {s.name}", me)
        where.objects.link(seg)
        seg.parent = ob
        seg.parent_type = 'BONE'
        seg.parent_bone = s.bone
        seg.matrix_parent_inverse = Matrix.Identity(4)
        seg.matrix_basis = Matrix.Translation((0.0, -bone.length, 0.0))   # bone parents sit at the tail
        seg.hide_select = True
        seg["santos_segment"] = s.name
        seg[heat_prop(s.bone)] = 0.0


def _human(ob: bpy.types.Object, bm, where: bpy.types.Collection, fixes: tuple = ()) -> None:
    """The skinned human body (a bodymesh.BodyMesh) as one mesh parented to the armature: a vertex group per bone,
    a material slot per bone (its heat material; the static faces plain skin), and a shape key per corrective
    shape (correctives.Corrective), driven by its DOF's channel."""
    from .bodymesh import STATIC
    V = to_blender(bm.vertices)
    sizes, flat = bm.face_sizes, bm.face_vertices
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    me = bpy.data.meshes.new(f"{ob.name} body")
    me.from_pydata(V.tolist(), [], [flat[a:a + k].tolist() for a, k in zip(starts, sizes)])
    slot = {}
    for col, bone in enumerate(bm.bones):
        me.materials.append(skin_material() if bone == STATIC else bone_material(ob, bone))
        slot[col] = len(me.materials) - 1
    me.polygons.foreach_set("material_index", [slot[c] for c in bm.face_bones.tolist()])
    me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
    body = bpy.data.objects.new(f"{ob.name} body", me)
    where.objects.link(body)
    body.parent = ob
    body.matrix_parent_inverse = Matrix.Identity(4)
    for k, b in enumerate(bm.bones):
        nz = np.flatnonzero(bm.weights[:, k] > 1e-6)
        vg = body.vertex_groups.new(name=STATIC_BONE if b == STATIC else b)
        for i in nz:
            vg.add([int(i)], float(bm.weights[i, k]), 'REPLACE')
        if b != STATIC:
            body[heat_prop(b)] = 0.0
    _corrective_keys(body, ob, V, fixes)
    mod = body.modifiers.new("Armature", 'ARMATURE')
    mod.object, mod.use_deform_preserve_volume = ob, True
    sub = body.modifiers.new("Subdivision", 'SUBSURF')
    sub.levels = sub.render_levels = 1
    body.color = SKIN
    body.hide_select = True
    body["santos_segment"] = "body"
