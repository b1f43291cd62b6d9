# SPDX-License-Identifier: GPL-3.0-or-later
"""The structured linear solver (solver/ocp/kkt.c through ocp/linsol.py): the library against numpy on KKT
systems of the prediction's shape (solutions and inertia, 2x2 pivots, singular matrices, a structure it is not
for), then real predictions: the same optimum as MUMPS, MUMPS again where a solve's structure does not fit, MUMPS
where no compiler exists, and a bad SANTOS_LINEAR_SOLVER as an input error."""
from __future__ import annotations

import ctypes
import json
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.ocp import compiled, linsol
from solver.predictor import Predictor
from solver.task import Task
from tests.quick import QUICK, predict_cli

needs_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")


def _lib(monkeypatch) -> ctypes.CDLL:
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "structured")
    return _typed(ctypes.CDLL(str(linsol.structured().path)))


def _typed(lib: ctypes.CDLL) -> ctypes.CDLL:
    """The library with the argument and result types of its entry points that are not ints."""
    lib.santos_kkt_lead.argtypes = [ctypes.c_int]
    lib.santos_kkt_convexify.argtypes = [ctypes.c_int]
    lib.santos_kkt_delta.restype = ctypes.c_double
    return lib


def _kkt(rng: np.random.Generator, lead: int = 12, blocks: tuple[int, ...] = (6, 6, 2, 2, 6, 4), ties: int = 3,
         zero_diagonals: bool = True, coupled: int = 5) -> np.ndarray:
    """A symmetric indefinite matrix of the prediction's KKT shape: `lead` leading unknowns coupled to all, local
    blocks ([positive diagonal, rows; rows, 0]) coupled to `coupled` random leading unknowns, and `ties`
    multipliers of their own with a zero diagonal (the rest ties)."""
    n = lead + sum(blocks) + ties
    K = np.zeros((n, n))
    A = rng.standard_normal((lead, lead))
    K[:lead, :lead] = A @ A.T + 0.1 * np.eye(lead)
    at = lead
    for s in blocks:
        nv = s // 2 + 1 if s > 2 else 1
        B = np.zeros((s, s))
        B[np.arange(nv), np.arange(nv)] = rng.uniform(0.01, 100.0, nv)
        J = rng.standard_normal((s - nv, nv))
        B[nv:, :nv], B[:nv, nv:] = J, J.T
        if not zero_diagonals:
            B[nv:, nv:] = -1e-8 * np.eye(s - nv)
        K[at:at + s, at:at + s] = B
        cols = rng.choice(lead, size=min(lead, coupled), replace=False)
        for r in range(s):
            C = rng.standard_normal(len(cols)) * (rng.random(len(cols)) < 0.7)
            K[at + r, cols], K[cols, at + r] = C, C
        at += s
    for t in range(ties):
        row = np.zeros(lead)
        row[[t, t + 1]] = [-1.0, 1.0]
        K[at + t, :lead], K[:lead, at + t] = row, row
    return K


def _call(lib: ctypes.CDLL, K: np.ndarray, rhs: np.ndarray, lead: int, convexify: bool = False,
          deltas: list[float] | None = None, repeat: int = 1) -> tuple[int, int, int, np.ndarray]:
    """(error, positive, negative eigenvalues, solution) from phases 11, 22 and 33 on K's upper triangle; 22 and 33
    `repeat` times (as IPOPT factorises a matrix of one structure in its iterations), each factorisation's
    convexification appended to `deltas`."""
    n = K.shape[0]
    ia, ja, a = [1], [], []
    for i in range(n):
        for j in range(i, n):
            if K[i, j] != 0.0 or i == j:
                ja.append(j + 1)
                a.append(K[i, j])
        ia.append(len(ja) + 1)
    ia_c, ja_c = (ctypes.c_int * len(ia))(*ia), (ctypes.c_int * len(ja))(*ja)
    a_c = (ctypes.c_double * len(a))(*a)
    pt = (ctypes.c_void_p * 64)()
    iparm = (ctypes.c_int * 64)()
    dparm = (ctypes.c_double * 64)()
    err = ctypes.c_int(0)
    one, mtype, nn = ctypes.c_int(1), ctypes.c_int(-2), ctypes.c_int(n)
    lib.pardisoinit(pt, ctypes.byref(mtype), ctypes.byref(ctypes.c_int(0)), iparm, dparm, ctypes.byref(err))
    lib.santos_kkt_lead(lead)
    lib.santos_kkt_convexify(int(convexify))
    b = (ctypes.c_double * n)(*rhs)
    x = (ctypes.c_double * n)()
    results = []
    for phase in (11, *(22, 33) * repeat, -1):
        if phase == 33:
            b[:] = list(rhs)
        lib.pardiso(pt, ctypes.byref(one), ctypes.byref(one), ctypes.byref(mtype), ctypes.byref(ctypes.c_int(phase)),
                    ctypes.byref(nn), a_c, ia_c, ja_c, None, ctypes.byref(one), iparm, ctypes.byref(ctypes.c_int(0)),
                    b, x, ctypes.byref(err), dparm)
        results.append(err.value)
        if phase == 22 and deltas is not None:
            deltas.append(lib.santos_kkt_delta())
        if err.value:
            break
    error = next((e for e in results if e), 0)
    return error, iparm[21], iparm[22], np.array(b[:])


@needs_cc
@pytest.mark.parametrize("seed", range(6))
def test_the_library_solves_kkt_systems_and_counts_their_inertia(monkeypatch, seed):
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(seed)
    K = _kkt(rng, zero_diagonals=seed % 2 == 0)          # zero diagonals: 2x2 pivots in the local blocks
    rhs = rng.standard_normal(K.shape[0])
    error, pos, neg, x = _call(lib, K, rhs, lead=12)
    assert error == 0
    assert np.allclose(x, np.linalg.solve(K, rhs), rtol=1e-9, atol=1e-9)
    ev = np.linalg.eigvalsh(K)
    assert (pos, neg) == (int(np.sum(ev > 0)), int(np.sum(ev < 0)))
    assert lib.santos_kkt_errors() == 0 and lib.santos_kkt_profile_used() == 1      # no pivoting was needed


def _avx2() -> bool:
    """This machine's CPU has AVX2 (Linux's /proc/cpuinfo)."""
    try:
        return " avx2" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


@needs_cc
@pytest.mark.skipif(not (sys.platform == "linux" and platform.machine() == "x86_64" and _avx2()),
                    reason="kkt.c's AVX2 clone is built for x86-64 Linux and runs where the CPU has AVX2")
def test_the_avx2_clone_gives_the_default_ones_numbers_to_the_bit(monkeypatch, tmp_path):
    lib = _lib(monkeypatch)                                # the clone this CPU gets: AVX2's (where GCC built it)
    source = Path(linsol.__file__).with_name("kkt.c").read_text()
    path = tmp_path / "kkt_default.so"
    compiled.compile_source(source, path, (*linsol.FLAGS, "-DSANTOS_KKT_ONE_TARGET"), compiled.compiler())
    default = _typed(ctypes.CDLL(str(path)))
    for seed in range(4):                  # supports from 3 to 40 control points: the loops' remainders and lanes
        rng = np.random.default_rng(seed)
        K = _kkt(rng, lead=40, blocks=(12, 6, 30, 2, 20, 8) * 3, coupled=(3, 9, 24, 40)[seed])
        K[:40, :40] -= (0.0, 30.0)[seed % 2] * np.eye(40)     # and a convexified dense part
        rhs = rng.standard_normal(K.shape[0])
        ours = _call(lib, K, rhs, lead=40, convexify=seed % 2 == 1, repeat=2)
        theirs = _call(default, K, rhs, lead=40, convexify=seed % 2 == 1, repeat=2)
        assert ours[:3] == theirs[:3] and ours[0] == 0
        assert np.array_equal(ours[3], theirs[3])
        if seed % 2 == 0:                                   # (convexified: the solution of a perturbed matrix)
            assert np.allclose(K @ ours[3], rhs, atol=1e-6)


@needs_cc
def test_an_indefinite_leading_block_gives_the_inertia_ipopt_corrects(monkeypatch):
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(7)
    K = _kkt(rng)
    K[:12, :12] -= 30.0 * np.eye(12)                    # a nonconvex Hessian: IPOPT needs to see more negatives
    error, pos, neg, x = _call(lib, K, np.ones(K.shape[0]), lead=12)
    ev = np.linalg.eigvalsh(K)
    assert error == 0 and (pos, neg) == (int(np.sum(ev > 0)), int(np.sum(ev < 0)))
    assert np.allclose(K @ x, 1.0, atol=1e-8)


def _inertia(K: np.ndarray) -> tuple[int, int]:
    ev = np.linalg.eigvalsh(K)
    return int(np.sum(ev > 0)), int(np.sum(ev < 0))


@needs_cc
def test_convexifying_regularises_the_control_points_by_ipopts_rules_to_the_inertia_it_wants(monkeypatch):
    """Where the Schur complement on the control points is indefinite, the library adds delta to their diagonal
    (the first of 1e-4, 1e-2, 1, ... that gives the inertia IPOPT wants, then from a third of the last one, up by 8)
    and solves that matrix; without convexification it reports the inertia for IPOPT to perturb."""
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(7)
    K = _kkt(rng)
    wanted = _inertia(K)                                 # a positive definite Hessian: the inertia IPOPT wants
    K[:12, :12] -= 30.0 * np.eye(12)                    # now a nonconvex one
    lead = np.zeros(K.shape[0])
    lead[:12] = 1.0
    assert _inertia(K) != wanted
    rhs = rng.standard_normal(K.shape[0])
    deltas: list[float] = []
    error, pos, neg, x = _call(lib, K, rhs, lead=12, convexify=True, deltas=deltas, repeat=3)
    assert error == 0 and (pos, neg) == wanted
    first = deltas[0]
    assert first in [1e-4 * 100.0 ** k for k in range(6)]
    assert _inertia(K + np.diag(first * lead)) == wanted and _inertia(K + np.diag(first / 100 * lead)) != wanted
    for before, d in zip(deltas, deltas[1:]):          # the next ones start from a third of the last
        third = before / 3
        assert d == pytest.approx(third if _inertia(K + np.diag(third * lead)) == wanted else third * 8, rel=1e-12)
    assert np.allclose(x, np.linalg.solve(K + np.diag(deltas[-1] * lead), rhs), rtol=1e-9, atol=1e-9)
    # without: the true inertia, the unperturbed solution
    deltas.clear()
    error, pos, neg, x = _call(lib, K, rhs, lead=12, deltas=deltas)
    assert error == 0 and (pos, neg) == _inertia(K) and deltas == [0.0]
    assert np.allclose(x, np.linalg.solve(K, rhs), rtol=1e-9, atol=1e-9)


@needs_cc
def test_convexifying_never_hides_a_wrong_inertia_outside_the_control_points(monkeypatch):
    """A local block with a negative curvature (which the prediction's NLPs do not have: their split variables carry
    the barrier's positive diagonal) keeps its extra negative eigenvalue: the counts are those of the matrix solved,
    for IPOPT to perturb."""
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(5)
    K = _kkt(rng)
    wanted = _inertia(K)
    K[:12, :12] -= 30.0 * np.eye(12)
    K[12, 12] = -abs(K[12, 12]) - 50.0                  # the first local block's first variable
    lead = np.zeros(K.shape[0])
    lead[:12] = 1.0
    rhs = rng.standard_normal(K.shape[0])
    deltas: list[float] = []
    error, pos, neg, x = _call(lib, K, rhs, lead=12, convexify=True, deltas=deltas)
    solved = K + np.diag(deltas[0] * lead)
    assert error == 0 and (pos, neg) == _inertia(solved) and neg > wanted[1]
    assert np.allclose(x, np.linalg.solve(solved, rhs), rtol=1e-9, atol=1e-9)


@needs_cc
def test_a_zero_pivot_in_the_profile_falls_back_to_pivoting(monkeypatch):
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(11)
    K = _kkt(rng)
    K[10, :] = K[:, 10] = K[11, :] = K[:, 11] = 0.0      # two leading unknowns coupled to each other alone, with
    K[10, 11] = K[11, 10] = 1.0                          # zero diagonals: whichever comes first is a zero pivot
    rhs = rng.standard_normal(K.shape[0])
    error, pos, neg, x = _call(lib, K, rhs, lead=12)
    ev = np.linalg.eigvalsh(K)
    assert error == 0 and lib.santos_kkt_profile_used() == 0
    assert (pos, neg) == (int(np.sum(ev > 0)), int(np.sum(ev < 0)))
    assert np.allclose(x, np.linalg.solve(K, rhs), rtol=1e-8, atol=1e-8)


@needs_cc
def test_a_singular_matrix_and_a_structure_it_is_not_for_are_reported(monkeypatch):
    lib = _lib(monkeypatch)
    rng = np.random.default_rng(3)
    K = _kkt(rng)
    K[14, :] = K[:, 14] = 0.0                            # an unknown in no equation: singular
    error, *_ = _call(lib, K, np.ones(K.shape[0]), lead=12)
    assert error == -4 and lib.santos_kkt_errors() == 0  # singular: IPOPT's business (it perturbs), not a failure
    dense = np.ones((80, 80)) + 80 * np.eye(80)          # one local block of 80 unknowns (lead 0): not its structure
    error, *_ = _call(lib, dense, np.ones(80), lead=0)
    assert error == -11 and lib.santos_kkt_errors() == 1


@needs_cc
def test_structured_and_mumps_predict_the_same_motion(monkeypatch):
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "structured")
    structured = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "mumps")
    mumps = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    assert structured.solver["linear_solver"] == "structured" and mumps.solver["linear_solver"] == "mumps"
    assert structured.solver["success"] and mumps.solver["success"]
    assert abs(structured.total_J - mumps.total_J) < 1e-3 * mumps.total_J
    assert np.allclose(structured.q, mumps.q, atol=2e-3)


@needs_cc
def test_a_solve_whose_structure_does_not_fit_is_solved_again_with_mumps(monkeypatch):
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "structured")
    real = linsol.Structured.set_lead
    monkeypatch.setattr(linsol.Structured, "set_lead",                  # no leading unknowns: one
                        lambda self, n, convexify=False: real(self, 0, convexify))
    # huge block
    r = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    assert r.solver["success"] and r.solver["linear_solver"] == "mumps"


@needs_cc
def test_each_cache_folder_has_its_own_copy_and_each_problem_keeps_its_own(tmp_path, monkeypatch):
    """A problem keeps the library it was built with: the leading count goes to that copy. A fixed start posture
    (fewer free control points, the same problem shape) in one cache folder, then a free one in another."""
    monkeypatch.setenv("SANTOS_LINEAR_SOLVER", "structured")
    monkeypatch.setenv("SANTOS_CACHE_DIR", str(tmp_path / "a"))
    free = Predictor().predict(Task.from_dict(QUICK), assessment=False)
    fixed_task = {**QUICK, "initial_posture": [float(v) for v in free.q[0]]}
    results = []
    for folder, task in (("a", fixed_task), ("b", QUICK), ("a", QUICK)):
        monkeypatch.setenv("SANTOS_CACHE_DIR", str(tmp_path / folder))
        results.append(Predictor().predict(Task.from_dict(task), assessment=False))
    assert [r.solver["linear_solver"] for r in results] == ["structured"] * 3
    assert all(r.solver["success"] for r in results)
    assert results[1].total_J == pytest.approx(free.total_J, rel=1e-9)
    assert results[2].total_J == pytest.approx(free.total_J, rel=1e-9)



def test_without_a_compiler_mumps_serves(tmp_path):
    r = predict_cli(tmp_path, {"SANTOS_LINEAR_SOLVER": "auto", "SANTOS_CACHE_DIR": str(tmp_path / "cache"),
                        "CC": str(tmp_path / "no-cc")})
    assert r.returncode == 0, r.stderr
    solver = json.loads((tmp_path / "r.json").read_text())["solver"]
    assert solver["success"] and solver["linear_solver"] == "mumps"


@needs_cc
def test_with_a_compiler_the_command_line_uses_the_structured_solver(tmp_path):
    r = predict_cli(tmp_path, {"SANTOS_LINEAR_SOLVER": "auto", "SANTOS_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "r.json").read_text())["solver"]["linear_solver"] == "structured"
    assert list((tmp_path / "cache" / "kernels").glob("kkt-*"))       # compiled once, into the cache


def test_a_bad_linear_solver_mode_is_an_input_error(tmp_path):
    r = predict_cli(tmp_path, {"SANTOS_LINEAR_SOLVER": "fastest"})
    assert r.returncode == 2 and "SANTOS_LINEAR_SOLVER='fastest'" in r.stderr and "auto, structured, mumps" in r.stderr
    assert not (tmp_path / "r.json").exists()
