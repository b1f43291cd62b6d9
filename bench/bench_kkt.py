# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: what a structure-exploiting linear solve of our own could save per IPOPT iteration.

IPOPT's search direction solves the augmented system [[W + Sx, J^T], [J, -D]] (Sx the bounds' barrier diagonal,
D the inequality rows' inverse slack diagonal, 0 for equalities; fixed control points removed) with MUMPS, which
sees a general sparse matrix. The system has more structure than MUMPS knows of: a sample's split variables and
its two rows per joint form a 6 x 6 block per (sample, joint), coupled to the control points only through the
joint's 4 spline weights and the torque row's dense derivative. This benchmark eliminates those blocks in numpy
(batched over samples and joints) onto the 168 control points, solves the small dense system that is left with
the rest ties bordered, and checks the result against a sparse direct solve of the assembled system. The point
is a paper example's full-grid optimum, with the barrier diagonals of its final multipliers. It prints the
check, the time of each step, and MUMPS's own factorisation times read from IPOPT's log of the same solve. Where a
C compiler exists it also times the same condensation compiled (bench/kkt_condense.c, at -O2 and at -O3
-march=native) and checks it against numpy's.

    python bench/bench_kkt.py [--example biceps_curl_1kg] [--repeat 50]
Not a test: it prints figures; docs/performance.md records them.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
sys.path.insert(0, str(ROOT))

import ctypes  # noqa: E402
import tempfile  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
import scipy.sparse as sps  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

# IPOPT's log of the full grid's MUMPS calls (mumps_print_level 2), in a child process
MUMPS_CHILD = r"""
import json, os, sys
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, sys.argv[1])
from solver.ocp import nlp as nlpmod
from solver.predictor import Predictor
from solver.task import Task
orig = nlpmod.NLP._options
def logged(self, cb):
    o = orig(self, cb)
    if self.N > 20:
        o["ipopt"].update(print_level=5, mumps_print_level=2, print_timing_statistics="yes")
    return o
nlpmod.NLP._options = logged
Predictor().predict(Task.from_dict(json.load(open(sys.argv[2]))), assessment=False)
"""


def sparse(M: ca.DM) -> sps.csc_matrix:
    """A scipy sparse copy of a CasADi DM."""
    r, c = M.sparsity().get_triplet()
    return sps.csc_matrix((np.array(M.nonzeros()), (r, c)), shape=M.shape)


class Point:
    """The full grid's NLP at a solved task's end state, with IPOPT's barrier diagonals there."""

    def __init__(self, example: Path) -> None:
        from solver.bind import bind
        from solver.ocp.nlp import nlp_for
        from solver.predictor import Predictor
        from solver.task import Task
        task = Task.from_dict(json.loads(example.read_text()))
        result = Predictor().predict(task, assessment=False)
        bound = bind(task)
        state = result.state.full
        nlp = nlp_for(bound.model, state.spec)
        self.nlp, self.x, lam_x, lam_g = nlp, state.x, state.lam_x, state.lam_g
        self.params = nlp.parameters(bound.model, bound.load_parameters, bound.targets.points,
                                     bound.targets.tolerances)
        b = nlp.bounds(bound.model, bound.q_init)
        lbx, ubx, lbg, ubg = b["lbx"], b["ubx"], b["lbg"], b["ubg"]
        self.fixed = lbx == ubx
        g = np.array(nlp.g_fun(self.x, self.params)).ravel()
        # barrier diagonals z / distance of each bound (IPOPT's Sigma), from the final multipliers
        floor = 1e-12

        def sigma(v: np.ndarray, lam: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
            lower = np.where(np.isfinite(lo), np.maximum(-lam, 0) / np.maximum(v - lo, floor), 0.0)
            upper = np.where(np.isfinite(hi), np.maximum(lam, 0) / np.maximum(hi - v, floor), 0.0)
            return lower + upper
        self.sig = sigma(self.x, lam_x, lbx, ubx)
        self.sig[self.fixed] = 1.0
        equality = lbg == ubg
        s_rows = sigma(g, lam_g, lbg, ubg)
        self.row_D = np.where(equality, 0.0, 1.0 / np.maximum(s_rows, 1e-20))
        H = sparse(nlp.hess_fun(self.x, self.params, 1.0, lam_g))
        self.H = (H + sps.triu(H, 1).T).tocsc()
        self.J = sparse(nlp.jac_g_fun(self.x, self.params)[1]).tocsr()
        self.lam_g = lam_g


class Condensed:
    """The augmented system eliminated per (sample, joint) onto the control points (numpy, batched)."""

    def __init__(self, pt: Point) -> None:
        nlp = pt.nlp
        n, N, ncp, nP, m, nt, nw = nlp.n, nlp.N, nlp.ncp, nlp.nP, nlp.m, nlp.nt, nlp.nw
        self.n, self.N, self.ncp, self.nP, self.m, self.nt, self.nx = n, N, ncp, nP, m, nt, nlp.nx
        self.pt = pt
        B = np.stack([nlp.spline.basis(nlp.times, a) for a in range(3)])            # (3, N, ncp)
        c0 = np.array([min(np.nonzero(np.any(B[:, k] != 0, axis=0))[0].min(), ncp - 4) for k in range(N)])
        self.beta = np.stack([B[:, k, c0[k]:c0[k] + 4] for k in range(N)])            # (N, 3, 4)
        # the control points a sample's spline touches: joint j's 4 from c0
        self.idx = (np.arange(n)[None, :, None] * ncp + c0[:, None, None] + np.arange(4)).reshape(N, 4 * n)
        self.flat = (self.idx[:, :, None] * nP + self.idx[:, None, :]).ravel()
        self.jj = np.arange(n)
        self.diag_flat = np.arange(16 * n * n).reshape(n, 4, n, 4)[self.jj, :, self.jj, :].ravel()
        ng = pt.J.shape[0]
        self.rows_t = slice(m * N, m * N + nt)
        self.rows_l = slice(m * N + nt, m * N + nt + n * N)
        self.rows_r = slice(m * N + nt + n * N, ng)
        JP = pt.J[:, :nP]
        self.J_lim, self.J_tgt, self.J_rest = JP[self.rows_l], JP[self.rows_t].toarray(), JP[self.rows_r].toarray()
        self.free = ~pt.fixed[:nP]
        self.Z = sla.null_space(self.J_rest[:, self.free])      # the rest ties' null space (constant)

    def kernels(self) -> None:
        """The per-sample Jacobian and Hessian blocks (N, rows, w) and (N, w, w), as a solver of our own would
        call them (densified here)."""
        nlp, pt, N, m, nw = self.pt.nlp, self.pt, self.N, self.m, self.pt.nlp.nw
        from solver.dynamics import LOAD_PARAMS
        k, nl, nt = nlp.kernels, nlp.nl, nlp.nt
        w = np.array(nlp.sample_map @ ca.DM(pt.x)).reshape(N, nw).T
        loads = pt.params[:LOAD_PARAMS * nl].reshape(nl, LOAD_PARAMS).T      # nlp.parameters()'s layout
        body = pt.params[LOAD_PARAMS * nl + 4 * nt:LOAD_PARAMS * nl + 4 * nt + nlp.n_body]
        mu = pt.lam_g[:m * N].reshape(N, m).T
        _, RJ = k.over("node_jac", nlp._found, N)(w, loads, body)
        RH = k.node_hess_w.map(N)(w, loads, mu, np.zeros((1, N)), body)
        self.Jw = np.array(ca.DM(RJ)).reshape(m, N, nw).transpose(1, 0, 2)
        self.Hw = np.array(ca.DM(RH)).reshape(nw, N, nw).transpose(1, 0, 2)
        self.check_structure()
        # the hand targets' Hessian on the control points: the assembled Hessian's block less the samples' part
        self.W_targets = pt.H[:self.nP][:, :self.nP].toarray() - self.reduce(0.0, 0.0, samples_only=True)

    def check_structure(self) -> None:
        """The block structure this elimination relies on (the metabolic split of nlp.py)."""
        n, N, jj = self.n, self.N, self.jj
        off = np.ones((n, n), bool)
        off[jj, jj] = False
        Hyq = self.Hw[:, 3 * n:, :3 * n].reshape(N, 4, n, 3, n)
        Jpq = self.Jw[:, n:, :3 * n].reshape(N, n, 3, n)
        Jy = self.Jw[:, :, 3 * n:].reshape(N, 2, n, 4, n)
        ok = (np.all(self.Hw[:, 3 * n:, 3 * n:] == 0) and np.all(Hyq[:, :, :, [0, 2]] == 0)
              and np.all(Hyq[:, :, :, 1][:, :, off] == 0) and np.all(Jpq[:, :, [0, 2]] == 0)
              and np.all(Jpq[:, :, 1][:, off] == 0) and all(np.all(Jy[:, r, :, a][:, off] == 0)
                                                            for r in range(2) for a in range(4)))
        if not ok:
            raise SystemExit("the per-sample blocks do not have the split structure this benchmark eliminates")

    def reduce(self, delta_w: float, delta_c: float, samples_only: bool = False, times: list | None = None
               ) -> np.ndarray:
        """The control points' reduced matrix (nP, nP); keeps the local factors for solve()."""
        n, N, nP, jj, pt, beta = self.n, self.N, self.nP, self.jj, self.pt, self.beta
        t = [time.perf_counter()]
        Jw, Hw = self.Jw, self.Hw
        # local 6 x 6 blocks (t+, t-, p+, p-, lam_tau, lam_pow): [[S, Jy^T], [Jy, -delta_c]] inverted in closed form
        isy = 1.0 / (pt.sig[nP:self.nx] + delta_w).reshape(N, 4, n).transpose(0, 2, 1)           # (k, j, 4)
        Jy = Jw[:, :, 3 * n:].reshape(N, 2, n, 4, n)
        jy = np.stack([Jy[:, r, jj, a, jj] for r in range(2) for a in range(4)], -1).reshape(N, n, 2, 4)
        SJt = isy[..., :, None] * np.swapaxes(jy, -1, -2)                                          # (k, j, 4, 2)
        G = jy @ SJt + delta_c * np.eye(2)
        det = G[..., 0, 0] * G[..., 1, 1] - G[..., 0, 1] * G[..., 1, 0]
        Gi = np.stack([np.stack([G[..., 1, 1], -G[..., 0, 1]], -1),
                       np.stack([-G[..., 1, 0], G[..., 0, 0]], -1)], -2) / det[..., None, None]
        Ayl = SJt @ Gi
        Ainv = np.zeros((N, n, 6, 6))
        Ainv[..., :4, :4] = isy[..., :, None] * np.eye(4) - Ayl @ np.swapaxes(SJt, -1, -2)
        Ainv[..., :4, 4:] = Ayl
        Ainv[..., 4:, :4] = np.swapaxes(Ayl, -1, -2)
        Ainv[..., 4:, 4:] = -Gi
        t.append(time.perf_counter())
        # coupling to the local control points: sparse rows (y, lam_pow) on joint j's 4, the dense torque row
        b1 = beta[:, 1, :]
        Hyq = Hw[:, 3 * n:, :3 * n].reshape(N, 4, n, 3, n)
        E = np.zeros((N, n, 6, 4))
        E[:, :, :4, :] = np.stack([Hyq[:, b, jj, 1, jj] for b in range(4)], -1)[..., None] * b1[:, None, None, :]
        E[:, :, 5, :] = Jw[:, n:, :3 * n].reshape(N, n, 3, n)[:, jj, 1, jj][..., None] * b1[:, None, :]
        Jtq = Jw[:, :n, :3 * n].reshape(N, n, 3, n)
        Aden = np.einsum("kjai,kac->kjic", Jtq, beta).reshape(N, n, 4 * n)
        t.append(time.perf_counter())
        # Schur complement sum_j C^T Ainv C, C = E (on joint j's points) + e_tau a^T
        S = np.matmul(np.swapaxes(Aden, 1, 2) * Ainv[:, :, 4, 4][:, None, :], Aden)
        u = (np.swapaxes(E, -1, -2) @ Ainv[..., :, 4:5])[..., 0]
        XT = (Aden[:, :, None, :] * u[..., None]).reshape(N, 4 * n, 4 * n)
        S += XT
        S += np.swapaxes(XT, 1, 2)
        S.reshape(N, -1)[:, self.diag_flat] += (np.swapaxes(E, -1, -2) @ Ainv @ E).reshape(N, -1)
        t.append(time.perf_counter())
        # the samples' Hessian on the control points: beta^T H beta per sample
        Hq = Hw[:, :3 * n, :3 * n].reshape(N, 3 * n, 3, n).transpose(0, 1, 3, 2).reshape(N, 3 * n * n, 3)
        R = (Hq @ beta).reshape(N, 3, n * n * 4)
        Wl = (np.swapaxes(beta, 1, 2) @ R).reshape(N, 4, n, 4 * n).transpose(0, 2, 1, 3).reshape(N, 4 * n, 4 * n)
        t.append(time.perf_counter())
        if samples_only:
            return np.bincount(self.flat, weights=Wl.ravel(), minlength=nP * nP).reshape(nP, nP)
        K = np.bincount(self.flat, weights=(Wl - S).ravel(), minlength=nP * nP).reshape(nP, nP)
        K += self.global_part(delta_w)
        t.append(time.perf_counter())
        self.Ainv, self.E, self.Aden, self.K, self.delta_c = Ainv, E, Aden, K, delta_c
        if times is not None:
            times.append(np.diff(t))
        return K

    def global_part(self, delta_w: float) -> np.ndarray:
        """What the reduced matrix holds beyond the samples' condensation: the hand targets' Hessian, the control
        points' bound diagonal, and the joint-limit and hand-target rows eliminated with their slack diagonals."""
        pt, nP, D = self.pt, self.nP, self.pt.row_D
        K = self.W_targets.copy()
        K[np.diag_indices(nP)] += pt.sig[:nP] + delta_w
        K += (self.J_lim.T @ sps.diags(1.0 / D[self.rows_l]) @ self.J_lim).toarray()
        K += self.J_tgt.T @ (self.J_tgt / D[self.rows_t][:, None])
        return K

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """The augmented system's solution (x then row multipliers, fixed variables 0) for rhs."""
        n, N, nP, nx, jj, pt = self.n, self.N, self.nP, self.nx, self.jj, self.pt
        D, free = pt.row_D, self.free
        ry = rhs[nP:nx].reshape(N, 4, n).transpose(0, 2, 1)
        rc = rhs[nx:nx + self.m * N].reshape(N, 2, n).transpose(0, 2, 1)
        rloc = np.concatenate([ry, rc], -1)                                                   # (k, j, 6)
        z = (self.Ainv @ rloc[..., None])[..., 0]
        back = (np.swapaxes(self.E, -1, -2) @ z[..., None])[..., 0].reshape(N, 4 * n)
        back += np.einsum("kji,kj->ki", self.Aden, z[..., 4])
        rP = rhs[:nP] - np.bincount(self.idx.ravel(), weights=back.ravel(), minlength=nP)
        rl, rt, rr = rhs[nx + self.rows_l.start:nx + self.rows_l.stop], \
            rhs[nx + self.rows_t.start:nx + self.rows_t.stop], rhs[nx + self.rows_r.start:nx + self.rows_r.stop]
        rP += self.J_lim.T @ (rl / D[self.rows_l]) + self.J_tgt.T @ (rt / D[self.rows_t])
        nr, nf = self.J_rest.shape[0], int(free.sum())
        Kb = np.block([[self.K[np.ix_(free, free)], self.J_rest[:, free].T],
                       [self.J_rest[:, free], -self.delta_c * np.eye(nr)]])
        with warnings.catch_warnings():     # the barrier's 1e8-wide diagonals; the result is checked against SuperLU
            warnings.simplefilter("ignore", sla.LinAlgWarning)
            sol = sla.solve(Kb, np.r_[rP[free], rr], assume_a="sym", check_finite=False)
        dP = np.zeros(nP)
        dP[free] = sol[:nf]
        local = self.Ainv @ (rloc - (self.E @ dP[self.idx].reshape(N, n, 4)[..., None])[..., 0]
                             - np.concatenate([np.zeros((N, n, 4)),
                                               np.einsum("kji,ki->kj", self.Aden, dP[self.idx])[..., None],
                                               np.zeros((N, n, 1))], -1))[..., None]
        local = local[..., 0]
        return np.r_[dP, local[..., :4].transpose(0, 2, 1).ravel(), local[..., 4:].transpose(0, 2, 1).ravel(),
                     (self.J_tgt @ dP - rt) / D[self.rows_t], (self.J_lim @ dP - rl) / D[self.rows_l], sol[nf:]]

    def inertia_ok(self) -> bool:
        """IPOPT's inertia test for this reduction: the local blocks have it by construction, so the whole system
        has it where the control points' reduced matrix (on the rest ties' null space) is positive definite."""
        free = self.free
        Kf, Z = self.K[np.ix_(free, free)], self.Z
        try:
            sla.cholesky(Z.T @ Kf @ Z)
        except np.linalg.LinAlgError:
            return False
        return True


def compiled_condensation(c: Condensed, delta_w: float, delta_c: float, repeat: int) -> list[str]:
    """The condensation of Condensed.reduce() in C (bench/kkt_condense.c) at two optimisation levels: a line each
    with its largest difference from numpy's reduced matrix and its median time; none where no compiler exists."""
    from solver.ocp.compiled import compiler
    cc = compiler()
    if cc is None:
        return ["  (no C compiler: the compiled condensation was not timed)"]
    pt, n, N, nP, L = c.pt, c.n, c.N, c.nP, 4 * c.n
    K_numpy = c.reduce(delta_w, delta_c)
    rest = c.global_part(delta_w)
    arrays = [np.ascontiguousarray(a) for a in (c.Jw, c.Hw, c.beta)] + [np.ascontiguousarray(c.idx, np.int32),
                                                                        np.ascontiguousarray(pt.sig[nP:c.nx])]
    work = [np.zeros(N * n * 36), np.zeros(N * n * 24), np.zeros(N * n * L), np.zeros(L * L), np.zeros(3 * n * L)]
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for flags in (["-O2"], ["-O3", "-march=native"]):
            lib = Path(tmp) / f"condense{len(lines)}.so"
            subprocess.run([cc[0], *flags, "-shared", "-fPIC", "-o", str(lib), str(ROOT / "bench" / "kkt_condense.c")],
                           check=True)
            f = ctypes.CDLL(str(lib)).condense
            f.restype = None
            f.argtypes = [ctypes.c_int] * 4 + [ctypes.c_void_p] * 5 + [ctypes.c_double] * 2 + [ctypes.c_int] \
                + [ctypes.c_void_p] * 6
            ptr = [a.ctypes.data_as(ctypes.c_void_p) for a in arrays]
            wptr = [a.ctypes.data_as(ctypes.c_void_p) for a in work]

            def run() -> np.ndarray:
                K = np.zeros((nP, nP))
                f(N, n, c.m, pt.nlp.nw, *ptr, delta_w, delta_c, nP, K.ctypes.data_as(ctypes.c_void_p), *wptr)
                return K
            diff = np.abs(run() + rest - K_numpy).max() / np.abs(K_numpy).max()
            times = []
            for _ in range(repeat):
                t = time.perf_counter()
                run()
                times.append(time.perf_counter() - t)
            lines.append(f"    {' '.join(flags):<34} {statistics.median(times) * 1e3:6.2f}  (min {min(times) * 1e3:.2f};"
                         f" largest difference from numpy's, relative: {diff:.0e})")
    return [f"  the condensation compiled ({Path(cc[0]).name}), median of {repeat} (ms):"] + lines


def reference(pt: Point, rhs: np.ndarray, delta_w: float, delta_c: float) -> tuple[np.ndarray, float]:
    """The same system assembled whole and solved by SuperLU; (solution, seconds)."""
    keep = ~pt.fixed
    Kxx = (pt.H + sps.diags(pt.sig + delta_w)).tocsc()[keep][:, keep]
    Jk = pt.J.tocsc()[:, keep]
    K = sps.bmat([[Kxx, Jk.T], [Jk, -sps.diags(np.where(pt.row_D > 0, pt.row_D, delta_c))]]).tocsc()
    t = time.perf_counter()
    sol = spla.spsolve(K, np.r_[rhs[:pt.nlp.nx][keep], rhs[pt.nlp.nx:]])
    seconds = time.perf_counter() - t
    full = np.zeros(rhs.size)
    full[np.r_[np.nonzero(keep)[0], pt.nlp.nx + np.arange(rhs.size - pt.nlp.nx)]] = sol
    return full, seconds


def mumps_times(example: Path) -> tuple[list[float], int, str]:
    """MUMPS's numerical factorisation times (s) on the same task's full grid, its iterations, and the search
    direction's share from IPOPT's timing statistics."""
    out = subprocess.run([sys.executable, "-c", MUMPS_CHILD, str(ROOT), str(example)], capture_output=True,
                         text=True, check=True).stdout
    facts = [float(v) for v in re.findall(r"Elapsed time for factorization\s+=\s+([0-9.]+)", out)]
    its = re.findall(r"Number of Iterations\.+:\s+(\d+)", out)
    sd = re.search(r"ComputeSearchDirection\.+:\s+[0-9.]+ \(sys:\s+[0-9.]+ wall:\s+([0-9.]+)\)", out)
    return facts, int(its[-1]) if its else 0, sd.group(1) if sd else "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", default="biceps_curl_1kg")
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args()
    example = ROOT / "solver" / "examples" / f"{args.example}.json"
    pt = Point(example)
    c = Condensed(pt)
    c.kernels()
    rng = np.random.default_rng(0)
    rhs = rng.standard_normal(pt.nlp.nx + pt.J.shape[0])
    rhs[:pt.nlp.nx][pt.fixed] = 0.0
    delta_w, delta_c = 1e-4, 1e-8
    c.reduce(delta_w, delta_c)
    mine = c.solve(rhs)
    ref, lu_s = reference(pt, rhs, delta_w, delta_c)
    print(f"{args.example}: augmented system {int((~pt.fixed).sum()) + pt.J.shape[0]} unknowns; condensed onto "
          f"{int(c.free.sum())} control points")
    print(f"  largest difference from SuperLU's solution, relative: {np.abs(mine - ref).max() / np.abs(ref).max():.1e}")
    print(f"  reduced matrix positive definite on the rest ties' null space (IPOPT's inertia): {c.inertia_ok()}")
    times: list = []
    solve_s, chol_s = [], []
    for _ in range(args.repeat):
        c.reduce(delta_w, delta_c, times=times)
        t = time.perf_counter()
        c.inertia_ok()
        t1 = time.perf_counter()
        c.solve(rhs)
        t2 = time.perf_counter()
        chol_s.append(t1 - t)
        solve_s.append(t2 - t1)
    T = np.median(np.array(times), axis=0) * 1e3
    steps = ("local 6x6 inverses", "coupling", "Schur complement", "samples' Hessian on the points",
             "assembly with the other rows")
    print(f"  condensed, median of {args.repeat} (ms):")
    for name, v in zip(steps, T):
        print(f"    {name:<34} {v:6.2f}")
    print(f"    {'inertia test (Cholesky)':<34} {statistics.median(chol_s) * 1e3:6.2f}")
    print(f"    {'solve and back-substitution':<34} {statistics.median(solve_s) * 1e3:6.2f}")
    total = T.sum() + (statistics.median(chol_s) + statistics.median(solve_s)) * 1e3
    print(f"    {'total per solve':<34} {total:6.2f}")
    for line in compiled_condensation(c, delta_w, delta_c, 4 * args.repeat):
        print(line)
    print(f"  SuperLU on the assembled system: {lu_s * 1e3:.1f} ms (one solve)")
    facts, its, sd = mumps_times(example)
    if facts:
        print(f"  MUMPS in IPOPT, the same task's full grid: {len(facts)} factorisations in {its} iterations, "
              f"median {statistics.median(facts) * 1e3:.2f} ms each; search direction {sd} s in all "
              f"({float(sd) / max(its, 1) * 1e3:.1f} ms per iteration)" if sd != "?" else "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
