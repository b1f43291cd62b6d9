# SPDX-License-Identifier: GPL-3.0-or-later
"""Energy-minimising motion prediction (paper §6): B-spline joint profiles optimised with CasADi and IPOPT.

Unknowns are the control points of clamped cubic B-splines (bspline.py), so q, qd and qdd at every output sample
are linear in them. The total metabolic energy (eq. 36) is minimised exactly under joint limits, torque limits,
the grip at each waypoint and along an optional path, rest at both ends and an optional fixed start posture
(ocp/nlp.py). A cold solve starts from least-effort holding postures (ocp/guess.py) on a coarse grid, then refines
on the output grid; a warm solve polishes a previous result.

A Predictor holds a model and the state of its own solve (its progress handler, its cancel request); the built
NLPs are shared by content through solver/cache.py, so a second task of the same shape starts solving at once
and several Predictors can solve in several threads (on MUMPS, IPOPT lets one of them at a time into it, about
half of an iteration; the structured solver of ocp/kkt.c has no such lock; one process per core for throughput,
as the sweeps do).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from .bind import BoundTask, UnreachableError, bind
from .bspline import BSpline
from .ergonomics import Motion, assess
from .model import Model
from .params import layout
from .ocp.guess import cold_start, onto_targets, perturbed_starts, warm_start_points
from .ocp.motion import Evaluation, evaluate
from .ocp.nlp import NLP, nlp_for
from .ocp.spec import ProblemSpec
from .ocp.state import PhaseState, SolverState, resampled
from .result import Result
from .task import Task

__all__ = ["Predictor", "predict", "PredictionError", "PredictionCancelled", "UnreachableError", "Progress"]

Progress = Callable[[dict], Any]
Preview = Callable[["Result"], Any]


# A warm start whose old motion, under the new loads, has a |tau| / tau_max above this (10 % beyond a limit)
# starts with the larger barrier (ocp/nlp.py FAR_MU): 25 kg curl, load +20 %: 657 -> 258 iterations, the same
# optimum; a moved target (1-3 % over) and the light tasks keep the small one. A cold solve's coarse grid starts
# with it where the loads are beyond the body's static strength at a start-guess station: 500 N pull 290 + 49 ->
# 180 + 49 iterations, the same optimum (docs/performance.md)
FAR_OVERLOAD = 1.1
# A warm re-solve's coarse preview starts from the old coarse optimum (the previous preview's, or the cold solve's
# coarse grid), corrected onto the new targets, where the old motion under the new loads stays within every torque
# limit (|tau| / tau_max at most this): the coarse problem's optimum lies apart from the full grid's (fewer samples
# price the energy otherwise), so from the full grid's motion a light task's preview first travelled that gap, with
# the coarse grid's multipliers belonging to another point. Over nine changes to each light example 565 -> 422
# iterations, to the same previews or lower ones. Where a limit binds (the heavy tasks), from the old coarse optimum
# the previews took as many iterations or more (500 N pull, load +40 %: 662 against 240), so they keep the full
# grid's motion (docs/performance.md)
OWN_COARSE_OVERLOAD = 1.0


class PredictionError(RuntimeError):
    """A task that cannot be solved as posed."""


class PredictionCancelled(PredictionError):
    """The solve was stopped: the progress handler returned False, or Predictor.cancel() was called."""


class Predictor:
    """Predicts motions for one model, one solve at a time; several Predictors may solve in several threads.

    model: default the task's rig (or rigs/santos21.toml), loaded per task. The Predictor owns its solve's state:
    progress events go only to the handler given to its predict(), and cancel() stops only its own solve.
    """

    def __init__(self, model: Model | None = None) -> None:
        self.model = model
        self._cancel = threading.Event()
        self._lock = threading.Lock()
        self._last_model: Model | None = None       # the model of the last solve (prepare_warm)

    def prepare_warm(self, result: Result) -> None:
        """Build, ahead of time, the NLPs a warm re-solve from `result` (a result of this Predictor's last solve)
        needs: the full grid from its state, and for a preview the coarse grid and the full-grid draft with its
        refinement. For idle time (the solver service after answering), so that the first re-solve after a change
        starts solving at once."""
        state, model = getattr(result, "state", None), self._last_model
        if not isinstance(state, SolverState) or model is None or state.full.layout != layout(model).key:
            return
        # "from_coarse": the race's second way (_Race); "draft_far": a heavier load's draft (20-30 ms to build)
        for warm in ("duals", "draft", "draft_far", "refine", "from_coarse"):
            nlp_for(model, state.full.spec.but(warm=warm))
        if state.coarse is not None:
            nlp_for(model, state.coarse.spec.but(warm="preview"))

    def cancel(self) -> None:
        """Stop the running solve at its next IPOPT iteration (callable from any thread); predict() then raises
        PredictionCancelled."""
        self._cancel.set()

    def predict(self, task: Task | BoundTask, progress: Progress | None = None, warm_start: Any = None,
                assessment: bool = True, preview: Preview | None = None) -> Result:
        """Predict the motion of `task` (or of a task already bound to this Predictor's model).

        progress: called with a dict per IPOPT iteration ({"event": "iteration", "start", "phase", "iteration",
        "objective", "infeasibility"}); returning False stops the solve (PredictionCancelled). warm_start: a
        previous Result (or control points) to start from. assessment: add the ergonomics block (default).
        preview: called with the coarse-grid motion (a Result on the output times, solver.preview true,
        solver.stage "coarse", no ergonomics) before the full grid is solved: a cold solve's first phase, or, for a
        warm start with the previous solve's state, a warm solve on the coarse grid first. Such a warm start then
        hands over a full-grid draft too (solver.stage "draft": the full grid at a small positive barrier, its energy
        0.01-0.12 % above the optimum's on the paper's examples) before refining it to the result. Returning False
        stops the solve.
        Raises TaskError (invalid task), UnreachableError; a solve that does not converge returns a Result with
        success False and the violated constraints listed.
        """
        if not self._lock.acquire(blocking=False):
            raise PredictionError("this Predictor is already solving; use one Predictor per thread")
        try:
            self._cancel.clear()
            return self._predict(task, progress, warm_start, assessment, preview)
        finally:
            self._lock.release()

    # -----------------------------------------------------------------------------------------------------
    def _predict(self, task: Task | BoundTask, progress: Progress | None, warm_start: Any,
                 assessment: bool, preview: Preview | None = None) -> Result:
        t_start = time.perf_counter()
        if isinstance(warm_start, Result) and warm_start.control_points is not None:
            # an automatic count kept while it follows the path: the old solver state then carries over
            n = len(warm_start.control_points)
            task = replace(task, task=task.task.keeping_control_points(n)) if isinstance(task, BoundTask) \
                else task.keeping_control_points(n)
        # a warm re-solve checks the reach from the previous motion's postures (a few steps instead of searches)
        near = (warm_start.times, warm_start.q) if isinstance(warm_start, Result) and warm_start.q is not None \
            and len(warm_start.times) > 1 else None
        bound = task if isinstance(task, BoundTask) else bind(task, self.model, near=near)
        if bound.reach is None:
            bound = bind(bound.task, bound.model, near=near)
        task, model, opts = bound.task, bound.model, bound.task.options
        self._last_model = model
        spline = BSpline(task.duration, opts.control_points)
        times = task.times

        duals = self._duals(bound, warm_start)
        beyond: tuple[str, ...] = ()         # joints a cold start's loads overload at a station (static strength)
        if warm_start is not None:
            P0 = warm_start_points(warm_start, spline, times, model.n_dof, opts.rest_to_rest)
            if duals is not None:
                P0 = onto_targets(bound, spline, P0)
        else:
            P0, beyond = cold_start(bound, spline)
        guess = evaluate(bound, spline, P0)
        starts = perturbed_starts(bound, P0)
        # the start far beyond the torque limits (a heavier load on an old motion at its limits, or loads beyond the
        # body's static strength): a larger first barrier
        overload = float(np.max(np.abs(guess.tau) / model.torque_limit(guess.tau)))
        far = overload > FAR_OVERLOAD if duals is not None else bool(beyond)
        binds = overload > OWN_COARSE_OVERLOAD          # the old motion exceeds a torque limit under the new task

        t_build = time.perf_counter()
        problems = self._problems(bound, warm_start is not None, duals is not None, preview is not None, far)
        build_s = time.perf_counter() - t_build
        any_nlp = next(p for p in problems.values() if p is not None)
        params = any_nlp.parameters(model, bound.load_parameters, bound.targets)

        best: tuple[tuple[int, float], Evaluation] | None = None
        iterations = 0
        for k, Pk in enumerate(starts):
            ev, used = self._solve_from(bound, spline, problems, k, Pk, params, progress, duals if k == 0 else None,
                                        self._preview_of(bound, spline, guess, preview, t_start) if k == 0 else None,
                                        binds, far)
            iterations += used
            score = (0 if ev.solver["converged"] and not ev.violated else 1, ev.objective_value)
            if best is None or score < best[0]:
                best = (score, ev)
        assert best is not None
        ev = best[1]
        success = ev.solver["converged"] and not ev.violated
        result = Result.build(
            bound=bound, spline=spline, evaluation=ev,
            solver={"status": ev.solver["status"], "success": success, "converged": ev.solver["converged"],
                    "iterations": iterations, "iterations_best_start": ev.solver["iterations"],
                    "starts": len(starts), "coarse_samples": problems["coarse"].N if problems["coarse"] else 0,
                    "best_start": ev.solver["start"], "wall_time_s": time.perf_counter() - t_start,
                    "build_time_s": build_s, "objective": opts.objective, "objective_value": ev.objective_value,
                    "hessian": opts.hessian, "control_points": opts.control_points,
                    "linear_solver": ev.solver["linear_solver"], "motion_from": ev.solver["motion_from"],
                    "warm_start": (problems["draft"] or problems["warm"]).spec.warm if problems["warm"] else "",
                    "coarse_start": problems["coarse"].spec.warm if problems["coarse"] is not None else ""},
            initial_guess={"total_J": guess.energy.total_J, "objective_value": guess.objective_value,
                           "feasible": not guess.violated, "violated": guess.violated,
                           "torque_overload": overload, "beyond_static_strength": list(beyond)},
        )
        result.state = ev.solver.pop("state", None)
        if assessment:
            result.data["ergonomics"] = assess(Motion(model, times, result.q, result.tau, bound.loads),
                                               task.assessment)
        return result

    def _spec(self, bound: BoundTask, n_samples: int, warm: str = "", start_only: bool = False) -> ProblemSpec:
        opts, task = bound.task.options, bound.task
        return ProblemSpec(opts.control_points, task.duration, n_samples, tuple(float(t) for t in bound.targets.times),
                           bound.structure, opts.objective, opts.rest_to_rest, opts.hessian, opts.max_iterations, warm,
                           start_only)

    def _duals(self, bound: BoundTask, warm_start: Any) -> SolverState | None:
        """A previous result's solver state, where its full-grid solve had the shape of this one (the same grid,
        target times, loads' structure, options) and this model's layout."""
        state = getattr(warm_start, "state", None)
        if not isinstance(state, SolverState):
            return None
        if state.full.spec != self._spec(bound, len(bound.task.times)) or state.full.layout != layout(bound.model).key:
            return None
        return state

    def _problems(self, bound: BoundTask, warm: bool, duals: bool = False,
                  preview: bool = False, far: bool = False) -> dict[str, NLP | None]:
        """The NLPs a solve needs: for a warm start the full grid, from the previous solve's state where it fits
        (duals, with the larger first barrier if `far`; with a preview, the coarse grid from that state first, then
        a full-grid draft from it, refined: "warm" is then the refinement) or polishing its control points with a
        small barrier; the coarse and full grids for a cold start and for every multistart beyond the first, the
        coarse one with the larger first barrier if `far`."""
        opts, model = bound.task.options, bound.model
        n_samples = len(bound.task.times)
        coarse_n = opts.coarse_grid() if 3 <= opts.coarse_grid() < n_samples else 0
        cold = not warm or opts.multistart > 1
        mode = "duals_far" if far else "duals"
        staged = warm and duals and preview               # a preview, then a full-grid draft, then its refinement
        final = "refine" if staged else mode if duals else "polish"
        return {"warm": nlp_for(model, self._spec(bound, n_samples, final)) if warm else None,
                "draft": nlp_for(model, self._spec(bound, n_samples, "draft_far" if far else "draft")) if staged
                else None,
                "warm_coarse": nlp_for(model, self._spec(bound, coarse_n, "preview"))
                if staged and coarse_n
                else None,
                "full": nlp_for(model, self._spec(bound, n_samples)) if cold else None,
                # the second way of a staged re-solve's race (_Race): the full grid from the preview's state
                "from_preview": nlp_for(model, self._spec(bound, n_samples, "from_coarse"))
                if staged and coarse_n and CONCURRENT_PREVIEW else None,
                "coarse": nlp_for(model, self._spec(bound, coarse_n, "far" if far else "", start_only=True))
                if coarse_n and cold
                else None}

    def _preview_of(self, bound: BoundTask, spline: BSpline, guess: Evaluation, preview: Preview | None,
                    t_start: float) -> Callable[[np.ndarray, dict, str], bool] | None:
        """(control points, IPOPT stats, stage: "coarse" or "draft") -> False to stop: builds the preview Result
        and hands it over."""
        if preview is None:
            return None

        def hand_over(P: np.ndarray, stats: dict, stage: str) -> bool:
            ev = evaluate(bound, spline, P)
            status = str(stats.get("return_status", "unknown"))
            converged = _converged(stats)
            opts = bound.task.options
            result = Result.build(
                bound=bound, spline=spline, evaluation=ev,
                solver={"status": status, "success": converged and not ev.violated, "converged": converged,
                        "preview": True, "stage": stage, "iterations": int(stats.get("iter_count", 0)),
                        "wall_time_s": time.perf_counter() - t_start, "objective": opts.objective,
                        "objective_value": ev.objective_value, "hessian": opts.hessian,
                        "control_points": opts.control_points},
                initial_guess={"total_J": guess.energy.total_J, "objective_value": guess.objective_value,
                               "feasible": not guess.violated, "violated": guess.violated})
            return preview(result) is not False
        return hand_over

    def _solve_from(self, bound: BoundTask, spline: BSpline, problems: dict[str, NLP | None], k: int,
                    P: np.ndarray, params: np.ndarray, progress: Progress | None,
                    warm: SolverState | None = None,
                    preview: Callable[[np.ndarray, dict, str], bool] | None = None,
                    binds: bool = False, far: bool = False) -> tuple[Evaluation, int]:
        """Start k. Cold: the coarse grid, then the full one from its control points. Warm from a previous
        solve's state: the full grid from the previous full state; with a preview, the coarse grid from that state
        first (from P, or, where the old motion keeps within every torque limit under the new task (not `binds`),
        from the old coarse optimum corrected onto the targets), and the full grid
        as a draft from it, then refined from the draft's state. Without a state, a polish
        on the full grid. The coarse motion and the draft go to `preview`. Where the preview runs in a second
        thread beside the draft, that thread then races the draft to the motion (_Race); where the old motion is
        far beyond a torque limit (`far`), the draft waits for the preview (HOLD_FAR_DRAFT)."""
        n = bound.model.n_dof
        if k == 0 and problems["warm"] is not None:
            if problems["draft"] is not None and warm is not None:     # the refinement's state: the draft's end
                phases = [("draft", problems["draft"], warm.full), ("full", problems["warm"], None)]
            else:
                phases = [("full", problems["warm"], warm.full if warm is not None else None)]
            if problems["warm_coarse"] is not None and warm is not None:
                source = warm.coarse if warm.coarse is not None else warm.full
                phases.insert(0, ("coarse", problems["warm_coarse"], resampled(source, problems["warm_coarse"].N, n)))
        else:
            phases = [("coarse", problems["coarse"], None), ("full", problems["full"], None)]
        phase_iterations: dict[str, int] = {}
        states: dict[str, PhaseState] = {}
        P_start = P
        P_coarse = P                                     # the coarse preview's start
        if not binds and k == 0 and warm is not None and warm.coarse is not None \
                and problems["warm_coarse"] is not None:
            P_coarse = onto_targets(bound, spline, problems["warm_coarse"].split(warm.coarse.x))
        progress_lock = threading.Lock()
        race: _Race | None = None
        coarse_done = threading.Event()                  # the coarse preview has been handed over (or failed)

        def run(phase: str, nlp: NLP, state: PhaseState | None, P: np.ndarray,
                clock: int | None = None) -> tuple[np.ndarray, dict] | None:
            """One phase's IPOPT solve (from P, or a warm phase's own start) and its preview hand-over. clock: the
            race's clock at the phase's start, where it is one of the race's ways (None if it is not; the coarse
            preview's iterations count race.share each); returns None where the race stopped it."""
            way = "preview" if phase in ("from_preview", "coarse") else "draft"
            beaten = False                                      # the race stopped this phase

            def at(it: int) -> int:
                """The race's clock at this phase's iteration `it`."""
                assert clock is not None and race is not None
                return clock + (int(np.ceil(it * race.share)) if phase == "coarse" else it)

            def report(it: int, f: float, infeasibility: Callable[[], float]) -> bool:
                if clock is not None and race is not None:
                    if way == "draft" and at(it) >= RACE_AFTER:
                        race.go.set()
                    if phase in ("coarse", "draft"):
                        race.reached(phase, at(it - 1))        # IPOPT's iteration it - 1 (its first report: 0)
                    if race.beaten(way, at(it - 1)):           # this way's clock at IPOPT's iteration it - 1
                        nonlocal beaten
                        beaten = True
                        return False
                if progress is not None:
                    event = {"event": "iteration", "start": k, "phase": phase, "iteration": it, "objective": f,
                             "infeasibility": infeasibility()}
                    with progress_lock:                      # the preview's thread reports too
                        if progress(event) is False:
                            return False
                return not self._cancel.is_set()

            x0 = None
            if phase == "full" and "draft" in states:          # the refinement: on from the draft's whole end state
                state, start = states["draft"], P
                x0 = state.x
            else:                  # a warm full grid (or its draft) starts from the corrected old motion
                start = P_start if (state is not None and phase in ("draft", "full")) else \
                    P_coarse if (state is not None and phase == "coarse") else P
            ordered = clock is not None and race is not None and phase in ("coarse", "draft")
            try:
                P, stats, stopped, end = nlp.solve(bound.model, start, params, bound.load_parameters, bound.q_init,
                                                   report, (state.lam_x, state.lam_g) if state is not None else None,
                                                   x0)
                states[phase] = PhaseState(self._spec(bound, nlp.N), layout(bound.model).key, *end)
                phase_iterations[phase] = int(stats.get("iter_count", 0))
                if ordered and not stopped and not self._cancel.is_set():
                    race.handed(phase, at(phase_iterations[phase]))
            finally:
                if ordered:
                    race.handed(phase, float("inf"))           # no hand-over (a no-op after the one above)
            if stopped and beaten and not self._cancel.is_set():
                if phase == "coarse":                          # not a preview's start for the next re-solve
                    states.pop("coarse", None)
                return None                                    # the other way reached the motion first
            if stopped or self._cancel.is_set():
                raise PredictionCancelled("the solve was stopped on request")
            shown = True
            if phase == "draft" and beside is not None:        # the coarse preview first, unless it comes later
                if race is None or race.coarse_first(self._cancel):
                    coarse_done.wait()
                if beside.failed is not None:
                    raise beside.failed
            elif phase == "coarse" and ordered:
                shown = race.coarse_first(self._cancel)
            if shown and phase in ("coarse", "draft") and preview is not None and not preview(P, stats, phase):
                self._cancel.set()
                raise PredictionCancelled("the solve was stopped on request")
            return P, stats

        phases = [(phase, nlp, state) for phase, nlp, state in phases if nlp is not None]
        beside: _Beside | None = None
        alternative: dict[str, Any] = {}
        if CONCURRENT_PREVIEW and len(phases) == 3 and phases[0][0] == "coarse" and phases[1][0] == "draft" \
                and all(nlp.linear_solver == "structured" and nlp.compiled for _, nlp, _ in phases[:2]):
            # a warm re-solve's coarse preview in a second thread, beside the full grid's draft: both start from
            # the previous solve's state, and the structured linear solver and the compiled kernels leave the
            # second core free (docs/performance.md). That thread then races the draft to the motion, on the full
            # grid from the preview's whole state (resampled onto the full grid).
            race = _Race(coarse_share(phases[0][1], problems["from_preview"]), HOLD_FAR_DRAFT and far) \
                if problems.get("from_preview") is not None else None

            def second() -> None:
                try:
                    preview_way()
                finally:
                    if race is not None:
                        race.draft_go.set()                    # a held draft never waits for a way that ended

            def preview_way() -> None:
                """The coarse preview, then (in a race) the full grid from its state."""
                try:
                    done = run(*phases[0], P, 0 if race is not None else None)
                finally:
                    coarse_done.set()
                if race is None or done is None:
                    if race is not None:
                        race.end("preview", float("inf"), False)
                    return
                clock, at_once = race_start(phase_iterations["coarse"], binds, race.share, race.held)
                race.draft_clock = clock                       # a held draft starts now, at this clock
                race.draft_go.set()
                if not at_once:
                    race.go.wait()
                if self._cancel.is_set() or race.beaten("preview", clock):
                    race.end("preview", clock, False)
                    return
                try:
                    ended = run("from_preview", problems["from_preview"],
                                resampled(states["coarse"], problems["from_preview"].N, n), done[0], clock)
                except BaseException:
                    race.end("preview", clock, False)
                    raise
                if ended is None:
                    race.end("preview", clock + phase_iterations["from_preview"], False)
                    return
                alternative["P"], alternative["stats"] = ended
                race.end("preview", clock + phase_iterations["from_preview"], _converged(ended[1]))
            beside = _Beside(second)
            phases = phases[1:]
        finished = False                                       # this thread's phases ended without raising
        try:
            stats: dict = {}
            clock = 0
            if race is not None and race.held:                 # the draft waits for the preview (HOLD_FAR_DRAFT)
                race.draft_go.wait()
                clock = race.draft_clock
                if self._cancel.is_set():                      # stopped during the preview: no draft
                    raise PredictionCancelled("the solve was stopped on request")
            for phase, nlp, state in phases:
                ended = run(phase, nlp, state, P, clock if race is not None else None)
                if ended is None:                              # beaten by the preview's way
                    break
                P, stats = ended
                clock += phase_iterations[phase]
            else:
                if race is not None:
                    race.end("draft", clock, _converged(stats))
            finished = True
        finally:
            if race is not None:
                race.go.set()
            if beside is not None:
                if beside.is_alive() and not finished:
                    self._cancel.set()                         # this thread failed: stop the preview too
                beside.join()
        if beside is not None and beside.failed is not None:
            raise beside.failed
        motion_from = "draft" if problems["draft"] is not None and k == 0 else ""
        if race is not None and race.winner() == "preview":
            P, stats, motion_from = alternative["P"], alternative["stats"], "preview"
            states["full"] = states["from_preview"]
        ev = evaluate(bound, spline, P)
        status = str(stats.get("return_status", "unknown"))
        ev.solver = {"status": status, "start": k, "iterations": phase_iterations, "motion_from": motion_from,
                     "linear_solver": str(stats.get("linear_solver", "mumps")),
                     "state": SolverState(states["full"], states.get("coarse")) if "full" in states else None,
                     "converged": _converged(stats)}
        return ev, sum(phase_iterations.values())


def _converged(stats: dict) -> bool:
    """Whether an IPOPT solve ended at an optimum (or IPOPT's acceptable level)."""
    return bool(stats.get("success", False)) or str(stats.get("return_status", "")) == "Solved_To_Acceptable_Level"


# A warm re-solve with a preview runs its coarse preview in a second thread beside the full grid's draft, where
# both problems run on the structured linear solver and compiled kernels (one core each; MUMPS would make them
# take turns, and the VM's kernels use every core already). docs/performance.md has the figures.
CONCURRENT_PREVIEW = True
# ... and that thread then races the draft to the motion (race_start): the full grid from the preview's end state,
# its control points and its multipliers resampled onto the full grid (state.resampled), at a cold solve's first
# barrier ("from_coarse", ocp/nlp.py). The heavy tasks' drafts take 190-200 iterations where that takes 50-60
# (500 N pull, end +5 cm and load +20 %: 4.50 and 4.42 s -> 2.30 and 3.51 s with the control points alone, 60-80
# iterations; with the multipliers too 53 and 49 iterations, docs/performance.md). RACE_AFTER: the draft's
# iterations before that way starts (about all that a light task's draft and refinement take); FAR_PREVIEW: a
# preview's iterations from which it starts at once where a limit binds; COARSE_SHARE: a coarse iteration's cost
# in full-grid iterations at least, the race's clock for the preview that precedes the second way; TARGET_COST: a
# hand target's cost in samples, for that cost (coarse_share). A path at its given pace carries all its targets on
# the coarse grid too, so its coarse iterations cost 0.45 of a full-grid one, not 1/3 (docs/performance.md).
RACE_AFTER = 40
FAR_PREVIEW = 50
COARSE_SHARE = 1 / 3
TARGET_COST = 0.25
# Where the old motion is far beyond a torque limit under the new task (FAR_OVERLOAD: a heavier load), the draft
# waits for the coarse preview, which runs alone, and then starts beside the preview's way at its clock (at once
# after the preview, race_start). Beside the draft the preview took 10-30 % longer on this machine's two cores
# (up to 1.8 times in single runs): the heavy tasks' heavier loads preview up to 0.13 s sooner (the 500 N pull's
# load +20 % 0.33 s against 0.37 s), their motions as soon or up to 0.4 s later where the draft runs long
# (docs/performance.md).
HOLD_FAR_DRAFT = True


def coarse_share(coarse: NLP, full: NLP) -> float:
    """A coarse preview's iteration in full-grid ones, the race's clock for the preview's way: the grids' samples,
    a hand target counted as TARGET_COST samples, at least COARSE_SHARE (so the paper's examples keep 1/3; the 3 s
    reach's path at its given pace, 25 and 76 samples with 77 targets each: 0.47)."""
    return max(COARSE_SHARE, (coarse.N + TARGET_COST * coarse.nt) / (full.N + TARGET_COST * full.nt))


def race_start(coarse_iterations: int, binds: bool, share: float = COARSE_SHARE,
               held: bool = False) -> tuple[int, bool]:
    """(the race's clock where the preview's way starts, whether it starts at once after the preview). binds: the
    old motion exceeds a torque limit under the new task; held: the draft waited for the preview (HOLD_FAR_DRAFT),
    at once after it. At once where the preview went far (a limit binds and
    the preview took FAR_PREVIEW iterations or more: the change moved the optimum far, and the draft from the old
    motion runs long), its clock then the preview's iterations, `share` each; elsewhere once the draft has run
    RACE_AFTER iterations. The 500 N pull's end +5 cm and load +20 % (previews of 59 and 81 iterations) then end
    0.15-0.45 s sooner on most runs, with the same winners and motions. Started at once wherever a limit binds, the
    races the draft wins (the 25 kg curl's end +2 and +5 cm, previews of 40-41 iterations; the 500 N pull's end
    +2 cm, 23) took 10-40 % longer: the two ways slow each other on two cores (docs/performance.md)."""
    clock = int(np.ceil(coarse_iterations * share))
    if held or binds and coarse_iterations >= FAR_PREVIEW:
        return clock, True
    return max(RACE_AFTER, clock), False


class _Race:
    """Two ways to one motion, decided by iteration counts, not by which thread finishes first, so that the motion
    does not depend on the machine's load. Each way's clock counts its full-grid iterations; the preview's way
    counts its coarse preview's iterations `share` each, then starts the full grid at race_start's clock. The
    way that converges at the smaller clock wins, the draft's on a tie or where neither converges; a way stops
    once the other has converged at a clock it has reached (a way that ends without converging ends at
    infinity). held: the draft starts once the coarse preview has ended, at the preview's way's clock."""

    def __init__(self, share: float = COARSE_SHARE, held: bool = False) -> None:
        self._lock = threading.Lock()
        self.held = held                                       # the draft waits for the preview (HOLD_FAR_DRAFT)
        self.draft_go = threading.Event()                      # ... until this: the preview's way starts
        self.draft_clock = 0                                   # ... at this clock, the draft's too
        self.ended: dict[str, float] = {}                      # way -> its clock at its end
        self.go = threading.Event()                            # the draft's way reached RACE_AFTER, or ended
        self.share = share                                     # a coarse iteration on the race's clock
        self._order = threading.Condition()
        self._at = {"coarse": 0, "draft": 0}                   # the coarse preview's and the draft's clocks so far
        self._handed: dict[str, float] = {}                    # ... at their ends (inf: no hand-over)

    def reached(self, phase: str, clock: int) -> None:
        """The coarse preview or the draft has reached `clock`."""
        with self._order:
            self._at[phase] = max(self._at[phase], clock)
            self._order.notify_all()

    def handed(self, phase: str, clock: float) -> None:
        """The coarse preview or the draft ended at `clock` (inf: it hands nothing over); the first call counts."""
        with self._order:
            self._handed.setdefault(phase, clock)
            self._order.notify_all()

    def coarse_first(self, cancel: threading.Event) -> bool:
        """Whether the coarse preview is handed over, before the draft: where it ends at a smaller clock than the
        draft (else it would replace a better motion already shown). Waits until the clocks decide it, so that
        which previews are shown does not depend on the machine's load either."""
        inf = float("inf")
        with self._order:
            while True:
                coarse, draft = self._handed.get("coarse"), self._handed.get("draft")
                if self.held and coarse is not None:           # the draft starts after it: the preview comes first
                    return coarse < inf
                if coarse is not None and (draft is not None or self._at["draft"] > coarse):
                    return coarse < (inf if draft is None else draft)
                if draft is not None and self._at["coarse"] >= draft:
                    return False
                if cancel.is_set():
                    return False
                self._order.wait(0.05)

    def beaten(self, way: str, clock: int) -> bool:
        """Whether `way`, at `clock`, can no longer win."""
        with self._lock:
            other = self.ended.get("preview" if way == "draft" else "draft")
        if other is None:
            return False
        return other < clock if way == "draft" else other <= clock

    def end(self, way: str, clock: int, converged: bool) -> None:
        with self._lock:
            self.ended[way] = float(clock) if converged else float("inf")
        self.go.set()

    def winner(self) -> str:
        draft, preview = self.ended.get("draft", float("inf")), self.ended.get("preview", float("inf"))
        return "preview" if preview < draft else "draft"


class _Beside(threading.Thread):
    """A phase run in a second thread; failed: what it raised, if anything."""

    def __init__(self, work: Callable[[], Any]) -> None:
        super().__init__(daemon=True)
        self._work, self.failed = work, None
        self.start()

    def run(self) -> None:
        try:
            self._work()
        except BaseException as e:                              # handed to the solving thread
            self.failed = e


def predict(task: Task, model: Model | None = None, progress: Progress | None = None,
            warm_start: Any = None, assessment: bool = True) -> Result:
    """Predict the motion of `task` with a new Predictor (see Predictor.predict); model: default the task's rig."""
    return Predictor(model).predict(task, progress=progress, warm_start=warm_start, assessment=assessment)
