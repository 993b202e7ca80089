"""Floors and stairs of a building: :class:`Level`, :class:`Staircase`, and the slabs between floors.

A building of ``L`` floors stacks ``L`` floor plans. Floor ``k``'s walkable surface is the plane
``y = levels[k].y``; its ceiling is ``levels[k].ceiling`` above it. Between floor ``k - 1`` and
floor ``k`` lies a slab of :data:`SLAB` metres, ``y`` in ``[levels[k].y - SLAB, levels[k].y]``,
over the whole footprint less the stairwell openings of the staircases that arrive on floor
``k``. A single-floor house (benchmark v2) has no levels and no stairs; nothing here changes it.
"""

from __future__ import annotations

from dataclasses import dataclass

from tinav.scene.box import Box

SLAB = 0.2  # slab thickness between two floors, metres
RISE = (0.17, 0.19)  # the riser height of every flight lies in this range
TREAD = 0.28  # tread depth (going), metres
STAIR_WIDTH = 1.0  # clear width of a flight and of its landing
RAIL_HEIGHT = 0.95  # a railing's top above the surface it guards
RAIL_THICK = 0.05
HEADROOM = 2.0  # clear height over every step, at least
# The agent's climb limit on stairs (Habitat's navmesh agent_max_climb is 0.2 m): a surface at most this much higher
# than the one the agent stands on is stepped onto; anything higher is an obstacle.
MAX_CLIMB = 0.2
# The colours of the stairs, railings and slab edges (their semantic id is 0: structure).
STEP_COLOR = (168, 140, 110)
RAILING_COLOR = (90, 80, 72)
SLAB_COLOR = (200, 196, 188)


@dataclass(frozen=True)
class Level:
    """One floor of a building.

    Attributes:
        index: its position, 0 at the bottom.
        y: height of its walkable surface (the slab's top), metres.
        ceiling: clear height to the ceiling (the next slab's underside, or the roof).
    """

    index: int
    y: float
    ceiling: float

    @property
    def top(self) -> float:
        """Height of its ceiling."""
        return self.y + self.ceiling

    def contains(self, y: float) -> bool:
        """Whether height ``y`` lies between this floor and its ceiling."""
        return self.y <= y <= self.top


@dataclass(frozen=True)
class Staircase:
    """Stairs between two floors: flights of steps with a landing, their railings and the opening above.

    Attributes:
        lower: the floor it starts on.
        upper: the floor it arrives on (``lower + 1``).
        kind: ``"straight"`` (flight, landing, flight in one line) or ``"L"`` (the second flight turns 90°).
        steps: the treads, bottom to top, the landing among them; each a box solid from the lower floor up to its
            tread, so nothing can pass under a flight.
        landing: index of the landing in ``steps``.
        railings: the railings along the open sides of the flights and around the opening on the upper floor.
        opening: ``(x0, z0, x1, z1)``, the hole in the upper floor's slab over the stairs.
        path: the walking line, ``(x, y, z)`` points: in front of the first step on the lower floor, the middle
            of every step, and beyond the last step on the upper floor.
        room: index (in the building's rooms) of the lower floor's room that holds it.
    """

    lower: int
    upper: int
    kind: str
    steps: tuple[Box, ...]
    landing: int
    railings: tuple[Box, ...]
    opening: tuple[float, float, float, float]
    path: tuple[tuple[float, float, float], ...]
    room: int

    @property
    def rise(self) -> float:
        """The height of one riser."""
        return self.steps[0].y1 - self.steps[0].y0

    def to_dict(self) -> dict:
        """Plain JSON data (a part of the scene file)."""
        return {
            "lower": self.lower,
            "upper": self.upper,
            "kind": self.kind,
            "steps": [b.to_list() for b in self.steps],
            "landing": self.landing,
            "railings": [b.to_list() for b in self.railings],
            "opening": list(self.opening),
            "path": [list(p) for p in self.path],
            "room": self.room,
        }


def rect_minus(outer: tuple[float, float, float, float], holes: list[tuple[float, float, float, float]]) -> list[tuple]:
    """Cut axis-aligned ``holes`` out of the rectangle ``outer``; return the pieces as ``(x0, z0, x1, z1)``.

    The pieces are the cells of the grid that the holes' edges cut, merged along x within each row of
    cells, so that a slab with one opening is four boxes, not a raster.
    """
    x0, z0, x1, z1 = outer
    xs = sorted({x0, x1, *(min(max(h[0], x0), x1) for h in holes), *(min(max(h[2], x0), x1) for h in holes)})
    zs = sorted({z0, z1, *(min(max(h[1], z0), z1) for h in holes), *(min(max(h[3], z0), z1) for h in holes)})
    pieces = []
    for za, zb in zip(zs[:-1], zs[1:], strict=True):
        run = None
        for xa, xb in zip(xs[:-1], xs[1:], strict=True):
            cx, cz = (xa + xb) / 2, (za + zb) / 2
            solid = not any(h[0] <= cx <= h[2] and h[1] <= cz <= h[3] for h in holes)
            if solid and run is not None:
                run = (run[0], xb)
            elif solid:
                run = (xa, xb)
            else:
                if run is not None:
                    pieces.append((run[0], za, run[1], zb))
                run = None
        if run is not None:
            pieces.append((run[0], za, run[1], zb))
    return [p for p in pieces if p[2] - p[0] > 1e-9 and p[3] - p[1] > 1e-9]


def slab_boxes(width: float, depth: float, levels: list[Level], stairs: list[Staircase]) -> list[tuple[Box, int]]:
    """The slabs of a building as ``(box, level)``: for every floor above the first, the slab under it."""
    out = []
    for lv in levels[1:]:
        holes = [s.opening for s in stairs if s.upper == lv.index]
        for x0, z0, x1, z1 in rect_minus((0.0, 0.0, width, depth), holes):
            box = Box((x0 + x1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (z1 - z0) / 2, 0.0, lv.y - SLAB, lv.y)
            out.append((box, lv.index))
    return out
