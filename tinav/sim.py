"""Continuous movement with collision and wall sliding, for a batch of agents.

The split between the two engines:

- the Taichi kernel (``tinav.kernels.collision``) answers, for the whole batch in one launch,
  "is this position free?" (clearance) and "how far can I go?" (time of impact of the move).
  Most moves are free, and they are done with no further work;
- pymunk resolves the moves that hit something: the disc is placed at the contact the kernel
  found and pymunk's shape query returns the contact manifold against the house's static
  obstacle polygons. The motion into the obstacle (along the normal) is dropped and the motion
  along it is kept; that slide is swept by the kernel again and cut at its first contact, so
  the agent never ends inside an obstacle. A second pass handles corners.

Each house has one pymunk space, built on the first contact there and shared by the agents in
it; it holds only static polygons and queries are stateless, so a move depends only on (house,
start, move), never on other agents or history.
"""

from __future__ import annotations

import math

import numpy as np

from tinav.actions import FORWARD_STEP, TURN_ANGLE, wrap_angles
from tinav.errors import InputError
from tinav.runtime import init_taichi
from tinav.scene import AGENT_HEIGHT, AGENT_RADIUS, Scene
from tinav.scene.building import solid_boxes, surface_height
from tinav.scene.levels import MAX_CLIMB

# Moves stop this far short of a contact, so float32 round-off never puts the disc inside.
CONTACT_SKIN = 1e-3
# A forward move in a building is swept in this many parts, the feet set between them: a part (0.125 m) is shorter than a
# tread less the disc's radius (0.18 m), so a climbing disc reaches the next tread only from the one before it.
CLIMB_PARTS = 2
MAX_SLIDERS = 128  # houses whose pymunk spaces a Mover keeps (a train split has 61)


def forward_moves(headings: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """``(N, 2)`` (x, z) displacements of ``distances`` along ``headings`` (row-independent, see above)."""
    return np.array([[-math.sin(h) * d, -math.cos(h) * d] for h, d in zip(headings.tolist(), distances.tolist())]).reshape(-1, 2)


def _lengths(v: np.ndarray) -> np.ndarray:
    return np.array([math.hypot(x, z) for x, z in v.tolist()]).reshape(len(v))


class Collider:
    """Obstacle footprints of registered scenes, queried in batches by the collision kernel."""

    def __init__(self, radius: float = AGENT_RADIUS, threads: int | None = None):
        if radius <= 0:
            raise InputError(f"Collider: radius must be > 0, got {radius}")
        self.radius = float(radius)
        init_taichi(threads)
        from tinav.kernels import collision  # lazy: taichi compiles the kernel on first use; importing the mover stays cheap

        self._kernel = collision.sweep_circles
        self._slots: dict[int, int] = {}
        self._scenes: list[Scene] = []
        self._boxes: list[np.ndarray] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def slot(self, scene: Scene) -> int:
        """Register ``scene`` (once) and return its index."""
        s = self._slots.get(id(scene))
        if s is None:
            s = len(self._scenes)
            self._slots[id(scene)] = s
            self._scenes.append(scene)
            self._boxes.append(_box_rows(scene))
            self._arrays = None
        return s

    def _packed(self) -> tuple[np.ndarray, np.ndarray]:
        if self._arrays is None:
            counts = np.array([len(b) for b in self._boxes], dtype=np.int32)
            firsts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
            self._arrays = (np.ascontiguousarray(np.concatenate(self._boxes)), np.ascontiguousarray(np.stack([firsts, counts], 1)))
        return self._arrays

    def query(
        self, slots: np.ndarray, starts: np.ndarray, moves: np.ndarray | None = None, heights: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(clearance, toi)`` for discs at ``starts`` ``(N, 2)`` (x, z) moving by ``moves``.

        ``clearance`` is the distance to the nearest obstacle; ``toi`` in [0, 1] is the
        fraction of the move that stays clear. In a building, ``heights`` ``(N,)`` are the
        agents' feet: the obstacles are the boxes that meet their bodies, from the climb limit
        up (``None``: every box, as in a house of one floor, where every obstacle is unbounded).
        """
        starts = np.ascontiguousarray(starts, dtype=np.float32).reshape(-1, 2)
        n = len(starts)
        moves = np.zeros((n, 2), np.float32) if moves is None else np.ascontiguousarray(moves, dtype=np.float32).reshape(-1, 2)
        band = np.empty((n, 2), np.float32)
        if heights is None:
            band[:, 0], band[:, 1] = -_UNBOUNDED, _UNBOUNDED
        else:
            y = np.asarray(heights, dtype=np.float64).reshape(n)
            band[:, 0], band[:, 1] = y + MAX_CLIMB, y + AGENT_HEIGHT
        clearance = np.empty(n, np.float32)
        toi = np.empty(n, np.float32)
        if n:
            boxes, ranges = self._packed()
            self._kernel(np.ascontiguousarray(slots, dtype=np.int32), starts, moves, self.radius, boxes, ranges, band, clearance, toi)
        return clearance, toi

    def is_free(self, slots: np.ndarray, points: np.ndarray, heights: np.ndarray | None = None) -> np.ndarray:
        """Whether the agent disc fits at each ``(x, z)`` point (with its feet at ``heights``, in a building)."""
        clearance, _ = self.query(slots, points, heights=heights)
        return clearance >= self.radius - 1e-4


_UNBOUNDED = 1e30  # the height range of a house of one floor's obstacles, and of a query without heights


def _building(scene) -> bool:
    """Whether a scene has floors (anything with ``obstacles()`` will do as a house of one floor)."""
    return bool(getattr(scene, "multifloor", False))


def _box_rows(scene: Scene) -> np.ndarray:
    """The collision kernel's rows of a scene: a house's obstacles, unbounded in height; all of a building's boxes."""
    if _building(scene):
        boxes = [(b, b.y0, b.y1) for b in solid_boxes(scene)]
    else:
        boxes = [(b, -_UNBOUNDED, _UNBOUNDED) for b in scene.obstacles()]
    rows = [[b.cx, b.cz, b.hx, b.hz, math.cos(b.yaw), math.sin(b.yaw), y0, y1] for b, y0, y1 in boxes]
    return np.asarray(rows, dtype=np.float32).reshape(-1, 8)


class _Slider:
    """One house's pymunk space: its static obstacle polygons, and a probe disc.

    It holds no agent state (the probe is attached for one query and detached), and its static
    index depends only on the order the polygons were added, so every agent in the house shares it
    and no agent's moves depend on another's.
    """

    def __init__(self, scene: Scene, radius: float):
        import pymunk

        self.scene = scene  # held, so that the cache's id(scene) key is never reused while cached
        self.radius = radius
        self.space = pymunk.Space()
        self.heights: dict = {}  # a building's polygons: the height range of each
        for b in solid_boxes(scene) if _building(scene) else scene.obstacles():
            poly = pymunk.Poly(self.space.static_body, [tuple(map(float, c)) for c in b.corners()])
            poly.friction = 0.0
            self.space.add(poly)
            self.heights[poly] = (b.y0, b.y1)
        self.probe = pymunk.Circle(None, radius + 4 * CONTACT_SKIN)

    def contact_normal(self, at: np.ndarray, move: np.ndarray, feet: float | None = None) -> np.ndarray | None:
        """The unit normal (pointing out of the obstacle) of the contact that blocks ``move`` at ``at``.

        pymunk's shape query gives the contact manifold of the disc against every obstacle it
        touches; among them, the one the move pushes into hardest. In a building, ``feet`` is the
        agent's height: only boxes that meet its body count, as in :meth:`Collider.query`.
        """
        import pymunk

        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (float(at[0]), float(at[1]))
        self.probe.body = body
        self.probe.cache_bb()
        best, best_push = None, 0.0
        for hit in self.space.shape_query(self.probe):
            cps = hit.contact_point_set
            if not cps.points:
                continue
            if feet is not None:
                y0, y1 = self.heights[hit.shape]
                if not (y1 > feet + MAX_CLIMB and y0 < feet + AGENT_HEIGHT):
                    continue
            n = np.array([cps.normal.x, cps.normal.y])
            point = np.array([cps.points[0].point_b.x, cps.points[0].point_b.y])
            if np.dot(n, at - point) < 0:  # orient it from the obstacle toward the disc
                n = -n
            push = -float(np.dot(n, move))
            if push > best_push:
                best, best_push = n, push
        self.probe.body = None
        return best


class Mover:
    """Moves a batch of agents by VLN-CE actions with collision and sliding.

    Args:
        radius: agent disc radius (Habitat's default 0.1 m).
        forward_step: MOVE_FORWARD distance.
        turn_angle: TURN_LEFT / TURN_RIGHT angle in radians.
        allow_sliding: slide along walls (VLN-CE's default) rather than stop at the contact.
    """

    def __init__(
        self,
        radius: float = AGENT_RADIUS,
        forward_step: float = FORWARD_STEP,
        turn_angle: float = TURN_ANGLE,
        allow_sliding: bool = True,
        threads: int | None = None,
    ):
        self.collider = Collider(radius, threads)
        self.radius = radius
        self.forward_step = forward_step
        self.turn_angle = turn_angle
        self.allow_sliding = allow_sliding
        self._sliders: dict[int, _Slider] = {}  # by id(scene), the most recently used last

    def forward(
        self,
        scenes: list[Scene],
        positions: np.ndarray,
        headings: np.ndarray,
        distance: float | np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Move every agent forward; return ``(new_positions (N, 3), collided (N,))``.

        Args:
            scenes: the house of each row.
            positions: ``(N, 3)`` floor positions.
            headings: ``(N,)`` radians.
            distance: per-row distance (default ``forward_step``); 0 leaves a row in place.
        """
        n = len(positions)
        dist = np.broadcast_to(np.asarray(self.forward_step if distance is None else distance, dtype=np.float64), (n,))
        move = forward_moves(np.asarray(headings, dtype=np.float64), dist)
        start = positions[:, [0, 2]].astype(np.float64)
        slots = np.array([self.collider.slot(s) for s in scenes], dtype=np.int32)
        out = positions.astype(np.float64).copy()
        multi = np.array([_building(s) for s in scenes], dtype=bool)
        if not multi.any():  # houses of one floor (benchmark v2): one sweep
            end, collided = self._sweep(scenes, slots, start, move, dist)
            out[:, 0], out[:, 2] = end[:, 0], end[:, 1]
            return out, collided
        collided = np.zeros(n, dtype=bool)
        for rows, climb in ((np.flatnonzero(~multi), False), (np.flatnonzero(multi), True)):
            if not len(rows):
                continue
            sub = [scenes[k] for k in rows]
            if climb:
                at, feet, hit = self._climb(sub, slots[rows], start[rows], positions[rows, 1], move[rows], dist[rows])
                out[rows, 1] = feet
            else:
                at, hit = self._sweep(sub, slots[rows], start[rows], move[rows], dist[rows])
            out[rows, 0], out[rows, 2] = at[:, 0], at[:, 1]
            collided[rows] = hit
        return out, collided

    def _sweep(self, scenes, slots, start, move, dist, feet: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Sweep each disc by its move, sliding at contacts; return the ends ``(N, 2)`` and which rows were blocked."""
        n = len(start)
        _, toi = self.collider.query(slots, start, move, heights=feet)
        end = start + move
        blocked = np.flatnonzero((toi < 1.0) & (dist > 0))
        if len(blocked):
            length = np.maximum(_lengths(move[blocked]), 1e-9)
            safe = np.maximum(toi[blocked] - CONTACT_SKIN / length, 0.0)[:, None]
            contact = start[blocked] + safe * move[blocked]
            if self.allow_sliding:
                # Keep the part of the remaining move that runs along the contact (pymunk's normal),
                # sweep it, and stop at its first contact. Two passes handle corners.
                at, rem = contact, (1.0 - safe) * move[blocked]
                for _ in range(2):
                    slide = np.zeros_like(rem)
                    for k, r in enumerate(blocked):
                        height = None if feet is None else float(feet[r])
                        normal = self._slider(scenes[r]).contact_normal(at[k], rem[k], height)
                        if normal is not None:
                            slide[k] = rem[k] - min(float(rem[k] @ normal), 0.0) * normal
                    _, t2 = self.collider.query(slots[blocked], at, slide, heights=None if feet is None else feet[blocked])
                    slen = np.maximum(_lengths(slide), 1e-12)
                    t2 = np.clip(t2 - CONTACT_SKIN / slen, 0.0, 1.0)[:, None]
                    at = at + t2 * slide
                    rem = (1.0 - t2) * slide
                    if not np.any(_lengths(rem) > 1e-4):
                        break
                end[blocked] = at
            else:
                end[blocked] = contact
        collided = np.zeros(n, dtype=bool)
        collided[blocked] = True
        return end, collided

    def _climb(self, scenes, slots, start, feet, move, dist) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move agents in buildings: the move in :data:`CLIMB_PARTS` parts, each swept at the height the last one reached.

        The feet follow the surface under the disc's centre (a tread lifts them, up to the climb limit). A part that
        would end over no surface, or drop the feet more than the climb limit (off an edge), is undone and counts as a
        collision. Returns ``(ends (N, 2), feet (N,), collided (N,))``.
        """
        at, y = start.copy(), np.asarray(feet, dtype=np.float64).copy()
        hit = np.zeros(len(at), dtype=bool)
        for _ in range(CLIMB_PARTS):
            end, blocked = self._sweep(scenes, slots, at, move / CLIMB_PARTS, dist / CLIMB_PARTS, feet=y)
            h = np.array([float(surface_height(s, e[0], e[1], f)[0]) for s, e, f in zip(scenes, end, y, strict=True)])
            ok = np.isfinite(h) & (h >= y - MAX_CLIMB - 1e-6)
            at[ok], y[ok] = end[ok], h[ok]
            hit |= blocked | ~ok
        return at, y, hit

    def _slider(self, scene: Scene) -> _Slider:
        # One pymunk space per house, built on the first contact there (~90 ms for a v2 building),
        # not on every agent's first contact after each reset; the least recently used go past MAX_SLIDERS.
        s = self._sliders.pop(id(scene), None)
        if s is None or s.scene is not scene:
            s = _Slider(scene, self.radius)
        self._sliders[id(scene)] = s
        while len(self._sliders) > MAX_SLIDERS:
            del self._sliders[next(iter(self._sliders))]
        return s

    def turn(self, headings: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Turn by ``direction * turn_angle`` (+1 left, -1 right), wrapped to ``(-pi, pi]``."""
        return wrap_angles(headings + direction * self.turn_angle)
