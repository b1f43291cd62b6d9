# SPDX-License-Identifier: GPL-3.0-or-later
"""The family of bodies (solver/bodies, rigs/bodies.toml): the research note's oracles (anthropometry §7), the
identity case, trends across the family, the population tables, strength, invalid bodies, the command line."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver import Task, TaskError, load_model
from solver.bind import UnreachableError, bind
from solver.bodies import Body, BodyError, bodies_data, body_model, body_rig
from solver.bodies.population import mass_at, stature_at, supported_range
from solver.dynamics import inverse_dynamics
from solver.ergonomics import Motion, assess, percent_capable
from solver.kinematics import forward_kinematics
from solver.predictor import predict
from solver.task import AssessmentSettings

ROOT = Path(__file__).resolve().parent.parent


def segments(model) -> dict:
    return {s.name: s for s in model.segments}


def length(seg) -> float:
    return float(np.linalg.norm(seg.distal - seg.proximal))


# ---- the note's oracles --------------------------------------------------------------------------------------
# Lengths: the reference rig's arm lengths are de Leva's rounded to the mm (forearm 0.270 for 0.2704, hand 0.087
# for 0.0866), so lengths agree to 0.5 mm; masses and centres of mass to the oracles' last digit.

ORACLES = {   # (sex, percentile): {segment: (length m, mass kg)}
    ("male", 95): {"right_upper_arm": (0.3047, 3.388), "right_forearm": (0.2909, 2.025), "right_hand": (0.0933, 0.763)},
    ("male", 50): {"right_upper_arm": (0.2854, 2.340)},
    ("female", 50): {"right_upper_arm": (0.2580, 1.838)},
    ("female", 5): {"right_upper_arm": (0.2401, 1.296), "right_forearm": (0.2307, 0.702), "right_hand": (0.0681, 0.285)},
}


@pytest.mark.parametrize("sex, p", list(ORACLES), ids=lambda x: str(x))
def test_segment_lengths_and_masses_match_the_oracles(sex, p):
    segs = segments(body_model(sex, percentile=p))
    for name, (L, m) in ORACLES[(sex, p)].items():
        assert length(segs[name]) == pytest.approx(L, abs=5e-4), name
        assert segs[name].mass == pytest.approx(m, abs=6e-4), name


def test_centre_of_mass_and_inertia_of_the_5th_female_upper_arm():
    """CoM 0.1382 m from the shoulder; the rod's transverse inertia m (r L)^2 with the rig's convention, r the mean
    of de Leva's sagittal and transverse radii (the reference rig's), here (0.278 + 0.260) / 2 for women."""
    seg = segments(body_model("female", percentile=5))["right_upper_arm"]
    L = length(seg)
    assert np.linalg.norm(seg.com - seg.proximal) == pytest.approx(0.1382, abs=2e-4)
    assert seg.gyration[0] / L == pytest.approx((0.278 + 0.260) / 2, rel=2e-3)
    assert seg.gyration[1] / L == pytest.approx(0.148, rel=2e-3)
    # the oracle's I_trans uses de Leva's transverse radius alone: the same m and L give it
    assert seg.mass * (0.260 * L) ** 2 == pytest.approx(0.00505, abs=2e-5)
    big = segments(body_model("male", percentile=95))["right_upper_arm"]
    assert big.mass * (0.269 * length(big)) ** 2 == pytest.approx(0.02277, abs=5e-5)


def test_trunk_rows_sum_to_de_levas_trunk_and_give_the_50th_female_masses():
    d = bodies_data()["de_leva"]
    for col, total in ((0, 0.4346), (1, 0.4257)):
        assert d["upper_trunk_c7"]["mass"][col] + d["middle_trunk"]["mass"][col] + d["lower_trunk"]["mass"][col] \
            == pytest.approx(total, abs=1e-6)
        assert d["trunk"]["mass"][col] == pytest.approx(total)
    w = 72.08
    assert [round(d[r]["mass"][1] * w, 3) for r in ("upper_trunk", "middle_trunk", "lower_trunk")] == \
        pytest.approx([11.136, 10.560, 8.988], abs=2e-3)
    # the chain's trunk segments change with the sex's row fractions: women carry relatively more lower trunk
    male, female = (segments(body_model(s, stature=1.70, mass=70)) for s in ("male", "female"))
    assert female["lumbar"].mass / male["lumbar"].mass > female["middle_thorax"].mass / male["middle_thorax"].mass


def test_the_reference_body_is_the_rig_itself(model):
    same = body_model("male", stature=1.75, mass=75)
    assert same.fingerprint == model.fingerprint                 # every number, bit for bit
    q = np.random.default_rng(3).uniform(model.lower, model.upper)
    assert np.array_equal(forward_kinematics(same, q), forward_kinematics(model, q))
    assert np.array_equal(inverse_dynamics(same, q, q, q), inverse_dynamics(model, q, q, q))


def test_the_reference_body_reaches_the_same_optimum(model):
    d = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}
    plain = predict(Task.from_dict(d), assessment=False)
    body = predict(Task.from_dict({**d, "body": {"sex": "male", "stature": 1.75, "mass": 75}}), assessment=False)
    assert body.total_J == plain.total_J and np.array_equal(body.q, plain.q)
    assert body.data["model"]["body"]["sex"] == "male" and plain.data["model"]["body"] is None


# ---- trends ----------------------------------------------------------------------------------------------------

def test_a_95th_male_reaches_farther_than_a_5th_female():
    d = np.array([0.6, 0.3, 0.4]) / np.linalg.norm([0.6, 0.3, 0.4])      # forward, up and to the right
    far = {"schema": "santos-task/1", "duration": 1.0, "time_step": 0.05,
           "waypoints": [{"time": 0.0, "position": (1.2 * d).tolist()}]}
    bind(Task.from_dict({**far, "body": "male-95"}))
    with pytest.raises(UnreachableError, match=r"out of reach for the female-5 body by 0\.14\d m"):
        bind(Task.from_dict({**far, "body": "female-5"}))
    grip = {p: np.linalg.norm(body_model(s, percentile=p).grip_rest - body_model(s, percentile=p).joints[14].centre)
            for s, p in (("female", 5), ("male", 95))}
    assert grip[95] > grip[5] * 1.2


def test_the_female_population_is_less_capable_of_the_same_motion(model):
    rng = np.random.default_rng(5)
    q = rng.uniform(model.lower, model.upper, (5, model.n_dof)) * 0.3
    qd = np.zeros_like(q)
    body = body_model("male", percentile=50)
    tau = inverse_dynamics(body, q, qd, qd)
    motion = Motion(body, np.linspace(0, 1, 5), q, tau)
    men = assess(motion)
    women = assess(motion, AssessmentSettings(population="female"))
    assert men["population"] == "male" and women["population"] == "female"
    assert np.all(np.array(women["percent_capable_min"]) <= np.array(men["percent_capable_min"]) + 1e-12)
    assert min(women["percent_capable_min"]) < min(men["percent_capable_min"])
    # a woman's body is assessed against women by default
    assert assess(Motion(body_model("female", percentile=50), motion.times, q, tau))["population"] == "female"


def test_bigger_bodies_are_heavier_and_taller_within_a_sex():
    for sex in ("female", "male"):
        table = bodies_data()["population"][sex]
        hs = [stature_at(table, p) for p in range(1, 100)]
        ws = [mass_at(table, p) for p in range(1, 100)]
        assert all(b > a for a, b in zip(hs, hs[1:])) and all(b > a for a, b in zip(ws, ws[1:]))
        for p in (5, 50, 95):                            # 3DSSPP's NHANES presets exactly
            assert stature_at(table, p) == table["stature_presets"][str(p)]
            assert mass_at(table, p) == table["mass_presets"][str(p)]
    small, big = body_model("female", percentile=5), body_model("male", percentile=95)
    assert big.moving_mass > 2 * small.moving_mass and big.stature > small.stature + 0.3


# ---- strength ----------------------------------------------------------------------------------------------

def test_strength_by_sex_mode_and_percentile(model):
    f50 = body_model("female", percentile=50)
    i = model.joint_index("elbow_flexion") - 1
    assert f50.torque_pos[i] == pytest.approx(0.55 * model.torque_pos[i])        # flexion
    assert f50.torque_neg[i] == pytest.approx(0.60 * model.torque_neg[i])        # extension
    assert body_model("female", percentile=95).torque_pos[i] == f50.torque_pos[i]   # population mode: size-free
    weak = body_model("male", percentile=50, strength_percentile=5)
    strong = body_model("male", percentile=50, strength_percentile=95)
    assert weak.torque_pos[i] == pytest.approx(0.5444 * model.torque_pos[i], rel=2e-4)
    assert strong.torque_pos[i] == pytest.approx(1.4556 * model.torque_pos[i], rel=2e-4)
    big = body_model("male", percentile=95, strength="size")
    assert big.torque_pos[i] > model.torque_pos[i] * 1.1
    assert body_model("male", percentile=99, strength="size").torque_pos[i] <= model.torque_pos[i] * 1.4 + 1e-9
    # the note's percent-capable example: women's mean 0.55 x 75, SD 0.277 of it
    mu = 0.55 * 75
    assert float(percent_capable(30.0, mu, 0.277 * mu)) == pytest.approx(83.8, abs=0.1)
    assert float(percent_capable(60.0, mu, 0.277 * mu)) == pytest.approx(5.0, abs=0.1)


# ---- invalid bodies --------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec, words", [
    ("robot-50", "unknown body 'robot-50'; presets: female-5"),
    ({"sex": "other", "percentile": 50}, "sex must be one of female, male"),
    ({"sex": "female", "percentile": 0}, r"percentile must be within 1\.\.99"),
    ({"sex": "female", "percentile": 100}, r"percentile must be within 1\.\.99"),
    ({"sex": "male", "stature": 2.3, "mass": 80}, r"stature 2\.3 m is outside what the male population tables "
                                                  r"support: 1\.\d+\.\.1\.\d+ m"),
    ({"sex": "female", "stature": 1.6, "mass": 300}, r"mass 300 kg is outside .* kg \(the 1st to 99th"),
    ({"sex": "female", "stature": 1.6}, "both a stature"),
    ({"sex": "female", "percentile": 50, "mass": 60}, "not both"),
    ({"sex": "male", "percentile": 50, "strength": "huge"}, "strength must be one of population, size"),
    ({"sex": "male", "percentile": float("nan")}, "finite"),
    ({"sex": "male", "percentile": 50, "height": 1.8}, "unknown field 'height'"),
])
def test_invalid_bodies_name_the_problem_and_the_range(spec, words):
    with pytest.raises(BodyError, match=words):
        Body.from_spec(spec)
    task = {"schema": "santos-task/1", "duration": 1.0, "time_step": 0.05,
            "waypoints": [{"time": 0.0, "position": [0.3, 0.0, 0.3]}], "body": spec}
    with pytest.raises(TaskError, match=words):
        Task.from_dict(task)


def test_a_body_and_a_rig_file_together_are_refused():
    with pytest.raises(TaskError, match="either 'body'.* or 'model'"):
        Task.from_dict({"schema": "santos-task/1", "duration": 1.0, "time_step": 0.05, "model": "rigs/santos21.toml",
                        "waypoints": [{"time": 0.0, "position": [0.3, 0.0, 0.3]}], "body": "male-50"})


# ---- files and the command line ----------------------------------------------------------------------------

def test_body_command_prints_and_writes_a_rig_that_loads_as_the_same_body(tmp_path):
    out = tmp_path / "f5.toml"
    r = subprocess.run([sys.executable, "-m", "solver", "body", "--sex", "female", "--percentile", "5", "-o", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "body female-5: female, stature 1.5144 m, mass 50.84 kg" in r.stdout and "right_upper_arm" in r.stdout
    model = load_model(out)
    assert model.fingerprint == body_model("female", percentile=5).fingerprint and model.body["sex"] == "female"
    r = subprocess.run([sys.executable, "-m", "solver", "body", "--sex", "female", "--stature", "1.9", "--mass", "60",
                        "-o", str(tmp_path / "no.toml")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "1st to 99th percentile" in r.stderr and not (tmp_path / "no.toml").exists()


def test_results_record_their_body_and_assess_makes_it_again(tmp_path):
    task = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05, "body": "female-50",
            "waypoints": [{"time": 0.0, "position": [0.28, 0.0, 0.28]}, {"time": 1.0, "position": [0.32, 0.2, 0.24]}],
            "options": {"control_points": 6}}
    (tmp_path / "task.json").write_text(json.dumps(task))
    r = subprocess.run([sys.executable, "-m", "solver", "predict", str(tmp_path / "task.json"), "-q", "-o",
                        str(tmp_path / "r.json")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "r.json").read_text())
    assert res["model"]["body_name"] == "female-50" and res["model"]["body"]["percentile"] == 50
    assert res["model"]["body_mass_kg"] == 72.08 and res["task"]["body"] == {"sex": "female", "percentile": 50.0}
    assert res["ergonomics"]["population"] == "female"
    r = subprocess.run([sys.executable, "-m", "solver", "assess", str(tmp_path / "r.json"), "--json"],
                       capture_output=True, text=True, cwd="/", env=None)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["percent_capable_min"] == pytest.approx(res["ergonomics"]["percent_capable_min"])
    assert math.isclose(res["metabolic"]["basal"][0], 0.685 * 72.08 + 29.8)      # paper eq. 34 with her mass


def test_body_rig_text_round_trips():
    text = body_rig(Body.make("male", stature=1.80, mass=82))
    assert text.startswith("# Santos body male-1.80m-82kg") and 'schema = "santos-rig/1"' in text
    assert supported_range(bodies_data()["population"]["male"], "stature")[0] < 1.80


# ---- a new body costs nothing extra ---------------------------------------------------------------------

def test_a_second_body_builds_no_casadi_function(monkeypatch):
    """The body's numbers are inputs of every built function (solver/params.py): once one body of the family has
    been predicted, predicting for another constructs no CasADi Function and no solver."""
    import casadi as ca
    task = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
            "waypoints": [{"time": 0.0, "position": [0.28, 0.0, 0.28]}, {"time": 1.0, "position": [0.32, 0.2, 0.24]}],
            "loads": [{"link": 21, "point": "grip", "mass": 1.0}], "options": {"control_points": 6}}
    first = predict(Task.from_dict({**task, "body": "female-50"}))
    built: list[str] = []
    init, nlpsol = ca.Function.__init__, ca.nlpsol

    def counting_init(self, *args, **kw):
        built.append(str(args[0]) if args else "Function")
        init(self, *args, **kw)

    def counting_nlpsol(*args, **kw):
        built.append("nlpsol")
        return nlpsol(*args, **kw)

    monkeypatch.setattr(ca.Function, "__init__", counting_init)
    monkeypatch.setattr(ca, "nlpsol", counting_nlpsol)
    second = predict(Task.from_dict({**task, "body": {"sex": "male", "stature": 1.83, "mass": 95}}))
    assert built == []
    assert first.success and second.success and second.total_J != first.total_J
    assert second.data["model"]["body_name"] == "male-1.83m-95kg"
    # and the counting sees a real build: a new load structure makes new functions
    predict(Task.from_dict({**task, "body": "female-5", "loads": [{"link": 18, "point": [0, 0.1, 0], "mass": 1}]}))
    assert built


def _avx512() -> list[str]:
    """The AVX-512 features numpy dispatches to on this CPU (empty where it has none)."""
    from numpy.core._multiarray_umath import __cpu_features__
    return [name for name, on in __cpu_features__.items() if on and name.startswith("AVX512")]


PREDICT_CHILD = r"""
import json, os, sys
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
from solver.bodies import Body
from solver.predictor import predict
from solver.task import Task
task = Task.from_file(os.path.join(sys.argv[1], "solver", "examples", "biceps_curl_1kg.json"))
r = predict(task.for_body(Body.from_spec(sys.argv[2])))
print(json.dumps({"success": r.success, "J": r.total_J, "l5s1": r.ergonomics["l5s1"]["peak_N"]}))
"""


@pytest.mark.skipif(not _avx512(), reason="compares a CPU's AVX-512 kernels with its AVX2 ones: this CPU has none")
def test_a_prediction_does_not_turn_on_the_cpus_vector_width():
    """numpy and OpenBLAS choose their kernels by CPU, and AVX-512 ones round differently from AVX2 ones. While the
    holding postures' grip row was the ball |grip - target|^2 / tol^2 <= 1, that rounding decided whether the
    5th-percentile woman's first posture converged, and her 1 kg curl reached 208.66 J with an L5/S1 peak of 744 N
    on this kind of CPU against 207.69 J and 656 N without AVX-512 (ik.BOX). The same prediction with numpy's
    AVX-512 paths off and OpenBLAS on its Haswell kernels, in fresh processes."""
    off = {"NPY_DISABLE_CPU_FEATURES": " ".join(_avx512()), "OPENBLAS_CORETYPE": "Haswell"}
    runs = []
    for extra in ({}, off):
        out = subprocess.run([sys.executable, "-c", PREDICT_CHILD, str(ROOT), "female-5"], capture_output=True,
                             text=True, check=True, env={**os.environ, **extra})
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert runs[0]["success"] and runs[1]["success"]
    assert runs[0]["J"] == pytest.approx(runs[1]["J"], rel=1e-5)
    assert runs[0]["l5s1"] == pytest.approx(runs[1]["l5s1"], rel=1e-4)


def test_readme_bodies_table_is_current():
    """Two rows of README.md's table of the paper's tasks for the preset bodies, predicted again (to 1 %)."""
    import re
    text = (ROOT / "README.md").read_text().split("<!-- bodies-table -->")[1]
    rows = {(m[0], m[1]): m for m in re.findall(
        r"^\| (biceps curl 1kg|lever pull 10N) \| (\w+-\d+) \| ([\d.]+) \| (\w+) ([\d.]+) % \((\w+)\) \| (\d) \| (\d+) \|",
        text, re.M)}
    assert len(rows) >= 12
    for key in (("biceps curl 1kg", "female-5"), ("biceps curl 1kg", "male-95")):
        _, body, energy, joint, pct, band, rula, l5s1 = rows[key]
        task = Task.from_file(ROOT / "solver" / "examples" / "biceps_curl_1kg.json").for_body(Body.from_spec(body))
        r = predict(task)
        assert r.total_J == pytest.approx(float(energy), rel=0.01), key
        assert r.ergonomics["rula"]["max"] == int(rula)
        assert r.ergonomics["l5s1"]["peak_N"] == pytest.approx(float(l5s1), rel=0.02)
        worst = min(r.ergonomics["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"])
        assert worst[0] == joint and worst[1]["band"] == band
    assert "beyond its strength" in text.split("\n\n")[0]


def test_the_family_masks_are_kept_on_disk_and_a_bad_file_is_made_again(monkeypatch, tmp_path):
    """The union of the family's masks (solver/params.py) is made once per machine and source version, then read
    (0.15-0.25 s off every process's first layout); an unreadable file is made again; the layouts are the same."""
    from solver import params
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(tmp_path))
    models = [body_model("female", percentile=5), load_model(), body_model("male", stature=1.9, mass=110)]

    def fresh_keys() -> list[str]:
        monkeypatch.setattr(params, "_family", [])
        monkeypatch.setattr(params, "_layouts", {})
        return [params.layout(m).key for m in models]

    made = fresh_keys()
    path = params._family_file()
    assert path is not None and path.parent == tmp_path / "layouts" and path.is_file()
    assert len(set(made)) == 1                                  # one layout for the whole family
    stamp = path.stat().st_mtime_ns
    import solver.bodies as bodies
    with monkeypatch.context() as m:                            # read: no body is made
        m.setattr(bodies, "body_model", lambda *a, **k: pytest.fail("the family was made again"))
        assert fresh_keys() == made
    assert path.stat().st_mtime_ns == stamp
    for bad in ("{not json", json.dumps({"structure": "zz", "masks": {}}), json.dumps([1, 2])):
        path.write_text(bad)
        assert fresh_keys() == made
        assert params._read_family(path) is not None            # and written anew
    assert not list(path.parent.glob(".*.tmp"))
