# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: a new body must cost nothing extra. In one process, predict the 1 kg curl for several bodies in
turn and print, per body, the time to build the CasADi functions and solvers (build), the whole predict() and
its IPOPT iterations and time per iteration. The first body builds everything; with the body's numbers as inputs
(solver/params.py) the next ones build nothing. With --compare TREE the same runs in another checkout (e.g. the
commit before, whose kernels had the numbers as constants), alternating, so both see the same machine load.

    python bench/bench_bodies.py [--compare TREE] [--repeat N]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BODIES = ("female-5", "male-50", "male-95", "female-50")

CHILD = r"""
import json, os, sys, time
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
from solver.predictor import predict
from solver.task import Task
d = json.load(open(os.path.join(sys.argv[1], "solver", "examples", "biceps_curl_1kg.json")))
out = []
for body in sys.argv[2].split(","):
    t0 = time.perf_counter()
    r = predict(Task.from_dict({**d, "body": body}), assessment=False)
    wall = time.perf_counter() - t0
    out.append({"body": body, "build_s": r.solver["build_time_s"], "predict_s": wall,
                "iterations": r.solver["iterations"], "total_J": r.total_J})
print(json.dumps(out))
"""


def run(tree: Path) -> list[dict]:
    p = subprocess.run([sys.executable, "-c", CHILD, str(tree), ",".join(BODIES)], capture_output=True, text=True,
                       check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    trees = [("this", ROOT)] + ([("other", args.compare.resolve())] if args.compare else [])
    runs: dict[str, list[list[dict]]] = {name: [] for name, _ in trees}
    for _ in range(args.repeat):
        for name, tree in trees:
            runs[name].append(run(tree))
    print(f"{'tree':<6} {'body':<10} {'build s':>8} {'predict s':>9} {'iterations':>10} {'ms/iter':>8} {'J':>9}")
    for name, _ in trees:
        for i, body in enumerate(BODIES):
            rows = [r[i] for r in runs[name]]
            build = statistics.median(r["build_s"] for r in rows)
            wall = statistics.median(r["predict_s"] for r in rows)
            its = rows[0]["iterations"]
            ms = statistics.median(1000 * (r["predict_s"] - r["build_s"]) / r["iterations"] for r in rows)
            print(f"{name:<6} {body:<10} {build:>8.3f} {wall:>9.2f} {its:>10d} {ms:>8.1f} {rows[0]['total_J']:>9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
