# SPDX-License-Identifier: GPL-3.0-or-later
"""ProblemSpec: everything that shapes one NLP's graph (no CasADi here, so result files can carry it)."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["ProblemSpec"]


@dataclass(frozen=True)
class ProblemSpec:
    """Everything that shapes the NLP graph; values (targets, loads, tolerances, bounds) are inputs."""

    n_control: int
    duration: float                 # s
    n_samples: int
    target_times: tuple[float, ...]  # s
    structure: tuple[tuple[int, str], ...]
    objective: str
    rest: bool
    hessian: str
    max_iterations: int
    # "" a cold solve; "far": a cold solve from a start far beyond the torque limits (a larger first barrier);
    # "polish": from a previous optimum's control points, a tiny barrier keeps IPOPT close to it;
    # "duals": from a previous solve's primal and dual state (warm_start_init_point), after a design change;
    # "duals_far": the same with a larger first barrier, where the old motion is well beyond the new torque limits;
    # "preview": the same for a warm re-solve's coarse preview, with an adaptive barrier (which picks its first
    # barrier itself, so a far start needs no other);
    # "draft", "draft_far": "duals" and "duals_far" stopped at a small positive barrier (a full-grid draft, handed
    # over as a second preview); "refine": the full grid from a draft's state, on to the optimum; "from_coarse":
    # the full grid from a coarse preview's state, resampled (the second way of a re-solve's race)
    warm: str = ""
    # the grid's solution only starts another grid (a cold solve's coarse grid): solved to IPOPT's tight tolerance,
    # so that the next grid starts where it always did; every other grid's solution is a result (nlp.TOL)
    start_only: bool = False

    def but(self, **changes: Any) -> ProblemSpec:
        """This spec with some fields changed."""
        return ProblemSpec(**{**asdict(self), **changes})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["target_times"] = list(self.target_times)
        d["structure"] = [list(s) for s in self.structure]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ProblemSpec:
        """From to_dict()'s form; raises ValueError (or TypeError, KeyError) on a malformed one."""
        spec = cls(n_control=int(d["n_control"]), duration=float(d["duration"]), n_samples=int(d["n_samples"]),
                   target_times=tuple(float(t) for t in d["target_times"]),
                   structure=tuple((int(link), str(frame)) for link, frame in d["structure"]),
                   objective=str(d["objective"]), rest=bool(d["rest"]), hessian=str(d["hessian"]),
                   max_iterations=int(d["max_iterations"]), warm=str(d.get("warm", "")),
                   start_only=bool(d.get("start_only", False)))
        if spec.n_samples < 2 or spec.n_control < 4 or not spec.duration > 0:
            raise ValueError("a problem needs at least 2 samples, 4 control points and a positive duration")
        return spec
