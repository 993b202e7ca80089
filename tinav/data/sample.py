"""Random episodes in a house: a start, a goal and a reference path on the geodesic.

This is the minimal sampler that the environments and their tests use; the R2R-like dataset
generator (``python -m tinav.data generate``) builds on it.
"""

from __future__ import annotations

import numpy as np

from tinav.data.episodes import Episode, heading_to_quaternion
from tinav.nav import distance_field
from tinav.scene import Scene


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


def random_episode(
    scene: Scene,
    rng: np.random.Generator,
    episode_id: int,
    min_geodesic: float = 3.0,
    max_geodesic: float = 15.0,
    instruction: str = "walk to the goal and stop",
    tokens: list[int] | None = None,
) -> Episode:
    """Draw a reachable start/goal pair with a geodesic distance in ``[min, max]`` metres."""
    for _ in range(200):
        start = scene.sample_navigable(rng)
        goal = scene.sample_navigable(rng)
        field = distance_field(scene, goal)
        d = float(field.distance(start))
        if min_geodesic <= d <= max_geodesic:
            nodes = reference_nodes(field.path(start), start)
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
