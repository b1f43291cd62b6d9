# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: a design sweep's throughput on a local Dask cluster of 1 and of 2 workers, in the same run.

The paper's 1 kg curl (2 s, 51 samples) for female-5, female-50, male-50 and male-95 with the load at 1, 2, 3 and
4 kg: 16 cold solves. Each configuration is the whole `python -m solver sweep` command into a fresh folder (cluster
start included), --repeat times, alternating with the way without a sweep: the same 16 cases predicted one after
another in one process, the per-sample kernels on every core (as the batch does). Prints, per run, the wall time,
the solving span (first case started to last case finished, from the case records), cases per minute over each,
the iterations, and the speed-up of 2 workers over 1; then what a cluster of 64 single-core workers would give at
the measured per-worker rate and efficiency.
The kernels follow SANTOS_KERNELS (compiled kernels are compiled once, before the first timed run).

    python bench/bench_sweep.py [--repeat 2] [--workers 1 2]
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


def sweep_doc() -> dict:
    return {"schema": "santos-sweep/1", "name": "bench_curl",
            "task": str(ROOT / "solver/examples/biceps_curl_1kg.json"),
            "bodies": ["female-5", "female-50", "male-50", "male-95"], "axes": {"loads[0].mass": [1, 2, 3, 4]}}


SEQUENTIAL = r"""
import json, os, sys, time
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
t0 = time.perf_counter()
from solver.predictor import Predictor
from solver.sweep import Sweep
from solver.task import Task
sweep = Sweep.from_file(sys.argv[2])
p = Predictor()
t1 = time.perf_counter()
its = ok = 0
for case in sweep.cases:
    r = p.predict(Task.from_dict(case.task))
    its += r.solver["iterations"]; ok += r.success
print(json.dumps({"wall": time.perf_counter() - t0, "span": time.perf_counter() - t1, "iterations": its, "ok": ok,
                  "cases": len(sweep.cases)}))
"""


def label(workers: int) -> str:
    return f"{workers} worker(s)" if workers else "one process, in turn"


def sequential(spec: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", SEQUENTIAL, str(ROOT), str(spec)], capture_output=True, text=True,
                         check=True)
    return {"workers": 0, **json.loads(out.stdout.strip().splitlines()[-1])}


def one_run(spec: Path, workers: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench_sweep_{workers}_"))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "solver", "sweep", str(spec), "-o", str(out), "--workers", str(workers)],
                       cwd=ROOT, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"sweep failed ({r.returncode}):\n{r.stderr}")
    recs = [json.loads(p.read_text()) for p in (out / "cases").glob("*.json")]
    span = max(c["solve"]["finished"] for c in recs) - min(c["solve"]["started"] for c in recs)
    return {"workers": workers, "cases": len(recs), "wall": wall, "span": span,
            "iterations": sum(c["solve"]["iterations"] for c in recs),
            "ok": sum(c["status"] == "ok" for c in recs),
            "case_s": statistics.median(c["solve"]["time_s"] for c in recs)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    spec = Path(tempfile.mkdtemp(prefix="bench_sweep_")) / "sweep.json"
    spec.write_text(json.dumps(sweep_doc()))
    if os.environ.get("SANTOS_KERNELS", "auto") != "vm":     # compile (or find) the kernels before timing
        warm = dict(os.environ, SANTOS_KERNELS="compiled", PYTHONPATH=str(ROOT))
        subprocess.run([sys.executable, "-m", "solver", "predict", str(ROOT / "solver/examples/biceps_curl_1kg.json"),
                        "-q"], cwd=ROOT, env=warm, check=True, capture_output=True)
    runs = []
    for k in range(args.repeat):
        for w in (0, *args.workers):
            r = one_run(spec, w) if w else sequential(spec)
            runs.append(r)
            what = label(w)
            print(f"run {k + 1}, {what}: {r['cases']} cases ({r['ok']} ok), wall {r['wall']:.1f} s "
                  f"({60 * r['cases'] / r['wall']:.1f} cases/min), solving span {r['span']:.1f} s "
                  f"({60 * r['cases'] / r['span']:.1f} cases/min), "
                  + (f"median case {r['case_s']:.1f} s, " if w else "") + f"{r['iterations']} iterations", flush=True)
    print()
    rate = {}
    for w in (0, *args.workers):
        mine = [r for r in runs if r["workers"] == w]
        wall = statistics.median(r["wall"] for r in mine)
        span = statistics.median(r["span"] for r in mine)
        n = mine[0]["cases"]
        rate[w] = 60 * n / span
        what = label(w)
        print(f"{what}: median wall {wall:.1f} s = {60 * n / wall:.1f} cases/min; median solving span "
              f"{span:.1f} s = {rate[w]:.1f} cases/min" + (f" ({rate[w] / w:.1f} per worker)" if w else ""))
    if 1 in rate and len(rate) > 2:
        top = max(rate)
        print(f"the sweep on {top} workers against one process in turn: {rate[top] / rate[0]:.2f}x")
        eff = rate[top] / (top * rate[1])
        print(f"speed-up of {top} workers over 1: {rate[top] / rate[1]:.2f}x (efficiency {100 * eff:.0f} %)")
        print(f"a 64-core cluster at that efficiency: about {64 * rate[1] * eff:.0f} cases/min "
              f"({64 * rate[1] * eff * 60:.0f} per hour)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
