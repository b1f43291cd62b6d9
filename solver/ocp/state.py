# SPDX-License-Identifier: GPL-3.0-or-later
"""The solver's final state, kept with a result for warm re-solves after a design change: per grid (the full
output grid and the coarse grid), the NLP's spec, the model layout it was built for, the primal point x and
IPOPT's multipliers lam_x (bounds) and lam_g (constraint rows). Written into a result file as the optional
"solver_state" block (docs/formats.md), so that `--warm-start FILE` gets it too.

resampled() carries a state onto the same problem on another grid (a preview on the coarse grid from a full
solve, or back): the per-sample blocks are interpolated in time, their multipliers scaled by the trapezoid
weights (every per-sample row enters the Lagrangian with its sample's weight).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..energy import trapezoid_weights
from .spec import ProblemSpec

__all__ = ["PhaseState", "SolverState", "resampled", "block_sizes"]


@dataclass(frozen=True)
class PhaseState:
    """One grid's end state: x, lam_x (len nx) and lam_g (len ng) of the NLP of `spec` on layout `layout`."""

    spec: ProblemSpec
    layout: str
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray

    def to_dict(self) -> dict:
        return {"spec": self.spec.to_dict(), "layout": self.layout, "x": self.x.tolist(),
                "lam_x": self.lam_x.tolist(), "lam_g": self.lam_g.tolist()}

    @classmethod
    def from_dict(cls, d: dict, n_dof: int) -> PhaseState:
        """From to_dict()'s form, its sizes checked against the spec; raises ValueError on a malformed one."""
        try:
            spec = ProblemSpec.from_dict(d["spec"])
            x, lam_x, lam_g = (np.asarray(d[k], float).ravel() for k in ("x", "lam_x", "lam_g"))
            layout = str(d["layout"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"solver_state: {e}") from None
        nx, ng = block_sizes(spec, n_dof)[-2:]
        if x.size != nx or lam_x.size != nx or lam_g.size != ng:
            raise ValueError(f"solver_state: x, lam_x, lam_g have {x.size}, {lam_x.size}, {lam_g.size} entries; "
                             f"the problem has {nx} variables and {ng} constraint rows")
        if not (np.isfinite(x).all() and np.isfinite(lam_x).all() and np.isfinite(lam_g).all()):
            raise ValueError("solver_state: x, lam_x and lam_g must be finite")
        return cls(spec, layout, x, lam_x, lam_g)


@dataclass(frozen=True)
class SolverState:
    """The end state of the full-grid solve and, where there was one, of the coarse grid."""

    full: PhaseState
    coarse: PhaseState | None = None

    def to_dict(self) -> dict:
        return {"full": self.full.to_dict(), "coarse": self.coarse.to_dict() if self.coarse is not None else None}

    @classmethod
    def from_dict(cls, d: dict, n_dof: int) -> SolverState:
        if not isinstance(d, dict) or not isinstance(d.get("full"), dict):
            raise ValueError("solver_state: expected an object with a 'full' state")
        coarse = d.get("coarse")
        return cls(PhaseState.from_dict(d["full"], n_dof),
                   PhaseState.from_dict(coarse, n_dof) if isinstance(coarse, dict) else None)


def block_sizes(spec: ProblemSpec, n: int) -> tuple[int, int, int, int, int, int]:
    """(nP, ny, m, n_rest, nx, ng) of the NLP of `spec` for n joints (ocp/nlp.py's layout of x and g)."""
    metab = spec.objective == "metabolic"
    nP, ny, m = n * spec.n_control, (4 * n if metab else 0), (2 * n if metab else n)
    n_rest = 2 * n if spec.rest else 0
    N, nt = spec.n_samples, len(spec.target_times)
    return nP, ny, m, n_rest, nP + ny * N, m * N + nt + n * N + n_rest


def resampled(state: PhaseState, n_samples: int, n: int) -> PhaseState:
    """`state` carried onto the same problem with `n_samples` output samples."""
    spec = state.spec
    if n_samples == spec.n_samples:
        return state
    nP, ny, m, n_rest, _, _ = block_sizes(spec, n)
    N, nt = spec.n_samples, len(spec.target_times)
    t0, t1 = np.linspace(0.0, spec.duration, N), np.linspace(0.0, spec.duration, n_samples)
    w0, w1 = trapezoid_weights(t0), trapezoid_weights(t1)

    def blocks(v: np.ndarray, k: int, scale: bool) -> np.ndarray:
        V = v.reshape(N, k) / (w0[:, None] if scale else 1.0)
        out = np.column_stack([np.interp(t1, t0, V[:, j]) for j in range(k)]) if k else np.zeros((n_samples, 0))
        return (out * (w1[:, None] if scale else 1.0)).ravel()

    x = np.r_[state.x[:nP], blocks(state.x[nP:], ny, False)]
    lam_x = np.r_[state.lam_x[:nP], blocks(state.lam_x[nP:], ny, True)]
    g = state.lam_g
    rows, targets = g[:m * N], g[m * N:m * N + nt]
    limits, rest = g[m * N + nt:m * N + nt + n * N], g[m * N + nt + n * N:]
    lam_g = np.r_[blocks(rows, m, True), targets, blocks(limits, n, True), rest]
    return PhaseState(spec.but(n_samples=n_samples), state.layout, x, lam_x, lam_g)
