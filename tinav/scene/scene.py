"""The :class:`Scene`: a procedurally generated, furnished, multi-room house.

Frame: the Habitat world frame. ``y`` is up and the floor is the plane ``y = 0``; the house
covers ``x in [0, width]`` and ``z in [0, depth]``. A box's ``yaw`` rotates it about ``+y``
with the same sign as an agent heading (positive turns left seen from above), so a local point
``(lx, lz)`` lies at ``(cx + cos(yaw) lx + sin(yaw) lz, cz - sin(yaw) lx + cos(yaw) lz)``.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tinav.errors import InputError
from tinav.scene.box import AGENT_HEIGHT, AGENT_RADIUS, STEP_HEIGHT, Box
from tinav.scene.categories import CATEGORY_INDEX
from tinav.scene.levels import RAILING_COLOR, SLAB_COLOR, STEP_COLOR, Level, Staircase, slab_boxes

SCENE_FORMAT = "tinav-scene"
SCENE_VERSION = 1


class SceneFormatError(InputError):
    """A scene file is malformed or of another version. The message names file and field."""


@dataclass(frozen=True)
class Room:
    """A rectangular room.

    Attributes:
        index: position in :attr:`Scene.rooms`.
        type: the room type (see :data:`tinav.scene.categories.ROOM_TYPES`).
        rect: ``(x0, z0, x1, z1)`` floor rectangle, wall inner faces included.
        floor: floor colour.
        floor_alt: second floor tone of the tile pattern.
        tile: tile period in metres.
        wall: wall colour.
        ceiling: ceiling colour.
        level: the floor it is on (0 in a house of one floor).
    """

    index: int
    type: str
    rect: tuple[float, float, float, float]
    floor: tuple[int, int, int]
    floor_alt: tuple[int, int, int]
    tile: float
    wall: tuple[int, int, int]
    ceiling: tuple[int, int, int]
    level: int = 0

    @property
    def center(self) -> tuple[float, float]:
        """The rectangle centre ``(x, z)``."""
        x0, z0, x1, z1 = self.rect
        return (x0 + x1) / 2, (z0 + z1) / 2

    @property
    def area(self) -> float:
        """Floor area in square metres."""
        x0, z0, x1, z1 = self.rect
        return (x1 - x0) * (z1 - z0)


@dataclass(frozen=True)
class Doorway:
    """An opening in the wall between two rooms.

    Attributes:
        rooms: the two room indices.
        center: ``(x, z)`` of the opening's centre, on the wall line.
        axis: ``"x"`` if the wall runs along x (the passage crosses it along z), else ``"z"``.
        width: clear width of the opening in metres.
        height: clear height in metres.
    """

    rooms: tuple[int, int]
    center: tuple[float, float]
    axis: str
    width: float
    height: float

    def clearance(self, depth: float) -> Box:
        """Return the box in front of and behind the opening that furniture must keep clear."""
        cx, cz = self.center
        half_w = self.width / 2 + 0.1
        if self.axis == "x":
            return Box(cx, cz, half_w, depth, 0.0, 0.0, self.height)
        return Box(cx, cz, depth, half_w, 0.0, 0.0, self.height)


@dataclass(frozen=True)
class SceneObject:
    """A furniture instance.

    Attributes:
        instance_id: its id in the semantic sensor (>= 1).
        category: category name (see :data:`tinav.scene.categories.CATEGORY_NAMES`).
        room: index of the room it stands in.
        box: the bounding box of the whole object.
        parts: the boxes it is built from (rendered and collided).
        color: its sRGB colour.
        color_name: the colour's name, for instructions.
    """

    instance_id: int
    category: str
    room: int
    box: Box
    parts: tuple[Box, ...]
    color: tuple[int, int, int]
    color_name: str

    @property
    def position(self) -> np.ndarray:
        """The centre of the bounding box as ``[x, y, z]``."""
        b = self.box
        return np.array([b.cx, (b.y0 + b.y1) / 2, b.cz])


@dataclass
class Scene:
    """A generated house. Build one with :func:`tinav.scene.generate_scene`.

    Attributes:
        seed: the seed it was generated from.
        width: extent along x in metres.
        depth: extent along z in metres.
        ceiling_height: height of the ceiling plane.
        rooms: the rooms; they tile the house rectangle.
        doorways: the openings that connect rooms.
        walls: wall boxes (full height, or lintels above doorways), each facing one room.
        wall_rooms: for each wall box, the room whose colour it shows.
        objects: the furniture; ``objects[k].instance_id == k + 1``.
        levels: the floors of a building (:func:`tinav.scene.generate_building`); empty in a house of one floor,
            whose floor is ``y = 0`` and whose ceiling is ``ceiling_height``. In a building, ``ceiling_height`` is
            every floor's clear height, and rooms, walls and objects of floor ``k`` stand on ``levels[k].y``.
        stairs: the staircases between the floors.
    """

    seed: int
    width: float
    depth: float
    ceiling_height: float
    rooms: list[Room]
    doorways: list[Doorway]
    walls: list[Box]
    wall_rooms: list[int]
    objects: list[SceneObject]
    levels: list[Level] = field(default_factory=list)
    stairs: list[Staircase] = field(default_factory=list)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    # -----------------------------------------------------------------------------------------
    # Identity
    # -----------------------------------------------------------------------------------------
    @property
    def scene_id(self) -> str:
        """A stable name, ``house_<seed>``."""
        return f"house_{self.seed:06d}"

    def __eq__(self, other: object) -> bool:
        """Scenes are equal when their serialised contents are equal."""
        return isinstance(other, Scene) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:  # scenes are used as cache keys by identity
        """Hash by identity: scenes are mutable containers."""
        return id(self)

    # -----------------------------------------------------------------------------------------
    # Queries
    # -----------------------------------------------------------------------------------------
    @property
    def multifloor(self) -> bool:
        """Whether the scene is a building of more than one floor."""
        return len(self.levels) > 1

    @property
    def height(self) -> float:
        """The height of the top ceiling."""
        return self.levels[-1].top if self.levels else self.ceiling_height

    def level_of(self, y: float) -> int:
        """The floor whose storey holds height ``y`` (its surface up to its ceiling), or -1 inside a slab."""
        if not self.levels:
            return 0
        for lv in self.levels:
            if lv.contains(y):
                return lv.index
        return -1

    def slabs(self) -> list[tuple[Box, int]]:
        """The slabs between floors, as ``(box, level above)`` (none in a house of one floor; cached)."""
        if "slabs" not in self._cache:
            self._cache["slabs"] = slab_boxes(self.width, self.depth, self.levels, self.stairs)
        return self._cache["slabs"]

    def room_at(self, x: float, z: float) -> int:
        """Return the index of the room containing ``(x, z)``, or -1 outside the house."""
        for room in self.rooms:
            x0, z0, x1, z1 = room.rect
            if x0 <= x <= x1 and z0 <= z <= z1:
                return room.index
        return -1

    def obstacles(self, step: float = STEP_HEIGHT, height: float = AGENT_HEIGHT) -> list[Box]:
        """Return every box that meets the agent body's height range, walls and furniture."""
        boxes = [b for b in self.walls if b.is_obstacle(step, height)]
        for obj in self.objects:
            boxes.extend(p for p in obj.parts if p.is_obstacle(step, height))
        return boxes

    def navigability(self, radius: float = AGENT_RADIUS, resolution: float = 0.05) -> NavGrid:
        """Return the grid of floor cells where an agent of ``radius`` fits (cached); a house of one floor only.

        Raises:
            InputError: for a building, whose floors each have a grid (``tinav.scene.building.level_grid``).
        """
        if self.multifloor:
            raise InputError(f"{self.scene_id} has {len(self.levels)} floors: its grids are tinav.scene.building.level_grid(scene, floor)")
        key = f"nav:{radius:.4f}:{resolution:.4f}"
        if key not in self._cache:
            self._cache[key] = NavGrid.build(self, radius, resolution)
        return self._cache[key]

    def sample_navigable(self, rng: np.random.Generator, radius: float = AGENT_RADIUS) -> np.ndarray:
        """Return a floor point ``[x, 0, z]`` where the agent fits, drawn from ``rng``."""
        grid = self.navigability(radius)
        cells = grid.free_cells
        i, j = cells[rng.integers(len(cells))]
        x, z = grid.cell_center(i, j)
        return np.array([x, 0.0, z], dtype=np.float64)

    # -----------------------------------------------------------------------------------------
    # Files
    # -----------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Return the scene as plain JSON-able data (the file's payload)."""
        return {
            "format": SCENE_FORMAT,
            "version": SCENE_VERSION,
            "seed": self.seed,
            "width": self.width,
            "depth": self.depth,
            "ceiling_height": self.ceiling_height,
            "rooms": [
                {
                    "type": r.type,
                    "rect": list(r.rect),
                    "floor": list(r.floor),
                    "floor_alt": list(r.floor_alt),
                    "tile": r.tile,
                    "wall": list(r.wall),
                    "ceiling": list(r.ceiling),
                    **({"level": r.level} if self.levels else {}),
                }
                for r in self.rooms
            ],
            "doorways": [
                {"rooms": list(d.rooms), "center": list(d.center), "axis": d.axis, "width": d.width, "height": d.height}
                for d in self.doorways
            ],
            "walls": [b.to_list() + [r] for b, r in zip(self.walls, self.wall_rooms, strict=True)],
            "objects": [
                {
                    "category": o.category,
                    "room": o.room,
                    "box": o.box.to_list(),
                    "parts": [p.to_list() for p in o.parts],
                    "color": list(o.color),
                    "color_name": o.color_name,
                }
                for o in self.objects
            ],
            # A building's floors and stairs; a house of one floor writes neither, so its file is as before.
            **({"levels": [[lv.y, lv.ceiling] for lv in self.levels], "stairs": [s.to_dict() for s in self.stairs]} if self.levels else {}),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the scene to ``path`` (gzipped JSON), atomically."""
        path = Path(path)
        payload = json.dumps(self.to_dict(), separators=(",", ":")).encode()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
                f.write(payload)
            os.chmod(tmp, 0o644)  # mkstemp makes it owner-only
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> Scene:
        """Read a scene written by :meth:`save`.

        Raises:
            SceneFormatError: if the file is not a scene file of this version, or a field is
                missing or malformed. The message names the file and the field.
        """
        path = Path(path)
        try:
            with gzip.open(path, "rb") as f:
                data = json.loads(f.read())
        except FileNotFoundError:
            raise SceneFormatError(f"{path}: no such scene file") from None
        except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise SceneFormatError(f"{path}: not a gzipped JSON scene file ({e})") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> Scene:
        """Build a scene from :meth:`to_dict` data, validating every field.

        Raises:
            SceneFormatError: naming ``source`` and the first bad field.
        """
        v = _Validator(source)
        v.require(isinstance(data, dict), "top level", "expected a JSON object")
        v.require(data.get("format") == SCENE_FORMAT, "format", f"expected {SCENE_FORMAT!r}, got {data.get('format')!r}")
        version = data.get("version")
        v.require(version == SCENE_VERSION, "version", f"file has version {version!r}, this tinav reads {SCENE_VERSION}")
        seed = v.integer(data, "seed")
        width = v.number(data, "width", positive=True)
        depth = v.number(data, "depth", positive=True)
        ceiling = v.number(data, "ceiling_height", positive=True)
        levels = v.levels(data, ceiling) if "levels" in data else []
        rooms = []
        for i, r in enumerate(v.list_of(data, "rooms")):
            name = f"rooms[{i}]"
            v.require(isinstance(r, dict), name, "expected an object")
            rtype = v.string(r, "type", name)
            rooms.append(
                Room(
                    i,
                    rtype,
                    tuple(v.numbers(r, "rect", 4, name)),
                    v.color(r, "floor", name),
                    v.color(r, "floor_alt", name),
                    v.number(r, "tile", name, positive=True),
                    v.color(r, "wall", name),
                    v.color(r, "ceiling", name),
                    v.level(r, name, len(levels)) if levels else 0,
                )
            )
        v.require(len(rooms) > 0, "rooms", "a scene needs at least one room")
        doorways = []
        for i, d in enumerate(v.list_of(data, "doorways")):
            name = f"doorways[{i}]"
            v.require(isinstance(d, dict), name, "expected an object")
            pair = v.numbers(d, "rooms", 2, name)
            v.require(all(float(p).is_integer() and 0 <= p < len(rooms) for p in pair), f"{name}.rooms", "room index out of range")
            axis = v.string(d, "axis", name)
            v.require(axis in ("x", "z"), f"{name}.axis", f"expected 'x' or 'z', got {axis!r}")
            doorways.append(
                Doorway(
                    (int(pair[0]), int(pair[1])),
                    tuple(v.numbers(d, "center", 2, name)),
                    axis,
                    v.number(d, "width", name, positive=True),
                    v.number(d, "height", name, positive=True),
                )
            )
        walls, wall_rooms = [], []
        for i, w in enumerate(v.list_of(data, "walls")):
            name = f"walls[{i}]"
            v.require(isinstance(w, list) and len(w) == 8, name, "expected 8 numbers [cx, cz, hx, hz, yaw, y0, y1, room]")
            walls.append(v.box(w[:7], name))
            room = w[7]
            v.require(isinstance(room, int) and 0 <= room < len(rooms), f"{name}[7]", "room index out of range")
            wall_rooms.append(room)
        objects = []
        for i, o in enumerate(v.list_of(data, "objects")):
            name = f"objects[{i}]"
            v.require(isinstance(o, dict), name, "expected an object")
            cat = v.string(o, "category", name)
            v.require(cat in CATEGORY_INDEX, f"{name}.category", f"unknown category {cat!r}")
            room = o.get("room")
            v.require(isinstance(room, int) and 0 <= room < len(rooms), f"{name}.room", "room index out of range")
            box = v.box(o.get("box"), f"{name}.box")
            parts = v.list_of(o, "parts", name)
            v.require(len(parts) > 0, f"{name}.parts", "an object needs at least one part")
            objects.append(
                SceneObject(
                    i + 1,
                    cat,
                    room,
                    box,
                    tuple(v.box(p, f"{name}.parts[{k}]") for k, p in enumerate(parts)),
                    v.color(o, "color", name),
                    v.string(o, "color_name", name),
                )
            )
        stairs = []
        for i, st in enumerate(v.list_of(data, "stairs") if levels else []):
            stairs.append(v.staircase(st, f"stairs[{i}]", len(levels), len(rooms)))
        return cls(seed, width, depth, ceiling, rooms, doorways, walls, wall_rooms, objects, levels, stairs)

    def export_mesh(self, path: str | os.PathLike) -> None:
        """Write a triangle mesh of the house (``.glb``, ``.obj`` or ``.ply``) in metres.

        The mesh is in the Habitat world frame (y up) with per-face colours: floors, ceilings
        left out so that a viewer looks in from above, walls and furniture.
        """
        import trimesh

        path = Path(path)
        meshes = []

        def add(box: Box, color: tuple[int, int, int]) -> None:
            if box.y1 - box.y0 <= 0:
                return
            m = trimesh.creation.box(extents=(2 * box.hx, box.y1 - box.y0, 2 * box.hz))
            c, s = math.cos(box.yaw), math.sin(box.yaw)
            t = np.eye(4)
            t[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
            t[:3, 3] = [box.cx, (box.y0 + box.y1) / 2, box.cz]
            m.apply_transform(t)
            m.visual.face_colors = [*color, 255]
            meshes.append(m)

        for room in self.rooms:
            x0, z0, x1, z1 = room.rect
            y = self.levels[room.level].y if self.levels else 0.0
            if y == 0.0:  # the ground floor; the floors above are the slabs' tops
                add(Box((x0 + x1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (z1 - z0) / 2, 0.0, -0.02, 0.0), room.floor)
        for box, r in zip(self.walls, self.wall_rooms, strict=True):
            add(box, self.rooms[r].wall)
        for obj in self.objects:
            for part in obj.parts:
                add(part, obj.color)
        for st in self.stairs:
            for box in st.steps:
                add(box, STEP_COLOR)
            for box in st.railings:
                add(box, RAILING_COLOR)
        for box, _ in self.slabs():
            add(box, SLAB_COLOR)
        mesh = trimesh.util.concatenate(meshes)
        suffix = path.suffix.lower()
        if suffix not in (".glb", ".obj", ".ply"):
            raise ValueError(f"{path}: mesh format must be .glb, .obj or .ply, not {suffix!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp{suffix}")
        mesh.export(tmp)
        os.replace(tmp, path)


class _Validator:
    """Checks fields of a scene payload and raises a one-line :class:`SceneFormatError`."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field_name: str, why: str) -> None:
        raise SceneFormatError(f"{self.source}: field '{field_name}': {why}")

    def require(self, ok: bool, field_name: str, why: str) -> None:
        if not ok:
            self.fail(field_name, why)

    @staticmethod
    def _name(parent: str, key: str) -> str:
        return f"{parent}.{key}" if parent else key

    def _get(self, d: dict, key: str, parent: str) -> Any:
        if key not in d:
            self.fail(self._name(parent, key), "missing")
        return d[key]

    def number(self, d: dict, key: str, parent: str = "", positive: bool = False) -> float:
        x = self._get(d, key, parent)
        ok = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        self.require(ok, self._name(parent, key), f"expected a finite number, got {x!r}")
        if positive:
            self.require(x > 0, self._name(parent, key), f"expected a positive number, got {x!r}")
        return float(x)

    def integer(self, d: dict, key: str, parent: str = "") -> int:
        x = self._get(d, key, parent)
        self.require(isinstance(x, int) and not isinstance(x, bool), self._name(parent, key), f"expected an integer, got {x!r}")
        return int(x)

    def string(self, d: dict, key: str, parent: str = "") -> str:
        x = self._get(d, key, parent)
        self.require(isinstance(x, str), self._name(parent, key), f"expected a string, got {x!r}")
        return x

    def list_of(self, d: dict, key: str, parent: str = "") -> list:
        x = self._get(d, key, parent)
        self.require(isinstance(x, list), self._name(parent, key), "expected a list")
        return x

    def numbers(self, d: dict, key: str, n: int, parent: str = "") -> list[float]:
        x = self._get(d, key, parent)
        name = self._name(parent, key)
        ok = isinstance(x, list) and len(x) == n and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)
        self.require(ok, name, f"expected {n} numbers, got {x!r}")
        self.require(all(math.isfinite(v) for v in x), name, "numbers must be finite")
        return [float(v) for v in x]

    def color(self, d: dict, key: str, parent: str = "") -> tuple[int, int, int]:
        x = self._get(d, key, parent)
        ok = isinstance(x, list) and len(x) == 3 and all(isinstance(v, int) and 0 <= v <= 255 for v in x)
        self.require(ok, self._name(parent, key), f"expected 3 integers in 0..255, got {x!r}")
        return (x[0], x[1], x[2])

    def levels(self, data: dict, ceiling: float) -> list[Level]:
        rows = self.list_of(data, "levels")
        out = []
        for i, row in enumerate(rows):
            ok = isinstance(row, list) and len(row) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
            self.require(ok and all(math.isfinite(v) for v in row), f"levels[{i}]", "expected [y, ceiling], two finite numbers")
            self.require(row[1] > 0 and (i == 0 or row[0] > out[-1].top), f"levels[{i}]", "floors must stack, each above the last ceiling")
            out.append(Level(i, float(row[0]), float(row[1])))
        self.require(len(out) >= 2, "levels", "a building has at least two floors (a house of one floor has no 'levels')")
        self.require(out[0].y == 0.0, "levels[0]", "the ground floor lies at y = 0")
        return out

    def level(self, d: dict, parent: str, n_levels: int) -> int:
        x = self.integer(d, "level", parent)
        self.require(0 <= x < n_levels, f"{parent}.level", f"floor {x} out of range 0..{n_levels - 1}")
        return x

    def staircase(self, st: Any, name: str, n_levels: int, n_rooms: int) -> Staircase:
        self.require(isinstance(st, dict), name, "expected an object")
        lower = self.integer(st, "lower", name)
        upper = self.integer(st, "upper", name)
        self.require(0 <= lower < n_levels - 1 and upper == lower + 1, f"{name}.upper", "a staircase joins floor k to floor k + 1")
        kind = self.string(st, "kind", name)
        self.require(kind in ("straight", "L"), f"{name}.kind", f"expected 'straight' or 'L', got {kind!r}")
        steps = tuple(self.box(b, f"{name}.steps[{k}]") for k, b in enumerate(self.list_of(st, "steps", name)))
        self.require(len(steps) >= 2, f"{name}.steps", "a staircase has at least two steps")
        landing = self.integer(st, "landing", name)
        self.require(0 <= landing < len(steps), f"{name}.landing", "step index out of range")
        railings = tuple(self.box(b, f"{name}.railings[{k}]") for k, b in enumerate(self.list_of(st, "railings", name)))
        path = self.list_of(st, "path", name)
        for k, p in enumerate(path):
            ok = isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
            self.require(ok and all(math.isfinite(v) for v in p), f"{name}.path[{k}]", "expected [x, y, z]")
        self.require(len(path) >= 2, f"{name}.path", "a path has at least two points")
        room = self.integer(st, "room", name)
        self.require(0 <= room < n_rooms, f"{name}.room", "room index out of range")
        opening = tuple(self.numbers(st, "opening", 4, name))
        self.require(opening[2] > opening[0] and opening[3] > opening[1], f"{name}.opening", "expected x0 < x1 and z0 < z1")
        return Staircase(lower, upper, kind, steps, landing, railings, opening, tuple(tuple(float(v) for v in p) for p in path), room)

    def box(self, x: Any, name: str) -> Box:
        ok = isinstance(x, list) and len(x) == 7 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)
        self.require(ok, name, "expected 7 numbers [cx, cz, hx, hz, yaw, y0, y1]")
        self.require(all(math.isfinite(v) for v in x), name, "numbers must be finite")
        self.require(x[2] >= 0 and x[3] >= 0, name, "half sizes must be >= 0")
        self.require(x[6] >= x[5], name, "top y1 is below bottom y0")
        return Box(*(float(v) for v in x))


@dataclass
class NavGrid:
    """Floor cells where the agent's footprint fits, at a fixed resolution.

    Cell ``(i, j)`` has its centre at ``(origin_x + (j + 0.5) res, origin_z + (i + 0.5) res)``:
    rows run along z and columns along x.

    Attributes:
        free: ``(rows, cols)`` bool, True where a disc of ``radius`` around the centre is clear.
        clearance: ``(rows, cols)`` float, a lower bound of the distance to the nearest obstacle.
        origin: ``(x, z)`` of the grid's corner.
        resolution: cell size in metres.
        radius: the agent radius the grid was built for.
    """

    free: np.ndarray
    clearance: np.ndarray
    origin: tuple[float, float]
    resolution: float
    radius: float

    @classmethod
    def build(cls, scene: Scene, radius: float, resolution: float, obstacles: list[Box] | None = None) -> NavGrid:
        """Rasterise the scene's obstacles (or ``obstacles``: one floor's of a building) and keep cells with enough clearance."""
        from scipy import ndimage

        margin = 0.5
        ox, oz = -margin, -margin
        cols = int(math.ceil((scene.width + 2 * margin) / resolution))
        rows = int(math.ceil((scene.depth + 2 * margin) / resolution))
        xs = ox + (np.arange(cols) + 0.5) * resolution
        zs = oz + (np.arange(rows) + 0.5) * resolution
        occ = np.ones((rows, cols), dtype=bool)
        inside_x = (xs > 0) & (xs < scene.width)
        inside_z = (zs > 0) & (zs < scene.depth)
        occ[np.ix_(inside_z, inside_x)] = False
        # Near an obstacle the clearance is exact: the distance from the cell centre to the
        # nearest footprint within ``near`` (a box thinner than a cell can fall between cell
        # centres, so a raster alone can miss it). Farther out, a lower bound from the distance
        # transform of a conservative raster, where a cell is occupied when its square may touch
        # a footprint (its centre within half a cell diagonal): every footprint point then lies
        # in an occupied cell, and the distance between centres less half a diagonal is a bound.
        near = 0.5
        half_diag = resolution * math.sqrt(0.5)
        gx, gz = np.meshgrid(xs, zs)
        exact = np.minimum(np.minimum(gx, scene.width - gx), np.minimum(gz, scene.depth - gz))  # to the house's edge
        for box in scene.obstacles() if obstacles is None else obstacles:
            x0, z0, x1, z1 = box.aabb()
            j0, j1 = max(int((x0 - near - ox) / resolution) - 1, 0), min(int((x1 + near - ox) / resolution) + 2, cols)
            i0, i1 = max(int((z0 - near - oz) / resolution) - 1, 0), min(int((z1 + near - oz) / resolution) + 2, rows)
            if j0 >= j1 or i0 >= i1:
                continue
            gx, gz = np.meshgrid(xs[j0:j1], zs[i0:i1])
            d = box.distance(gx, gz)
            exact[i0:i1, j0:j1] = np.minimum(exact[i0:i1, j0:j1], d)
            occ[i0:i1, j0:j1] |= d <= half_diag
        far = np.maximum(ndimage.distance_transform_edt(~occ) * resolution - half_diag, near)
        outside = ~(inside_z[:, None] & inside_x[None, :])
        clearance = np.where(outside, 0.0, np.where(exact < near, exact, far))
        return cls(clearance > radius, clearance, (ox, oz), resolution, radius)

    @property
    def free_cells(self) -> np.ndarray:
        """``(n, 2)`` row/column indices of the free cells (cached)."""
        if not hasattr(self, "_free_cells"):
            self._free_cells = np.argwhere(self.free)
        return self._free_cells

    def cell_center(self, i: int, j: int) -> tuple[float, float]:
        """Return the ``(x, z)`` centre of cell ``(i, j)``."""
        return (self.origin[0] + (j + 0.5) * self.resolution, self.origin[1] + (i + 0.5) * self.resolution)

    def cell_of(self, x: float | np.ndarray, z: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the ``(i, j)`` indices of the cells containing points (clipped to the grid)."""
        j = np.clip(np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(int), 0, self.free.shape[1] - 1)
        i = np.clip(np.floor((np.asarray(z) - self.origin[1]) / self.resolution).astype(int), 0, self.free.shape[0] - 1)
        return i, j

    def is_free(self, x: float, z: float) -> bool:
        """Return whether the cell containing ``(x, z)`` is free."""
        i, j = self.cell_of(x, z)
        return bool(self.free[i, j])
