"""tinav.sim.Mover's wall sliding on hand-built walls, against hand-computed end positions.

The mover keeps the part of a blocked move that runs along the wall (the move projected onto the wall's surface), in
two passes: the second one slides along whatever the first slide ran into. Every expected position below is worked
out by hand from the geometry; the agent stops CONTACT_SKIN (1 mm) short of each contact, so the comparisons allow
1 cm. A slide that reflects the motion off the wall, or that stops after one pass, ends 5 to 13 cm away.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tinav.scene import Box
from tinav.sim import Mover

R = 0.1  # the agent radius (AGENT_RADIUS)
STEP = 0.25
TOL = 0.01  # m
S45 = math.sqrt(0.5)


class _Walls:
    """What the mover reads of a scene: its obstacle boxes."""

    def __init__(self, *boxes: Box):
        self.boxes = list(boxes)

    def obstacles(self) -> list[Box]:
        return self.boxes


def _wall(cx: float, cz: float, hx: float, hz: float, yaw: float = 0.0) -> Box:
    return Box(cx, cz, hx, hz, yaw, 0.0, 2.5)


# An x-facing wall: x in [4.95, 5.05], z in [3.5, 6.5]; the disc centre must keep x <= 4.85.
X_WALL = _wall(5.0, 5.0, 0.05, 1.5)
# A z-facing wall: z in [4.95, 5.05], x in [3.5, 6.5]; from above it, the centre must keep z >= 5.15.
Z_WALL = _wall(5.0, 5.0, 1.5, 0.05)
# A 45-degree wall meeting X_WALL in a 135-degree corner at (4.95, 4.0). Its free face is the line z - x = -0.95,
# normal (-1, 1) / sqrt 2, running down-left from the corner: yaw -45 degrees puts the box's local x axis along
# (1, 1) / sqrt 2 and its local +z axis along the normal. The face's middle is (4.45, 3.5), half a wall thickness
# (0.05) in front of the box centre. The disc centre must keep z - x >= -0.95 + R sqrt 2.
SLOPE = _wall(4.45 + 0.05 * S45, 3.5 - 0.05 * S45, 0.8, 0.05, -math.pi / 4)


def _move(walls: _Walls, start: tuple[float, float], heading: float) -> tuple[np.ndarray, bool]:
    """One MOVE_FORWARD from ``(x, z)``; the end ``(x, z)`` and whether it collided."""
    mover = Mover(radius=R, forward_step=STEP)
    end, hit = mover.forward([walls], np.array([[start[0], 0.0, start[1]]]), np.array([heading]))
    return end[0, [0, 2]], bool(hit[0])


def test_slides_along_an_x_facing_wall():
    # Heading -45 degrees: forward is (-sin h, -cos h) = (S, -S) with S = 0.25 / sqrt 2 = 0.1768 (toward +x and -z).
    # From x = 4.80 the disc meets the wall after 0.05 in x; the rest of the move keeps only its z part, so the whole
    # z motion, -S, is kept and x stops at 4.85. (A reflection would end at x = 4.85 - (S - 0.05) = 4.72.)
    end, hit = _move(_Walls(X_WALL), (4.80, 5.0), -math.pi / 4)
    assert hit
    np.testing.assert_allclose(end, [4.85, 5.0 - STEP * S45], atol=TOL)


def test_slides_along_a_z_facing_wall():
    # Heading +45 degrees: forward is (-S, -S). From z = 5.20 the disc meets the wall's top face (z = 5.05 + R)
    # after 0.05 in z and slides on in -x: it ends at (5 - S, 5.15).
    end, hit = _move(_Walls(Z_WALL), (5.0, 5.20), math.pi / 4)
    assert hit
    np.testing.assert_allclose(end, [5.0 - STEP * S45, 5.15], atol=TOL)


def test_a_head_on_move_stops_at_the_wall():
    # Straight into the wall (heading -90 degrees: forward +x): nothing runs along it, the disc stops at x = 4.85.
    end, hit = _move(_Walls(X_WALL), (4.70, 5.0), -math.pi / 2)
    assert hit
    np.testing.assert_allclose(end, [4.85, 5.0], atol=TOL)


def test_slides_along_both_walls_of_a_corner():
    # Heading -20 degrees: forward (a, -b) = 0.25 (sin 20, -cos 20) = (0.0855, -0.2349), from (4.80, 4.20).
    # 1. X_WALL after t1 = 0.05 / a = 0.585 of the move, at (4.85, 4.20 - t1 b = 4.0626); SLOPE is still clear there
    #    (its distance is (z - x + 0.95) / sqrt 2 = 0.115 > R).
    # 2. The first slide keeps the z part, -(1 - t1) b = -0.0975, and meets SLOPE at z = 4.85 - 0.95 + R sqrt 2 = 4.0414,
    #    after 0.0212 of it, with 0.0763 left.
    # 3. The second pass projects (0, -0.0763) onto SLOPE's face: (rem . n) n with n = (-1, 1) / sqrt 2 removed leaves
    #    (-0.0763 / 2, -0.0763 / 2), a slide down-left along SLOPE, away from X_WALL; it is free.
    a, b = STEP * math.sin(math.radians(20)), STEP * math.cos(math.radians(20))
    t1 = 0.05 / a
    corner_z = 4.85 - 0.95 + R * math.sqrt(2)
    left = (1 - t1) * b - (4.20 - t1 * b - corner_z)
    end, hit = _move(_Walls(X_WALL, SLOPE), (4.80, 4.20), -math.radians(20))
    assert hit
    assert left == pytest.approx(0.0763, abs=1e-4)
    np.testing.assert_allclose(end, [4.85 - left / 2, corner_z - left / 2], atol=TOL)
    # Never inside: the end keeps R from both walls (to within the skin).
    assert 4.85 - end[0] >= -1e-3 and (end[1] - end[0] + 0.95) / math.sqrt(2) >= R - 1e-3


def test_an_inner_corner_stops_the_move():
    # A right-angled corner: X_WALL and a z-facing wall whose top face is z = 4.05 (the centre keeps z >= 4.15).
    # Heading -60 degrees (forward (0.2165, -0.125)) from (4.80, 4.20) runs into both: it ends in the corner.
    floor = _wall(4.0, 4.0, 1.05, 0.05)
    end, hit = _move(_Walls(X_WALL, floor), (4.80, 4.20), -math.radians(60))
    assert hit
    np.testing.assert_allclose(end, [4.85, 4.15], atol=TOL)


def test_agents_in_one_house_share_its_pymunk_space_and_move_as_if_alone():
    # Eight agents sliding along walls of one house, then of a second: one space per house, built
    # once, and every agent's end is what a fresh Mover gives it alone.
    houses = [_Walls(X_WALL, SLOPE), _Walls(Z_WALL)]
    starts = np.array([[4.80, 0.0, 4.0 + 0.25 * k] for k in range(8)])
    heading = np.full(8, -math.radians(60))
    mover = Mover(radius=R, forward_step=STEP)
    for walls in houses:
        end, hit = mover.forward([walls] * 8, starts, heading)
        assert hit.any()
        for k in range(8):
            alone, alone_hit = Mover(radius=R, forward_step=STEP).forward([walls], starts[k : k + 1], heading[k : k + 1])
            assert np.array_equal(end[k], alone[0]) and hit[k] == alone_hit[0]
    assert [s.scene for s in mover._sliders.values()] == houses
