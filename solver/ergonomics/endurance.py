# SPDX-License-Identifier: GPL-3.0-or-later
"""Endurance, duty cycle and fatigue: Rohmert's curve (Bernard 2006), the Frey-Law & Avin 2010 power model, the
three-compartment model of Xia & Frey-Law 2008 with Frey-Law, Looft & Heitsman 2012 parameters, and Potvin 2012.
Fractions of maximum voluntary contraction (MVC), times in s unless named otherwise."""
from __future__ import annotations

from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .data import ErgonomicsError, ergonomics_data, fraction_mvc as _fraction

__all__ = ["rohmert_endurance_min", "joint_region", "frey_law_endurance_s", "potvin_mae", "three_compartment",
           "sustained_endurance_s", "held_endurance_s", "endurance_3cc_s", "fatigue_over_shift"]


def rohmert_endurance_min(fraction_mvc: Any) -> np.ndarray:
    """Rohmert's maximum holding time (min): -1.5 + 2.1/f - 0.6/f^2 + 0.1/f^3, published for f in [0.2, 1]
    (Bernard 2006) and extended here to 0.15; unlimited (inf) below 0.15; f > 1 cannot be held (0)."""
    f = _fraction(fraction_mvc)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -1.5 + 2.1 / f - 0.6 / f ** 2 + 0.1 / f ** 3
    return np.where(f < 0.15, np.inf, np.where(f > 1.0, 0.0, t))


def joint_region(name: str, data: dict | None = None) -> str:
    """The Frey-Law region of a joint (trunk, shoulder, elbow, general, ...), from its name's first part."""
    regions = (data or ergonomics_data())["endurance"]["region"]
    key = name.split("_")[0].rstrip("0123456789")
    if key in regions:
        return regions[key]
    if name in (data or ergonomics_data())["endurance"]["power_model"]:
        return name
    raise ErgonomicsError(f"unknown joint or region {name!r}; regions: {', '.join(sorted(set(regions.values())))}")


def frey_law_endurance_s(joint: str, fraction_mvc: Any) -> np.ndarray:
    """Frey-Law & Avin 2010 endurance time (s): b0 f^b1 for the joint's region (a joint name or a region)."""
    data = ergonomics_data()
    b0, b1 = data["endurance"]["power_model"][joint_region(joint, data)]
    f = _fraction(fraction_mvc)
    with np.errstate(divide="ignore"):
        return np.where(f > 0, b0 * np.power(np.where(f > 0, f, 1.0), b1), np.inf)


def potvin_mae(duty_cycle: Any) -> np.ndarray:
    """Potvin 2012 maximum acceptable effort (fraction of MVC) for a duty cycle (fraction of time exerting, in
    [1/28800, 1], 1/28800 being one second of an 8 h shift): 1 - (DC - 1/28800)^0.24."""
    dc = np.asarray(duty_cycle, float)
    if not np.all(np.isfinite(dc)) or np.any(dc < 0) or np.any(dc > 1):
        raise ErgonomicsError("duty cycle must be a fraction in [0, 1]")
    return 1.0 - np.power(np.maximum(dc - 1.0 / 28800.0, 0.0), 0.24)


def _step_3cc(MA: Any, MR: Any, MF: Any, tl: Any, dt: float, F: Any, R: Any, LD: float, LR: float,
              where: Any = np.where, minimum: Any = np.minimum) -> tuple[Any, Any, Any]:
    """One explicit Euler step of Xia & Frey-Law 2008 under target load tl: the controller C moves resting units
    into activity (at rate LD, limited by what rests) until MA meets tl, or relaxes the excess (rate LR). On numpy
    arrays, or on CasADi SX with where=casadi.if_else, minimum=casadi.fmin (_cycle_function)."""
    gap = tl - MA
    C = where(gap > 0, LD * minimum(gap, MR), LR * gap)
    FA, RF = F * MA, R * MF
    return MA + dt * (C - FA), MR + dt * (RF - C), MF + dt * (FA - RF)


def three_compartment(target: np.ndarray, dt: float, F: np.ndarray, R: np.ndarray, LD: float = 10.0,
                      LR: float = 10.0, state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Xia & Frey-Law 2008: integrate active MA, resting MR and fatigued MF motor units (fractions) under target
    loads TL (steps, n) at step dt (s), explicit Euler. Returns MA, MR, MF after the last step and the minimum
    residual capacity MA + MR seen (n,)."""
    TL = _fraction(target, "target load")
    n = TL.shape[1]
    MA, MR, MF = (np.zeros(n), np.ones(n), np.zeros(n)) if state is None else (s.copy() for s in state)
    lowest = MA + MR
    for tl in TL:
        MA, MR, MF = _step_3cc(MA, MR, MF, tl, dt, F, R, LD, LR)
        lowest = np.minimum(lowest, MA + MR)
    return MA, MR, MF, lowest


@lru_cache(maxsize=8)
def _cycle_function(steps: int, n: int, dt: float, LD: float, LR: float) -> ca.Function:
    """One cycle of fatigue_over_shift as one CasADi function: three_compartment over the `steps` steps of the
    motion (the same _step_3cc), then the rest by its exact transition matrices. (MA, MR, MF, TL (n, steps), F, R,
    REST (n, 9): each joint's 3x3 matrix row by row) -> (MA, MR, MF after the rest, lowest MA + MR in the motion).
    On the SX virtual machine a shift's cycles take ~10 ms instead of 0.2 s of numpy calls (docs/performance.md)."""
    MA0, MR0, MF0, F, R = (ca.SX.sym(name, n) for name in ("MA", "MR", "MF", "F", "R"))
    TL, REST = ca.SX.sym("TL", n, steps), ca.SX.sym("REST", n, 9)
    MA, MR, MF = MA0, MR0, MF0
    lowest = MA + MR
    for k in range(steps):
        MA, MR, MF = _step_3cc(MA, MR, MF, TL[:, k], dt, F, R, LD, LR, ca.if_else, ca.fmin)
        lowest = ca.fmin(lowest, MA + MR)
    after = [REST[:, 3 * i] * MA + REST[:, 3 * i + 1] * MR + REST[:, 3 * i + 2] * MF for i in range(3)]
    return ca.Function("cycle_3cc", [MA0, MR0, MF0, TL, F, R, REST], [*after, lowest])


def sustained_endurance_s(F: Any, R: Any, fraction_mvc: float, LD: float = 10.0, LR: float = 10.0,
                          dt: float = 0.01, limit_s: float = 7200.0) -> np.ndarray:
    """Endurance times (s) of one sustained isometric effort (fraction of MVC) by the three-compartment model,
    for each pair of F and R (1/s, arrays of one shape): from rest until the active units fall 1 % below the
    target, the task failure of Frey-Law, Looft & Heitsman 2012; the first second lets MA rise to the target.
    inf where it lasts beyond limit_s."""
    f = float(_fraction(fraction_mvc))
    if not 0 < f <= 1:
        raise ErgonomicsError("fraction_mvc must be in (0, 1] for an endurance time")
    F, R = np.broadcast_arrays(np.asarray(F, float), np.asarray(R, float))
    F, R = F.ravel(), R.ravel()
    MA, MR, MF = np.zeros(F.size), np.ones(F.size), np.zeros(F.size)
    ET = np.full(F.size, np.inf)
    running = np.ones(F.size, bool)
    for k in range(1, int(round(limit_s / dt)) + 1):
        MA, MR, MF = _step_3cc(MA, MR, MF, f, dt, F, R, LD, LR)
        if k * dt > 1.0:
            failed = running & (MA < 0.99 * f)
            if failed.any():
                ET[failed] = k * dt
                running &= ~failed
                if not running.any():
                    break
    return ET


def held_endurance_s(F: Any, R: Any, fraction_mvc: Any) -> np.ndarray:
    """Endurance time (s) of the three-compartment model in closed form, for a target held exactly from t = 0.

    With MA = TL = f held, the controller feeds C = F f, so MF' = F f - R MF from MF(0) = 0 and MR = 1 - f - MF.
    The resting pool runs out when MF = 1 - f: t* = -ln(1 - R (1 - f) / (F f)) / R; inf where R (1 - f) >= F f
    (recovery keeps up: the effort can be held for ever). F, R in 1/s, f a fraction of MVC, broadcast together.
    The simulated task failure (sustained_endurance_s) comes slightly later: MA needs ~0.1 s to rise to the
    target and then sags for a while before it is 1 % short."""
    F, R, f = np.broadcast_arrays(np.asarray(F, float), np.asarray(R, float), _fraction(fraction_mvc))
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(R))) or np.any(F <= 0) or np.any(R <= 0):
        raise ErgonomicsError("F and R must be positive, finite rates (1/s)")
    if np.any((f <= 0) | (f > 1)):
        raise ErgonomicsError("fraction_mvc must be in (0, 1] for an endurance time")
    x = R * (1.0 - f) / (F * f)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(x < 1.0, -np.log1p(-np.minimum(x, 1.0)) / R, np.inf)


def endurance_3cc_s(joint: str, fraction_mvc: float, dt: float = 0.01, limit_s: float = 7200.0) -> float:
    """Endurance time (s) of a sustained isometric effort by the three-compartment model with the F and R of the
    joint's region (a joint name or a region); see sustained_endurance_s. inf if it lasts beyond limit_s."""
    data = ergonomics_data()
    e = data["endurance"]
    F, R = e["fatigue_FR"][joint_region(joint, data)]
    return float(sustained_endurance_s(F, R, fraction_mvc, e["LD"], e["LR"], dt, limit_s)[0])


def rest_transition(F: np.ndarray, R: np.ndarray, LR: float, t: float) -> np.ndarray:
    """exp(A t) for the three-compartment model at rest (no target load), x = (MA, MR, MF), per joint:
    A = [[-(LR + F), 0, 0], [LR, 0, R], [F, 0, -R]] (1/s), t in s; (joints, 3, 3). In closed form: MA decays at
    a = LR + F, MF follows MF' = F MA - R MF, and MA + MR + MF stays (the columns sum to 1). Where R = a the
    exponentials' difference quotient is its limit t e^(-a t); expm1 keeps it exact for R near a. Replaces
    scipy.linalg.expm, whose import cost 40-70 ms of every assessment (docs/performance.md)."""
    F, R = np.asarray(F, float), np.asarray(R, float)
    a = LR + F
    ea, er = np.exp(-a * t), np.exp(-R * t)
    d = R - a
    with np.errstate(divide="ignore", invalid="ignore"):
        # (e^(-a t) - e^(-R t)) / (R - a)
        q = np.where(d != 0.0, -ea * np.expm1(-d * t) / d, t * ea)
    out = np.zeros((F.size, 3, 3))
    out[:, 0, 0] = ea                               # from MA
    out[:, 2, 0] = F * q
    out[:, 1, 0] = 1.0 - ea - F * q
    out[:, 1, 1] = 1.0                              # from MR: resting units stay resting
    out[:, 2, 2] = er                               # from MF: recovery into MR
    out[:, 1, 2] = 1.0 - er
    return out


def fatigue_over_shift(times: np.ndarray, fraction: np.ndarray, regions: list[str], cycles_per_minute: float,
                       shift_hours: float, data: dict | None = None, dt: float = 0.04) -> dict:
    """The motion (fractions of MVC per sample and joint) repeated every 60 / cycles_per_minute s over the shift,
    through the three-compartment model. Stops early once a cycle no longer changes the state (steady state)."""
    data = data or ergonomics_data()
    e = data["endurance"]
    F = np.array([e["fatigue_FR"][r][0] for r in regions])
    R = np.array([e["fatigue_FR"][r][1] for r in regions])
    period = 60.0 / cycles_per_minute
    duration = float(times[-1] - times[0])
    if period < duration:
        raise ErgonomicsError(f"{cycles_per_minute:g} cycles per minute leave less time per cycle than the motion "
                              f"takes ({duration:g} s)")
    t_motion = np.arange(0.0, duration, dt)
    work = _fraction(np.column_stack([np.interp(t_motion, times - times[0], np.minimum(fraction[:, j], 1.0))
                                      for j in range(fraction.shape[1])]), "target load")
    # the rest of each cycle (no target load) is linear: x' = A x with x = (MA, MR, MF), solved exactly
    LR = e["LR"]
    rest = rest_transition(F, R, float(LR), period - duration)
    cycles = max(1, int(shift_hours * 3600.0 / period))
    n = fraction.shape[1]
    cycle = _cycle_function(len(t_motion), n, dt, float(e["LD"]), float(LR))
    args = [ca.DM(work.T), ca.DM(F), ca.DM(R), ca.DM(rest.reshape(len(F), 9))]
    state, lowest, previous = [ca.DM(np.zeros(n)), ca.DM(np.ones(n)), ca.DM(np.zeros(n))], np.ones(n), None
    done = 0
    for done in range(1, cycles + 1):
        *state, low = cycle(*state, *args)
        lowest = np.minimum(lowest, np.array(low).ravel())
        MF = np.array(state[2]).ravel()
        if previous is not None and np.max(np.abs(MF - previous)) < 1e-6:     # periodic steady state
            break
        previous = MF
    return {"residual_capacity_min": lowest, "cycles_simulated": done, "cycles_in_shift": cycles,
            "duty_cycle": duration / period}

