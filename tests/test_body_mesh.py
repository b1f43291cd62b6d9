# SPDX-License-Identifier: GPL-3.0-or-later
"""The human body mesh: its data built reproducibly from MakeHuman's CC0 files (tools/build_body_mesh.py), and
its fit to the bodies of the family (santos_addon/bodymesh.py, no bpy)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from santos_ergonomics.santos_addon.bodymesh import STATIC, BodyMeshError, body_mesh, mesh_data, weight_level
from santos_ergonomics.santos_addon.rigmap import load_rigmap
from santos_ergonomics.santos_addon.bodyrig import rig_file_for
from santos_ergonomics.solver.bodies import Body

ROOT = Path(__file__).resolve().parent.parent
TOOL = ROOT / "tools" / "build_body_mesh.py"


@pytest.fixture(scope="module")
def data() -> dict:
    r = subprocess.run([sys.executable, str(TOOL)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return mesh_data(str(ROOT / "santos_addon" / "data" / "body_mesh.npz"))


def test_the_data_is_reproducible_and_states_its_cc0_origin(data):
    sys.path.insert(0, str(TOOL.parent))
    import build_body_mesh as tool
    assert str(data["checksum"]) == tool.checksum(data)                           # arrays as written
    assert str(data["checksum"]) == (ROOT / "tools" / "body_mesh.sha256").read_text().strip()   # as built before
    assert "CC0" in str(data["license"]) and "MakeHuman" in str(data["license"])
    n = data["templates"].shape[2]
    assert 2000 < n < 6000 and data["face_vertices"].max() < n                    # a few thousand vertices
    assert np.allclose(data["regions"].sum(axis=1), 1.0, atol=1e-5)
    # the right hand's 15 finger bones, a share of the weight each, all on the right hand's vertices
    assert data["finger_weights"].shape == (n, 15) and (data["finger_weights"] >= 0).all()
    hand = data["regions"][:, list(data["region_names"]).index("r_hand")]
    assert (data["finger_weights"].sum(axis=1) <= hand + 1e-5).all() and (data["finger_weights"].sum(axis=0) > 1).all()


def test_a_missing_data_file_is_named(tmp_path):
    bad = tmp_path / "body_mesh.npz"
    with pytest.raises(BodyMeshError, match="missing"):
        mesh_data(str(bad))


@pytest.mark.parametrize("spec", ["female-5", "male-50", "male-95"])
def test_each_body_stands_on_its_floor_at_its_stature_with_its_joints_inside(data, tmp_path, spec):
    body = Body.from_spec(spec)
    rm = load_rigmap(rig_file_for(body, tmp_path))
    assert (rm.sex, rm.stature, rm.mass) == (body.sex, body.stature, body.mass)
    m = body_mesh(rm, data)
    seg = {s.name: s for s in rm.segments}
    head_top = seg["head_neck"].distal
    floor = head_top[1] - body.stature
    assert m.vertices[:, 1].min() == pytest.approx(floor, abs=0.01)            # the feet on the floor
    assert m.vertices[:, 1].max() == pytest.approx(head_top[1], abs=0.03)      # the head at its height
    assert np.allclose(m.weights.sum(axis=1), 1.0)
    static = m.weights[:, m.bones.index(STATIC)]
    assert (static[m.vertices[:, 1] < -0.4] > 0.999).all()                     # the legs (below the fingertips) never move
    # the elbow and wrist centres lie inside the arm: the mesh's vertices around each surround it
    for s in ("right_forearm", "right_hand"):
        c = seg[s].proximal
        near = m.vertices[np.linalg.norm(m.vertices - c, axis=1) < 0.06]
        assert len(near) >= 10 and np.linalg.norm(near.mean(axis=0) - c) < 0.02
    # the hand is closed about the grip point: every finger wraps it within 2.5 cm (the thumb 3.5 cm), none
    # reaches into it (a handle of at least 1 cm stays free), and the palm is within 3 cm
    F = data["finger_weights"].astype(float)
    for k in range(1, 6):
        dist = np.linalg.norm(m.vertices[F[:, 3 * (k - 1):3 * k].sum(axis=1) > 0.5] - rm.grip_rest, axis=1)
        assert 0.005 < dist.min() < (0.035 if k == 1 else 0.025), (k, dist.min())
    palm = (F.sum(axis=1) < 0.05) & (m.weights[:, m.bones.index("hand")] > 0.9)
    assert 0.005 < np.linalg.norm(m.vertices[palm] - rm.grip_rest, axis=1).min() < 0.03


def test_heavier_bodies_get_the_heavier_shape():
    assert weight_level(1.75, 55.0) < weight_level(1.75, 75.0) < weight_level(1.75, 100.0)
    assert weight_level(1.75, 1.75 ** 2 * 22.5) == pytest.approx(0.5)


@pytest.mark.parametrize("spec", ["female-5", "male-95"])
def test_corrective_shapes_unfold_every_dof_and_vanish_at_rest(data, tmp_path, spec):
    """With the corrective shapes blended as their drivers blend them, no face turns inside out at any of 41
    angles over each DOF's range from 10 % to 90 % (85 % for the waist's flexion: beyond it, 43 deg and more, the
    belly folds against the static pelvis where the lumbar's own skin must follow its bone rigidly; the last tenth
    of the shoulder's flexion and abduction, beyond 160 deg, folds too); the shapes are off at rest; each driver
    expression computes its shape's weight."""
    from santos_ergonomics.santos_addon import correctives as cm
    rm = load_rigmap(rig_file_for(Body.from_spec(spec), tmp_path))
    bm = body_mesh(rm, data)
    fixes = cm.correctives(bm, rm)
    assert fixes and all(len(f.vertices) == len(f.offsets) > 0 for f in fixes)
    mesh = cm._Mesh(bm, rm)
    every = np.arange(len(mesh.faces))
    folds = {}
    for c in rm.channels:
        wm = cm._moving_weight(mesh, rm, c)
        mine = [f for f in fixes if f.joint == c.joint]
        assert all(f.weight(0.0) == 0.0 for f in mine)
        span = c.upper - c.lower
        top = 0.85 if c.joint == "spine1_flexion" else 0.9
        for q in np.linspace(c.lower + 0.1 * span, c.lower + top * span, 41):
            d = np.zeros_like(mesh.V)
            for f in mine:
                d[f.vertices] += f.weight(q) * f.offsets
                v = c.sign * q
                got = eval(f.expression(), {"clamp": lambda x, a, b: min(max(x, a), b), "min": min, "v": v})
                assert got == pytest.approx(f.weight(q), abs=1e-12)
            X, _ = cm.posed(mesh, rm, c, q, wm, mesh.V + d)
            flipped = cm.flipped_faces(mesh, X, every, cm.expected_normals(mesh, rm, c, q, wm, every))
            if flipped.any():
                folds[(c.joint, round(float(np.degrees(q))))] = int(flipped.sum())
    assert not folds, folds


def test_corrective_shapes_are_made_once_per_body(data, tmp_path):
    """A rig rebuilt for the same body reuses its shapes; another body gets its own."""
    from santos_ergonomics.santos_addon import correctives as cm
    rm = load_rigmap(rig_file_for(Body.from_spec("male-50"), tmp_path))
    first = cm.correctives(body_mesh(rm, data), rm)
    assert cm.correctives(body_mesh(rm, data), rm) is first               # the mesh made again: the same shapes
    other_rm = load_rigmap(rig_file_for(Body.from_spec("female-50"), tmp_path))
    other = cm.correctives(body_mesh(other_rm, data), other_rm)
    assert other is not first and cm.correctives(body_mesh(other_rm, data), other_rm) is other
