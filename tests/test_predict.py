# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion prediction: real CasADi/IPOPT solves of the paper's four tasks and of smaller tasks; the checks are
independent recomputations from the result's own arrays."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from solver import Load, end_effector_position, inverse_dynamics
from solver.bspline import BSpline
from solver.energy import basal_rate, heat_coefficients, trapezoid_weights
from solver.bind import Targets, UnreachableError, bind
from solver.ocp.nlp import ProblemSpec, nlp_for
from solver.predictor import PredictionCancelled, Predictor, predict
from solver.result import Result, ResultError
from solver.task import Options, Task

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "solver" / "examples"
NAMES = ["biceps_curl_1kg", "biceps_curl_25kg", "lever_pull_10N", "lever_pull_500N"]


@pytest.fixture(scope="module")
def results(model) -> dict[str, tuple[Task, Result]]:
    out = {}
    for name in NAMES:
        task = Task.from_file(EXAMPLES / f"{name}.json")
        out[name] = (task, predict(task, model))
    return out


def small_task(**changes) -> dict:
    """A short reach (1 s, 21 samples) used where a test needs its own solve."""
    d = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}
    for k, v in changes.items():
        if k == "options":
            d["options"] = {**d["options"], **v}
        else:
            d[k] = v
    return d


def assert_constraints_hold(model, task: Task, r: Result) -> None:
    """Every constraint, recomputed from the result's arrays with the model's own functions."""
    q, qd, qdd, tau = r.q, r.qd, r.qdd, r.tau
    assert np.allclose(r.times, task.times)
    assert np.all(q >= model.lower - 1e-6) and np.all(q <= model.upper + 1e-6)
    assert np.allclose(tau, inverse_dynamics(model, q, qd, qdd, bind(task, model, check_reach=False).loads), atol=1e-8)
    assert np.all(tau <= model.torque_pos + 1e-4) and np.all(-tau <= model.torque_neg + 1e-4)
    if task.options.rest_to_rest:
        assert np.abs(qd[0]).max() < 1e-6 and np.abs(qd[-1]).max() < 1e-6
    # hand at every waypoint: q at the waypoint time from the stored spline, then FK
    spline = BSpline(task.duration, task.options.control_points)
    P = r.control_points
    assert np.allclose(spline.basis(r.times) @ P, q, atol=1e-12)
    for w in task.waypoints:
        grip = end_effector_position(model, (spline.basis([w.time]) @ P)[0])
        assert np.linalg.norm(grip - w.position) <= (w.tolerance or task.options.tolerance) + 1e-6
    assert np.allclose(r.hand["path"], end_effector_position(model, q), atol=1e-12)
    assert r.data["constraints"]["violated"] == []


@pytest.mark.parametrize("name", NAMES)
def test_examples_converge_and_every_constraint_holds(model, results, name):
    task, r = results[name]
    assert r.success and r.solver["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert r.solver["iterations"] > 0 and r.solver["wall_time_s"] > 0
    assert_constraints_hold(model, task, r)


@pytest.mark.parametrize("name", NAMES)
def test_reported_energy_is_the_integral_of_the_reported_rates(model, results, name):
    _, r = results[name]
    m = r.metabolic
    t = r.times
    rate, power, heat, basal = (np.asarray(m[k]) for k in ("rate", "power", "heat", "basal"))
    assert np.allclose(rate, power + heat + basal)
    assert m["total_J"] == pytest.approx(np.trapz(rate, t), rel=1e-12)
    assert m["power_J"] + m["heat_J"] + m["basal_J"] == pytest.approx(m["total_J"], rel=1e-12)
    # the rates themselves from the torques and speeds (paper eq. 30-35)
    hp, hn = heat_coefficients(model)
    assert np.allclose(power, np.abs(r.tau * r.qd).sum(axis=1))
    assert np.allclose(heat, (hp * np.clip(r.tau, 0, None) + hn * np.clip(-r.tau, 0, None)).sum(axis=1))
    assert np.allclose(basal, 0.685 * 75.0 + 29.8) and basal_rate(model) == pytest.approx(81.175)
    assert m["basal_J"] == pytest.approx(2.0 * 81.175)


@pytest.mark.parametrize("name", NAMES)
def test_prediction_beats_a_feasible_initial_guess(results, name):
    _, r = results[name]
    guess = r.data["initial_guess"]
    if guess["feasible"]:
        assert r.total_J < guess["total_J"]


def test_prediction_beats_a_feasible_start(model):
    """Started from a motion that satisfies every constraint (the effort optimum), the energy goes down."""
    effort = predict(Task.from_dict(small_task(options={"objective": "effort"})), model)
    assert effort.success
    r = predict(Task.from_dict(small_task()), model, warm_start=effort)
    guess = r.data["initial_guess"]
    assert guess["feasible"] and guess["violated"] == [] and guess["total_J"] == pytest.approx(effort.total_J)
    assert r.success and r.total_J < guess["total_J"] - 1.0


def test_calibrated_1kg_curl_matches_the_paper(results):
    assert results["biceps_curl_1kg"][1].total_J == pytest.approx(224.80, abs=0.5)


def test_paper_findings(results):
    """Kim et al. 2006 §7: the trunk leans against heavy loads and stays upright for light ones."""
    def spine_sum(r, suffix):
        idx = [i for i, n in enumerate(r.joint_names) if n.startswith("spine") and n.endswith(suffix)]
        return np.degrees(r.q[:, idx].sum(axis=1))

    curl1, curl25 = results["biceps_curl_1kg"][1], results["biceps_curl_25kg"][1]
    lever10, lever500 = results["lever_pull_10N"][1], results["lever_pull_500N"][1]
    # 25 kg: the trunk bends laterally to the left (negative), counter-balancing the load; 1 kg: upright
    assert spine_sum(curl25, "lateral_bending").mean() < -4.0
    assert abs(spine_sum(curl1, "lateral_bending").mean()) < 4.0
    # 500 N: the trunk is extended backwards (negative flexion) throughout the pull; 10 N: almost vertical
    assert spine_sum(lever500, "_flexion").max() < -5.0
    assert spine_sum(lever500, "_flexion").mean() < spine_sum(lever10, "_flexion").mean() - 5.0
    assert abs(spine_sum(lever10, "_flexion").mean()) < 4.0
    # 500 N: large axial-rotation torques in the spine; 10 N: small
    axial = [i for i, n in enumerate(lever500.joint_names) if n.endswith("axial_rotation")]
    assert np.abs(lever500.tau[:, axial]).max() > 60.0 > 10 * np.abs(lever10.tau[:, axial]).max()
    # the heavy variants cost far more energy
    assert curl25.total_J > 2.5 * curl1.total_J and lever500.total_J > 3.0 * lever10.total_J


def test_warm_resolve_returns_the_same_motion(model, results):
    task, r = results["biceps_curl_1kg"]
    again = predict(task, model, warm_start=r)
    assert again.success
    assert again.total_J == pytest.approx(r.total_J, rel=1e-6)
    assert np.abs(again.q - r.q).max() < 1e-3                      # rad: 0.06 deg
    assert again.solver["iterations"] < r.solver["iterations"]


def test_warm_resolve_after_a_design_change_starts_from_the_duals(model, results):
    """A Result in memory keeps the solver's multipliers: after the end target moved 5 cm, the warm re-solve (grip
    moved onto the new target first, then IPOPT from the previous primal-dual state) meets the new target in well
    under half the iterations of the first solve."""
    task, r = results["biceps_curl_1kg"]
    assert r.state is not None and Result.from_dict(r.data).state is None      # memory only, never in the file
    d = task.to_dict()
    d["waypoints"][-1]["position"][1] += 0.05
    moved = predict(Task.from_dict(d), model, warm_start=r)
    assert moved.success
    assert np.all(np.asarray(moved.hand["error"]) <= np.asarray(moved.hand["tolerance"]) + 1e-6)
    assert moved.hand["target"][-1][1] == pytest.approx(r.hand["target"][-1][1] + 0.05)
    assert moved.solver["iterations"] < 0.5 * r.solver["iterations"]


def test_result_file_round_trip_and_csv(results, tmp_path):
    _, r = results["lever_pull_10N"]
    path = tmp_path / "r.json"
    r.to_file(path)
    back = Result.from_file(path)
    assert back.data == json.loads(path.read_text())
    for key in ("times", "joint_names", "q", "qd", "qdd", "tau"):
        assert np.array_equal(np.asarray(getattr(back, key)), np.asarray(getattr(r, key)))
    for key in ("rate", "power", "heat", "basal", "total_J"):
        assert key in back.metabolic
    for key in ("times", "target", "achieved", "path"):
        assert key in back.hand
    for key in ("status", "success", "iterations", "wall_time_s"):
        assert key in back.solver
    assert back.data["model"]["sha256"] and back.data["task"]["name"] == "lever_pull_10N"
    assert len(back.data["peak_torque_ratio"]) == 21
    rows = r.to_csv().splitlines()
    assert len(rows) == 1 + len(r.times) and rows[0].startswith("time_s,q_spine1_lateral_bending_rad")
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]          # no temporary file left behind


def test_custom_derivatives_match_casadi_autodiff(model, rng):
    """The assembled per-sample Jacobian and Hessian equal CasADi's derivatives of the same NLP."""
    for objective in ("metabolic", "effort"):
        spec = ProblemSpec(5, 1.0, 6, (0.0, 1.0), ((21, "world"), (18, "link")), objective, True, "exact", 10)
        prob = nlp_for(model, spec)
        X, P = ca.MX.sym("x", prob.nx), ca.MX.sym("p", prob.n_params)
        g, f = prob.g_fun(X, P), prob.f_fun(X, P)
        lam_f, lam_g = ca.MX.sym("lf"), ca.MX.sym("lg", g.shape[0])
        auto_J = ca.Function("J", [X, P], [ca.jacobian(g, X)])
        auto_H = ca.Function("H", [X, P, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), X)[0])])
        x = rng.uniform(0.0, 0.5, prob.nx)
        loads = np.array([[0.075, 0, 0, 1, -2, 3, 0.1, 0, 0, 1.5], [0.01, 0.02, 0, 5, 0, -3, 0, 0.2, 0, 0.0]]).T
        points = np.array([[0.4, -0.1, 0.3], [0.2, 0.3, 0.3]])          # a point, and a free-pace path's line
        spans = np.stack([points, points + [[0.0, 0.0, 0.0], [0.1, -0.05, 0.02]]], axis=1)
        targets = Targets(np.array([0.0, 1.0]), points, np.array([0.01, 0.01]), ("a", "b"), np.array([True, False]),
                          spans)
        p = prob.parameters(model, loads, targets)
        lg = rng.normal(size=g.shape[0])
        assert np.allclose(np.array(prob.jac_g_fun(x, p)[1]), np.array(auto_J(x, p)), atol=1e-9)
        assert np.allclose(np.array(prob.hess_fun(x, p, 0.7, lg)), np.array(auto_H(x, p, 0.7, lg)), atol=1e-8)


def test_path_and_via_point(model):
    path = {"times": [0.0, 1.0], "points": [[0.30, 0.0, 0.30], [0.35, 0.25, 0.25]], "tolerance": 0.01}
    task = Task.from_dict(small_task(path=path, waypoints=[
        {"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 0.5, "position": [0.325, 0.125, 0.275]},
        {"time": 1.0, "position": [0.35, 0.25, 0.25]}]))
    r = predict(task, model)
    assert r.success
    assert_constraints_hold(model, task, r)
    hand = np.asarray(r.hand["path"])
    line = task.path.at(r.times)
    assert np.linalg.norm(hand - line, axis=1).max() <= 0.01 + 1e-6


def test_a_given_pace_path_gets_the_control_points_its_pace_needs(model):
    """A path at its given pace with the control points left to the task ("auto"): more than the paper's 8 where
    the spline must follow the path's time law (here 10), and the motion follows the path within its tolerance.
    With 6 control points the spline can barely follow that pace: the optimiser fights for feasibility, and the
    motion's energy is inflated by a third (206.8 J in 479 iterations, against 154.5 J in 186 with 10). A warm
    re-solve after an edit keeps the count while it still follows the pace closely enough."""
    a, b = [0.30, 0.0, 0.30], [0.34, 0.12, 0.32]

    def task(control_points: int | str, dy: float = 0.0) -> Task:
        c = [0.35, 0.25 + dy, 0.25]
        return Task.from_dict(small_task(path={"times": [0.0, 0.5, 1.0], "points": [a, b, c], "tolerance": 0.005},
                                         waypoints=[{"time": 0.0, "position": a}, {"time": 1.0, "position": c}],
                                         options={"control_points": control_points}))

    auto, six = task("auto"), task(6)
    assert auto.options.control_points == 10
    ra, r6 = predict(auto, model), predict(six, model)
    assert ra.success and r6.success and ra.solver["control_points"] == 10
    assert_constraints_hold(model, auto, ra)
    hand = np.asarray(ra.hand["path"])
    assert np.linalg.norm(hand - auto.path.at(ra.times), axis=1).max() <= 0.005 + 1e-6
    assert ra.total_J < 0.85 * r6.total_J
    # the end moved 8 cm: a cold solve would take 14, but a warm re-solve keeps the 10 that still follow the pace
    # within AUTO_KEEP tolerances, so it starts from the old solver state, not from control points alone
    moved = task("auto", 0.08)
    assert moved.options.control_points == 14
    again = predict(moved, model, warm_start=ra)
    assert again.success and again.solver["control_points"] == 10 \
        and again.solver["warm_start"].startswith("duals")
    hand = np.asarray(again.hand["path"])
    assert np.linalg.norm(hand - moved.path.at(again.times), axis=1).max() <= 0.005 + 1e-6


def test_a_free_pace_path_keeps_the_grip_on_the_polyline_at_a_pace_of_its_own(model):
    """pace "free": every sample's grip within tolerance of its segment (recomputed here from the result's motion),
    the ends met, the energy no higher than with the given pace (a relaxation of it), and the grip really off the
    given pace's points: rest at both ends, the hand does not cover the segment at constant speed. A warm re-solve
    after the path's end moved 2 cm (the grip moved onto the nearest points of the new segments) follows the new
    path the same way."""
    def task(pace: str, dy: float = 0.0) -> Task:
        a, b, c = [0.30, 0.0, 0.30], [0.34, 0.12, 0.32], [0.35, 0.25 + dy, 0.25]
        return Task.from_dict(small_task(path={"times": [0.0, 0.5, 1.0], "points": [a, b, c], "tolerance": 0.005,
                                               "pace": pace},
                                         waypoints=[{"time": 0.0, "position": a}, {"time": 1.0, "position": c}]))

    def assert_on_segments(task: Task, r: Result) -> None:
        hand, t, ends = np.asarray(r.hand["path"]), r.times, np.asarray(task.path.points)
        for k, (t0, t1) in enumerate(zip(task.path.times, task.path.times[1:])):
            inside = (t > t0 + 1e-9) & (t < t1 - 1e-9)
            d = ends[k + 1] - ends[k]
            s = np.clip((hand[inside] - ends[k]) @ d / (d @ d), 0.0, 1.0)
            assert np.linalg.norm(hand[inside] - ends[k] - s[:, None] * d, axis=1).max() <= 0.005 + 1e-6
        at_corner = np.isclose(t, 0.5)
        assert np.linalg.norm(hand[at_corner] - ends[1]) <= 0.005 + 1e-6        # a sample at a path point: on it

    given, free = task("given"), task("free")
    rg, rf = predict(given, model), predict(free, model)
    assert rg.success and rf.success
    assert_constraints_hold(model, free, rf)
    assert_on_segments(free, rf)
    hand, t = np.asarray(rf.hand["path"]), rf.times
    assert rf.total_J <= rg.total_J + 1e-3
    assert np.linalg.norm(hand - free.path.at(t), axis=1).max() > 2 * 0.005      # not the given pace
    errors = np.asarray(rf.hand["error"])
    assert errors.max() <= 0.005 + 1e-6 and len(errors) == len(rf.hand["times"])
    assert Task.from_dict(free.to_dict()).path.pace == "free"
    moved = task("free", 0.02)
    again = predict(moved, model, warm_start=rf)
    assert again.success and again.solver["warm_start"]
    assert_constraints_hold(model, moved, again)
    assert_on_segments(moved, again)


def test_a_target_span_measures_the_distance_to_its_segment():
    """Targets.distances: to the point for a point target, to the nearest point of the segment for a free-pace
    sample (beyond an end: to that end), which motion.evaluate reports against the tolerance."""
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    spans = np.array([[points[0], points[0]], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    targets = Targets(np.array([0.0, 0.5]), points, np.array([0.01, 0.01]), ("p", "s"), np.array([True, False]), spans)
    grips = np.array([[0.0, 0.03, 0.0], [0.8, 0.0, 0.04]])
    assert np.allclose(targets.distances(grips), [0.03, 0.04])
    assert np.allclose(targets.nearest(grips), [[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])
    assert np.allclose(targets.distances(np.array([[0.0, 0.0, 0.0], [1.3, 0.0, 0.04]])), [0.0, np.hypot(0.3, 0.04)])
    assert np.allclose(targets.directions, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


def test_warm_resolve_after_the_path_moved_follows_the_new_path(model):
    """Live design edits a path: the warm re-solve first moves the grip onto the moved path (damped steps, each
    sample's target aimed inside its tolerance; a target at every sample is more than the spline can meet
    exactly, and exact undamped steps grew without bound), then converges to a motion along the new path."""
    from solver.ocp.guess import onto_targets

    def path_task(dy: float) -> Task:
        a, b = [0.30, 0.0 + dy, 0.30], [0.35, 0.25 + dy, 0.25]
        return Task.from_dict(small_task(path={"times": [0.0, 1.0], "points": [a, b], "tolerance": 0.005},
                                         waypoints=[{"time": 0.0, "position": a}, {"time": 1.0, "position": b}]))

    first = predict(path_task(0.0), model)
    assert first.success
    moved = path_task(0.02)
    bound = bind(moved, model)
    spline = BSpline(moved.duration, moved.options.control_points)
    P = onto_targets(bound, spline, first.control_points)
    grip = end_effector_position(model, spline.basis(bound.targets.times) @ P).reshape(-1, 3)
    assert np.linalg.norm(grip - bound.targets.points, axis=1).max() <= 0.005
    assert np.abs(P - first.control_points).max() < 1.0                       # rad: bounded (it was 1e7 rad)
    again = predict(moved, model, warm_start=first)
    assert again.success
    assert_constraints_hold(model, moved, again)
    hand = np.asarray(again.hand["path"])
    assert np.linalg.norm(hand - moved.path.at(again.times), axis=1).max() <= 0.005 + 1e-6


@pytest.mark.parametrize("rest, fixed", [(True, False), (True, True), (False, True), (False, False)])
def test_a_path_correction_step_is_the_damped_least_squares_step_keeping_the_ties(rest, fixed):
    """onto_targets' damped step for a path (the ties as shared unknowns, the normal equations) against least
    squares with the ties as heavily weighted rows and the damping as rows, its formulation before."""
    from solver.ocp.guess import _damped_step

    rng = np.random.default_rng(7)
    ncp, n, damping = 7, 3, 1e-3
    A = rng.normal(size=(30, ncp * n))
    rhs = rng.normal(size=30)
    step = _damped_step(A, rhs, ncp, n, rest, fixed, damping)
    if rest:
        assert np.array_equal(step[0], step[1]) and np.array_equal(step[-2], step[-1])
    if fixed:
        assert not step[0].any()
    size = np.linalg.norm(A, 2)
    ties = []
    for a, b in ((0, 1), (ncp - 2, ncp - 1)) if rest else ():
        row = np.zeros((n, ncp * n))
        row[:, a * n:(a + 1) * n], row[:, b * n:(b + 1) * n] = -np.eye(n), np.eye(n)
        ties.append(row)
    if fixed:
        ties.append(np.eye(n, ncp * n))
    M = np.vstack([A] + [1e6 * size * t for t in ties] + [np.sqrt(damping) * size * np.eye(ncp * n)])
    reference = np.linalg.lstsq(M, np.r_[rhs, np.zeros(M.shape[0] - 30)], rcond=None)[0].reshape(ncp, n)
    assert np.allclose(step, reference, rtol=0, atol=1e-8 * np.abs(reference).max())


def test_effort_objective_fixed_start_and_multistart(model):
    fixed = predict(Task.from_dict(small_task()), model)
    q0 = fixed.q[0]
    task = Task.from_dict(small_task(initial_posture=q0.tolist(),
                                     options={"objective": "effort", "multistart": 2, "seed": 3}))
    r = predict(task, model)
    assert r.success and r.solver["starts"] == 2 and r.solver["objective"] == "effort"
    assert np.allclose(r.q[0], q0, atol=1e-9)
    assert_constraints_hold(model, task, r)
    tmax = np.where(r.tau >= 0, model.torque_pos, model.torque_neg)
    effort = trapezoid_weights(r.times) @ np.sum((r.tau / tmax) ** 2, axis=1)
    assert r.solver["objective_value"] == pytest.approx(effort)


def test_unreachable_target_fails_at_once_with_the_distance(model):
    task = Task.from_dict(small_task(waypoints=[{"time": 0.0, "position": [0.30, 0.0, 0.30]},
                                                {"time": 1.0, "position": [1.5, 0.3, 0.3]}]))
    with pytest.raises(UnreachableError, match=r"waypoint 1 \(t = 1 s\): target .* is out of reach by 0\.\d+ m"):
        predict(task, model)


def test_the_reach_check_puts_the_grip_on_reachable_targets_without_importing_scipy_optimize():
    """A cold start's reach check and start guess, in a fresh process: every target of an example and of a path
    (a target at every sample) is reached by a few damped least-squares steps, within the joint limits and on the
    target to 1e-10 m, and scipy.optimize (a 0.25-0.45 s import) is never loaded; nor is any of scipy by a whole
    prediction with its assessment (scipy.sparse's and scipy.linalg's imports took 45-50 and 40-70 ms)."""
    code = r"""
import json, sys
import numpy as np
from solver.bind import bind
from solver.bspline import BSpline
from solver.kinematics import end_effector_position
from solver.ocp.guess import cold_start
from solver.task import Task
curl = json.load(open("solver/examples/biceps_curl_1kg.json"))
path = dict(curl, duration=3.0, waypoints=[{"time": 0.0, "position": [0.30, -0.10, 0.25]},
            {"time": 3.0, "position": [0.45, 0.15, 0.45]}],
            path={"times": [0.0, 1.5, 3.0], "points": [[0.30, -0.10, 0.25], [0.42, 0.0, 0.40], [0.45, 0.15, 0.45]],
                  "tolerance": 0.005})
for d in (curl, path):
    task = Task.from_dict(d)
    b = bind(task)
    cold_start(b, BSpline(task.duration, task.options.control_points))
    m = b.model
    off = max(float(np.linalg.norm(end_effector_position(m, q) - p)) for q, p in zip(b.reach, b.targets.points))
    inside = all(np.all(q >= m.lower) and np.all(q <= m.upper) for q in b.reach)
    print(json.dumps({"targets": len(b.reach), "off": off, "inside": inside}))
print(json.dumps({"scipy.optimize": "scipy.optimize" in sys.modules}))
from solver.predictor import predict
r = predict(Task.from_dict(SMALL))
print(json.dumps({"success": r.success, "assessed": "ergonomics" in r.data,
                  "scipy": sorted(m for m in sys.modules if m.split(".")[0] == "scipy")}))
""".replace("SMALL", repr(small_task(time_step=0.1)))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    lines = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [line["targets"] for line in lines[:2]][1] > 50                 # the path: a target at every sample
    for line in lines[:2]:
        assert line["inside"] and line["off"] <= 1e-10
    assert lines[2] == {"scipy.optimize": False}
    assert lines[3] == {"success": True, "assessed": True, "scipy": []}


def test_a_target_out_of_reach_gets_the_closest_distance_of_the_bounded_least_squares(model):
    """Where the damped steps cannot put the grip on a target, closest_reach searches as before, by scipy's bounded
    least squares from every start: the same closest distance."""
    from solver.ik import _solve, _starts, closest_reach

    for target in ((1.5, 0.3, 0.3), (-0.3, -0.7, -0.3)):
        d, q = closest_reach(model, target)
        alone = min(float(np.linalg.norm(end_effector_position(model, _solve(model, np.array(target), s, 0.0,
                                                                               model.neutral)) - target))
                    for s in _starts(model))
        assert d > 0.05 and d == pytest.approx(alone, abs=1e-9)
        assert np.linalg.norm(end_effector_position(model, q) - target) == pytest.approx(d)


def test_progress_can_stop_the_solve(model):
    events = []

    def progress(e):
        events.append(e)
        return len(events) < 3

    with pytest.raises(PredictionCancelled):
        predict(Task.from_dict(small_task()), model, progress=progress)
    assert len(events) == 3 and {"iteration", "objective", "infeasibility"} <= set(events[0])


def test_iteration_limit_is_a_failure_not_a_success(model):
    r = predict(Task.from_dict(small_task(options={"max_iterations": 2, "coarse_samples": 0})), model)
    assert not r.success and r.solver["status"] == "Maximum_Iterations_Exceeded"


def test_the_coarse_grid_grows_with_the_control_points(model):
    """Without coarse_samples the first solve's grid has 11 samples per 8 control points, at least 11 (the paper's
    tasks keep 11); a given number is kept, 0 turns the coarse solve off, and a task written out reads back the
    same. The solve reports the grid it used."""
    assert [Options(control_points=c).coarse_grid() for c in (4, 6, 8, 10, 12, 20)] == [11, 11, 11, 14, 17, 28]
    assert Options(control_points=20, coarse_samples=13).coarse_grid() == 13
    assert Options(control_points=20, coarse_samples=0).coarse_grid() == 0
    task = Task.from_dict(small_task(options={"control_points": 12, "max_iterations": 2}))
    assert task.options.coarse_samples is None and task.options.coarse_grid() == 17
    again = Task.from_dict(json.loads(json.dumps(task.to_dict())))
    assert again.options == task.options
    assert Task.from_dict(small_task(options={"coarse_samples": None})).options.coarse_grid() == 11
    r = predict(task, model, assessment=False)            # two iterations a phase: only the grids matter here
    assert r.solver["coarse_samples"] == 17 and len(r.times) == 21
    r = predict(Task.from_dict(small_task(options={"control_points": 12, "max_iterations": 2,
                                                   "coarse_samples": 25})), model, assessment=False)
    assert r.solver["coarse_samples"] == 0                # not coarser than the 21 samples of the task: no coarse grid


def test_readme_examples_table_is_current(results):
    """README.md's table of the four examples shows what the solver predicts now (to 1 %)."""
    import re
    text = (ROOT / "README.md").read_text().split("<!-- examples-table -->")[1]
    rows = re.findall(r"^\| (biceps curl|lever pull), ([\d.]+ (?:kg|N)) \| ([\d.]+) \| ([\d.]+) \|", text, re.M)
    assert len(rows) == 4
    names = {"biceps curl": "biceps_curl_{}", "lever pull": "lever_pull_{}"}
    for kind, load, paper, ours in rows:
        name = names[kind].format(load.replace(" ", ""))
        assert results[name][1].total_J == pytest.approx(float(ours), rel=0.01), name
    import solver
    assert solver.Task is Task and callable(solver.predict)


def test_infeasible_task_reports_the_violated_constraints(model):
    """60 kg in the hand is beyond the model's strength: a failure naming each violated limit and by how much."""
    task = Task.from_dict(small_task(loads=[{"link": 21, "point": "grip", "mass": 60.0}],
                                     options={"max_iterations": 60, "coarse_samples": 0}))
    r = predict(task, model)
    assert not r.success
    violated = r.data["constraints"]["violated"]
    assert violated and all(" by " in v or " mm from " in v for v in violated)
    assert any(v.startswith("torque limit of ") and v.endswith(" N m") for v in violated)
    assert r.data["constraints"]["violations"]["torque_limit_Nm"] > 1.0


def test_holding_posture_holds_light_loads_and_minimises_overload_of_heavy_ones(model):
    """The start-guess postures: a 1 kg mass is held within the torque limits; a 500 N pull cannot be, and the
    least-overload posture then exceeds the limits less than plain IK at the same grip."""
    from solver.dynamics import load_parameters
    from solver.ik import closest_reach, holding_posture

    def overload(q, loads):
        tau = inverse_dynamics(model, q, np.zeros(model.n_dof), np.zeros(model.n_dof), loads)
        return float(np.sum(np.maximum(tau / model.torque_pos - 1, 0) + np.maximum(-tau / model.torque_neg - 1, 0)))

    for target, load, expect_held in (((0.40, -0.15, 0.30), Load(link=21, point=tuple(model.end_effector), mass=1.0), True),
                                      ((0.60, 0.10, 0.30), Load(link=21, point=tuple(model.end_effector),
                                                                force=(500.0, 0.0, 0.0)), False)):
        _, q_ik = closest_reach(model, target)
        q, held, converged, *_ = holding_posture(model, target, 1e-3, ((21, load.frame),), load_parameters([load]), q_ik)
        assert converged and held is expect_held
        assert np.linalg.norm(end_effector_position(model, q) - target) < 1e-3 + 1e-6
        assert np.all(q >= model.lower - 1e-7) and np.all(q <= model.upper + 1e-7)      # IPOPT relaxes bounds by 1e-8
        if held:
            assert overload(q, [load]) < 1e-6
        else:
            assert 0 < overload(q, [load]) < 0.5 * overload(q_ik, [load])


def test_holding_postures_of_every_preset_body_converge_in_few_iterations():
    """The grip's tolerance enters the holding problem as three rows linear in the grip (a box inside the ball):
    as one quadratic row scaled by 1 / tol^2, the 5th-percentile woman's first posture of the 1 kg curl took 134
    iterations here and hit the 150-iteration limit on a CPU without AVX-512, so her predicted motion (and its
    L5/S1 peak, 656 against 744 N) depended on the machine."""
    from solver.bodies import Body
    from solver.ik import holding_posture
    from solver.ocp.guess import _stations

    base = Task.from_file(Path(__file__).resolve().parent.parent / "solver" / "examples" / "biceps_curl_1kg.json")
    for body in ("female-5", "female-50", "female-95", "male-5", "male-50", "male-95"):
        bound = bind(base.for_body(Body.from_spec(body)))
        t, p, tol, q_reach, *_ = _stations(bound)[0]
        hold = holding_posture(bound.model, p, tol, bound.structure, bound.load_parameters, q_reach)
        assert hold.converged and hold.held, body
        assert hold.iterations <= 60, (body, hold.iterations)
        assert np.linalg.norm(end_effector_position(bound.model, hold.q) - p) <= tol + 1e-9


def test_a_task_beyond_static_strength_names_the_overloaded_joints_whatever_limits_its_last_iterate_breaks():
    """A 40 kg load for the 5th-percentile woman: the start guess finds no posture at a hand position that holds
    it within her torque limits and records the joints it overloads there; a failed solve names the torque limits
    its last iterate exceeds, or, where that iterate breaks other limits only, the joints of the start guess."""
    heavy = {"schema": "santos-task/1", "name": "heavy", "duration": 0.6, "time_step": 0.1, "body": "female-5",
             "waypoints": [{"time": 0.0, "position": [0.4, -0.15, 0.3]}, {"time": 0.6, "position": [0.3, 0.2, 0.3]}],
             "loads": [{"link": 21, "point": "grip", "mass": 40.0}],
             "options": {"control_points": 5, "coarse_samples": 0, "max_iterations": 60}}
    r = predict(Task.from_dict(heavy), assessment=False)
    static = r.data["initial_guess"]["beyond_static_strength"]
    assert not r.success and static and static == sorted(static)
    assert set(static) <= set(r.joint_names)
    kind, reason = r.failure()
    assert kind == "beyond strength" and reason.startswith("beyond its strength: ")
    r.data["constraints"]["violated"] = ["joint limit of spine1_flexion exceeded by 2.000 deg"]
    assert r.failure() == ("beyond strength", "beyond its strength: " + ", ".join(static))
    r.data["initial_guess"]["beyond_static_strength"] = []
    assert r.failure() == ("infeasible", "no feasible motion: joint limit of spine1_flexion exceeded by 2.000 deg")
    light = predict(Task.from_dict(small_task(time_step=0.1, options={"coarse_samples": 0})), assessment=False)
    assert light.success and light.data["initial_guess"]["beyond_static_strength"] == []


def test_a_path_sample_holding_solve_starts_from_its_neighbours_solution(model):
    """Along a path the start guess solves a holding posture at every sample, each from the previous sample's
    solution and multipliers: the same posture as a solve from the previous posture alone, in fewer iterations,
    for loads that can be held and for loads that cannot."""
    from solver.dynamics import load_parameters
    from solver.ik import closest_reach, holding_posture

    for a, load in (((0.40, -0.15, 0.30), Load(link=21, point=tuple(model.end_effector), mass=1.0)),
                    ((0.60, 0.10, 0.30), Load(link=21, point=tuple(model.end_effector), force=(500.0, 0.0, 0.0)))):
        structure, lp = ((21, load.frame),), load_parameters([load])
        _, q_ik = closest_reach(model, a)
        first = holding_posture(model, a, 5e-3, structure, lp, q_ik)
        b = np.add(a, (0.004, 0.003, -0.002))                                 # the next sample, 5 mm on
        beyond = not first.held
        cold = holding_posture(model, b, 5e-3, structure, lp, first.q, elastic_first=beyond)
        warm = holding_posture(model, b, 5e-3, structure, lp, first.q, elastic_first=beyond, follow=first)
        assert cold.converged and warm.converged and warm.held is cold.held
        assert np.abs(warm.q - cold.q).max() < 1e-3
        assert np.linalg.norm(end_effector_position(model, warm.q) - b) < 5e-3 + 1e-6
        assert warm.iterations < cold.iterations


def test_the_solver_state_travels_in_the_result_file(model, results, tmp_path):
    """--save-state: the multipliers written into the result file give a warm start from the file the same
    iterations as from memory; a malformed block is refused with its name."""
    task, r = results["biceps_curl_1kg"]
    r.to_file(tmp_path / "r.json", state=True)
    back = Result.from_file(tmp_path / "r.json")
    assert np.array_equal(back.state.full.lam_g, r.state.full.lam_g) and back.state.full.spec == r.state.full.spec
    assert back.state.coarse is not None and np.array_equal(back.state.coarse.x, r.state.coarse.x)
    assert "solver_state" not in json.loads(r.to_json())                  # only on request
    d = task.to_dict()
    d["waypoints"][-1]["position"][1] += 0.02
    moved = Task.from_dict(d)
    from_memory, from_file = predict(moved, model, warm_start=r), predict(moved, model, warm_start=back)
    assert from_file.success and from_file.solver["iterations"] == from_memory.solver["iterations"]
    assert from_file.total_J == pytest.approx(from_memory.total_J, rel=1e-12)
    doc = json.loads((tmp_path / "r.json").read_text())
    doc["solver_state"]["full"]["lam_g"] = doc["solver_state"]["full"]["lam_g"][:-1]
    with pytest.raises(ResultError, match="solver_state: .* the problem has"):
        Result.from_dict(doc)


def test_a_preview_comes_first_and_meets_the_targets(model, results):
    """The coarse-grid motion, on the output times and meeting the hand targets, is handed over before the full
    solve (cold: its first phase; warm: a warm solve on the coarse grid first), and for a warm re-solve then the
    full-grid draft, a little dearer than the motion refined from it; False from either stops the solve."""
    task, r = results["lever_pull_10N"]
    d = task.to_dict()
    d["waypoints"][-1]["position"][1] += 0.02
    seen: list = []
    full = Predictor(model).predict(Task.from_dict(d), warm_start=r, preview=seen.append)
    assert [p.solver["stage"] for p in seen] == ["coarse", "draft"]
    for p in seen:
        assert p.solver["preview"] is True and p.ergonomics is None and p.q.shape == full.q.shape
        assert p.solver["wall_time_s"] < full.solver["wall_time_s"]
        assert np.all(np.asarray(p.hand["error"]) <= np.asarray(p.hand["tolerance"]) + 1e-6)
    coarse, draft = seen
    assert coarse.solver["wall_time_s"] < draft.solver["wall_time_s"]
    assert full.success and set(full.solver["iterations_best_start"]) == {"coarse", "draft", "full"}
    assert full.solver["warm_start"] == "draft"
    assert full.total_J < draft.total_J < 1.01 * full.total_J     # the draft: the barrier's few tenths of a percent
    # refined from the draft's state, the re-solve finds the optimum of the one-stage re-solve without a preview
    direct = Predictor(model).predict(Task.from_dict(d), warm_start=r)
    assert direct.solver["warm_start"] == "duals" and set(direct.solver["iterations_best_start"]) == {"full"}
    assert full.total_J == pytest.approx(direct.total_J, rel=1e-4)
    for stage in ("coarse", "draft"):
        with pytest.raises(PredictionCancelled):
            Predictor(model).predict(Task.from_dict(d), warm_start=r, preview=lambda res: res.solver["stage"] != stage)


def test_a_preview_within_the_torque_limits_starts_from_the_old_coarse_optimum(model, results):
    """Where the old motion stays within the torque limits, the warm preview starts from the old coarse optimum (its
    grip corrected onto the targets), not from the full grid's motion: unchanged, the task's preview returns to the
    cold solve's coarse motion in a few iterations (from the full grid's motion it took 35, to another optimum)."""
    task, _ = results["lever_pull_10N"]
    p = Predictor(model)
    cold_previews: list = []
    cold = p.predict(task, assessment=False, preview=cold_previews.append)
    seen: list = []
    warm = p.predict(task, warm_start=cold, assessment=False, preview=seen.append)
    assert warm.data["initial_guess"]["torque_overload"] < 1.0
    assert seen[0].solver["stage"] == "coarse" and seen[0].solver["iterations"] <= 12
    assert seen[0].total_J == pytest.approx(cold_previews[0].total_J, rel=1e-4)


def test_prepare_warm_builds_ahead_what_a_warm_resolve_needs(model):
    """The solver service calls prepare_warm in idle time: the re-solve after a change then builds nothing."""
    from solver import cache
    quick = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
             "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.36, 0.22, 0.25]}],
             "loads": [{"link": 21, "point": "grip", "mass": 1.5}], "options": {"control_points": 6}}
    p = Predictor(model)
    r = p.predict(Task.from_dict(quick), assessment=False)
    p.prepare_warm(r)
    quick["waypoints"][1]["position"][2] += 0.02
    before = cache.stats()["builds"]
    moved = p.predict(Task.from_dict(quick), warm_start=r, assessment=False, preview=lambda res: None)
    assert moved.success and cache.stats()["builds"] == before


def test_the_nlps_sparse_maps_are_what_scipy_made():
    """nlp._sparse builds a CasADi sparse matrix from coordinate lists as scipy's csc_matrix did (repeated entries
    summed, zeros dropped, rows sorted in each column): the same sparsity and values, so the NLP's maps and every
    product through them are unchanged."""
    import scipy.sparse as sps
    from solver.ocp.nlp import _sparse
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, 7, 60), rng.integers(0, 5, 60)
    vals = rng.choice([0.0, 1.0, -2.5, 0.25], 60)
    rows[:2], cols[:2], vals[:2] = 3, 4, (1.5, -1.5)                  # a repeated entry that sums to zero
    ours = _sparse(rows, cols, vals, (7, 5))
    ref = sps.csc_matrix((vals, (rows, cols)), shape=(7, 5))
    ref.eliminate_zeros()
    ref.sort_indices()
    sp = ours.sparsity()
    assert sp.colind() == ref.indptr.tolist() and sp.row() == ref.indices.tolist()
    assert np.array(ours.nonzeros()).tolist() == ref.data.tolist()
    assert _sparse([], [], [], (0, 9)).shape == (0, 9)
