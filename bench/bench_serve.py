# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: what Live mode waits for. One `python -m solver serve` process per example and tree, spoken to
through its pipes as the add-on does: a cold solve, then warm re-solves from its result (end target up 2 cm and
5 cm, load +20 %), each asking for previews. Times are from writing the request to reading each answer line (the
coarse preview, the draft, the result with its assessment), so they include the assessment, the JSON and the
pipe, which bench_warm.py leaves out. After every result the benchmark waits until the service has gone idle
(it builds the next re-solve's problems after answering, as the designer's next drag would let it). With
--compare TREE the same with another checkout's service, in turn, so both see the same machine load.

    python bench/bench_serve.py [--examples biceps_curl_1kg,...] [--compare TREE] [--repeat N]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = "biceps_curl_1kg,biceps_curl_25kg,lever_pull_10N,lever_pull_500N"
CHANGES = (("end +2 cm", "end", 0.02), ("end +5 cm", "end", 0.05), ("load +20 %", "load", 1.2))
SETTLE_S = 2.0        # after a result: the service builds the next re-solve's problems (about 0.5 s cold)


def changed(task: dict, kind: str, x: float) -> dict:
    """The task after a design change: the end target moved up (+y, m) or the loads scaled."""
    t = copy.deepcopy(task)
    if kind == "end":
        t["waypoints"][-1]["position"][1] += x
    else:
        for load in t["loads"]:
            load["mass"] = load.get("mass", 0.0) * x
            load["force"] = [f * x for f in load.get("force", [0, 0, 0])]
    return t


class Service:
    """A `python -m solver serve` child of `tree`; lines() yields (arrival time, answer)."""

    def __init__(self, tree: Path) -> None:
        env = dict(os.environ, PYTHONPATH=str(tree))
        self.proc = subprocess.Popen([sys.executable, "-m", "solver", "serve"], cwd=tree, env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self.answers: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.answers.put((time.perf_counter(), json.loads(line)))
        self.answers.put((time.perf_counter(), None))

    def solve(self, rid: int, task: dict, warm: int | None) -> dict:
        """Send one solve request and wait for its end: {"preview", "draft", "result": s after the request,
        "data": the result}."""
        req = {"id": rid, "op": "solve", "task": task, "preview": True}
        if warm is not None:
            req["warm_start"] = warm
        assert self.proc.stdin is not None
        t0 = time.perf_counter()
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        seen: dict = {}
        while True:
            t, msg = self.answers.get(timeout=600)
            if msg is None:
                raise RuntimeError("the service ended")
            if msg.get("id") != rid or msg["event"] == "iteration":
                continue
            if msg["event"] == "preview":
                seen.setdefault(msg["result"]["solver"].get("stage", "coarse"), t - t0)
            elif msg["event"] == "result":
                return {**seen, "result": t - t0, "data": msg["result"]}
            else:
                raise RuntimeError(f"request {rid}: {msg}")

    def settle(self) -> None:
        """Wait until the service is idle (its CPU time stops growing)."""
        time.sleep(0.2)
        last = -1.0
        while True:
            with open(f"/proc/{self.proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            if cpu == last:
                return
            last = cpu
            time.sleep(0.25)

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"op": "shutdown"}) + "\n")
        self.proc.stdin.flush()
        self.proc.wait(timeout=60)


def phases(data: dict) -> str:
    its = data["solver"]["iterations_best_start"]
    way = " <" if data["solver"].get("motion_from") == "preview" else ""   # the motion from the preview's way
    return "+".join(str(its[k]) for k in ("coarse", "draft", "full") if k in its) + \
        (f" p{its['from_preview']}{way}" if "from_preview" in its else "")


def run(tree: Path, name: str, label: str, rows: dict) -> None:
    task = json.loads((tree / "solver" / "examples" / f"{name}.json").read_text())
    service = Service(tree)
    try:
        cold = service.solve(1, task, None)
        service.settle()
        print(f"{label:<6} {name:<17} {'cold':<11} {cold['result']:>7.2f} {'':>7} {'':>7} {'':>7} "
              f"{phases(cold['data']):>12} {cold['data']['metabolic']['total_J']:>9.2f}", flush=True)
        for i, (change, kind, x) in enumerate(CHANGES):
            w = service.solve(2 + i, changed(task, kind, x), 1)
            service.settle()
            solve_s = w["data"]["solver"]["wall_time_s"]
            rows.setdefault(label, []).append(w)
            print(f"{label:<6} {name:<17} {change:<11} {w['result']:>7.2f} {w.get('coarse', float('nan')):>7.2f} "
                  f"{w.get('draft', float('nan')):>7.2f} {w['result'] - solve_s:>7.2f} {phases(w['data']):>12} "
                  f"{w['data']['metabolic']['total_J']:>9.2f}", flush=True)
    finally:
        service.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", default=EXAMPLES)
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    trees = [("this", ROOT)] + ([("other", args.compare.resolve())] if args.compare else [])
    print("seconds after the request; 'after' = result minus the solve's own wall time (assessment, JSON, pipe)")
    print(f"{'tree':<6} {'example':<17} {'solve':<11} {'result':>7} {'preview':>7} {'draft':>7} {'after':>7} "
          f"{'iterations':>12} {'J':>9}")
    rows: dict[str, list[dict]] = {}
    for _ in range(args.repeat):
        for name in args.examples.split(","):
            for label, tree in trees:
                run(tree, name, label, rows)
    for label, _ in trees:
        rs = rows.get(label, [])
        if rs:
            med = {k: statistics.median(r[k] for r in rs if k in r) for k in ("result", "coarse", "draft")}
            print(f"{label}: re-solves {len(rs)}, medians: result {med['result']:.2f} s, preview "
                  f"{med['coarse']:.2f} s, draft {med['draft']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
