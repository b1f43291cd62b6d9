# SPDX-License-Identifier: GPL-3.0-or-later
"""The session's solver: one `python -m solver serve` process (solver/serve.py) for this Blender session, with
Blender's Python. No bpy.

Started on first use, restarted on the next request if it died (each request it was answering is then failed
with the process's own last words), and stopped when the add-on unregisters or Blender quits (atexit). If Blender
itself is killed, the service sees the end of its stdin and exits: no orphan processes. A reader thread turns
the service's answer lines into events; poll() hands them to their requests on the caller's (main) thread,
never blocking. Built problems and the last results stay warm in the service, so a re-solve from an earlier
request (warm_start) starts from its multipliers.
"""
from __future__ import annotations

import atexit
import itertools
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["Service", "Request", "session", "stop_session", "ServiceError"]

ENTRY = Path(__file__).resolve().parent / "solver_entry.py"
_ids = itertools.count(1)


class ServiceError(RuntimeError):
    """The solver process could not be started or written to."""


def _wheel_paths() -> list[str]:
    """Folders of this Python's packages (Blender's own and the extensions' wheels), which -I would drop."""
    return [p for p in sys.path if p.endswith(("site-packages", "dist-packages")) and os.path.isdir(p)]


class Request:
    """One solve sent to the service. poll() is None while it runs, then 0 (a result), 1 (a failed solve),
    2 (invalid input), or -1 (cancelled, superseded, or the service died)."""

    def __init__(self, service: Service, rid: int, task: dict, process: subprocess.Popen | None) -> None:
        self.service, self.id, self.task, self.process = service, rid, task, process
        self.phase, self.iteration, self.objective, self.infeasibility = "starting", 0, float("nan"), float("nan")
        self.previews: list[dict] = []           # previews (coarse grid, full-grid draft) not yet taken
        self.outcome: dict | None = None         # the final event: result, error or cancelled
        self.cancelled = False
        self.started = time.monotonic()

    # ---- state ---------------------------------------------------------------------------------------
    def _event(self, ev: dict) -> None:
        kind = ev.get("event")
        if kind == "iteration":
            self.phase, self.iteration = str(ev.get("phase", "")), int(ev.get("iteration", 0))
            self.objective, self.infeasibility = float(ev["objective"]), float(ev["infeasibility"])
        elif kind == "preview":
            self.previews.append(ev["result"])
        elif kind in ("result", "error", "cancelled") and self.outcome is None:
            self.outcome = ev

    def poll(self) -> int | None:
        """The outcome's code once the request has ended, else None (reads what the service has said)."""
        self.service.poll()
        if self.outcome is None:
            return None
        kind = self.outcome["event"]
        return 0 if kind == "result" else int(self.outcome.get("exit", 1)) if kind == "error" else -1

    def take_preview(self) -> dict | None:
        """The newest preview not yet taken (a santos-result/1 dict: the coarse-grid motion or the full-grid
        draft, solver.stage says which), or None."""
        self.service.poll()
        if not self.previews:
            return None
        newest, self.previews = self.previews[-1], []
        return newest

    @property
    def done(self) -> bool:
        return self.poll() is not None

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
        return (f"{what}, iteration {self.iteration}, objective {self.objective:.1f}, "
                f"infeasibility {self.infeasibility:.1e}")

    def result(self) -> dict:
        """The santos-result/1 dict (only after poll() returned 0)."""
        if self.outcome is None or self.outcome["event"] != "result":
            raise RuntimeError(f"request {self.id} has no result: {self.failure()}")
        return self.outcome["result"]

    def failure(self) -> str:
        """The solver's own words on why there is no result."""
        if self.outcome is None:
            return "the prediction is still running"
        if self.outcome["event"] == "cancelled":
            return "the prediction was cancelled" if self.cancelled else str(self.outcome.get("reason", "cancelled"))
        return str(self.outcome.get("message", "the solver failed"))

    # ---- control -------------------------------------------------------------------------------------
    def cancel(self) -> None:
        """Ask the service to stop this request (it ends at the solver's next iteration); does not wait."""
        self.cancelled = True
        if self.outcome is None:
            self.service._send({"op": "cancel", "id": self.id}, quiet=True)

    def wait(self, interval: float = 0.05, timeout: float | None = None) -> int:
        """Block until the request ends (background mode, scripts, tests); returns poll()'s code."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (rc := self.poll()) is None:
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"request {self.id} still running after {timeout} s")
            time.sleep(interval)
        return rc


class Service:
    """The solver service process and its requests. python: the interpreter (default this one)."""

    def __init__(self, python: str | None = None, python_args: Sequence[str] = (),
                 log_dir: str | Path | None = None) -> None:
        self.python, self.python_args = python or sys.executable, tuple(python_args)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.proc: subprocess.Popen | None = None
        self.starts = 0                          # processes started (1 + restarts)
        self.requests: dict[int, Request] = {}
        self._events: queue.Queue = queue.Queue()
        self._lock = threading.Lock()

    # ---- the process ----------------------------------------------------------------------------------
    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def _stderr_path(self) -> Path | None:
        return None if self.log_dir is None else self.log_dir / "solver-service.log"

    def _start(self) -> None:
        env = dict(os.environ, SANTOS_EXTRA_SYS_PATH=os.pathsep.join(_wheel_paths()))
        flags = subprocess.CREATE_NEW_PROCESS_GROUP if sys.platform == "win32" else 0
        err: Any = subprocess.DEVNULL
        if (path := self._stderr_path()) is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            err = open(path, "wb")
        try:
            proc = subprocess.Popen([self.python, *self.python_args, str(ENTRY), "serve"], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, stderr=err, env=env, creationflags=flags, bufsize=0)
        except OSError as e:
            raise ServiceError(f"could not start the solver ({self.python}): {e}") from None
        finally:
            if err is not subprocess.DEVNULL:
                err.close()
        self.proc, self.starts = proc, self.starts + 1
        threading.Thread(target=self._read, args=(proc,), name="santos-service-reader", daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        """Reader thread: every answer line of `proc` into the event queue, then its end."""
        assert proc.stdout is not None
        for line in proc.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            if isinstance(ev, dict):
                self._events.put((proc, ev))
        proc.wait()
        self._events.put((proc, None))

    def _last_words(self) -> str:
        path = self._stderr_path()
        try:
            lines = path.read_text(encoding="utf-8", errors="replace").strip().splitlines() if path else []
        except OSError:
            lines = []
        return lines[-1] if lines else ""

    def _send(self, msg: dict, quiet: bool = False) -> None:
        with self._lock:
            if not self.alive:
                if quiet:
                    return
                self._start()
            assert self.proc is not None and self.proc.stdin is not None
            try:
                self.proc.stdin.write((json.dumps(msg) + "\n").encode())
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError) as e:
                if not quiet:
                    raise ServiceError(f"the solver process stopped taking requests: {e}") from None

    # ---- requests -------------------------------------------------------------------------------------
    def solve(self, task: dict, warm_start: Request | None = None, preview: bool = False) -> Request:
        """Send a solve; warm_start: an earlier request of this service with a result (ignored if the service
        was restarted since, as its result is gone). A newer solve supersedes a running one."""
        self.poll()
        warm = warm_start is not None and warm_start.poll() == 0 and warm_start.process is self.proc and self.alive
        rid = next(_ids)
        msg: dict = {"id": rid, "op": "solve", "task": task}
        if warm:
            msg["warm_start"] = warm_start.id
        if preview:
            msg["preview"] = True
        self._send(msg)
        req = Request(self, rid, task, self.proc)
        self.requests[rid] = req
        self.forget()
        return req

    def poll(self) -> None:
        """Hand every event that has arrived to its request; a process that ended fails its open requests."""
        while True:
            try:
                proc, ev = self._events.get_nowait()
            except queue.Empty:
                return
            if ev is None:                       # that process ended
                code = proc.returncode
                words = self._last_words()
                for req in self.requests.values():
                    if req.outcome is None and req.process is proc:
                        req.outcome = {"event": "error", "exit": 1, "message":
                                       f"the solver process ended unexpectedly (exit code {code})"
                                       + (f": {words}" if words else "") + "; the next prediction restarts it"}
                continue
            req = self.requests.get(ev.get("id"))
            if req is not None and req.process is proc:
                req._event(ev)
            # answers without a request of ours (an error on a malformed line) are dropped

    def forget(self, keep: int = 32) -> None:
        """Drop ended requests beyond the newest `keep` (the service keeps 16 results for warm starts)."""
        ended = [rid for rid, r in self.requests.items() if r.outcome is not None]
        for rid in ended[:-keep]:
            del self.requests[rid]

    def stop(self, timeout: float = 5.0) -> None:
        """Shut the service down (shutdown request, then terminate, then kill) and wait for it."""
        proc = self.proc
        if proc is None:
            return
        if proc.poll() is None:
            try:
                assert proc.stdin is not None
                proc.stdin.write(b'{"op": "shutdown"}\n')
                proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        self.poll()


_session: Service | None = None


def session(python: str | None = None, python_args: Sequence[str] = (), log_dir: str | Path | None = None) -> Service:
    """This Blender session's service (made on first use; its process starts with the first request)."""
    global _session
    if _session is None:
        _session = Service(python, python_args, log_dir)
    return _session


def stop_session() -> None:
    """Stop this session's service (unregister, Blender quitting)."""
    global _session
    if _session is not None:
        _session.stop()
        _session = None


atexit.register(stop_session)
