# SPDX-License-Identifier: GPL-3.0-or-later
"""The rig file, its loader's validation, the DH derivation and the forward kinematics against the layout."""
from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from solver import DEFAULT_RIG, RigError, end_effector_position, forward_kinematics, load_model, point_position
from solver.kinematics import jacobian
from solver.model import parse_model

ROOT = Path(__file__).resolve().parent.parent
MODEL_DOC = ROOT / "docs" / "model.md"


@pytest.fixture(scope="module")
def doc() -> dict:
    return tomllib.loads(DEFAULT_RIG.read_text())


def test_model_api(model):
    assert model.n_dof == 21
    assert len(model.joint_names) == 21 and len(set(model.joint_names)) == 21
    assert model.joint_names[0] == "spine1_lateral_bending" and model.joint_names[-1] == "wrist_flexion"
    assert model.dh.shape == (21, 4)
    assert len(model.links) == 21
    for link in model.links:
        assert link.com.shape == (3,) and link.inertia.shape == (3, 3)
        assert np.allclose(link.inertia, link.inertia.T)
        assert np.all(np.linalg.eigvalsh(link.inertia) >= -1e-12)
    assert model.gravity.tolist() == [0.0, -9.81, 0.0]
    assert model.end_effector.shape == (3,)
    assert model.body_mass == 75.0
    # the paper's DOF meanings by index
    for i, word in [(1, "lateral_bending"), (2, "flexion"), (3, "axial_rotation"), (10, "lateral_bending"),
                    (12, "axial_rotation"), (13, "clavicle_flexion"), (14, "clavicle_abduction"),
                    (15, "shoulder_flexion"), (16, "shoulder_abduction"), (17, "shoulder_rotation"),
                    (18, "elbow_flexion"), (19, "forearm_pronation"), (20, "wrist_abduction"),
                    (21, "wrist_flexion")]:
        assert word in model.joint_names[i - 1]
    assert model.joint_index("elbow_flexion") == 18
    with pytest.raises(KeyError, match="unknown joint 'knee'"):
        model.joint_index("knee")


def test_model_is_immutable(model):
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError):
        model.dh[0, 0] = 1.0
    with pytest.raises(ValueError):
        model.links[17].com[0] = 1.0
    with pytest.raises(ValueError):
        model.joints[0].axis[0] = 0.0


def _layout_table() -> dict[str, np.ndarray]:
    """Rows of the joint-centre layout table in docs/model.md: name -> (x, y, z) in m."""
    text = MODEL_DOC.read_text()
    section = text.split("<!-- layout-table -->")[1]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\|\s*`([a-z0-9_]+)`\s*\|\s*([-\d.]+)\s*\|\s*([-\d.]+)\s*\|\s*([-\d.]+)\s*\|", line)
        if m:
            rows[m.group(1)] = np.array([float(m.group(k)) for k in (2, 3, 4)])
        elif rows and not line.startswith("|"):
            break
    return rows


def test_fk_of_neutral_posture_reproduces_documented_layout(model):
    """Every joint centre, every segment's centre of mass and the grip point, FK vs docs/model.md, 1 mm."""
    table = _layout_table()
    assert len(table) >= 21 + 1
    assert np.allclose(model.neutral, 0.0)          # the layout is drawn at the neutral posture
    frames = forward_kinematics(model, model.neutral)
    for j in model.joints:
        T = frames[j.index - 1]                        # joint j turns about z of DH frame j-1
        c = table[j.name]
        off = c - T[:3, 3]
        dist_to_axis = np.linalg.norm(off - np.dot(off, T[:3, 2]) * T[:3, 2])
        assert dist_to_axis < 1e-3, j.name
        assert np.allclose(T[:3, 2], j.axis, atol=1e-9), j.name
        assert np.allclose(c, j.centre, atol=5e-4), f"docs/model.md and the rig disagree on {j.name}"
    grip = end_effector_position(model, model.neutral)
    assert np.linalg.norm(grip - table["grip"]) < 1e-3
    # segment mass centres: the link COMs in DH frames map back to the layout's points
    doc = tomllib.loads(DEFAULT_RIG.read_text())
    for link in model.links:
        if link.mass == 0:
            continue
        segs = [s for s in doc["segment"] if s["name"] in link.segments]
        com_layout = sum(s["mass"] * np.array(s["com"]) for s in segs) / link.mass
        com_fk = point_position(model, model.neutral, link.index, link.com)
        assert np.linalg.norm(com_fk - com_layout) < 1e-3


def test_links_stay_rigid_in_any_posture(model, rng):
    """Distances between joint centres of one link (upper arm, forearm...) are the same in every posture."""
    frames0 = forward_kinematics(model, np.zeros(21))
    # each joint centre as a point fixed in the frame of the link it sits on (frame j-1)
    local = [frames0[j.index - 1][:3, :3].T @ (j.centre - frames0[j.index - 1][:3, 3]) for j in model.joints]

    def centres(q):
        return np.array([point_position(model, q, j.index - 1, local[j.index - 1]) for j in model.joints])

    c0 = centres(np.zeros(21))
    for _ in range(5):
        q = rng.uniform(model.lower, model.upper)
        c = centres(q)
        for a, b in [(14, 17), (17, 19), (19, 20), (12, 13)]:       # GH-elbow, elbow-wrist, SC-GH...
            assert abs(np.linalg.norm(c[a] - c[b]) - np.linalg.norm(c0[a] - c0[b])) < 1e-12
    assert abs(np.linalg.norm(c0[17] - c0[14]) - 0.283) < 1e-9         # de Leva upper arm, 1.75 m
    assert abs(np.linalg.norm(c0[19] - c0[17]) - 0.270) < 1e-9         # de Leva forearm


def test_masses_are_plausible(model):
    assert 35.0 < model.moving_mass < 45.0          # upper body above L5/S1: about half the body mass
    upper_arm = model.links[model.joint_index("shoulder_rotation") - 1]
    assert upper_arm.mass == pytest.approx(0.0271 * 75.0)


def test_reach_envelope(model, rng):
    """The numbers stated in docs/model.md: arm reach about the shoulder, overall envelope, paper targets."""
    q = rng.uniform(model.lower, model.upper, (20000, 21))
    p = end_effector_position(model, q)
    gh = model.joints[model.joint_index("shoulder_flexion") - 1].centre
    q_arm = q.copy()
    q_arm[:, :14] = 0.0
    r = np.linalg.norm(end_effector_position(model, q_arm) - gh, axis=1)
    assert r.max() <= 0.283 + 0.270 + 0.075 + 1e-9
    assert r.max() > 0.62
    assert 0.95 < p[:, 0].max() < 1.2               # forward, with the trunk flexed
    assert 1.05 < p[:, 1].max() < 1.25              # overhead grip above the waist
    assert -0.6 < p[:, 1].min() < -0.35             # below the waist, near the thigh
    # the paper's four task end points are reachable within the joint limits
    targets = [(0.40, -0.15, 0.30), (0.15, 0.40, 0.30), (0.60, 0.10, 0.30), (0.20, 0.10, 0.30)]
    for target in targets:
        sol = least_squares(
            lambda x: end_effector_position(model, x) - target, np.clip(np.full(21, 0.05), model.lower, model.upper),
            jac=lambda x: jacobian(model, x, 21, model.end_effector)[:3],
            bounds=(model.lower, model.upper))
        assert np.linalg.norm(sol.fun) < 1e-4, target


# --------------------------------------------------------------------------------------------------------
# Loader validation: each error names the joint and field
# --------------------------------------------------------------------------------------------------------

def _error(doc: dict) -> str:
    with pytest.raises(RigError) as info:
        parse_model(doc, DEFAULT_RIG)
    return str(info.value)


def test_valid_document_parses(doc):
    assert parse_model(copy.deepcopy(doc), DEFAULT_RIG).n_dof == 21


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["joint"].pop(), r"n_dof is 21 but the file has 20 joints"),
    (lambda d: d["model"].update(n_dof=22), r"n_dof is 22 but the file has 21 joints"),
    (lambda d: d["joint"][17].pop("stiffness"), r"joint 18 \(elbow_flexion\): missing field 'stiffness'"),
    (lambda d: d["joint"][4].pop("name"), r"joint 5: missing field 'name'"),
    (lambda d: d["joint"][2].update(lower=10.0, upper=-10.0),
     r"joint 3 \(spine1_axial_rotation\): lower limit 10 deg is above upper limit -10 deg"),
    (lambda d: d["joint"][17].update(torque_pos=math.nan),
     r"joint 18 \(elbow_flexion\): field 'torque_pos' must be finite"),
    (lambda d: d["joint"][17].update(torque_neg=0.0),
     r"joint 18 \(elbow_flexion\): field 'torque_neg' must be positive"),
    (lambda d: d["joint"][0].update(centre=[0.0, math.inf, 0.0]),
     r"joint 1 \(spine1_lateral_bending\): field 'centre'\[1\] must be finite"),
    (lambda d: d["joint"][0].update(axis=[0.0, 0.0]), r"joint 1 \(spine1_lateral_bending\): field 'axis' must be"),
    (lambda d: d["joint"][0].update(axis=[0.0, 0.0, 0.0]), r"field 'axis' must be a non-zero direction"),
    (lambda d: d["joint"][20].update(stiffness=-1.0), r"joint 21 \(wrist_flexion\): field 'stiffness' must not"),
    (lambda d: d["joint"][20].update(neutral=90.0), r"joint 21 \(wrist_flexion\): neutral angle 90 deg lies"),
    (lambda d: d["joint"][20].update(lower="low"), r"field 'lower' must be a number"),
    (lambda d: d["joint"][1].update(name="spine1_lateral_bending"), r"duplicate joint names"),
    (lambda d: d["joint"][1].update(name="Spine Flexion"), r"must be a snake_case identifier"),
    (lambda d: d["segment"][7].update(mass=0.0), r"segment 8 \(right_upper_arm\): field 'mass' must be positive"),
    (lambda d: d["segment"][7].update(mass=-2.0), r"segment 8 \(right_upper_arm\): field 'mass' must be positive"),
    (lambda d: d["segment"][0].update(mass=math.nan), r"segment 1 \(lumbar\): field 'mass' must be finite"),
    (lambda d: d["segment"][0].update(joint="knee"), r"segment 1 \(lumbar\): field 'joint' names unknown joint"),
    (lambda d: d["segment"][0].pop("com"), r"segment 1 \(lumbar\): missing field 'com'"),
    (lambda d: d["segment"][0].update(gyration=[-0.1, 0.1]), r"field 'gyration' must not be negative"),
    (lambda d: d["segment"][0].update(distal=[0.0, 0.0, 0.0]), r"'proximal' and 'distal' coincide"),
    (lambda d: d["model"].pop("body_mass"), r"\[model\]: missing field 'body_mass'"),
    (lambda d: d["model"].update(body_mass=0.0), r"\[model\]: field 'body_mass' must be positive"),
    (lambda d: d["model"].update(gravity=[0.0, math.nan, 0.0]), r"\[model\]: field 'gravity'\[1\] must be finite"),
    (lambda d: d["model"].update(base_x_axis=[1.0, 0.0, 0.0]), r"base_x_axis must be normal"),
    (lambda d: d.pop("end_effector"), r"missing table \[end_effector\]"),
    (lambda d: d["end_effector"].update(x_axis=[1.0, 0.0, 0.0]), r"x_axis must not be parallel"),
    (lambda d: d.update(schema="santos-rig/0"), r"field 'schema' must be 'santos-rig/1'"),
    (lambda d: d.pop("segment"), r"no \[\[segment\]\] entries"),
])
def test_validation_errors(doc, mutate, message):
    d = copy.deepcopy(doc)
    mutate(d)
    assert re.search(message, _error(d)), _error(d)


def test_file_errors(tmp_path):
    with pytest.raises(RigError, match="rig file not found"):
        load_model(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = 'santos-rig/1'\n[model\n")
    with pytest.raises(RigError, match="bad.toml: not a valid TOML file"):
        load_model(bad)
    nan = tmp_path / "nan.toml"
    nan.write_text(DEFAULT_RIG.read_text().replace("mass = 8.50", "mass = nan"))
    with pytest.raises(RigError, match=r"nan.toml: segment 1 \(lumbar\): field 'mass' must be finite"):
        load_model(nan)
    assert issubclass(RigError, ValueError)


def test_a_rig_file_parsed_before_gives_the_same_model_until_its_bytes_change(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(DEFAULT_RIG.read_text())
    first = load_model(rig)
    assert load_model(rig) is first                       # the same bytes: parsed once (a warm process)
    rig.write_text(DEFAULT_RIG.read_text().replace("mass = 8.50", "mass = 9.50"))
    edited = load_model(rig)
    assert edited is not first and edited.sha256 != first.sha256
    assert sum(l.mass for l in edited.links) == pytest.approx(sum(l.mass for l in first.links) + 1.0)
    rig.write_text("schema = 'santos-rig/1'\n[model\n")    # a file that breaks after a good load still fails
    with pytest.raises(RigError, match="rig.toml: not a valid TOML file"):
        load_model(rig)
    rig.unlink()
    with pytest.raises(RigError, match="rig file not found"):
        load_model(rig)


def test_rig_hash_and_path(model):
    import hashlib
    assert model.sha256 == hashlib.sha256(DEFAULT_RIG.read_bytes()).hexdigest()
    assert model.path == DEFAULT_RIG


def test_docs_dh_table_is_current(model):
    """docs/model.md shows exactly what `python -m solver dh` prints for the rig file."""
    from solver.cli import dh_table_markdown
    section = MODEL_DOC.read_text().split("<!-- dh-table -->")[1].strip()
    lines = []
    for line in section.splitlines():
        if not line.startswith("|"):
            break
        lines.append(line)
    assert "\n".join(lines) == dh_table_markdown(model)
