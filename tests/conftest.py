# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared fixtures: the default model (loaded once), a seeded random generator, and the Blender extension built
from this tree and installed into an isolated Blender user folder (the bpy module, no Blender binary).

The source tree is also importable as the package `santos_ergonomics` (as Blender imports the extension, under a
parent package), so the add-on's bpy-free modules and their relative imports of the solver work in tests."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

# One BLAS/OpenMP thread, as in the solver's own process (solver/__main__.py), and forced here: the tests assert
# which local optimum IPOPT reaches, so the linear algebra must not depend on the caller's thread settings.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"
# The CasADi VM kernels for the suite, in its own kernel cache: a background compile per load structure would
# load the two cores for minutes. tests/test_compiled.py sets its own mode and cache to test compiled kernels.
os.environ.setdefault("SANTOS_KERNELS", "vm")
os.environ.setdefault("SANTOS_CACHE_DIR", tempfile.mkdtemp(prefix="santos_cache_"))
# Blender's user folder (config, extensions) for the bpy tests: set before bpy is first imported
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="santos_blender_user_")

ROOT = Path(__file__).resolve().parent.parent
EXT_ID = "santos_ergonomics"
EXT_MODULE = f"bl_ext.user_default.{EXT_ID}"

import importlib.util  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

_spec = importlib.util.spec_from_file_location("santos_ergonomics", ROOT / "__init__.py",
                                               submodule_search_locations=[str(ROOT)])
sys.modules["santos_ergonomics"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sys.modules["santos_ergonomics"])

from solver import Model, load_model  # noqa: E402


@pytest.fixture(scope="session")
def model() -> Model:
    return load_model()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20061)


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The linux extension zip, built by tools/build_extension.py (which fetches the pinned wheels once)."""
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform", "linux-x64",
                        "--output-dir", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    (zip_path,) = out.glob("*.zip")
    return zip_path


@pytest.fixture(scope="session")
def santos(extension_zip: Path):
    """The add-on, installed from the built zip into the isolated user folder and enabled; disabled at the end
    (an operator left registered makes the bpy module hang at exit)."""
    import addon_utils
    import bpy

    assert bpy.ops.extensions.package_install_files(filepath=str(extension_zip), repo="user_default",
                                                    enable_on_install=True) == {'FINISHED'}
    mod = sys.modules.get(EXT_MODULE)
    assert mod is not None, "the extension did not enable"
    yield mod
    addon_utils.disable(EXT_MODULE, default_set=True)


@pytest.fixture
def scene(santos):
    """An empty scene, the add-on still enabled."""
    import bpy

    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    return bpy.context.scene


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config._santos_exitstatus = int(exitstatus)


def pytest_unconfigure(config: pytest.Config) -> None:
    """Guard against the bpy module's hang at interpreter exit (a known problem of the bpy wheel, docs/addon.md): once the
    summary is printed, leave at once with pytest's exit status."""
    if "bpy" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(getattr(config, "_santos_exitstatus", 0))
