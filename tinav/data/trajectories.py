"""One house's trajectories for the dataset (``tinav.data.generate``): path, expert, what is visible, instructions.

Runs in a worker process per house (:func:`house_parts`); the steps are the dataset's, in
``tinav.data.generate``'s docstring. :class:`TrajectoryMaker` holds one house's renderer, mover and
goal sampler, and makes one trajectory per call, or None where a draw fails a check.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tinav.actions import wrap_angle
from tinav.data.instructions import Event, Landmark, Route, generate_instructions, mentioned_landmarks
from tinav.data.sample import ORDINALS, ROOMS_CROSSED, GoalSampler, blind_share, goal_acceptable, twin_doors_passed
from tinav.nav import DistanceField, ShortestPathFollower, distance_field, segments_free
from tinav.render import Renderer
from tinav.runtime import init_taichi
from tinav.scene import Scene, generate_building, generate_scene
from tinav.scene.categories import DOOR_CATEGORY
from tinav.scene.generate import BUILDING_ROOMS
from tinav.sim import Mover

VIEW_SIZE = 64  # semantic views for the visibility checks
MIN_PIXELS = 40  # an object counts as visible from a view when it covers this many pixels (~1 %)
LANDMARK_RANGE = 2.5  # metres from the path
# Benchmark v1 houses (and the tiny/small presets): apartments of 6-9 rooms of 12-20 m².
HOUSE_OPTIONS = {"min_rooms": 6, "max_rooms": 9, "room_area": (12.0, 20.0)}
# Benchmark v2 houses (the r2r preset): buildings of 16-30 rooms along 2-3 corridors, so that a
# 3 m success radius covers a small share of the floor and the goal is not guessable.
BUILDING_OPTIONS = {"min_rooms": 16, "max_rooms": 30, "room_area": (18.0, 26.0)}
# Multi-floor buildings (the r2r-mf preset): 2-3 floors of 8-14 rooms of 18-26 m² each (tinav.scene.generate_building).
MULTIFLOOR_OPTIONS = {"multifloor": True, "min_rooms": 8, "max_rooms": 14, "room_area": (18.0, 26.0)}
STOP_RANGE = 2.0  # metres from the goal
MAX_PASSES = 1  # landmarks passed on the way, at most, per route
NODE_SPACING = (2.5, 4.0)  # metres between reference-path nodes
MIN_GAP = 1.3  # metres: nodes closer than this are merged where possible
# Starts are kept where the goals drawn from them spread over enough floor: at least this many
# m² lie at a geodesic distance in START_BAND (the central part of the distance distribution).
# A start in a dead-end room at the end of a building has all its goals down one corridor,
# where a blind agent's one stopping point covers a third of them; this keeps such starts out
# of the buildings (benchmark v2; at most 40 % of a small building's free floor), and is off for
# the v1 houses, which have no such floor.
START_BAND = (5.5, 11.5)
MIN_BAND_AREA = 100.0
# Starts are kept, further, only where no one stopping point lies within the success distance of
# more than MAX_START_SHARE of the goals drawn from them (``tinav.data.sample.blind_share``), as
# estimated on the coarse COARSE_RESOLUTION grid over START_GOALS goals: a blind agent's best
# guess from such a start is poor by construction. (``stats`` measures the bound again, on the
# 5 cm grid and independent draws.) An accepted start serves START_USES trajectories, with
# different goals and headings.
COARSE_RESOLUTION = 0.2
START_GOALS = 120
MAX_START_SHARE = 0.17
START_USES = 2
KEEP_HEADING = math.radians(15)  # the expert walks on within 15 degrees of its wanted heading


@dataclass
class Trajectory:
    """A generated path with its expert and its three instructions (before tokenising)."""

    scene_id: str
    start: np.ndarray
    heading: float
    goal: np.ndarray
    geodesic: float
    nodes: np.ndarray
    locations: np.ndarray
    actions: list[int]
    instructions: list[str]
    landmarks: list[list[dict]]
    stop_landmark: int | None
    rooms: list[str] = field(default_factory=list)


def house_trajectories(task: tuple) -> list[Trajectory]:
    """Generate ``count`` trajectories in house ``house_seed`` with generator seed ``seed``.

    ``task`` is ``(house_seed, count, seed[, house_options[, scene_path]])``; with a scene path,
    the house is also saved there (atomically) unless it exists, so it is built once.
    """
    house_seed, count, seed = task[:3]
    options = task[3] if len(task) > 3 else HOUSE_OPTIONS
    scene_path = task[4] if len(task) > 4 else None
    return house_parts((house_seed, ((count, seed),), options, scene_path))[0]


def house_parts(task: tuple, make=None) -> list[list[Trajectory]]:
    """:func:`house_trajectories` for several ``(count, seed)`` parts in one house, built once.

    ``task`` is ``(house_seed, parts, house_options, scene_path)``. Each part gets what
    :func:`house_trajectories` gives it alone: its own generator and trajectory maker, so that
    sharing the house (a train house and its val_seen episodes) changes no output.
    """
    make = make or TrajectoryMaker  # a building's: tinav.data.floors.building_parts
    house_seed, parts, options, scene_path = task
    init_taichi(1)  # one thread per worker process: the pool uses the cores
    scene = make_house(house_seed, options)
    if scene_path is not None and not Path(scene_path).exists():
        scene.save(scene_path)
    results = []
    for count, seed in parts:
        rng = np.random.default_rng(np.random.SeedSequence([seed, house_seed, count]))
        maker = make(scene)
        out: list[Trajectory] = []
        attempts = 0
        while len(out) < count and attempts < 60 * count:
            attempts += 1
            t = maker.make(rng)
            if t is not None:
                out.append(t)
        results.append(out)
    return results


def make_house(seed: int, options: dict) -> Scene:
    """The house of a preset's options: a building of several floors when they say ``multifloor``, else a house."""
    if options.get("multifloor"):
        return generate_building(seed, **{k: v for k, v in options.items() if k != "multifloor"})
    return generate_scene(seed, **options)


def generated_starts(scene: Scene, rng: np.random.Generator, count: int, tries: int = 200) -> list[np.ndarray]:
    """Up to ``count`` distinct starts in ``scene``, picked as the generator picks them (see ``MAX_START_SHARE``).

    For measuring the start selection (``scripts/blind_bound_by_size.py``, the tests): each start
    is a fresh pick, never one reused for a second trajectory. Gives up after ``tries`` picks a start.
    """
    init_taichi(1)  # the picker's trajectory maker holds a renderer
    maker = TrajectoryMaker(scene)
    starts: list[np.ndarray] = []
    for _ in range(tries * count):
        if len(starts) == count:
            break
        maker.start_left = None
        picked = maker._start(rng)
        if picked is not None:
            starts.append(picked[0])
    return starts


class TrajectoryMaker:
    """One house's trajectory maker: :meth:`make` draws one trajectory, or None where a draw fails a check."""

    def __init__(self, scene: Scene):
        self.scene = scene
        # Node-to-node lines are tested with a thinner disc than the agent's: the shortest route
        # hugs corners at exactly the agent radius, and a line between two of its points grazes them.
        self.grid = scene.navigability(radius=0.05)
        # Short segments at corners are merged when the line clears the furniture itself.
        self.thin_grid = scene.navigability(radius=0.0)
        self.follower = ShortestPathFollower(scene, keep_heading=KEEP_HEADING)
        # A small building has less such floor anywhere: there the bar is 40 % of its free floor.
        free_area = float(self.grid.free.sum() * self.grid.resolution**2)
        self.building = len(scene.rooms) >= BUILDING_ROOMS
        self.min_band = min(MIN_BAND_AREA, 0.4 * free_area)
        self.coarse = scene.navigability(resolution=COARSE_RESOLUTION) if self.building else None
        self.start_left: tuple[np.ndarray, GoalSampler, int] | None = None  # an accepted start and its uses left
        self.mover = Mover()
        self.renderer = Renderer(VIEW_SIZE, VIEW_SIZE, hfov=90.0)
        self.objects = {o.instance_id: o for o in scene.objects}
        self.door_of = {}
        for o in scene.objects:
            if o.category == DOOR_CATEGORY:
                self.door_of[(round(o.box.cx, 3), round(o.box.cz, 3))] = o

    # -----------------------------------------------------------------------------------------
    def make(self, rng: np.random.Generator) -> Trajectory | None:
        scene = self.scene
        # The start first, then a goal from the start's own distribution (GoalSampler), so that
        # the blind bound of `stats` samples exactly the goals this draws.
        picked = self._start(rng)
        if picked is None:
            return None
        start, sampler = picked
        goal = sampler.draw(rng)
        if goal is None:
            return None
        ok, _ = goal_acceptable(scene, distance_field(scene, start), goal)
        if not ok:
            return None
        field = distance_field(scene, goal)
        geo = float(field.distance(start))
        if not np.isfinite(geo):
            return None
        # The reference route from the goal's field, as the follower and the metrics see it.
        dense = field.path(start)
        if len(dense) < 2:
            return None
        dense = np.concatenate([start[None], dense])
        rooms = self._room_sequence(dense)
        if not ROOMS_CROSSED[0] <= len(set(rooms)) <= ROOMS_CROSSED[1]:
            return None
        nodes = self._nodes(dense)
        if nodes is None:
            return None
        heading = float(rng.uniform(-np.pi, np.pi))
        expert = self._expert(start, heading, nodes, goal)
        if expert is None:
            return None
        locations, actions = expert
        # Look-alike rooms on the way: "the second bedroom" tells the goal room from the twin passed.
        twins = twin_doors_passed(scene, nodes)
        goal_kind = scene.rooms[scene.room_at(goal[0], goal[2])].type
        goal_phrase = goal_room_phrase(goal_kind, len(twins))
        route, stop_id = self._route(nodes, heading, goal, rooms, goal_phrase)
        if stop_id is None:
            return None  # the stop must be tied to a landmark seen from the goal
        # Of a few drafts, keep the three shortest that name the stop landmark and at least one
        # other (every route landmark is a visible one), so lengths stay R2R-like.
        drafts = []
        # Targets below R2R's 26.6 words: a route's shortest wording is a floor, so the kept
        # lengths end up near R2R's mean.
        for text in generate_instructions(route, rng, 12, mean_words=17.0, std_words=7.0):
            named = mentioned_landmarks(text, route)
            if len(named) >= 2 and any(m.instance_id == stop_id for m in named):
                drafts.append((len(text.split()), text, [{"category": m.category, "instance_id": m.instance_id} for m in named]))
        if len(drafts) < 3:
            return None
        drafts.sort(key=lambda d: d[0])
        order = sorted(range(3), key=lambda k: rng.random())  # not always shortest first
        texts = [drafts[k][1] for k in order]
        mentions = [drafts[k][2] for k in order]
        return Trajectory(
            scene.scene_id, start, heading, goal, geo, nodes, locations, actions, texts, mentions, stop_id,
            [scene.rooms[r].type for r in rooms],
        )  # fmt: skip

    def _start(self, rng: np.random.Generator) -> tuple[np.ndarray, GoalSampler] | None:
        """A start and its goal sampler: in a building, one whose goals are not guessable (see MAX_START_SHARE).

        Both tests run on the coarse grid, the cheap one first: the band's floor (MIN_BAND_AREA),
        then the blind share (MAX_START_SHARE); only a start that passes gets its 5 cm field. It
        then serves ``START_USES`` calls.
        """
        if self.start_left is not None:
            start, sampler, uses = self.start_left
            self.start_left = (start, sampler, uses - 1) if uses > 1 else None
            return start, sampler
        start = self.scene.sample_navigable(rng)
        if not self.building:
            return start, GoalSampler(distance_field(self.scene, start))
        coarse = GoalSampler(DistanceField(self.coarse, start))
        if coarse.area_within(*START_BAND) < self.min_band:
            return None  # from here the goal would be guessable (see MIN_BAND_AREA)
        share = blind_share(self.scene, coarse, rng, START_GOALS)
        if share is None or share > MAX_START_SHARE:
            return None
        sampler = GoalSampler(distance_field(self.scene, start))
        if START_USES > 1:
            self.start_left = (start, sampler, START_USES - 1)
        return start, sampler

    def _room_sequence(self, pts: np.ndarray) -> list[int]:
        seq = []
        for p in pts:
            r = self.scene.room_at(p[0], p[2])
            if r >= 0 and (not seq or seq[-1] != r):
                seq.append(r)
        return seq

    def _nodes(self, dense: np.ndarray) -> np.ndarray | None:
        """Cut the dense route into 4-7 nodes: start, doorway points, points in between, goal.

        Between two anchors (start, the route's point in each doorway, goal) nodes are placed greedily: the next
        node is the farthest route point within ``NODE_SPACING`` that the current node sees in
        a straight free line, so every segment is free and turns fall where the route bends. The
        spacing grows with the route (1.5-3 m) so that a route has about R2R's 5.9 nodes.
        """
        rooms = [self.scene.room_at(p[0], p[2]) for p in dense]
        anchors = [(0, dense[0])]
        for i in range(1, len(dense)):
            if rooms[i] != rooms[i - 1] and rooms[i] >= 0 and rooms[i - 1] >= 0:
                # The route's own point in the doorway (the doorway centre is often not in a
                # straight free line from the route, which hugs the jamb).
                anchors.append((i, dense[i]))
        anchors.append((len(dense) - 1, dense[-1]))
        total = float(np.hypot(*np.diff(dense[:, [0, 2]], axis=0).T).sum())
        spacing = float(np.clip(total / 3.2, NODE_SPACING[0], NODE_SPACING[1]))  # ~5.9 nodes, as R2R
        # A long route through several doors may need wider spacing to keep within 7 nodes.
        for stretch in (1.0, 1.4, 2.0):
            nodes = self._place_nodes(dense, anchors, spacing * stretch)
            if nodes is not None and len(nodes) <= 7:
                break
        else:
            return None
        # Too few nodes, or segments over 3 m while there is room: halve the longest segment
        # (the halves of a free segment are free).
        while True:
            gaps = np.hypot(*np.diff(nodes[:, [0, 2]], axis=0).T)
            g = int(np.argmax(gaps))
            if not (len(nodes) < 4 or (len(nodes) < 7 and gaps[g] > 3.0)):
                break
            nodes = np.insert(nodes, g + 1, (nodes[g] + nodes[g + 1]) / 2, axis=0)
        return nodes

    def _place_nodes(self, dense: np.ndarray, anchors: list, spacing: float) -> np.ndarray | None:
        nodes = [dense[0]]
        for (ia, _), (ib, q) in zip(anchors[:-1], anchors[1:]):
            cur, i = nodes[-1], ia
            for _ in range(64):
                if math.hypot(*(q - cur)[[0, 2]]) <= spacing and segments_free(self.grid, cur[[0, 2]], q[None, [0, 2]])[0]:
                    break
                cands = np.arange(i + 1, ib + 1)
                if len(cands) == 0:
                    return None
                near = np.hypot(*(dense[cands][:, [0, 2]] - cur[[0, 2]]).T) <= spacing
                cands = cands[near] if near.any() else cands[:1]
                free = segments_free(self.grid, cur[[0, 2]], dense[cands][:, [0, 2]])
                j = int(cands[np.flatnonzero(free)[-1]]) if free.any() else int(cands[0])
                cur, i = dense[j], j
                nodes.append(cur)
            else:
                return None
            nodes.append(q)
        nodes = np.stack(nodes)
        # Drop a node that sits within MIN_GAP of a neighbour when its neighbours see each other.
        changed = True
        while changed and len(nodes) > 2:
            changed = False
            gaps = np.hypot(*np.diff(nodes[:, [0, 2]], axis=0).T)
            for i in range(1, len(nodes) - 1):
                short = min(gaps[i - 1], gaps[i]) < MIN_GAP
                if short and segments_free(self.thin_grid, nodes[i - 1, [0, 2]], nodes[i + 1, [0, 2]][None])[0]:
                    nodes = np.delete(nodes, i, axis=0)
                    changed = True
                    break
        return nodes

    def _expert(self, start: np.ndarray, heading: float, nodes: np.ndarray, goal: np.ndarray):
        node = 0
        self.follower.reset()
        # Local fields: the follower heads for one node at a time from the one before it, and a
        # field over the whole building would cost several times more. Out of reach reads as a
        # failed expert, so a too-small limit can only reject a trajectory, never corrupt one.
        seg = float(np.hypot(*np.diff(nodes[:, [0, 2]], axis=0).T).max())
        self.follower.field_limit = 1.5 * seg + 3.0

        def decide(p: np.ndarray, h: float) -> int:
            nonlocal node
            a, node = self.follower.get_next_action_path(p, h, nodes, node)
            return a

        played = play_out(self.mover, self.scene, start, heading, decide)
        if played is None:
            return None
        locations, actions = played
        end = locations[-1]
        if math.hypot(end[0] - goal[0], end[2] - goal[2]) >= 0.5:
            return None
        return locations, actions

    # -----------------------------------------------------------------------------------------
    def _visible(self, points: np.ndarray, headings: np.ndarray) -> Counter:
        """Largest pixel count of every instance over the views at ``points``/``headings``."""
        out = self.renderer.render(self.scene, points, headings, rgb=False)["semantic"]
        best: Counter = Counter()
        for view in out:
            ids, counts = np.unique(view, return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist()):
                if i > 0 and c > best[i]:
                    best[i] = c
        return best

    def _route(self, nodes: np.ndarray, heading: float, goal: np.ndarray, rooms: list[int], goal_phrase: str | None = None):
        scene = self.scene
        goal_room = scene.room_at(goal[0], goal[2])
        dirs = np.diff(nodes[:, [0, 2]], axis=0)
        seg_heading = np.arctan2(-dirs[:, 0], -dirs[:, 1])  # heading that walks along each segment
        events: list[Event] = []
        used: set[int] = set()
        pass_scores: list[tuple[float, int]] = []
        n_doors = 0

        # The stop landmark: the nearest object to the goal among those visible from it.
        pano = self._visible(np.repeat(goal[None], 12, 0), np.arange(12) * (np.pi / 6))
        stop_obj = None
        best = STOP_RANGE
        for i, c in pano.items():
            o = self.objects[i]
            if c < MIN_PIXELS or o.category == DOOR_CATEGORY:
                continue
            dist = float(o.box.distance(goal[0], goal[2]))
            if dist < best:
                best, stop_obj = dist, o

        # Visible objects along each segment (ahead, and 60 degrees to each side).
        for s in range(len(dirs)):
            a, b = nodes[s], nodes[s + 1]
            length = float(np.hypot(*dirs[s]))
            n = max(int(length / 0.75), 1)
            pts = np.stack([a + (b - a) * t for t in np.linspace(0.0, 1.0, n, endpoint=False)])
            views = np.repeat(pts, 3, 0)
            heads = np.tile([seg_heading[s], seg_heading[s] + 1.05, seg_heading[s] - 1.05], n)
            seen = self._visible(views, heads)
            # Turn at the start node of this segment; small bends add up until they are a turn.
            if s == 0:
                initial = turn_name(wrap_angle(seg_heading[0] - heading))
                if initial is not None and initial.startswith("slight"):
                    initial = None  # people rarely say "turn slightly" before setting off
                facing = seg_heading[0]
            else:
                turn = turn_name(wrap_angle(seg_heading[s] - facing))
                if turn is not None:
                    events.append(Event("turn", direction=turn))
                    facing = seg_heading[s]
            # Door crossing on this segment: exit, door, enter.
            ra, rb = scene.room_at(a[0], a[2]), scene.room_at(b[0], b[2])
            door = self._door_at(b) if ra != rb else None
            # A landmark passed on this segment: salient, near the path, not used before.
            cand = []
            for i, c in seen.items():
                o = self.objects[i]
                if c < MIN_PIXELS or i in used or o.category == DOOR_CATEGORY or (stop_obj is not None and i == stop_obj.instance_id):
                    continue
                dist = segment_distance(o.box.cx, o.box.cz, a, b)
                if dist <= LANDMARK_RANGE:
                    cand.append((c / (1.0 + dist), o))
            cand.sort(key=lambda t: -t[0])
            if cand:
                score, o = cand[0]
                used.add(o.instance_id)
                events.append(Event("pass", landmark=self._landmark(o, a, b, seen)))
                pass_scores.append((score, len(events) - 1))
            if ra != rb and ra >= 0 and rb >= 0:
                if not any(e.kind == "exit" for e in events):
                    events.append(Event("exit", room=scene.rooms[ra].type))  # later rooms are just entered
                if door is not None and door.instance_id in seen and n_doors == 0:
                    events.append(Event("door", landmark=self._landmark(door, a, b, seen)))  # the first door only
                    n_doors += 1
                events.append(Event("enter", room=(goal_phrase if rb == goal_room and goal_phrase else scene.rooms[rb].type)))
        # Keep the MAX_PASSES most salient landmarks passed, so that instructions stay R2R-long.
        drop = {i for _, i in sorted(pass_scores, reverse=True)[MAX_PASSES:]}
        events = [e for i, e in enumerate(events) if i not in drop]
        stop_lm = None
        if stop_obj is not None:
            stop_lm = self._landmark(stop_obj, nodes[-2], nodes[-1], pano)
        events.append(Event("stop", room=goal_phrase or scene.rooms[goal_room].type, landmark=stop_lm))
        route = Route(scene.rooms[rooms[0]].type, initial, tuple(events))
        return route, (stop_obj.instance_id if stop_obj is not None else None)

    def _door_at(self, point: np.ndarray):
        best, bd = None, 1.0
        for o in self.scene.objects:
            if o.category == DOOR_CATEGORY:
                d = math.hypot(o.box.cx - point[0], o.box.cz - point[2])
                if d < bd:
                    best, bd = o, d
        return best

    def _landmark(self, obj, a: np.ndarray, b: np.ndarray, seen: Counter) -> Landmark:
        """Name an object, with a colour or size adjective when that tells it from a look-alike in view."""
        same = [self.objects[i] for i in seen if i != obj.instance_id and self.objects[i].category == obj.category]
        color = size = None
        if same:
            if all(o.color_name != obj.color_name for o in same):
                color = obj.color_name
            else:
                vol = _volume(obj.box)
                others = [_volume(o.box) for o in same]
                if all(vol > 1.5 * v for v in others):
                    size = "large"
                elif all(vol * 1.5 < v for v in others):
                    size = "small"
                else:
                    color = obj.color_name if all(o.color_name != obj.color_name for o in same) else None
        elif obj.color_name not in ("wooden",) and obj.category in _COLOURFUL:
            color = obj.color_name  # people often name the colour of big coloured things anyway
        d = b[[0, 2]] - a[[0, 2]]
        v = np.array([obj.box.cx, obj.box.cz]) - a[[0, 2]]
        cross = d[0] * v[1] - d[1] * v[0]
        along = float(d @ v) / (np.hypot(*d) + 1e-9)
        lateral = abs(cross) / (np.hypot(*d) + 1e-9)
        # Seen from above with -z up and x right, walking along d, the left side has cross < 0.
        side = "ahead" if lateral < 0.6 and along > 0 else ("left" if cross < 0 else "right")
        return Landmark(obj.category, color, size, side, obj.instance_id)


_COLOURFUL = {"sofa", "couch", "armchair", "rug", "bed", "painting", "curtain", "bean bag", "poster", "mat"}


def _volume(b) -> float:
    return 8 * b.hx * b.hz * (b.y1 - b.y0) / 2


def play_out(mover: Mover, scene: Scene, start: np.ndarray, heading: float, decide, limit: int = 499):
    """An expert's episode: ``decide(position, heading)`` gives each action, played in ``mover`` until it says STOP.

    Returns ``(locations (K, 3), actions)``, the start first and the STOP last, or None if it did not stop within
    ``limit`` actions.
    """
    pos, head = start[None].copy(), np.array([heading])
    locations, actions = [start.copy()], []
    for _ in range(limit):
        a = decide(pos[0], head[0])
        actions.append(int(a))
        if a == 0:
            return np.stack(locations), actions
        if a == 1:
            pos, _ = mover.forward([scene], pos, head)
        else:
            head = mover.turn(head, np.array([1.0 if a == 2 else -1.0]))
        locations.append(pos[0].copy())
    return None


def goal_room_phrase(kind: str, twins_passed: int) -> str | None:
    """How the instruction names the goal room when the path passes ``twins_passed`` rooms of its type first.

    "the second bedroom" after one look-alike, "the third" after two; None when there is no twin (the room
    type alone names it) or more twins than :data:`ORDINALS` counts.
    """
    order = twins_passed + 1
    return f"{ORDINALS[order]} {kind}" if twins_passed and order in ORDINALS else None


def turn_name(delta: float) -> str | None:
    """Name a heading change (positive = left): none below 40°, slight below 65°, around above 135°."""
    mag = abs(math.degrees(delta))
    if mag < 40:
        return None
    side = "left" if delta > 0 else "right"
    if mag < 65:
        return f"slight {side}"
    if mag > 135:
        return "around"
    return side


def segment_distance(x: float, z: float, a: np.ndarray, b: np.ndarray) -> float:
    p, a2, b2 = np.array([x, z]), a[[0, 2]], b[[0, 2]]
    d = b2 - a2
    t = float(np.clip((p - a2) @ d / max(d @ d, 1e-12), 0.0, 1.0))
    return float(np.hypot(*(p - a2 - t * d)))
