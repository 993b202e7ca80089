"""The geometry of house generation: shared walls, object parts, box overlap, and the doorway-path check.

Pure functions of rectangles and boxes (no randomness), used by :mod:`tinav.scene.generate` to build
and furnish houses and to check them afterwards.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from tinav.scene.scene import AGENT_RADIUS, Box, Doorway, Room, SceneObject


def shared_edge(a, b):
    """Return ``(axis, line, start, end)`` of the wall two rectangles share, or None."""
    ax0, az0, ax1, az1 = a
    bx0, bz0, bx1, bz1 = b
    for line_a, line_b, axis in ((az1, bz0, "x"), (az0, bz1, "x")):
        if abs(line_a - line_b) < 1e-6:
            s0, s1 = max(ax0, bx0), min(ax1, bx1)
            if s1 > s0:
                return axis, line_a, s0, s1
    for line_a, line_b, axis in ((ax1, bx0, "z"), (ax0, bx1, "z")):
        if abs(line_a - line_b) < 1e-6:
            s0, s1 = max(az0, bz0), min(az1, bz1)
            if s1 > s0:
                return axis, line_a, s0, s1
    return None


def place_local(cx: float, cz: float, yaw: float, lb) -> Box:
    """Turn a local part ``(lx, lz, hx, hz, y0, y1)`` into a world box of an object at ``(cx, cz, yaw)``."""
    lx, lz, hx, hz, y0, y1 = lb
    c, s = math.cos(yaw), math.sin(yaw)
    return Box(float(cx + c * lx + s * lz), float(cz - s * lx + c * lz), float(hx), float(hz), float(yaw), float(y0), float(y1))


def shape_parts(shape: str, w: float, d: float, h: float, y0: float) -> list[tuple]:
    """Local parts ``(lx, lz, hx, hz, y0, y1)`` of an object, width along x, back at +z."""
    hw, hd = w / 2, d / 2
    if shape == "table":
        t = 0.04
        leg = 0.025
        parts = [(0.0, 0.0, hw, hd, y0 + h - t, y0 + h)]
        for sx in (-1, 1):
            for sz in (-1, 1):
                parts.append((sx * (hw - 0.06), sz * (hd - 0.06), leg, leg, y0, y0 + h - t))
        return parts
    if shape == "bed":
        return [(0.0, -0.04, hw, hd - 0.04, y0, y0 + h), (0.0, hd - 0.04, hw, 0.04, y0, y0 + h + 0.5)]
    if shape == "chair":
        seat = min(0.46, h * 0.5)
        leg = 0.02
        parts = [(0.0, 0.0, hw, hd, seat - 0.05, seat), (0.0, hd - 0.03, hw, 0.03, seat, y0 + h)]
        for sx in (-1, 1):
            for sz in (-1, 1):
                parts.append((sx * (hw - 0.03), sz * (hd - 0.03), leg, leg, y0, seat - 0.05))
        return parts
    if shape == "shelf":
        side = 0.02
        parts = [(-(hw - side), 0.0, side, hd, y0, y0 + h), (hw - side, 0.0, side, hd, y0, y0 + h), (0.0, hd - 0.01, hw, 0.01, y0, y0 + h)]
        for k in range(4):
            yb = y0 + 0.02 + k * (h - 0.04) / 3
            parts.append((0.0, 0.0, hw - 2 * side, hd - 0.01, yb, yb + 0.03))
        return parts
    if shape == "sofa":
        seat = 0.45
        arm = 0.12
        return [
            (0.0, -0.1, hw - arm, hd - 0.1, y0, y0 + seat),
            (0.0, hd - 0.1, hw, 0.1, y0, y0 + h),
            (-(hw - arm / 2), -0.1, arm / 2, hd - 0.1, y0, y0 + seat + 0.18),
            (hw - arm / 2, -0.1, arm / 2, hd - 0.1, y0, y0 + seat + 0.18),
        ]
    return [(0.0, 0.0, hw, hd, y0, y0 + h)]


def boxes_overlap(a: Box, b: Box, gap: float = 0.0) -> bool:
    """Return whether two boxes intersect in 3D, footprints grown by ``gap`` (separating axes)."""
    if a.y1 <= b.y0 or b.y1 <= a.y0:
        return False
    # Far apart footprints cannot meet (1 m of slack keeps this exact for the test below);
    # this spares the separating-axes test for almost every pair in a building.
    if math.hypot(a.cx - b.cx, a.cz - b.cz) > math.hypot(a.hx, a.hz) + math.hypot(b.hx, b.hz) + gap + 1.0:
        return False
    pa, pb = a.corners(), b.corners()
    for poly in (pa, pb):
        for k in range(2):
            edge = poly[k + 1] - poly[k]
            axis = np.array([-edge[1], edge[0]]) / (np.hypot(*edge) + 1e-12)
            ra, rb = pa @ axis, pb @ axis
            if ra.max() + gap <= rb.min() or rb.max() + gap <= ra.min():
                return False
    return True


class PathChecker:
    """Keeps a room's doorways connected to each other while furniture is added."""

    RES = 0.05

    def __init__(self, room: Room, doors: list[Doorway], walls: list[Box], objects: list[SceneObject]):
        x0, z0, x1, z1 = room.rect
        self.origin = (x0 - 0.6, z0 - 0.6)
        self.cols = int(math.ceil((x1 - x0 + 1.2) / self.RES))
        self.rows = int(math.ceil((z1 - z0 + 1.2) / self.RES))
        self.xs = self.origin[0] + (np.arange(self.cols) + 0.5) * self.RES
        self.zs = self.origin[1] + (np.arange(self.rows) + 0.5) * self.RES
        self.occ = np.zeros((self.rows, self.cols), dtype=bool)
        # Outside the room, only the doorway passages are open.
        inside = np.zeros_like(self.occ)
        inside[np.ix_((self.zs > z0) & (self.zs < z1), (self.xs > x0) & (self.xs < x1))] = True
        self.occ |= ~inside
        for d in doors:
            self._rasterise(d.clearance(0.6), value=False)
        for w in walls:
            if w.is_obstacle():
                self._rasterise(w)
        for o in objects:
            for p in o.parts:
                if p.is_obstacle():
                    self._rasterise(p)
        self.targets = []
        for d in doors:
            for sign in (-1, 1):
                off = (0.0, sign * 0.45) if d.axis == "x" else (sign * 0.45, 0.0)
                px, pz = d.center[0] + off[0], d.center[1] + off[1]
                if x0 < px < x1 and z0 < pz < z1:
                    self.targets.append((int((pz - self.origin[1]) / self.RES), int((px - self.origin[0]) / self.RES)))
        self.center = room.center

    def _rasterise(self, box: Box, value: bool = True, occ: np.ndarray | None = None) -> None:
        occ = self.occ if occ is None else occ
        bx0, bz0, bx1, bz1 = box.aabb()
        j0, j1 = max(int((bx0 - self.origin[0]) / self.RES) - 1, 0), min(int((bx1 - self.origin[0]) / self.RES) + 2, self.cols)
        i0, i1 = max(int((bz0 - self.origin[1]) / self.RES) - 1, 0), min(int((bz1 - self.origin[1]) / self.RES) + 2, self.rows)
        if j0 >= j1 or i0 >= i1:
            return
        gx, gz = np.meshgrid(self.xs[j0:j1], self.zs[i0:i1])
        mask = box.contains(gx, gz)
        if value:
            occ[i0:i1, j0:j1] |= mask
        else:
            occ[i0:i1, j0:j1] &= ~mask

    def add(self, obj: SceneObject) -> None:
        for p in obj.parts:
            if p.is_obstacle():
                self._rasterise(p)

    def still_connected(self, obj: SceneObject) -> bool:
        occ = self.occ.copy()
        for p in obj.parts:
            if p.is_obstacle():
                self._rasterise(p, occ=occ)
        # Erode by the agent radius with a margin, so that a real agent passes easily.
        free = ndimage.distance_transform_edt(~occ) * self.RES > AGENT_RADIUS + 0.1
        labels, _ = ndimage.label(free)
        ids = {labels[i, j] for i, j in self.targets}
        if 0 in ids or len(ids) > 1:
            return False
        # The room keeps at least half of its free floor reachable from its doorways.
        main = labels == next(iter(ids)) if ids else labels == np.bincount(labels.ravel())[1:].argmax() + 1
        return main.sum() >= 0.5 * free.sum() and main.any()
