"""Buildings of two or three floors joined by stairs: :func:`generate_building`.

Each floor is a plan drawn by the house generator (:mod:`tinav.scene.generate`) over one shared
footprint. Along the east side runs a *stair core*, a strip of rooms at the same place on every
floor; each staircase stands in a core room, against the east wall, rising to the north:

- ``"straight"``: a flight, a landing, a second flight in line;
- ``"L"``: a flight, a corner landing, a second flight turning west.

Its steps are boxes of :data:`~tinav.scene.levels.TREAD` by the riser height (17-19 cm), solid
down to the lower floor; the slab of the upper floor has an opening over the stairs, guarded by
railings on every edge but the one the last flight arrives at; the flights have railings on their
open sides. A 2-floor building has one staircase (sometimes two), a 3-floor building one per
pair of floors. After it is built, :func:`check_building` checks what the generator promises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from tinav.scene.box import AGENT_HEIGHT, AGENT_RADIUS, Box
from tinav.scene.generate import (
    BUILDING_ROOMS,
    JAMB,
    WALL_HALF,
    HouseBuilder,
    SceneInvariantError,
    SceneOptions,
    check_invariants,
)
from tinav.scene.levels import (
    HEADROOM,
    MAX_CLIMB,
    RAIL_HEIGHT,
    RAIL_THICK,
    RISE,
    SLAB,
    STAIR_WIDTH,
    TREAD,
    Level,
    Staircase,
)
from tinav.scene.scene import Doorway, NavGrid, Room, Scene, SceneObject

APPROACH = 1.0  # clear floor in front of the first step and beyond the last, metres
L_SECOND = 5  # risers of an L staircase's second flight
CORE_WIDTH = {"straight": 2.4, "L": 3.3}  # the stair core's width for each kind (the flight plus a passage beside it)
MIN_ROOM = 2.3  # a leftover piece of the core strip at least this long becomes a room of its own


@dataclass(frozen=True)
class _StairPlan:
    lower: int
    kind: str
    z0: float  # the core room's extent along z
    z1: float


def generate_building(seed: int, floors: int | None = None, **options) -> Scene:
    """Generate the building of ``seed``: 2 or 3 floors of ``options``' plans, joined by stairs.

    Args:
        seed: any non-negative integer; the same seed and arguments give the same building.
        floors: 2 or 3, or None to draw it (3 floors in a quarter of the buildings).
        **options: fields of :class:`~tinav.scene.SceneOptions`, for every floor's plan.

    Returns:
        The scene, with ``levels`` and ``stairs``, after :func:`check_building`.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"generate_building: seed must be a non-negative integer, got {seed!r}")
    if floors is not None and floors not in (2, 3):
        raise ValueError(f"generate_building: floors must be 2 or 3, got {floors!r}")
    opts = SceneOptions(**options)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x57A1]))
    n_floors = floors if floors is not None else (3 if rng.random() < 0.25 else 2)
    for _ in range(40):
        scene = _try_building(int(seed), n_floors, opts, rng)
        if scene is not None:
            return scene
    raise SceneInvariantError(f"building {seed}: no layout with stairs found in 40 attempts")


def _risers(rng: np.random.Generator, opts: SceneOptions) -> tuple[float, int, float]:
    """A clear height whose floor-to-floor height splits into risers inside :data:`RISE`: (ceiling, risers, rise)."""
    while True:
        ceiling = round(float(rng.uniform(*opts.ceiling)), 3)
        n = math.ceil((ceiling + SLAB) / RISE[1])
        rise = (ceiling + SLAB) / n
        if RISE[0] <= rise <= RISE[1]:
            return ceiling, n, rise


def _room_length(kind: str, n: int) -> float:
    """The core room's length along z that a staircase of ``n`` risers needs."""
    if kind == "straight":
        n1 = n // 2
        return 2 * WALL_HALF + APPROACH + (n1 - 1 + n - n1 - 1) * TREAD + STAIR_WIDTH + APPROACH
    return 2 * WALL_HALF + APPROACH + (n - L_SECOND - 1) * TREAD + STAIR_WIDTH


def _core_plan(depth: float, n_floors: int, n: int, rng: np.random.Generator) -> list[_StairPlan] | None:
    """Where the staircases go along the core strip, south to north, or None if they do not fit in ``depth``."""
    pairs = list(range(n_floors - 1))
    if n_floors == 2 and rng.random() < 0.25:
        pairs = [0, 0]  # two staircases between the two floors
    kinds = ["straight" if rng.random() < 0.5 else "L" for _ in pairs]
    lengths = [_room_length(k, n) for k in kinds]
    if sum(lengths) > depth:
        kinds = ["L"] * len(pairs)  # the compact kind, if the drawn ones do not fit
        lengths = [_room_length(k, n) for k in kinds]
        if sum(lengths) > depth:
            return None
    plans = []
    if len(pairs) == 1:
        z1 = depth if depth - lengths[0] < MIN_ROOM else round(lengths[0], 4)
        plans.append(_StairPlan(pairs[0], kinds[0], 0.0, z1))
    else:
        gap = depth - sum(lengths)
        z1 = round(lengths[0] + (gap if gap < MIN_ROOM else 0.0), 4)
        plans.append(_StairPlan(pairs[0], kinds[0], 0.0, z1))
        plans.append(_StairPlan(pairs[1], kinds[1], round(depth - lengths[1], 4) if gap >= MIN_ROOM else z1, depth))
    return plans


class _NoFit(Exception):
    """The ground floor's plan is too short for its stairs: draw another."""


class _FloorBuilder(HouseBuilder):
    """One floor's plan: the house generator's layout west of the core strip, then the strip's rooms."""

    def __init__(self, seed: int, opts: SceneOptions, level: int, footprint=None, stair_core=None, plan_core=None):
        super().__init__(seed, opts)
        self.level = level
        self.footprint = footprint  # (w, d) of the plan west of the core, fixed above the ground floor
        self.stair_core = stair_core  # (core width, plans), fixed above the ground floor
        self.plan_core = plan_core  # the ground floor draws its core from its depth
        self.stair_rooms: list[int] = []

    def _layout(self):
        if self.footprint is None:
            rects, halls = super()._layout()
            w, d = self.width, self.depth
            plans = self.plan_core(d)
            if plans is None:
                raise _NoFit
            self.stair_core = (max(CORE_WIDTH[p.kind] for p in plans), plans)
            self.footprint = (w, d)
        else:
            w, d = self.footprint
            n = int(np.clip(round(w * d / self.rng.uniform(*self.opts.room_area)), 3, 30))
            self.building = n >= BUILDING_ROOMS
            rects, halls = self._bsp([(0.0, 0.0, w, d)], n), []
        cw, plans = self.stair_core
        x0, x1 = w, round(w + cw, 4)
        edges = sorted({0.0, d, *(p.z0 for p in plans), *(p.z1 for p in plans)})
        self.stair_rooms = []
        for za, zb in zip(edges[:-1], edges[1:], strict=True):
            if zb - za <= 1e-6:
                continue
            if any(abs(p.z0 - za) < 1e-6 for p in plans):
                halls = [*halls, len(rects)]
                self.stair_rooms.append(len(rects))
            rects.append((x0, za, x1, zb))
        self.width, self.depth = x1, d
        return [tuple(round(v, 4) for v in r) for r in rects], halls

    def _doorways(self, rooms: list[Room]) -> list[Doorway]:
        # No doorway in a wall that a flight or an opening stands against.
        blocked = self.blocked_walls(rooms)
        out = []
        for d in super()._doorways(rooms):
            c = d.center[0] if d.axis == "x" else d.center[1]
            line = d.center[1] if d.axis == "x" else d.center[0]
            half = d.width / 2 + JAMB
            if not any(a == d.axis and abs(line - ln) < 1e-6 and c + half > s0 and c - half < s1 for a, ln, s0, s1 in blocked):
                out.append(d)
        return out

    def blocked_walls(self, rooms: list[Room]) -> list[tuple[str, float, float, float]]:
        """``(axis, line, start, end)`` of the core rooms' walls behind stairs or over an opening, on this floor."""
        out = []
        _, plans = self.stair_core
        x_east = self.width - WALL_HALF
        for room_index, plan in zip(self.stair_rooms, plans, strict=True):
            z_north = rooms[room_index].rect[3]
            if plan.kind == "L" and self.level in (plan.lower, plan.lower + 1):
                # the second flight and the landing lie along the north wall (below it, the steps; above, the opening)
                x_top = x_east - STAIR_WIDTH - (L_SECOND - 1) * TREAD
                out.append(("x", z_north, x_top - RAIL_THICK, self.width))
        return out

    def build_checked(self) -> Scene | None:
        """The floor's plan after its invariants, or None if it cannot hold its stairs or breaks one."""
        try:
            scene = self.build()
            check_invariants(scene)
        except (SceneInvariantError, _NoFit):
            return None
        return scene

    def _furnish(self, rooms, doorways, walls, objects):
        # The stair rooms stay clear: stairs, their approach and the landings above.
        return super()._furnish([r for r in rooms if r.index not in self.stair_rooms], doorways, walls, objects)


def _try_building(seed: int, n_floors: int, opts: SceneOptions, rng: np.random.Generator) -> Scene | None:
    """One attempt: the ground floor (which fixes the footprint and the core), the floors above, the stairs."""
    ceiling, n, rise = _risers(rng, opts)
    floor_opts = replace(opts, ceiling=(ceiling, ceiling))
    ground = _FloorBuilder(int(rng.integers(2**31)), floor_opts, 0, plan_core=lambda d: _core_plan(d, n_floors, n, rng))
    plans = [ground.build_checked()]
    for k in range(1, n_floors):
        if plans[-1] is None:
            return None
        b = _FloorBuilder(int(rng.integers(2**31)), floor_opts, k, footprint=ground.footprint, stair_core=ground.stair_core)
        plans.append(b.build_checked())
    if plans[-1] is None:
        return None
    scene = _stack(seed, plans, ground, ceiling, n, rise)
    try:
        check_building(scene)
    except SceneInvariantError:
        return None
    return scene


def _shift(b: Box, dy: float) -> Box:
    return Box(b.cx, b.cz, b.hx, b.hz, b.yaw, b.y0 + dy, b.y1 + dy)


def _stack(seed: int, plans: list[Scene], ground: _FloorBuilder, ceiling: float, n: int, rise: float) -> Scene:
    """Put the floors' plans on their levels and add the stairs."""
    ftf = ceiling + SLAB
    levels = [Level(k, round(k * ftf, 6), ceiling) for k in range(len(plans))]
    rooms, doorways, walls, wall_rooms, objects = [], [], [], [], []
    room_offset = []
    for k, plan in enumerate(plans):
        r0, dy = len(rooms), levels[k].y
        room_offset.append(r0)
        rooms += [Room(r0 + r.index, r.type, r.rect, r.floor, r.floor_alt, r.tile, r.wall, r.ceiling, k) for r in plan.rooms]
        doorways += [Doorway((d.rooms[0] + r0, d.rooms[1] + r0), d.center, d.axis, d.width, d.height) for d in plan.doorways]
        walls += [_shift(b, dy) for b in plan.walls]
        wall_rooms += [r + r0 for r in plan.wall_rooms]
        for o in plan.objects:
            parts = tuple(_shift(p, dy) for p in o.parts)
            objects.append(SceneObject(len(objects) + 1, o.category, o.room + r0, _shift(o.box, dy), parts, o.color, o.color_name))
    width, depth = plans[0].width, plans[0].depth
    _, core_plans = ground.stair_core
    stairs = []
    for room_index, plan in zip(ground.stair_rooms, core_plans, strict=True):
        y_low = levels[plan.lower].y
        build = _straight if plan.kind == "straight" else _l_shaped
        z_south = plan.z1 - _room_length(plan.kind, n) + WALL_HALF  # against the room's north wall
        steps, landing, railings, opening, path = build(width - WALL_HALF, z_south, y_low, n, rise)
        room = room_index + room_offset[plan.lower]
        stairs.append(Staircase(plan.lower, plan.lower + 1, plan.kind, steps, landing, railings, opening, path, room))
    return Scene(seed, width, depth, ceiling, rooms, doorways, walls, wall_rooms, objects, levels, stairs)


def _tread(x0: float, z0: float, x1: float, z1: float, y0: float, y1: float) -> Box:
    c = [(x0 + x1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (z1 - z0) / 2, 0.0, y0, y1]
    return Box(*(round(v, 6) for v in c))


def _straight(x_east: float, z_south: float, y_low: float, n: int, rise: float):
    """A flight, a landing, a second flight, all rising north against the east wall at ``x_east``."""
    x0, x1 = x_east - STAIR_WIDTH, x_east
    xm = (x0 + RAIL_THICK + x1) / 2  # the middle of the clear width, inside the railing
    n1 = n // 2
    z = z_south + APPROACH
    z_start = z
    steps, railings, path = [], [], [(xm, y_low, z - APPROACH / 2)]
    landing = -1
    for i in range(1, n):
        top = y_low + i * rise
        depth = STAIR_WIDTH if i == n1 else TREAD
        if i == n1:
            landing = len(steps)
        steps.append(_tread(x0, z, x1, z + depth, y_low, top))
        railings.append(_tread(x0, z, x0 + RAIL_THICK, z + depth, top, top + RAIL_HEIGHT))
        path.append((xm, top, z + depth / 2))
        z += depth
    y_up = y_low + n * rise
    path.append((xm, y_up, z + APPROACH / 2))
    opening = (round(x0, 6), round(z_start, 6), round(x1, 6), round(z, 6))
    railings += [
        _tread(x0 - RAIL_THICK, z_start - RAIL_THICK, x1, z_start, y_up, y_up + RAIL_HEIGHT),  # south edge of the opening
        _tread(x0 - RAIL_THICK, z_start - RAIL_THICK, x0, z, y_up, y_up + RAIL_HEIGHT),  # west edge
    ]
    return tuple(steps), landing, tuple(railings), opening, tuple(tuple(round(v, 6) for v in p) for p in path)


def _l_shaped(x_east: float, z_south: float, y_low: float, n: int, rise: float):
    """A flight north against the east wall, a corner landing, a second flight west along the north wall."""
    x0, x1 = x_east - STAIR_WIDTH, x_east
    xm = (x0 + RAIL_THICK + x1) / 2  # the middle of the first flight's clear width, inside the railing
    n1 = n - L_SECOND
    z = z_south + APPROACH
    z_start = z
    steps, railings, path = [], [], [(xm, y_low, z - APPROACH / 2)]
    for i in range(1, n1):
        top = y_low + i * rise
        steps.append(_tread(x0, z, x1, z + TREAD, y_low, top))
        railings.append(_tread(x0, z, x0 + RAIL_THICK, z + TREAD, top, top + RAIL_HEIGHT))
        path.append((xm, top, z + TREAD / 2))
        z += TREAD
    zl0, zl1 = z, z + STAIR_WIDTH
    zm = (zl0 + RAIL_THICK + zl1) / 2  # the second flight's, inside its railing
    top = y_low + n1 * rise
    landing = len(steps)
    steps.append(_tread(x0, zl0, x1, zl1, y_low, top))
    path.append((xm, top, zm))
    x = x0
    for j in range(1, L_SECOND):
        top = y_low + (n1 + j) * rise
        steps.append(_tread(x - TREAD, zl0, x, zl1, y_low, top))
        railings.append(_tread(x - TREAD, zl0, x, zl0 + RAIL_THICK, top, top + RAIL_HEIGHT))
        path.append((x - TREAD / 2, top, zm))
        x -= TREAD
    y_up = y_low + n * rise
    path.append((x - APPROACH / 2, y_up, zm))
    opening = (round(x, 6), round(z_start, 6), round(x1, 6), round(zl1, 6))
    railings += [
        _tread(x - RAIL_THICK, z_start - RAIL_THICK, x1, z_start, y_up, y_up + RAIL_HEIGHT),  # south edge of the opening
        _tread(x - RAIL_THICK, z_start - RAIL_THICK, x, zl0, y_up, y_up + RAIL_HEIGHT),  # west edge, up to the arrival
    ]
    return tuple(steps), landing, tuple(railings), opening, tuple(tuple(round(v, 6) for v in p) for p in path)


# =============================================================================================
# Invariants
# =============================================================================================
def solid_boxes(scene: Scene) -> list[Box]:
    """Every box of a building: walls, object parts, steps, railings and slabs."""
    boxes = list(scene.walls) + [p for o in scene.objects for p in o.parts]
    for s in scene.stairs:
        boxes += list(s.steps) + list(s.railings)
    return boxes + [b for b, _ in scene.slabs()]


def level_grid(scene: Scene, level: int, resolution: float = 0.05) -> NavGrid:
    """Navigability of one floor: where the agent's disc, standing on that floor, meets no obstacle and has floor under it.

    An obstacle is a box that meets the body's heights above the floor, from :data:`MAX_CLIMB` (anything lower is
    stepped onto) to the agent's height; the stairwell openings of the floor are holes.
    """
    key = f"level-grid:{level}:{resolution}"
    if key not in scene._cache:
        y = scene.levels[level].y
        obstacles = [b for b in solid_boxes(scene) if b.y1 > y + MAX_CLIMB and b.y0 < y + AGENT_HEIGHT]
        grid = NavGrid.build(scene, AGENT_RADIUS, resolution, obstacles=obstacles)
        for s in scene.stairs:
            if s.upper == level:
                x0, z0, x1, z1 = s.opening
                i0, j0 = grid.cell_of(x0 - AGENT_RADIUS, z0 - AGENT_RADIUS)
                i1, j1 = grid.cell_of(x1 + AGENT_RADIUS, z1 + AGENT_RADIUS)
                grid.free[i0 : i1 + 1, j0 : j1 + 1] = False
        scene._cache[key] = grid
    return scene._cache[key]


def check_building(scene: Scene) -> None:
    """Assert what every generated building guarantees, beyond each floor's own plan invariants.

    - the floors stack: each at the last one's ceiling plus a slab, each plan over the same footprint;
    - every staircase rises by equal risers of 17-19 cm from its lower floor to its upper one, over treads of
      :data:`TREAD`, with one landing;
    - each staircase is reachable from both of its floors: the floor in front of its first step lies in the
      component of the lower floor's doorways, the floor beyond its last step in the upper floor's;
    - there is headroom of at least :data:`HEADROOM` over every step;
    - no slab opening is left unguarded: every point of its edges is a wall, a railing at least
      :data:`RAIL_HEIGHT` high, or the edge where the last flight arrives.

    Raises:
        SceneInvariantError: naming the broken invariant.
    """

    def require(ok: bool, what: str) -> None:
        if not ok:
            raise SceneInvariantError(f"building {scene.scene_id}: {what}")

    require(len(scene.levels) in (2, 3), f"{len(scene.levels)} floors, expected 2 or 3")
    for a, b in zip(scene.levels[:-1], scene.levels[1:], strict=True):
        require(abs(b.y - (a.top + SLAB)) < 1e-6, f"floor {b.index} does not sit on floor {a.index}'s slab")
    for k in range(len(scene.levels)):
        require(any(r.level == k for r in scene.rooms), f"floor {k} has no rooms")
        area = sum(r.area for r in scene.rooms if r.level == k)
        require(abs(area - scene.width * scene.depth) < 1e-3, f"the rooms of floor {k} do not tile the footprint")
    boxes = solid_boxes(scene)
    for si, s in enumerate(scene.stairs):
        lower, upper = scene.levels[s.lower], scene.levels[s.upper]
        tops = [b.y1 for b in s.steps] + [upper.y]
        rises = np.diff([lower.y, *tops])
        require(bool(np.all(np.abs(rises - rises[0]) < 1e-5)), f"staircase {si} has unequal risers")
        require(RISE[0] - 1e-6 <= rises[0] <= RISE[1] + 1e-6, f"staircase {si}'s riser {rises[0]:.3f} m lies outside {RISE}")
        require(all(abs(b.y0 - lower.y) < 1e-6 for b in s.steps), f"staircase {si}'s steps do not stand on floor {s.lower}")
        # Reachable from both floors.
        for level, point in ((s.lower, s.path[0]), (s.upper, s.path[-1])):
            grid = level_grid(scene, level)
            labels, _ = ndimage.label(grid.free)
            i, j = grid.cell_of(point[0], point[2])
            require(bool(grid.free[i, j]), f"staircase {si}: its end on floor {level} is not navigable")
            doors = []
            for d in scene.doorways:
                if scene.rooms[d.rooms[0]].level != level:
                    continue
                for sign in (-1, 1):
                    off = (0.0, sign * 0.45) if d.axis == "x" else (sign * 0.45, 0.0)
                    di, dj = grid.cell_of(d.center[0] + off[0], d.center[1] + off[1])
                    doors.append(int(labels[di, dj]))
            require(int(labels[i, j]) in doors, f"staircase {si}: its end on floor {level} is not joined to the floor's doorways")
        # Headroom over every step.
        for k, step in enumerate(s.steps):
            shrunk = Box(step.cx, step.cz, step.hx - 1e-3, step.hz - 1e-3, step.yaw, step.y0, step.y1)
            own = set(s.railings)  # they stand at the side of the clear width, on the steps
            above = [b.y0 for b in boxes if b.y0 >= step.y1 - 1e-6 and b not in own and _overlap(b, shrunk)]
            clear = min([scene.height, *above]) - step.y1
            require(clear >= HEADROOM - 1e-6, f"staircase {si}: {clear:.2f} m of headroom over step {k}")
        # Guarded openings: sample the edges of the opening, just outside it, on the upper floor.
        x0, z0, x1, z1 = s.opening
        arrival = s.path[-2]  # the last step's middle: the flight arrives across the edge nearest to it
        guards = [b for b in boxes if b.y0 <= upper.y + 1e-6 and b.y1 >= upper.y + RAIL_HEIGHT - 1e-6]
        for edge, pts in _edge_points(x0, z0, x1, z1):
            for px, pz, ox, oz in pts:
                if _on_arrival(edge, px, pz, s, arrival):
                    continue
                qx, qz = px + ox * 0.02, pz + oz * 0.02
                ok = any(bool(g.contains(qx, qz, margin=1e-3)) for g in guards)
                ok = ok or not (0.0 < qx < scene.width and 0.0 < qz < scene.depth)
                require(ok, f"staircase {si}: the opening's {edge} edge is unguarded at ({px:.2f}, {pz:.2f})")


def _overlap(a: Box, b: Box) -> bool:
    ax0, az0, ax1, az1 = a.aabb()
    bx0, bz0, bx1, bz1 = b.aabb()
    return ax0 < bx1 and bx0 < ax1 and az0 < bz1 and bz0 < az1


def _edge_points(x0, z0, x1, z1, step: float = 0.05):
    """Points along each edge of a rectangle with the outward normal: ``(edge, [(x, z, nx, nz), ...])``."""
    xs = np.arange(x0 + step / 2, x1, step)
    zs = np.arange(z0 + step / 2, z1, step)
    return [
        ("south", [(x, z0, 0.0, -1.0) for x in xs]),
        ("north", [(x, z1, 0.0, 1.0) for x in xs]),
        ("west", [(x0, z, -1.0, 0.0) for z in zs]),
        ("east", [(x1, z, 1.0, 0.0) for z in zs]),
    ]


def _on_arrival(edge: str, px: float, pz: float, s: Staircase, arrival) -> bool:
    """Whether an edge point lies where the last step meets the upper floor."""
    last = s.steps[-1]
    x0, z0, x1, z1 = last.aabb()
    if edge in ("north", "south"):
        return x0 - 1e-6 <= px <= x1 + 1e-6 and min(abs(pz - z0), abs(pz - z1)) < 1e-6
    return z0 - 1e-6 <= pz <= z1 + 1e-6 and min(abs(px - x0), abs(px - x1)) < 1e-6


# =============================================================================================
# The walkable surface
# =============================================================================================
def _supports(scene: Scene) -> np.ndarray:
    """``(M, 5)`` rows ``x0, z0, x1, z1, top`` of what an agent can stand on: the ground, the slabs' tops and the treads."""
    if "supports" not in scene._cache:
        rows = [(0.0, 0.0, scene.width, scene.depth, 0.0)]
        rows += [(*b.aabb(), b.y1) for b, _ in scene.slabs()]
        rows += [(*b.aabb(), b.y1) for st in scene.stairs for b in st.steps]
        scene._cache["supports"] = np.array(rows, dtype=np.float64)
    return scene._cache["supports"]


def surface_height(scene: Scene, x, z, y) -> np.ndarray:
    """The height an agent whose feet are at ``y`` stands at over ``(x, z)``.

    It is the highest surface under the point that is at most :data:`MAX_CLIMB` above ``y`` (the ground, a slab's top,
    a tread); ``-inf`` where there is none (outside the house). A house of one floor: 0 everywhere.

    A drop of more than the climb limit (the surface returned far below ``y``) is a fall, which the mover refuses.
    """
    x, z, y = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, z, y))
    if not scene.multifloor:
        return np.zeros(len(x))
    s = _supports(scene)
    eps = 1e-9
    inside = (s[None, :, 0] - eps <= x[:, None]) & (x[:, None] <= s[None, :, 2] + eps)
    inside &= (s[None, :, 1] - eps <= z[:, None]) & (z[:, None] <= s[None, :, 3] + eps)
    ok = inside & (s[None, :, 4] <= y[:, None] + MAX_CLIMB + 1e-6)
    return np.where(ok, s[None, :, 4], -np.inf).max(axis=1)
