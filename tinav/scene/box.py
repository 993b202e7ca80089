"""The :class:`Box`, the primitive every wall, object part, step and slab of a scene is made of, and the agent's body.

Frame: the Habitat world frame (see :mod:`tinav.scene.scene`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The agent body used for navigability: Habitat's default cylinder.
AGENT_RADIUS = 0.1
AGENT_HEIGHT = 1.5
# Anything lower than this can be stepped over (rugs, mats): it is no obstacle.
STEP_HEIGHT = 0.1


@dataclass(frozen=True)
class Box:
    """A box with a vertical extent whose footprint may be rotated about ``+y``.

    Attributes:
        cx: footprint centre x.
        cz: footprint centre z.
        hx: half size along the box's local x axis.
        hz: half size along the box's local z axis.
        yaw: rotation about +y in radians.
        y0: bottom height.
        y1: top height.
    """

    cx: float
    cz: float
    hx: float
    hz: float
    yaw: float
    y0: float
    y1: float

    def to_list(self) -> list[float]:
        """Return ``[cx, cz, hx, hz, yaw, y0, y1]``."""
        return [self.cx, self.cz, self.hx, self.hz, self.yaw, self.y0, self.y1]

    def corners(self) -> np.ndarray:
        """Return the footprint corners as a ``(4, 2)`` array of ``(x, z)``, counter-clockwise."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-self.hx, -self.hz], [self.hx, -self.hz], [self.hx, self.hz], [-self.hx, self.hz]])
        x = self.cx + c * local[:, 0] + s * local[:, 1]
        z = self.cz - s * local[:, 0] + c * local[:, 1]
        return np.stack([x, z], axis=1)

    def aabb(self) -> tuple[float, float, float, float]:
        """Return the footprint's axis-aligned bounds ``(xmin, zmin, xmax, zmax)``."""
        p = self.corners()
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())

    def contains(self, x: np.ndarray, z: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Return whether points ``(x, z)`` lie in the footprint grown by ``margin``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dz = np.asarray(x) - self.cx, np.asarray(z) - self.cz
        lx = c * dx - s * dz
        lz = s * dx + c * dz
        return (np.abs(lx) <= self.hx + margin) & (np.abs(lz) <= self.hz + margin)

    def distance(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Return the 2D distance from points to the footprint (0 inside)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dz = np.asarray(x, dtype=float) - self.cx, np.asarray(z, dtype=float) - self.cz
        lx = np.abs(c * dx - s * dz) - self.hx
        lz = np.abs(s * dx + c * dz) - self.hz
        return np.hypot(np.maximum(lx, 0.0), np.maximum(lz, 0.0))

    def is_obstacle(self, step: float = STEP_HEIGHT, height: float = AGENT_HEIGHT) -> bool:
        """Return whether the box meets the agent body's height range ``(step, height)``."""
        return self.y1 > step and self.y0 < height
