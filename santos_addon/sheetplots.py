# SPDX-License-Identifier: GPL-3.0-or-later
"""The contact sheet's footer: plots of the metabolic rate (W) and of the worst joint torque (% of its limit) over
time with the key frames' times marked, and a table of the ergonomic summary, drawn as a Blender scene of flat
meshes and text and rendered by Workbench (so it needs nothing beyond Blender, and uses Blender's font).

Drawing units: pixels of the rendered strip, (0, 0) at its bottom left; one scene unit is PX pixels.
"""
from __future__ import annotations

import math
from pathlib import Path

import bpy
import numpy as np

__all__ = ["render_footer", "nice_ticks", "summary_rows", "FOOTER_HEIGHT"]

PX = 100.0                          # pixels per scene unit
FOOTER_HEIGHT = 440                 # px
INK = (0.05, 0.05, 0.05, 1.0)       # scene-linear colours
GRID = (0.75, 0.75, 0.75, 1.0)
CURVE = (0.02, 0.16, 0.45, 1.0)
LIMIT = (0.80, 0.10, 0.05, 1.0)
KEY = (1.0, 0.0, 0.85, 1.0)         # the key frames: the markers' magenta
GREEN, YELLOW, RED = (0.05, 0.55, 0.10, 1.0), (0.95, 0.70, 0.0, 1.0), (0.80, 0.05, 0.03, 1.0)
BANDS = {"green": GREEN, "yellow": YELLOW, "red": RED,                          # percent capable (3DSSPP)
         "ok": GREEN, "action limit": YELLOW, "upper limit": RED}                # L5/S1 (NIOSH)


def nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 times a power of ten apart) covering [lo, hi] with about `count` ticks."""
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(1, count - 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    return np.arange(math.floor(lo / step) * step, hi + step * 0.5, step)


def summary_rows(result: dict) -> list[tuple[str, str, str | None]]:
    """(label, value, band or None) rows of the ergonomic summary of a santos-result/1 dict."""
    names = result["joint_names"]
    peak = np.asarray(result["peak_torque_ratio"], float)
    rows: list[tuple[str, str, str | None]] = [
        ("Total metabolic energy", f"{result['metabolic']['total_J']:.1f} J", None),
        ("Peak torque", f"{100 * peak.max():.0f} % of its limit ({names[int(peak.argmax())]})", None)]
    erg = result.get("ergonomics")
    if isinstance(erg, dict):
        joint, worst = min(erg["percent_capable_by_joint"].items(), key=lambda kv: kv[1]["min"])
        rows.append(("Worst % capable", f"{worst['min']:.1f} % ({joint})", worst["band"]))
        rula = erg["rula"]
        level = int(rula["max_action_level"])
        rows.append(("RULA maximum", f"{rula['max']} (action level {level})",
                     "green" if level <= 1 else "yellow" if level <= 2 else "red"))
        l5 = erg["l5s1"]
        rows.append(("L5/S1 compression peak", f"{l5['peak_N']:.0f} N (action limit {l5['action_limit_N']:.0f} N)",
                     l5["band"]))
    return rows


class _Canvas:
    """Flat meshes and text in a scene of their own, in pixel units."""

    def __init__(self, width: int, height: int) -> None:
        self.scene = bpy.data.scenes.new("Santos sheet footer")
        self.width, self.height = width, height
        self.materials: dict[tuple, bpy.types.Material] = {}
        self.verts: dict[tuple, list] = {}
        self.faces: dict[tuple, list] = {}

    def _material(self, rgba: tuple) -> bpy.types.Material:
        if rgba not in self.materials:
            mat = bpy.data.materials.new("Santos footer")
            mat.diffuse_color = rgba
            self.materials[rgba] = mat
        return self.materials[rgba]

    def quad(self, pts: np.ndarray, rgba: tuple) -> None:
        v = self.verts.setdefault(rgba, [])
        n = len(v)
        v.extend([(x / PX, y / PX, 0.0) for x, y in pts])
        self.faces.setdefault(rgba, []).append(tuple(range(n, n + len(pts))))

    def rect(self, x0: float, y0: float, x1: float, y1: float, rgba: tuple) -> None:
        self.quad(np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]), rgba)

    def line(self, pts: np.ndarray, width: float, rgba: tuple) -> None:
        """A polyline `width` px wide: a quad per segment (their joints overlap)."""
        pts = np.asarray(pts, float)
        for a, b in zip(pts[:-1], pts[1:]):
            d = b - a
            length = float(np.hypot(*d))
            if length < 1e-9:
                continue
            n = np.array([-d[1], d[0]]) / length * width / 2
            e = d / length * width / 2                        # a little past each end, so joints close
            self.quad(np.array([a - e - n, b + e - n, b + e + n, a - e + n]), rgba)

    def dashed(self, x: float, y0: float, y1: float, width: float, rgba: tuple, dash: float = 8.0) -> None:
        y = y0
        while y < y1:
            self.rect(x - width / 2, y, x + width / 2, min(y1, y + dash), rgba)
            y += 2 * dash

    def text(self, body: str, x: float, y: float, size: float, rgba: tuple = INK, align: str = 'LEFT',
             valign: str = 'BOTTOM') -> None:
        cu = bpy.data.curves.new("Santos footer text", 'FONT')
        cu.body, cu.size, cu.align_x, cu.align_y = body, size / PX, align, valign
        cu.materials.append(self._material(rgba))
        ob = bpy.data.objects.new("Santos footer text", cu)
        ob.location = (x / PX, y / PX, 0.01)
        self.scene.collection.objects.link(ob)

    def render(self, path: Path) -> None:
        for rgba, verts in self.verts.items():
            me = bpy.data.meshes.new("Santos footer")
            me.from_pydata(verts, [], self.faces[rgba])
            me.materials.append(self._material(rgba))
            self.scene.collection.objects.link(bpy.data.objects.new("Santos footer", me))
        sc = self.scene
        cam = bpy.data.objects.new("Santos footer camera", bpy.data.cameras.new("Santos footer camera"))
        cam.data.type, cam.data.ortho_scale = 'ORTHO', self.width / PX
        cam.location = (self.width / PX / 2, self.height / PX / 2, 5.0)
        sc.collection.objects.link(cam)
        sc.camera = cam
        sc.world = bpy.data.worlds.new("Santos footer")
        sc.world.color = (1.0, 1.0, 1.0)
        r = sc.render
        r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage = 'BLENDER_WORKBENCH', self.width, self.height, 100
        r.film_transparent = False
        r.image_settings.file_format = 'PNG'
        r.filepath = str(path)
        sc.view_settings.view_transform, sc.view_settings.look = 'Standard', 'None'
        sh = sc.display.shading
        sh.light, sh.color_type, sh.show_object_outline = 'FLAT', 'MATERIAL', False
        sc.display.render_aa = '8'
        bpy.ops.render.render(write_still=True, scene=sc.name)

    def remove(self) -> None:
        for ob in list(self.scene.collection.objects):
            data = ob.data
            bpy.data.objects.remove(ob)
            if isinstance(data, bpy.types.Mesh):
                bpy.data.meshes.remove(data)
            elif isinstance(data, bpy.types.Curve):
                bpy.data.curves.remove(data)
            elif isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
        for mat in self.materials.values():
            bpy.data.materials.remove(mat)
        world = self.scene.world
        bpy.data.scenes.remove(self.scene)
        if world is not None:
            bpy.data.worlds.remove(world)


def _plot(c: _Canvas, box: tuple[float, float, float, float], t: np.ndarray, y: np.ndarray, title: str,
          key_times: list[float], limit: float | None = None) -> None:
    """One panel in box (x0, y0, x1, y1) px: the curve y(t), its axes, ticks and grid, the key times dashed."""
    x0, y0, x1, y1 = box
    top = max(float(np.max(y)), limit or 0.0)
    yt = nice_ticks(min(0.0, float(np.min(y))), top * 1.05 if top > 0 else 1.0)
    xt = nice_ticks(float(t[0]), float(t[-1]), 6)
    xt = xt[(xt >= t[0] - 1e-9) & (xt <= t[-1] + 1e-9)]
    lo, hi = float(yt[0]), float(yt[-1])

    def X(v):
        return x0 + (np.asarray(v) - t[0]) / (t[-1] - t[0]) * (x1 - x0)

    def Y(v):
        return y0 + (np.asarray(v) - lo) / (hi - lo) * (y1 - y0)
    for v in yt:
        c.line(np.array([(x0, Y(v)), (x1, Y(v))]), 1.5, GRID)
        c.text(f"{v:g}", x0 - 10, Y(v), 24, align='RIGHT', valign='CENTER')
    for v in xt:
        c.text(f"{v:g}", X(v), y0 - 12, 24, align='CENTER', valign='TOP')
    for k in key_times:
        c.dashed(float(X(k)), y0, y1, 3.0, KEY)
    if limit is not None and lo <= limit <= hi:
        c.line(np.array([(x0, Y(limit)), (x1, Y(limit))]), 3.0, LIMIT)
        c.text("limit", x1 - 6, Y(limit) + 6, 22, LIMIT, align='RIGHT')
    c.line(np.array([(x0, y1), (x0, y0), (x1, y0)]), 2.5, INK)
    c.line(np.column_stack([X(t), Y(y)]), 4.5, CURVE)
    c.text(title, x0, y1 + 18, 28)
    c.text("time (s)", (x0 + x1) / 2, y0 - 48, 24, align='CENTER', valign='TOP')


def render_footer(result: dict, key_times: list[float], width: int, path: Path) -> Path:
    """Render the footer strip (width x FOOTER_HEIGHT px) for a santos-result/1 dict to the PNG `path`."""
    t = np.asarray(result["times"], float)
    rate = np.asarray(result["metabolic"]["rate"], float)
    worst = 100.0 * np.max(np.asarray(result["torque_ratio"], float), axis=1)
    c = _Canvas(width, FOOTER_HEIGHT)
    try:
        y0, y1 = 110.0, FOOTER_HEIGHT - 70.0
        _plot(c, (0.045 * width, y0, 0.33 * width, y1), t, rate, "Metabolic rate (W)", key_times)
        _plot(c, (0.40 * width, y0, 0.685 * width, y1), t, worst,
              "Worst joint torque (% of its limit)", key_times, limit=100.0)
        x = 0.72 * width
        c.text("Ergonomic summary", x, y1 + 18, 28)
        rows = summary_rows(result)
        step = (y1 - y0) / max(5, len(rows))
        for i, (label, value, band) in enumerate(rows):
            y = y1 - (i + 0.6) * step
            if band is not None:
                c.rect(x, y - 12, x + 24, y + 12, BANDS.get(band, GRID))
            c.text(label, x + 36, y, 24, valign='CENTER')
            c.text(value, x + 0.105 * width, y, 24, valign='CENTER')
        c.text("magenta dashes: the key frames above", x, y0 - 48, 22, KEY, valign='TOP')
        c.render(path)
    finally:
        c.remove()
    return path
