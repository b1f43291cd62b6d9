# SPDX-License-Identifier: GPL-3.0-or-later
"""A persistent solver process: `python -m solver serve`, JSON lines on stdin and stdout (docs/formats.md).

Requests, one JSON object per line:
    {"id": 1, "op": "solve", "task": {...}}                   predict a task (santos-task/1 object)
    {"id": 2, "op": "solve", "task": {...}, "warm_start": 1}  re-solve from request 1's result (its multipliers too)
    {"id": 3, "op": "solve", "task": {...}, "preview": true}  also answer with the coarse-grid motion first (and,
                                                              warm, with the full-grid draft next)
    {"op": "cancel", "id": 2}                                 stop request 2 (running or waiting)
    {"op": "shutdown"}                                        stop the running solve and exit 0
Answers, one JSON object per line, each with the request's id:
    {"id": 1, "event": "iteration", "start", "phase", "iteration", "objective", "infeasibility"}
    {"id": 3, "event": "preview", "result": {...}}            the coarse-grid motion, then for a warm re-solve the
                                                              full-grid draft (santos-result/1, solver.preview true,
                                                              solver.stage "coarse" or "draft", no assessment),
                                                              before the full solve ends
    {"id": 1, "event": "result", "result": {...}}             a santos-result/1 object, with its assessment
    {"id": 1, "event": "error", "exit": 1 | 2, "message": "..."}   1 a failed solve, 2 invalid input
    {"id": 1, "event": "cancelled", "reason": "..."}           cancelled, or superseded by a newer solve
A newer solve supersedes an older one: the running solve is stopped and a waiting one dropped, so the newest
request is answered first. Bad messages get an error line (id null where none could be read); the process lives
on. The process keeps the last results for warm starts, and solves in one Predictor, so built problems stay warm.
"""
from __future__ import annotations

import json
import sys
import threading
from collections import OrderedDict
from typing import Any, TextIO

from .bind import UnreachableError
from .model import RigError
from .predictor import PredictionCancelled, Predictor
from .task import Task, TaskError

__all__ = ["Server", "main", "KEEP_RESULTS"]

KEEP_RESULTS = 16          # results kept for warm starts, the newest


class _Request:
    def __init__(self, rid: Any, task: Task, warm_start: Any, preview: bool = False) -> None:
        self.id, self.task, self.warm_start, self.preview = rid, task, warm_start, preview
        self.cancelled: str | None = None        # why, once cancelled


class Server:
    """Reads requests from `inp`, answers on `out`; solves one request at a time in a worker thread."""

    def __init__(self, inp: TextIO, out: TextIO) -> None:
        self.inp, self.out = inp, out
        self._write_lock = threading.Lock()
        self._cv = threading.Condition()
        self._pending: _Request | None = None
        self._current: _Request | None = None
        self._stopping = False
        self._gone = False                  # the output pipe broke: the client has gone
        self._results: OrderedDict[Any, Any] = OrderedDict()
        self._predictor = Predictor()

    # ---- output ----------------------------------------------------------------------------------------
    def emit(self, obj: dict) -> None:
        """One answer line; if the client is gone (a broken pipe), the running solve stops and the server ends
        at the end of its input, which follows."""
        line = json.dumps(obj, allow_nan=False)
        with self._write_lock:
            if self._gone:
                return
            try:
                self.out.write(line + "\n")
                self.out.flush()
            except (BrokenPipeError, OSError, ValueError):
                self._gone = True
                if self._current is not None and self._current.cancelled is None:
                    self._current.cancelled = "the client is gone"

    def _error(self, rid: Any, code: int, message: str) -> None:
        self.emit({"id": rid, "event": "error", "exit": code, "message": message})

    # ---- input -----------------------------------------------------------------------------------------
    def handle(self, line: str) -> bool:
        """One request line; False once the server should stop."""
        if not line.strip():
            return True
        try:
            msg = json.loads(line)
        except ValueError as e:
            self._error(None, 2, f"not a JSON line: {e}")
            return True
        if not isinstance(msg, dict):
            self._error(None, 2, "a request must be a JSON object with an 'op'")
            return True
        op, rid = msg.get("op"), msg.get("id")
        if op == "shutdown":
            return False
        if op == "cancel":
            self._cancel(rid, "cancelled on request")
            return True
        if op != "solve":
            self._error(rid, 2, f"unknown op {op!r}; the ops are solve, cancel, shutdown")
            return True
        if rid is None or isinstance(rid, (dict, list)):
            self._error(None, 2, "a solve request needs an 'id' (a number or a string)")
            return True
        try:
            task = Task.from_dict(msg.get("task"))
        except TaskError as e:
            self._error(rid, 2, str(e))
            return True
        warm = msg.get("warm_start")
        if warm is not None and warm not in self._results:
            self._error(rid, 2, f"warm_start: no result of request {warm!r} is kept (the last {KEEP_RESULTS} are)")
            return True
        preview = msg.get("preview", False)
        if not isinstance(preview, bool):
            self._error(rid, 2, f"preview must be true or false, not {preview!r}")
            return True
        self._submit(_Request(rid, task, warm, preview))
        return True

    def _submit(self, req: _Request) -> None:
        with self._cv:
            if self._pending is not None:
                dropped, self._pending = self._pending, None
                self.emit({"id": dropped.id, "event": "cancelled", "reason": f"superseded by request {req.id!r}"})
            if self._current is not None and self._current.cancelled is None:
                self._current.cancelled = f"superseded by request {req.id!r}"
            self._pending = req
            self._cv.notify()

    def _cancel(self, rid: Any, why: str) -> None:
        with self._cv:
            if self._pending is not None and self._pending.id == rid:
                dropped, self._pending = self._pending, None
                self.emit({"id": dropped.id, "event": "cancelled", "reason": why})
            elif self._current is not None and self._current.id == rid:
                self._current.cancelled = why
            else:
                self._error(rid, 2, f"cancel: no request {rid!r} is running or waiting")

    # ---- the worker ----------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stopping:
                    self._cv.wait()
                if self._pending is None:
                    return
                req, self._pending = self._pending, None
                self._current = req
            try:
                self._solve(req)
            finally:
                with self._cv:
                    self._current = None

    def _solve(self, req: _Request) -> None:
        def progress(event: dict) -> bool:
            if req.cancelled is not None or self._stopping or self._gone:
                return False
            self.emit({"id": req.id, **event})
            return True

        def preview(result: Any) -> bool:
            if req.cancelled is not None or self._stopping:
                return False
            self.emit({"id": req.id, "event": "preview", "result": result.data})
            return True

        warm = self._results.get(req.warm_start) if req.warm_start is not None else None
        try:
            result = self._predictor.predict(req.task, progress=progress, warm_start=warm,
                                             preview=preview if req.preview else None)
        except PredictionCancelled:
            self.emit({"id": req.id, "event": "cancelled", "reason": req.cancelled or "the server is stopping"})
            return
        except (UnreachableError, TaskError, RigError) as e:
            self._error(req.id, 2, str(e))
            return
        except Exception as e:                      # a fault in one request must not end the service
            self._error(req.id, 1, f"{type(e).__name__}: {e}")
            return
        self._results[req.id] = result
        while len(self._results) > KEEP_RESULTS:
            self._results.popitem(last=False)
        if req.cancelled is not None:
            self.emit({"id": req.id, "event": "cancelled", "reason": req.cancelled})
        elif not result.success:
            violated = result.data["constraints"]["violated"]
            detail = "; ".join(violated) if violated else f"IPOPT ended with {result.solver['status']}"
            self._error(req.id, 1, f"the solve failed: {detail}")
        else:
            self.emit({"id": req.id, "event": "result", "result": result.data})
            with self._cv:
                idle = self._pending is None and not self._stopping
            if idle:                                   # the next re-solve of this shape starts at once
                self._predictor.prepare_warm(result)

    def serve(self) -> int:
        """Answer requests until shutdown or the end of the input; returns the exit code (0)."""
        worker = threading.Thread(target=self._work, name="santos-solver", daemon=True)
        worker.start()
        for line in self.inp:
            if not self.handle(line):
                break
        with self._cv:
            self._stopping = True
            if self._current is not None and self._current.cancelled is None:
                self._current.cancelled = "the server is stopping"
            if self._pending is not None:
                self.emit({"id": self._pending.id, "event": "cancelled", "reason": "the server is stopping"})
                self._pending = None
            self._cv.notify()
        worker.join()
        return 0


def main() -> int:
    return Server(sys.stdin, sys.stdout).serve()
