# SPDX-License-Identifier: GPL-3.0-or-later
"""One case of a sweep: its solve on a worker, its outcomes, and its files.

`solve_case` is what a Dask worker runs: a cold prediction of the case's task (so a case's result does not depend
on which worker solved it or what it solved before) by the worker's Predictor, whose built problems stay in the
bounded cache of solver/cache.py between cases. A case that cannot be done (beyond reach, beyond strength, no
feasible motion, an invalid task) is an answer with its reason, not an exception.

Files: DIR/results/<id>.json, the case's santos-result/1 file (Blender's *Load Result* reads it), then
DIR/cases/<id>.json, the case record (santos-sweep-case/1) with the result's SHA-256, each written atomically;
the case record, written last, is what marks a case finished. `read_case` checks both.
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["CASE_SCHEMA", "solve_case", "outcomes_of", "write_case", "read_case", "CaseFileError"]

CASE_SCHEMA = "santos-sweep-case/1"
_local = threading.local()


class CaseFileError(ValueError):
    """A case file that is missing, partial, corrupt or of another case."""


def _predictor() -> Any:
    """This worker thread's Predictor. The kernels run single-threaded: a worker is one core of the sweep."""
    os.environ.setdefault("SANTOS_THREADS", "1")
    if getattr(_local, "predictor", None) is None:
        from ..predictor import Predictor
        _local.predictor = Predictor()
    return _local.predictor


def outcomes_of(result: Any) -> dict:
    """The numbers a sweep compares, from a successful Result: energy (J), peak torque (% of its limit) and its
    joint, the worst percent capable with its joint and band, RULA, and the peak L5/S1 compression with its band."""
    erg = result.ergonomics
    peak = result.data["peak_torque_ratio"]
    k = max(range(len(peak)), key=peak.__getitem__)
    worst_joint, worst = min(erg["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"])
    return {"energy_J": result.total_J, "peak_torque_pct": 100.0 * peak[k], "peak_joint": result.joint_names[k],
            "min_capable_pct": worst["min"], "min_capable_joint": worst_joint, "min_capable_band": worst["band"],
            "rula_max": erg["rula"]["max"], "rula_action_level": erg["rula"]["max_action_level"],
            "l5s1_peak_N": erg["l5s1"]["peak_N"], "l5s1_band": erg["l5s1"]["band"]}


def solve_case(task_doc: dict) -> dict:
    """Predict one case (on a worker). Returns {"status": "ok" | "failed", "failure": None | "beyond reach" |
    "beyond strength" | "infeasible" | "invalid", "reason", "outcomes", "solve": {time_s, iterations, builds (problems
    built for it), worker, started and finished (UNIX time, s)}, "result": the santos-result/1 document or None}."""
    from .. import cache
    from ..bind import UnreachableError
    from ..task import Task, TaskError
    t0, started = time.perf_counter(), time.time()
    builds = cache.stats()["builds"]
    answer: dict[str, Any] = {"status": "failed", "failure": None, "reason": "", "outcomes": None, "result": None}
    iterations = 0
    try:
        result = _predictor().predict(Task.from_dict(task_doc))
        iterations = int(result.solver.get("iterations", 0))
        failure = result.failure()
        if failure is None:
            answer.update(status="ok", outcomes=outcomes_of(result), result=result.data)
        else:
            answer.update(failure=failure[0], reason=failure[1])
    except UnreachableError as e:
        answer.update(failure="beyond reach", reason=str(e))
    except TaskError as e:
        answer.update(failure="invalid", reason=str(e))
    answer["solve"] = {"time_s": time.perf_counter() - t0, "iterations": iterations,
                       "builds": cache.stats()["builds"] - builds, "worker": _worker_name(),
                       "started": started, "finished": time.time()}
    return answer


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


# ---------------------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------------------

def _digest(record: dict) -> str:
    body = {k: v for k, v in record.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_case(folder: Path, case: Any, answer: dict, sweep_name: str, axis_names: tuple[str, ...]) -> dict:
    """Write a finished case: its result file (if it has a motion), then its case record; returns the record."""
    from ..fileio import atomic_write_text
    result_sha = None
    if answer["result"] is not None:
        text = json.dumps(answer["result"], allow_nan=False)
        result_sha = hashlib.sha256(text.encode()).hexdigest()
        atomic_write_text(folder / "results" / f"{case.id}.json", text)
    record = {"schema": CASE_SCHEMA, "id": case.id, "sweep": sweep_name, "body": case.body,
              "axes": dict(zip(axis_names, case.values)), "status": answer["status"], "failure": answer["failure"],
              "reason": answer["reason"], "outcomes": answer["outcomes"], "solve": answer["solve"],
              "result_file": f"results/{case.id}.json" if result_sha else None, "result_sha256": result_sha,
              "task": case.task}
    record["digest"] = _digest(record)
    atomic_write_text(folder / "cases" / f"{case.id}.json", json.dumps(record, indent=1, allow_nan=False))
    return record


def read_case(folder: Path, case: Any) -> dict:
    """The finished record of `case` in FOLDER/cases, checked: whole JSON, this case's id and task, its digest,
    and its result file's SHA-256. Raises CaseFileError naming the problem (then the case is solved again)."""
    path = folder / "cases" / f"{case.id}.json"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CaseFileError("not solved yet") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CaseFileError(f"{path.name} is not a whole JSON file ({e})") from None
    if not isinstance(record, dict) or record.get("schema") != CASE_SCHEMA:
        raise CaseFileError(f"{path.name} is not a {CASE_SCHEMA} record")
    if record.get("digest") != _digest(record):
        raise CaseFileError(f"{path.name} does not match its digest (edited or damaged)")
    if record.get("id") != case.id or record.get("task") != case.task:
        raise CaseFileError(f"{path.name} holds another case")
    if record.get("result_sha256"):
        try:
            data = (folder / record["result_file"]).read_bytes()
        except OSError:
            raise CaseFileError(f"its result file {record['result_file']} is missing") from None
        if hashlib.sha256(data).hexdigest() != record["result_sha256"]:
            raise CaseFileError(f"its result file {record['result_file']} does not match the case record")
    return record
