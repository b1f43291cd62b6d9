# SPDX-License-Identifier: GPL-3.0-or-later
"""Kernels as compiled C, cached on disk and loaded with casadi.external: the same numbers as the CasADi VM
(bit for bit, tests/test_compiled.py), at 2-4x the speed of the Hessian and Jacobian kernels, and again 2.4-2.5x
where the CPU has AVX2 (batched.py: a library evaluates batched.LANES samples per call). The start guess's holding
problems get their IPOPT derivatives the same way, one evaluation a call (solver/ik.py; their recipe holds the
factory call that derives them).

A kernel's library lives in the user cache folder (cache_dir()), named by a sha256 of what it is derived from
(its base function, serialized), of the derivation code (kernels.py, batched.py), CasADi's version, the compiler's identity,
the flags and the platform: any change gives a new file, never a stale one. The mode is SANTOS_KERNELS:
    auto      (default) use a cached library; where none is cached and a C compiler exists, compile it in a
              detached background process (niced, one kernel after another) while the VM serves this solve;
    compiled  compile what is missing now and wait (benchmarks, tests);
    vm        never compile, never load: the CasADi VM only.
Where no compiler exists (CC, else cc, gcc or clang on PATH; Windows and macOS often have none) the VM serves,
silently. -O1: -O2 compiles 10x longer for nothing more (docs/performance.md).
"""
from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from . import batched

__all__ = ["kernels", "available", "cache_dir", "compiler", "mode", "library", "compile_now", "compile_source", "FLAGS",
           "MODES"]

# -ffp-contract=off: no fused multiply-adds, whatever the compiler's default, so that the C rounds as the VM does
FLAGS = ("-O1", "-ffp-contract=off", "-shared", "-fPIC")
MODES = ("auto", "compiled", "vm")
STALE_LOCK_S = 900.0           # a compile lock older than this was left by a compile that died
# a kernel's C source older than this was left by a compile that was killed (each job removes its own source when
# it ends; a queued one, waiting for the compiles before it, is minutes old): 10 MB for the Hessian's
ORPHAN_SOURCE_S = 86400.0
_JOB = Path(__file__).with_name("cc_job.py")
_DERIVATION = hashlib.sha256(b"".join(Path(__file__).with_name(f).read_bytes()
                                      for f in ("kernels.py", "batched.py"))).hexdigest()
_loaded: dict[Path, ca.Function] = {}
_lock = threading.Lock()


def env_mode(variable: str, modes: tuple[str, ...]) -> str:
    """The environment variable's mode (the first of `modes` where unset); ValueError naming it otherwise."""
    value = os.environ.get(variable, modes[0]).strip().lower() or modes[0]
    if value not in modes:
        raise ValueError(f"{variable}={value!r}: expected one of {', '.join(modes)}")
    return value


def mode() -> str:
    """SANTOS_KERNELS, checked."""
    return env_mode("SANTOS_KERNELS", MODES)


def cache_dir() -> Path:
    """The folder of compiled kernels: SANTOS_CACHE_DIR/kernels, else the platform's user cache folder."""
    root = os.environ.get("SANTOS_CACHE_DIR")
    if root:
        return Path(root) / "kernels"
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "santos-ergonomics" / "kernels"


@functools.lru_cache(maxsize=4)
def _compiler(cc_env: str | None, path: str | None) -> tuple[str, str] | None:
    cc = cc_env or next((found for name in ("cc", "gcc", "clang") if (found := shutil.which(name, path=path))), None)
    if not cc:
        return None
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0 or not out.stdout.strip():
        return None
    return cc, out.stdout.strip().splitlines()[0]


def compiler() -> tuple[str, str] | None:
    """(the C compiler's path, its version line), or None where there is none (CC, else cc, gcc, clang)."""
    return _compiler(os.environ.get("CC") or None, os.environ.get("PATH"))


def library(name: str, recipe: str, cc: tuple[str, str]) -> Path:
    """Where kernel `name` derived from `recipe` and compiled by `cc` lives in the cache."""
    ext = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"
    return cache_dir() / f"{name}-{_digest(name, recipe, cc[1])}{ext}"


@functools.lru_cache(maxsize=256)
def _digest(name: str, recipe: str, compiler_version: str) -> str:
    """The content key of a kernel's library: hashed once per process and recipe (a holding solve looks its three
    kernels up at each of a path's 77 samples: 60 ms of hashing before)."""
    h = hashlib.sha256()
    for part in (name, recipe, _DERIVATION, ca.__version__, compiler_version, " ".join(FLAGS), sys.platform,
                 platform.machine()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def available(name: str, recipe: str) -> bool:
    """Whether kernel `name`'s compiled library is cached (and would be used in this mode)."""
    if mode() == "vm" or (cc := compiler()) is None:
        return False
    return library(name, recipe, cc).is_file()


def _load(path: Path, name: str) -> ca.Function:
    with _lock:
        if path not in _loaded:
            _loaded[path] = ca.external(name, str(path))
        return _loaded[path]


Wanted = dict[str, tuple[str, Callable[[], ca.Function], tuple[bool, ...] | None]]


def kernels(wanted: Wanted) -> dict[str, ca.Function]:
    """The kernels of `wanted` ({name: (recipe, build, per-sample inputs)}) whose compiled C is cached, loaded:
    each evaluates batched.LANES samples per call (ocp/batched.py), or, where the per-sample inputs are None, one
    evaluation a call (CasADi's own C of the function). In "auto" mode a missing one is compiled in the background
    for a later build; in "compiled" mode, all missing now, in parallel. A library that will not load is dropped
    (the VM serves)."""
    m = mode()
    if m == "vm" or (cc := compiler()) is None:
        return {}
    paths = {name: library(name, recipe, cc) for name, (recipe, _, _) in wanted.items()}
    missing = [name for name, path in paths.items() if not path.is_file()]
    if missing and m == "compiled":
        compile_now([(wanted[name][1](), wanted[name][2], paths[name]) for name in missing], cc)
        missing = []
    for name in missing:        # "auto": this build runs on what was cached when it began, the VM for the rest
        _compile_in_background(wanted[name][1], wanted[name][2], paths[name], cc)
    found = {}
    for name, path in paths.items():
        if name not in missing and path.is_file():
            try:
                found[name] = _load(path, name)
            except RuntimeError:
                path.unlink(missing_ok=True)
    return found


def _plain(fn: ca.Function) -> str:
    """CasADi's own C of fn: a library exporting fn.name(), one evaluation a call."""
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    return gen.dump()


def _source(fn: ca.Function, per_sample: tuple[bool, ...] | None, folder: Path) -> Path:
    """The library's C source of fn (batched.source, or _plain where per_sample is None) in a new file of
    `folder`, named like the kernel's function names (letters and digits after the kernel's name and one
    underscore: CasADi's Function::check_name refused a double or trailing one when the file's name was the
    code's)."""
    while True:
        src = str(folder / f"{fn.name()}_{uuid.uuid4().hex}.c")
        try:
            os.close(os.open(src, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            break
        except FileExistsError:
            continue
    try:
        Path(src).write_text(batched.source(fn, per_sample) if per_sample is not None else _plain(fn),
                             encoding="utf-8")
    except BaseException:
        Path(src).unlink(missing_ok=True)
        raise
    return Path(src)


def compile_now(jobs: list[tuple[ca.Function, tuple[bool, ...] | None, Path]], cc: tuple[str, str] | None = None
                ) -> None:
    """Compile each (function, its per-sample inputs, library path) now, in parallel, and wait; raises
    RuntimeError on a failure."""
    cc = cc or compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC, or install cc, gcc or clang)")
    procs = []
    for fn, per_sample, path in jobs:
        path.parent.mkdir(parents=True, exist_ok=True)
        src = _source(fn, per_sample, path.parent)
        procs.append((subprocess.Popen([sys.executable, "-I", str(_JOB), cc[0], str(src), str(path), *FLAGS],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE), path))
    failed = []
    for proc, path in procs:
        err = proc.communicate()[1].decode(errors="replace").strip()
        if proc.returncode != 0 or not path.is_file():
            failed.append(f"{path.name}: {err[-400:] or f'exit code {proc.returncode}'}")
    if failed:
        raise RuntimeError("compiling kernels failed: " + "; ".join(failed))


def compile_source(text: str, path: Path, flags: tuple[str, ...], cc: tuple[str, str]) -> None:
    """Compile the C source `text` into the library `path` now and wait (cc_job.py: atomic, so processes that
    compile the same library at once each leave a whole file); raises RuntimeError on a failure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    src = path.parent / f"{path.stem}_{uuid.uuid4().hex}.c"
    src.write_text(text, encoding="utf-8")
    try:
        run = subprocess.run([sys.executable, "-I", str(_JOB), cc[0], str(src), str(path), *flags],
                             stdin=subprocess.DEVNULL, capture_output=True)
    except OSError as e:
        src.unlink(missing_ok=True)
        raise RuntimeError(f"compiling {path.name} failed: {e}") from e
    if run.returncode != 0 or not path.is_file():
        err = run.stderr.decode(errors="replace").strip()
        raise RuntimeError(f"compiling {path.name} failed: {err[-400:] or f'exit code {run.returncode}'}")


def _remove_orphans(folder: Path) -> None:
    """Remove the C sources in `folder` older than ORPHAN_SOURCE_S (left by compiles that were killed)."""
    now = time.time()
    for src in folder.glob("*.c"):
        try:
            if now - src.stat().st_mtime > ORPHAN_SOURCE_S:
                src.unlink()
        except OSError:
            continue                           # gone already, or not ours to remove


def _compile_in_background(build: Callable[[], ca.Function], per_sample: tuple[bool, ...] | None, path: Path,
                           cc: tuple[str, str]) -> None:
    """Start a detached, niced compile of build() into `path` unless one is under way (its lock file). Sources that
    killed compiles left in the folder go first."""
    lock = path.with_suffix(".lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_orphans(path.parent)
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except OSError:
        return                                 # under way elsewhere, or the cache is not writable: the VM serves
    os.close(fd)
    try:
        src = _source(build(), per_sample, path.parent)
        kwargs: dict = ({"creationflags": subprocess.DETACHED_PROCESS | subprocess.CREATE_NEW_PROCESS_GROUP}
                        if sys.platform == "win32" else {"start_new_session": True})
        subprocess.Popen([sys.executable, "-I", str(_JOB), "--nice", "--lock", str(lock),
                          "--serial", str(path.parent / "compile.serial"), cc[0], str(src),
                          str(path), *FLAGS], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, close_fds=True, **kwargs)
    except (OSError, RuntimeError):
        lock.unlink(missing_ok=True)
