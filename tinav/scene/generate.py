"""Procedural house generation: layout, room types, doorways, walls, furniture, then invariants.

:func:`generate_scene` reads as a template method (as Minigrid's ``_gen_grid``): each step
below draws only from one seeded generator, and the result is checked by
:func:`check_invariants` before it is returned, so a bad house never leaves this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy import ndimage

from tinav.scene.categories import CATEGORIES, COLORS, DOOR_CATEGORY, MATERIALS, Category
from tinav.scene.geometry import PathChecker, boxes_overlap, place_local, shape_parts, shared_edge
from tinav.scene.scene import Box, Doorway, Room, Scene, SceneObject

WALL_HALF = 0.05  # each room owns a 5 cm half of every wall it touches
JAMB = 0.06  # door-frame jamb width, each side of the opening
DOOR_CLEARANCE = 1.0  # furniture keeps this far from a doorway, on both sides
MAX_ROOMS = 30
MAX_ROOMS_BUILT = 34  # a building's spurs may add a few hallways to the rooms drawn
BUILDING_ROOMS = 10  # from this many rooms on, a house is laid out as a building along corridors
# In a building, the chance that two touching rooms, neither a bathroom, closet nor laundry room, get a
# doorway beyond the spanning tree: loops, so that a goal 9 m away lies in many directions.
BUILDING_LOOPS = 0.8
_PUBLIC = {"living room", "dining room", "kitchen", "family room"}
# Wall tones any room may take in a building, so that two rooms of one type differ in colour.
_WALL_TONES = (
    (226, 214, 196), (196, 206, 226), (206, 226, 200), (236, 226, 190), (230, 200, 200),
    (214, 200, 230), (240, 236, 228), (188, 200, 196), (220, 190, 160), (200, 220, 232),
)  # fmt: skip


class SceneInvariantError(AssertionError):
    """A generated scene broke an invariant (a bug in the generator, never bad user input)."""


@dataclass(frozen=True)
class SceneOptions:
    """Options of :func:`generate_scene`.

    Attributes:
        min_rooms: fewest rooms (at least 3).
        max_rooms: most rooms (at most 30). A house of 10 rooms or more is a building: strips of
            rooms along one or two corridors (joined by a connecting hallway), with open-plan
            areas and rooms of one type repeated.
        room_area: range of the mean room area in square metres.
        ceiling: range of the ceiling height in metres.
        door_width: range of the clear doorway width in metres.
        door_height: clear doorway height in metres.
        furniture: scales the expected furniture count of every category.
        hallway_prob: chance of a central hallway when there are 5 to 9 rooms.
        open_plan: in a building, chance that two adjacent living/dining/kitchen/family rooms are
            joined by a wide opening (2.2-3.6 m) instead of a doorway.
    """

    min_rooms: int = 3
    max_rooms: int = 9
    room_area: tuple[float, float] = (10.0, 18.0)
    ceiling: tuple[float, float] = (2.6, 3.0)
    door_width: tuple[float, float] = (0.9, 1.2)
    door_height: float = 2.1
    furniture: float = 1.0
    hallway_prob: float = 0.8
    open_plan: float = 0.6

    def __post_init__(self) -> None:
        """Validate the ranges."""
        if not 3 <= self.min_rooms <= self.max_rooms <= MAX_ROOMS:
            raise ValueError(f"rooms: need 3 <= min_rooms <= max_rooms <= {MAX_ROOMS}, got {self.min_rooms}..{self.max_rooms}")
        if self.furniture < 0:
            raise ValueError(f"furniture: must be >= 0, got {self.furniture}")


def generate_scene(seed: int, **options) -> Scene:
    """Generate the house of ``seed``; the same seed and options give the same house.

    Args:
        seed: any non-negative integer.
        **options: fields of :class:`SceneOptions`.

    Returns:
        The scene, after its invariants were checked.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"generate_scene: seed must be a non-negative integer, got {seed!r}")
    known = {f.name for f in fields(SceneOptions)}
    unknown = set(options) - known
    if unknown:
        raise TypeError(f"generate_scene: unknown option(s) {sorted(unknown)}; known: {sorted(known)}")
    scene = HouseBuilder(int(seed), SceneOptions(**options)).build()
    check_invariants(scene)
    return scene


# =============================================================================================
# The builder
# =============================================================================================
class HouseBuilder:
    """Builds the house of a seed, step by step (below); :mod:`tinav.scene.building` draws each floor with a subclass."""

    def __init__(self, seed: int, opts: SceneOptions):
        self.seed = seed
        self.opts = opts
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7A1]))

    def build(self) -> Scene:
        # A layout with too few rooms, or whose rooms cannot all be joined, is drawn again.
        for _ in range(50):
            rects, halls = self._layout()
            if len(rects) < self.opts.min_rooms:
                continue
            types = self._room_types(rects, halls)
            rooms = [self._room(i, t, r) for i, (t, r) in enumerate(zip(types, rects, strict=True))]
            doorways = self._doorways(rooms)
            if _connected(len(rooms), doorways):
                break
        walls, wall_rooms = self._walls(rooms, doorways)
        self.ceiling = float(self.rng.uniform(*self.opts.ceiling))
        walls = [Box(b.cx, b.cz, b.hx, b.hz, 0.0, b.y0, self.ceiling if b.y1 < 0 else b.y1) for b in walls]
        objects = self._doors(doorways)
        objects = self._furnish(rooms, doorways, walls, objects)
        objects = [SceneObject(i + 1, o.category, o.room, o.box, o.parts, o.color, o.color_name) for i, o in enumerate(objects)]
        return Scene(self.seed, self.width, self.depth, self.ceiling, rooms, doorways, walls, wall_rooms, objects)

    # -----------------------------------------------------------------------------------------
    # 1. Layout: rooms tile the house rectangle.
    # -----------------------------------------------------------------------------------------
    def _layout(self) -> tuple[list[tuple[float, float, float, float]], list[int]]:
        rng, o = self.rng, self.opts
        n = int(rng.integers(o.min_rooms, o.max_rooms + 1))
        self.building = n >= BUILDING_ROOMS
        if self.building:
            return self._building(n)
        area = n * rng.uniform(*o.room_area)
        aspect = rng.uniform(1.1, 1.7)
        w, d = round(math.sqrt(area * aspect), 3), round(math.sqrt(area / aspect), 3)
        hallway = -1
        if n >= 5 and rng.random() < o.hallway_prob:
            hw = rng.uniform(1.3, 1.7)
            d = max(d, round(hw + 5.4, 3))
            zh = rng.uniform(2.6, d - hw - 2.6)
            south = (0.0, 0.0, w, zh)
            north = (0.0, zh + hw, w, d)
            n_south = int(round((n - 1) * zh / (d - hw)))
            n_south = min(max(n_south, 1), n - 2)
            rects = self._strip(south, n_south) + self._strip(north, n - 1 - n_south)
            rects.append((0.0, zh, w, zh + hw))
            hallway = len(rects) - 1
        else:
            rects = self._bsp([(0.0, 0.0, w, d)], n)
        self.width, self.depth = w, d
        return [tuple(round(v, 4) for v in r) for r in rects], ([hallway] if hallway >= 0 else [])

    def _building(self, n: int) -> tuple[list[tuple[float, float, float, float]], list[int]]:
        """Strips of rooms along ``c`` corridors (south to north: strip, corridor, strip, ...).

        Strips are cut by connector hallways (two across a middle strip, a loop between the
        corridors; sometimes a spur across an outer strip), and rooms of one strip often open into
        each other, so the plan is a grid of passages with loops rather than one line.
        """
        rng, o = self.rng, self.opts
        # Corridors: more of them in a bigger building, so that it grows squarer rather than longer
        # and the floor within 9 m of a point grows with the area, not with one corridor's length.
        c = 1 if n <= 14 else (2 if n <= 20 else 3)
        n_strip_rooms = n - c - 2 * (c - 1) - 1  # corridors, middle connectors, about one spur
        depths = [round(float(rng.uniform(3.4, 5.4)), 3) for _ in range(c + 1)]
        halls_w = [round(float(rng.uniform(1.5, 2.1)), 3) for _ in range(c)]
        mean_area = float(rng.uniform(*o.room_area))
        w = round(max(n_strip_rooms * mean_area / sum(depths), 8.0), 3)
        counts = np.full(c + 1, n_strip_rooms // (c + 1))
        counts[: n_strip_rooms % (c + 1)] += 1
        rng.shuffle(counts)
        rects, halls, z = [], [], 0.0
        for s in range(c + 1):
            z1 = z + depths[s]
            # Connectors: hallways across a strip. Two across a middle strip close a loop between
            # the corridors; one across an outer strip is a spur. So the plan is a grid of
            # passages, not one line, and a goal at 9 m lies in many directions.
            m = 2 if 0 < s < c else int(rng.random() < 0.5)
            k = int(counts[s])
            m = min(m, max(k - 1, 0), int((w - 2.3 * k) / 2.0))
            for r, is_hall in self._cut_strip((0.0, z, w, z1), k, m):
                rects.append(r)
                if is_hall:
                    halls.append(len(rects) - 1)
            z = round(z1, 3)
            if s < c:
                rects.append((0.0, z, w, z + halls_w[s]))
                halls.append(len(rects) - 1)
                z = round(z + halls_w[s], 3)
        self.width, self.depth = w, round(z, 3)
        return [tuple(round(v, 4) for v in r) for r in rects], halls

    def _cut_strip(self, rect, k: int, m: int) -> list[tuple[tuple[float, float, float, float], bool]]:
        """``k`` rooms and ``m`` connector hallways across a strip, west to east, as ``(rect, is_hallway)``."""
        x0, z0, x1, z1 = rect
        if m <= 0:
            return [(r, False) for r in self._strip(rect, k)]
        groups = np.full(m + 1, k // (m + 1))
        groups[: k % (m + 1)] += 1
        out, x = [], x0
        cw = 1.8
        room_width = (x1 - x0) - cw * m
        for g in range(m + 1):
            xe = x1 if g == m else round(x + room_width * groups[g] / k, 3)
            if groups[g]:
                out += [(r, False) for r in self._strip((x, z0, xe, z1), int(groups[g]))]
            if g < m:
                out.append(((xe, z0, round(xe + cw, 3), z1), True))
                x = round(xe + cw, 3)
        return out

    def _strip(self, rect, k: int) -> list:
        """Cut a strip next to the hallway into ``k`` rooms, each touching the hallway."""
        x0, z0, x1, z1 = rect
        k = min(k, max(int((x1 - x0) / 2.4), 1))
        if k <= 1:
            return [rect]
        cuts = np.sort(self.rng.dirichlet(np.full(k, 4.0)).cumsum()[:-1])
        xs = [x0, *(x0 + c * (x1 - x0) for c in cuts), x1]
        # Keep every room at least 2.2 m wide.
        for i in range(1, len(xs) - 1):
            xs[i] = min(max(xs[i], xs[i - 1] + 2.2), x1 - 2.2 * (len(xs) - 1 - i))
        return [(xs[i], z0, xs[i + 1], z1) for i in range(k)]

    def _bsp(self, rects: list, n: int) -> list:
        rng = self.rng
        while len(rects) < n:
            areas = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in rects])
            order = np.argsort(-areas)
            for idx in order:
                x0, z0, x1, z1 = rects[idx]
                along_x = (x1 - x0) >= (z1 - z0)
                length = (x1 - x0) if along_x else (z1 - z0)
                if length < 4.6:
                    continue
                t = rng.uniform(max(0.35, 2.3 / length), min(0.65, 1 - 2.3 / length))
                rects.pop(idx)
                if along_x:
                    xm = x0 + t * (x1 - x0)
                    rects += [(x0, z0, xm, z1), (xm, z0, x1, z1)]
                else:
                    zm = z0 + t * (z1 - z0)
                    rects += [(x0, z0, x1, zm), (x0, zm, x1, z1)]
                break
            else:
                break  # nothing can be split further
        return rects

    # -----------------------------------------------------------------------------------------
    # 2. Room types: big rooms get public types, small rooms private ones.
    # -----------------------------------------------------------------------------------------
    _SIZE_RANK = {
        "living room": 6.0,
        "family room": 5.0,
        "dining room": 4.5,
        "kitchen": 4.0,
        "bedroom": 3.5,
        "office": 3.0,
        "laundry room": 2.0,
        "bathroom": 1.8,
        "closet": 1.0,
    }
    _EXTRA = {"bedroom": 3.0, "bathroom": 1.2, "dining room": 1.5, "office": 1.5, "laundry room": 1.0, "closet": 1.0, "family room": 0.8}

    # A building repeats bedrooms and bathrooms, as real homes do.
    _BUILDING_BASE = ["living room", "kitchen", "bedroom", "bedroom", "bathroom", "bathroom", "dining room"]
    _BUILDING_EXTRA = {
        "bedroom": 3.0,
        "bathroom": 1.6,
        "office": 1.5,
        "family room": 0.8,
        "laundry room": 0.8,
        "closet": 0.8,
        "dining room": 0.5,
    }

    def _room_types(self, rects, halls: list[int]) -> list[str]:
        rng = self.rng
        idx = [i for i in range(len(rects)) if i not in halls]
        base, extra = (
            (self._BUILDING_BASE, self._BUILDING_EXTRA)
            if self.building
            else (["living room", "kitchen", "bedroom", "bathroom"], self._EXTRA)
        )
        types = base[: len(idx)]
        names, weights = zip(*extra.items(), strict=True)
        p = np.array(weights) / sum(weights)
        while len(types) < len(idx):
            types.append(names[rng.choice(len(names), p=p)])
        ranked = sorted(types, key=lambda t: -(self._SIZE_RANK[t] + rng.normal(0, 0.6)))
        by_area = sorted(idx, key=lambda i: -((rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1])))
        out = ["hallway"] * len(rects)
        for i, t in zip(by_area, ranked, strict=True):
            out[i] = t
        return out

    def _room(self, index: int, rtype: str, rect) -> Room:
        m = MATERIALS[rtype]

        def jitter(c, k=12):
            return tuple(int(v) for v in np.clip(np.array(c) + self.rng.integers(-k, k + 1, 3), 0, 255))

        if self.building and rtype != "hallway":
            # Look-alike rooms: a wall tone of any room, a floor of its type but darker or lighter,
            # another tile size; what tells two bedrooms apart is then what stands in them.
            wall = _WALL_TONES[int(self.rng.integers(len(_WALL_TONES)))] if self.rng.random() < 0.7 else m.wall
            shade = float(self.rng.uniform(0.75, 1.2))
            floor = tuple(min(int(v * shade), 255) for v in m.floor)
            alt = tuple(min(int(v * shade), 255) for v in m.floor_alt)
            tile = round(m.tile * float(self.rng.uniform(0.7, 1.4)), 3)
            return Room(index, rtype, rect, jitter(floor, 18), jitter(alt, 18), tile, jitter(wall, 14), jitter(m.ceiling))
        return Room(index, rtype, rect, jitter(m.floor), jitter(m.floor_alt), m.tile, jitter(m.wall), jitter(m.ceiling))

    # -----------------------------------------------------------------------------------------
    # 3. Doorways: a random spanning tree of the adjacency graph, plus a few loops.
    # -----------------------------------------------------------------------------------------
    def _doorways(self, rooms: list[Room]) -> list[Doorway]:
        rng, o = self.rng, self.opts
        edges = []
        for a in rooms:
            for b in rooms:
                if b.index <= a.index:
                    continue
                shared = shared_edge(a.rect, b.rect)
                if shared is not None and shared[3] - shared[2] >= o.door_width[0] + 2 * JAMB + 0.6:
                    edges.append((a.index, b.index, shared))
        private = {"bathroom", "closet", "laundry room"}

        def priority(e):
            ta, tb = rooms[e[0]].type, rooms[e[1]].type
            score = rng.random()
            score -= 1.0 if "hallway" in (ta, tb) else 0.0
            score += 1.0 if ta in private and tb in private else 0.0
            return score

        edges.sort(key=priority)
        parent = list(range(len(rooms)))

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        chosen = []
        for e in edges:
            ra, rb = find(e[0]), find(e[1])
            if ra != rb:
                parent[ra] = rb
                chosen.append(e)
            elif (
                rooms[e[0]].type not in private
                and rooms[e[1]].type not in private
                and rng.random() < (BUILDING_LOOPS if self.building else 0.2)
            ):
                chosen.append(e)
        doorways = []
        for a, b, (axis, line, s0, s1) in chosen:
            # (A building's narrowest walls are exactly a connector wide: keep float rounding off the jambs.)
            width = float(min(rng.uniform(*o.door_width), s1 - s0 - 2 * JAMB - (0.62 if self.building else 0.6)))
            if self.building and {rooms[a].type, rooms[b].type} <= _PUBLIC | {"hallway"} and rng.random() < o.open_plan:
                # Open plan: a wide opening, a public room flowing into the next or into the corridor.
                width = float(min(rng.uniform(2.2, 3.6), s1 - s0 - 2 * JAMB - 0.62))
            half_gap = width / 2 + JAMB
            # A wall exactly as long as the widest door it allows leaves no room for the centre, and float rounding
            # may put the upper end a hair below the lower one: the door then sits at the lower end.
            lo, hi = s0 + 0.3 + half_gap, s1 - 0.3 - half_gap
            c = float(rng.uniform(lo, max(lo, hi)))
            center = (c, line) if axis == "x" else (line, c)
            doorways.append(Doorway((a, b), (round(center[0], 4), round(center[1], 4)), axis, round(width, 4), o.door_height))
        return doorways

    # -----------------------------------------------------------------------------------------
    # 4. Walls: every room owns the inner half of each of its four walls, cut at doorways.
    # -----------------------------------------------------------------------------------------
    def _walls(self, rooms: list[Room], doorways: list[Doorway]) -> tuple[list[Box], list[int]]:
        walls, owners = [], []
        for room in rooms:
            x0, z0, x1, z1 = room.rect
            # (axis, wall line, start, end, inward sign)
            edges = [("x", z0, x0, x1, 1), ("x", z1, x0, x1, -1), ("z", x0, z0, z1, 1), ("z", x1, z0, z1, -1)]
            for axis, line, s0, s1, sign in edges:
                gaps = sorted(
                    (d.center[0] if axis == "x" else d.center[1], d.width / 2 + JAMB, d.height)
                    for d in doorways
                    if room.index in d.rooms and d.axis == axis and abs((d.center[1] if axis == "x" else d.center[0]) - line) < 1e-6
                )
                start = s0
                pieces = []
                for c, hg, height in gaps:
                    pieces.append((start, c - hg, 0.0, -1.0))  # -1: full height, set with the ceiling
                    pieces.append((c - hg, c + hg, height, -1.0))  # lintel above the opening
                    start = c + hg
                pieces.append((start, s1, 0.0, -1.0))
                mid = line + sign * WALL_HALF / 2
                for a, b, y0, y1 in pieces:
                    if b - a <= 1e-6:
                        continue
                    if axis == "x":
                        walls.append(Box((a + b) / 2, mid, (b - a) / 2, WALL_HALF / 2, 0.0, y0, y1))
                    else:
                        walls.append(Box(mid, (a + b) / 2, WALL_HALF / 2, (b - a) / 2, 0.0, y0, y1))
                    owners.append(room.index)
        return walls, owners

    # -----------------------------------------------------------------------------------------
    # 5. Door frames: an object of category "door" in every doorway, so instructions and the
    #    ERG can name doors.
    # -----------------------------------------------------------------------------------------
    def _doors(self, doorways: list[Doorway]) -> list[SceneObject]:
        cat = CATEGORIES[[c.name for c in CATEGORIES].index(DOOR_CATEGORY)]
        out = []
        for d in doorways:
            color_name = str(self.rng.choice(cat.colors))
            hw, depth = d.width / 2 + JAMB, 2 * WALL_HALF + 0.04
            local = [
                (-(hw - JAMB / 2), 0.0, JAMB / 2, depth / 2, 0.0, d.height),
                (hw - JAMB / 2, 0.0, JAMB / 2, depth / 2, 0.0, d.height),
                (0.0, 0.0, hw, depth / 2, d.height, d.height + 0.08),
            ]
            yaw = 0.0 if d.axis == "x" else math.pi / 2
            parts = tuple(place_local(d.center[0], d.center[1], yaw, lb) for lb in local)
            box = place_local(d.center[0], d.center[1], yaw, (0.0, 0.0, hw, depth / 2, 0.0, d.height + 0.08))
            out.append(SceneObject(0, DOOR_CATEGORY, d.rooms[0], box, parts, self._color(color_name), color_name))
        return out

    # -----------------------------------------------------------------------------------------
    # 6. Furniture by room-type rules, rejecting overlaps, blocked doorways and broken paths.
    # -----------------------------------------------------------------------------------------
    def _furnish(self, rooms, doorways, walls, objects) -> list[SceneObject]:
        rng = self.rng
        for room in rooms:
            wanted: list[Category] = []
            for cat in CATEGORIES:
                lam = cat.rooms.get(room.type, 0.0) * self.opts.furniture
                count = int(lam) + int(rng.random() < lam - int(lam))
                wanted += [cat] * count
            # Big things first, so that a bed finds its wall before the nightstands do.
            wanted.sort(key=lambda c: -(c.size[0][1] * c.size[1][1]))
            room_doors = [d for d in doorways if room.index in d.rooms]
            checker = PathChecker(room, room_doors, walls, objects)
            for cat in wanted:
                for _ in range(12):
                    obj = self._propose(cat, room, room_doors, objects)
                    if obj is None:
                        continue
                    if not _is_obstacle_object(obj) or checker.still_connected(obj):
                        objects.append(obj)
                        if _is_obstacle_object(obj):
                            checker.add(obj)
                        break
        return objects

    def _color(self, name: str) -> tuple[int, int, int]:
        base = np.array(COLORS[name])
        return tuple(int(v) for v in np.clip(base + self.rng.integers(-10, 11, 3), 0, 255))

    def _propose(self, cat: Category, room: Room, doors: list[Doorway], objects: list[SceneObject]) -> SceneObject | None:
        rng = self.rng
        x0, z0, x1, z1 = room.rect
        ix0, iz0, ix1, iz1 = x0 + WALL_HALF, z0 + WALL_HALF, x1 - WALL_HALF, z1 - WALL_HALF
        (wl, wh), (dl, dh), (hl, hh) = cat.size
        w, d, h = rng.uniform(wl, wh), rng.uniform(dl, dh), rng.uniform(hl, hh)
        y0 = 0.0
        if cat.placement in ("wall", "mounted"):
            # A wall, chosen by length: (yaw that puts the back to it, centre of that wall line).
            sides = [
                (0.0, "x", iz1, ix0, ix1),  # back to +z
                (math.pi, "x", iz0, ix0, ix1),  # back to -z
                (math.pi / 2, "z", ix1, iz0, iz1),  # back to +x
                (-math.pi / 2, "z", ix0, iz0, iz1),  # back to -x
            ]
            lengths = np.array([s[4] - s[3] for s in sides])
            yaw, axis, line, s0, s1 = sides[rng.choice(4, p=lengths / lengths.sum())]
            if s1 - s0 < w + 0.02:
                return None
            u = rng.uniform(s0 + w / 2 + 0.01, s1 - w / 2 - 0.01)
            back = 1.0 if yaw in (0.0, math.pi / 2) else -1.0
            off = line - back * (d / 2 + 0.005)
            cx, cz = (u, off) if axis == "x" else (off, u)
            if cat.placement == "mounted":
                y0 = rng.uniform(*cat.elevation)
                if y0 + h > self.ceiling - 0.05:
                    return None
        elif cat.placement == "ceiling":
            cx, cz = rng.uniform(ix0 + w / 2, ix1 - w / 2), rng.uniform(iz0 + d / 2, iz1 - d / 2)
            cx = 0.5 * cx + 0.5 * (ix0 + ix1) / 2
            cz = 0.5 * cz + 0.5 * (iz0 + iz1) / 2
            yaw = 0.0
            y0 = self.ceiling - h
        else:
            margin = 0.3 if cat.placement == "free" else 0.1
            if ix1 - ix0 < w + 2 * margin or iz1 - iz0 < w + 2 * margin:
                return None
            cx, cz = rng.uniform(ix0 + margin + w / 2, ix1 - margin - w / 2), rng.uniform(iz0 + margin + w / 2, iz1 - margin - w / 2)
            if cat.placement in ("center", "flat"):
                cx = 0.4 * cx + 0.6 * (ix0 + ix1) / 2
                cz = 0.4 * cz + 0.6 * (iz0 + iz1) / 2
                long_x = (ix1 - ix0) >= (iz1 - iz0)
                yaw = (0.0 if long_x else math.pi / 2) + rng.normal(0, 0.05)
            elif rng.random() < 0.5:
                yaw = rng.integers(4) * math.pi / 2 + rng.normal(0, 0.2)
            else:
                yaw = rng.uniform(-math.pi, math.pi)
        yaw = float(yaw)
        parts = tuple(place_local(cx, cz, yaw, lb) for lb in shape_parts(cat.shape, w, d, h, y0))
        box = Box(float(cx), float(cz), w / 2, d / 2, yaw, y0, y0 + h)
        # Inside the room's inner rectangle.
        corners = box.corners()
        if corners[:, 0].min() < ix0 - 1e-6 or corners[:, 0].max() > ix1 + 1e-6:
            return None
        if corners[:, 1].min() < iz0 - 1e-6 or corners[:, 1].max() > iz1 + 1e-6:
            return None
        flat = cat.placement == "flat"
        if box.is_obstacle() and not flat:
            # Clear of every doorway, and of every doorway opening's wall stretch when mounted.
            for door in doors:
                if boxes_overlap(box, door.clearance(DOOR_CLEARANCE), gap=0.0):
                    return None
        for other in objects:
            if flat != (_category_placement(other.category) == "flat"):
                continue  # rugs lie under furniture
            if boxes_overlap(box, other.box, gap=0.03):
                return None
        color_name = str(rng.choice(cat.colors))
        return SceneObject(0, cat.name, room.index, box, parts, self._color(color_name), color_name)


_PLACEMENT = {c.name: c.placement for c in CATEGORIES}


def _category_placement(name: str) -> str:
    return _PLACEMENT[name] if name != DOOR_CATEGORY else "wall"


def _is_obstacle_object(obj: SceneObject) -> bool:
    return any(p.is_obstacle() for p in obj.parts)


def _connected(n_rooms: int, doorways: list[Doorway]) -> bool:
    adj = {i: set() for i in range(n_rooms)}
    for d in doorways:
        adj[d.rooms[0]].add(d.rooms[1])
        adj[d.rooms[1]].add(d.rooms[0])
    seen, stack = {0}, [0]
    while stack:
        for nb in adj[stack.pop()] - seen:
            seen.add(nb)
            stack.append(nb)
    return len(seen) == n_rooms


# =============================================================================================
# Invariants
# =============================================================================================
def check_invariants(scene: Scene) -> None:
    """Assert what every generated house guarantees.

    - 3 to 34 rooms (30 drawn, plus a building's spurs) tile the house rectangle without overlap;
    - the doorways connect every room;
    - no furniture obstacle stands in a doorway's clearance;
    - every doorway and every room is reachable on the navigability grid from every other;
    - instance ids run 1..K and every object lies in its room.

    Raises:
        SceneInvariantError: naming the broken invariant.
    """

    def require(ok: bool, what: str) -> None:
        if not ok:
            raise SceneInvariantError(f"scene {scene.scene_id}: {what}")

    require(3 <= len(scene.rooms) <= MAX_ROOMS_BUILT, f"{len(scene.rooms)} rooms, expected 3..{MAX_ROOMS_BUILT}")
    total = sum(r.area for r in scene.rooms)
    require(abs(total - scene.width * scene.depth) < 1e-3, "rooms do not tile the house")
    for a in scene.rooms:
        for b in scene.rooms:
            if a.index < b.index:
                ox = min(a.rect[2], b.rect[2]) - max(a.rect[0], b.rect[0])
                oz = min(a.rect[3], b.rect[3]) - max(a.rect[1], b.rect[1])
                require(ox <= 1e-6 or oz <= 1e-6, f"rooms {a.index} and {b.index} overlap")
    require(_connected(len(scene.rooms), scene.doorways), "the doorways do not connect every room")
    # Doorways are clear of furniture.
    for k, d in enumerate(scene.doorways):
        clear = d.clearance(DOOR_CLEARANCE)
        for obj in scene.objects:
            if obj.category == DOOR_CATEGORY or _category_placement(obj.category) == "flat":
                continue
            for p in obj.parts:
                require(not (p.is_obstacle() and boxes_overlap(p, clear)), f"{obj.category} #{obj.instance_id} blocks doorway {k}")
    # Everything is reachable for the agent.
    grid = scene.navigability()
    labels, _ = ndimage.label(grid.free)
    comp = set()
    for k, d in enumerate(scene.doorways):
        for sign in (-1, 1):
            off = (0.0, sign * 0.45) if d.axis == "x" else (sign * 0.45, 0.0)
            i, j = grid.cell_of(d.center[0] + off[0], d.center[1] + off[1])
            require(bool(grid.free[i, j]), f"doorway {k} is not navigable")
            comp.add(int(labels[i, j]))
    require(len(comp) == 1, "doorways are not all connected for the agent")
    main = labels == next(iter(comp))
    for r in scene.rooms:
        x0, z0, x1, z1 = r.rect
        i0, j0 = grid.cell_of(x0, z0)
        i1, j1 = grid.cell_of(x1, z1)
        require(bool(main[i0 : i1 + 1, j0 : j1 + 1].any()), f"room {r.index} ({r.type}) is not reachable")
    for k, obj in enumerate(scene.objects):
        require(obj.instance_id == k + 1, f"object {k} has instance id {obj.instance_id}")
        x0, z0, x1, z1 = scene.rooms[obj.room].rect
        cx, cz = obj.box.cx, obj.box.cz
        require(x0 - 0.2 <= cx <= x1 + 0.2 and z0 - 0.2 <= cz <= z1 + 0.2, f"object {k} lies outside its room")
