# SPDX-License-Identifier: GPL-3.0-or-later
"""Metabolic energy in joint space (paper eq. 30-36), in W and J.

    rate = sum_i |tau_i qd_i|  +  sum_i h_m,i |tau_i|  +  B,        B = 0.685 W + 29.8

h_m,i = heat_scale / tau_max,i with tau_max taken in the direction of the torque (docs/model.md), i.e. the
maintenance heat is proportional to the fraction of maximum voluntary torque. Shortening heat is neglected, as in
the paper (docs/energy.md). The optimiser (ocp/nlp.py) prices the same coefficients, heat_coefficients(model).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .model import Model

__all__ = ["heat_coefficients", "basal_rate", "trapezoid_weights", "Metabolic", "metabolic"]


def heat_coefficients(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """h_m (W per N m) for positive and for negative torques (paper eq. 32), each (n,)."""
    return model.heat_scale / model.torque_pos, model.heat_scale / model.torque_neg


def basal_rate(model: Model) -> float:
    """Basal metabolic rate B = 0.685 W + 29.8 (W, with W the body mass in kg; paper eq. 34)."""
    return 0.685 * model.body_mass + 29.8


def trapezoid_weights(times: np.ndarray) -> np.ndarray:
    """Weights w with sum(w * f) the trapezoidal integral of samples f over `times` (s)."""
    t = np.asarray(times, float)
    w = np.zeros_like(t)
    dt = np.diff(t)
    w[:-1] += dt / 2
    w[1:] += dt / 2
    return w


@dataclass(frozen=True)
class Metabolic:
    """Metabolic rates per sample (W) and totals over the motion (J). Per-joint arrays are (samples, n)."""

    times: np.ndarray
    power_joint: np.ndarray
    heat_joint: np.ndarray
    basal: np.ndarray

    @property
    def power(self) -> np.ndarray:
        return self.power_joint.sum(axis=1)

    @property
    def heat(self) -> np.ndarray:
        return self.heat_joint.sum(axis=1)

    @property
    def rate(self) -> np.ndarray:
        return self.power + self.heat + self.basal

    def _integral(self, f: np.ndarray) -> Any:
        return np.tensordot(trapezoid_weights(self.times), f, axes=(0, 0))

    @property
    def power_J(self) -> float:
        return float(self._integral(self.power))

    @property
    def heat_J(self) -> float:
        return float(self._integral(self.heat))

    @property
    def basal_J(self) -> float:
        return float(self._integral(self.basal))

    @property
    def total_J(self) -> float:
        return float(self._integral(self.rate))

    @property
    def power_joint_J(self) -> np.ndarray:
        return self._integral(self.power_joint)

    @property
    def heat_joint_J(self) -> np.ndarray:
        return self._integral(self.heat_joint)


def metabolic(model: Model, times: Any, tau: Any, qd: Any) -> Metabolic:
    """Metabolic rates along a motion sampled at `times` (s), with tau (N m) and qd (rad/s) of shape (samples, n)."""
    tau, qd = np.asarray(tau, float), np.asarray(qd, float)
    times = np.asarray(times, float)
    power = np.abs(tau * qd)
    heat = model.heat_scale * np.abs(tau) / model.torque_limit(tau)      # h_m |tau| with h_m = scale / limit
    return Metabolic(times=times, power_joint=power, heat_joint=heat, basal=np.full(len(times), basal_rate(model)))
