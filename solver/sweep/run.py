# SPDX-License-Identifier: GPL-3.0-or-later
"""Running a sweep on Dask: a local cluster of the machine's cores, or an existing cluster by its address.

Cases go to the scheduler in order of their problem shape, so that consecutive cases share a built problem in the
workers' caches; Dask's queuing hands each single-threaded worker the next case as it frees up. Each finished case
is written at once (solver/sweep/case.py), so an interrupted or crashed sweep keeps every finished case and a rerun
solves only the rest. A worker that dies mid-case has its case rescheduled by Dask on another worker (up to the
scheduler's `allowed-failures`, 3 by default); a case that still has no answer is reported with the reason and
is solved again on the next run.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .case import CaseFileError, read_case, solve_case, write_case
from .spec import Case, Sweep

__all__ = ["run_sweep", "plan", "ClusterError", "default_workers", "estimate_case_s", "solver_fingerprint"]

RETRIES = 1                     # reruns of a case whose solve raised (not a worker's death: Dask reschedules that)
# Seconds per case on one worker of this machine, per output sample, for a warm worker (bench/bench_sweep.py).
SECONDS_PER_SAMPLE = 0.08


class ClusterError(RuntimeError):
    """The cluster cannot be reached or its workers cannot run the solver."""


def default_workers() -> int:
    """One worker per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def estimate_case_s(case: Case) -> float:
    """A rough solve time of one case on one core (s): proportional to its samples and control points."""
    return SECONDS_PER_SAMPLE * case.samples * case.control_points / 8


def plan(sweep: Sweep, out: Path | None = None, workers: int | None = None) -> str:
    """The cases of a sweep, listed without solving: their count, and the estimated time on `workers` cores."""
    names = sweep.axis_names
    finished = set()
    if out is not None and (out / "cases").is_dir():
        for c in sweep.cases:
            try:
                read_case(out, c)
                finished.add(c.id)
            except CaseFileError:
                pass
    n = workers or default_workers()
    left = [c for c in sweep.cases if c.id not in finished]
    total_s = sum(estimate_case_s(c) for c in left)
    lines = [f"sweep {sweep.name}: {len(sweep.cases)} cases = {len(sweep.points)} design points "
             f"({sweep.combine} of {', '.join(f'{p} ({len(v)})' for p, v in sweep.axes)}) x {len(sweep.body_names)} "
             f"bodies ({', '.join(sweep.body_names)})"]
    if finished:
        lines.append(f"  {len(finished)} finished in {out}, {len(left)} to solve")
    lines.append(f"  estimated {_duration(total_s)} on one core, {_duration(total_s / n)} on {n} workers")
    lines.append("")
    lines.append(f"  {'id':<16}  {'body':<14} " + " ".join(f"{p:>{max(len(p), 8)}}" for p in names)
                 + f" {'samples':>7}  state")
    for c in sweep.cases:
        vals = " ".join(f"{_short(v):>{max(len(p), 8)}}" for p, v in zip(names, c.values))
        lines.append(f"  {c.id:<16}  {c.body:<14} {vals} {c.samples:>7}  "
                     + ("finished" if c.id in finished else "to solve"))
    return "\n".join(lines)


def _short(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).replace(" ", "")


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


# ---------------------------------------------------------------------------------------------------------
# The cluster
# ---------------------------------------------------------------------------------------------------------

def solver_fingerprint() -> str:
    """The SHA-256 of the solver's source files and rig data, and of CasADi's version: equal where the same
    solver runs (so a cluster's workers predict what this machine would)."""
    import hashlib

    import casadi
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(casadi.__version__.encode())
    for p in sorted([*root.rglob("*.py"), *(root.parent / "rigs").glob("*.toml")]):
        if "__pycache__" not in p.parts:
            h.update(str(p.relative_to(root.parent)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _probe() -> str:
    """Runs on each worker: the solver's fingerprint there (this function's own import proves it is installed)."""
    return solver_fingerprint()


def connect(scheduler: str | None, workers: int | None, log: Callable[[str], Any]) -> tuple[Any, Any]:
    """(client, cluster or None): a LocalCluster of `workers` single-threaded worker processes, or a client of the
    scheduler at `scheduler` (then `workers`, if given, is how many workers to wait for)."""
    import logging

    from distributed import Client, LocalCluster
    cluster = None
    try:
        if scheduler is None:
            n = workers or default_workers()
            root = str(Path(__file__).resolve().parents[2])
            env = {"SANTOS_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                   "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH"))))}
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   silence_logs=logging.ERROR, env=env)
            client = Client(cluster)
            log(f"local Dask cluster: {n} workers, one thread each; dashboard {client.dashboard_link}")
        else:
            client = Client(scheduler, timeout="20s")
            if workers:
                client.wait_for_workers(workers, timeout=120)
            n = len(client.scheduler_info(n_workers=-1)["workers"])
            log(f"Dask cluster at {scheduler}: {n} workers; dashboard {client.dashboard_link}")
    except (OSError, TimeoutError) as e:
        if cluster is not None:
            cluster.close()
        where = f"the Dask scheduler at {scheduler}" if scheduler else "a local Dask cluster"
        raise ClusterError(f"cannot reach {where}: {e}") from None
    problem = None
    try:
        other = {w: f for w, f in client.run(_probe).items() if f != solver_fingerprint()}
        if other:
            problem = (f"{len(other)} of the cluster's workers run another version of the solver ({', '.join(other)})"
                       ": install this one there: pip install 'santos-ergonomics-solver[sweep]' from this checkout")
    except Exception as e:                                   # an unpickling error, raised on the worker
        problem = (f"the cluster's workers cannot run the solver ({type(e).__name__}: {e}); install it there: pip "
                   "install 'santos-ergonomics-solver[sweep]' from this checkout")
    if problem is not None:
        client.close()
        if cluster is not None:
            cluster.close()
        raise ClusterError(problem)
    return client, cluster


# ---------------------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------------------

class _Stop(Exception):
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def run_sweep(sweep: Sweep, out: Path, scheduler: str | None = None, workers: int | None = None,
              log: Callable[[str], Any] = print, fresh: bool = False) -> tuple[dict, dict, int | None]:
    """Solve every case of `sweep` not finished in OUT (all with `fresh`); returns (records by case id, the
    reasons of cases that ended without an answer by id, the signal that stopped the run or None)."""
    from tqdm import tqdm
    (out / "cases").mkdir(parents=True, exist_ok=True)
    (out / "results").mkdir(exist_ok=True)
    records: dict[str, dict] = {}
    todo: list[Case] = []
    for c in sweep.cases:
        if fresh:
            todo.append(c)
            continue
        try:
            records[c.id] = read_case(out, c)
        except CaseFileError as e:
            if str(e) != "not solved yet":
                log(f"case {c.id} ({c.body}) is solved again: {e}")
            todo.append(c)
    log(f"sweep {sweep.name}: {len(sweep.cases)} cases, {len(records)} finished before, {len(todo)} to solve")
    lost: dict[str, str] = {}
    if not todo:
        return records, lost, None

    old = {s: signal.signal(s, _raise_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    client = cluster = futures = None
    bar = tqdm(total=len(sweep.cases), initial=len(records), unit="case", desc=sweep.name, file=sys.stderr,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    counts = {"ok": sum(r["status"] == "ok" for r in records.values()),
              "failed": sum(r["status"] != "ok" for r in records.values())}
    stopped = None
    t0 = time.perf_counter()
    try:
        client, cluster = connect(scheduler, workers, log)
        from distributed import as_completed
        order = sorted(todo, key=lambda c: (c.shape, c.index))
        futures = {}
        for i, c in enumerate(order):
            fut = client.submit(solve_case, c.task, key=f"santos-case-{c.id}", retries=RETRIES,
                                priority=len(order) - i)
            futures[fut] = c
        done_now = 0
        for fut in as_completed(futures):
            c = futures[fut]
            try:
                answer = fut.result()
            except Exception as e:                            # KilledWorker, a lost cluster, a bug on the worker
                lost[c.id] = f"no answer: {type(e).__name__}: {e}".strip()
                line = f"{c.body}: {lost[c.id]}"
            else:
                records[c.id] = write_case(out, c, answer, sweep.name, sweep.axis_names)
                counts["ok" if answer["status"] == "ok" else "failed"] += 1
                line = (f"{c.body}: {answer['outcomes']['energy_J']:.1f} J" if answer["status"] == "ok"
                        else f"{c.body}: {answer['failure']}: {answer['reason']}")
                line += f" ({answer['solve']['time_s']:.1f} s on {answer['solve']['worker']})"
            done_now += 1
            bar.update(1)
            left = len(todo) - done_now
            bar.set_postfix({"ok": counts["ok"], "failed": counts["failed"] + len(lost), "left": left}, refresh=False)
            eta = (time.perf_counter() - t0) / done_now * left
            values = ", ".join(f"{p}={_short(v)}" for p, v in zip(sweep.axis_names, c.values))
            msg = (f"[{len(records) + len(lost)}/{len(sweep.cases)}] {values} {line}; ok {counts['ok']}, failed "
                   f"{counts['failed'] + len(lost)}, left {left}, eta {_duration(eta)}")
            if bar.disable:
                log(msg)
            else:
                bar.write(msg, file=sys.stderr)
    except _Stop as e:
        stopped = e.signum
        log(f"stopped by {e}: {len(records)} finished cases are kept in {out / 'cases'}; run the sweep again to "
            "solve the rest")
    finally:
        bar.close()
        for s, h in old.items():
            signal.signal(s, h)
        if client is not None:
            if futures and stopped is not None:
                client.cancel(list(futures))
            client.close()
        if cluster is not None:
            cluster.close()
    return records, lost, stopped


def _raise_stop(signum: int, _frame: Any) -> None:
    raise _Stop(signum)
