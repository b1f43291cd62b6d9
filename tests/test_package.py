# SPDX-License-Identifier: GPL-3.0-or-later
"""Repository rules: lazy extension entry, a bpy-free solver with relative imports, manifest, CLI, quick start."""
from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOLVER_FILES = sorted((ROOT / "solver").rglob("*.py"))


def test_root_init_is_lazy():
    tree = ast.parse((ROOT / "__init__.py").read_text())
    top_level_imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert top_level_imports == []
    spec = importlib.util.spec_from_file_location("santos_ergonomics_probe", ROOT / "__init__.py",
                                                  submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(module.register) and callable(module.unregister)
    assert "santos_ergonomics_probe.santos_addon" not in sys.modules


@pytest.mark.parametrize("path", SOLVER_FILES, ids=lambda p: p.name)
def test_solver_never_imports_bpy_and_imports_itself_relatively(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                assert alias.name.split(".")[0] not in ("bpy", "solver", "santos_addon"), (path, alias.name)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            assert node.module.split(".")[0] not in ("bpy", "solver", "santos_addon"), (path, node.module)


SWEEP_ONLY = ("dask", "distributed", "tqdm", "matplotlib")


@pytest.mark.parametrize("path", [p for p in SOLVER_FILES if "sweep" not in p.relative_to(ROOT).parts],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_only_the_sweep_imports_its_extra(path):
    """Dask, tqdm and matplotlib are the `sweep` extra: the solver the extension bundles never imports them."""
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
        for name in names:
            assert name.split(".")[0] not in SWEEP_ONLY, (path, name)


def test_manifest():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    for key in ("schema_version", "id", "name", "tagline", "version", "type", "maintainer", "license",
                "blender_version_min"):
        assert key in m, key
    assert m["id"].isidentifier() and "__" not in m["id"] and not m["id"].startswith("_")
    assert len(m["tagline"]) <= 64 and m["tagline"][-1].isalnum()
    assert m["type"] == "add-on"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", m["blender_version_min"]) and m["blender_version_min"] >= "4.2.0"
    assert "/tests/" in m["build"]["paths_exclude_pattern"]
    assert "GNU GENERAL PUBLIC LICENSE" in (ROOT / "LICENSE").read_text()[:200]
    assert "Version 3" in (ROOT / "LICENSE").read_text()[:200]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_cli_summary_and_dh():
    r = _run()
    assert r.returncode == 0, r.stderr
    assert "21 DOF" in r.stdout and "elbow_flexion" in r.stdout and "% of limit" in r.stdout
    r = _run("dh")
    assert r.returncode == 0 and r.stdout.count("\n") == 23


def test_cli_bad_rig_is_exit_2(tmp_path):
    r = _run("--rig", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "rig file not found" in r.stderr and r.stdout == ""
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "rigs" / "santos21.toml").read_text().replace("lower = -20.0", "lower = 30.0", 1))
    r = _run("--rig", str(bad))
    assert r.returncode == 2
    assert "joint 1 (spine1_lateral_bending): lower limit 30 deg is above upper limit 20 deg" in r.stderr


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    quick = readme.split("## Quick start")[1].split("\n## ")[0]
    commands = re.findall(r"^\s*(make \w+)\s*$", quick, flags=re.M)
    assert commands == ["make demo", "make test"]
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.strip().startswith("#") and not line.startswith("set ")]
    assert ci[-1] == "make test"
