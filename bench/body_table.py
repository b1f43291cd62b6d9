# SPDX-License-Identifier: GPL-3.0-or-later
"""The paper's four tasks for the six preset bodies (5th, 50th, 95th percentile women and men): energy, worst
percent capable against the body's own sex, RULA maximum, peak L5/S1 compression, solve time, and where a task is
beyond a body's strength, the limits that fail. Each body and task in a fresh process (cold start included).

    python bench/body_table.py

Prints the README's table (README.md, "A family of bodies"). Not a test: tests/test_bodies.py checks rows of it.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("biceps_curl_1kg", "biceps_curl_25kg", "lever_pull_10N", "lever_pull_500N")
BODIES = ("female-5", "female-50", "female-95", "male-5", "male-50", "male-95")

CHILD = r"""
import json, os, sys, time
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
from solver.predictor import predict
from solver.task import Task
d = json.load(open(sys.argv[2]))
d["body"] = sys.argv[3]
t0 = time.perf_counter()
r = predict(Task.from_dict(d))
e = r.ergonomics
worst = min(e["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"])
failure = r.failure()
print(json.dumps({"success": r.success, "total_J": r.total_J, "worst_joint": worst[0], "worst_pct": worst[1]["min"],
                  "band": worst[1]["band"], "rula": e["rula"]["max"], "l5s1": e["l5s1"]["peak_N"],
                  "time_s": time.perf_counter() - t0, "reason": failure[1] if failure else ""}))
"""


def row(task: str, body: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(ROOT / "solver" / "examples" / f"{task}.json"),
                          body], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cell(r: dict) -> str:
    if not r["success"]:
        return f"| {r['reason']} | | | | {r['time_s']:.1f} |"
    return (f"| {r['total_J']:.1f} | {r['worst_joint']} {r['worst_pct']:.1f} % ({r['band']}) | {r['rula']} | "
            f"{r['l5s1']:.0f} | {r['time_s']:.1f} |")


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    print("| task | body | energy J | worst % capable (own sex) | RULA max | L5/S1 peak N | solve s |")
    print("|---|---|---|---|---|---|---|")
    for task in TASKS:
        for body in BODIES:
            print(f"| {task.replace('_', ' ')} | {body} {cell(row(task, body))}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
