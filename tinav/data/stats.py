"""Dataset statistics and the landmark-visibility checks (the expert replay is ``python -m tinav.eval --agent replay``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tinav.data.episodes import SceneStore, read_split, tokenize
from tinav.data.floors import FLOOR_CHANGE, FloorTrajectoryMaker
from tinav.data.sample import (
    GEODESIC_MEDIAN,
    GEODESIC_RANGE,
    GEODESIC_SIGMA,
    ORDINALS,
    SUCCESS_DISTANCE,
    GoalSampler,
    blind_share,
    twin_doors_passed,
)
from tinav.nav import building_field, coverage_counts, distance_field
from tinav.nav.floors import locate
from tinav.render import Renderer
from tinav.scene.building import level_grid

VIEW_SIZE = 64
MIN_PIXELS = 40
BLIND_GOALS = 400  # goals sampled per start for the blind bound (the issue asks >= 100; more err less on the high side)
BLIND_STARTS = 200  # starts (trajectories) per split for the blind bound, evenly spread


def blind_bound_at(scene, start: np.ndarray, rng: np.random.Generator, goals: int = BLIND_GOALS) -> float:
    """The best success rate of a single stopping point, over the goals the generator draws from ``start``.

    The estimator (:func:`tinav.data.sample.blind_share` on the 5 cm grid): draw ``goals`` goals
    from the dataset generator's own distribution for this start
    (:class:`tinav.data.sample.GoalSampler`, then its cheap acceptance test
    :func:`tinav.data.sample.goal_acceptable`, redrawing rejected goals); count, for every free
    cell, the goals within ``SUCCESS_DISTANCE`` geodesic of it (:func:`tinav.nav.coverage_counts`);
    return the largest count over ``goals``. An agent that does not read the instruction sees
    only the start pose, so whatever it does, it stops at one point per start (a distribution of
    points does no better than the best one): this share bounds its SR from above, up to the
    sampling error (the maximum over cells of noisy counts errs on the high side, by about 0.03
    at 400 goals) and to what the estimator leaves out (the generator's later, expensive
    rejections: expert, landmarks, wording).

    Args:
        scene: the house.
        start: ``[x, y, z]``.
        rng: the sampling generator.
        goals: how many goals to draw.

    Returns:
        The bound for this start, in ``[0, 1]``; 0 when no goal could be drawn.
    """
    if scene.multifloor:
        return _blind_bound_building(scene, start, rng, goals)
    share = blind_share(scene, GoalSampler(distance_field(scene, start)), rng, goals)
    return 0.0 if share is None else share


def _blind_bound_building(scene, start: np.ndarray, rng: np.random.Generator, goals: int) -> float:
    """:func:`blind_bound_at` in a building.

    Goals are drawn as :class:`tinav.data.floors.FloorTrajectoryMaker` draws them for this start (another floor with its
    probability, each at a distance from v2's log-normal); then, floor by floor, the goals within the success distance
    of each free cell are counted (:func:`tinav.nav.coverage_counts`; the stairs are longer than the success distance,
    so a stopping point covers goals of its own floor only).
    """
    maker = _floor_makers.get(id(scene))
    if maker is None or maker.scene is not scene:
        maker = _floor_makers[id(scene)] = FloorTrajectoryMaker(scene)
    _, level = locate(scene, start)
    drawn: dict[int, list[np.ndarray]] = {}
    n = 0
    for _ in range(20 * goals):
        if n == goals:
            break
        target = float(np.clip(rng.lognormal(np.log(GEODESIC_MEDIAN), GEODESIC_SIGMA), *GEODESIC_RANGE))
        goal = maker._goal(rng, start, level, bool(rng.random() < FLOOR_CHANGE), target)
        if goal is not None:
            drawn.setdefault(locate(scene, goal)[1], []).append(goal)
            n += 1
    if n == 0:
        return 0.0
    best = max(int(coverage_counts(level_grid(scene, k), np.stack(g), SUCCESS_DISTANCE).max()) for k, g in drawn.items())
    return best / n


_floor_makers: dict = {}


def _words(text: str) -> int:
    return sum(1 for t in tokenize(text) if any(ch.isalnum() for ch in t))


def _path_length(nodes: np.ndarray) -> float:
    if np.ptp(nodes[:, 1]) > 0:  # a path that changes floor: its length in 3D, the stairs' rise included
        return float(np.linalg.norm(np.diff(nodes, axis=0), axis=1).sum())
    return float(np.hypot(*np.diff(nodes[:, [0, 2]], axis=0).T).sum())


class _Visibility:
    """Which instances the semantic sensor sees along a path or around a point."""

    def __init__(self):
        self.renderer = Renderer(VIEW_SIZE, VIEW_SIZE, hfov=90.0)

    def _count(self, scene, points, headings) -> dict[int, int]:
        sem = self.renderer.render(scene, points, headings, rgb=False)["semantic"]
        best: dict[int, int] = {}
        for view in sem:
            ids, counts = np.unique(view, return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist()):
                best[i] = max(best.get(i, 0), c)
        return best

    def along(self, scene, nodes: np.ndarray) -> set[int]:
        pts, heads = [], []
        for a, b in zip(nodes[:-1], nodes[1:]):
            d = b - a
            h = float(np.arctan2(-d[0], -d[2]))
            n = max(int(np.hypot(d[0], d[2]) / 0.5), 1)
            for t in np.linspace(0.0, 1.0, n, endpoint=False):
                for off in (0.0, 1.05, -1.05):
                    pts.append(a + t * d)
                    heads.append(h + off)
        counts = self._count(scene, np.array(pts), np.array(heads))
        return {i for i, c in counts.items() if c >= MIN_PIXELS and i > 0}

    def around(self, scene, point: np.ndarray) -> set[int]:
        counts = self._count(scene, np.repeat(point[None], 12, 0), np.arange(12) * (np.pi / 6))
        return {i for i, c in counts.items() if c >= MIN_PIXELS and i > 0}


def split_stats(data: Path, split: str, check_visibility: bool = True, blind_starts: int = BLIND_STARTS) -> dict:
    """Statistics of one split; with ``check_visibility``, re-render to check landmark grounding.

    Only what a split has is summarised: an empty split gives its counts alone, and the path,
    chance and visibility columns count only the episodes with a reference path and a goal.
    ``blind_bound`` (see :func:`blind_bound_at`) is averaged over at most ``blind_starts``
    trajectories, evenly spread over the split (``blind_bound_starts`` says how many; with 0,
    both are left out).
    """
    episodes, vocab = read_split(data, split)
    row = {
        "split": split,
        "episodes": len(episodes),
        "trajectories": len({e.trajectory_id for e in episodes}),
        "houses": len({e.scene_id for e in episodes}),
    }
    if episodes:
        words = np.array([_words(e.instruction_text) for e in episodes])
        row.update(words_mean=float(words.mean()), words_std=float(words.std()))
    row["vocab_size"] = len(vocab)
    with_path = [e for e in episodes if e.reference_path is not None]
    if with_path:
        lengths = np.array([_path_length(e.reference_path) for e in with_path])
        nodes = np.array([len(e.reference_path) for e in with_path])
        row.update(
            path_length_mean=float(lengths.mean()),
            path_length_std=float(lengths.std()),
            nodes_mean=float(nodes.mean()),
            nodes_std=float(nodes.std()),
        )
        geo = np.array([e.geodesic_distance for e in with_path if e.geodesic_distance is not None], dtype=np.float64)
        if geo.size:
            row.update(geodesic_mean=float(geo.mean()), geodesic_std=float(geo.std()))
    with_path = [e for e in with_path if e.goal_position is not None]  # the rest needs a goal
    if with_path:
        # How much of the house a blind agent covers by stopping anywhere: the share of the
        # reachable floor within the success distance of the goal (geodesic), i.e. the SR of
        # stopping at a uniformly random reachable point, and the reachable floor area.
        store = SceneStore(Path(data) / "scenes")
        chance, area = {}, {}
        for e in with_path:
            if e.trajectory_id not in chance:
                scene = store.get(e.scene_id)
                if scene.multifloor:  # every floor's cells that reach the goal, through the stairs
                    f = building_field(scene, e.goal_position)
                    d = np.concatenate([f.values(k).ravel() for k in range(len(scene.levels))])
                    res = f.field.grid.resolution
                else:
                    d = distance_field(scene, e.goal_position).values
                    res = scene.navigability().resolution
                reach = np.isfinite(d)
                chance[e.trajectory_id] = float((d[reach] < SUCCESS_DISTANCE).mean())
                area[e.trajectory_id] = float(reach.sum() * res**2)
        row["chance_success_mean"] = float(np.mean([chance[e.trajectory_id] for e in with_path]))
        row["reachable_area_mean"] = float(np.mean([area[e.trajectory_id] for e in with_path]))
        # The expert's actions (the ground truth), as R2R-CE's 54.6 per episode, 66 % FORWARD.
        acts = [e.gt_actions for e in with_path if e.gt_actions]
        if acts:
            row["expert_actions_mean"] = float(np.mean([len(a) for a in acts]))
            row["expert_forward_share"] = float(sum(a.count(1) for a in acts) / sum(len(a) for a in acts))
        # Language dependence: the blind bound over evenly spread trajectories (0 starts: left out).
        trajs = sorted({e.trajectory_id: e for e in with_path}.items())
        pick = trajs if len(trajs) <= blind_starts else [trajs[k] for k in np.linspace(0, len(trajs) - 1, blind_starts).astype(int)]
        bounds = {}
        for tid, e in pick if blind_starts > 0 else []:
            rng = np.random.default_rng(np.random.SeedSequence([tid, 0xB11D]))
            bounds[tid] = blind_bound_at(store.get(e.scene_id), e.start_position, rng)
        if bounds:
            # Averaged over episodes: every trajectory has the same number of episodes (3).
            row["blind_bound"] = float(np.mean(list(bounds.values())))
            row["blind_bound_starts"] = len(bounds)
        # Multi-floor: the share of paths that change floor (start and goal more than 1 m apart in height), as R2R-CE's 14 %.
        row["floor_change_share"] = float(np.mean([abs(e.goal_position[1] - e.start_position[1]) > 1.0 for e in with_path]))
        # Look-alike rooms: the goal room has a twin (same type) in the house; one is passed on the way.
        twin, passed, resolved = 0, 0, 0
        for e in with_path:
            if store.get(e.scene_id).multifloor:
                continue  # (counted in houses of one floor only: room_at is a floor's)
            scene = store.get(e.scene_id)
            goal_room = scene.room_at(e.goal_position[0], e.goal_position[2])
            kind = scene.rooms[goal_room].type
            twin += int(kind != "hallway" and sum(r.type == kind for r in scene.rooms) >= 2)
            on_way = twin_doors_passed(scene, e.reference_path) if kind != "hallway" else []
            if on_way:
                passed += 1
                word = ORDINALS.get(len(on_way) + 1, "")
                resolved += int(bool(word) and f"{word} {kind}" in e.instruction_text.lower())
        flat = sum(not store.get(e.scene_id).multifloor for e in with_path)
        row["share_goal_room_twin"] = twin / flat if flat else None
        row["share_twin_on_the_way"] = passed / flat if flat else None
        row["share_twin_on_the_way_named"] = resolved / passed if passed else 1.0
    if check_visibility and with_path:
        scenes = SceneStore(Path(data) / "scenes")
        vis = _Visibility()
        two, stop_ok = 0, 0
        cache_path: dict[int, set[int]] = {}
        cache_goal: dict[int, set[int]] = {}
        for e in with_path:
            scene = scenes.get(e.scene_id)
            info = e.extra.get("tinav", {})
            mentioned = {m["instance_id"] for m in info.get("landmarks", [])}
            if e.trajectory_id not in cache_path:
                cache_path[e.trajectory_id] = vis.along(scene, e.reference_path)
                cache_goal[e.trajectory_id] = vis.around(scene, e.goal_position)
            seen = cache_path[e.trajectory_id] | cache_goal[e.trajectory_id]
            two += int(len(mentioned & seen) >= 2)
            stop = info.get("stop_landmark")
            named = stop is not None and stop in mentioned
            stop_ok += int(named and stop in cache_goal[e.trajectory_id])
        row["share_two_visible_landmarks"] = two / len(with_path)
        row["share_stop_landmark_visible_from_goal"] = stop_ok / len(with_path)
    return row
