# SPDX-License-Identifier: GPL-3.0-or-later
"""What a sweep produces from its case records: summary.csv, accommodation.csv and the plots (matplotlib, PNG).

summary.csv: a row per case, its inputs (body, each axis value) and outcomes. accommodation.csv: a row per design
point, which bodies the task accommodates (spec.Accommodation) and their share. Plots: per axis, the energy and
the worst percent capable against the axis, a line per body (the other axes at their middle value), the
strength bands shaded; and the accommodation map (the share of bodies over the first two axes, or each body over
the one axis).
"""
from __future__ import annotations

import csv
import io
import json
import math
import re
import textwrap
from pathlib import Path
from typing import Any

from ..fileio import atomic_path, atomic_write_text
from .spec import Sweep

__all__ = ["summary_rows", "accommodation_rows", "write_reports", "SUMMARY_OUTCOMES"]

SUMMARY_OUTCOMES = ("status", "failure", "energy_J", "peak_torque_pct", "peak_joint", "min_capable_pct",
                    "min_capable_joint", "min_capable_band", "rula_max", "rula_action_level", "l5s1_peak_N",
                    "l5s1_band", "solve_time_s", "iterations", "reason")
_FORMATS = {"energy_J": "{:.2f}", "peak_torque_pct": "{:.1f}", "min_capable_pct": "{:.2f}", "l5s1_peak_N": "{:.0f}"}


def _cell(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else "" if v is None else f"{v:g}" if isinstance(v, float) \
        else str(v)


def summary_rows(sweep: Sweep, records: dict, lost: dict) -> list[dict]:
    """A row per case of the sweep, in its order; a case with neither a record nor a reason is 'not solved'."""
    from ..bodies import Body
    bodies = {b.name: b for b in sweep.bodies if isinstance(b, Body)}
    rows = []
    for c in sweep.cases:
        b = bodies.get(c.body)
        row = {"case": c.id, "body": c.body, "sex": b.sex if b else "", "stature_m": f"{b.stature:.4f}" if b else "",
               "mass_kg": f"{b.mass:.2f}" if b else ""}
        row.update({p: _cell(v) for p, v in zip(sweep.axis_names, c.values)})
        row.update(dict.fromkeys(SUMMARY_OUTCOMES, ""))
        rec = records.get(c.id)
        if rec is None:
            row.update(status="no answer" if c.id in lost else "not solved", reason=lost.get(c.id, ""))
        else:
            row.update(status=rec["status"], failure=rec["failure"] or "", reason=rec["reason"],
                       solve_time_s=f"{rec['solve']['time_s']:.2f}", iterations=str(rec["solve"]["iterations"]))
            for k, v in (rec["outcomes"] or {}).items():
                row[k] = _FORMATS.get(k, "{}").format(v)
        rows.append(row)
    return rows


def accommodation_rows(sweep: Sweep, records: dict) -> list[dict]:
    """A row per design point: the bodies the task accommodates, those it does not (with why), and the share."""
    rows = []
    for k, values in enumerate(sweep.points):
        cases = [c for c in sweep.cases if c.point == k]
        yes, no, missing = [], [], []
        for c in cases:
            rec = records.get(c.id)
            if rec is None:
                missing.append(c.body)
                continue
            why = sweep.accommodation.problems(rec["outcomes"] if rec["status"] == "ok" else None)
            (no.append(f"{c.body} ({'; '.join(why)})") if why else yes.append(c.body))
        judged = len(yes) + len(no)
        row = {p: _cell(v) for p, v in zip(sweep.axis_names, values)}
        row.update(bodies=str(len(cases)), accommodated=str(len(yes)),
                   share_pct=f"{100 * len(yes) / judged:.1f}" if judged else "",
                   accommodated_bodies=" ".join(yes), not_accommodated=" ".join(no), not_solved=" ".join(missing))
        rows.append(row)
    return rows


def _csv(path: Path, rows: list[dict], fields: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def write_reports(sweep: Sweep, out: Path, records: dict, lost: dict, plots: bool = True) -> list[Path]:
    """Write OUT/summary.csv, OUT/accommodation.csv and (with `plots`) OUT/plots/*.png; returns the paths."""
    rows = summary_rows(sweep, records, lost)
    fields = ["case", "body", "sex", "stature_m", "mass_kg", *sweep.axis_names, *SUMMARY_OUTCOMES]
    _csv(out / "summary.csv", rows, fields)
    acc = accommodation_rows(sweep, records)
    _csv(out / "accommodation.csv", acc, [*sweep.axis_names, "bodies", "accommodated", "share_pct",
                                          "accommodated_bodies", "not_accommodated", "not_solved"])
    written = [out / "summary.csv", out / "accommodation.csv"]
    if plots:
        written += _plots(sweep, out / "plots", records)
    return written


# ---------------------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------------------

def _number(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _slug(path: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", path).strip("_")


def _save(fig: Any, path: Path) -> Path:
    """Save a figure as PNG, atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


def _middle(values: tuple) -> Any:
    return values[(len(values) - 1) // 2]


def _plots(sweep: Sweep, folder: Path, records: dict) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..ergonomics.data import ergonomics_data
    strength = ergonomics_data()["strength"]
    sdl, sul = strength["design_limit_pct"], strength["upper_limit_pct"]
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    bodies = sweep.body_names
    colours = [plt.get_cmap("tab10")(i % 10) for i in range(len(bodies))]
    for a, (path, values) in enumerate(sweep.axes):
        xs = [_number(v) for v in values]
        numeric = all(x is not None for x in xs)
        others = {b: _middle(v) for b, (p, v) in enumerate(sweep.axes) if b != a}
        fig, (ax_e, ax_c) = plt.subplots(1, 2, figsize=(11, 4.2))
        fails = []
        for body, colour in zip(bodies, colours):
            pts = []
            for c in sweep.cases:
                if c.body != body or (sweep.combine == "grid"
                                      and any(c.values[b] != v for b, v in others.items())):
                    continue
                rec = records.get(c.id)
                x = xs[values.index(c.values[a])] if numeric else values.index(c.values[a])
                o = rec["outcomes"] if rec and rec["status"] == "ok" else None
                pts.append((x, o["energy_J"] if o else math.nan, o["min_capable_pct"] if o else math.nan,
                            rec is not None and o is None))
            pts.sort(key=lambda p: p[0])
            if not pts:
                continue
            x = [p[0] for p in pts]
            ax_e.plot(x, [p[1] for p in pts], "o-", color=colour, label=body)
            ax_c.plot(x, [p[2] for p in pts], "o-", color=colour, label=body)
            failed = [p[0] for p in pts if p[3]]
            if failed:
                fails.append((failed, colour))
        seen = [y for line in ax_c.get_lines() for y in line.get_ydata() if not math.isnan(y)]
        low = min(seen, default=0.0)
        ax_c.set_ylim(0 if low < sdl - 20 else max(0.0, low - max(2.0, 0.3 * (100 - low))), 100.5)
        bottom = ax_c.get_ylim()[0]
        for failed, colour in fails:              # at the foot of the view: no feasible motion
            ax_c.plot(failed, [bottom + 0.02 * (100.5 - bottom)] * len(failed), "x", color=colour, markersize=9,
                      mew=2)
        ax_c.axhspan(sdl, 100.5, color="#3c9a46", alpha=0.15, lw=0)
        ax_c.axhspan(sul, sdl, color="#e3c341", alpha=0.18, lw=0)
        ax_c.axhspan(0, sul, color="#c8413b", alpha=0.12, lw=0)

        ax_e.set_ylabel("metabolic energy (J)")
        ax_c.set_ylabel("worst percent capable (%)")
        for ax in (ax_e, ax_c):
            ax.set_xlabel(path)
            ax.grid(alpha=0.3)
            if not numeric:
                ax.set_xticks(range(len(values)), [_cell(v) for v in values])
        ax_e.legend(fontsize=8, loc="best")
        held = ", ".join(f"{sweep.axes[b][0]} = {_cell(v)}" for b, v in others.items())
        fig.suptitle(f"{sweep.name}: against {path}" + (f" ({held})" if held and sweep.combine == "grid" else "")
                     + f"\nbands: green >= {sdl:g} % capable (SDL), yellow >= {sul:g} % (SUL), red below; "
                       "x: no feasible motion", fontsize=9)
        fig.tight_layout()
        out.append(_save(fig, folder / f"{_slug(path)}.png"))
        plt.close(fig)
    out.append(_accommodation_map(sweep, folder, records, plt))
    return out


def _short_reason(why: str) -> str:
    """A problem of spec.Accommodation.problems in a few characters, for a map cell."""
    if why.startswith("RULA"):
        return "RULA " + why.split()[-1]
    if why.startswith("L5/S1"):
        return "L5/S1"
    if "capable" in why:
        return why.split(" (")[0].replace(" capable", "")
    return "infeasible"


def _accommodation_map(sweep: Sweep, folder: Path, records: dict, plt: Any) -> Path:
    acc = accommodation_rows(sweep, records)
    if sweep.combine == "grid" and len(sweep.axes) >= 2:
        (p0, v0), (p1, v1) = sweep.axes[0], sweep.axes[1]
        others = [_middle(v) for _, v in sweep.axes[2:]]
        grid = [[math.nan] * len(v0) for _ in v1]
        for values, row in zip(sweep.points, acc):
            if list(values[2:]) == others and row["share_pct"]:
                grid[v1.index(values[1])][v0.index(values[0])] = float(row["share_pct"])
        fig, ax = plt.subplots(figsize=(max(7.0, 1.2 * len(v0) + 3), 0.8 * len(v1) + 2.4))
        im = ax.imshow(grid, cmap="viridis", vmin=0, vmax=100, origin="lower", aspect="auto")
        for i in range(len(v1)):
            for j in range(len(v0)):
                if not math.isnan(grid[i][j]):
                    ax.text(j, i, f"{grid[i][j]:.0f} %", ha="center", va="center",
                            color="white" if grid[i][j] < 60 else "black", fontsize=9)
        ax.set_xticks(range(len(v0)), [_cell(v) for v in v0])
        ax.set_yticks(range(len(v1)), [_cell(v) for v in v1])
        ax.set_xlabel(p0)
        ax.set_ylabel(p1)
        fig.colorbar(im, ax=ax, label="bodies accommodated (%)")
        held = ", ".join(f"{p} = {_cell(v)}" for (p, _), v in zip(sweep.axes[2:], others))
        title = f"{sweep.name}: share of the {len(sweep.body_names)} bodies accommodated"
        title += f"\n({held})" if held else ""
    else:
        bodies = sweep.body_names
        grid = [[math.nan] * len(sweep.points) for _ in bodies]
        notes: dict[tuple[int, int], str] = {}
        for c in sweep.cases:
            rec = records.get(c.id)
            if rec is not None:
                why = sweep.accommodation.problems(rec["outcomes"] if rec["status"] == "ok" else None)
                grid[bodies.index(c.body)][c.point] = 0.0 if why else 1.0
                notes[(bodies.index(c.body), c.point)] = "\n".join(_short_reason(w) for w in why) or "yes"
        fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(sweep.points) + 3), 0.5 * len(bodies) + 2.4))
        ax.imshow(grid, cmap=plt.get_cmap("RdYlGn"), vmin=-0.3, vmax=1.3, aspect="auto")
        for i in range(len(bodies)):
            for j in range(len(sweep.points)):
                if not math.isnan(grid[i][j]):
                    ax.text(j, i, notes[(i, j)], ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(sweep.points)), ["\n".join(_cell(v) for v in p) for p in sweep.points])
        ax.set_yticks(range(len(bodies)), bodies)
        ax.set_xlabel("\n".join(sweep.axis_names))
        shares = [r["share_pct"] or "-" for r in acc]
        title = f"{sweep.name}: bodies accommodated (share per design point: {', '.join(s + ' %' for s in shares)})"
    a = sweep.accommodation
    rule = (f"accommodated: feasible, worst % capable {a.strength_band} or better, L5/S1 below the {a.l5s1_below}, "
            f"RULA action level <= {a.max_rula_action_level}")
    width = int(fig.get_figwidth() * 13)
    ax.set_title("\n".join(textwrap.fill(t, width) for t in (*title.split("\n"), rule)), fontsize=9)
    fig.tight_layout()
    path = _save(fig, folder / "accommodation.png")
    plt.close(fig)
    return path
