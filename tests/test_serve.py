# SPDX-License-Identifier: GPL-3.0-or-later
"""The persistent solver process, `python -m solver serve`, through a real process: solve, a warm re-solve after
the target moved, a newer request superseding an older one, cancel, malformed messages, shutdown."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

TASK = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
        "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
        "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}


class Service:
    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "solver", "serve"], cwd=ROOT, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)

    def send(self, obj) -> None:
        self.proc.stdin.write((obj if isinstance(obj, str) else json.dumps(obj)) + "\n")
        self.proc.stdin.flush()

    def until(self, pred, timeout: float = 300) -> list[dict]:
        """Lines until one satisfies pred (that one included)."""
        lines, deadline = [], time.time() + timeout
        while time.time() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError(f"the service ended: {self.proc.stderr.read()[-2000:]}")
            lines.append(json.loads(line))
            if pred(lines[-1]):
                return lines
        raise AssertionError(f"no answer in {timeout} s: {lines[-3:]}")


@pytest.fixture(scope="module")
def service():
    s = Service()
    yield s
    if s.proc.poll() is None:
        s.proc.kill()


def final(rid):
    return lambda m: m.get("id") == rid and m["event"] in ("result", "error", "cancelled")


def test_solve_then_warm_resolve_after_moving_the_target(service):
    service.send({"id": 1, "op": "solve", "task": TASK})
    lines = service.until(final(1))
    assert lines[-1]["event"] == "result", lines[-1]
    first = lines[-1]["result"]
    assert first["schema"] == "santos-result/1" and first["ergonomics"] and first["solver"]["success"]
    assert any(m["event"] == "iteration" and m["id"] == 1 for m in lines[:-1])
    moved = json.loads(json.dumps(TASK))
    moved["waypoints"][1]["position"][1] += 0.03
    service.send({"id": 2, "op": "solve", "task": moved, "warm_start": 1})
    again = service.until(final(2))[-1]
    assert again["event"] == "result", again
    r = again["result"]
    assert np.all(np.asarray(r["hand"]["error"]) <= np.asarray(r["hand"]["tolerance"]) + 1e-6)
    assert r["hand"]["target"][-1][1] == pytest.approx(0.28)
    assert r["solver"]["iterations"] < first["solver"]["iterations"]
    moved["waypoints"][1]["position"][2] -= 0.02                 # again, with the coarse preview first
    service.send({"id": 3, "op": "solve", "task": moved, "warm_start": 2, "preview": True})
    lines = service.until(final(3))
    kinds = [m["event"] for m in lines if m.get("id") == 3 and m["event"] != "iteration"]
    assert kinds == ["preview", "preview", "result"], kinds
    previews = [m["result"] for m in lines if m.get("event") == "preview"]
    assert [p["solver"]["stage"] for p in previews] == ["coarse", "draft"]   # the coarse grid, the full-grid draft
    for preview in previews:
        assert preview["solver"]["preview"] is True and "ergonomics" not in preview
        assert np.all(np.asarray(preview["hand"]["error"]) <= np.asarray(preview["hand"]["tolerance"]) + 1e-6)


def test_bad_messages_get_an_error_line_and_the_service_lives_on(service):
    for bad, words in (("{not json", "not a JSON line"), ("[1, 2]", "JSON object"),
                       ({"id": 5, "op": "fly"}, "unknown op 'fly'"), ({"op": "solve", "task": TASK}, "needs an 'id'"),
                       ({"id": 6, "op": "solve", "task": {"schema": "santos-task/1"}}, "missing field 'duration'"),
                       ({"id": 7, "op": "solve", "task": TASK, "warm_start": 99}, "no result of request 99"),
                       ({"id": 9, "op": "solve", "task": TASK, "preview": "yes"}, "preview must be true or false"),
                       ({"op": "cancel", "id": 42}, "no request 42")):
        service.send(bad)
        msg = service.until(lambda m: m["event"] == "error")[-1]
        assert msg["exit"] == 2 and words in msg["message"], (bad, msg)
    unreachable = {**TASK, "waypoints": [{"time": 0.0, "position": [1.5, 0.0, 0.3]}]}
    service.send({"id": 8, "op": "solve", "task": unreachable})
    msg = service.until(final(8))[-1]
    assert msg["event"] == "error" and msg["exit"] == 2 and "out of reach" in msg["message"]
    assert service.proc.poll() is None


def test_a_newer_request_supersedes_and_cancel_stops_a_solve(service):
    heavy = {**TASK, "loads": [{"link": 21, "point": "grip", "mass": 6.0}]}
    service.send({"id": 10, "op": "solve", "task": heavy})
    service.until(lambda m: m.get("id") == 10 and m["event"] == "iteration")
    service.send({"id": 11, "op": "solve", "task": TASK})
    lines = service.until(final(11))
    ten = [m for m in lines if m.get("id") == 10 and m["event"] != "iteration"]
    assert ten and ten[0]["event"] == "cancelled" and "superseded by request 11" in ten[0]["reason"]
    assert lines[-1]["event"] == "result"
    service.send({"id": 12, "op": "solve", "task": heavy})
    service.until(lambda m: m.get("id") == 12 and m["event"] == "iteration")
    service.send({"op": "cancel", "id": 12})
    msg = service.until(final(12))[-1]
    assert msg["event"] == "cancelled" and msg["reason"] == "cancelled on request"


def test_shutdown_ends_the_process(service):
    service.send({"op": "shutdown"})
    assert service.proc.wait(60) == 0
