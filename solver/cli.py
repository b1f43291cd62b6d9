# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line of the solver: `python -m solver COMMAND ...` (see `--help`).

    predict TASK.json -o RESULT.json [--csv RESULT.csv]   predict a motion; progress as JSON lines on stdout
    validate TASK.json                                     check a task (fields, model, reach) without solving
    show RESULT.json                                       summarise a result file
    assess RESULT.json [--json] [--cycles-per-minute N]    ergonomic assessment: percent capable, RULA, endurance,
                                                           fatigue, L5/S1 compression (docs/ergonomics.md)
    body --sex SEX (--percentile P | --stature M --mass KG) [-o FILE.toml]
                                                           a body of the family: stature, mass, segments,
                                                           strengths; -o writes it as a rig file
    serve                                                  a persistent solver: JSON lines on stdin and stdout
                                                           (solve, warm re-solve, cancel, shutdown)
    sweep SWEEP.json -o DIR [--scheduler ADDRESS] [--workers N] [--plan]
                                                           a design sweep (bodies x task variants) on Dask:
                                                           DIR/cases, summary.csv, accommodation.csv, plots
    summary                                                the model and the torques of a sample posture
    dh                                                     the derived Denavit-Hartenberg table (Markdown)

Exit codes: 0 success; 1 the solve failed (did not converge, or a constraint is violated), or a sweep has cases
without an answer; 2 invalid input (bad task, sweep or rig file, unreachable target, missing file, a cluster that
cannot be reached); 130 / 143 stopped by Ctrl-C / SIGTERM. Output files are
written atomically, and only on success.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .bind import UnreachableError, bind, model_for
from .dynamics import Load, inverse_dynamics
from .ergonomics import ErgonomicsError, Motion, assess, report
from .kinematics import end_effector_position
from .model import Model, RigError, load_model
from .predictor import PredictionCancelled, Predictor
from .result import Result, ResultError
from .task import AssessmentSettings, Task, TaskError

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}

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
        "sample posture: " + ", ".join(f"{k} {v:g} deg" for k, v in SAMPLE_POSTURE_DEG.items())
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


def _emit(obj: dict) -> None:
    print(json.dumps(obj), flush=True)


def _error(kind: str, message: str, code: int, quiet: bool = False) -> int:
    if not quiet:
        _emit({"event": "error", "kind": kind, "message": message})
    print(f"error: {message}", file=sys.stderr, flush=True)
    return code


def _load(task_path: str) -> tuple[Task, Model]:
    task = Task.from_file(task_path)
    return task, model_for(task)


def _kernel_mode_error() -> str | None:
    """The problem with SANTOS_KERNELS or SANTOS_LINEAR_SOLVER, if a value is not a mode (solver/ocp/compiled.py,
    solver/ocp/linsol.py)."""
    from .ocp import compiled, linsol
    try:
        compiled.mode()
        linsol.mode()
    except ValueError as e:
        return str(e)
    return None


def cmd_predict(args: argparse.Namespace) -> int:
    quiet = args.quiet
    if (problem := _kernel_mode_error()) is not None:
        return _error("invalid_input", problem, EXIT_INVALID, quiet)
    for out in filter(None, (args.output, args.csv)):
        parent = Path(out).resolve().parent
        if not parent.is_dir():
            return _error("invalid_input", f"output folder does not exist: {parent}", EXIT_INVALID, quiet)
    try:
        task, model = _load(args.task)
    except (TaskError, RigError) as e:
        return _error("invalid_task", str(e), EXIT_INVALID, quiet)
    if (note := _pace_note(task)) is not None and not quiet:
        print(note, file=sys.stderr, flush=True)
    if task.bodies:
        return _error("invalid_task", f"the task lists {len(task.bodies)} bodies: predict it for each with the batch "
                      "(blender --command santos predict), or give it one 'body'", EXIT_INVALID, quiet)
    warm = None
    if args.warm_start:
        try:
            warm = Result.from_file(args.warm_start)
        except ResultError as e:
            return _error("invalid_input", str(e), EXIT_INVALID, quiet)

    stop = {"signal": None}

    def on_signal(signum: int, _frame: object) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in EXIT_SIGNAL}

    def progress(event: dict) -> bool:
        if not quiet:
            _emit(event)
        return stop["signal"] is None

    result = None
    try:
        result = Predictor(model).predict(task, progress=progress, warm_start=warm)
    except PredictionCancelled:
        pass
    except UnreachableError as e:
        return _error("unreachable", str(e), EXIT_INVALID, quiet)
    except TaskError as e:
        return _error("invalid_task", str(e), EXIT_INVALID, quiet)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if result is None or stop["signal"] is not None:     # stopped during the solve, or just after it
        signum = stop["signal"] or signal.SIGINT
        return _error("cancelled", f"stopped by {signal.Signals(signum).name}; no result written",
                      EXIT_SIGNAL[signum], quiet)
    print(result.summary(), file=sys.stderr, flush=True)
    if not result.success:
        violated = result.data["constraints"]["violated"]
        detail = "; ".join(violated) if violated else f"IPOPT ended with {result.solver['status']}"
        return _error("failed", f"the solve failed: {detail}; no result written", EXIT_FAILED, quiet)
    if args.output:
        result.to_file(args.output, state=args.save_state)
    if args.csv:
        result.to_csv_file(args.csv)
    if not quiet:
        _emit({"event": "done", "success": True, "total_J": result.total_J, "output": args.output,
               "csv": args.csv, "iterations": result.solver["iterations"],
               "wall_time_s": result.solver["wall_time_s"]})
    return EXIT_OK


def _pace_note(task: Task) -> str | None:
    """A note where the task's control points are too few for its path's given pace (Task.pace_control_points)."""
    if task.path is None or task.path.pace != "given" or task.options.control_points >= task.pace_control_points():
        return None
    return (f"note: options.control_points {task.options.control_points} is fewer than the path's given pace needs "
            f"({task.pace_control_points()}) for the spline to follow its time law within the tolerance: the solve "
            f"will be slow and the motion's energy inflated. Leave the count out (\"auto\") or use a free pace.")


def cmd_validate(args: argparse.Namespace) -> int:
    try:
        task, model = _load(args.task)
        bind(task, model)
    except UnreachableError as e:
        return _error("unreachable", str(e), EXIT_INVALID, True)
    except (TaskError, RigError) as e:
        return _error("invalid_task", str(e), EXIT_INVALID, True)
    print(f"{args.task}: valid task {task.name!r}: {len(task.waypoints)} waypoints"
          f"{', a path' if task.path else ''}, {len(task.loads)} loads, {len(task.times)} samples over "
          f"{task.duration:g} s, every target reachable by model {model.name}")
    if (note := _pace_note(task)) is not None:
        print(note)
    return EXIT_OK


def cmd_assess(args: argparse.Namespace) -> int:
    """Assess a result file again, optionally another way of working; the rig is found and checked by content."""
    try:
        result = Result.from_file(args.result)
        model = result.load_model(args.rig, near=Path(args.result).resolve().parent)
        task = Task.from_dict(result.data["task"])
        over = {k: v for k, v in (("cycles_per_minute", args.cycles_per_minute), ("shift_hours", args.shift_hours),
                                  ("neck_score", args.neck), ("legs_score", args.legs)) if v is not None}
        if args.static:
            over["static"] = True
        settings = AssessmentSettings.from_dict({**task.assessment.to_dict(), **over}, task.duration)
        bound = bind(task, model, check_reach=False)
        block = assess(Motion(model, result.times, result.q, result.tau, bound.loads), settings)
    except (ResultError, TaskError, RigError, ErgonomicsError, ValueError) as e:
        return _error("invalid_input", str(e), EXIT_INVALID, True)
    if args.json:
        print(json.dumps(block))
    else:
        print(report(block, result.joint_names, result.data.get("task_name", "")))
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    try:
        result = Result.from_file(args.result)
    except ResultError as e:
        return _error("invalid_input", str(e), EXIT_INVALID, True)
    print(result.summary())
    return EXIT_OK


def body_report(model: Model) -> str:
    """A body's stature, mass, segment lengths and masses, and strengths, for people."""
    b = model.body or {}
    out = [f"body {model.body_name or model.name}: {b.get('sex', 'male')}, stature {model.stature:.4f} m, "
           f"mass {model.body_mass:.2f} kg" + (f" ({b['percentile']:g}th percentile)" if b.get("percentile") else ""),
           f"  strength: {b.get('strength', 'population')} mode, percentile {b.get('strength_percentile', 50):g}; "
           f"moving mass {model.moving_mass:.2f} kg", "",
           f"  {'segment':<24} {'length (m)':>10} {'mass (kg)':>10}"]
    for seg in model.segments:
        out.append(f"  {seg.name:<24} {np.linalg.norm(seg.distal - seg.proximal):>10.4f} {seg.mass:>10.4f}")
    out += ["", f"  {'joint':<24} {'torque + (N m)':>14} {'torque - (N m)':>14}"]
    for j in model.joints:
        out.append(f"  {j.name:<24} {j.torque_pos:>14.2f} {j.torque_neg:>14.2f}")
    return "\n".join(out)


def cmd_body(args: argparse.Namespace) -> int:
    from .bodies import Body, BodyError, body_model_of, body_rig
    from .fileio import atomic_write_text
    try:
        body = Body.make(args.sex, percentile=args.percentile, stature=args.stature, mass=args.mass,
                         strength=args.strength, strength_percentile=args.strength_percentile)
        model = body_model_of(body)
    except (BodyError, RigError) as e:
        return _error("invalid_input", str(e), EXIT_INVALID, True)
    if args.output:
        parent = Path(args.output).resolve().parent
        if not parent.is_dir():
            return _error("invalid_input", f"output folder does not exist: {parent}", EXIT_INVALID, True)
        atomic_write_text(args.output, body_rig(body))
    print(body_report(model))
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    """A design sweep (solver/sweep): every case solved on Dask, written to DIR as it finishes."""
    try:
        from .sweep import Sweep, SweepError
        from .sweep.run import plan
    except ImportError as e:           # the Blender extension's copy of the solver has no sweep, nor its extra
        return _error("invalid_input", f"the sweep needs the solver's 'sweep' extra (Dask, tqdm, matplotlib): pip "
                      f"install -e '.[sweep]' in a checkout ({e})", EXIT_INVALID, True)
    try:
        sweep = Sweep.from_file(args.sweep)
    except SweepError as e:
        return _error("invalid_input", str(e), EXIT_INVALID, True)
    if args.workers is not None and args.workers < 1:
        return _error("invalid_input", f"--workers must be at least 1, got {args.workers}", EXIT_INVALID, True)
    out = Path(args.output) if args.output else None
    if args.plan:
        print(plan(sweep, out, args.workers))
        return EXIT_OK
    if out is None:
        return _error("invalid_input", "give the output folder: -o DIR", EXIT_INVALID, True)
    from .fileio import atomic_write_text
    from .sweep.report import write_reports
    from .sweep.run import ClusterError, run_sweep

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return _error("invalid_input", f"cannot make the output folder {out}: {e}", EXIT_INVALID, True)
    atomic_write_text(out / "sweep.json", json.dumps(sweep.to_dict(), indent=1))
    try:
        records, lost, stopped = run_sweep(sweep, out, args.scheduler, args.workers, log, fresh=args.fresh)
    except ClusterError as e:
        return _error("invalid_input", str(e), EXIT_INVALID, True)
    for path in write_reports(sweep, out, records, lost, plots=stopped is None):
        log(f"wrote {path}")
    ok = sum(r["status"] == "ok" for r in records.values())
    log(f"{len(records)} of {len(sweep.cases)} cases finished ({ok} with a motion, {len(records) - ok} failed with "
        f"a reason), {len(lost)} without an answer")
    if stopped is not None:
        return EXIT_SIGNAL[stopped]
    return EXIT_FAILED if lost else EXIT_OK


def cmd_model(args: argparse.Namespace) -> int:
    try:
        model = load_model(args.rig)
    except RigError as e:
        return _error("invalid_rig", str(e), EXIT_INVALID, True)
    print(dh_table_markdown(model) if args.command == "dh" else summary(model))
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m solver", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[2:]))
    parser.add_argument("--rig", help="rig file for summary and dh (default: rigs/santos21.toml); for assess, the "
                                      "rig of the result (default: the one it records, checked by its sha256)")
    sub = parser.add_subparsers(dest="command")
    p = sub.add_parser("predict", help="predict a motion")
    p.add_argument("task", help="task file (santos-task/1 JSON)")
    p.add_argument("-o", "--output", help="result file to write (santos-result/1 JSON)")
    p.add_argument("--csv", help="also write the per-sample table as CSV")
    p.add_argument("--warm-start", help="a previous result file to start from (with its solver_state block, if it "
                                        "has one, from the solver's multipliers too)")
    p.add_argument("--save-state", action="store_true", help="write the solver's final state (primal point and "
                                                             "multipliers) into the result file, for --warm-start")
    p.add_argument("-q", "--quiet", action="store_true", help="no JSON lines on stdout (summary still on stderr)")
    v = sub.add_parser("validate", help="check a task file without solving")
    v.add_argument("task")
    a = sub.add_parser("assess", help="ergonomic assessment of a result: percent capable, RULA, endurance, "
                                      "fatigue, L5/S1 compression")
    a.add_argument("result", help="result file (santos-result/1 JSON)")
    a.add_argument("--json", action="store_true", help="print the assessment as JSON")
    a.add_argument("--cycles-per-minute", type=float, help="repetitions of the motion per minute (default 1)")
    a.add_argument("--shift-hours", type=float, help="shift length in hours (default 8)")
    a.add_argument("--neck", type=int, help="RULA neck score to assume (1-6; default 1)")
    a.add_argument("--legs", type=int, help="RULA legs score to assume (1-2; default 1)")
    a.add_argument("--static", action="store_true", help="the posture is held more than a minute (RULA)")
    s = sub.add_parser("show", help="summarise a result file")
    s.add_argument("result")
    b = sub.add_parser("body", help="a body of the family (sex and percentile, or stature and mass)")
    b.add_argument("--sex", required=True, help="female or male")
    b.add_argument("--percentile", type=float, help="stature and mass percentile of the sex, 1..99 (5, 50, 95: "
                                                     "3DSSPP's NHANES presets)")
    b.add_argument("--stature", type=float, help="stature in m (with --mass)")
    b.add_argument("--mass", type=float, help="body mass in kg (with --stature)")
    b.add_argument("--strength", default="population", help="population (default: the sex's mean strength, "
                                                             "whatever the size) or size (scaled by mass and stature)")
    b.add_argument("--strength-percentile", type=float, default=50.0, help="strength percentile, 1..99 (default 50)")
    b.add_argument("-o", "--output", help="write the body as a rig file (santos-rig/1 TOML)")
    sub.add_parser("serve", help="a persistent solver process: JSON-line requests on stdin, answers on stdout")
    w = sub.add_parser("sweep", help="a design sweep on Dask: bodies x variants of a task (santos-sweep/1)")
    w.add_argument("sweep", help="sweep file (santos-sweep/1 JSON)")
    w.add_argument("-o", "--output", help="output folder: cases/, results/, summary.csv, accommodation.csv, plots/")
    w.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:8786); default: a local "
                                       "cluster of this machine's cores")
    w.add_argument("--workers", type=int, help="local workers (default: one per core); with --scheduler, how many "
                                               "workers to wait for")
    w.add_argument("--plan", action="store_true", help="list the cases and the estimated time without solving")
    w.add_argument("--fresh", action="store_true", help="solve every case again, even those finished in DIR")
    sub.add_parser("summary", help="print the model and the joint torques of a sample posture")
    sub.add_parser("dh", help="print the derived Denavit-Hartenberg table (Markdown)")
    args = parser.parse_args(argv)
    if args.command == "predict":
        return cmd_predict(args)
    if args.command == "validate":
        return cmd_validate(args)
    if args.command == "show":
        return cmd_show(args)
    if args.command == "assess":
        return cmd_assess(args)
    if args.command == "body":
        return cmd_body(args)
    if args.command == "sweep":
        return cmd_sweep(args)
    if args.command == "serve":
        from .serve import main as serve
        return serve()
    return cmd_model(args)
