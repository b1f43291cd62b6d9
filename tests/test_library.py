# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver as a library: one binding of a task to a model, loads read the same way everywhere (hand
calculations of the assessment), the Python API and the command line giving the same file, lazy imports, a
cache by content that lets models go, Predictors that solve in threads at once, and no import cycle."""
from __future__ import annotations

import ast
import copy
import gc
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from solver import cache
from solver.bind import bind
from solver.dynamics import Load, inverse_dynamics
from solver.ergonomics import Motion, assess
from solver.kinematics import forward_kinematics
from solver.model import DEFAULT_RIG, Model, parse_model, read_rig
from solver.predictor import PredictionCancelled, Predictor, predict
from solver.task import Task, TaskError

ROOT = Path(__file__).resolve().parent.parent
G, LEVER, ARM = 9.81, 0.045, 0.05          # rigs/ergonomics.toml: gravity, rula.moment_lever_m, low_back arm


def reach(**changes) -> dict:
    """A short reach (1 s, 21 samples) with a 2 kg mass in the hand."""
    d = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}
    d.update(changes)
    return d


def held(model: Model, q: np.ndarray, loads: tuple[Load, ...]) -> Motion:
    """Posture q held still for 1 s (two samples) under `loads`, with its inverse-dynamics torques."""
    qs = np.vstack([q, q])
    zero = np.zeros_like(qs)
    return Motion(model, np.array([0.0, 1.0]), qs, inverse_dynamics(model, qs, zero, zero, loads), loads)


# ---- one binding ---------------------------------------------------------------------------------------

def test_bind_resolves_names_and_the_grip_once(model):
    task = Task.from_dict(reach(loads=[{"link": "wrist_flexion", "point": "grip", "mass": 1.0},
                                       {"link": 18, "point": [0.0, 0.1, 0.0], "force": [0, 0, 5], "frame": "link"}]))
    b = bind(task, model)
    assert b.loads[0] == Load(link=21, point=tuple(model.end_effector), mass=1.0)
    assert b.loads[1] == Load(link=18, point=(0.0, 0.1, 0.0), force=(0.0, 0.0, 5.0), frame="link")
    assert b.structure == ((21, "world"), (18, "link")) and b.load_parameters.shape == (10, 2)
    assert len(b.reach) == len(b.targets.times) == 2
    for bad, words in (({"link": "knee"}, "unknown joint 'knee'"), ({"link": 30}, "link 30 does not exist"),
                       ({"link": 18, "point": "grip"}, "only on the hand")):
        with pytest.raises(TaskError, match=words):
            bind(Task.from_dict(reach(loads=[bad])), model)


def test_a_moment_changes_l5s1_and_the_rula_force_score_as_by_hand(model):
    """A 10 N m moment about the waist's z axis on the hand of the upright body: the L5/S1 flexion torque changes
    by -a.M (tau = ... - J^T [F; M], a the joint's axis), the compression by that over the 5 cm muscle arm; RULA
    counts the moment as the grip force M / 0.045 m, 22.7 kg: force/load score 2 (> 10 kg, intermittent)."""
    q = np.zeros(model.n_dof)
    grip = tuple(model.end_effector)
    plain = assess(held(model, q, ()))
    moment = (0.0, 0.0, 10.0)
    loaded = assess(held(model, q, (Load(link=21, point=grip, moment=moment),)))
    i = model.joint_index("spine1_flexion") - 1
    tau0 = inverse_dynamics(model, q, 0 * q, 0 * q)[i]
    expected_tau = tau0 - float(np.dot(model.joints[i].axis, moment))
    upright = model.moving_mass * G                        # the lumbar axis is vertical: the body's weight
    assert plain["l5s1"]["compression_N"][0] == pytest.approx(abs(tau0) / ARM + upright, rel=1e-9)
    assert loaded["l5s1"]["compression_N"][0] == pytest.approx(abs(expected_tau) / ARM + upright, rel=1e-9)
    assert abs(loaded["l5s1"]["compression_N"][0] - plain["l5s1"]["compression_N"][0]) > 100.0
    assert loaded["l5s1"]["compression_static_N"][0] == pytest.approx(loaded["l5s1"]["compression_N"][0])
    assert plain["rula"]["force_load"] == 0
    assert loaded["rula"]["load_kg"] == pytest.approx(10.0 / (G * LEVER))
    assert loaded["rula"]["force_load"] == 2


def test_a_link_frame_force_turns_with_the_hand_in_l5s1_and_rula(model):
    """30 N along the hand's own z axis, forearm turned: in the root frame it is R_21(q) (0, 0, 30); its
    vertical part adds to the compression along the (vertical) lumbar axis, and RULA reads 30 N = 3.06 kg
    (score 1), where reading world-frame forces only gave 0."""
    q = np.zeros(model.n_dof)
    q[model.joint_index("elbow_flexion") - 1] = math.radians(90)
    q[model.joint_index("forearm_pronation") - 1] = math.radians(40)
    load = Load(link=21, point=tuple(model.end_effector), force=(0.0, 0.0, 30.0), frame="link")
    block = assess(held(model, q, (load,)))
    R = forward_kinematics(model, q)[21][:3, :3]
    F_world = R @ np.array([0.0, 0.0, 30.0])
    assert abs(F_world[1]) > 5.0                           # the force has a vertical part in this posture
    i = model.joint_index("spine1_flexion") - 1
    zero = np.zeros(model.n_dof)
    tau = inverse_dynamics(model, q, zero, zero, [load])[i]
    along = model.moving_mass * G - F_world[1]            # -(y . (m g + F)) with the lumbar axis y
    assert block["l5s1"]["compression_N"][0] == pytest.approx(abs(tau) / ARM + along, rel=1e-9)
    assert block["rula"]["load_kg"] == pytest.approx(30.0 / G)
    assert block["rula"]["force_load"] == 1
    world = assess(held(model, q, (Load(link=21, point=tuple(model.end_effector), force=tuple(F_world)),)))
    assert world["l5s1"]["compression_N"] == pytest.approx(block["l5s1"]["compression_N"], rel=1e-9)


# ---- the Python API and the command line agree -------------------------------------------------------------

def _close(a, b, path="") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)) and a and isinstance(a[0], (list, tuple, dict, float, int)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-7, abs=1e-9), path
    else:
        assert a == b, path


def test_predict_and_the_command_line_write_the_same_ergonomics(model, tmp_path):
    doc = reach(assessment={"cycles_per_minute": 6})
    (tmp_path / "task.json").write_text(json.dumps(doc))
    r = subprocess.run([sys.executable, "-m", "solver", "predict", str(tmp_path / "task.json"), "-q", "-o",
                        str(tmp_path / "cli.json")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    cli = json.loads((tmp_path / "cli.json").read_text())
    api = predict(Task.from_dict(doc), model)
    assert api.ergonomics is not None and api.ergonomics["settings"]["cycles_per_minute"] == 6
    _close(api.ergonomics, cli["ergonomics"])
    assert cli["model"]["sha256"] == api.data["model"]["sha256"] == model.sha256


def test_assess_finds_the_rig_by_content_from_any_folder(tmp_path):
    """A task whose rig is a relative path: assess resolves it through the result, from another folder, and
    refuses a rig file that changed since."""
    (tmp_path / "rig.toml").write_bytes(DEFAULT_RIG.read_bytes())
    (tmp_path / "task.json").write_text(json.dumps(reach(model="rig.toml")))
    r = subprocess.run([sys.executable, "-m", "solver", "predict", "task.json", "-q", "-o", "result.json"],
                       capture_output=True, text=True, cwd=tmp_path, env={**_env(), "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assess_cmd = [sys.executable, "-m", "solver", "assess", str(tmp_path / "result.json"), "--json"]
    r = subprocess.run(assess_cmd, capture_output=True, text=True, cwd="/", env={**_env(), "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rula"]["max"] >= 1
    with (tmp_path / "rig.toml").open("a") as f:
        f.write("\n# edited\n")
    r = subprocess.run(assess_cmd, capture_output=True, text=True, cwd="/", env={**_env(), "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2 and "the rig changed" in r.stderr and r.stdout == ""


def _env() -> dict:
    import os
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


# ---- imports -------------------------------------------------------------------------------------------------

def test_importing_the_schema_and_the_model_loads_no_casadi():
    code = ("import sys, solver.task, solver.model, solver.fileio, solver.result\n"
            "solver.task.Task.from_file('solver/examples/lever_pull_500N.json'); solver.model.load_model()\n"
            "print([m for m in ('casadi', 'scipy.optimize', 'solver.predictor', 'solver.kinematics') if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    r = subprocess.run([sys.executable, "-c", "import solver; print(solver.predict.__module__, solver.Task.__name__)"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.stdout.split() == ["solver.predictor", "Task"]


def _imports(path: Path, module: str) -> set[str]:
    """The solver modules `path` imports (relative imports resolved against `module`), anywhere in the file."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            target = f"{base}.{node.module}" if node.module else base
            out.add(target)
            out.update(f"{target}.{a.name}" for a in node.names)
    return out


def test_no_import_cycle_among_solver_modules():
    modules = {}
    for path in (ROOT / "solver").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    graph = {m: {t for t in _imports(p, m) if t in modules and t != m} for m, p in modules.items()}
    # a package's __init__ that re-exports its own submodules is not a cycle with them
    graph = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                pytest.fail("import cycle: " + " -> ".join(trail[trail.index(t):] + [t]) if t in trail
                            else f"import cycle through {t}")
            if t not in state:
                visit(t, trail + [t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert "solver.ergonomics" in graph and "solver.bind" in graph["solver.predictor"]


# ---- the cache by content --------------------------------------------------------------------------------

def test_models_built_and_dropped_are_freed_and_equal_numbers_share_functions(model):
    doc, path, sha = read_rig()
    q = np.zeros(model.n_dof)
    for i in range(20):
        d = copy.deepcopy(doc)
        d["model"]["name"] = "gc probe"
        d["segment"][0]["mass"] = 5.0 + 0.1 * i              # other numbers: another fingerprint
        m = parse_model(d, path, sha)
        inverse_dynamics(m, q, q, q)
        forward_kinematics(m, q)
        del m
    gc.collect()
    alive = [o for o in gc.get_objects() if isinstance(o, Model) and o.name == "gc probe"]
    assert alive == []
    assert cache.stats()["models"] <= cache.MAX_MODELS
    # a second model with the same numbers builds nothing
    twin = parse_model(copy.deepcopy(doc), path, sha)
    forward_kinematics(model, q)
    inverse_dynamics(model, q, q, q)
    before = cache.stats()["builds"]
    assert twin is not model and twin.fingerprint == model.fingerprint
    forward_kinematics(twin, q)
    inverse_dynamics(twin, q, q, q)
    assert cache.stats()["builds"] == before


# ---- Predictors in threads -----------------------------------------------------------------------------------

TASKS = {"light": reach(), "heavy": reach(loads=[{"link": 21, "point": "grip", "mass": 6.0}],
                                          waypoints=[{"time": 0.0, "position": [0.35, 0.05, 0.25]},
                                                     {"time": 1.0, "position": [0.30, 0.30, 0.30]}])}


def _run(name: str, predictor: Predictor, out: dict) -> None:
    events: list[tuple] = []
    try:
        r = predictor.predict(Task.from_dict(TASKS[name]), assessment=False,
                              progress=lambda e: events.append((e["phase"], e["iteration"], e["objective"])))
        out[name] = (events, r.total_J, r.solver["iterations"])
    except PredictionCancelled:
        out[name] = (events, None, None)


def test_two_threads_predict_at_once_with_their_own_progress_and_the_same_optima(model):
    alone: dict = {}
    for name in TASKS:
        _run(name, Predictor(model), alone)
    together: dict = {}
    threads = [threading.Thread(target=_run, args=(name, Predictor(model), together)) for name in TASKS]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    for name in TASKS:
        events, total, iterations = together[name]
        assert total == pytest.approx(alone[name][1], rel=1e-9) and iterations == alone[name][2]
        assert events == alone[name][0]                    # its own stream: every event, in order, and no other


def test_a_predictor_cancels_only_its_own_solve(model):
    alone: dict = {}
    _run("heavy", Predictor(model), alone)
    out: dict = {}
    light = Predictor(model)
    started = threading.Event()

    def light_run() -> None:
        def progress(e: dict) -> None:
            started.set()
        try:
            light.predict(Task.from_dict(TASKS["light"]), progress=progress, assessment=False)
            out["light"] = "finished"
        except PredictionCancelled:
            out["light"] = "cancelled"

    t1 = threading.Thread(target=light_run)
    t2 = threading.Thread(target=_run, args=("heavy", Predictor(model), out))
    t1.start(); t2.start()
    assert started.wait(120)
    light.cancel()
    t1.join(300); t2.join(300)
    assert out["light"] == "cancelled"
    assert out["heavy"][1] == pytest.approx(alone["heavy"][1], rel=1e-9)


def test_a_warm_start_far_beyond_the_new_torque_limits_starts_with_a_larger_barrier():
    """A heavier load on a task at its strength limits leaves the old motion well beyond the new torque limits:
    the warm re-solve then starts with the larger barrier (nlp.WARM_MU "duals_far") and converges; a moved target
    keeps the small one. A cold solve whose start is beyond the limits starts its coarse grid with it; a light
    task does not."""
    import copy
    from solver import Predictor
    from solver.task import Task
    d = {"schema": "santos-task/1", "name": "heavy", "duration": 1.0, "time_step": 0.1, "body": "female-5",
         "waypoints": [{"time": 0.0, "position": [0.4, -0.15, 0.3]}, {"time": 1.0, "position": [0.3, 0.2, 0.3]}],
         "loads": [{"link": 21, "point": "grip", "mass": 13.0}], "options": {"control_points": 6}}
    p = Predictor()
    first = p.predict(Task.from_dict(d), assessment=False)
    assert first.success and max(first.data["peak_torque_ratio"]) > 0.99          # at a torque limit
    heavier = copy.deepcopy(d)
    heavier["loads"][0]["mass"] = 15.6
    r = p.predict(Task.from_dict(heavier), assessment=False, warm_start=first)
    assert r.data["initial_guess"]["torque_overload"] > 1.1 and r.solver["warm_start"] == "duals_far"
    assert r.success and r.total_J > first.total_J
    moved = copy.deepcopy(d)
    moved["waypoints"][-1]["position"][1] += 0.02
    r = p.predict(Task.from_dict(moved), assessment=False, warm_start=first)
    assert r.data["initial_guess"]["torque_overload"] < 1.1 and r.solver["warm_start"] == "duals"
    assert r.success
    # cold with a coarse grid (21 samples): loads she can hold statically keep the small first barrier, even where
    # the start guess is beyond her limits between its stations; loads beyond her static strength take the larger
    fine = {**d, "time_step": 0.05}
    r = p.predict(Task.from_dict(fine), assessment=False)
    assert r.data["initial_guess"]["torque_overload"] > 1.1 and r.solver["coarse_start"] == ""
    assert r.success and r.solver["coarse_samples"] == 11
    fine["loads"] = [{"link": 21, "point": "grip", "force": [400.0, 0.0, 0.0]}]
    r = p.predict(Task.from_dict(fine), assessment=False)
    assert r.solver["coarse_start"] == "far" and r.solver["coarse_samples"] == 11
