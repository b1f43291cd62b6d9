# SPDX-License-Identifier: GPL-3.0-or-later
"""Design sweeps: every body of a list against every variant of a task, solved on Dask (`python -m solver sweep`).

`spec.py` reads the sweep file (santos-sweep/1) into its cases, `case.py` solves one case on a worker and keeps
its files, `run.py` runs the cases on a local or an existing Dask cluster, `report.py` writes summary.csv,
accommodation.csv and the plots. Dask, tqdm and matplotlib are the `sweep` extra: nothing else in the solver,
and nothing in the Blender extension, imports them.
"""
from .spec import SCHEMA, Accommodation, Case, Sweep, SweepError

__all__ = ["SCHEMA", "Sweep", "SweepError", "Case", "Accommodation"]
