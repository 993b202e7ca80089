"""Random episodes in a house: a start, a goal and a reference path on the geodesic.

This is the minimal sampler that the environments and their tests use; the R2R-like dataset
generator (``python -m tinav.data generate``) builds on it.
"""

from __future__ import annotations

import numpy as np

from tinav.data.episodes import Episode, heading_to_quaternion
from tinav.nav import building_field, coverage_counts, distance_field
from tinav.scene import Scene
from tinav.scene.building import level_grid


def reference_nodes(path: np.ndarray, start: np.ndarray, spacing: float = 2.0) -> np.ndarray:
    """Resample a dense path to nodes about ``spacing`` metres apart, start and end included."""
    pts = np.concatenate([start[None], path])
    seg = np.hypot(*(np.diff(pts, axis=0)[:, [0, 2]].T))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    count = max(int(round(arc[-1] / spacing)), 1)
    targets = np.linspace(0.0, arc[-1], count + 1)
    idx = np.searchsorted(arc, targets).clip(0, len(pts) - 1)
    nodes = pts[idx]
    nodes[0], nodes[-1] = pts[0], pts[-1]
    return nodes


def floor_point(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """A free point ``[x, y, z]`` on a random floor of a building."""
    level = int(rng.integers(len(scene.levels)))
    grid = level_grid(scene, level)
    i, j = grid.free_cells[rng.integers(len(grid.free_cells))]
    x, z = grid.cell_center(i, j)
    return np.array([x, scene.levels[level].y, z])


def random_pose(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """A random position: on the free floor; in a building on a floor or, a fifth of the time, on a step of the stairs."""
    if not scene.multifloor:
        return scene.sample_navigable(rng)
    if rng.random() < 0.2:
        st = scene.stairs[rng.integers(len(scene.stairs))]
        return np.array(st.path[1 + rng.integers(len(st.path) - 2)], dtype=np.float64)
    return floor_point(scene, rng)


def random_episode(
    scene: Scene,
    rng: np.random.Generator,
    episode_id: int,
    min_geodesic: float = 3.0,
    max_geodesic: float = 15.0,
    instruction: str = "walk to the goal and stop",
    tokens: list[int] | None = None,
) -> Episode:
    """Draw a reachable start/goal pair with a geodesic distance in ``[min, max]`` metres (in a building: on any floors)."""
    for _ in range(200):
        if scene.multifloor:
            start, goal = floor_point(scene, rng), floor_point(scene, rng)
            field = building_field(scene, goal)
            route = field.route(start)
        else:
            start = scene.sample_navigable(rng)
            goal = scene.sample_navigable(rng)
            field = distance_field(scene, goal)
            route = None
        d = float(field.distance(start))
        if min_geodesic <= d <= max_geodesic:
            nodes = reference_nodes(field.path(start) if route is None else route, start)
            heading = float(rng.uniform(-np.pi, np.pi))
            return Episode(
                episode_id=episode_id,
                trajectory_id=episode_id,
                scene_id=scene.scene_id,
                start_position=start,
                start_rotation=heading_to_quaternion(heading),
                instruction_text=instruction,
                instruction_tokens=list(tokens if tokens is not None else [2, 3, 4, 5, 6, 7]),
                goal_position=goal,
                geodesic_distance=d,
                reference_path=nodes,
            )
    raise RuntimeError(f"{scene.scene_id}: found no start/goal pair {min_geodesic}-{max_geodesic} m apart")


# =============================================================================================
# The dataset generator's goal distribution, shared with the blind-bound estimator
# =============================================================================================
GEODESIC_RANGE = (4.0, 20.0)  # metres, start to goal; R2R-CE's minimum on val_unseen is 3.85 m
# R2R-CE val_unseen: median 8.4 m, mean 8.9 m. Drawn a little longer (8.8 exp(0.34² / 2) = 9.3 m),
# since the routes kept (2-5 rooms, a start whose goals spread) run shorter than those drawn.
GEODESIC_MEDIAN = 8.8
GEODESIC_SIGMA = 0.34
SHELL = 0.25  # metres: half-width of the band of cells a drawn distance picks from
ROOMS_CROSSED = (2, 5)  # a route crosses this many rooms, the start's and the goal's included


class GoalSampler:
    """The goals the dataset generator draws for one start (and the blind bound samples from).

    A goal is drawn in two steps: a distance from a log-normal near R2R-CE's distribution
    (median ``GEODESIC_MEDIAN``, sigma 0.34, kept within ``GEODESIC_RANGE``), then the centre of a uniformly drawn free
    cell whose geodesic distance from the start lies within ``SHELL`` of it. So the goals of one
    start spread over every direction the house offers at that distance, which is what keeps a
    blind agent's best guess poor.

    Args:
        start_field: the :class:`tinav.nav.DistanceField` of the start.
    """

    def __init__(self, start_field):
        self.field = start_field
        values = start_field.values
        self.cols = values.shape[1]
        flat = np.flatnonzero(np.isfinite(values))
        order = np.argsort(values.ravel()[flat], kind="stable")
        self.cells = flat[order]
        self.dist = values.ravel()[self.cells]

    def area_within(self, lo: float, hi: float) -> float:
        """Free floor (m²) at a geodesic distance in ``[lo, hi)`` from the start."""
        a, b = np.searchsorted(self.dist, [lo, hi])
        return float((b - a) * self.field.grid.resolution**2)

    def draw(self, rng: np.random.Generator) -> np.ndarray | None:
        """Return a goal ``[x, 0, z]``, or None when no cell lies at the drawn distance."""
        target = float(np.clip(rng.lognormal(np.log(GEODESIC_MEDIAN), GEODESIC_SIGMA), *GEODESIC_RANGE))
        lo, hi = np.searchsorted(self.dist, [target - SHELL, target + SHELL])
        if hi <= lo:
            return None
        i, j = divmod(int(self.cells[lo + rng.integers(hi - lo)]), self.cols)
        x, z = self.field.grid.cell_center(i, j)
        return np.array([x, 0.0, z], dtype=np.float64)


def route_rooms(scene: Scene, dense: np.ndarray) -> list[int]:
    """The rooms a dense route passes through, in order, without repeats in a row."""
    seq: list[int] = []
    for p in dense:
        r = scene.room_at(p[0], p[2])
        if r >= 0 and (not seq or seq[-1] != r):
            seq.append(r)
    return seq


def dense_route(start_field, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The shortest route from the start of ``start_field`` to ``goal``, start first, goal last."""
    back = start_field.path(goal)  # goal's side first, the start last
    if len(back) == 0:
        return back
    return np.concatenate([back[::-1], goal[None]])


def goal_acceptable(scene: Scene, start_field, goal: np.ndarray) -> tuple[bool, np.ndarray]:
    """The generator's cheap tests of a drawn goal: reachable, and 2-5 rooms crossed on the way.

    Returns:
        ``(ok, dense route)``.
    """
    dense = dense_route(start_field, start_field.goal, goal)
    if len(dense) < 2:
        return False, dense
    n = len(set(route_rooms(scene, dense)))
    return ROOMS_CROSSED[0] <= n <= ROOMS_CROSSED[1], dense


SUCCESS_DISTANCE = 3.0  # VLN-CE's success radius


def draw_goals(scene: Scene, sampler: GoalSampler, rng: np.random.Generator, goals: int) -> list[np.ndarray]:
    """Up to ``goals`` goals from ``sampler`` that pass :func:`goal_acceptable` (rejected ones are redrawn, 50 tries each)."""
    drawn: list[np.ndarray] = []
    for _ in range(50 * goals):
        if len(drawn) == goals:
            break
        g = sampler.draw(rng)
        if g is not None and goal_acceptable(scene, sampler.field, g)[0]:
            drawn.append(g)
    return drawn


def blind_share(scene: Scene, sampler: GoalSampler, rng: np.random.Generator, goals: int) -> float | None:
    """The largest share of a start's goals that one stopping point has within the success distance.

    Draws ``goals`` goals (:func:`draw_goals`) and counts, for every free cell of the sampler's
    grid, the goals within ``SUCCESS_DISTANCE`` geodesic of it (:func:`tinav.nav.coverage_counts`).
    The maximum of those counts over the draws is biased up by the sampling noise (more so for few
    draws: about +0.06 at 100 draws where the truth is near 0.2, +0.03 at 400), so as an estimate of
    the best share it errs on the high side.

    Returns:
        The share in ``[0, 1]``; None when no goal could be drawn (a start with nowhere to go).
    """
    drawn = draw_goals(scene, sampler, rng, goals)
    if not drawn:
        return None
    counts = coverage_counts(sampler.field.grid, np.stack(drawn), SUCCESS_DISTANCE)
    return float(counts.max() / len(drawn))


TWIN_DOOR_RANGE = 1.5  # metres: a doorway this near the path is passed
ORDINALS = {2: "second", 3: "third", 4: "fourth", 5: "fifth", 6: "sixth"}


def twin_doors_passed(scene, nodes: np.ndarray) -> list[int]:
    """Rooms of the goal room's type whose doorway the reference path passes before it reaches the goal room.

    A doorway counts when its centre lies within ``TWIN_DOOR_RANGE`` of the path (the nodes joined by
    straight lines) before the path's first point in the goal room; the start room and the goal
    room never count. In path order.
    """
    pts = []
    for a, b in zip(nodes[:-1], nodes[1:]):
        n = max(int(np.hypot(*(b - a)[[0, 2]]) / 0.1), 1)
        pts += [a + (b - a) * t for t in np.linspace(0.0, 1.0, n, endpoint=False)]
    pts.append(nodes[-1])
    pts = np.array(pts)[:, [0, 2]]
    goal_room = scene.room_at(nodes[-1][0], nodes[-1][2])
    start_room = scene.room_at(nodes[0][0], nodes[0][2])
    kind = scene.rooms[goal_room].type
    entry = next(k for k, p in enumerate(pts) if scene.room_at(p[0], p[1]) == goal_room)
    found: dict[int, int] = {}
    for d in scene.doorways:
        for r in d.rooms:
            if r in (goal_room, start_room) or scene.rooms[r].type != kind:
                continue
            dist = np.hypot(*(pts[:entry] - np.array(d.center)).T) if entry else np.array([np.inf])
            k = int(np.argmin(dist))
            if dist[k] < TWIN_DOOR_RANGE:
                found[r] = min(found.get(r, k), k)
    return sorted(found, key=found.get)
