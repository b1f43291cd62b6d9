# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver as a job in its own process: `python -m solver predict` with Blender's Python. No bpy, no threads.

The child writes its JSON progress lines (solver/cli.py) to `stdout.log` and its summary or error to `stderr.log`
in the job folder; poll() reads what is new, never blocking. The result file appears only on success (the solver
writes it atomically). cancel() sends SIGTERM, on which the solver stops cleanly and writes nothing.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from ..solver.fileio import atomic_write_text

__all__ = ["SolverJob", "ACTIVE", "cancel_all", "safe_name", "write_json_atomic"]

ENTRY = Path(__file__).resolve().parent / "solver_entry.py"

# running jobs by a key of the caller's choosing (the armature's rig id): santos.cancel stops them
ACTIVE: dict[str, "SolverJob"] = {}


def write_json_atomic(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def safe_name(name: str) -> str:
    """A file-name-safe form of a task or object name."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name)).strip("_") or "task"


def _wheel_paths() -> list[str]:
    """Folders of this Python's packages (Blender's own and the extensions' wheels), which -I would drop."""
    return [p for p in sys.path if p.endswith(("site-packages", "dist-packages")) and os.path.isdir(p)]


class SolverJob:
    """One prediction in a child process. States: running, done (result.json written), failed, cancelled."""

    def __init__(self, task: dict, job_dir: str | Path, python: str | None = None,
                 python_args: Sequence[str] = (), result_path: str | Path | None = None,
                 csv_path: str | Path | None = None) -> None:
        self.dir = Path(job_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.task_path = self.dir / "task.json"
        self.result_path = Path(result_path) if result_path is not None else self.dir / "result.json"
        self.csv_path = Path(csv_path) if csv_path is not None else None
        for p in (self.result_path, self.csv_path, self.dir / "stdout.log", self.dir / "stderr.log"):
            if p is not None:
                p.unlink(missing_ok=True)
        write_json_atomic(self.task_path, task)
        env = dict(os.environ, SANTOS_EXTRA_SYS_PATH=os.pathsep.join(_wheel_paths()))
        self._out = open(self.dir / "stdout.log", "wb")
        self._err = open(self.dir / "stderr.log", "wb")
        flags = subprocess.CREATE_NEW_PROCESS_GROUP if sys.platform == "win32" else 0
        cmd = [python or sys.executable, *python_args, str(ENTRY), "predict", str(self.task_path),
               "-o", str(self.result_path)] + (["--csv", str(self.csv_path)] if self.csv_path else [])
        self.proc = subprocess.Popen(cmd, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL, env=env,
                                     creationflags=flags)
        self._offset = 0
        self._partial = b""
        self.cancelled = False
        self.phase, self.iteration, self.objective, self.infeasibility = "starting", 0, float("nan"), float("nan")
        self.error: dict | None = None
        self.done: dict | None = None

    # -----------------------------------------------------------------------------------------------------
    def _read_progress(self) -> None:
        try:
            with open(self.dir / "stdout.log", "rb") as fh:
                fh.seek(self._offset)
                chunk = fh.read()
        except FileNotFoundError:
            return
        self._offset += len(chunk)
        lines = (self._partial + chunk).split(b"\n")
        self._partial = lines.pop()
        for line in lines:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            kind = ev.get("event")
            if kind == "iteration":
                self.phase, self.iteration = ev.get("phase", ""), int(ev.get("iteration", 0))
                self.objective, self.infeasibility = float(ev["objective"]), float(ev["infeasibility"])
            elif kind == "error":
                self.error = ev
            elif kind == "done":
                self.done = ev

    def poll(self) -> int | None:
        """The exit code once the process has ended, else None. Updates the progress fields."""
        rc = self.proc.poll()
        self._read_progress()
        if rc is not None:
            self._close()
        return rc

    @property
    def fraction(self) -> float:
        """A rough progress fraction for a bar: the coarse phase fills the first half, the full grid the rest."""
        f = self.iteration / (self.iteration + 60.0)
        return 0.5 * f if self.phase != "full" else 0.5 + 0.5 * f

    @property
    def message(self) -> str:
        if self.phase == "starting":
            return "starting the solver"
        what = "coarse solve" if self.phase == "coarse" else "full solve"
        return f"{what}, iteration {self.iteration}, objective {self.objective:.1f}, infeasibility {self.infeasibility:.1e}"

    def cancel(self, timeout: float = 5.0) -> None:
        """Stop the solver (SIGTERM, then kill after `timeout` s) and wait for it to end."""
        self.cancelled = True
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._close()

    def wait(self, interval: float = 0.1) -> int:
        """Block until the process ends (background mode and scripts); returns its exit code."""
        import time
        while (rc := self.poll()) is None:
            time.sleep(interval)
        return rc

    def _close(self) -> None:
        for fh in (self._out, self._err):
            if not fh.closed:
                fh.close()

    # -----------------------------------------------------------------------------------------------------
    def result(self) -> dict:
        """The result file's content (only after a successful exit)."""
        with open(self.result_path, encoding="utf-8") as fh:
            return json.load(fh)

    def failure(self) -> str:
        """The solver's own words on why it failed (its error message, else the end of its error output)."""
        if self.cancelled:
            return "the prediction was cancelled"
        if self.error is not None:
            return str(self.error.get("message", "the solver failed"))
        try:
            tail = (self.dir / "stderr.log").read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except FileNotFoundError:
            tail = []
        return tail[-1] if tail else f"the solver exited with code {self.proc.returncode}"


def cancel_all() -> None:
    """Cancel every running job (santos.cancel, unregister, file load)."""
    for key in list(ACTIVE):
        ACTIVE.pop(key).cancel()
