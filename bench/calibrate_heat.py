# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibrate the rig's one maintenance-heat scalar (`heat_scale`, W) on the paper's 1 kg biceps curl.

Kim et al. (2006) report 224.80 J for that task. This finds the heat_scale for which our predicted motion costs the
same, by a secant iteration on full predictions, and prints each step. It changes no file: copy the value into
rigs/santos21.toml by hand. Usage: python bench/calibrate_heat.py [--target 224.80] [--rig rigs/santos21.toml]
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solver import DEFAULT_RIG  # noqa: E402
from solver.model import parse_model  # noqa: E402
from solver.predictor import predict  # noqa: E402
from solver.task import Task  # noqa: E402


def energy(doc: dict, rig: Path, scale: float, task: Task) -> float:
    doc = dict(doc, model=dict(doc["model"], heat_scale=scale))
    result = predict(task, parse_model(doc, rig))
    if not result.success:
        raise SystemExit(f"the 1 kg curl did not converge at heat_scale {scale:g}: {result.solver['status']}")
    return result.total_J


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=float, default=224.80, help="total metabolic energy to match, J")
    ap.add_argument("--rig", type=Path, default=DEFAULT_RIG)
    args = ap.parse_args()
    doc = tomllib.loads(args.rig.read_text())
    task = Task.from_file(ROOT / "solver" / "examples" / "biceps_curl_1kg.json")
    x0 = float(doc["model"]["heat_scale"])
    x1 = x0 * 1.2
    f0, f1 = energy(doc, args.rig, x0, task) - args.target, energy(doc, args.rig, x1, task) - args.target
    print(f"heat_scale {x0:10.4f} W -> {f0 + args.target:9.3f} J\nheat_scale {x1:10.4f} W -> {f1 + args.target:9.3f} J")
    for _ in range(8):
        if abs(f1) < 0.01:
            break
        x0, x1 = x1, x1 - f1 * (x1 - x0) / (f1 - f0)
        f0, f1 = f1, energy(doc, args.rig, x1, task) - args.target
        print(f"heat_scale {x1:10.4f} W -> {f1 + args.target:9.3f} J")
    print(f"calibrated heat_scale = {x1:.2f} W (1 kg curl: {f1 + args.target:.2f} J, target {args.target:.2f} J)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
