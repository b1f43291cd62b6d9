# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: solve the paper's four examples, each in a fresh Python process (cold start included).

Prints per example: wall time of predict() (building the CasADi functions and IPOPT included; since the solver
became a library, the ergonomic assessment too), the whole process (imports too), IPOPT iterations, time per
iteration, energy against the paper; then the median. With --hessian it also compares IPOPT's exact Hessian with
its limited-memory (L-BFGS) approximation on the 1 kg curl. With --compare TREE it times another checkout of the
project (an older commit, `git worktree add`) in turn with this one, run by run, and prints both.
With --cli it times whole `python -m solver predict TASK -o RESULT` processes instead (interpreter start, imports,
the solve, the assessment and the result file: what a user waits for), reading the iterations from the result.
The kernels follow SANTOS_KERNELS (solver/ocp/compiled.py) in both trees.
Usage: python bench/bench_examples.py [--hessian] [--cli] [--repeat N] [--compare TREE]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAPER_J = {"biceps_curl_1kg": 224.80, "biceps_curl_25kg": 699.22, "lever_pull_10N": 248.99, "lever_pull_500N": 917.04}

CHILD = r"""
import json, os, sys, time
t0 = time.perf_counter()
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):   # as python -m solver does (solver/__main__.py)
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
try:
    from solver.predictor import predict
except ImportError:                                        # a checkout from before solver/predictor.py
    from solver.predict import predict
from solver.task import Task
d = json.load(open(sys.argv[2]))
d["options"].update(json.loads(sys.argv[3]))
task = Task.from_dict(d)
t1 = time.perf_counter()
r = predict(task)
t2 = time.perf_counter()
its = r.solver["iterations_best_start"]
print(json.dumps({"predict_s": t2 - t1, "process_s": t2 - t0, "iterations": r.solver["iterations"],
                  "phases": its, "success": r.success, "total_J": r.total_J, "build_s": r.solver["build_time_s"]}))
"""


def run(name: str, options: dict, tree: Path = ROOT) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), str(tree / "solver" / "examples" / f"{name}.json"),
                          json.dumps(options)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_cli(name: str, tree: Path = ROOT) -> dict:
    """One whole `python -m solver predict` process of example `name` in `tree`, timed from outside."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.json"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "solver", "predict", str(tree / "solver" / "examples" / f"{name}.json"),
                        "-o", str(out), "--quiet"], cwd=tree, capture_output=True, text=True, check=True,
                       env={**os.environ, "PYTHONPATH": str(tree)})
        wall = time.perf_counter() - t0
        r = json.loads(out.read_text())
    s = r["solver"]
    return {"predict_s": s["wall_time_s"], "process_s": wall, "iterations": s["iterations"],
            "phases": s["iterations_best_start"], "success": s["success"], "total_J": r["metabolic"]["total_J"],
            "build_s": s["build_time_s"]}


def _row(label: str, name: str, runs: list[dict], key: str = "predict_s") -> float:
    r = sorted(runs, key=lambda x: x[key])[len(runs) // 2]
    phases = "+".join(f"{v}" for v in r["phases"].values()) + f" ({'+'.join(r['phases'])})"
    print(f"{label:<24} {r['predict_s']:>9.2f} {r['process_s']:>9.2f} {r['build_s']:>7.2f} {phases:>18} "
          f"{1000 * r['predict_s'] / max(r['iterations'], 1):>7.1f} {r['total_J']:>8.2f} {PAPER_J[name]:>8.2f} "
          f"{'yes' if r['success'] else 'NO':>3}", flush=True)
    return r[key]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hessian", action="store_true", help="also compare exact and limited-memory Hessians")
    ap.add_argument("--repeat", type=int, default=1, help="runs per example (the median is reported)")
    ap.add_argument("--compare", type=Path, help="another checkout to time in turn with this one")
    ap.add_argument("--cli", action="store_true", help="time whole python -m solver predict processes")
    args = ap.parse_args()
    one = (lambda name, tree=ROOT: run_cli(name, tree)) if args.cli else (lambda name, tree=ROOT: run(name, {}, tree))
    print(f"{'example':<24} {'predict s':>9} {'process s':>9} {'build s':>7} {'iterations':>18} {'ms/iter':>7} "
          f"{'ours J':>8} {'paper J':>8} {'ok':>3}")
    times, other = [], []
    for name in PAPER_J:
        runs, runs_other = [], []
        for _ in range(args.repeat):                   # alternate, so both see the same machine load
            runs.append(one(name))
            if args.compare:
                runs_other.append(one(name, args.compare.resolve()))
        key = "process_s" if args.cli else "predict_s"
        times.append(_row(name if not args.compare else f"{name} (this)", name, runs, key))
        if args.compare:
            other.append(_row(f"{name} (other)", name, runs_other, key))
    print(f"median {'CLI process' if args.cli else 'predict'} wall time: {statistics.median(times):.2f} s (max {max(times):.2f} s)"
          + (f"; the other checkout: {statistics.median(other):.2f} s (max {max(other):.2f} s)" if other else ""))
    if args.hessian:
        print("\nHessian choice, 1 kg curl, full grid only (no coarse start):")
        for h in ("exact", "limited-memory"):
            r = run("biceps_curl_1kg", {"hessian": h, "coarse_samples": 0})
            print(f"  {h:<15} {r['predict_s']:7.2f} s  {r['iterations']:5d} iterations  {r['total_J']:8.2f} J  "
                  f"{'converged' if r['success'] else 'FAILED'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
