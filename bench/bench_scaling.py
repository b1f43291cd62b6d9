# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: how a prediction's cost grows with the task. The 1 kg curl as a 2 s task (51 samples) and as a 5 s
task (126 samples, the control points scaled with the duration), and a 3 s reach with waypoints only against the
same reach following a continuous path (a target at every sample), at the given pace (the paper's path constraint)
and at a free pace (task.Path3), all with 12 control points; and the path at its given pace with the control points
its pace needs ("auto", task.auto_control_points: 18 here), against the waypoints with as many. Each in a fresh
process, --repeat times, alternating; with --compare TREE the same in another checkout, in turn (a task that tree
cannot read is shown as n/a). Prints wall time, iterations and the time per sample and per iteration. With
--reaches K, only the paths against the waypoints, over the 3 s reach and K others with its middle point moved about
2 cm (the path's iteration count swings widely with its start, so one reach is one draw). The kernels follow
SANTOS_KERNELS (solver/ocp/compiled.py).

    python bench/bench_scaling.py [--repeat 2] [--compare TREE]
    python bench/bench_scaling.py --reaches 8 [--compare TREE]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import copy
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from solver.task import Task  # noqa: E402  (this checkout's schema: the count "auto" picks for a reach)

CHILD = r"""
import json, os, sys, time
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
from solver.predictor import predict
from solver.task import Task
task = Task.from_dict(json.loads(sys.argv[2]))
t = time.perf_counter(); r = predict(task, assessment=False); dt = time.perf_counter() - t
print(json.dumps({"wall": dt, "iterations": r.solver["iterations"], "samples": len(r.times), "J": r.total_J,
                  "ok": r.success, "control_points": r.solver["control_points"]}))
"""


# --reaches: the middle point of the 3 s reach moved by these offsets (m, root frame) for a family of reaches, so
# that the path-against-waypoints figure is not one draw: the path's iteration count swings by a third with start
# differences of 1e-5 rad (docs/performance.md, the seventh stop)
REACH_OFFSETS = [(0.0, 0.0, -0.02), (0.0, 0.0, 0.02), (0.02, 0.0, 0.0), (-0.02, 0.0, 0.0), (0.0, 0.02, 0.0),
                 (0.0, -0.02, 0.0), (0.01, 0.01, 0.01), (-0.01, -0.01, -0.01)]


def reach_tasks(offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict[str, dict]:
    """The 3 s reach (the 1 kg curl's start and end, a middle point 5 cm above their midpoint, moved by `offset`):
    with waypoints only, and following the polyline through them (a target at every sample) at the given pace and
    at a free pace, each with 12 control points; the path at its given pace with the control points its pace needs
    ("auto"), and the waypoints with as many."""
    curl = json.loads((ROOT / "solver" / "examples" / "biceps_curl_1kg.json").read_text())
    reach = copy.deepcopy(curl)
    reach.update(name="reach_3s", duration=3.0)
    reach["options"]["control_points"] = 12
    a, b = reach["waypoints"][0]["position"], reach["waypoints"][-1]["position"]
    mid = [(x + y) / 2 + (0.05 if i == 2 else 0.0) + offset[i] for i, (x, y) in enumerate(zip(a, b))]
    reach["waypoints"] = [{"time": 0.0, "position": a}, {"time": 1.5, "position": mid}, {"time": 3.0, "position": b}]
    path = copy.deepcopy(reach)
    path["path"] = {"times": [0.0, 1.5, 3.0], "points": [w["position"] for w in reach["waypoints"]],
                    "tolerance": 0.005}
    free = copy.deepcopy(path)
    free["path"]["pace"] = "free"
    auto = copy.deepcopy(path)
    auto["options"]["control_points"] = "auto"
    same = copy.deepcopy(reach)
    same["options"]["control_points"] = Task.from_dict(auto).options.control_points
    return {"waypoints": reach, "path": path, "free pace": free, "path, auto": auto, "waypoints, auto's": same}


def tasks() -> dict[str, dict]:
    curl = json.loads((ROOT / "solver" / "examples" / "biceps_curl_1kg.json").read_text())
    five = copy.deepcopy(curl)
    five["duration"] = 5.0
    five["waypoints"][-1]["time"] = 5.0
    five["options"]["control_points"] = 20            # the same control points per second as the 2 s task
    five8 = copy.deepcopy(five)
    five8["options"]["control_points"] = 8            # the same control points as the 2 s task
    return {"curl 2 s": curl, "curl 5 s": five, "curl 5 s, 8 cps": five8,
            **{f"reach 3 s, {k}": v for k, v in reach_tasks().items()}}


def run(tree: Path, task: dict) -> dict | None:
    """One prediction in a fresh process with `tree`'s solver; None where that tree rejects the task (TaskError:
    an older checkout without a field), any other failure raised."""
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), json.dumps(task)], capture_output=True, text=True)
    if out.returncode and "TaskError" in out.stderr:
        return None
    out.check_returncode()
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--reaches", type=int, default=0, metavar="K",
                    help=f"only the paths (given pace, free pace, given pace with its pace's control points) against "
                         f"the waypoints, over the 3 s reach and K "
                         f"(at most {len(REACH_OFFSETS)}) others with the middle point moved about 2 cm")
    args = ap.parse_args()
    trees = [("this", ROOT)] + ([("other", args.compare.resolve())] if args.compare else [])
    if args.reaches:
        return reaches(args.reaches, trees)
    print(f"{'tree':<6} {'task':<28} {'samples':>7} {'cps':>4} {'wall s':>7} {'iters':>6} {'ms/sample':>9} "
          f"{'ms/iter':>8} {'J':>8} ok")
    medians: dict[tuple[str, str], float] = {}
    for name, task in tasks().items():
        runs: dict[str, list[dict]] = {label: [] for label, _ in trees}
        for _ in range(args.repeat):
            for label, tree in trees:
                if (r := run(tree, task)) is not None:
                    runs[label].append(r)
        for label, _ in trees:
            rs = runs[label]
            if not rs:
                print(f"{label:<6} {name:<28} n/a (this tree does not read the task)")
                continue
            wall = statistics.median(r["wall"] for r in rs)
            it = rs[0]["iterations"]
            medians[(label, name)] = wall
            cps = rs[0].get("control_points", "")
            print(f"{label:<6} {name:<28} {rs[0]['samples']:>7} {cps:>4} {wall:>7.2f} {it:>6} "
                  f"{1e3 * wall / rs[0]['samples']:>9.1f} {1e3 * wall / max(it, 1):>8.1f} {rs[0]['J']:>8.2f} "
                  f"{'yes' if all(r['ok'] for r in rs) else 'NO'}", flush=True)
    for label, _ in trees:
        ratio = medians[(label, "curl 5 s")] / medians[(label, "curl 2 s")]
        ratio8 = medians[(label, "curl 5 s, 8 cps")] / medians[(label, "curl 2 s")]
        per = {f"{pace} / {wp}": medians[(label, f"reach 3 s, {pace}")] / medians[(label, f"reach 3 s, {wp}")]
               for pace, wp in PAIRS if (label, f"reach 3 s, {pace}") in medians}
        print(f"{label}: 5 s task / 2 s task = {ratio:.2f}x (20 control points), {ratio8:.2f}x (8) (target <= "
              f"2.5x); at the same samples: " + ", ".join(f"{k} {v:.2f}x" for k, v in per.items())
              + " (target <= 1.0x)")
    return 0


# (path task, waypoint task) pairs compared: each path with 12 control points against the waypoints with 12, the
# path with its pace's count ("auto") against the waypoints with 12 and with as many
PAIRS = (("path", "waypoints"), ("free pace", "waypoints"), ("path, auto", "waypoints"),
         ("path, auto", "waypoints, auto's"))


def reaches(k: int, trees: list[tuple[str, Path]]) -> int:
    """The paths against the waypoints over a family of 3 s reaches, each in a fresh process, the trees in turn: per
    reach the wall times, iterations and energies, then per tree and pair (PAIRS) the median time ratio and the
    ratio of the summed iterations."""
    offsets = [(0.0, 0.0, 0.0)] + REACH_OFFSETS[:k]
    names = list(reach_tasks())
    print(f"{'tree':<6} {'middle moved (cm)':<18}" + "".join(f" | {n:>17} s {'its':>5} {'J':>7}" for n in names))
    rows: dict[tuple[str, str, str], list[tuple[dict, dict]]] = {}
    for offset in offsets:
        variants = reach_tasks(offset)
        for label, tree in trees:
            got = {name: run(tree, task) for name, task in variants.items()}
            line = f"{label:<6} {','.join(f'{100 * x:+.0f}' for x in offset):<18}"
            for name in names:
                r = got[name]
                line += f" | {'n/a':>19} {'':>5} {'':>7}" if r is None else \
                    f" | {r['wall']:>19.2f} {r['iterations']:>5} {r['J']:>7.2f}" + ("" if r["ok"] else " NOT CONVERGED")
            print(line, flush=True)
            for path, wp in PAIRS:
                if got[path] is not None and got[wp] is not None:
                    rows.setdefault((label, path, wp), []).append((got[wp], got[path]))
    for (label, path, wp), rs in rows.items():
        ratios = [b["wall"] / a["wall"] for a, b in rs]
        its = sum(b["iterations"] for _, b in rs) / sum(a["iterations"] for a, _ in rs)
        print(f"{label}: {path} / {wp} over {len(rs)} reaches: median {statistics.median(ratios):.2f}x "
              f"(min {min(ratios):.2f}x, max {max(ratios):.2f}x), iterations {its:.2f}x (target <= 1.0x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
