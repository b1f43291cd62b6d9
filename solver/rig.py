# SPDX-License-Identifier: GPL-3.0-or-later
"""Model construction from a joint layout: standard DH frames from joint axis lines, link inertias from rods.

Pure geometry on constant data, done once per load. All points and directions are in the root frame at the
reference posture q = 0 (docs/frames.md); results are the DH frames 0..n (root-to-frame transforms at q = 0)
and the DH table (theta_offset, d, a, alpha) of paper eq. 2, with theta_i = q_i + theta_offset_i.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["RigError", "derive_dh", "link_inertias"]

_EPS = 1e-9


class RigError(ValueError):
    """A rig file or layout that cannot make a valid model. The message names the joint and field."""


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame(origin: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """4x4 root-to-frame transform from an origin and orthonormal x, z axes."""
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


def _common_normal(p0: np.ndarray, u0: np.ndarray, p1: np.ndarray, u1: np.ndarray, x_prev: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Foot on line 1 and x direction of the common normal from line 0 (p0, u0) to line 1 (p1, u1).

    Parallel lines: the normal through p1 (so the next frame sits at the next joint centre). Intersecting
    lines: x = u0 x u1 at the intersection. Coincident lines: x keeps the previous frame's x.
    """
    c = np.cross(u0, u1)
    w = p1 - p0
    if np.linalg.norm(c) < _EPS:                       # parallel or coincident
        foot0 = p0 + np.dot(w, u0) * u0
        n = p1 - foot0
        if np.linalg.norm(n) < _EPS:
            return p1, x_prev - np.dot(x_prev, u1) * u1
        return p1, _unit(n)
    # closest points p0 + s u0 and p1 + t u1
    b = np.dot(u0, u1)
    denom = 1.0 - b * b
    s = (np.dot(w, u0) - b * np.dot(w, u1)) / denom
    t = (b * np.dot(w, u0) - np.dot(w, u1)) / denom
    c0, c1 = p0 + s * u0, p1 + t * u1
    n = c1 - c0
    if np.linalg.norm(n) < _EPS:                       # intersecting
        return c1, _unit(c)
    return c1, _unit(n)


def derive_dh(centres: Sequence[np.ndarray], axes: Sequence[np.ndarray], base_x: np.ndarray,
              tip_x: np.ndarray, names: Sequence[str]) -> tuple[list[np.ndarray], np.ndarray]:
    """Standard DH frames and table for a chain of revolute joints given as axis lines at q = 0.

    Frame i-1's z axis is joint i's axis (unit `axes[i-1]` through `centres[i-1]`); frame 0 takes `base_x`,
    the last frame sits at the last joint centre with its z along the last axis and x along `tip_x` (both
    made normal to that axis). Returns (frames 0..n as root-to-frame 4x4 transforms, (n, 4) table).
    """
    n = len(axes)
    P = [np.asarray(c, float) for c in centres]
    U = [_unit(np.asarray(a, float)) for a in axes]
    if abs(np.dot(base_x, U[0])) > 1e-6:
        raise RigError(f"[model]: base_x_axis must be normal to the axis of joint 1 ({names[0]})")
    frames = [_frame(P[0], _unit(np.asarray(base_x, float)), U[0])]
    for i in range(1, n):
        o_prev, x_prev = frames[-1][:3, 3], frames[-1][:3, 0]
        origin, x = _common_normal(o_prev, U[i - 1], P[i], U[i], x_prev)
        if np.linalg.norm(x) < _EPS:
            raise RigError(f"joint {i + 1} ({names[i]}): field 'axis' gives no common normal with joint {i}")
        frames.append(_frame(origin, _unit(x), U[i]))
    # last frame: on the last axis at its joint centre, z along the axis
    o_prev = frames[-1][:3, 3]
    x = np.asarray(tip_x, float) - np.dot(tip_x, U[-1]) * U[-1]
    if np.linalg.norm(x) < 1e-6:
        raise RigError(f"[end_effector]: x_axis must not be parallel to the axis of joint {n} ({names[-1]})")
    origin = o_prev + np.dot(P[-1] - o_prev, U[-1]) * U[-1]
    frames.append(_frame(origin, _unit(x), U[-1]))

    table = np.zeros((n, 4))
    for i in range(1, n + 1):
        F0, F1 = frames[i - 1], frames[i]
        x0, z0, o0 = F0[:3, 0], F0[:3, 2], F0[:3, 3]
        x1, z1, o1 = F1[:3, 0], F1[:3, 2], F1[:3, 3]
        if abs(np.dot(x1, z0)) > 1e-9:
            raise RigError(f"joint {i} ({names[i - 1]}): internal error, x_{i} is not normal to z_{i - 1}")
        d = float(np.dot(o1 - o0, z0))
        a = float(np.dot(o1 - o0, x1))
        theta = float(np.arctan2(np.dot(np.cross(x0, x1), z0), np.dot(x0, x1)))
        alpha = float(np.arctan2(np.dot(np.cross(z0, z1), x1), np.dot(z0, z1)))
        residual = np.linalg.norm(o1 - o0 - d * z0 - a * x1)
        if residual > 1e-9:
            raise RigError(f"joint {i} ({names[i - 1]}): internal error, DH origin residual {residual:.3g} m")
        table[i - 1] = (theta, d, a, alpha)
    return frames, table


def link_inertias(frames: Sequence[np.ndarray], segments: Sequence[Any], n: int
                  ) -> list[tuple[float, np.ndarray, np.ndarray, tuple[str, ...]]]:
    """Mass, centre of mass and inertia about it, in DH frame i, for links 1..n.

    Each segment (model.Segment: link, mass, proximal, distal, com, gyration) is a thin rod (proximal -> distal) with transverse and longitudinal radii of gyration about
    its centre of mass; a link's segments are summed with the parallel-axis theorem.
    """
    out = []
    for i in range(1, n + 1):
        segs = [s for s in segments if s.link == i]
        R, o = frames[i][:3, :3], frames[i][:3, 3]
        mass = float(sum(s.mass for s in segs))
        if mass == 0.0:
            out.append((0.0, np.zeros(3), np.zeros((3, 3)), ()))
            continue
        com_root = sum(s.mass * s.com for s in segs) / mass
        inertia_root = np.zeros((3, 3))
        for s in segs:
            e = _unit(s.distal - s.proximal)
            kt, kl = s.gyration
            own = s.mass * (kt ** 2 * (np.eye(3) - np.outer(e, e)) + kl ** 2 * np.outer(e, e))
            r = s.com - com_root
            inertia_root += own + s.mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        com = R.T @ (com_root - o)
        inertia = R.T @ inertia_root @ R
        out.append((mass, com, 0.5 * (inertia + inertia.T), tuple(s.name for s in segs)))
    return out
