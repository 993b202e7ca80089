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
from tinav.scene import AGENT_RADIUS, Scene

# Moves stop this far short of a contact, so float32 round-off never puts the disc inside.
CONTACT_SKIN = 1e-3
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
            rows = [[b.cx, b.cz, b.hx, b.hz, math.cos(b.yaw), math.sin(b.yaw)] for b in scene.obstacles()]
            self._boxes.append(np.asarray(rows, dtype=np.float32).reshape(-1, 6))
            self._arrays = None
        return s

    def _packed(self) -> tuple[np.ndarray, np.ndarray]:
        if self._arrays is None:
            counts = np.array([len(b) for b in self._boxes], dtype=np.int32)
            firsts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
            self._arrays = (np.ascontiguousarray(np.concatenate(self._boxes)), np.ascontiguousarray(np.stack([firsts, counts], 1)))
        return self._arrays

    def query(self, slots: np.ndarray, starts: np.ndarray, moves: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(clearance, toi)`` for discs at ``starts`` ``(N, 2)`` (x, z) moving by ``moves``.

        ``clearance`` is the distance to the nearest obstacle; ``toi`` in [0, 1] is the
        fraction of the move that stays clear.
        """
        starts = np.ascontiguousarray(starts, dtype=np.float32).reshape(-1, 2)
        n = len(starts)
        moves = np.zeros((n, 2), np.float32) if moves is None else np.ascontiguousarray(moves, dtype=np.float32).reshape(-1, 2)
        clearance = np.empty(n, np.float32)
        toi = np.empty(n, np.float32)
        if n:
            boxes, ranges = self._packed()
            self._kernel(np.ascontiguousarray(slots, dtype=np.int32), starts, moves, self.radius, boxes, ranges, clearance, toi)
        return clearance, toi

    def is_free(self, slots: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Whether the agent disc fits at each ``(x, z)`` point."""
        clearance, _ = self.query(slots, points)
        return clearance >= self.radius - 1e-4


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
        for b in scene.obstacles():
            poly = pymunk.Poly(self.space.static_body, [tuple(map(float, c)) for c in b.corners()])
            poly.friction = 0.0
            self.space.add(poly)
        self.probe = pymunk.Circle(None, radius + 4 * CONTACT_SKIN)

    def contact_normal(self, at: np.ndarray, move: np.ndarray) -> np.ndarray | None:
        """The unit normal (pointing out of the obstacle) of the contact that blocks ``move`` at ``at``.

        pymunk's shape query gives the contact manifold of the disc against every obstacle it
        touches; among them, the one the move pushes into hardest.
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
        _, toi = self.collider.query(slots, start, move)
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
                        normal = self._slider(scenes[r]).contact_normal(at[k], rem[k])
                        if normal is not None:
                            slide[k] = rem[k] - min(float(rem[k] @ normal), 0.0) * normal
                    _, t2 = self.collider.query(slots[blocked], at, slide)
                    slen = np.maximum(_lengths(slide), 1e-12)
                    t2 = np.clip(t2 - CONTACT_SKIN / slen, 0.0, 1.0)[:, None]
                    at = at + t2 * slide
                    rem = (1.0 - t2) * slide
                    if not np.any(_lengths(rem) > 1e-4):
                        break
                end[blocked] = at
            else:
                end[blocked] = contact
        out = positions.astype(np.float64).copy()
        out[:, 0], out[:, 2] = end[:, 0], end[:, 1]
        collided = np.zeros(n, dtype=bool)
        collided[blocked] = True
        return out, collided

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
