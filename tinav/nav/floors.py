"""Geodesic distances and shortest routes in buildings of several floors.

A building's walkable space is its floors, each a :class:`~tinav.scene.NavGrid` (:func:`~tinav.scene.building.level_grid`),
joined by its staircases. A staircase's two *portals* are the ends of its walking line: in front of the first step on
the lower floor and beyond the last on the upper floor; between them the walking line's length in 3D.

:class:`BuildingField` is the distance from every point of the building to one goal:

- on the goal's floor, the floor's own :class:`~tinav.nav.geodesic.DistanceField` of the goal;
- through the stairs: a portal's distance to the goal is found by Dijkstra on the small graph of the portals and the
  goal (edges: a staircase's length, and each floor's geodesic between two portals, or a portal and the goal, on it);
  a point on a floor takes the best of ``field_P(point) + D(P)`` over that floor's portals ``P``;
- on the stairs (the feet on a tread): the walking line's length to either end plus that end's distance; the point is
  placed on the line by its horizontal projection, and its offset from the line is added.

Distances are in 3D along the stairs (their rise counts) and 2D on a floor, as on a navmesh. A house of one floor never
comes here: :func:`tinav.nav.geodesic.distance_field` keeps its own path for it.
"""

from __future__ import annotations

import copy
import math
import threading
import weakref
from collections import OrderedDict

import numpy as np
import numpy.typing as npt

from tinav.actions import MOVE_FORWARD, STOP, TURN_ANGLE, TURN_LEFT, TURN_RIGHT, wrap_angle
from tinav.nav.geodesic import DistanceField, distance_field
from tinav.scene.building import level_grid
from tinav.scene.scene import Scene

__all__ = ["BuildingField", "RouteFollower", "building_field", "goal_field", "locate", "stair_length"]

FLOOR_TOL = 1e-3  # feet within this of a floor's height stand on that floor


def stair_length(path) -> np.ndarray:
    """Cumulative 3D length along a staircase's walking line, one entry per point (0 at the foot)."""
    p = np.asarray(path, dtype=np.float64)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def locate(scene: Scene, point: npt.ArrayLike) -> tuple[str, int]:
    """Where a point's feet are: ``("floor", k)`` on floor ``k``, ``("stairs", s)`` on staircase ``s``, or ``("none", -1)``."""
    x, y, z = np.asarray(point, dtype=np.float64).reshape(3)
    for lv in scene.levels:
        if abs(y - lv.y) <= FLOOR_TOL:
            return "floor", lv.index
    for s, st in enumerate(scene.stairs):
        lo, hi = scene.levels[st.lower].y, scene.levels[st.upper].y
        if lo < y < hi and any(b.contains(x, z, margin=1e-3) for b in st.steps):
            return "stairs", s
    return "none", -1


def _project(path: np.ndarray, cum: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """The walking line's length from the foot to the point's horizontal projection on it, and the horizontal offset."""
    best = (np.inf, 0.0)
    for k in range(len(path) - 1):
        a, b = path[k, [0, 2]], path[k + 1, [0, 2]]
        ab = b - a
        t = float(np.clip(np.dot(point[[0, 2]] - a, ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0))
        off = float(np.linalg.norm(point[[0, 2]] - (a + t * ab)))
        if off < best[0]:
            best = (off, cum[k] + t * (cum[k + 1] - cum[k]))
    return best[1], best[0]


class BuildingField:
    """Geodesic distance from any point of a building to one goal (see the module docstring).

    Attributes:
        scene: the building.
        goal: ``[x, y, z]``, on a floor.
        level: the goal's floor.
        portal_distance: ``(2 S,)`` each portal's distance to the goal (foot of staircase ``s`` at ``2 s``, top at ``2 s + 1``).
    """

    def __init__(self, scene: Scene, goal: npt.ArrayLike):
        self.scene = scene
        self.goal = np.asarray(goal, dtype=np.float64).reshape(3).copy()
        where, self.level = locate(scene, self.goal)
        if where != "floor":
            raise ValueError(f"BuildingField: the goal {self.goal.round(3).tolist()} is not on a floor of {scene.scene_id}")
        self.field = DistanceField(level_grid(scene, self.level), self.goal)
        self.portals = [p for st in scene.stairs for p in ((st.lower, np.array(st.path[0])), (st.upper, np.array(st.path[-1])))]
        self.lengths = [stair_length(st.path) for st in scene.stairs]
        n = len(self.portals)
        # The portal graph: nodes 0..n-1 the portals, n the goal.
        w = np.full((n + 1, n + 1), np.inf)
        np.fill_diagonal(w, 0.0)
        for s, cum in enumerate(self.lengths):
            w[2 * s, 2 * s + 1] = w[2 * s + 1, 2 * s] = cum[-1]
        for i, (li, pi) in enumerate(self.portals):
            if li == self.level:
                w[i, n] = w[n, i] = self.field.distance(pi)
            for j, (lj, pj) in enumerate(self.portals):
                if i < j and li == lj:
                    w[i, j] = w[j, i] = portal_field(scene, li, pj).distance(pi)
        for k in range(n + 1):  # Floyd-Warshall: a handful of nodes
            w = np.minimum(w, w[:, k : k + 1] + w[k : k + 1, :])
        self.portal_distance = w[:n, n]
        self._level_fields: dict[int, DistanceField] = {}

    def distance(self, points: npt.ArrayLike) -> float | np.ndarray:
        """Geodesic distance from points ``[x, y, z]`` (``(3,)`` or ``(..., 3)``) to the goal; ``inf`` off every floor and stair."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 3)
        out = np.array([self._one(q) for q in flat])
        return float(out[0]) if p.ndim == 1 else out.reshape(p.shape[:-1])

    distance_snapped = distance  # a floor's field already snaps; the metrics call this name

    def _one(self, q: np.ndarray) -> float:
        where, k = locate(self.scene, q)
        if where == "stairs":
            path = np.asarray(self.scene.stairs[k].path)
            cum = self.lengths[k]
            along, off = _project(path, cum, q)
            return off + min(along + self.portal_distance[2 * k], cum[-1] - along + self.portal_distance[2 * k + 1])
        if where != "floor":
            return np.inf
        return float(self.level_field(k).distance(q))

    def level_field(self, level: int) -> DistanceField:
        """The field on one floor as a :class:`DistanceField` of its own (cached).

        At each cell it is the least of the goal's field (on the goal's floor) and every portal's field plus the
        portal's distance. A point's distance is its best entry cell's value plus the way there, so the least over fields of their
        distances is this field's distance: one query instead of one per field.
        """
        if level not in self._level_fields:
            base = self.field if level == self.level else None
            dist = self.field._dist.copy() if base is not None else None
            for i, (li, pi) in enumerate(self.portals):
                if li == level and np.isfinite(self.portal_distance[i]):
                    pf = portal_field(self.scene, li, pi)
                    base = base or pf
                    d = pf._dist + self.portal_distance[i]
                    dist = d if dist is None else np.minimum(dist, d)
            if base is None:  # a floor without stairs to the goal: the goal cannot be reached from it
                base = portal_field(self.scene, level, np.asarray(next(p for lv, p in self.portals if lv == level)))
                dist = np.full_like(base._dist, np.inf)
            out = copy.copy(base)
            out._dist = dist
            self._level_fields[level] = out
        return self._level_fields[level]

    def values(self, level: int) -> np.ndarray:
        """The field over floor ``level``'s grid cells, ``(rows, cols)`` metres, ``inf`` off the cells that reach the goal."""
        out = self.field.values.copy() if level == self.level else np.full(level_grid(self.scene, level).free.shape, np.inf)
        for i, (li, pi) in enumerate(self.portals):
            if li == level and np.isfinite(self.portal_distance[i]):
                out = np.minimum(out, portal_field(self.scene, li, pi).values + self.portal_distance[i])
        return out

    def route(self, position: npt.ArrayLike) -> np.ndarray:
        """The shortest route from ``position`` to the goal as ``(K, 3)`` points: floor paths and staircase walking lines.

        Empty when the goal cannot be reached.
        """
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        pieces: list[np.ndarray] = []
        for _ in range(2 * len(self.portals) + 2):
            where, k = locate(self.scene, pos)
            d_here = self._one(pos)
            if not np.isfinite(d_here):
                return np.zeros((0, 3))
            if where == "floor" and k == self.level and abs(float(self.field.distance(pos)) - d_here) < 1e-6:
                pieces.append(self.field.path(pos))
                break
            if where == "stairs":
                st, cum = self.scene.stairs[k], self.lengths[k]
                along, off = _project(np.asarray(st.path), cum, pos)
                up = cum[-1] - along + self.portal_distance[2 * k + 1] <= along + self.portal_distance[2 * k]
                pts = np.asarray(st.path)[cum > along] if up else np.asarray(st.path)[cum < along][::-1]
                pieces.append(pts)
                pos = pts[-1] if len(pts) else np.asarray(st.path[-1] if up else st.path[0], dtype=np.float64)
                continue
            # On a floor, toward the portal that gives the distance, then along its staircase.
            i = min(
                (i for i, (li, _) in enumerate(self.portals) if li == k),
                key=lambda i: float(portal_field(self.scene, k, self.portals[i][1]).distance(pos)) + self.portal_distance[i],
            )
            pieces.append(portal_field(self.scene, k, self.portals[i][1]).path(pos))
            s, top = divmod(i, 2)
            line = np.asarray(self.scene.stairs[s].path)
            pieces.append(line[1:] if top == 0 else line[::-1][1:])
            pos = pieces[-1][-1].copy()
        return np.concatenate(pieces) if pieces else np.zeros((0, 3))


_portal_lock = threading.Lock()


def portal_field(scene: Scene, level: int, point: np.ndarray) -> DistanceField:
    """The (cached, per scene) field of a staircase end on its floor."""
    key = f"portal-field:{level}:{float(point[0]):.6f}:{float(point[2]):.6f}"
    with _portal_lock:
        hit = scene._cache.get(key)
    if hit is None:
        hit = DistanceField(level_grid(scene, level), point)
        with _portal_lock:
            scene._cache[key] = hit
    return hit


_fields: OrderedDict[tuple, tuple[weakref.ref, BuildingField]] = OrderedDict()
_fields_lock = threading.Lock()
_CACHE_SIZE = 64


def building_field(scene: Scene, goal: npt.ArrayLike) -> BuildingField:
    """The (cached) :class:`BuildingField` of ``goal``, keyed as :func:`tinav.nav.geodesic.distance_field` keys its fields."""
    g = np.round(np.asarray(goal, dtype=np.float64).reshape(3), 6)
    key = (id(scene), *(float(v) for v in g))
    with _fields_lock:
        hit = _fields.get(key)
        if hit is not None and hit[0]() is scene:
            _fields.move_to_end(key)
            return hit[1]
    field = BuildingField(scene, g)
    with _fields_lock:
        _fields[key] = (weakref.ref(scene), field)
        while len(_fields) > _CACHE_SIZE:
            _fields.popitem(last=False)
    return field


class RouteFollower:
    """The shortest-route oracle of a building: VLN-CE actions along :meth:`BuildingField.route`, up and down the stairs.

    It aims at the route's point :attr:`lookahead` metres ahead of the route point nearest the agent (searched a few
    metres ahead of the last one, so the route's return along a corridor never confuses it): FORWARD when the aim is
    within half a turn of the heading, else the turn toward it; STOP once the geodesic distance to the goal is below
    ``goal_radius``. A forward step the mover refused twice from one pose (the exact collision shapes against the 5 cm
    grid) replans the route from there. Call :meth:`reset` at the start of every episode.

    Args:
        scene: the building.
        goal_radius: STOP distance in metres (geodesic, strict ``<``).
        turn_angle: the turn action's angle in radians.
        lookahead: metres ahead along the route to aim at.
        keep_heading: walk on while the aim is within this angle (radians) of the heading; 0 (the default) turns
            whenever the aim is more than half a turn away, which zigzags between two lattice headings.
    """

    def __init__(
        self, scene: Scene, goal_radius: float = 0.5, turn_angle: float | None = None, lookahead: float = 0.5, keep_heading: float = 0.0
    ):
        self.scene = scene
        self.goal_radius = float(goal_radius)
        self.turn_angle = float(TURN_ANGLE if turn_angle is None else turn_angle)
        self.lookahead = float(lookahead)
        self.keep_heading = float(keep_heading)
        self.reset()

    def reset(self) -> None:
        """Forget the route (call at the start of every episode)."""
        self._route: np.ndarray | None = None
        self._cum: np.ndarray | None = None
        self._goal: tuple | None = None
        self._k = 0
        self._last: tuple[bytes, int] | None = None
        self._stuck = 0

    def _plan(self, pos: np.ndarray, goal: np.ndarray) -> None:
        route = building_field(self.scene, goal).route(pos)
        self._route = np.vstack([pos[None], route]) if len(route) else pos[None]
        self._cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._route, axis=0), axis=1))])
        self._k = 0

    def get_next_action(self, position: npt.ArrayLike, heading: float, goal: npt.ArrayLike) -> int:
        """The next action id (0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT); STOP also when the goal is unreachable."""
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        g = np.asarray(goal, dtype=np.float64).reshape(3)
        key = tuple(np.round(g, 6).tolist())
        if self._goal != key:
            self._goal = key
            self._plan(pos, g)
        field = building_field(self.scene, g)
        if field.distance(pos) < self.goal_radius - 1e-6:
            return STOP
        pose = np.round(np.append(pos, heading), 6).tobytes()
        if self._last is not None and self._last == (pose, MOVE_FORWARD):
            self._stuck += 1
            if self._stuck >= 2:
                self._plan(pos, g)
                self._stuck = 0
        else:
            self._stuck = 0
        route, cum = self._route, self._cum
        if len(route) < 2:
            return STOP
        # The nearest route point in a window ahead of the last one (3D: the floors are apart).
        hi = int(np.searchsorted(cum, cum[self._k] + 3.0, side="right"))
        window = route[self._k : max(hi, self._k + 1)]
        self._k += int(np.argmin(np.linalg.norm(window - pos, axis=1)))
        j = int(np.searchsorted(cum, cum[self._k] + self.lookahead, side="right")) - 1
        target = route[min(max(j, self._k + 1), len(route) - 1)]
        want = math.atan2(-(target[0] - pos[0]), -(target[2] - pos[2]))
        diff = wrap_angle(want - float(heading))
        tolerance = max(self.turn_angle / 2, self.keep_heading)
        action = MOVE_FORWARD if abs(diff) <= tolerance + 1e-9 else (TURN_LEFT if diff > 0 else TURN_RIGHT)
        self._last = (pose, action)
        return action


def goal_field(scene: Scene, goal: npt.ArrayLike) -> DistanceField | BuildingField:
    """The distance field of ``goal``: a building's :class:`BuildingField`, a house's :func:`~tinav.nav.geodesic.distance_field`.

    Both answer ``distance`` and ``distance_snapped`` for ``[x, y, z]`` points; only a building's reads ``y``.
    """
    return building_field(scene, goal) if scene.multifloor else distance_field(scene, goal)
