# SPDX-License-Identifier: GPL-3.0-or-later
"""Live mode: re-predict while the designer works. While a rig's Live toggle is on, a change to its task (a
target empty moved, the path curve edited, the load or timing changed) re-predicts after a short pause
(DEBOUNCE_S), warm from the last good result in the session's solver process (service.py): first the coarse
preview, then the full-grid draft, then the full motion, each keyed as it arrives, with the heat map. A newer
change supersedes the solve in flight. The rig's live_state says whether the motion is up to date, waiting,
solving or failed (live_message has the reason; the last good motion stays keyed). Nothing here blocks: a timer
(tick, every TICK_S while any rig is live) compares each live rig's task with the last one sent and does the rest
in small steps. A file saved with Live on resumes it when the Santos tab is next drawn (ensure_timer).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import bpy

from . import job as jobs
from . import service
from .keying import ResultMismatch, apply_result

__all__ = ["DEBOUNCE_S", "TICK_S", "tick", "toggled", "ensure_timer", "register", "unregister", "LIVE"]

DEBOUNCE_S = 0.35          # s without a further change before a re-predict starts
TICK_S = 0.1               # s between timer steps


@dataclass
class _Live:
    """One live rig's state (by rig id): what was last sent, when its inputs last changed, the solve in flight
    and the last request with a good result (the next warm start)."""

    sent: str = ""                          # the task (JSON) of the newest request sent
    pending: str = ""                       # the task (JSON) waiting for the pause to end
    changed_at: float = 0.0
    request: service.Request | None = None
    good: service.Request | None = None
    previews: int = field(default=0)        # previews keyed (for the panel and tests)


LIVE: dict[str, _Live] = {}


def _task_json(ob: bpy.types.Object, context: bpy.types.Context) -> tuple[str, str]:
    """(the rig's task as canonical JSON, or "" if it cannot be posed; the set-up's problems in words)."""
    from .ops import task_problems, task_settings
    from .taskfile import build_task
    found = task_problems(ob, context)
    if found:
        return "", " ".join(found)
    task = build_task(task_settings(ob, context.evaluated_depsgraph_get()))
    return json.dumps(task, sort_keys=True), ""


def _set(ob: bpy.types.Object, state: str, message: str = "") -> None:
    st = ob.santos
    if st.live_state != state:
        st.live_state = state
    if st.live_message != message:
        st.live_message = message


def _redraw() -> None:
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", []):
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()


def _live_rigs() -> list[bpy.types.Object]:
    return [ob for ob in bpy.data.objects if ob.type == 'ARMATURE' and ob.santos.is_rig and ob.santos.live]


def _step(ob: bpy.types.Object, context: bpy.types.Context, now: float) -> None:
    from .ops import ensure_rig_id, solver_service
    key = ensure_rig_id(ob)
    lv = LIVE.setdefault(key, _Live())
    task, problem = _task_json(ob, context)
    if problem:
        if lv.request is not None and lv.request.poll() is None:
            lv.request.cancel()
        lv.request, lv.pending = None, ""
        _set(ob, 'FAILED', problem)
        return
    if task != lv.sent and task != lv.pending:
        lv.pending, lv.changed_at = task, now                       # a change: wait for the pause
    if lv.pending and now - lv.changed_at >= DEBOUNCE_S:
        try:
            req = solver_service().solve(json.loads(lv.pending), warm_start=lv.good, preview=True)
        except service.ServiceError as e:
            _set(ob, 'FAILED', str(e))
            lv.pending = ""
            return
        if lv.request is not None and lv.request.poll() is None:
            lv.request.cancelled = True                              # superseded in the service already
        lv.request, lv.sent, lv.pending = req, lv.pending, ""
        jobs.ACTIVE[key] = req
        _set(ob, 'SOLVING', "coarse preview")
    req = lv.request
    if req is None:
        if lv.pending:
            _set(ob, 'WAITING', "waiting for the change to settle")
        return
    preview = req.take_preview()
    rc = req.poll()
    if preview is not None and rc is None:
        try:
            apply_result(ob, preview, context.scene)
            lv.previews += 1
            stage = "full-grid draft" if preview["solver"].get("stage") == "draft" else "coarse preview"
            _set(ob, 'SOLVING', f"{stage} keyed ({preview['metabolic']['total_J']:.1f} J); solving the full motion")
        except (ResultMismatch, ValueError) as e:
            _set(ob, 'FAILED', str(e))
        return
    if rc is None:
        _set(ob, 'SOLVING', req.message if req.iteration else "solving")
        return
    lv.request = None
    if jobs.ACTIVE.get(key) is req:
        jobs.ACTIVE.pop(key)
    if req.cancelled:
        return
    if rc == 0:
        try:
            apply_result(ob, req.result(), context.scene)
        except (ResultMismatch, ValueError) as e:
            _set(ob, 'FAILED', str(e))
            return
        lv.good = req
        ob.santos.last_error = ""
        _set(ob, 'WAITING' if lv.pending else 'UP_TO_DATE', "")
    else:
        why = req.failure()
        _set(ob, 'FAILED', why)
        ob.santos.last_error = why
        if lv.good is not None and lv.good.outcome is not None and lv.good.outcome["event"] == "result":
            try:                                                     # a preview may have been keyed meanwhile
                apply_result(ob, lv.good.result(), context.scene)
            except (ResultMismatch, ValueError):
                pass


def tick(now: float | None = None) -> float | None:
    """One timer step for every live rig; returns the delay to the next step (bpy.app.timers)."""
    context = bpy.context
    now = time.monotonic() if now is None else now
    rigs = _live_rigs()
    for ob in rigs:
        _step(ob, context, now)
    alive = {ob.santos.rig_id for ob in rigs}
    for key in [k for k in LIVE if k not in alive]:                 # live turned off, or the rig deleted
        lv = LIVE.pop(key)
        if lv.request is not None and lv.request.poll() is None:
            lv.request.cancel()
    if rigs:
        _redraw()
    return TICK_S if rigs else None                                 # the toggle starts it again


def ensure_timer() -> None:
    """Run the timer if it is not running (a rig is live)."""
    if not bpy.app.timers.is_registered(tick):
        bpy.app.timers.register(tick, first_interval=TICK_S, persistent=True)


def toggled(ob: bpy.types.Object) -> None:
    """The Live toggle changed: start the timer (it runs while any rig is live) or drop the rig's state."""
    if ob.santos.live:
        _set(ob, 'WAITING', "predicting from the current set-up")
        ensure_timer()
    else:
        _set(ob, 'OFF', "")
        lv = LIVE.pop(ob.santos.rig_id, None)
        if lv is not None and lv.request is not None and lv.request.poll() is None:
            lv.request.cancel()


def register() -> None:
    pass


def unregister() -> None:
    if bpy.app.timers.is_registered(tick):
        bpy.app.timers.unregister(tick)
    for lv in LIVE.values():
        if lv.request is not None and lv.request.poll() is None:
            lv.request.cancel()
    LIVE.clear()
