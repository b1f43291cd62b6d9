# SPDX-License-Identifier: GPL-3.0-or-later
"""A readable report of an ergonomics block (python -m solver assess)."""
from __future__ import annotations

import numpy as np

__all__ = ["report"]


def report(block: dict, joint_names: list[str], task_name: str = "") -> str:
    """A readable report of an ergonomics block."""
    s = block["settings"]
    out = [f"ergonomic assessment{' of ' + task_name if task_name else ''} ({block['population']} population; "
           f"{s['cycles_per_minute']:g} cycles/min over {s['shift_hours']:g} h)", ""]
    out.append("strength, minimum percent capable over the motion (3DSSPP bands: green >= SDL, yellow >= SUL):")
    for k, v in sorted(block["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"]):
        out.append(f"  {k:<22} {v['min']:6.1f} %  {v['band']}")
    r = block["rula"]
    out += ["", f"RULA (right side): maximum grand score {r['max']}, action level {r['max_action_level']} "
                f"(neck {r['neck']} and legs {r['legs']} assumed; muscle use +{r['muscle_use']}, force/load "
                f"+{r['force_load']})"]
    lb = block["l5s1"]
    out += ["", f"L5/S1 compression: peak {lb['peak_N']:.0f} N dynamic, {lb['peak_static_N']:.0f} N static "
                f"(action limit {lb['action_limit_N']:.0f} N, upper limit {lb['upper_limit_N']:.0f} N): {lb['band']}"]
    e, f = block["endurance"], block["fatigue"]
    out += ["", f"endurance and fatigue (duty cycle {100 * f['duty_cycle']:.1f} %, Potvin MAE "
                f"{100 * f['potvin_mae']:.0f} % MVC):",
            f"  {'joint':<24} {'peak %MVC':>9} {'Rohmert':>9} {'Frey-Law':>9} {'residual':>9}"]
    order = np.argsort(-np.asarray(e["peak_fraction_mvc"]))[:8]
    for i in order:
        roh = "unlim." if e["rohmert_min"][i] is None else f"{e['rohmert_min'][i]:.1f} min"
        fl = "unlim." if e["frey_law_s"][i] is None else f"{e['frey_law_s'][i]:.0f} s"
        out.append(f"  {joint_names[i]:<24} {100 * e['peak_fraction_mvc'][i]:8.1f}% {roh:>9} {fl:>9} "
                   f"{100 * f['residual_capacity_min'][i]:8.1f}%")
    return "\n".join(out)
