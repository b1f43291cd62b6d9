# SPDX-License-Identifier: GPL-3.0-or-later
"""The prediction's NLP for IPOPT: B-spline control points and split variables, exact derivatives assembled from
per-sample kernels (kernels.py) through constant sparse maps.

Decision vector x = [vec(P); Y], P the control points (n_control x n, column-major: joint j's control points
contiguous) and Y the split variables stacked per sample. For the metabolic objective each sample has
y = [t+, t-, p+, p-] (4n, all >= 0) with the rows  tau(w) - (t+ - t-) = 0  and  (t+ - t-) qd - (p+ - p-) = 0: an
exact split of |tau| and |tau qd| (the objective prices every part positively, so at the optimum one of each pair
is zero), under which the energy (paper eq. 36) is linear and the torque limits are the bounds t+ <= tau_pos,
t- <= tau_neg. The effort objective has no y; its rows are tau(w) itself, bounded by the torque limits.

Constraint rows g, in order: the per-sample rows (m per sample), the hand targets (d <= 1, d the squared distance
to the target's point, or to its segment for a free-pace path's sample, over the squared tolerance), the joint
limits at every sample, the rest ties (P0 = P1, P(n-2) = P(n-1)).

The parameters p are the loads, the hand targets, the body (the model's numbers, params.values) and the heat
coefficients h+, h- (W per N m, from the body's torque limits), so one NLP serves every body of a layout. An NLP
holds no Model and no per-solve state: solves in several threads at once each use their own IPOPT instance (a
SolverPool) and report to their own handler (a thread-local), so built NLPs are shared through solver/cache.py.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..bind import Targets
from ..bspline import BSpline
from ..cache import SolverPool, cached
from ..dynamics import LOAD_PARAMS
from ..energy import heat_coefficients, trapezoid_weights
from ..model import Model
from ..params import layout, values
from . import linsol
from .kernels import SUPPORT, TARGET_PARAMS, on_own_variables, sample_kernels
from .spec import ProblemSpec

__all__ = ["ProblemSpec", "NLP", "nlp_for", "CP_MARGIN", "THREADS", "WARM_MU"]

CP_MARGIN = 0.5         # rad: control points may lie this far outside the joint limits (samples may not)
MU = 0.01               # IPOPT's first barrier for a cold solve
FAR_MU = 0.1            # ... from a start far beyond the torque limits: a cold start whose loads are beyond the
                        # body's static strength, a warm one overloaded by more than predictor.FAR_OVERLOAD
# the barrier a warm start from a previous solve's state begins with: "duals" after a change that leaves the old
# motion near feasible (a moved target: the grip is corrected first), "duals_far" where the old motion is well
# beyond the torque limits under the new loads; a warm re-solve's coarse preview ("preview") picks its own (its
# adaptive barrier, below); docs/performance.md
#
# A warm re-solve with a preview (Live mode) also hands over a full-grid draft: the same solve as "duals" (or
# "duals_far") stopped at the barrier problem of DRAFT_MU (IPOPT's mu_target), which the light tasks reach in
# 11-16 iterations instead of 19-63, with energies 0.01-0.12 % above the optimum's. The motion then goes on from the
# draft's whole end state ("refine", its split variables off their bounds) at the barrier REFINE_MU, with tiny
# pushes; the draft and the refinement together take about the iterations of one "duals" solve (docs/performance.md)
#
# "from_coarse": the full grid from a coarse grid's end state (state.resampled: its multipliers interpolated in
# time and scaled by the samples' weights) at a cold solve's first barrier: the second way of a re-solve's race
# (predictor._Race), from the preview. The 500 N pull's end +5 cm and load +20 % took 53 and 49 iterations that way
# against 60 and 80 from the preview's control points alone, to the same optima; as the start of a cold solve's full
# grid it lost on other tasks (docs/performance.md), where the race keeps the draft's way
DRAFT = {"draft", "draft_far"}
DRAFT_MU = 1e-3
REFINE_MU = 1e-4
REFINE_PUSH = 1e-8
WARM_MU = {"duals": 1e-3, "duals_far": FAR_MU, "preview": 1e-3,
           "draft": 1e-3, "draft_far": FAR_MU, "refine": REFINE_MU, "from_coarse": MU}
# the preview lets IPOPT adapt its barrier each iteration (mu_strategy adaptive): previews of the paper's examples
# 0.28-1.42 s against 0.33-1.53 s in the same run, up to 3x faster on the heavy tasks' moved targets. The full
# grid keeps the monotone barrier, which the same benchmark found better there (docs/performance.md). The adaptive
# barrier never falls back to IPOPT's monotone mode (adaptive_mu_globalization never-monotone-mode; IPOPT's filter
# line search still globalises): over 36 changes to the paper's examples 1877 coarse iterations against 2265, the
# heavy tasks' medians per example 41 and 59 against 50 and 65, the same previews or others within 2 % (7 %
# lower in one); the full grid's warm solves gained less and lost on light tasks (docs/performance.md)
# (IPOPT reads mu_init for the monotone barrier only: the adaptive oracle picks the preview's first barrier itself,
# so its WARM_MU entry does nothing, and a far preview is the same problem: a "preview_far" with mu_init FAR_MU
# gave every count of the near one, 2026-12-25, docs/performance.md)
ADAPTIVE = {"preview"}
# The adaptive barrier is kept at or above PREVIEW_MU_MIN (IPOPT's mu_min, 1e-11 by default): the adaptive oracle drove
# the heavy previews' barrier down to 1e-9-1e-10 mid-solve, pinning the split variables to their bounds, whose
# fraction to the boundary then cut the next steps (alpha_pr 0.01-0.3) while the barrier climbed back. The preview
# stops at TOL 1e-4, which a barrier of 1e-5 still reaches. Over eight changes to each paper example (2026-12-25,
# the fourth stop) 1001 -> 796 coarse iterations on the heavy tasks, 351 -> 314 on the light ones; the paper's three
# changes to the 500 N pull 35 / 118 / 122 -> 34 / 92 / 71, to the 25 kg curl 92 / 44 / 168 -> 36 / 45 / 52; the same
# previews (within 0.05 % on 53 of 64 changes) or other local optima of the coarse grid (up to 4 % off); the motions
# the same, or within 0.01 J where the race's way from the preview gives them (docs/performance.md)
PREVIEW_MU_MIN = 1e-5
PARALLEL_TARGETS = 8    # hand targets from which their kernels run on all cores (a path: one per sample)
# IPOPT's tolerance on its scaled optimality error for a grid whose solution is a result (feasibility stays at
# constr_viol_tol 1e-6). At 1e-4 instead of 1e-6 the solve ends with its barrier stage at mu ~ 3e-5, where the error
# is ~3e-5, instead of one more stage at mu ~ 2e-7 that takes 10-20 iterations for the last 0.01 J. A cold solve's
# coarse grid (spec.start_only) keeps 1e-6, so the full grid starts where it did and follows the same iterates up
# to that last stage: the same optima, to 0.013 J (docs/performance.md)
TOL = 1e-4
# The warm solves, whose structured linear solver convexifies on the control points (kkt.c): where the reduced
# Hessian is not positive definite there, the library regularises the control points' diagonal in its small dense
# part itself, where IPOPT would factorise the whole matrix again (after first trying none, every iteration): these
# solves made 2.1 factorisations an iteration, 40 % of their time. By the solves' `warm` (spec.py). Over nine
# changes to each paper example their motions came a median 0.76-0.87x as soon, to the same energies. The cold grids
# keep IPOPT's perturbation (convexified, the paper's examples reached their optima in fewer iterations, but the
# family's heavy tasks other optima: up to 12 % above), and so do the refinement (barrier 1e-4, pushes 1e-8) and
# the polish: near their optimum the 1 kg curl's refinements took 65-74 iterations against 16-23
# (docs/performance.md)
CONVEXIFY = frozenset({"preview", "draft", "draft_far", "duals", "duals_far", "from_coarse"})


def _threads() -> int:
    """Threads for the per-sample kernels in the VM: SANTOS_THREADS if set (a sweep's workers set 1: one case per
    core), else the cores this process may use, at most 4."""
    raw = os.environ.get("SANTOS_THREADS", "").strip()
    if raw:
        if not raw.isdigit() or int(raw) < 1:
            raise ValueError(f"SANTOS_THREADS must be a positive whole number, got {raw!r}")
        return int(raw)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(4, cores))


THREADS = _threads()

# (iteration, objective, infeasibility()) -> False to stop; set per solve, per thread. The infeasibility (the
# largest bound or constraint violation) is computed only when called, during the report's call.
Report = Callable[[int, float, Callable[[], float]], bool]


def nlp_for(model: Model, spec: ProblemSpec) -> NLP:
    """The NLP of `spec` for `model`'s layout, built once per layout, spec, set of compiled kernels and linear
    solver (every body of the family shares it; once a background compile lands, the next call builds it anew on
    the compiled C)."""
    found = sample_kernels(model, spec.structure, spec.objective).compiled()
    kkt = linsol.structured()
    return cached(layout(model).key, ("nlp", spec, tuple(sorted(found)), kkt.path if kkt else None),
                  lambda: NLP(model, spec, found, kkt))


def _sparse(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]) -> ca.DM:
    """A sparse CasADi DM with vals at (rows, cols), repeated entries summed and zeros dropped (what scipy's
    csc_matrix made before: the same sparsity and values, without scipy.sparse's 45-50 ms import)."""
    rows, cols = np.asarray(rows, np.int64).ravel(), np.asarray(cols, np.int64).ravel()
    if rows.size == 0:
        return ca.DM(ca.Sparsity(shape[0], shape[1]))
    vals = np.broadcast_to(np.asarray(vals, float), rows.shape)
    key = cols * shape[0] + rows                                        # column-major: CSC order
    order = np.argsort(key, kind="stable")
    key, vals = key[order], vals[order]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    key, vals = key[start], np.add.reduceat(vals, start)
    keep = vals != 0.0
    key, vals = key[keep], vals[keep]
    colind = np.searchsorted(key // shape[0], np.arange(shape[1] + 1))
    return ca.DM(ca.Sparsity(shape[0], shape[1], colind.tolist(), (key % shape[0]).tolist()), vals.tolist())


def _support(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the first of each time's SUPPORT control points, the basis on them side by side (rows, SUPPORT * times))
    from B (rows, times, control points): the spline's basis (and derivatives) at the times."""
    used = np.abs(B).max(axis=0) > 0.0                                              # (times, control points)
    ncp = B.shape[2]
    first = np.clip(np.argmax(used, axis=1), 0, ncp - SUPPORT)
    cps = np.arange(ncp)[None, :]
    if np.any(used & ((cps < first[:, None]) | (cps >= first[:, None] + SUPPORT))):
        raise AssertionError(f"a time's spline basis spans more than {SUPPORT} control points")
    return first, np.concatenate([B[:, j, f:f + SUPPORT] for j, f in enumerate(first)], axis=1)


def _blockdiag(M: ca.MX, width: int) -> ca.MX:
    """Block diagonal of the horizontally stacked equal-width blocks of M: M's own nonzeros, in the same order
    (column by column), under the block-diagonal pattern, so nothing is copied (a diagcat of M's horzsplit copied
    them twice per evaluation)."""
    return ca.sparsity_cast(M, ca.diagcat(*ca.horzsplit(M.sparsity(), width)))


def _through(parts: list[tuple[ca.MX | ca.DM, ca.DM]]) -> ca.MX:
    """vertcat(*[block @ map for block, map in parts]) as one product: the block-diagonal matrix of the blocks (its
    nonzeros are the blocks' own, one block after another) times the maps stacked. Each entry sums the same products
    in the same order as the block's own product would. CasADi's MX vertcat of sparse matrices transposes every
    part, sets them side by side and transposes the result: with the node rows' 98 000 nonzeros that took a third of
    the full grid's Jacobian evaluation (docs/performance.md)."""
    left = ca.sparsity_cast(ca.vertcat(*[block.nz[:] for block, _ in parts]),
                            ca.diagcat(*[block.sparsity() for block, _ in parts]))
    return left @ ca.vertcat(*[m for _, m in parts])


class _SolveState:
    """One solve's progress: its report function and IPOPT iteration count."""

    def __init__(self, report: Callable[[int, float, Callable[[], tuple[np.ndarray, np.ndarray]]], bool] | None
                 ) -> None:
        """report: (iteration, objective, iterate() -> (x, g), valid during the call) -> False to stop."""
        self.report, self.iteration, self.stopped = report, 0, False


_active = threading.local()          # .state: the _SolveState of the solve running in this thread


class NLP:
    """One NLP structure (ProblemSpec) for one model's numbers: kernels, derivative functions, the IPOPT solver."""

    def __init__(self, model: Model, spec: ProblemSpec, compiled: dict[str, ca.Function] | None = None,
                 kkt: linsol.Structured | None = None) -> None:
        self.spec = spec
        self.kkt = kkt                                      # IPOPT's structured linear solver, else MUMPS
        self.linear_solver = "structured" if kkt is not None else "mumps"
        self.convexify = spec.warm in CONVEXIFY              # the structured solver corrects the inertia itself
        n, N, ncp = model.n_dof, spec.n_samples, spec.n_control
        self.metabolic = spec.objective == "metabolic"
        self.spline = BSpline(spec.duration, ncp)
        self.times = np.linspace(0.0, spec.duration, N)
        self.weights = trapezoid_weights(self.times)
        self.n, self.N, self.ncp = n, N, ncp
        self.nt, self.nl = len(spec.target_times), len(spec.structure)
        self.ny = 4 * n if self.metabolic else 0            # split variables per sample
        self.m = 2 * n if self.metabolic else n             # per-sample constraint rows
        self.nP = n * ncp
        self.nx = self.nP + self.ny * N
        self.n_body = layout(model).size
        self.n_params = LOAD_PARAMS * self.nl + TARGET_PARAMS * self.nt + self.n_body + 2 * n
        self.kernels = sample_kernels(model, spec.structure, spec.objective)
        self.compiled = tuple(sorted(compiled or {}))        # the kernels running as compiled C (ocp/compiled.py)
        self._found = dict(compiled or {})
        self.nw = self.kernels.node_val.size1_in(0)
        self._linear_maps()
        self._functions()
        self.solvers = SolverPool(lambda: self._make_solver(self.kkt))
        self._mumps: SolverPool | None = None          # MUMPS instances, where the structured solver failed a solve
        self._mumps_lock = threading.Lock()

    def _make_solver(self, kkt: linsol.Structured | None = None) -> tuple[ca.Function, _IterationCallback]:
        """An IPOPT instance with its own iteration callback (both kept alive together), on the structured linear
        solver `kkt` or on MUMPS."""
        callback = _IterationCallback(self.nx, self.g_fun.size1_out(0), self.n_params)
        opts = self._options(callback)
        if kkt is not None:
            opts["ipopt"].update(kkt.ipopt_options(convexify=self.convexify))
        solver = ca.nlpsol("santos", "ipopt", {"x": self._X, "p": self._p, "f": self._f, "g": self._g}, opts)
        return solver, callback

    def _mumps_pool(self) -> SolverPool:
        with self._mumps_lock:
            if self._mumps is None:
                self._mumps = SolverPool(self._make_solver)
            return self._mumps

    # ---- construction ----------------------------------------------------------------------------------
    def _linear_maps(self) -> None:
        """Constant sparse maps from x: every sample's w (sample_map), q at every sample (q_map), q at the target
        times (target_q_map), the rest ties (rest_map). Built as coordinate lists (the spline basis has local
        support; explicit zeros dropped)."""
        n, N, ncp, ny, nx, spec = self.n, self.N, self.ncp, self.ny, self.nx, self.spec
        B = np.stack([self.spline.basis(self.times, k) for k in range(3)])          # (3, N, ncp)
        nw = 3 * n + ny

        def spline_rows(basis: np.ndarray, row_of: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """(rows, cols, values) of q_j(sample) = sum_c basis[sample, c] P[c, j]; row_of[sample, j]."""
            S, J, C = np.meshgrid(np.arange(basis.shape[0]), np.arange(n), np.arange(ncp), indexing="ij")
            v = basis[S, C]
            keep = v != 0.0
            return row_of[S, J][keep], (J * ncp + C)[keep], v[keep]

        parts = [spline_rows(B[k], np.arange(N)[:, None] * nw + k * n + np.arange(n)[None, :]) for k in range(3)]
        if ny:
            r = np.arange(N)[:, None] * nw + 3 * n + np.arange(ny)[None, :]
            c = self.nP + np.arange(N)[:, None] * ny + np.arange(ny)[None, :]
            parts.append((r.ravel(), c.ravel(), np.ones(N * ny)))
        rows, cols, vals = (np.concatenate(z) for z in zip(*parts))
        self.sample_map = _sparse(rows, cols, vals, (nw * N, nx))                    # all w stacked
        # each sample's SUPPORT control points (the first of them) and the basis on them (node_hess)
        self.first_cp, self.sample_basis = _support(B)
        qr, qc, qv = spline_rows(B[0], np.arange(N)[:, None] * n + np.arange(n)[None, :])
        self.q_map = _sparse(qr, qc, qv, (n * N, nx))                               # q at every sample
        if self.nt:
            Bt = self.spline.basis(np.asarray(spec.target_times), 0)
            tr, tc, tv = spline_rows(Bt, np.arange(self.nt)[:, None] * n + np.arange(n)[None, :])
            self.target_q_map = _sparse(tr, tc, tv, (n * self.nt, nx))
        else:
            self.target_q_map = ca.DM(0, nx)
        # the rest ties: P[1] - P[0] and P[-1] - P[-2] of every joint, a row each
        ties = [(j * ncp + a, j * ncp + b) for j in range(n) for a, b in ((0, 1), (ncp - 2, ncp - 1))] \
            if spec.rest else []
        self.rest_map = _sparse(np.repeat(np.arange(len(ties)), 2), np.ravel(ties), np.tile([-1.0, 1.0], len(ties)),
                                (len(ties), nx))

    def _on_samples(self, hessians: ca.MX) -> ca.MX:
        """node_hess's blocks side by side from the Hessians in w side by side (node_hess_w's, in the VM): the
        kernel's own products (kernels.on_own_variables) in MX over all samples at once, block-diagonal, so each
        block's sums run in the kernel's order (the same numbers); cheaper than SX instructions in the VM."""
        k, N = self.kernels, self.N
        dw = [ca.DM(k.onto_sample(self.sample_basis[:, s * SUPPORT:(s + 1) * SUPPORT])) for s in range(N)]
        out = on_own_variables(ca.diagcat(*dw), _blockdiag(hessians, self.nw))
        return ca.horzcat(*ca.diagsplit(out, dw[0].shape[1]))

    def _onto_grid(self, blocks: ca.MX) -> ca.MX:
        """The upper triangle, in x, of the sum of node_hess's blocks (one per sample, side by side, each in its
        sample's own variables: SUPPORT control points of every joint from first_cp on, then its split variables).
        The control point part is summed over the samples that share their control points (a product with a 0/1
        matrix), then every part is added where it lies in x (constant sparse maps of the nonzeros)."""
        n, N, ny, nP, first_cp, width = self.n, self.N, self.ny, self.nP, self.first_cp, blocks.shape[0]
        r, c = (np.asarray(v) for v in blocks[:, :width].sparsity().get_triplet())    # every block's pattern
        size = len(r)
        if blocks.nnz() != N * size:
            raise AssertionError("node_hess's blocks must share one sparsity")
        nz = ca.sparsity_cast(blocks, ca.Sparsity.dense(size, N))      # column s: sample s's nonzeros (no copy)
        on_cps = c < SUPPORT * n                                        # CSC order: these come first
        k = int(np.count_nonzero(on_cps))
        if not on_cps[:k].all():
            raise AssertionError("node_hess's blocks must list their control point part first")
        groups, group = np.unique(first_cp, return_inverse=True)       # samples on the same control points
        # the sums over every row (a slice of the control point rows first would copy them all), those kept
        summed = (nz @ _sparse(np.arange(N), group, 1.0, (N, len(groups))))[:k, :]

        def cp(i: np.ndarray, first: np.ndarray) -> np.ndarray:
            """x's index of a block's control point variable i, its control points starting at `first`"""
            return (i // SUPPORT) * self.ncp + first + i % SUPPORT

        def where(i: np.ndarray, first: np.ndarray, sample: np.ndarray) -> np.ndarray:
            """x's index of sample `sample`'s variable i"""
            return np.where(i < SUPPORT * n, cp(i, first), nP + sample * ny + (i - SUPPORT * n))
        first = np.repeat(groups, k)                                    # vec(summed): group by group
        R1, C1 = cp(np.tile(r[:k], len(groups)), first), cp(np.tile(c[:k], len(groups)), first)
        sample = np.repeat(np.arange(N), size - k)                      # vec(the rest): sample by sample
        first = first_cp[sample]
        R2, C2 = where(np.tile(r[k:], N), first, sample), where(np.tile(c[k:], N), first, sample)
        R, C = np.r_[R1, R2], np.r_[C1, C2]
        if np.any(R > C):
            raise AssertionError("node_hess's blocks must be upper triangles in x's order")
        pairs, slot = np.unique(C * self.nx + R, return_inverse=True)        # column-major: CSC order
        colind = np.searchsorted(pairs // self.nx, np.arange(self.nx + 1))
        sparsity = ca.Sparsity(self.nx, self.nx, colind.tolist(), (pairs % self.nx).tolist())
        scatter = _sparse(slot, np.arange(len(slot)), 1.0, (len(pairs), len(slot)))
        return ca.MX(sparsity, scatter @ ca.vertcat(ca.vec(summed), ca.vec(nz[k:, :])))

    def parameters(self, model: Model, load_p: np.ndarray, targets: Targets) -> np.ndarray:
        """p for a solve: loads (10, loads), the hand targets (each its span's centre, tolerance, direction and half
        length: a point, or a free-pace path's segment), the body and its heat coefficients."""
        spans = targets.spans
        rows = np.column_stack([spans.mean(axis=1), 1.0 / targets.tolerances ** 2, targets.directions,
                                np.linalg.norm(spans[:, 1] - spans[:, 0], axis=1) / 2])
        return np.r_[np.asarray(load_p).T.ravel(), rows.ravel(), values(model), *heat_coefficients(model)]

    def _functions(self) -> None:
        """The NLP in MX: g, f and their exact derivatives from the mapped kernels."""
        k, n, N, nt, nw, m = self.kernels, self.n, self.N, self.nt, self.nw, self.m
        # per-sample kernels in CasADi's VM run on all cores (compiled ones serially: SampleKernels.over)
        par = ("thread", THREADS) if THREADS > 1 else ()
        # the hand-target kernels too where a path puts a target at every sample (a few waypoints: serial)
        par_t = par if nt >= PARALLEL_TARGETS else ()
        sample_map, target_q_map, q_map, rest_map = self.sample_map, self.target_q_map, self.q_map, self.rest_map
        X = ca.MX.sym("x", self.nx)
        p = ca.MX.sym("p", self.n_params)
        n_loads, n_targets = LOAD_PARAMS * self.nl, TARGET_PARAMS * nt
        loads = ca.reshape(p[:n_loads], LOAD_PARAMS, self.nl)
        targets = ca.reshape(p[n_loads:n_loads + n_targets], TARGET_PARAMS, nt)  # per target: kernels.py
        body = p[n_loads + n_targets:n_loads + n_targets + self.n_body]
        heat = p[n_loads + n_targets + self.n_body:]                  # h+, h- (n each)
        w = ca.reshape(sample_map @ X, nw, N)
        q_targets = ca.reshape(target_q_map @ X, n, nt)
        dist = k.over("hand_jac", self._found, nt, par_t)(q_targets, targets, body)[0] if nt else ca.MX(1, 0)
        rows_val = k.over("node_val", self._found, N, par)(w, loads, body)[0]
        g = ca.vertcat(ca.vec(rows_val), dist.T, q_map @ X, rest_map @ X)
        rows, rows_jac = k.over("node_jac", self._found, N, par)(w, loads, body)
        dist_j, dist_grad = k.over("hand_jac", self._found, nt, par_t)(q_targets, targets, body) if nt \
            else (ca.MX(1, 0), ca.MX(1, 0))
        g_with_jac = ca.vertcat(ca.vec(rows), dist_j.T, q_map @ X, rest_map @ X)
        hand = [(_blockdiag(dist_grad, n), target_q_map)] if nt else []
        jac = _through([(_blockdiag(rows_jac, nw), sample_map), *hand, (ca.DM.eye(q_map.shape[0]), q_map),
                        (ca.DM.eye(rest_map.shape[0]), rest_map)])
        if self.metabolic:
            price = ca.vertcat(heat, ca.DM.ones(2 * n))              # W per unit of t+, t-, p+, p-
            cost = ca.vertcat(ca.DM.zeros(self.nP), ca.vec(price @ ca.DM(self.weights).T))   # sample by sample
            f = ca.dot(cost, X)
            grad = cost
        else:
            effort, effort_grad = k.node_obj.map(N, *par)(w, loads, body)
            f = ca.dot(ca.DM(self.weights), effort.T)
            grad = sample_map.T @ ca.vec(effort_grad @ ca.diag(ca.DM(self.weights)))
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        mu = ca.reshape(lam_g[:m * N], m, N)
        sw = lam_f * ca.DM(self.weights).T
        if "node_hess" in self._found:         # each block on its sample's own variables from the compiled kernel
            blocks = k.over("node_hess", self._found, N)(w, loads, mu, sw, ca.DM(self.sample_basis), body)[0]
        else:
            blocks = self._on_samples(k.node_hess_w.map(N, *par)(w, loads, mu, sw, body))
        H = self._onto_grid(blocks)
        if nt:
            target_hessians = k.over("hand_hess", self._found, nt, par_t)(
                q_targets, targets, lam_g[m * N:m * N + nt].T, body)[0]
            H = H + ca.triu(target_q_map.T @ _blockdiag(target_hessians, n) @ target_q_map)
        self._X, self._p, self._f, self._g = X, p, f, g
        self.g_fun = ca.Function("g", [X, p], [g])
        self.f_fun = ca.Function("f", [X, p], [f])
        self.grad_f_fun = ca.Function("grad_f", [X, p], [f, grad])
        self.jac_g_fun = ca.Function("jac_g", [X, p], [g_with_jac, jac])
        self.hess_fun = ca.Function("hess_lag", [X, p, lam_f, lam_g], [H])      # an upper triangle, as IPOPT takes it

    def _options(self, callback: ca.Callback) -> dict[str, Any]:
        spec = self.spec
        opts: dict[str, Any] = {
            "grad_f": self.grad_f_fun,
            "jac_g": self.jac_g_fun,
            # every derivative IPOPT needs is given below (grad_f, jac_g, hess_lag): CasADi differentiates nothing,
            # so g may hold compiled kernels, which carry no derivatives (no multipliers of p, no nlp_grad)
            "print_time": False, "calc_lam_p": False, "no_nlp_grad": True,
            "iteration_callback": callback,
            "ipopt": {
                "print_level": 0, "sb": "yes", "tol": 1e-6 if spec.start_only else TOL, "constr_viol_tol": 1e-6,
                "acceptable_tol": 1e-4, "acceptable_constr_viol_tol": 1e-5, "mu_strategy": "monotone",
                "mu_init": FAR_MU if spec.warm == "far" else MU,
                "hessian_approximation": spec.hessian, "max_iter": spec.max_iterations,
                # MUMPS without its own permutation and scaling: IPOPT's linear algebra per iteration 24-27 ms ->
                # 15-16 ms on the paper's examples, the same optima (docs/performance.md)
                "mumps_permuting_scaling": 0, "mumps_scaling": 0,
                # AMF ordering (approximate minimum fill): 14-28 % fewer operations per factorisation than AMD on
                # every full grid measured (the 2 s examples 35.7 -> 25.7 Mflop), the same iterations and optima;
                # AMD had replaced MUMPS's automatic choice, which fills in more on a 5 s task (docs/performance.md)
                "mumps_pivot_order": 2,
            },
        }
        if spec.warm == "polish":
            opts["ipopt"].update(mu_init=1e-6, bound_push=1e-9, bound_frac=1e-9)
        elif spec.warm in WARM_MU:          # the research note's warm-start settings (iterations by mu_init, push)
            push = REFINE_PUSH if spec.warm == "refine" else 1e-3
            opts["ipopt"].update(warm_start_init_point="yes", mu_init=WARM_MU[spec.warm], warm_start_bound_push=push,
                                 warm_start_bound_frac=push, warm_start_slack_bound_push=push,
                                 warm_start_slack_bound_frac=push, warm_start_mult_bound_push=push)
            if spec.warm in ADAPTIVE:
                opts["ipopt"].update(mu_strategy="adaptive", adaptive_mu_globalization="never-monotone-mode",
                                     mu_min=PREVIEW_MU_MIN)
            if spec.warm in DRAFT:
                opts["ipopt"]["mu_target"] = DRAFT_MU
        if spec.hessian == "exact":
            opts["hess_lag"] = self.hess_fun
        return opts

    # ---- solving ---------------------------------------------------------------------------------------
    def bounds(self, model: Model, q_init: np.ndarray | None) -> dict[str, np.ndarray]:
        """lbx, ubx, lbg, ubg for the model's joint and torque limits (control points with CP_MARGIN, samples
        exact), the hand targets, the rest ties, and a fixed start posture."""
        n, ncp, N = self.n, self.ncp, self.N
        lower, upper = model.lower, model.upper
        lo_P = np.repeat(lower - CP_MARGIN, ncp)
        hi_P = np.repeat(upper + CP_MARGIN, ncp)
        if q_init is not None:
            lo_P[::ncp] = hi_P[::ncp] = q_init
        if self.ny:
            lo_Y = np.zeros(self.ny * N)
            hi_Y = np.tile(np.r_[model.torque_pos, model.torque_neg, np.full(2 * n, np.inf)], N)
            lbg_rows = ubg_rows = np.zeros(self.m * N)
        else:
            lo_Y = hi_Y = np.zeros(0)
            lbg_rows, ubg_rows = np.tile(-model.torque_neg, N), np.tile(model.torque_pos, N)
        n_rest = self.rest_map.shape[0]
        return {"lbx": np.r_[lo_P, lo_Y], "ubx": np.r_[hi_P, hi_Y],
                "lbg": np.r_[lbg_rows, np.full(self.nt, -np.inf), np.tile(lower, N), np.zeros(n_rest)],
                "ubg": np.r_[ubg_rows, np.ones(self.nt), np.tile(upper, N), np.zeros(n_rest)]}

    def solve(self, model: Model, P0: np.ndarray, params: np.ndarray, load_p: np.ndarray, q_init: np.ndarray | None,
              report: Report | None, duals: tuple[np.ndarray, np.ndarray] | None = None,
              x0: np.ndarray | None = None) -> tuple[np.ndarray, dict, bool, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Run IPOPT for `model` (a model of this NLP's layout) from control points P0 with parameters `params`
        (parameters()), and, for a "duals" NLP, the multipliers (lam_x, lam_g) of a previous solve of the same
        shape. x0: a whole decision vector to start from instead of P0 lifted (a draft's end, whose split
        variables lie off their bounds as the draft's barrier left them). Returns (control points, IPOPT stats,
        stopped on request, (x, lam_x, lam_g) at the end). Thread-safe."""
        b = self.bounds(model, q_init)
        lbx, ubx, lbg, ubg = b["lbx"], b["ubx"], b["lbg"], b["ubg"]
        x0 = np.clip(self.lifted(P0, load_p, values(model)) if x0 is None else x0, lbx, ubx)
        start = {"lam_x0": duals[0], "lam_g0": duals[1]} if duals is not None else {}

        def on_iteration(it: int, f: float, iterate: Callable[[], tuple[np.ndarray, np.ndarray]]) -> bool:
            def infeasibility() -> float:
                x, g = iterate()
                return float(max(0.0, np.max(lbg - g), np.max(g - ubg), np.max(lbx - x), np.max(x - ubx)))
            return report(it, f, infeasibility) is not False

        kkt = self.kkt
        # the structured solver's leading unknowns: the control points IPOPT keeps (it drops the fixed ones)
        lead = self.nP - int(np.count_nonzero(lbx[:self.nP] == ubx[:self.nP]))
        pool = self.solvers
        outer = getattr(_active, "state", None)
        try:
            while True:
                state = _SolveState(on_iteration if report is not None else None)
                _active.state = state
                if kkt is not None:
                    kkt.set_lead(lead, convexify=self.convexify)
                with pool.checkout() as (solver, _):
                    sol = solver(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **start)
                    stats = dict(solver.stats())
                if kkt is None or not kkt.errors():
                    break
                # a KKT system without the structure kkt.c is for: solved again, with MUMPS
                kkt, pool = None, self._mumps_pool()
            stats["linear_solver"] = "structured" if kkt is not None else "mumps"
        finally:
            _active.state = outer
        x = np.array(sol["x"]).ravel()
        return self.split(x), stats, state.stopped, (x, np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel())

    def split(self, x: np.ndarray) -> np.ndarray:
        """Control points (n_control, n) from a decision vector."""
        return np.asarray(x[:self.nP]).reshape(self.n, self.ncp).T

    def lifted(self, P: np.ndarray, loads: np.ndarray, body: np.ndarray) -> np.ndarray:
        """The decision vector for control points P, with the split variables set tight (vec of 4n x N)."""
        if not self.ny:
            return P.T.ravel()
        n, N = self.n, self.N
        x = np.r_[P.T.ravel(), np.zeros(self.ny * N)]
        Z = np.array(self.sample_map @ ca.DM(x)).reshape(N, 3 * n + self.ny).T
        tau = np.array(self.kernels.tau.map(N)(Z, loads, body))
        power = tau * Z[n:2 * n]
        Y = np.vstack([np.maximum(tau, 0), np.maximum(-tau, 0), np.maximum(power, 0), np.maximum(-power, 0)])
        return np.r_[P.T.ravel(), Y.T.ravel()]


class _IterationCallback(ca.Callback):
    """Reports IPOPT's iterations to the report of the solve running in this thread; False stops that solve."""

    def __init__(self, nx: int, ng: int, n_params: int) -> None:
        ca.Callback.__init__(self)
        self.sizes = {"f": 1, "x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "p": n_params, "lam_p": n_params}
        self.names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
        self._index = {name: i for i, name in enumerate(self.names)}
        self.construct("santos_progress", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def has_eval_buffer(self) -> bool:
        """IPOPT's iterate is read in place (eval_buffer): converting x and g from DMs took 0.4 ms an iteration,
        4 % of a cold command-line solve where every iteration reports its infeasibility."""
        return True

    def eval_buffer(self, arg: list, res: list) -> int:
        """arg: nlpsol's outputs as buffers, valid during the call; res[0]: 1 to stop the solve."""
        out = np.frombuffer(res[0], dtype=float)
        out[0] = 0.0
        state: _SolveState | None = getattr(_active, "state", None)
        if state is None or state.report is None:
            return 0
        state.iteration += 1
        f = float(np.frombuffer(arg[self._index["f"]], dtype=float)[0])

        def iterate() -> tuple[np.ndarray, np.ndarray]:      # copied only if the report asks
            return (np.frombuffer(arg[self._index["x"]], dtype=float).copy(),
                    np.frombuffer(arg[self._index["g"]], dtype=float).copy())
        if not state.report(state.iteration, f, iterate):
            state.stopped = True
            out[0] = 1.0
        return 0
