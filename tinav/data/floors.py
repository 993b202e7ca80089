"""A building's trajectories for a multi-floor dataset (the ``r2r-mf`` preset): goals on other floors, the stairs in the words.

:class:`FloorTrajectoryMaker` is :class:`~tinav.data.trajectories.TrajectoryMaker` for a building of several floors. A
trajectory's goal is on another floor for a share :data:`FLOOR_CHANGE` of them (real R2R-CE val_unseen: about 14 %), else
on the start's floor, at a geodesic distance drawn as for benchmark v2 (:class:`~tinav.data.sample.GoalSampler`'s
log-normal). Its reference route is :meth:`tinav.nav.floors.BuildingField.route` (the floors' geodesics and the stairs'
walking lines), cut into nodes about every 3 m with the ends of every flight taken among them; its expert is
:class:`~tinav.nav.floors.RouteFollower` played out in the building's own mover, so that replaying its actions gives
its locations. Its route description adds a ``stairs`` event (up or down, the floor reached, the turn on an L's
landing) to the exits, entries, turns, passed landmark and stop landmark of a floor's route, so the instructions say
"go up the stairs to the second floor" where a person would.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from tinav.actions import wrap_angle
from tinav.data.instructions import Event, Route, generate_instructions, mentioned_landmarks
from tinav.data.sample import GEODESIC_MEDIAN, GEODESIC_RANGE, GEODESIC_SIGMA, ROOMS_CROSSED, SHELL
from tinav.data.trajectories import (
    KEEP_HEADING,
    LANDMARK_RANGE,
    MIN_PIXELS,
    STOP_RANGE,
    VIEW_SIZE,
    Trajectory,
    TrajectoryMaker,
    house_parts,
    play_out,
    segment_distance,
    turn_name,
)
from tinav.nav.floors import RouteFollower, building_field, locate, portal_field, stair_length
from tinav.nav.geodesic import DistanceField
from tinav.render import Renderer
from tinav.scene import Scene
from tinav.scene.building import level_grid
from tinav.scene.categories import DOOR_CATEGORY
from tinav.sim import Mover

FLOOR_CHANGE = 0.14  # share of a building's trajectories whose goal is on another floor (a quota, see make)
ROOMS_CROSSED_MF = (ROOMS_CROSSED[0], ROOMS_CROSSED[1] + 1)  # a floor change adds the stair hall at each end
NODE_SEGMENTS = 4.9  # a route is cut into about this many segments (R2R: 5.9 nodes a path), each 1.5-4 m long


def building_parts(task: tuple) -> list[list[Trajectory]]:
    """:func:`~tinav.data.trajectories.house_parts` for a building (a worker process's task, picklable)."""
    return house_parts(task, FloorTrajectoryMaker)


def room_on(scene: Scene, point: np.ndarray) -> int:
    """The room of the floor a point's feet stand on that holds it, or -1 (on the stairs, or outside)."""
    where, level = locate(scene, point)
    if where != "floor":
        return -1
    for r in scene.rooms:
        x0, z0, x1, z1 = r.rect
        if r.level == level and x0 <= point[0] <= x1 and z0 <= point[2] <= z1:
            return r.index
    return -1


class FloorTrajectoryMaker(TrajectoryMaker):
    """One building's trajectory maker: :meth:`make` draws one trajectory, or None where a draw fails a check."""

    def __init__(self, scene: Scene):  # noqa: D107 - the class docstring says it
        self.scene = scene
        self.mover = Mover()
        self.renderer = Renderer(VIEW_SIZE, VIEW_SIZE, hfov=90.0)
        self.objects = {o.instance_id: o for o in scene.objects}
        self.level_of_object = {o.instance_id: scene.rooms[o.room].level for o in scene.objects}
        self.made = self.changes = 0  # trajectories made, and how many change floor
        self.offset: float | None = None  # the quota's phase
        # Per floor, the free cells joined to its stairs (so that every start reaches every floor).
        self.cells = {}
        for k in range(len(scene.levels)):
            grid = level_grid(scene, k)
            ends = [st.path[0] if st.lower == k else st.path[-1] for st in scene.stairs if k in (st.lower, st.upper)]
            values = portal_field(scene, k, np.asarray(ends[0])).values
            self.cells[k] = np.argwhere(np.isfinite(values) & grid.free)

    # -----------------------------------------------------------------------------------------
    def _point(self, level: int, i: int, j: int) -> np.ndarray:
        x, z = level_grid(self.scene, level).cell_center(int(i), int(j))
        return np.array([x, self.scene.levels[level].y, z])

    def _start(self, rng: np.random.Generator, change: bool, target: float) -> tuple[np.ndarray, int] | None:
        """A start on a random floor; for a floor change, one near enough a staircase to reach the other floor in ``target``."""
        scene = self.scene
        if not change:
            level = int(rng.integers(len(scene.levels)))
            cells = self.cells[level]
        else:
            st = scene.stairs[int(rng.integers(len(scene.stairs)))]
            below = bool(rng.random() < 0.5)
            level, end = (st.lower, st.path[0]) if below else (st.upper, st.path[-1])
            budget = target - float(stair_length(st.path)[-1]) - 1.0  # at least a metre beyond the stairs
            values = portal_field(scene, level, np.asarray(end)).values
            cells = self.cells[level]
            cells = cells[values[cells[:, 0], cells[:, 1]] <= budget]
        if len(cells) == 0:
            return None
        return self._point(level, *cells[rng.integers(len(cells))]), level

    def _goal(self, rng: np.random.Generator, start: np.ndarray, level: int, change: bool, target: float) -> np.ndarray | None:
        """A goal at geodesic distance ``target`` (within :data:`SHELL`), on the start's floor or (``change``) another one."""
        scene = self.scene
        if change:
            floors = [k for k in range(len(scene.levels)) if k != level]
            goal_level = int(floors[rng.integers(len(floors))])
        else:
            goal_level = level
        d = self._start_distances(start, goal_level)
        near = np.flatnonzero(np.abs(d - target) <= SHELL)
        if len(near) == 0:
            return None
        i, j = self.cells[goal_level][near[rng.integers(len(near))]]
        return self._point(goal_level, i, j)

    def _start_distances(self, start: np.ndarray, level: int) -> np.ndarray:
        """Geodesic distances from ``start`` to floor ``level``'s cells of :attr:`cells` (the last start's are kept)."""
        key = (start.tobytes(), level)
        if getattr(self, "_last_start", (None,))[0] != key:
            scene = self.scene
            if locate(scene, start)[1] == level:
                values = DistanceField(level_grid(scene, level), start).values
            else:
                values = building_field(scene, start).values(level)  # symmetric: from any point to the start
            cells = self.cells[level]
            self._last_start = (key, values[cells[:, 0], cells[:, 1]])
        return self._last_start[1]

    def make(self, rng: np.random.Generator) -> Trajectory | None:
        scene = self.scene
        # A floor change while the trajectories made so far have fewer than their quota: a quota, not a coin, since a
        # floor change is more often rejected (its start must be near the stairs, its route longer). Systematic
        # sampling: the k-th trajectory's quota is floor(FLOOR_CHANGE k + u), u drawn once, so that the expected share
        # is FLOOR_CHANGE however few trajectories a house makes.
        if self.offset is None:
            self.offset = float(rng.random())
        change = self.changes < math.floor(FLOOR_CHANGE * (self.made + 1) + self.offset)
        # The distance first (v2's log-normal), then a start and a goal at that distance.
        target = float(np.clip(rng.lognormal(np.log(GEODESIC_MEDIAN), GEODESIC_SIGMA), *GEODESIC_RANGE))
        picked = self._start(rng, change, target)
        if picked is None:
            return None
        start, level = picked
        goal = self._goal(rng, start, level, change, target)
        if goal is None:
            return None
        field = building_field(scene, goal)
        geo = float(field.distance(start))
        route_pts = field.route(start)
        if not np.isfinite(geo) or len(route_pts) < 2:
            return None
        dense = np.concatenate([start[None], route_pts])
        rooms = [r for r in _runs([room_on(scene, p) for p in dense]) if r >= 0]
        lo, hi = ROOMS_CROSSED_MF if change else ROOMS_CROSSED
        if not lo <= len(set(rooms)) <= hi:
            return None
        nodes = self._nodes_mf(dense)
        heading = float(rng.uniform(-np.pi, np.pi))
        expert = self._expert_mf(start, heading, goal)
        if expert is None:
            return None
        locations, actions = expert
        route, stop_id = self._route_mf(nodes, dense, heading, goal, rooms)
        if stop_id is None:
            return None
        drafts = []
        for text in generate_instructions(route, rng, 12, mean_words=17.0, std_words=7.0):
            named = mentioned_landmarks(text, route)
            if len(named) >= 2 - change and any(m.instance_id == stop_id for m in named):
                drafts.append((len(text.split()), text, [{"category": m.category, "instance_id": m.instance_id} for m in named]))
        if len(drafts) < 3:
            return None
        drafts.sort(key=lambda d: d[0])
        order = sorted(range(3), key=lambda k: rng.random())
        self.made += 1
        self.changes += int(change)
        return Trajectory(
            scene.scene_id, start, heading, goal, geo, nodes, locations, actions,
            [drafts[k][1] for k in order], [drafts[k][2] for k in order], stop_id, [scene.rooms[r].type for r in rooms],
        )  # fmt: skip

    # -----------------------------------------------------------------------------------------
    def _nodes_mf(self, dense: np.ndarray) -> np.ndarray:
        """Nodes along the dense route about :data:`NODE_SEGMENTS` segments apart (3D), the ends of every flight among them."""
        anchors = [0]
        kinds = [locate(self.scene, p)[0] for p in dense]
        for i in range(1, len(dense)):
            if (kinds[i] == "stairs") != (kinds[i - 1] == "stairs"):
                anchors.append(i - 1 if kinds[i] == "stairs" else i)
        anchors.append(len(dense) - 1)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        keep = set(anchors)
        spacing = float(np.clip(arc[-1] / NODE_SEGMENTS, 1.5, 4.0))
        for a, b in zip(anchors[:-1], anchors[1:], strict=True):
            count = max(int(round((arc[b] - arc[a]) / spacing)), 1)
            for t in np.linspace(arc[a], arc[b], count + 1)[1:-1]:
                keep.add(int(np.clip(np.searchsorted(arc, t), a, b)))
        return dense[sorted(keep)]

    def _expert_mf(self, start: np.ndarray, heading: float, goal: np.ndarray):
        follower = RouteFollower(self.scene, keep_heading=KEEP_HEADING)  # as the house's expert walks on
        played = play_out(self.mover, self.scene, start, heading, lambda p, h: follower.get_next_action(p, h, goal))
        if played is None or building_field(self.scene, goal).distance(played[0][-1]) >= 0.5:
            return None
        return played

    def _visible_on(self, points: np.ndarray, headings: np.ndarray) -> Counter:
        """:meth:`_visible`, keeping only the objects on the floors of the points (not those seen through an opening)."""
        levels = {locate(self.scene, p)[1] for p in points}
        return Counter({i: c for i, c in self._visible(points, headings).items() if self.level_of_object[i] in levels})

    def _route_mf(self, nodes: np.ndarray, dense: np.ndarray, heading: float, goal: np.ndarray, rooms: list[int]):
        """The route's events: a floor route's (exits, entries, turns, a passed landmark, the stop) and the stairs."""
        scene = self.scene
        goal_room = room_on(scene, goal)
        pano = self._visible_on(np.repeat(goal[None], 12, 0), np.arange(12) * (np.pi / 6))
        stop_obj, best = None, STOP_RANGE
        for i, c in pano.items():
            o = self.objects[i]
            if c >= MIN_PIXELS and o.category != DOOR_CATEGORY:
                dist = float(o.box.distance(goal[0], goal[2]))
                if dist < best:
                    best, stop_obj = dist, o
        events: list[Event] = []
        used: set[int] = set()
        passes: list[tuple[float, int]] = []
        facing = None
        initial = None
        on_stairs = [locate(scene, p)[0] == "stairs" for p in nodes]
        k = 0
        while k < len(nodes) - 1:
            a, b = nodes[k], nodes[k + 1]
            if on_stairs[k + 1] or abs(b[1] - a[1]) > 1e-6:
                # A flight: from the last node before it (its foot or its top) to the first after it.
                j = k + 1
                while j < len(nodes) - 1 and on_stairs[j]:
                    j += 1
                events.append(self._stairs_event(nodes[k], nodes[j]))
                seg = nodes[j] - nodes[j - 1]
                facing = math.atan2(-seg[0], -seg[2])
                k = j
                continue
            d = b[[0, 2]] - a[[0, 2]]
            seg_heading = math.atan2(-d[0], -d[1])
            if facing is None:
                initial = turn_name(wrap_angle(seg_heading - heading))
                if initial is not None and initial.startswith("slight"):
                    initial = None
            else:
                turn = turn_name(wrap_angle(seg_heading - facing))
                if turn is not None:
                    events.append(Event("turn", direction=turn))
            facing = seg_heading
            length = float(np.hypot(*d))
            n = max(int(length / 0.75), 1)
            pts = np.stack([a + (b - a) * t for t in np.linspace(0.0, 1.0, n, endpoint=False)])
            seen = self._visible_on(np.repeat(pts, 3, 0), np.tile([seg_heading, seg_heading + 1.05, seg_heading - 1.05], n))
            cand = []
            for i, c in seen.items():
                o = self.objects[i]
                if c < MIN_PIXELS or i in used or o.category == DOOR_CATEGORY or (stop_obj is not None and i == stop_obj.instance_id):
                    continue
                dist = segment_distance(o.box.cx, o.box.cz, a, b)
                if dist <= LANDMARK_RANGE:
                    cand.append((c / (1.0 + dist), o))
            if cand:
                score, o = max(cand, key=lambda t: t[0])
                used.add(o.instance_id)
                events.append(Event("pass", landmark=self._landmark(o, a, b, seen)))
                passes.append((score, len(events) - 1))
            ra, rb = room_on(scene, a), room_on(scene, b)
            if ra != rb and ra >= 0 and rb >= 0:
                if not any(e.kind == "exit" for e in events):
                    events.append(Event("exit", room=scene.rooms[ra].type))
                events.append(Event("enter", room=scene.rooms[rb].type))
            k += 1
        drop = {i for _, i in sorted(passes, reverse=True)[1:]}  # one passed landmark, as for v2 (MAX_PASSES)
        events = [e for i, e in enumerate(events) if i not in drop]
        stop_lm = self._landmark(stop_obj, nodes[-2], nodes[-1], pano) if stop_obj is not None else None
        events.append(Event("stop", room=scene.rooms[goal_room].type, landmark=stop_lm))
        route = Route(scene.rooms[rooms[0]].type, initial, tuple(events))
        return route, (stop_obj.instance_id if stop_obj is not None else None)

    def _stairs_event(self, before: np.ndarray, after: np.ndarray) -> Event:
        """The "stairs" event of a flight walked from ``before`` to ``after``: direction, floor reached, landing turn."""
        scene = self.scene
        up = after[1] > before[1]
        _, level = locate(scene, after)
        s = min(range(len(scene.stairs)), key=lambda i: _distance_to_path(scene.stairs[i].path, before))
        st = scene.stairs[s]
        landing = None
        if st.kind == "L":
            p = np.asarray(st.path)
            first, second = p[st.landing] - p[1], p[-2] - p[st.landing + 1]
            cross = first[0] * second[2] - first[2] * second[0]
            # Walking up the first flight then the second: a turn to the left has cross < 0 (x right, -z up).
            turn_up = "left" if cross < 0 else "right"
            landing = turn_up if up else ("right" if turn_up == "left" else "left")
        return Event("stairs", direction="up" if up else "down", floor=level, top=level == len(scene.levels) - 1, landing=landing)


def _runs(seq: list[int]) -> list[int]:
    out: list[int] = []
    for r in seq:
        if not out or out[-1] != r:
            out.append(r)
    return out


def _distance_to_path(path, point: np.ndarray) -> float:
    p = np.asarray(path)
    return float(np.linalg.norm(p - point, axis=1).min())
