# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's session solver (santos_addon/service.py) without Blender, through real processes: a warm
re-solve with its preview, a killed process reported and restarted on the next request, and no orphan when the
process that owns the service dies."""
from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from santos_ergonomics.santos_addon.service import Service
from solver import end_effector_position, load_model

ROOT = Path(__file__).resolve().parent.parent
QUICK = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}
LONG = json.loads((ROOT / "solver" / "examples" / "lever_pull_500N.json").read_text())


def _service(tmp_path: Path) -> Service:
    return Service(python=sys.executable, python_args=("-I",), log_dir=tmp_path)


def test_a_warm_resolve_with_a_preview_meets_the_moved_target(tmp_path):
    svc = _service(tmp_path)
    try:
        first = svc.solve(QUICK)
        assert first.wait(timeout=300) == 0, first.failure()
        moved = copy.deepcopy(QUICK)
        moved["waypoints"][1]["position"][2] += 0.03
        second = svc.solve(moved, warm_start=first, preview=True)
        previews = []
        while second.poll() is None:
            if (p := second.take_preview()) is not None:
                previews.append(p)
            time.sleep(0.02)
        assert second.poll() == 0, second.failure()
        assert previews and previews[0]["solver"]["preview"] is True and "ergonomics" not in previews[0]
        result = second.result()
        assert result["solver"]["iterations_best_start"].keys() == {"coarse", "draft", "full"}
        grip = end_effector_position(load_model(), np.asarray(result["q"])[-1])
        assert np.linalg.norm(grip - moved["waypoints"][1]["position"]) <= 1e-3 + 1e-6
        assert svc.starts == 1                                   # one process for both
    finally:
        svc.stop()


def test_a_killed_process_is_reported_and_the_next_request_restarts_it(tmp_path):
    svc = _service(tmp_path)
    try:
        req = svc.solve(LONG)
        deadline = time.time() + 120
        while req.poll() is None and req.iteration == 0 and time.time() < deadline:
            time.sleep(0.05)
        assert req.iteration > 0, "the solver never reported an iteration"
        pid = svc.proc.pid
        os.kill(pid, signal.SIGKILL)
        assert req.wait(timeout=30) == 1
        assert "ended unexpectedly" in req.failure() and "next prediction restarts it" in req.failure()
        again = svc.solve(QUICK)                                # restarts the service
        assert again.wait(timeout=300) == 0, again.failure()
        assert svc.starts == 2 and svc.proc.pid != pid
        stale = svc.solve(QUICK, warm_start=req)                # a request of the dead process: a cold solve
        assert stale.wait(timeout=300) == 0
    finally:
        svc.stop()
    assert not svc.alive


def test_cancel_ends_only_that_request(tmp_path):
    svc = _service(tmp_path)
    try:
        req = svc.solve(LONG)
        while req.poll() is None and req.iteration == 0:
            time.sleep(0.05)
        req.cancel()
        assert req.wait(timeout=60) == -1 and req.failure() == "the prediction was cancelled"
        assert svc.alive
        assert svc.solve(QUICK).wait(timeout=300) == 0
    finally:
        svc.stop()


def _running(pid: int) -> bool:
    """Whether process `pid` runs (an exited one that nobody reaped yet, a zombie, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_no_orphan_when_the_owner_dies(tmp_path):
    """Blender killed mid-solve: the service sees the end of its stdin and exits by itself."""
    owner = textwrap.dedent(f"""
        import json, sys, time
        sys.path.insert(0, {str(ROOT.parent)!r})
        import importlib.util
        spec = importlib.util.spec_from_file_location("santos_ergonomics", {str(ROOT / "__init__.py")!r},
                                                      submodule_search_locations=[{str(ROOT)!r}])
        mod = importlib.util.module_from_spec(spec); sys.modules["santos_ergonomics"] = mod; spec.loader.exec_module(mod)
        from santos_ergonomics.santos_addon.service import Service
        svc = Service(python=sys.executable, python_args=("-I",), log_dir={str(tmp_path)!r})
        req = svc.solve(json.load(open({str(ROOT / "solver" / "examples" / "lever_pull_500N.json")!r})))
        while req.poll() is None and req.iteration == 0:
            time.sleep(0.05)
        print(svc.proc.pid, flush=True)
        time.sleep(600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", owner], stdout=subprocess.PIPE, text=True)
    child = int(proc.stdout.readline())
    proc.kill()                                                 # no atexit, no shutdown: a hard kill
    proc.wait()
    deadline = time.time() + 60
    while time.time() < deadline and _running(child):
        time.sleep(0.1)
    if _running(child):
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the service outlived its owner by 60 s")
