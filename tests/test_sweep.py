# SPDX-License-Identifier: GPL-3.0-or-later
"""The sweep file (santos-sweep/1): axis paths, grid and zip, stable case ids, clear errors before anything runs,
the plan, the case files' checks and the reports. No cluster here: tests/test_sweep_cluster.py runs real ones."""
from __future__ import annotations

import copy
import csv
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from solver.sweep import Sweep, SweepError
from solver.sweep.case import CaseFileError, read_case, write_case
from solver.sweep.report import write_reports
from solver.sweep.spec import parse_path

ROOT = Path(__file__).resolve().parent.parent
TASK = {"name": "reach", "duration": 1.0, "time_step": 0.1,
        "waypoints": [{"time": 0.0, "position": [0.4, -0.15, 0.3]}, {"time": 1.0, "position": [0.3, 0.3, 0.3]}],
        "loads": [{"link": 21, "point": "grip", "mass": 1.0}], "options": {"control_points": 5}}
SWEEP = {"schema": "santos-sweep/1", "name": "shelf", "task": TASK, "bodies": ["female-5", "male-95"],
         "axes": {"waypoints[-1].position[1]": [0.2, 0.3, 0.4], "loads[0].mass": [1, 5]}}


def sweep(**changes) -> Sweep:
    d = copy.deepcopy(SWEEP)
    d.update(changes)
    return Sweep.from_dict(d)


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_parse_path():
    assert parse_path("waypoints[-1].position[1]") == ["waypoints", -1, "position", 1]
    assert parse_path("duration") == ["duration"]
    for bad in ("", ".duration", "loads[0]mass", "loads[x]", "[0].mass", "a..b"):
        with pytest.raises(SweepError, match="axis"):
            parse_path(bad)


def test_grid_and_zip_make_every_case_with_its_values_applied():
    s = sweep()
    assert len(s.cases) == 3 * 2 * 2 and len(s.points) == 6 and s.body_names == ["female-5", "male-95"]
    c = next(c for c in s.cases if c.values == (0.4, 5) and c.body == "male-95")
    assert c.task["waypoints"][-1]["position"] == [0.3, 0.4, 0.3] and c.task["loads"][0]["mass"] == 5
    assert c.task["body"] == {"sex": "male", "percentile": 95.0}
    assert TASK["waypoints"][-1]["position"][1] == 0.3                    # the base task is not changed
    z = sweep(axes={"waypoints[-1].position[1]": [0.2, 0.3], "loads[0].mass": [1, 5]}, combine="zip")
    assert [c.values for c in z.cases[::2]] == [(0.2, 1), (0.3, 5)]


def test_a_sweep_over_the_paths_tolerance_gives_each_case_the_control_points_its_pace_needs():
    """With the control points left to the task ("auto"), each case's count comes from its own path: a tighter tube
    needs more; an axis may also set the count or "auto"; the time estimate uses the count of each case."""
    from solver.sweep.run import estimate_case_s
    task = copy.deepcopy(TASK)
    task.update(duration=3.0, time_step=0.04)
    task["waypoints"][-1]["time"] = 3.0
    task["options"] = {"control_points": "auto"}
    a, b = task["waypoints"][0]["position"], task["waypoints"][-1]["position"]
    task["path"] = {"times": [0.0, 3.0], "points": [a, b], "tolerance": 0.01}
    s = sweep(task=task, bodies=["female-5"], axes={"path.tolerance": [0.01, 0.005, 0.002]})
    counts = [c.control_points for c in s.cases]
    assert counts[0] < counts[1] < counts[2] and all(c.task["options"]["control_points"] == "auto" for c in s.cases)
    assert estimate_case_s(s.cases[2]) > estimate_case_s(s.cases[0])
    s = sweep(axes={"options.control_points": [6, "auto"]}, bodies=["female-5"])
    assert [c.control_points for c in s.cases] == [6, 8]


def test_duration_scales_the_task_times():
    s = sweep(axes={"duration": [0.5, 2.0]})
    short = next(c for c in s.cases if c.values == (0.5,))
    assert short.task["duration"] == 0.5 and [w["time"] for w in short.task["waypoints"]] == [0.0, 0.5]
    assert short.samples == 6


def test_case_ids_are_stable_and_made_from_the_content():
    a, b = sweep(), sweep()
    assert [c.id for c in a.cases] == [c.id for c in b.cases]
    assert len({c.id for c in a.cases}) == len(a.cases)
    # the same case in another sweep (other axes order, an extra value, 1 written as 1.0) has the same id
    other = sweep(axes={"loads[0].mass": [1.0, 5, 9], "waypoints[-1].position[1]": [0.4, 0.3, 0.2]})
    ids = {(c.body, c.task["waypoints"][-1]["position"][1], c.task["loads"][0]["mass"]): c.id for c in other.cases}
    for c in a.cases:
        assert ids[(c.body, c.values[0], float(c.values[1]))] == c.id


@pytest.mark.parametrize("change, message", [
    ({"axes": {"waypoints[5].position[1]": [0.2]}}, r"axis 'waypoints\[5\].position\[1\]': waypoints has 2 entries"),
    ({"axes": {"loads[0].weight": [1]}}, r"loads\[0\] has no field 'weight' \(fields: .*mass"),
    ({"axes": {"shelf_height": [1]}}, r"the task has no field 'shelf_height'"),
    ({"axes": {"loads[0].mass": []}}, r"axis 'loads\[0\].mass' has no values"),
    ({"axes": {}}, r"'axes' is empty"),
    ({"axes": {"loads[0].mass": 5}}, r"its values must be a list"),
    ({"axes": {"loads[0].mass": [1, "heavy"]}}, r"value \"heavy\" is not of the field's kind"),
    ({"axes": {"waypoints[-1].position": [[0.3, 0.2]]}}, r"not of the field's kind"),
    ({"axes": {"loads[0].mass": [1, 1]}}, r"lists a value twice"),
    ({"axes": {"loads[0].mass": [-2]}}, r"the case with loads\[0\].mass = -2: .*mass"),
    ({"axes": {"body": ["male-50"]}}, r"'body' cannot be an axis \(list the bodies"),
    ({"axes": {"waypoints[1].position[1]": [0.1], "waypoints[-1].position": [[0, 0, 0]]}}, r"change the same field"),
    ({"axes": {"loads[0].mass": [1, 2], "duration": [1]}, "combine": "zip"}, r"as many values each"),
    ({"combine": "diagonal"}, r"'combine' must be one of grid, zip"),
    ({"bodies": ["female-200"]}, r"bodies\[0\]: "),
    ({"bodies": ["female-5", "female-5"]}, r"lists a body twice"),
    ({"bodies": "female-5"}, r"'bodies' must be a list"),
    ({"schema": "santos-sweep/9"}, r"'schema' must be 'santos-sweep/1'"),
    ({"task": {"duration": 1}}, r"task: .*waypoints"),
    ({"task": 7}, r"'task' must be a task object or the path"),
    ({"extra": 1}, r"unknown field\(s\) extra"),
    ({"accommodation": {"strength_band": "blue"}}, r"accommodation.strength_band"),
])
def test_bad_sweeps_are_refused_naming_the_problem(change, message):
    with pytest.raises(SweepError, match=message):
        sweep(**change)


def test_bad_sweep_file_exits_2_before_anything_runs(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**SWEEP, "axes": {"loads[3].mass": [1]}}))
    out = tmp_path / "out"
    r = run("sweep", str(bad), "-o", str(out))
    assert r.returncode == 2 and "bad.json: axis 'loads[3].mass': loads has 1 entries" in r.stderr, r.stderr
    assert not out.exists()
    for text, message in (("{", "not valid JSON"), (None, "sweep file not found")):
        p = tmp_path / "broken.json"
        p.unlink(missing_ok=True)
        if text is not None:
            p.write_text(text)
        r = run("sweep", str(p), "-o", str(out))
        assert r.returncode == 2 and message in r.stderr and not out.exists(), r.stderr
    r = run("sweep", str(bad), "--workers", "0")
    assert r.returncode == 2


def test_task_file_relative_to_the_sweep_and_the_plan(tmp_path):
    (tmp_path / "tasks").mkdir()
    (tmp_path / "tasks" / "reach.json").write_text(json.dumps({"schema": "santos-task/1", **TASK}))
    p = tmp_path / "sweep.json"
    p.write_text(json.dumps({**SWEEP, "task": "tasks/reach.json"}))
    r = run("sweep", "--plan", str(p), "--workers", "4")
    assert r.returncode == 0, r.stderr
    assert "12 cases = 6 design points (grid of waypoints[-1].position[1] (3), loads[0].mass (2)) x 2 bodies" \
        in r.stdout
    assert "on 4 workers" in r.stdout and r.stdout.count("to solve") == 12
    assert not (tmp_path / "out").exists()


def test_case_files_are_checked_and_reports_written(tmp_path):
    s = sweep(axes={"loads[0].mass": [1, 5]})
    ok = {"energy_J": 100.0, "peak_torque_pct": 40.0, "peak_joint": "elbow_flexion", "min_capable_pct": 99.5,
          "min_capable_joint": "elbow", "min_capable_band": "green", "rula_max": 3, "rula_action_level": 2,
          "l5s1_peak_N": 900.0, "l5s1_band": "ok"}
    (tmp_path / "cases").mkdir()
    (tmp_path / "results").mkdir()
    answers = [
        {"status": "ok", "failure": None, "reason": "", "outcomes": ok, "result": {"schema": "santos-result/1"}},
        {"status": "ok", "failure": None, "reason": "", "outcomes": {**ok, "rula_action_level": 3},
         "result": {"schema": "santos-result/1"}},
        {"status": "failed", "failure": "beyond strength", "reason": "beyond its strength: elbow_flexion",
         "outcomes": None, "result": None},
    ]
    records = {}
    for c, a in zip(s.cases, answers):
        a["solve"] = {"time_s": 1.0, "iterations": 10, "builds": 0, "worker": "w"}
        records[c.id] = write_case(tmp_path, c, a, s.name, s.axis_names)
        assert read_case(tmp_path, c) == records[c.id]
    with pytest.raises(CaseFileError, match="not solved yet"):
        read_case(tmp_path, s.cases[3])
    # damaged files are detected: truncated, edited, a result file that changed or went missing
    first, second, third = s.cases[:3]
    path = tmp_path / "cases" / f"{first.id}.json"
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(CaseFileError, match="not a whole JSON file"):
        read_case(tmp_path, first)
    path.write_text(text.replace('"energy_J": 100.0', '"energy_J": 90.0'))
    with pytest.raises(CaseFileError, match="does not match its digest"):
        read_case(tmp_path, first)
    (tmp_path / "results" / f"{second.id}.json").write_text("{}")
    with pytest.raises(CaseFileError, match="does not match the case record"):
        read_case(tmp_path, second)
    (tmp_path / "results" / f"{second.id}.json").unlink()
    with pytest.raises(CaseFileError, match="is missing"):
        read_case(tmp_path, second)
    read_case(tmp_path, third)

    write_reports(s, tmp_path, records, {s.cases[3].id: "no answer: KilledWorker"})
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "no answer"]
    assert rows[2]["reason"] == "beyond its strength: elbow_flexion" and rows[2]["failure"] == "beyond strength"
    assert rows[0]["body"] == "female-5" and rows[0]["sex"] == "female" and rows[0]["loads[0].mass"] == "1"
    acc = list(csv.DictReader((tmp_path / "accommodation.csv").open()))
    assert [(a["loads[0].mass"], a["accommodated"], a["share_pct"]) for a in acc] == [("1", "1", "50.0"),
                                                                                       ("5", "0", "0.0")]
    assert "RULA action level 3" in acc[0]["not_accommodated"] and acc[0]["accommodated_bodies"] == "female-5"
    assert "no feasible motion" in acc[1]["not_accommodated"] and acc[1]["not_solved"] == "male-95"
    mask = os.umask(0)
    os.umask(mask)
    for png in ("loads_0_mass.png", "accommodation.png"):
        assert (tmp_path / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert stat.S_IMODE((tmp_path / "plots" / png).stat().st_mode) == 0o666 & ~mask      # not private
    assert not list(tmp_path.rglob(".*.tmp"))


def test_a_case_that_cannot_be_done_is_an_answer_with_its_reason():
    """What a worker runs: a real solve; beyond strength, beyond reach and an invalid task are answers, not
    exceptions (so they are written as finished cases)."""
    from solver.sweep.case import solve_case
    from solver.task import Task
    heavy = {"schema": "santos-task/1", **TASK, "duration": 0.6, "time_step": 0.1, "body": "female-5",
             "waypoints": [{"time": 0.0, "position": [0.4, -0.15, 0.3]}, {"time": 0.6, "position": [0.3, 0.2, 0.3]}],
             "loads": [{"link": 21, "point": "grip", "mass": 40.0}],
             "options": {"control_points": 5, "coarse_samples": 0, "max_iterations": 60}}
    a = solve_case(Task.from_dict(heavy).to_dict())
    assert (a["status"], a["failure"]) == ("failed", "beyond strength") and a["result"] is None
    assert a["reason"].startswith("beyond its strength: ") and "elbow_flexion" in a["reason"]
    assert a["solve"]["iterations"] == 60 and a["solve"]["time_s"] > 0
    far = copy.deepcopy(heavy)
    far["waypoints"][-1]["position"] = [0.3, 1.6, 0.3]
    a = solve_case(Task.from_dict(far).to_dict())
    assert (a["status"], a["failure"]) == ("failed", "beyond reach") and "reach" in a["reason"]
    a = solve_case({**Task.from_dict(heavy).to_dict(), "duration": -1})
    assert (a["status"], a["failure"]) == ("failed", "invalid") and "duration" in a["reason"]


def test_the_solver_fingerprint_tells_another_solver_apart(tmp_path):
    """What `sweep` compares with each worker's before submitting: the same tree elsewhere gives the same
    fingerprint, a changed source file another."""
    import shutil
    for part in ("solver", "rigs"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    probe = [sys.executable, "-c", "from solver.sweep.run import solver_fingerprint; print(solver_fingerprint())"]
    ours = subprocess.run(probe, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    theirs = subprocess.run(probe, cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert ours == theirs and len(ours.strip()) == 64
    with (tmp_path / "solver" / "energy.py").open("a") as f:
        f.write("\n# another solver\n")
    changed = subprocess.run(probe, cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert changed != ours
