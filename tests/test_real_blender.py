# SPDX-License-Identifier: GPL-3.0-or-later
"""The real-Blender tier: Debian trixie's Blender 4.3 (Python 3.13, numpy 2) in a debootstrap chroot
(tools/real_blender.py, cached between runs). Installs the built linux zip with `blender --command extension
install-file`, runs the batch command under --background, and takes a screenshot of the full GUI under Xvfb; on the
same system without numpy (as Debian installs its blender package), the extension registers and says what is missing.
Needs root (debootstrap, chroot); the first run provisions the chroot (about 5 minutes)."""
from __future__ import annotations

import csv
import importlib.util
import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "solver" / "examples"

_spec = importlib.util.spec_from_file_location("real_blender", ROOT / "tools" / "real_blender.py")
rb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rb)

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="the real-Blender tier needs root (debootstrap, chroot)")


@pytest.fixture(scope="module")
def blender(extension_zip):
    """The chroot, mounted, with the extension installed into a fresh user folder."""
    rb.provision()
    with rb.mounted():
        ws = rb.workspace("santos-test-tier")
        r = rb.install_extension(ws, extension_zip)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "Installed" in r.stdout + r.stderr
        yield ws


def test_real_blender_is_the_debian_43_build(blender):
    r = rb.run(["blender", "--background", "--factory-startup", "--python-expr",
                "import sys, numpy, bpy; print('VERSION', bpy.app.version_string, sys.version_info[:2], numpy.__version__)"])
    line = next(x for x in r.stdout.splitlines() if x.startswith("VERSION"))
    assert "4.3" in line and "(3, 13)" in line


def test_batch_command_in_background_writes_valid_outputs(blender):
    ws = blender
    r = rb.batch(ws, [str(EXAMPLES / "biceps_curl_1kg.json"), str(ws / "missing_task.json")], render="animation",
                 extra=["--blend"])
    log = r.stdout + r.stderr
    assert r.returncode == 1, log                       # the missing task failed, the curl did not
    assert "[1/2] biceps_curl_1kg.json" in log and "FAILED: task file not found" in log
    out = ws / "out" / "biceps_curl_1kg"
    res = json.loads((out / "result.json").read_text())
    assert res["schema"] == "santos-result/1" and res["solver"]["success"]
    assert res["metabolic"]["total_J"] == pytest.approx(224.80, rel=0.005)
    assert (out / "result.csv").read_text().splitlines()[0].startswith("time_s")
    frames = sorted((out / "frames").glob("frame_*.png"))
    assert len(frames) == 49
    for img in (out / "contact_sheet.png", out / "frames" / "key_000.png", frames[len(frames) // 2]):
        assert rb.image_stddev(img) > 0.05, f"{img.name} looks blank"
    movie = out / "biceps_curl_1kg.mp4"
    assert movie.stat().st_size > 20_000 and movie.read_bytes()[4:8] == b"ftyp"
    assert (out / "biceps_curl_1kg.blend").stat().st_size > 100_000
    rows = list(csv.DictReader((ws / "out" / "summary.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert float(rows[0]["energy_J"]) == pytest.approx(224.80, rel=0.005)
    assert "not found" in rows[1]["reason"]


def test_python_expr_front_end_shares_the_batch(blender):
    """The classic pipeline form: --background --python-expr ... -- ARGS runs the same batch."""
    import shutil
    ws = blender
    (ws / "tasks").mkdir(exist_ok=True)
    shutil.copy2(EXAMPLES / "lever_pull_10N.json", ws / "tasks" / "lever_pull_10N.json")
    expr = "from bl_ext.user_default.santos_ergonomics.santos_addon import batch; batch.run_from_sys_argv()"
    r = rb.run(["blender", "--background", "--python-expr", expr, "--", rb.inside(ws / "tasks" / "lever_pull_10N.json"),
                "--out", rb.inside(ws / "out_expr"), "--render", "none"], env=rb.blender_env(ws), timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((ws / "out_expr" / "lever_pull_10N" / "result.json").read_text())
    assert res["solver"]["success"] and res["metabolic"]["total_J"] == pytest.approx(200.82, rel=0.005)


def test_full_gui_with_the_santos_tab_and_heat_map(blender, tmp_path):
    ws = blender
    result = ws / "out" / "biceps_curl_1kg" / "result.json"
    if not result.exists():                              # this test alone: make the result first
        assert rb.batch(ws, [str(EXAMPLES / "biceps_curl_1kg.json")], render="none").returncode == 0
    shot = tmp_path / "gui.png"
    log = rb.gui_screenshot(ws, result, shot)
    assert "SANTOS_GUI_TAB Santos MISSING_NUMPY_PANEL False" in log and "SANTOS_GUI_FAILED" not in log, log[-3000:]
    assert "Traceback" not in log, log[-3000:]        # the Santos panels drew without a Python error
    assert shot.stat().st_size > 50_000
    assert rb.image_stddev(ws / "shot.png") > 0.05


NO_NUMPY_CHECK = """
import addon_utils, bpy
try:
    import numpy
    print("NUMPY_MISSING False")
except ImportError:
    print("NUMPY_MISSING True")
print("ENABLED", addon_utils.check("bl_ext.user_default.santos_ergonomics")[1])
print("PANEL", hasattr(bpy.types, "SANTOS_PT_missing_numpy"), "RIG_OPERATOR", hasattr(bpy.types, "SANTOS_OT_add_rig"))
"""


def test_without_numpy_the_extension_registers_and_says_how_to_get_it(extension_zip, tmp_path):
    """Debian's blender package does not pull in python3-numpy: the extension must still install and register, its
    Santos tab must say in plain words that numpy is missing and how to get it, and its command line likewise."""
    root = rb.provision_without_numpy()
    with rb.mounted(root):
        ws = rb.workspace("santos-no-numpy", root)
        r = rb.install_extension(ws, extension_zip)
        assert r.returncode == 0, r.stdout + r.stderr
        r = rb.run(["blender", "--background", "--python-expr", NO_NUMPY_CHECK], env=rb.blender_env(ws), root=root)
        out = r.stdout + r.stderr
        assert "NUMPY_MISSING True" in out and "ENABLED True" in out, out[-3000:]
        assert "PANEL True RIG_OPERATOR False" in out, out[-3000:]
        assert "sudo apt install python3-numpy" in out and "Traceback" not in out, out[-3000:]
        r = rb.run(["blender", "--background", "--command", "santos", "predict", "task.json", "--out", "out"],
                   env=rb.blender_env(ws), root=root)
        assert r.returncode == 1 and "sudo apt install python3-numpy" in r.stdout + r.stderr
        shot = tmp_path / "no_numpy.png"
        log = rb.gui_screenshot(ws, None, shot)
        assert "SANTOS_GUI_TAB Santos MISSING_NUMPY_PANEL True" in log and "Traceback" not in log, log[-3000:]
        assert rb.image_stddev(ws / "shot.png") > 0.05
