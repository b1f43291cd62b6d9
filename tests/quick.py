# SPDX-License-Identifier: GPL-3.0-or-later
"""A task small enough for tests that solve for real (1 s, 21 samples, 6 control points), and the command line
run on it in a child process with extra environment variables (test_compiled.py, test_linsol.py)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
QUICK = {"schema": "santos-task/1", "name": "reach", "duration": 1.0, "time_step": 0.05,
         "waypoints": [{"time": 0.0, "position": [0.30, 0.0, 0.30]}, {"time": 1.0, "position": [0.35, 0.25, 0.25]}],
         "loads": [{"link": 21, "point": "grip", "mass": 2.0}], "options": {"control_points": 6}}


def predict_cli(tmp_path: Path, env: dict) -> subprocess.CompletedProcess:
    """`python -m solver predict` of QUICK into tmp_path / "r.json", with `env` over this process's environment."""
    task = tmp_path / "task.json"
    task.write_text(json.dumps(QUICK))
    return subprocess.run([sys.executable, "-m", "solver", "predict", str(task), "-o", str(tmp_path / "r.json"),
                           "--quiet"], cwd=ROOT, capture_output=True, text=True, env={**os.environ, **env})
