# SPDX-License-Identifier: GPL-3.0-or-later
"""IPOPT's linear solver for the prediction's NLPs: the structured block elimination of kkt.c where it is
compiled, else MUMPS.

kkt.c knows the KKT system's structure: the free control points lead and couple to everything, every other
unknown sits in a small local block. It eliminates those blocks onto the control points and factorises the small
dense system left, about 3 ms per factorisation of a paper example's full grid against MUMPS's 13-16 ms, with
exact inertia counts for IPOPT (docs/performance.md). IPOPT loads it through its Pardiso interface.

The library is compiled once per machine into the kernels' cache folder (compiled.cache_dir()), named by a
sha256 of its source, the compiler's identity, the flags and the platform, and loaded into this process. The mode
is SANTOS_LINEAR_SOLVER:
    auto        (default) the structured solver where a C compiler exists (compiled on first use, about 1 s,
                then cached), else MUMPS, silently;
    structured  the structured solver, or an error where it cannot be compiled (benchmarks, tests);
    mumps       always MUMPS.
The two give the same optima on the paper's examples (to 0.01 J). The structured solver also corrects a wrong
inertia on the control points itself (kkt.c, "convexification"; ocp/nlp.py CONVEXIFY picks the solves), where IPOPT
would factorise the whole matrix again with its own perturbation: one factorisation an iteration instead of two,
other iterates than MUMPS's.
A solve whose KKT system does not have the structure (kkt.c reports it) is solved again with MUMPS (ocp/nlp.py).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import platform
import sys
import threading
from pathlib import Path
from typing import Any

from . import compiled

__all__ = ["mode", "structured", "Structured", "name", "MODES", "FLAGS"]

MODES = ("auto", "structured", "mumps")
FLAGS = ("-O3", "-std=c11", "-ffp-contract=off", "-shared", "-fPIC")   # kkt.c: no fused multiply-adds
VERSION = 3                                    # santos_kkt_version() of kkt.c
# residual_ratio_max and residual_ratio_singular of a convexifying solve (Structured.ipopt_options)
CONVEX_RESIDUAL = (0.5, 0.9)
_SOURCE = Path(__file__).with_name("kkt.c")
_lock = threading.Lock()


def mode() -> str:
    """SANTOS_LINEAR_SOLVER, checked."""
    return compiled.env_mode("SANTOS_LINEAR_SOLVER", MODES)


def _path(source: bytes, cc: tuple[str, str]) -> Path:
    h = hashlib.sha256()
    for part in (source, cc[1].encode(), " ".join(FLAGS).encode(), sys.platform.encode(), platform.machine().encode()):
        h.update(part)
        h.update(b"\0")
    ext = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"
    return compiled.cache_dir() / f"kkt-{h.hexdigest()[:32]}{ext}"


class Structured:
    """The compiled structured solver, loaded: its IPOPT options, and the calls that go with a solve. An NLP keeps
    the one it was built with (another cache folder loads another copy, with its own per-thread settings)."""

    def __init__(self, path: Path, dll: ctypes.CDLL) -> None:
        self.path, self._dll = path, dll
        dll.santos_kkt_lead.argtypes = [ctypes.c_int]
        dll.santos_kkt_lead.restype = None
        dll.santos_kkt_errors.restype = ctypes.c_int
        dll.santos_kkt_convexify.argtypes = [ctypes.c_int]
        dll.santos_kkt_convexify.restype = None

    def ipopt_options(self, convexify: bool = False) -> dict[str, Any]:
        """IPOPT's options for this library. Its solves leave residuals of about 1e-11 (relative) on the paper's
        examples, so IPOPT need not refine every one (min_refinement_steps 0; it still refines where the residual
        is above residual_ratio_max): half the back-solves, the same iterations and optima (docs/performance.md).
        convexify: for solves that convexify on the control points (set_lead), whose steps solve the perturbed
        matrix: IPOPT's residual ratio (its residual over the right-hand side's size, below 1) then measures the
        perturbation, so it refines only above CONVEX_RESIDUAL[0] and calls the matrix singular only above [1]."""
        opts: dict[str, Any] = {"linear_solver": "pardiso", "pardisolib": str(self.path), "min_refinement_steps": 0}
        if convexify:
            opts.update(residual_ratio_max=CONVEX_RESIDUAL[0], residual_ratio_singular=CONVEX_RESIDUAL[1])
        return opts

    def set_lead(self, n: int, convexify: bool = False) -> None:
        """The next IPOPT solve in this thread has `n` leading unknowns (the free control points); clears the
        error count. convexify: where the reduced Hessian on the control points is not positive definite, the
        library regularises their diagonal itself (kkt.c) instead of reporting the inertia for IPOPT to perturb
        the whole matrix; the solver must then have ipopt_options(convexify=True)."""
        self._dll.santos_kkt_lead(int(n))
        self._dll.santos_kkt_convexify(int(bool(convexify)))

    def errors(self) -> int:
        """Failed calls in this thread since set_lead (a KKT structure this solver is not for)."""
        return int(self._dll.santos_kkt_errors())


@functools.lru_cache(maxsize=8)
def _load(cc: tuple[str, str] | None, cache: str) -> Structured | str:
    """The library, or why there is none."""
    if cc is None:
        return "no C compiler found (set CC, or install cc, gcc or clang)"
    source = _SOURCE.read_bytes()
    path = _path(source, cc)
    try:
        if not path.is_file():
            compiled.compile_source(source.decode(), path, FLAGS, cc)
        dll = ctypes.CDLL(str(path))
        if dll.santos_kkt_version() != VERSION:
            return f"{path.name} is not version {VERSION} of kkt.c"
    except (OSError, RuntimeError) as e:
        return str(e)
    return Structured(path, dll)


def structured() -> Structured | None:
    """The structured solver in this mode, or None for MUMPS; raises RuntimeError in "structured" mode without
    it."""
    m = mode()
    if m == "mumps":
        return None
    with _lock:
        found = _load(compiled.compiler(), str(compiled.cache_dir()))
    if isinstance(found, str):
        if m == "structured":
            raise RuntimeError(f"SANTOS_LINEAR_SOLVER=structured, but the structured solver is unavailable: {found}")
        return None
    return found


def name() -> str:
    """The linear solver that new NLPs use: "structured" or "mumps"."""
    return "structured" if structured() is not None else "mumps"
