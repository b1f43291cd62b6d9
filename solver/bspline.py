# SPDX-License-Identifier: GPL-3.0-or-later
"""Clamped B-spline joint profiles (paper §6): q(t) = B(t) P, so q, qdot and qddot are linear in P.

Times in s. A profile of `n` control points over [0, duration] has degree 3 by default and uniform interior
knots. The basis matrices are constants, so the optimiser sees linear maps from control points to samples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BSpline"]


def _basis(knots: np.ndarray, degree: int, t: np.ndarray) -> np.ndarray:
    """Cox-de Boor values of the len(knots)-degree-1 basis functions at times t: (len(t), n)."""
    n = len(knots) - degree - 1
    t = np.asarray(t, float)
    # degree 0: indicator of the knot span; the last non-empty span is closed on the right
    B = np.zeros((len(t), len(knots) - 1))
    last = np.nonzero(knots[1:] > knots[:-1])[0][-1]
    for j in range(len(knots) - 1):
        if knots[j + 1] > knots[j]:
            upper = (t <= knots[j + 1]) if j == last else (t < knots[j + 1])
            B[:, j] = (t >= knots[j]) & upper
    for p in range(1, degree + 1):
        nb = len(knots) - p - 1
        new = np.zeros((len(t), nb))
        for j in range(nb):
            d0 = knots[j + p] - knots[j]
            d1 = knots[j + p + 1] - knots[j + 1]
            if d0 > 0:
                new[:, j] += (t - knots[j]) / d0 * B[:, j]
            if d1 > 0:
                new[:, j] += (knots[j + p + 1] - t) / d1 * B[:, j + 1]
        B = new
    return B[:, :n]


@dataclass(frozen=True)
class BSpline:
    """A clamped B-spline space on [0, duration] with `n_control` control points of the given degree."""

    duration: float
    n_control: int
    degree: int = 3

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"B-spline duration must be positive (s), got {self.duration}")
        if self.n_control < self.degree + 1:
            raise ValueError(f"a degree-{self.degree} B-spline needs at least {self.degree + 1} control points, "
                             f"got {self.n_control}")

    @property
    def knots(self) -> np.ndarray:
        inner = np.linspace(0.0, self.duration, self.n_control - self.degree + 1)
        return np.r_[np.zeros(self.degree), inner, np.full(self.degree, self.duration)]

    def basis(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Matrix (len(t), n_control) mapping control points to the `derivative`-th time derivative at t."""
        t = np.atleast_1d(np.asarray(t, float))
        if np.any(t < -1e-12) or np.any(t > self.duration + 1e-12):
            raise ValueError(f"B-spline times must lie in [0, {self.duration}] s")
        t = np.clip(t, 0.0, self.duration)
        knots, p = self.knots, self.degree
        D = np.eye(self.n_control)
        for r in range(derivative):
            # the derivative of a degree-(p-r) spline is a degree-(p-r-1) spline on the inner knots
            k = knots[r:len(knots) - r]
            q = p - r
            m = self.n_control - r
            step = np.zeros((m - 1, m))
            for i in range(m - 1):
                span = k[i + q + 1] - k[i + 1]
                if span > 0:
                    step[i, i], step[i, i + 1] = -q / span, q / span
            D = step @ D
        if derivative > p:
            return np.zeros((len(t), self.n_control))
        k = knots[derivative:len(knots) - derivative]
        return _basis(k, p - derivative, t) @ D

    def fit(self, t: np.ndarray, values: np.ndarray, rest: bool = False, exact_t: np.ndarray | None = None,
            exact_values: np.ndarray | None = None) -> np.ndarray:
        """Least-squares control points (n_control, columns) of samples `values` (len(t), columns) at t.

        rest=True ties the first two and the last two control points, so the profile starts and ends at rest.
        exact_t / exact_values: times and values (len, columns) the profile must pass through exactly.
        """
        B = self.basis(t)
        values = np.asarray(values, float)
        n = self.n_control
        T = np.eye(n)
        if rest:                                 # P = T R with P0 = P1 and P(n-2) = P(n-1)
            T = np.zeros((n, n - 2))
            T[0, 0] = T[1, 0] = 1.0
            for i in range(2, n - 2):
                T[i, i - 1] = 1.0
            T[n - 2, n - 3] = T[n - 1, n - 3] = 1.0
        A = B @ T
        if exact_t is None or len(exact_t) == 0:
            return T @ np.linalg.lstsq(A, values, rcond=None)[0]
        C = self.basis(np.asarray(exact_t, float)) @ T
        m = C.shape[0]
        kkt = np.block([[A.T @ A, C.T], [C, np.zeros((m, m))]])
        rhs = np.vstack([A.T @ values, np.asarray(exact_values, float)])
        return T @ np.linalg.lstsq(kkt, rhs, rcond=None)[0][:T.shape[1]]

    def fit_error(self, t: np.ndarray, values: np.ndarray, rest: bool = False) -> float:
        """The largest distance over the samples between `values` (len(t), columns) and their least-squares fit in
        this space (fit(t, values, rest)), in the values' unit: how closely profiles of this many control points
        can follow them."""
        values = np.asarray(values, float)
        return float(np.max(np.linalg.norm(self.basis(t) @ self.fit(t, values, rest=rest) - values, axis=1)))
