# SPDX-License-Identifier: GPL-3.0-or-later
"""Ergonomic assessment (solver/ergonomics/). Table lookups are checked cell by cell against the tables of
McAtamney & Corlett 1993 as transcribed in the research note on ergonomic metrics, 3.1 (docs/ergonomics.md); formulas against values
computed by hand from the published equations and parameters (cited beside each test)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.task import AssessmentSettings, TaskError
from solver.ergonomics import (ErgonomicsError, frey_law_endurance_s, percent_capable, potvin_mae,
                               rohmert_endurance_min, rula_action_level, rula_force_score, rula_grand_score,
                               rula_lower_arm_score, rula_table_a, rula_table_b, rula_table_c, rula_trunk_score,
                               rula_upper_arm_score, rula_wrist_score, strength_band, three_compartment)

ROOT = Path(__file__).resolve().parent.parent


# ---- RULA tables (McAtamney & Corlett 1993, Tables A, B, C) -------------------------------------------------

@pytest.mark.parametrize("ua, la, w, t, expected", [
    (1, 1, 1, 1, 1), (1, 1, 1, 2, 2), (1, 1, 4, 2, 3), (2, 3, 1, 2, 4), (3, 3, 3, 2, 5), (4, 3, 2, 2, 5),
    (5, 1, 4, 2, 7), (5, 3, 4, 2, 8), (6, 1, 4, 2, 9), (6, 2, 1, 1, 8), (6, 3, 1, 1, 9), (2, 1, 3, 2, 4),
])
def test_rula_table_a(ua, la, w, t, expected):
    assert rula_table_a(ua, la, w, t) == expected


@pytest.mark.parametrize("neck, trunk, legs, expected", [
    (1, 1, 1, 1), (1, 1, 2, 3), (1, 4, 1, 5), (2, 3, 2, 5), (3, 4, 2, 6), (4, 2, 2, 6), (5, 3, 2, 8), (6, 4, 2, 9),
    (6, 6, 1, 9), (4, 6, 2, 8),
])
def test_rula_table_b(neck, trunk, legs, expected):
    assert rula_table_b(neck, trunk, legs) == expected


@pytest.mark.parametrize("c, d, expected", [
    (1, 1, 1), (1, 7, 5), (3, 7, 6), (4, 5, 5), (5, 6, 7), (6, 3, 5), (7, 1, 5), (8, 4, 7), (12, 12, 7), (2, 9, 5),
])
def test_rula_table_c_clamps_c_at_8_and_d_at_7(c, d, expected):
    assert rula_table_c(c, d) == expected


def test_rula_grand_score_adds_muscle_and_force_to_both_groups():
    # A = table A(2, 2, 2, 1) = 3; B = table B(1, 2, 1) = 2; + muscle 1 + force 2 -> C = 6, D = 5 -> 6
    assert rula_table_a(2, 2, 2, 1) == 3 and rula_table_b(1, 2, 1) == 2
    assert rula_grand_score(2, 2, 2, 1, 1, 2, 1, 1, 2) == rula_table_c(6, 5) == 6
    assert rula_grand_score(1, 1, 1, 1, 1, 1, 1, 0, 0) == 1
    with pytest.raises(ErgonomicsError, match="upper arm score must be an integer 1..6"):
        rula_grand_score(7, 1, 1, 1, 1, 1, 1, 0, 0)
    with pytest.raises(ErgonomicsError, match="force/load"):
        rula_grand_score(1, 1, 1, 1, 1, 1, 1, 0, 4)


def test_rula_grand_scores_mean_what_the_paper_says():
    """McAtamney & Corlett 1993, Stage 3 ("Development of the grand score and action list"): every combination
    of score C and score D gets a grand score of 1-7; "for a grand score of 1 or 2, the working posture would
    have scored 2 or less for both body part groups A and B, and the scores for muscle use and force would be 0".
    Checked over every combination of component scores. The one reading of that sentence that holds for the
    published Table C is on the scores after the additions: grand <= 2 exactly when C <= 2 and D <= 2 (posture
    score 1 of both groups plus one muscle-use or force point also gives 2)."""
    import itertools
    seen = set()
    for ua, la, w, t, m, f in itertools.product(range(1, 7), range(1, 4), range(1, 5), range(1, 3), range(2),
                                                range(4)):
        c = rula_table_a(ua, la, w, t) + m + f
        for n, tr, lg in itertools.product(range(1, 7), range(1, 7), range(1, 3)):
            d = rula_table_b(n, tr, lg) + m + f
            g = rula_grand_score(ua, la, w, t, n, tr, lg, m, f)
            seen.add(g)
            assert (g <= 2) == (c <= 2 and d <= 2), (ua, la, w, t, n, tr, lg, m, f)
            if g <= 2 and m + f == 0:
                assert rula_table_a(ua, la, w, t) <= 2 and rula_table_b(n, tr, lg) <= 2
    assert seen == set(range(1, 8))
    assert rula_grand_score(1, 1, 1, 1, 1, 1, 1, 1, 0) == 2              # the corner noted above


@pytest.mark.parametrize("grand, level", [(1, 1), (2, 1), (3, 2), (4, 2), (5, 3), (6, 3), (7, 4)])
def test_rula_action_levels(grand, level):
    assert rula_action_level(grand) == level


def test_rula_component_scores_follow_the_definitions():
    assert [rula_upper_arm_score(a) for a in (-30, -20, 0, 20, 30, 45, 60, 90, 120)] == [2, 1, 1, 1, 2, 2, 3, 3, 4]
    assert rula_upper_arm_score(60, abducted=True, shoulder_raised=True) == 5
    assert rula_upper_arm_score(0, supported=True) == 1                        # never below 1
    # band edges are inclusive, and rounding noise from the kinematics does not move an angle across one
    assert [rula_upper_arm_score(90 + 1e-12), rula_upper_arm_score(20 + 1e-12), rula_trunk_score(60 + 1e-12)] == [3, 1, 3]
    assert rula_upper_arm_score(90 + 1e-6) == 4 and rula_lower_arm_score(100 + 1e-12) == 1
    assert [rula_lower_arm_score(a) for a in (30, 60, 80, 100, 120)] == [2, 1, 1, 1, 2]
    assert rula_lower_arm_score(80, across_or_out=True) == 2
    assert [rula_wrist_score(a) for a in (0, 10, -15, 30)] == [1, 2, 2, 3] and rula_wrist_score(0, deviated=True) == 2
    assert [rula_trunk_score(a) for a in (0, 10, 20, 40, 60, 80, -15)] == [1, 2, 2, 3, 3, 4, 2]
    assert rula_trunk_score(10, twisted=True, side_bent=True) == 4
    assert [rula_force_score(m, False) for m in (1, 5, 12)] == [0, 1, 2]
    assert [rula_force_score(m, True) for m in (1, 5, 12)] == [0, 2, 3] and rula_force_score(1, False, shock=True) == 3
    with pytest.raises(ErgonomicsError):
        rula_force_score(-1, False)


# ---- strength --------------------------------------------------------------------------------------------

def test_percent_capable_is_the_normal_tail_and_bands_follow_3dsspp():
    assert percent_capable(50.0, 50.0, 10.0) == pytest.approx(50.0)
    assert percent_capable(-30.0, 50.0, 10.0) == pytest.approx(97.725, abs=1e-3)     # Phi(2) = 0.97725
    assert percent_capable(70.0, 50.0, 10.0) == pytest.approx(2.275, abs=1e-3)
    assert [strength_band(p) for p in (99.5, 99.0, 60.0, 25.0, 10.0)] == ["green", "green", "yellow", "yellow", "red"]
    with pytest.raises(ErgonomicsError):
        percent_capable(1.0, 0.0, 1.0)


# ---- endurance, duty cycle, fatigue ------------------------------------------------------------------------

def test_l5s1_compression_bands_at_the_niosh_limits():
    from solver.ergonomics import compression_band
    assert [compression_band(f) for f in (0, 3399, 3400, 6399, 6400, 9000)] == \
        ["ok", "ok", "action limit", "action limit", "upper limit", "upper limit"]
    with pytest.raises(ErgonomicsError):
        compression_band(float("nan"))


def test_rohmert_curve():
    # -1.5 + 2.1/f - 0.6/f^2 + 0.1/f^3 by hand: f = 1 -> 0.1 min; f = 0.5 -> 1.1 min; f = 0.2 -> 6.5 min
    assert rohmert_endurance_min(1.0) == pytest.approx(0.1)
    assert rohmert_endurance_min(0.5) == pytest.approx(1.1)
    assert rohmert_endurance_min(0.2) == pytest.approx(6.5)
    assert math.isinf(rohmert_endurance_min(0.1)) and rohmert_endurance_min(1.2) == 0.0
    with pytest.raises(ErgonomicsError, match="fraction"):
        rohmert_endurance_min(-0.1)


def test_frey_law_power_model():
    # Frey-Law & Avin 2010: ET = b0 f^b1; shoulder (14.86, -1.83), elbow (17.98, -2.21), trunk (22.69, -2.27)
    assert frey_law_endurance_s("shoulder", 0.5) == pytest.approx(14.86 * 0.5 ** -1.83)
    assert frey_law_endurance_s("elbow_flexion", 1.0) == pytest.approx(17.98)
    assert frey_law_endurance_s("spine2_flexion", 0.3) == pytest.approx(22.69 * 0.3 ** -2.27)
    assert frey_law_endurance_s("wrist_flexion", 0.4) == pytest.approx(21.92 * 0.4 ** -1.98)     # general
    with pytest.raises(ErgonomicsError, match="unknown joint or region 'knee_bend'"):
        frey_law_endurance_s("knee_bend", 0.5)


@pytest.mark.parametrize("region", ["shoulder", "elbow", "trunk", "general"])
def test_three_compartment_parameters_reproduce_the_endurance_curves(region):
    """Frey-Law, Looft & Heitsman 2012 fitted F and R so that the three-compartment model reproduces the
    joint-specific intensity-endurance curves of Frey-Law & Avin 2010: at 30 % and 50 % MVC the model's
    endurance time agrees with the power model within 50 % (a swapped F and R would miss it by far more)."""
    from solver.ergonomics import endurance_3cc_s
    for f in (0.3, 0.5):
        model_s, curve_s = endurance_3cc_s(region, f), float(frey_law_endurance_s(region, f))
        assert model_s == pytest.approx(curve_s, rel=0.5), (region, f, model_s, curve_s)
    assert endurance_3cc_s(region, 0.5) < endurance_3cc_s(region, 0.3)


@pytest.mark.parametrize("region", ["shoulder", "elbow", "trunk", "general", "grip", "knee", "ankle"])
def test_grid_search_of_frey_law_2012_recovers_its_published_parameters(region):
    """The published procedure, repeated (Frey-Law, Looft & Heitsman 2012, abstract and Table 1): a grid search
    of F and R for the three-compartment model (L_D = L_R = 10) against the intensity-endurance curve of the
    joint (Frey-Law & Avin 2010) at the 9 intensities 10, 20, ... 90 % MVC, least RMS error. Searched over a
    decade in each parameter that does not centre on the answer (F 0.003-0.03, R 0.0003-0.003 per s, 41 x 41
    log-spaced), our model's optimum lies within 30 % of the paper's F and R for every joint region. This checks
    the model equations, the task-failure rule and the F/R assignment together; a swapped F and R lie outside
    the grid. (The paper's RMS errors, 2.7 s shoulder to 11.2 s ankle, are lower than ours at the optimum:
    docs/ergonomics.md.)"""
    from solver.ergonomics import ergonomics_data, sustained_endurance_s
    F0, R0 = ergonomics_data()["endurance"]["fatigue_FR"][region]
    F, R = np.meshgrid(np.geomspace(0.003, 0.03, 41), np.geomspace(0.0003, 0.003, 41))
    fractions = np.arange(1, 10) / 10
    curve = frey_law_endurance_s(region, fractions)
    err = np.array([sustained_endurance_s(F, R, f, dt=0.05, limit_s=2 * c) - c for f, c in zip(fractions, curve)])
    rms = np.sqrt(np.mean(np.where(np.isfinite(err), err, 1e6) ** 2, axis=0))
    best = int(np.argmin(rms))
    assert F.ravel()[best] == pytest.approx(F0, rel=0.3), (region, F.ravel()[best], R.ravel()[best])
    assert R.ravel()[best] == pytest.approx(R0, rel=0.3), (region, F.ravel()[best], R.ravel()[best])


def test_held_endurance_closed_form_by_hand():
    """The three-compartment equations (Xia & Frey-Law 2008) solved by hand for a target f held exactly: the
    controller feeds C = F f, MF' = F f - R MF, and the resting pool 1 - f - MF is empty when MF = 1 - f.
    Shoulder (F = 0.0182, R = 0.00168 per s) at 90 % MVC: R (1 - f) / (F f) = 0.000168 / 0.01638 = 0.010256,
    t* = -ln(1 - 0.010256) / 0.00168 = 6.137 s. Below f = R / (F + R) = 0.0845 recovery keeps up for ever."""
    from solver.ergonomics import held_endurance_s
    assert held_endurance_s(0.0182, 0.00168, 0.9) == pytest.approx(6.137, abs=1e-3)
    assert held_endurance_s(0.0182, 0.00168, 1.0) == 0.0
    assert np.isinf(held_endurance_s(0.0182, 0.00168, 0.084)) and np.isfinite(held_endurance_s(0.0182, 0.00168, 0.085))
    for F, R, f, words in ((0.0182, 0.0, 0.5, "positive"), (np.nan, 0.001, 0.5, "finite"), (0.0182, 0.00168, 1.2, r"\(0, 1\]"),
                           (0.0182, 0.00168, 0.0, r"\(0, 1\]")):
        with pytest.raises(ErgonomicsError, match=words):
            held_endurance_s(F, R, f)


def test_simulated_task_failure_follows_the_closed_form():
    """The simulation (explicit Euler, L_D = L_R = 10, failure when MA is 1 % short of the target) against the
    closed form for all seven regions at 10-90 % MVC: it fails a little later, never earlier, because MA rises
    to the target in ~0.1 s and then sags before it is 1 % short; the lag is under 3 s + 1 % of the time."""
    from solver.ergonomics import ergonomics_data, held_endurance_s, sustained_endurance_s
    FR = ergonomics_data()["endurance"]["fatigue_FR"]
    F, R = (np.array([FR[r][i] for r in sorted(FR)]) for i in (0, 1))
    for f in np.arange(1, 10) / 10:
        exact = held_endurance_s(F, R, f)
        lag = sustained_endurance_s(F, R, f, dt=0.01, limit_s=8000) - exact
        assert np.all(lag > 0) and np.all(lag < 3.0 + 0.01 * exact), (f, lag)


def test_potvin_duty_cycle_limit():
    # MAE = 1 - (DC - 1/28800)^0.24: DC = 0.5 -> 1 - 0.5^0.24 = 0.1533; full duty -> ~0; one second per shift -> 1
    assert potvin_mae(0.5) == pytest.approx(1 - (0.5 - 1 / 28800) ** 0.24)
    assert potvin_mae(0.5) == pytest.approx(0.1533, abs=1e-4)
    assert potvin_mae(1.0) == pytest.approx(0.0, abs=1e-4) and potvin_mae(1 / 28800) == pytest.approx(1.0)
    with pytest.raises(ErgonomicsError):
        potvin_mae(1.5)


def test_three_compartment_model_conserves_units_and_fatigues_under_load():
    F, R = np.array([0.0182]), np.array([0.00168])                         # shoulder (Frey-Law et al. 2012)
    MA, MR, MF, low = three_compartment(np.full((3000, 1), 0.3), 0.01, F, R)
    assert MA + MR + MF == pytest.approx(1.0)                              # the three compartments sum to 1
    assert MA[0] == pytest.approx(0.3, abs=2e-3)                           # the target is met (30 s at 30 %)
    assert 0 < MF[0] < 0.2 and low[0] < 1.0
    MA2, MR2, MF2, _ = three_compartment(np.zeros((3000, 1)), 0.01, F, R, state=(MA, MR, MF))
    assert MF2[0] < MF[0] and MA2[0] < 1e-6                                # rest recovers
    with pytest.raises(ErgonomicsError):
        three_compartment(np.full((3, 1), -0.1), 0.01, F, R)


def test_assessment_settings_are_validated():
    assert AssessmentSettings.from_dict({"cycles_per_minute": 4}).cycles_per_minute == 4
    for bad, words in (({"cycles_per_minute": 0}, "cycles_per_minute"), ({"neck_score": 9}, "neck_score"),
                       ({"speed": 1}, "unknown field 'speed'"), ({"static": 1}, "static"),
                       ({"shift_hours": 30}, "shift_hours")):
        with pytest.raises(TaskError, match=words):
            AssessmentSettings.from_dict(bad)
    with pytest.raises(TaskError, match=r"40 cycles per minute leave 1\.5 s per cycle, less than the motion takes"):
        AssessmentSettings.from_dict({"cycles_per_minute": 40}, duration=2.0)


# ---- along the paper's motions ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def assessed(model, tmp_path_factory):
    """The 1 kg and 25 kg curls, predicted by the command line (which adds the ergonomics block)."""
    out = {}
    for name in ("biceps_curl_1kg", "biceps_curl_25kg"):
        path = tmp_path_factory.mktemp("erg") / f"{name}.json"
        r = subprocess.run([sys.executable, "-m", "solver", "predict", str(ROOT / "solver" / "examples" / f"{name}.json"),
                            "--quiet", "-o", str(path)], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        out[name] = (path, json.loads(path.read_text()))
    return out


def test_heavy_curl_is_worse_on_every_metric(assessed):
    light, heavy = (assessed[n][1]["ergonomics"] for n in ("biceps_curl_1kg", "biceps_curl_25kg"))
    assert min(heavy["percent_capable_min"]) < min(light["percent_capable_min"])
    assert np.all(np.min(heavy["percent_capable"], axis=1) <= np.min(light["percent_capable"], axis=1) + 1e-9)
    assert heavy["rula"]["max"] > light["rula"]["max"] and heavy["rula"]["max_action_level"] >= 3
    assert np.all(np.array(heavy["rula"]["grand"]) >= np.array(light["rula"]["grand"]))
    assert max(heavy["endurance"]["peak_fraction_mvc"]) > max(light["endurance"]["peak_fraction_mvc"])
    assert min(heavy["fatigue"]["residual_capacity_min"]) < min(light["fatigue"]["residual_capacity_min"])
    assert heavy["l5s1"]["peak_N"] > light["l5s1"]["peak_N"]
    assert np.all(np.array(heavy["l5s1"]["compression_N"]) > np.array(light["l5s1"]["compression_N"]))
    assert light["l5s1"]["band"] == "ok" and light["percent_capable_by_joint"]["elbow"]["band"] == "green"


def test_l5s1_compression_is_the_moment_over_the_muscle_arm_plus_weight(assessed, model):
    _, res = assessed["biceps_curl_1kg"]
    block = res["ergonomics"]["l5s1"]
    tau = np.asarray(res["tau"])[:, res["joint_names"].index("spine1_flexion")]
    # in the first frame the trunk is nearly upright: compression ~ |M|/0.05 + upper-body weight and the load
    upright = (model.moving_mass + 1.0) * 9.81
    assert block["compression_N"][0] == pytest.approx(abs(tau[0]) / 0.05 + upright, rel=0.02)


def test_assess_command_prints_a_report_and_json(assessed):
    path, _ = assessed["biceps_curl_25kg"]
    r = subprocess.run([sys.executable, "-m", "solver", "assess", str(path), "--cycles-per-minute", "6"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "RULA (right side): maximum grand score" in r.stdout and "L5/S1 compression" in r.stdout
    r = subprocess.run([sys.executable, "-m", "solver", "assess", str(path), "--json"], capture_output=True, text=True,
                       cwd=ROOT)
    block = json.loads(r.stdout)
    assert block["settings"]["cycles_per_minute"] == 1.0 and len(block["rula"]["grand"]) == 51
    r = subprocess.run([sys.executable, "-m", "solver", "assess", str(path), "--shift-hours", "-2"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "shift_hours" in r.stderr


def test_posture_angles_are_rula_segment_angles(model):
    """RULA's angles are segment angles: the upper arm against the trunk, the trunk against the vertical."""
    from solver.ergonomics import posture_angles
    idx = {j.name: i for i, j in enumerate(model.joints)}

    def angles(**deg):
        q = np.zeros(model.n_dof)
        for name, v in deg.items():
            q[idx[name]] = math.radians(v)
        return {k: float(v[0]) for k, v in posture_angles(model, q).items()}

    a = angles(shoulder_flexion=90)
    assert a["upper_arm_flexion"] == pytest.approx(90, abs=0.5) and abs(a["upper_arm_abduction"]) < 1
    a = angles(shoulder_flexion=90, spine1_flexion=30)            # leaning forward does not change the arm score
    assert a["upper_arm_flexion"] == pytest.approx(90, abs=0.5) and a["trunk_flexion"] == pytest.approx(30, abs=0.5)
    a = angles(shoulder_abduction=90)
    assert a["upper_arm_abduction"] == pytest.approx(90, abs=0.5) and a["upper_arm_flexion"] == pytest.approx(90, abs=0.5)
    a = angles(shoulder_flexion=-40)
    assert a["upper_arm_flexion"] == pytest.approx(-40, abs=0.5)  # extension: behind the trunk
    a = angles(spine1_lateral_bending=12, spine2_axial_rotation=14)
    assert a["trunk_side_bend"] == pytest.approx(12, abs=0.5) and a["trunk_twist"] == pytest.approx(14)
    assert angles(wrist_flexion=20)["wrist_flexion"] == pytest.approx(20)
    # and the scores they give
    assert rula_upper_arm_score(angles(shoulder_flexion=90)["upper_arm_flexion"]) == 3
    assert rula_trunk_score(angles(spine1_flexion=30)["trunk_flexion"]) == 3


def test_fatigue_over_a_shift_is_the_three_compartment_model_cycle_after_cycle():
    """fatigue_over_shift runs a cycle as one CasADi function: the same numbers as three_compartment's numpy steps
    followed by the exact rest, cycle after cycle, and the same stop at the periodic steady state."""
    from scipy.linalg import expm
    from solver.ergonomics import ergonomics_data, fatigue_over_shift
    data = ergonomics_data()
    e, regions = data["endurance"], ["shoulder", "elbow", "trunk"]
    F = np.array([e["fatigue_FR"][r][0] for r in regions])
    R = np.array([e["fatigue_FR"][r][1] for r in regions])
    times = np.linspace(0.0, 2.0, 51)
    fraction = np.column_stack([0.6 * np.sin(np.pi * times / 2.0) ** 2, 0.3 + 0.0 * times, 1.4 * times / 2.0])
    dt, period = 0.04, 60.0 / 6.0
    t = np.arange(0.0, 2.0, dt)
    work = np.column_stack([np.interp(t, times, np.minimum(fraction[:, j], 1.0)) for j in range(3)])
    rest = [expm(np.array([[-e["LR"] - f, 0, 0], [e["LR"], 0, r], [f, 0, -r]]) * (period - 2.0)) for f, r in zip(F, R)]
    state, lowest, cycles = None, np.ones(3), 0
    for cycles in range(1, int(8 * 3600 / period) + 1):
        MA, MR, MF, low = three_compartment(work, dt, F, R, e["LD"], e["LR"], state)
        lowest = np.minimum(lowest, low)
        x = np.array([M @ np.array([a, b, c]) for M, a, b, c in zip(rest, MA, MR, MF)])
        if state is not None and np.max(np.abs(x[:, 2] - state[2])) < 1e-6:
            break
        state = (x[:, 0], x[:, 1], x[:, 2])
    got = fatigue_over_shift(times, fraction, regions, 6.0, 8.0, data, dt)
    assert got["cycles_simulated"] == cycles and 1 < cycles < got["cycles_in_shift"]
    assert np.allclose(got["residual_capacity_min"], lowest, rtol=0, atol=1e-12)
    assert lowest[2] < lowest[1] < 1.0                         # the heavier load tires more
    with pytest.raises(ErgonomicsError, match="target load"):
        fatigue_over_shift(times, np.where(times[:, None] > 1, np.nan, fraction), regions, 6.0, 8.0, data, dt)


def test_the_rest_between_cycles_is_the_exact_matrix_exponential_without_scipy():
    """rest_transition's closed form is expm(A t) of the three-compartment model at rest (to 1e-13), where the
    recovery rate equals the active units' decay rate too (the exponentials' quotient at its limit) and without
    fatigue; an assessment's shift of fatigue runs without importing scipy.linalg (40-70 ms)."""
    from scipy.linalg import expm
    from solver.ergonomics.endurance import rest_transition
    LR = 0.012
    F = np.array([0.0, 0.0097, 0.02, 0.00912, 0.05])
    R = np.array([0.005, 0.0009, LR + 0.02, 0.00091, 1e-9])
    for t in (0.0, 1.0, 8.0, 600.0):
        got = rest_transition(F, R, LR, t)
        for f, r, M in zip(F, R, got):
            assert np.allclose(M, expm(np.array([[-LR - f, 0, 0], [LR, 0, r], [f, 0, -r]]) * t), rtol=0, atol=1e-13)
        assert np.allclose(got.sum(axis=1), 1.0, rtol=0, atol=1e-14)           # no motor units lost or made
    code = r"""
import sys
import numpy as np
from solver.ergonomics import fatigue_over_shift
t = np.linspace(0.0, 2.0, 51)
fatigue_over_shift(t, np.column_stack([0.3 + 0.0 * t, 0.5 * t]), ["shoulder", "elbow"], 6.0, 8.0)
print("scipy.linalg" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
