"""Dataset statistics and the landmark-visibility checks (the expert replay is ``python -m tinav.eval --agent replay``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tinav.data.episodes import SceneStore, read_split, tokenize
from tinav.nav import distance_field
from tinav.render import Renderer

VIEW_SIZE = 64
MIN_PIXELS = 40
SUCCESS_DISTANCE = 3.0  # VLN-CE's


def _words(text: str) -> int:
    return sum(1 for t in tokenize(text) if any(ch.isalnum() for ch in t))


def _path_length(nodes: np.ndarray) -> float:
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


def split_stats(data: Path, split: str, check_visibility: bool = True) -> dict:
    """Statistics of one split; with ``check_visibility``, re-render to check landmark grounding.

    Only what a split has is summarised: an empty split gives its counts alone, and the path,
    chance and visibility columns count only the episodes with a reference path and a goal.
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
                d = distance_field(scene, e.goal_position).values
                reach = np.isfinite(d)
                chance[e.trajectory_id] = float((d[reach] < SUCCESS_DISTANCE).mean())
                area[e.trajectory_id] = float(reach.sum() * scene.navigability().resolution ** 2)
        row["chance_success_mean"] = float(np.mean([chance[e.trajectory_id] for e in with_path]))
        row["reachable_area_mean"] = float(np.mean([area[e.trajectory_id] for e in with_path]))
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
