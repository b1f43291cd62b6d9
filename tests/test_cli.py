# SPDX-License-Identifier: GPL-3.0-or-later
"""Task validation and the `python -m solver` command line: errors name the field, exit codes, clean stops,
atomic output (no file unless the solve succeeded)."""
from __future__ import annotations

import copy
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from solver.task import Task, TaskError

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "solver" / "examples" / "biceps_curl_1kg.json"
BASE = json.loads(EXAMPLE.read_text())


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def write(tmp_path: Path, doc: dict | str, name: str = "task.json") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("duration"), r"task: missing field 'duration'"),
    (lambda d: d.update(schema="santos-task/2"), r"field 'schema' must be 'santos-task/1'"),
    (lambda d: d.update(duration=0), r"field 'duration' must be positive"),
    (lambda d: d.update(duration=float("nan")), r"field 'duration' must be finite"),
    (lambda d: d.update(time_step=0.03), r"must be a whole number .* of 'time_step'"),
    (lambda d: d.update(waypoints=[]), r"field 'waypoints' must be a non-empty list"),
    (lambda d: d["waypoints"][1].update(time=3.0), r"waypoints\[1\]\.time \(3 s\) is after the end"),
    (lambda d: d["waypoints"][1].update(time=0.0), r"waypoints\[1\]\.time must be later"),
    (lambda d: d["waypoints"][0].update(position=[0.4, "x", 0.3]), r"waypoints\[0\]\.position\[1\] must be a number"),
    (lambda d: d["waypoints"][0].update(position=[0.4, 0.3]), r"waypoints\[0\]\.position must be a list of 3"),
    (lambda d: d["loads"][0].update(mass=-1), r"loads\[0\]\.mass must not be negative"),
    (lambda d: d["loads"][0].update(frame="hand"), r"loads\[0\]\.frame must be \"world\" or \"link\""),
    (lambda d: d["loads"][0].update(weight=3), r"loads\[0\]: unknown field 'weight'"),
    (lambda d: d["options"].update(objective="comfort"), r"options\.objective must be one of metabolic, effort"),
    (lambda d: d["options"].update(control_points=3), r"options\.control_points must be at least 4"),
    (lambda d: d["options"].update(control_points="Auto"),
     r"options\.control_points must be an integer or \"auto\", got \"Auto\""),
    (lambda d: d["options"].update(tolerance=-0.001), r"options\.tolerance must be positive"),
    (lambda d: d["options"].update(rest_to_rest="yes"), r"options\.rest_to_rest must be true or false"),
    (lambda d: d["options"].update(coarse_samples=-1), r"options\.coarse_samples must be at least 0, got -1"),
    (lambda d: d["options"].update(coarse_samples=True), r"options\.coarse_samples must be an integer, got true"),
    (lambda d: d.update(path={"times": [0, 1], "points": [[0, 0, 0]]}), r"path: 2 times but 1 points"),
    (lambda d: d.update(path={"times": [0, 1], "points": [[0.3, 0, 0.3], [0.4, 0, 0.3]], "pace": "fast"}),
     r"path\.pace must be one of given, free, got \"fast\""),
    (lambda d: d.update(speed=3), r"task: unknown field 'speed'"),
])
def test_task_validation_names_the_field(mutate, message):
    d = copy.deepcopy(BASE)
    mutate(d)
    with pytest.raises(TaskError, match=message):
        Task.from_dict(d)


def test_task_round_trip():
    task = Task.from_file(EXAMPLE)
    assert Task.from_dict(task.to_dict()).to_dict() == task.to_dict()
    assert len(task.times) == 51 and task.times[-1] == 2.0


def test_control_points_left_to_the_task_follow_the_paths_pace():
    """options.control_points "auto" (the default): the paper's 8, or for a path at its given pace the fewest whose
    spline fits the path's time law within its tolerance (a tighter tube, more of them); a free pace and a
    waypoint task keep 8; a count given is kept. The document keeps "auto", so a sweep that changes the path or
    its tolerance gets the count its case needs."""
    from solver.bspline import BSpline
    from solver.task import AUTO_CONTROL_POINTS

    def reach(tolerance: float | None = 0.005, pace: str = "given", **options) -> Task:
        d = copy.deepcopy(BASE)
        d.update(duration=3.0)
        d["options"] = {k: v for k, v in d["options"].items() if k != "control_points"} | options
        a, b = d["waypoints"][0]["position"], d["waypoints"][-1]["position"]
        mid = [(x + y) / 2 + (0.05 if i == 2 else 0.0) for i, (x, y) in enumerate(zip(a, b))]
        d["waypoints"] = [{"time": 0.0, "position": a}, {"time": 3.0, "position": b}]
        if tolerance is not None:
            d["path"] = {"times": [0.0, 1.5, 3.0], "points": [a, mid, b], "tolerance": tolerance, "pace": pace}
        return Task.from_dict(d)

    assert reach(None).options.control_points == 8 and reach(None).options.control_points_auto
    assert reach(pace="free").options.control_points == 8
    given = reach(control_points=12).options
    assert given.control_points == 12 and not given.control_points_auto
    counts = [reach(tol).options.control_points for tol in (0.01, 0.005, 0.003)]
    assert counts[0] > 8 and counts[0] < counts[1] < counts[2] <= AUTO_CONTROL_POINTS[-1]
    task = reach(0.005)
    n = task.options.control_points
    t, p = task.times, task.path.at(task.times)
    assert BSpline(3.0, n).fit_error(t, p, rest=True) <= 0.005 < BSpline(3.0, n - 2).fit_error(t, p, rest=True)
    assert task.to_dict()["options"]["control_points"] == "auto"
    assert Task.from_dict(task.to_dict()).options == task.options
    assert reach(0.001).options.control_points == AUTO_CONTROL_POINTS[-1]      # no count fits: the most
    # a warm re-solve's count is kept while it follows the pace within AUTO_KEEP tolerances, two steps at most above
    tighter = reach(0.0049)
    assert tighter.options.control_points == n + 2
    assert tighter.keeping_control_points(n).options.control_points == n
    assert tighter.keeping_control_points(n + 10).options.control_points == n + 2
    assert reach(0.0049, control_points=12).keeping_control_points(n).options.control_points == 12


def test_validate_notes_too_few_control_points_for_a_given_pace(tmp_path):
    d = copy.deepcopy(BASE)
    a, b = d["waypoints"][0]["position"], d["waypoints"][-1]["position"]
    d["path"] = {"times": [0.0, 2.0], "points": [a, b], "tolerance": 0.002}
    for count, pace, noted in ((8, "given", True), ("auto", "given", False), (6, "free", False)):
        d["options"]["control_points"], d["path"]["pace"] = count, pace
        r = run("validate", str(write(tmp_path, d)))
        assert r.returncode == 0 and ("note: options.control_points" in r.stdout) == noted, r.stdout
    d["options"]["control_points"], d["path"]["pace"] = 8, "given"            # predict notes it too, on stderr
    d["waypoints"][1]["position"] = [0.0, -0.9, 0.3]                         # (unreachable: it stops before solving)
    r = run("predict", str(write(tmp_path, d)), "-o", str(tmp_path / "out.json"))
    assert r.returncode == 2 and "note: options.control_points 8 is fewer" in r.stderr, r.stderr
    assert not (tmp_path / "out.json").exists()


def test_validate_command(tmp_path):
    r = run("validate", str(EXAMPLE))
    assert r.returncode == 0 and "every target reachable" in r.stdout
    d = copy.deepcopy(BASE)
    d["loads"][0]["link"] = "knee"
    r = run("validate", str(write(tmp_path, d)))
    assert r.returncode == 2 and "loads[0].link: unknown joint 'knee'" in r.stderr
    d = copy.deepcopy(BASE)
    d["waypoints"][1]["position"] = [0.0, 1.6, 0.3]
    r = run("validate", str(write(tmp_path, d)))
    assert r.returncode == 2 and "is out of reach by" in r.stderr


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    (json.dumps({**BASE, "duration": -2}), "field 'duration' must be positive"),
    (json.dumps({**BASE, "waypoints": [{"time": 0.0, "position": [2.0, 0.0, 0.3]}]}), "out of reach by"),
])
def test_predict_bad_input_exits_2_and_writes_nothing(tmp_path, content, message):
    out = tmp_path / "result.json"
    r = run("predict", str(write(tmp_path, content)), "-o", str(out), "--csv", str(tmp_path / "r.csv"))
    assert r.returncode == 2, r.stderr
    assert message in r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["event"] == "error" and message in last["message"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.json"]


def test_predict_missing_task_file(tmp_path):
    r = run("predict", str(tmp_path / "nope.json"), "-o", str(tmp_path / "r.json"))
    assert r.returncode == 2 and "task file not found" in r.stderr
    r = run("predict", str(EXAMPLE), "-o", str(tmp_path / "missing_dir" / "r.json"))
    assert r.returncode == 2 and "output folder does not exist" in r.stderr


def test_predict_writes_result_and_csv_and_prints_progress(tmp_path):
    out, csv = tmp_path / "r.json", tmp_path / "r.csv"
    r = run("predict", str(EXAMPLE), "-o", str(out), "--csv", str(csv))
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stdout.splitlines()]
    iterations = [e for e in events if e["event"] == "iteration"]
    assert iterations and {"iteration", "objective", "infeasibility"} <= set(iterations[0])
    assert events[-1]["event"] == "done" and events[-1]["success"] is True
    result = json.loads(out.read_text())
    assert result["schema"] == "santos-result/1" and result["solver"]["success"] is True
    assert csv.read_text().count("\n") == 1 + len(result["times"])
    assert "metabolic energy" in r.stderr
    r = run("show", str(out))
    assert r.returncode == 0 and "converged" in r.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.json"]


def test_failed_solve_exits_1_and_writes_nothing(tmp_path):
    d = copy.deepcopy(BASE)
    d["options"].update(max_iterations=3, coarse_samples=0)
    out = tmp_path / "r.json"
    r = run("predict", str(write(tmp_path, d)), "-o", str(out))
    assert r.returncode == 1, r.stderr
    assert "the solve failed" in r.stderr and not out.exists()


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_stops_cleanly(tmp_path, signum, code):
    out = tmp_path / "r.json"
    proc = subprocess.Popen([sys.executable, "-m", "solver", "predict", str(EXAMPLE), "-o", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if '"iteration"' in line:
                break
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, stderr
    assert "stopped by" in stderr and not out.exists()
    assert not [p for p in tmp_path.iterdir()]


def test_cli_help_lists_the_commands():
    r = run("--help")
    assert r.returncode == 0
    for word in ("predict", "validate", "show", "summary", "dh", "serve", "sweep", "130 / 143"):
        assert word in r.stdout


QUICK = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}


def test_save_state_then_warm_start_from_the_file(tmp_path):
    first = tmp_path / "first.json"
    r = run("predict", str(write(tmp_path, QUICK)), "-o", str(first), "--save-state", "--quiet")
    assert r.returncode == 0, r.stderr
    doc = json.loads(first.read_text())
    assert set(doc["solver_state"]) == {"full", "coarse"} and doc["solver_state"]["full"]["spec"]["n_samples"] == 21
    moved = copy.deepcopy(QUICK)
    moved["waypoints"][1]["position"][2] += 0.03
    out = tmp_path / "moved.json"
    r = run("predict", str(write(tmp_path, moved, "moved_task.json")), "-o", str(out), "--warm-start", str(first),
            "--quiet")
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert "solver_state" not in res and max(res["hand"]["error"]) <= 1e-3 + 1e-6
    doc["solver_state"]["full"]["x"][0] = "NaN"
    bad = write(tmp_path, json.dumps(doc), "bad.json")
    r = run("predict", str(write(tmp_path, moved, "moved_task.json")), "-o", str(tmp_path / "never.json"),
            "--warm-start", str(bad), "--quiet")
    assert r.returncode == 2 and "solver_state" in r.stderr and not (tmp_path / "never.json").exists()
