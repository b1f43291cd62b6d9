# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: the human body against the capsules, in the bpy module. Alternating the two displays so both see the
same machine load, it times
- building a Santos rig with its body (`bpy.ops.santos.add_rig`), and
- a 1280x720 Workbench frame of the batch's picture (its light, shadows, camera and legend as `batch.py` sets
  them), posed at a frame of a keyed motion: the frame change (Armature and subdivision modifiers) and the
  render, as a key frame (the stills' anti-aliasing) and as a movie frame (the movie's, where it differs),
and prints medians and minima with the number of runs. With --compare TREE the same runs in another checkout
(e.g. the commit before), in separate processes, alternating trees.

    python bench/bench_body_display.py [--repeat N] [--compare TREE]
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
DISPLAYS = ("HUMAN", "SIMPLE")


def measure(repeat: int) -> dict[str, dict[str, list[float]]]:
    """In this process, for the tree on sys.path: {display: {"build", "change", "render": [s per run]}}."""
    import bpy
    import numpy as np

    import santos_ergonomics.santos_addon as addon
    from santos_ergonomics.santos_addon import batch
    addon.register()
    runs = {d: {"build": [], "change": [], "render": [], "movie": []} for d in DISPLAYS}
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(repeat + 1):               # the first round warms up (shaders, caches): not counted
            for display in DISPLAYS:
                bpy.ops.wm.read_homefile(use_empty=True)
                t0 = time.perf_counter()
                bpy.ops.santos.add_rig(display=display)
                build = time.perf_counter() - t0
                ob = bpy.context.active_object
                for frame, deg in ((1, 0.0), (25, 60.0), (50, 110.0)):     # a slow raise of the arm, keyed
                    for bone, axis, k in (("upper_arm", 2, 1.0), ("forearm", 0, 0.8), ("lumbar", 0, 0.15)):
                        pb = ob.pose.bones[bone]
                        e = [0.0, 0.0, 0.0]
                        e[axis] = float(np.radians(deg * k))
                        pb.rotation_euler = e
                        pb.keyframe_insert("rotation_euler", frame=frame)
                scene = bpy.context.scene
                batch.configure_render(scene, "workbench", (1280, 720))
                if hasattr(batch, "add_floor"):
                    batch.add_floor(ob)
                batch.frame_camera(scene, ob, np.linspace(0.0, 2.0, 51), [])
                batch.add_legend(scene, "benchmark")
                t1 = time.perf_counter()
                scene.frame_set(37)
                bpy.context.evaluated_depsgraph_get()
                t2 = time.perf_counter()
                scene.render.filepath = str(Path(tmp) / f"{display}.png")
                bpy.ops.render.render(write_still=True)
                t3 = time.perf_counter()
                scene.display.render_aa = getattr(batch, "MOVIE_AA", scene.display.render_aa)
                bpy.ops.render.render(write_still=True)
                t4 = time.perf_counter()
                if round_:
                    for key, v in (("build", build), ("change", t2 - t1), ("render", t3 - t2), ("movie", t4 - t3)):
                        runs[display][key].append(v)
    return runs


def _child(tree: Path, repeat: int) -> dict:
    r = subprocess.run([sys.executable, __file__, "--tree", str(tree), "--repeat", str(repeat), "--json"],
                       capture_output=True, text=True)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not line:
        raise SystemExit(f"{tree}: {r.stderr[-2000:]}")
    return json.loads(line[-1])


def report(label: str, runs: dict) -> None:
    for display in DISPLAYS:
        r = runs[display]
        frame = [c + x for c, x in zip(r["change"], r["render"])]
        movie = [c + x for c, x in zip(r["change"], r["movie"])]
        print(f"{label:<10} {display.lower():<7} {len(frame):>4} {statistics.median(r['build']):>8.3f} "
              f"({min(r['build']):.3f}) {statistics.median(r['change']):>8.3f} {statistics.median(frame):>8.3f} "
              f"({min(frame):.3f}) {statistics.median(movie):>8.3f} ({min(movie):.3f})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--compare", type=Path, help="another checkout to time the same way, alternating")
    ap.add_argument("--tree", type=Path, default=ROOT, help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.json:                                       # a child: measure the given tree, print JSON
        sys.path.insert(0, str(args.tree / "tests"))
        import conftest  # noqa: F401  (that tree as the package santos_ergonomics)
        print(json.dumps(measure(args.repeat)), flush=True)
        os._exit(0)                                     # (the bpy module can crash on its way out)
    trees = {"this tree": ROOT} | ({"compare": args.compare.resolve()} if args.compare else {})
    total = {label: {d: {"build": [], "change": [], "render": [], "movie": []} for d in DISPLAYS} for label in trees}
    for _ in range(args.repeat):
        for label, tree in trees.items():
            for d, r in _child(tree, 1).items():
                for k, v in r.items():
                    total[label][d][k] += v
    print(f"{'tree':<10} {'body':<7} {'runs':>4} {'build s':>8} {'(min)':>7} {'change s':>8} {'key frame s':>11} "
          f"{'(min)':>7} {'movie frame s':>13} {'(min)':>7}   (medians, minima in brackets)")
    for label in trees:
        report(label, total[label])
    return 0


if __name__ == "__main__":
    sys.exit(main())
