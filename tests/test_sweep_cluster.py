# SPDX-License-Identifier: GPL-3.0-or-later
"""Sweeps on real Dask clusters through `python -m solver sweep`: a LocalCluster of 2 workers; a `dask scheduler`
and two `dask worker` processes on 127.0.0.1 used through --scheduler, one of them killed mid-sweep; reruns that
skip finished cases and redo damaged ones; Ctrl-C. Real IPOPT solves of a short, coarse task."""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).with_name("dask")
TASK = {"name": "short_curl", "duration": 0.6, "time_step": 0.1,
        "waypoints": [{"time": 0.0, "position": [0.4, -0.15, 0.3]}, {"time": 0.6, "position": [0.3, 0.2, 0.3]}],
        "loads": [{"link": 21, "point": "grip", "mass": 1.0}],
        "options": {"control_points": 5, "coarse_samples": 0}}


def sweep_file(tmp_path: Path, axes: dict) -> Path:
    p = tmp_path / "sweep.json"
    p.write_text(json.dumps({"schema": "santos-sweep/1", "name": "curl", "task": TASK,
                             "bodies": ["female-5", "male-95"], "axes": axes}))
    return p


def sweep_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "solver", "sweep", *args]


def env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def lines_until(proc: subprocess.Popen, start: str) -> list[str]:
    """proc's stderr lines up to and including the first that starts with `start`."""
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith(start):
            break
    return lines


def records(out: Path) -> dict:
    return {p.stem: json.loads(p.read_text()) for p in (out / "cases").glob("*.json")}


def summary(out: Path) -> list[dict]:
    return list(csv.DictReader((out / "summary.csv").open()))


def test_local_cluster_sweep_then_reruns_skip_and_redo(tmp_path):
    spec = sweep_file(tmp_path, {"waypoints[-1].position[1]": [0.2, 0.3, 1.6]})      # 1.6 m up: beyond reach
    out = tmp_path / "out"
    r = subprocess.run(sweep_cmd(str(spec), "-o", str(out), "--workers", "2"), cwd=ROOT, capture_output=True,
                       text=True, timeout=600, env=env())
    assert r.returncode == 0, r.stderr
    assert "local Dask cluster: 2 workers, one thread each; dashboard http" in r.stderr
    rows = summary(out)
    assert len(rows) == 6 and [row["status"] for row in rows] == ["ok", "ok"] * 2 + ["failed"] * 2
    assert all(row["failure"] == "beyond reach" and "reach" in row["reason"] for row in rows[4:])
    assert all(float(row["energy_J"]) > 0 and row["min_capable_band"] in ("green", "yellow") for row in rows[:4])
    recs = records(out)
    solved = [rec for rec in recs.values() if rec["status"] == "ok"]
    assert len({rec["solve"]["worker"] for rec in recs.values()}) == 2        # both workers solved cases
    # a worker builds a problem shape once, then reuses it: at most one case per worker built anything
    for worker in {rec["solve"]["worker"] for rec in solved}:
        assert sum(rec["solve"]["builds"] > 0 for rec in solved if rec["solve"]["worker"] == worker) <= 1
    for rec in solved:                                      # each result file is a result of that case's task
        result = json.loads((out / rec["result_file"]).read_text())
        assert result["schema"] == "santos-result/1" and result["task"]["body"] == rec["task"]["body"]
        assert result["metabolic"]["total_J"] == pytest.approx(rec["outcomes"]["energy_J"])
    acc = list(csv.DictReader((out / "accommodation.csv").open()))
    assert len(acc) == 3 and acc[2]["accommodated"] == "0" and "no feasible motion" in acc[2]["not_accommodated"]
    for png in ("waypoints_1_position_1.png", "accommodation.png"):
        assert (out / "plots" / png).stat().st_size > 10_000
    assert not list(out.rglob(".*.tmp"))

    # run again: every case is finished, nothing is solved, no case file is rewritten
    stamps = {p: p.stat().st_mtime_ns for p in (out / "cases").iterdir()}
    r = subprocess.run(sweep_cmd(str(spec), "-o", str(out)), cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env=env())
    assert r.returncode == 0 and "6 finished before, 0 to solve" in r.stderr, r.stderr
    assert "Dask cluster" not in r.stderr
    assert {p: p.stat().st_mtime_ns for p in (out / "cases").iterdir()} == stamps

    # a truncated case file and a missing result file are detected, and those cases solved again
    first, second = (out / "cases" / f"{row['case']}.json" for row in rows[:2])
    first.write_text(first.read_text()[:100])
    (out / "results" / f"{rows[1]['case']}.json").unlink()
    code, text = in_terminal(sweep_cmd(str(spec), "-o", str(out), "--workers", "1"))      # on a terminal: a bar
    assert code == 0, text
    assert "4 finished before, 2 to solve" in text
    assert f"case {rows[0]['case']} (female-5) is solved again: {first.name} is not a whole JSON file" in text
    assert f"(male-95) is solved again: its result file results/{rows[1]['case']}.json is missing" in text
    assert re.search(r"curl: 100%\|.*\| 6/6 \[\d\d:\d\d<00:00, .*case.*ok=4, failed=2, left=0\]", text), text
    assert re.search(r"curl:  83%\|.*\| 5/6 \[\d\d:\d\d<\d\d:\d\d, .*left=1\]", text), text      # an ETA
    assert [row["status"] for row in summary(out)] == [row["status"] for row in rows]
    again = records(out)               # the same case solved again (on another worker) gives the same motion
    for case in (rows[0]["case"], rows[1]["case"]):
        assert again[case]["outcomes"]["energy_J"] == pytest.approx(recs[case]["outcomes"]["energy_J"], rel=1e-9)


def in_terminal(cmd: list[str], timeout: float = 600) -> tuple[int, str]:
    """Run `cmd` on a pseudo-terminal of 120 columns; its exit code and everything it wrote (\\r as newlines)."""
    import fcntl
    import pty
    import struct
    import termios
    pid, fd = pty.fork()
    if pid == 0:                                                              # the child: exec at once
        os.chdir(ROOT)
        os.execve(cmd[0], cmd, env())
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    out, deadline = b"", time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            chunk = os.read(fd, 65536)
        except OSError:                                                       # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    return os.waitstatus_to_exitcode(status), out.decode(errors="replace").replace("\r", "\n")


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, stdout=log.open("w"), stderr=subprocess.STDOUT, env={
        **env(), "SANTOS_THREADS": "1"}, start_new_session=True)


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def test_existing_cluster_through_scheduler_survives_a_killed_worker(tmp_path):
    spec = sweep_file(tmp_path, {"loads[0].mass": [1, 3, 6]})
    out = tmp_path / "out"
    info = tmp_path / "scheduler.json"
    scheduler = _start([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", ":0",
                        "--scheduler-file", str(info)], tmp_path / "scheduler.log")
    workers = []
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [_start([str(DASK), "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                           "--name", f"w{k}"], tmp_path / f"worker{k}.log") for k in range(2)]
        sweep = subprocess.Popen(sweep_cmd(str(spec), "-o", str(out), "--scheduler", address, "--workers", "2"),
                                 cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env())
        lines = []
        try:
            lines += lines_until(sweep, "[1/6]")
            # one machine of the cluster dies mid-case: the worker with a case in flight is killed, nanny and all
            from distributed import Client
            with Client(address, timeout="20s") as probe:
                names = {a: w["name"] for a, w in probe.scheduler_info(n_workers=-1)["workers"].items()}
                busy = {}
                while not busy and time.monotonic() < deadline + 120:
                    busy = {a: keys for a, keys in probe.processing().items() if keys}
                    time.sleep(0.05)
                victim, in_flight = next(iter(busy.items()))
                killed_at = time.time()
                _kill(workers[int(names[victim][1:])])
            lines += sweep.stderr.readlines()
            sweep.wait(timeout=600)
        finally:
            if sweep.poll() is None:
                sweep.kill()
        text = "".join(lines)
        assert sweep.returncode == 0, text
        assert f"Dask cluster at {address}: 2 workers" in text
        rows = summary(out)
        assert len(rows) == 6 and all(row["status"] == "ok" for row in rows), text       # every case has a result
        recs = records(out)
        assert len(recs) == 6 and all((out / rec["result_file"]).exists() for rec in recs.values())
        assert "6 of 6 cases finished (6 with a motion" in text
        for key in in_flight:     # its cases solved again by the surviving worker, but one it finished before it died
            rec = recs[key.removeprefix("santos-case-")]
            assert rec["status"] == "ok"
            assert rec["solve"]["worker"] != victim or rec["solve"]["finished"] <= killed_at, rec["solve"]
    finally:
        for proc in (*workers, scheduler):
            _kill(proc)


def test_ctrl_c_stops_cleanly_and_keeps_the_finished_cases(tmp_path):
    spec = sweep_file(tmp_path, {"loads[0].mass": [1, 3, 6, 9]})
    out = tmp_path / "out"
    proc = subprocess.Popen(sweep_cmd(str(spec), "-o", str(out), "--workers", "2"), cwd=ROOT,
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env())
    try:
        lines = lines_until(proc, "[1/8]")
        proc.send_signal(signal.SIGINT)
        lines += proc.stderr.readlines()
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(lines)
    assert proc.returncode == 130, text
    assert "stopped by SIGINT" in text and "run the sweep again to solve the rest" in text
    recs = records(out)
    assert 1 <= len(recs) < 8
    statuses = [row["status"] for row in summary(out)]
    assert statuses.count("ok") == len(recs) and statuses.count("not solved") == 8 - len(recs)
    assert not list(out.rglob(".*.tmp"))
    r = subprocess.run(sweep_cmd(str(spec), "--plan", "-o", str(out)), cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env())
    assert f"{len(recs)} finished in {out}, {8 - len(recs)} to solve" in r.stdout, r.stdout
