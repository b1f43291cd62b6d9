# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's bpy-free parts: the rig mapping against the solver's model, the colour scale, the plain-words task
checks, and the solver job (a real child process)."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from santos_ergonomics.santos_addon.colormap import STOPS, heat_rgb, srgb_to_linear
from santos_ergonomics.santos_addon.service import Service
from santos_ergonomics.santos_addon.rigmap import B, RigMapError, from_blender, load_rigmap, to_blender
from santos_ergonomics.santos_addon.taskfile import Target, TaskSettings, build_task, problems


def test_rigmap_agrees_with_the_solvers_model(model):
    rm = load_rigmap()
    assert rm.joint_names == model.joint_names
    for c, j in zip(rm.channels, model.joints):
        b = rm.bone(c.bone)
        assert np.allclose(b.head, j.centre)
        axis = np.zeros(3)
        axis[c.axis] = c.sign
        assert np.allclose(b.rest @ axis, j.axis, atol=1e-9)          # the channel's axis is the joint's axis
        assert (c.torque_pos, c.torque_neg) == (j.torque_pos, j.torque_neg)
    assert np.allclose(np.linalg.det(B), 1.0) and np.allclose(from_blender(to_blender(np.eye(3))), np.eye(3))
    assert np.allclose(to_blender([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0])   # forward is Blender's -Y


def test_rigmap_rejects_bones_that_do_not_fit_the_joints(tmp_path):
    from solver.model import DEFAULT_RIG
    text = DEFAULT_RIG.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('joints = ["elbow_flexion", "forearm_pronation"]', 'joints = ["elbow_flexion"]'))
    with pytest.raises(RigMapError, match="next ones in the chain"):
        load_rigmap(bad)
    bad.write_text(text.replace('joints = ["wrist_abduction", "wrist_flexion"]', 'joints = ["wrist_abduction", "knee"]'))
    with pytest.raises(RigMapError, match="unknown joint 'knee'"):
        load_rigmap(bad)
    with pytest.raises(RigMapError, match="not found"):
        load_rigmap(tmp_path / "missing.toml")


def test_colour_scale_is_viridis_clamped():
    assert np.allclose(heat_rgb(0.0), STOPS[0][1]) and np.allclose(heat_rgb(1.0), STOPS[-1][1])
    assert np.allclose(heat_rgb(7.0), STOPS[-1][1]) and np.allclose(heat_rgb(np.nan), STOPS[0][1])
    lum = [0.2126 * r + 0.7152 * g + 0.0722 * b for r, g, b in srgb_to_linear(heat_rgb(np.linspace(0, 1, 11)))]
    assert np.all(np.diff(lum) > 0)                                    # brighter with more torque


def _settings(**kw) -> TaskSettings:
    base = dict(name="t", duration=2.0, time_step=0.04,
                targets=[Target("Start", 0.0, np.array([0.4, -0.15, 0.3])), Target("End", 2.0, np.array([0.15, 0.4, 0.3]))])
    base.update(kw)
    return TaskSettings(**base)


@pytest.mark.parametrize("change, words", [
    ({"duration": 0.0}, "duration must be longer than 0 s"),
    ({"time_step": 0.03}, "whole number of output steps"),
    ({"targets": []}, "Add a start and an end target"),
    ({"targets": [Target("A", 0.0, np.array([0.4, 0.0, 0.3])), Target("B", 0.0, np.array([0.3, 0.0, 0.3]))]},
     "are both at 0 s"),
    ({"targets": [Target("A", 0.0, np.array([0.4, 0.0, 0.3])), Target("B", 3.0, np.array([0.3, 0.0, 0.3]))]},
     "outside the motion"),
    ({"targets": [Target("A", 0.0, np.array([0.4, 0.0, 0.3])), Target("Far", 2.0, np.array([2.0, 0.0, 0.0]))]},
     "'Far' is 2.00 m from Santos's waist"),
    ({"targets": [Target("A", 0.0, np.array([0.4, 0.0, 0.3])), Target("#2", 2.0, None)]}, "has no object"),
    ({"mass": float("nan")}, "held mass"),
    ({"path_points": np.array([[0.4, -0.15, 0.3], [0.15, 0.4, 0.3]]), "path_times": (0.0, 2.0),
      "path_tolerance": 0.0}, "path tolerance must be between 0 and 100 mm"),
])
def test_task_problems_in_plain_words(change, words):
    found = problems(_settings(**change), 1.35)
    assert any(words in m for m in found), found


def test_a_good_task_has_no_problems_and_the_solver_accepts_it(tmp_path):
    from solver import Task
    s = _settings(mass=1.0, force=np.array([0.0, 0.0, 5.0]))
    assert problems(s, 1.35) == []
    task = Task.from_dict(build_task(s))
    assert len(task.loads) == 2 and task.duration == 2.0


def test_a_free_pace_curve_is_thinned_within_its_tolerance():
    """At a free pace the curve's tessellated points are thinned to a polyline within a quarter of the tolerance
    of every one of them, and the tolerance sent is three quarters: the grip then stays within the tolerance of the
    drawn curve. A straight run becomes one segment; at the given pace every point stays, with its time."""
    from solver import Task
    arc = np.linspace(0.0, np.pi / 2, 49)
    line = np.column_stack([np.full(25, 0.45), -np.linspace(0.2, 0.0, 25), np.full(25, 0.3)])
    bend = np.column_stack([0.3 + 0.15 * np.cos(arc), 0.15 * np.sin(arc), np.full_like(arc, 0.3)])
    pts = np.vstack([line, bend[1:]])            # 24 segments straight, then on into a quarter circle of 15 cm
    given = build_task(_settings(path_points=pts, path_times=(0.0, 2.0), path_tolerance=0.004))
    free = build_task(_settings(path_points=pts, path_times=(0.0, 2.0), path_tolerance=0.004, path_pace="free"))
    assert len(given["path"]["points"]) == len(pts) and given["path"]["tolerance"] == 0.004
    kept = np.asarray(free["path"]["points"])
    assert 4 < len(kept) < 20 and free["path"]["tolerance"] == pytest.approx(0.003)
    assert np.linalg.norm(kept[1] - kept[0]) >= 0.2                   # the straight run (20 cm): in one segment
    seg_a, seg_d = kept[:-1], np.diff(kept, axis=0)
    s = np.clip(np.einsum("psk,sk->ps", pts[:, None] - seg_a[None], seg_d) / np.sum(seg_d ** 2, axis=1), 0.0, 1.0)
    off = np.linalg.norm(pts[:, None] - seg_a[None] - s[..., None] * seg_d[None], axis=2).min(axis=1)
    assert off.max() <= 0.001 + 1e-12
    assert np.all(np.isin(free["path"]["times"], given["path"]["times"]))
    assert Task.from_dict(free).path.pace == "free"


def test_the_service_reports_the_solvers_own_error(tmp_path):
    task = build_task(_settings())
    task["duration"] = -1.0                                      # invalid, caught by the solver
    svc = Service(python=sys.executable, python_args=("-I",), log_dir=tmp_path)
    try:
        req = svc.solve(task)
        assert req.wait(timeout=120) == 2
        assert "duration" in req.failure()
        assert svc.alive                                         # a bad task does not end the service
    finally:
        svc.stop()
    assert not svc.alive