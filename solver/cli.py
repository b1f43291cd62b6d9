# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: `python -m solver summary` (the model and the torques of a sample posture), `python -m solver dh`.

Exit codes: 0 success, 2 invalid input (bad rig file, bad arguments).
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

import numpy as np

from .dynamics import Load, inverse_dynamics
from .kinematics import end_effector_position
from .model import Model, RigError, load_model

# Sample posture for the summary: upper arm 20 deg forward, elbow at 90 deg, a 1 kg mass in the grip, at rest.
SAMPLE_POSTURE_DEG = {"shoulder_flexion": 20.0, "elbow_flexion": 90.0}
SAMPLE_MASS_KG = 1.0


def dh_table_markdown(model: Model) -> str:
    """The DH table as a Markdown table (degrees and metres), as printed in docs/model.md."""
    lines = ["| i | joint | theta offset (deg) | d (m) | a (m) | alpha (deg) |",
             "|---|---|---|---|---|---|"]
    for j, (th, d, a, al) in zip(model.joints, model.dh):
        lines.append(f"| {j.index} | `{j.name}` | {math.degrees(th):.4f} | {d:.5f} | {a:.5f} | "
                     f"{math.degrees(al):.4f} |")
    return "\n".join(lines)


def summary(model: Model) -> str:
    q = np.zeros(model.n_dof)
    for name, deg in SAMPLE_POSTURE_DEG.items():
        q[model.joint_index(name) - 1] = math.radians(deg)
    zero = np.zeros(model.n_dof)
    load = Load(link=model.n_dof, point=tuple(model.end_effector), mass=SAMPLE_MASS_KG)
    tau = inverse_dynamics(model, q, zero, zero, [load])
    grip = end_effector_position(model, q)
    out = [
        f"model {model.name}: {model.description}",
        f"  rig file {model.path} (sha256 {model.sha256[:12]})",
        f"  {model.n_dof} DOF, moving mass {model.moving_mass:.2f} kg of {model.body_mass:g} kg body mass, "
        f"gravity {model.gravity.tolist()} m/s^2",
        "",
        f"sample posture: " + ", ".join(f"{k} {v:g} deg" for k, v in SAMPLE_POSTURE_DEG.items())
        + f", others 0; {SAMPLE_MASS_KG:g} kg held in the grip at rest",
        f"  grip at ({grip[0]:.3f}, {grip[1]:.3f}, {grip[2]:.3f}) m (x forward, y up, z right of the waist)",
        "",
        f"  {'i':>2}  {'joint':<24} {'range (deg)':>15} {'tau (N m)':>10} {'% of limit':>11}",
    ]
    for j, t in zip(model.joints, tau):
        limit = j.torque_pos if t >= 0 else j.torque_neg
        rng = f"{math.degrees(j.lower):.0f}..{math.degrees(j.upper):.0f}"
        out.append(f"  {j.index:>2}  {j.name:<24} {rng:>15} {t:>10.3f} {100 * abs(t) / limit:>10.1f}%")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m solver", description=__doc__.splitlines()[0])
    parser.add_argument("--rig", help="rig file (default: rigs/santos21.toml)")
    sub = parser.add_subparsers(dest="command")
    sub.add_parser("summary", help="print the model and the joint torques of a sample posture (default)")
    sub.add_parser("dh", help="print the derived Denavit-Hartenberg table (Markdown)")
    args = parser.parse_args(argv)
    try:
        model = load_model(args.rig)
    except RigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.command == "dh":
        print(dh_table_markdown(model))
    else:
        print(summary(model))
    return 0
