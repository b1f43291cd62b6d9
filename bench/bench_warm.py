# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: re-solving after a design change, in a warm process. Per example: a cold predict(), then warm
re-solves from its result after the end target moved up 2 cm and 5 cm and after the load grew 20 %, each with
the time to its coarse preview where the tree has previews. With --compare TREE the same in another checkout, in
turn, so both see the same machine load. Where the tree hands over a full-grid draft after the preview, its time
is printed too, with the iterations per phase ("p N": the preview way of the race to the motion, N iterations;
"<" where it won). As in the solver service, the re-solves' problems are built after the cold solve
(Predictor.prepare_warm, where the tree has it), before the re-solves are timed. The kernels follow SANTOS_KERNELS
(ocp/compiled.py) in both trees. --path adds the 3 s reach along its path at the given pace, its control points
automatic (bench_scaling.py's "path, auto"), whose end moves with the path's last point: Live mode on a path.

    python bench/bench_warm.py [--examples biceps_curl_1kg,...] [--path] [--compare TREE]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import copy, inspect, json, os, sys, time
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):    # before numpy starts its BLAS, as `python -m solver` does
    os.environ.setdefault(var, "1")
import numpy as np
sys.path.insert(0, sys.argv[1])
from solver.predictor import Predictor
from solver.task import Task
name = os.path.basename(sys.argv[2]).removesuffix(".json")       # an example's name, or a task file's path
d = json.load(open(sys.argv[2] if sys.argv[2].endswith(".json") else
                   os.path.join(sys.argv[1], "solver", "examples", name + ".json")))
p = Predictor()
has_preview = "preview" in inspect.signature(p.predict).parameters
seen = []   # (time, stage) of each preview handed over
kw = {"preview": lambda res: seen.append((time.perf_counter(), res.solver.get("stage", "coarse")))} \
    if has_preview else {}
def shown(t0):
    at = {stage: t for t, stage in seen if t > t0}
    return " ".join(f"{at[s] - t0:>7.2f}" if s in at else f"{'-':>7}" for s in ("coarse", "draft"))
def phases(r):
    its = r.solver["iterations_best_start"]
    way = " <" if r.solver.get("motion_from") == "preview" else ""   # the motion from the preview's way (the race)
    return "+".join(str(its[k]) for k in ("coarse", "draft", "full") if k in its) + \
        (f" p{its['from_preview']}{way}" if "from_preview" in its else "")
t = time.perf_counter(); r = p.predict(Task.from_dict(d), assessment=False, **kw); cold = time.perf_counter() - t
if hasattr(p, "prepare_warm"):      # as the solver service does after answering: the re-solves' problems built ahead
    p.prepare_warm(r)
print(f"{sys.argv[3]:<6} {name:<17} {'cold':<11} {cold:>7.2f} {shown(t)} {r.solver['iterations']:>6} "
      f"{phases(r):>12} {r.total_J:>9.2f} yes")
for label, kind, x in (("end +2 cm", "wp", 0.02), ("end +5 cm", "wp", 0.05), ("load +20 %", "load", 1.2)):
    d2 = copy.deepcopy(d)
    if kind == "wp":
        d2["waypoints"][-1]["position"][1] += x
        if "path" in d2:
            d2["path"]["points"][-1][1] += x
    else:
        for l in d2["loads"]:
            l["mass"] = l.get("mass", 0.0) * x
            l["force"] = [f * x for f in l.get("force", [0, 0, 0])]
    t = time.perf_counter(); w = p.predict(Task.from_dict(d2), warm_start=r, assessment=False, **kw)
    dt = time.perf_counter() - t
    print(f"{sys.argv[3]:<6} {name:<17} {label:<11} {dt:>7.2f} {shown(t)} {w.solver['iterations']:>6} "
          f"{phases(w):>12} {w.total_J:>9.2f} {'yes' if w.success else 'NO'}", flush=True)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", default="biceps_curl_1kg,biceps_curl_25kg,lever_pull_10N,lever_pull_500N")
    ap.add_argument("--path", action="store_true", help="also the 3 s reach along its path (bench_scaling.py)")
    ap.add_argument("--compare", type=Path)
    args = ap.parse_args()
    names = args.examples.split(",") if args.examples else []
    known = sorted(f.stem for f in (ROOT / "solver" / "examples").glob("*.json"))
    unknown = [n for n in names if n not in known]
    if unknown:
        print(f"bench_warm.py: unknown example {', '.join(map(repr, unknown))} (the examples: {', '.join(known)})",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        if args.path:
            sys.path.insert(0, str(ROOT / "bench"))
            from bench_scaling import reach_tasks
            task = Path(tmp) / "reach_3s_path.json"
            task.write_text(json.dumps(reach_tasks()["path, auto"]))
            names.append(str(task))
        return _run(names, args.compare)


def _run(names: list[str], compare: Path | None) -> int:
    """Each example (or task file) in this tree and in `compare`, in turn; the rows as the children print them."""
    print(f"{'tree':<6} {'example':<17} {'solve':<11} {'wall s':>7} {'preview':>7} {'draft':>7} {'iters':>6} "
          f"{'per phase':>12} {'J':>9} ok")
    for name in names:
        for label, tree in [("this", ROOT)] + ([("other", compare.resolve())] if compare else []):
            out = subprocess.run([sys.executable, "-c", CHILD, str(tree), name, label], capture_output=True, text=True)
            print(out.stdout.rstrip(), flush=True)
            if out.returncode:
                print(f"bench_warm.py: {label} tree ({tree}) failed on {name}:\n{out.stderr.strip()}", file=sys.stderr)
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
