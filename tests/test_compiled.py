# SPDX-License-Identifier: GPL-3.0-or-later
"""Kernels compiled to C (solver/ocp/compiled.py): compiled in the background while the VM serves, then the same
numbers as the VM bit for bit, the same prediction; a broken library or a machine without a compiler falls back
to the VM silently; a bad SANTOS_KERNELS is an input error."""
from __future__ import annotations

import copy
import ctypes
import json
import os
import platform
import threading
import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from solver import predictor
from solver.bind import bind
from solver.ocp import batched, compiled
from solver.ocp import nlp as nlp_module
from solver.ocp.state import PhaseState, resampled
from solver.ocp.kernels import COMPILED, PER_SAMPLE, sample_kernels
from solver.ocp.nlp import nlp_for
from solver.params import values
from solver.predictor import Predictor
from solver.task import Task
from tests.quick import QUICK, predict_cli


needs_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")


@pytest.fixture(scope="module")
def kernel_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("kernels")


def _cpu_flags() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def _bound():
    return bind(Task.from_dict(QUICK), None)


def _spec(bound):
    return Predictor()._spec(bound, len(bound.task.times))


def _slowed(phases: tuple[str, ...] | None, seen: list | None = None) -> Callable[[dict], None]:
    """A progress callback that sleeps 4 ms at each iteration of `phases` (None: of none), to slow that thread of a
    race, and records every event's phase in `seen`."""
    def progress(event: dict) -> None:
        if seen is not None:
            seen.append(event["phase"])
        if phases is not None and event["phase"] in phases:
            time.sleep(0.004)
    return progress


def _compiled_cold(kernel_cache, monkeypatch) -> tuple[Predictor, object]:
    """A Predictor on compiled kernels and the structured linear solver, and its cold solve of QUICK."""
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(kernel_cache))
    monkeypatch.setenv("SANTOS_KERNELS", "compiled")
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "structured")
    p = Predictor()
    return p, p.predict(Task.from_dict(QUICK), assessment=False)


@needs_cc
def test_auto_mode_compiles_in_the_background_while_the_vm_serves(kernel_cache, monkeypatch):
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(kernel_cache))
    monkeypatch.setenv("SANTOS_KERNELS", "auto")
    bound = _bound()
    t0 = time.perf_counter()
    nlp = nlp_for(bound.model, _spec(bound))
    assert nlp.compiled == ()                                   # the VM serves this build
    assert time.perf_counter() - t0 < 20                        # and it did not wait for a compiler
    folder = kernel_cache / "kernels"

    def libraries() -> list[Path]:                              # the kernels' (the linear solver's kkt-* beside them)
        return [p for p in folder.glob("*.so") if not p.name.startswith("kkt-")]
    under_way = {p.stem for p in folder.glob("*.lock")} | {p.stem for p in libraries()}
    failed = {p.name: p.read_text(errors="replace") for p in folder.glob("*.log")}
    assert len(under_way) == len(COMPILED), (sorted(p.name for p in folder.iterdir()), failed)  # one detached
    # compile per kernel, under way (a small one may be done); a failed one would have left its reason
    deadline = time.time() + 600
    while time.time() < deadline and len(libraries()) < len(COMPILED):
        time.sleep(1.0)
    assert len(libraries()) == len(COMPILED), sorted(p.name for p in folder.iterdir())
    deadline = time.time() + 30                                 # each job removes its lock and source last
    while time.time() < deadline and (list(folder.glob("*.lock")) or list(folder.glob("*.c"))):
        time.sleep(0.2)
    assert not list(folder.glob("*.lock")) and not list(folder.glob("*.c"))
    again = nlp_for(bound.model, _spec(bound))                  # the next build runs on the compiled C
    assert again is not nlp and again.compiled == tuple(sorted(COMPILED))


@needs_cc
def test_compiled_kernels_equal_the_vm_bit_for_bit_and_predict_the_same(kernel_cache, monkeypatch, rng):
    """Each compiled library evaluates batched.LANES samples a call: on the CPU's vector lanes where it has AVX2,
    else sample by sample in scalar C. Both give each sample's VM numbers bit for bit."""
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(kernel_cache))
    monkeypatch.setenv("SANTOS_KERNELS", "compiled")           # compiles what is missing (nothing, after the above)
    bound = _bound()
    k = sample_kernels(bound.model, bound.structure, "metabolic")
    found = k.compiled()
    assert sorted(found) == sorted(COMPILED)
    body = values(bound.model)
    loads = np.asarray(bound.load_parameters, float).reshape(k.node_val.size_in(1))
    cc = compiled.compiler()
    for name in COMPILED:
        vm, lib, per_sample = getattr(k, name), found[name], PER_SAMPLE[name]
        dll = ctypes.CDLL(str(compiled.library(name, k.recipes[name], cc)))      # the library CasADi loaded
        paths = (1, 0) if getattr(dll, f"{name}_lanes_available")() else (0,)
        if platform.machine().lower() in ("x86_64", "amd64") and "avx2" in _cpu_flags():
            assert paths == (1, 0), name                          # this CPU has the lanes: they are used
        for _ in range(2):
            samples = []
            for _ in range(batched.LANES):
                args = [rng.standard_normal(vm.size_in(i)) for i in range(vm.n_in())]
                args[-1] = body
                if name.startswith("node"):
                    args[1] = loads
                samples.append(args)
            batch = [np.hstack([np.reshape(a[i], vm.size_in(i), order="F") for a in samples]) if per_sample[i]
                     else samples[0][i] for i in range(vm.n_in())]
            for lanes in paths:
                getattr(dll, f"{name}_use_lanes")(lanes)
                try:
                    out = lib(*batch)
                finally:
                    getattr(dll, f"{name}_use_lanes")(1)
                out = out if isinstance(out, (list, tuple)) else [out]
                for lane, args in enumerate(samples):
                    ref = vm(*args)
                    for o, r in enumerate(ref if isinstance(ref, (list, tuple)) else [ref]):
                        w = vm.size2_out(o)
                        assert np.array_equal(np.array(r), np.array(out[o][:, lane * w:(lane + 1) * w])), \
                            (name, lanes, lane, o)

    # the NLP's whole Hessian: the compiled kernel takes each sample's block onto its control points itself, the
    # VM's NLP takes the same products in MX (NLP._on_samples); the same numbers to the bit
    cc_nlp = nlp_for(bound.model, _spec(bound))
    with_cc = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    monkeypatch.setenv("SANTOS_KERNELS", "vm")
    vm_nlp = nlp_for(bound.model, _spec(bound))
    assert "node_hess" in cc_nlp.compiled and vm_nlp.compiled == ()
    point = [rng.standard_normal(cc_nlp.hess_fun.size_in(i)) for i in range(4)]
    assert np.array_equal(np.array(ca.densify(cc_nlp.hess_fun(*point))), np.array(ca.densify(vm_nlp.hess_fun(*point))))
    with_vm = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    assert with_cc.solver["iterations"] == with_vm.solver["iterations"]
    assert np.array_equal(with_cc.q, with_vm.q) and with_cc.total_J == with_vm.total_J


@needs_cc
def test_the_holding_solves_get_their_derivatives_compiled_with_the_vms_numbers(kernel_cache, monkeypatch, rng):
    """The start guess's holding solves get IPOPT's derivatives (ik.DERIVATIVES, made by the factory calls that
    nlpsol makes itself) as compiled C from the cache, one evaluation a call: the VM's numbers to the bit, so the
    same postures, hard and elastic."""
    from solver import ik
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(kernel_cache))
    monkeypatch.setenv("SANTOS_KERNELS", "compiled")
    bound = _bound()
    model = bound.model
    args = (model, bound.targets.points[-1], float(bound.targets.tolerances[-1]), bound.structure,
            bound.load_parameters, model.neutral)
    with_cc = [ik.holding_posture(*args, elastic_first=elastic) for elastic in (False, True)]
    for elastic in (False, True):
        problem = ik._holding_problem(model, bound.structure, elastic)
        found = compiled.kernels(problem.wanted)
        assert sorted(found) == sorted(problem.wanted)
        for name, (_, build, _) in problem.wanted.items():
            vm = build()
            point = [rng.standard_normal(vm.sparsity_in(i).nnz()) for i in range(vm.n_in())]
            for ours, theirs in zip(found[name].call(point), vm.call(point)):
                assert np.array_equal(np.array(ca.densify(ours)), np.array(ca.densify(theirs))), name
    monkeypatch.setenv("SANTOS_KERNELS", "vm")
    with_vm = [ik.holding_posture(*args, elastic_first=elastic) for elastic in (False, True)]
    for a, b in zip(with_cc, with_vm):
        assert np.array_equal(a.q, b.q) and a.iterations == b.iterations and a.held == b.held


@needs_cc
def test_a_warm_preview_beside_the_draft_gives_the_sequential_result(kernel_cache, monkeypatch):
    """With compiled kernels and the structured linear solver a warm re-solve's coarse preview runs in a second
    thread beside the full grid's draft: handed over first all the same, and the same result as one after the
    other, to the bit. (A move whose preview ends before the draft on the race's clock: 17 coarse iterations
    against 12; a preview that would end after it is left out: the test of the race's clocks below)"""
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    moved = copy.deepcopy(QUICK)
    moved["waypoints"][-1]["position"][1] += 0.05
    out = {}
    for beside in (True, False):
        monkeypatch.setattr(predictor, "CONCURRENT_PREVIEW", beside)
        stages: list = []
        threads: set = set()

        def preview(r) -> None:
            stages.append(r.solver["stage"])
            threads.add(threading.get_ident())
        out[beside] = (stages, threads, p.predict(Task.from_dict(moved), warm_start=cold, assessment=False,
                                                  preview=preview))
    assert out[True][0] == out[False][0] == ["coarse", "draft"]
    assert len(out[True][1]) == 2 and len(out[False][1]) == 1       # the preview came from a second thread
    a, b = out[True][2], out[False][2]
    assert a.solver["success"] and a.solver["iterations_best_start"] == b.solver["iterations_best_start"]
    assert np.array_equal(a.q, b.q) and a.total_J == b.total_J   # success: the moved target met, every limit held


@needs_cc
def test_the_race_to_the_motion_is_decided_by_iterations_not_by_timing(kernel_cache, monkeypatch):
    """A warm re-solve's second thread, after the coarse preview, races the draft to the motion from the preview's
    control points (predictor._Race). Three times the load: the preview's way wins. Whichever way is slowed down
    (a sleep in its progress events), the same way wins with the same motion, to the bit; the winner's clock is
    the smaller, and the motion meets the task. The old motion stays within the torque limits under the new load
    (45 % of a limit at most): the preview's way starts once the draft has run RACE_AFTER iterations
    (predictor.race_start)."""
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    heavy = copy.deepcopy(QUICK)
    heavy["loads"][0]["mass"] *= 3
    out = {}
    for slow in (None, ("draft", "full"), ("from_preview",)):
        out[slow] = p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False, progress=_slowed(slow),
                              preview=lambda r: None)
    runs = list(out.values())
    assert all(r.solver["motion_from"] == "preview" for r in runs)
    for r in runs:
        its = r.solver["iterations_best_start"]
        assert r.data["initial_guess"]["torque_overload"] < 1
        start, _ = predictor.race_start(its["coarse"], binds=False)
        assert start + its["from_preview"] <= its["draft"] + its.get("full", 0)  # the loser: where it was stopped
        assert r.success and r.solver["warm_start"] == "draft"
        assert its["from_preview"] == runs[0].solver["iterations_best_start"]["from_preview"]   # the winner's
        assert np.array_equal(r.q, runs[0].q) and r.total_J == runs[0].total_J
    # the winner's state (the preview way's end) serves a warm re-solve: the same task again, to the same optimum
    again = p.predict(Task.from_dict(heavy), warm_start=runs[0], assessment=False)
    assert again.success and again.solver["warm_start"] == "duals"
    assert again.total_J == pytest.approx(runs[0].total_J, rel=1e-4)


@needs_cc
def test_far_beyond_a_limit_the_draft_waits_for_the_preview(kernel_cache, monkeypatch):
    """Where the old motion is far beyond a torque limit under the new task (predictor.FAR_OVERLOAD, lowered here
    so that QUICK's tripled load is), the coarse preview runs alone and is shown first; the draft then starts beside
    the preview's way, at that way's clock (predictor.HOLD_FAR_DRAFT). The race decides as before: the same motion,
    to the bit, whichever thread is slowed down, the winner's clock the smaller."""
    monkeypatch.setattr(predictor, "FAR_OVERLOAD", 0.4)
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    heavy = copy.deepcopy(QUICK)
    heavy["loads"][0]["mass"] *= 3
    runs = []
    for slow in (None, ("draft", "full"), ("from_preview",)):
        events: list = []
        seen: list = []
        r = p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False, progress=_slowed(slow, events),
                      preview=lambda res, seen=seen: seen.append(res.solver["stage"]))
        assert r.success and r.data["initial_guess"]["torque_overload"] > predictor.FAR_OVERLOAD
        assert seen[0] == "coarse"
        last_coarse = len(events) - events[::-1].index("coarse")
        assert "draft" in events and "draft" not in events[:last_coarse]           # the preview alone first
        its = r.solver["iterations_best_start"]
        start, at_once = predictor.race_start(its["coarse"], binds=False, held=True)
        assert at_once and start == int(np.ceil(its["coarse"] * predictor.COARSE_SHARE))
        ways = {"preview": start + its["from_preview"], "draft": start + its["draft"] + its.get("full", 0)}
        assert ways[r.solver["motion_from"]] <= min(ways.values())       # the loser: where it was stopped
        runs.append(r)
    for r in runs:
        assert r.solver["motion_from"] == runs[0].solver["motion_from"]
        winner = ("from_preview",) if r.solver["motion_from"] == "preview" else ("draft", "full")
        its, first = r.solver["iterations_best_start"], runs[0].solver["iterations_best_start"]
        assert [its.get(k) for k in winner] == [first.get(k) for k in winner]   # the winner's iterations
        assert np.array_equal(r.q, runs[0].q) and r.total_J == runs[0].total_J


@needs_cc
def test_a_held_draft_is_cancelled_with_its_preview(kernel_cache, monkeypatch):
    """Cancelling a heavier load's re-solve while its coarse preview runs alone and the draft waits for it
    (predictor.HOLD_FAR_DRAFT): predict() raises PredictionCancelled, no draft iteration runs, no thread is left
    behind, and the Predictor solves again at once."""
    monkeypatch.setattr(predictor, "FAR_OVERLOAD", 0.4)
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    heavy = copy.deepcopy(QUICK)
    heavy["loads"][0]["mass"] *= 3
    phases: list = []

    def progress(event: dict) -> None:
        phases.append(event["phase"])
        if event["phase"] == "coarse" and event["iteration"] == 3:
            p.cancel()
    before = threading.active_count()
    with pytest.raises(predictor.PredictionCancelled):
        p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False, progress=progress,
                  preview=lambda r: None)
    assert set(phases) == {"coarse"} and threading.active_count() == before
    again = p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False)
    assert again.success


def test_the_coarse_preview_is_shown_first_only_where_it_ends_at_a_smaller_clock():
    """_Race.coarse_first: the coarse preview is handed over, before the draft, where its clock at its end is the
    smaller; the call waits until the clocks decide it, whichever thread is ahead."""
    never = threading.Event()

    def decided(steps: list) -> bool:
        race, got = predictor._Race(0.5), []
        t = threading.Thread(target=lambda: got.append(race.coarse_first(never)))
        t.start()
        for call, phase, clock in steps:
            time.sleep(0.02)
            assert not got, "decided too early"
            getattr(race, call)(phase, clock)
        t.join(2)
        return got[0]

    assert decided([("handed", "coarse", 10), ("reached", "draft", 11)]) is True      # the draft is past it
    assert decided([("handed", "coarse", 10), ("handed", "draft", 12)]) is True
    assert decided([("handed", "draft", 12), ("handed", "coarse", 12)]) is False     # a tie: the draft's
    assert decided([("handed", "draft", 12), ("reached", "coarse", 12)]) is False    # it can only end later
    assert decided([("handed", "coarse", float("inf")), ("handed", "draft", 5)]) is False   # beaten, failed
    assert decided([("reached", "draft", 30), ("handed", "coarse", 20)]) is True
    race = predictor._Race()
    cancel = threading.Event()
    cancel.set()
    assert race.coarse_first(cancel) is False                                          # cancelled: no wait


@needs_cc
def test_a_coarse_preview_that_would_come_after_the_draft_is_not_shown(kernel_cache, monkeypatch):
    """The coarse preview is the first part of the preview's way on the race's clock (predictor.coarse_share).
    Where its iterations cost that clock more than the draft takes, only the draft is handed over, and the
    preview's way cannot win (it stops once the draft's way has the motion); where they cost little, the coarse
    preview comes first.
    Either way, whichever thread is slowed down: the same previews, the same motion, to the bit."""
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    moved = copy.deepcopy(QUICK)
    moved["waypoints"][-1]["position"][2] += 0.03
    for share, stages in ((predictor.COARSE_SHARE, ["coarse", "draft"]), (50.0, ["draft"])):
        monkeypatch.setattr(predictor, "COARSE_SHARE", share)
        runs = []
        for slow in (None, ("coarse",), ("draft", "full")):
            seen: list = []
            r = p.predict(Task.from_dict(moved), warm_start=cold, assessment=False, progress=_slowed(slow),
                          preview=lambda res: seen.append(res.solver["stage"]))
            assert seen == stages and r.success
            runs.append(r)
        for r in runs:
            assert r.solver["motion_from"] == runs[0].solver["motion_from"]
            assert np.array_equal(r.q, runs[0].q) and r.total_J == runs[0].total_J
        if share > 1:
            its = runs[0].solver["iterations_best_start"]
            assert runs[0].solver["motion_from"] == "draft" and "from_preview" not in its   # beaten at its start


@needs_cc
def test_the_races_second_way_starts_from_the_previews_whole_state(kernel_cache, monkeypatch):
    """The race's second way solves the full grid from the coarse preview's end state: its control points and its
    multipliers carried onto the full grid (state.resampled), at a cold solve's first barrier ("from_coarse"), not
    from the control points alone; the motion it gives meets the task."""
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    heavy = copy.deepcopy(QUICK)
    heavy["loads"][0]["mass"] *= 3
    seen: dict[str, list] = {}
    solve = nlp_module.NLP.solve

    def spy(self, model, P0, params, load_p, q_init, report, duals=None, x0=None):
        out = solve(self, model, P0, params, load_p, q_init, report, duals, x0)
        seen.setdefault(self.spec.warm, []).append((self, P0, duals, out))
        return out
    monkeypatch.setattr(nlp_module.NLP, "solve", spy)
    r = p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False, preview=lambda res: None)
    assert r.solver["motion_from"] == "preview" and r.success
    (second, P0, duals, _), = seen["from_coarse"]
    (coarse, _, _, (P_coarse, _, _, end)), = seen.get("preview", [])
    assert second.N == len(r.times) and coarse.N < second.N
    assert np.array_equal(P0, P_coarse)                              # from the preview's control points
    carried = resampled(PhaseState(coarse.spec, "", *end), second.N, second.n)
    assert duals is not None
    assert np.array_equal(duals[0], carried.lam_x) and np.array_equal(duals[1], carried.lam_g)
    assert nlp_module.WARM_MU["from_coarse"] == nlp_module.MU


@needs_cc
def test_a_race_is_cancelled_whole(kernel_cache, monkeypatch):
    """Cancelling a re-solve while both ways of its race run stops both: predict() raises PredictionCancelled, no
    thread is left behind, and the Predictor solves again at once."""
    p, cold = _compiled_cold(kernel_cache, monkeypatch)
    heavy = copy.deepcopy(QUICK)
    heavy["loads"][0]["mass"] *= 3
    both = threading.Event()

    def progress(event: dict) -> None:
        if event["phase"] == "from_preview":                   # the second way has started
            both.set()
    outcome: list = []

    def solve() -> None:
        try:
            p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False, progress=progress,
                      preview=lambda r: None)
            outcome.append("finished")
        except predictor.PredictionCancelled:
            outcome.append("cancelled")
    before = threading.active_count()
    worker = threading.Thread(target=solve)
    worker.start()
    assert both.wait(60)
    p.cancel()
    worker.join(60)
    assert not worker.is_alive() and outcome == ["cancelled"]
    assert threading.active_count() == before
    again = p.predict(Task.from_dict(heavy), warm_start=cold, assessment=False)
    assert again.success


@needs_cc
def test_a_broken_library_is_dropped_and_the_vm_serves(tmp_path, monkeypatch):
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("SANTOS_KERNELS", "auto")
    bound = _bound()
    k = sample_kernels(bound.model, bound.structure, "metabolic")
    path = compiled.library("hand_hess", k.recipes["hand_hess"], compiled.compiler())
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a shared library")
    for name in COMPILED:                                       # no background compiles in this test
        compiled.library(name, k.recipes[name], compiled.compiler()).with_suffix(".lock").touch()
    assert "hand_hess" not in k.compiled() and not path.exists()



@needs_cc
def test_a_background_compile_removes_the_sources_killed_compiles_left(tmp_path, monkeypatch):
    """A compile killed midway leaves its C source in the cache (10 MB for the Hessian's); the next background
    compile removes those older than compiled.ORPHAN_SOURCE_S, and leaves younger ones (a queued compile's)."""
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("SANTOS_KERNELS", "auto")
    folder = tmp_path / "kernels"
    folder.mkdir()
    orphan, queued = folder / "node_hess_0123abcd.c", folder / "node_jac_4567ef01.c"
    for src in (orphan, queued):
        src.write_text("/* a compile's source */")
    old = time.time() - compiled.ORPHAN_SOURCE_S - 60
    os.utime(orphan, (old, old))
    x = ca.SX.sym("x", 2)
    tiny = ca.Function("tiny_square", [x], [x * x])
    assert compiled.kernels({"tiny_square": ("x * x", lambda: tiny, None)}) == {}     # compiling in the background
    library = compiled.library("tiny_square", "x * x", compiled.compiler())
    deadline = time.time() + 120
    while time.time() < deadline and (not library.is_file() or library.with_suffix(".lock").exists()):
        time.sleep(0.2)
    assert not orphan.exists() and queued.exists()
    assert library.is_file() and np.array_equal(np.array(compiled.kernels(
        {"tiny_square": ("x * x", lambda: tiny, None)})["tiny_square"](np.array([2.0, 3.0]))).ravel(), [4.0, 9.0])


def test_a_machine_without_a_compiler_still_predicts(tmp_path):
    cache = tmp_path / "cache"
    r = predict_cli(tmp_path, {"SANTOS_KERNELS": "auto", "SANTOS_CACHE_DIR": str(cache), "CC": str(tmp_path / "no-cc")})
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "r.json").read_text())["solver"]["success"]
    # nothing compiled, nothing started: the cache holds at most the family's masks (solver/params.py)
    kept = [p.relative_to(cache) for p in cache.rglob("*") if p.is_file()] if cache.exists() else []
    assert all(p.parts[0] == "layouts" for p in kept), kept


def test_a_bad_kernel_mode_is_an_input_error(tmp_path):
    r = predict_cli(tmp_path, {"SANTOS_KERNELS": "fastest"})
    assert r.returncode == 2 and "SANTOS_KERNELS='fastest'" in r.stderr and "auto, compiled, vm" in r.stderr
    assert not (tmp_path / "r.json").exists()


def test_kernel_sources_get_names_casadi_accepts(tmp_path):
    """The generated sources' random names: CasADi's Function::check_name refused a double or trailing underscore,
    which mkstemp's random part could make (the background compile of such a kernel never started)."""
    bound = _bound()
    fn = sample_kernels(bound.model, bound.structure, "metabolic").hand_hess
    names = set()
    for _ in range(100):
        src = compiled._source(fn, PER_SAMPLE["hand_hess"], tmp_path)
        names.add(src.name)
        assert "__" not in src.stem and not src.stem.endswith("_") and src.read_text().strip()
        src.unlink()
    assert len(names) == 100


@needs_cc
def test_a_batched_library_gives_each_samples_numbers_and_falls_back_to_scalar_c(tmp_path):
    """batched.source: a small kernel with the operations the lanes know (sin, cos, sqrt, arithmetic, a
    comparison and a selection, a shared input) evaluates four samples a call on the lanes and on the scalar path,
    each bit for bit the VM's; one with an operation the lanes do not know (fmin) is written as scalar C alone,
    and gives the same numbers too."""
    x, y, shared = ca.SX.sym("x", 3), ca.SX.sym("y", 2), ca.SX.sym("s", 2)
    known = ca.Function("known", [x, y, shared],
                        [ca.vertcat(ca.sin(x[0]) * y[1] - shared[0] / ca.cos(x[1]), ca.sqrt(x[2] ** 2 + 1.5) + 2.0),
                         ca.jacobian(ca.sin(x[0] * shared[1]) * ca.cos(y[0]), x),
                         ca.if_else(x[0] >= y[0], x[1], shared[1]) * x[2] + ca.if_else(x[2] < 0.1, 2.0, x[0])])
    other = ca.Function("other", [x, y, shared], [ca.fmin(x[0], y[0]) * x[2]])
    cc = compiled.compiler()
    rng = np.random.default_rng(3)
    for fn, lanes_written in ((known, True), (other, False)):
        text = batched.source(fn, (True, True, False))
        assert ("#define SANTOS_HAVE_LANES 1" in text) is lanes_written
        lib_path = tmp_path / f"{fn.name()}.so"
        compiled.compile_source(text, lib_path, compiled.FLAGS, cc)
        lib = ca.external(fn.name(), str(lib_path))
        dll = ctypes.CDLL(str(lib_path))
        has_lanes = bool(getattr(dll, f"{fn.name()}_lanes_available")())
        assert has_lanes == (lanes_written and platform.machine().lower() in ("x86_64", "amd64")
                             and "avx2" in _cpu_flags())
        samples = [[rng.standard_normal(3), rng.standard_normal(2)] for _ in range(batched.LANES)]
        s = rng.standard_normal(2)
        for use in (1, 0):
            getattr(dll, f"{fn.name()}_use_lanes")(use)
            out = lib(np.column_stack([a for a, _ in samples]), np.column_stack([b for _, b in samples]), s)
            out = out if isinstance(out, (list, tuple)) else [out]
            for lane, (a, b) in enumerate(samples):
                ref = fn(a, b, s)
                for o, r in enumerate(ref if isinstance(ref, (list, tuple)) else [ref]):
                    w = fn.size2_out(o)
                    assert np.array_equal(np.array(r), np.array(out[o][:, lane * w:(lane + 1) * w])), (fn.name(), use)
        getattr(dll, f"{fn.name()}_use_lanes")(1)
