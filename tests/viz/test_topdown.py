"""The top-down map draws a reference path through its nodes, and the goal's radius inside the house only.

A demo map once showed a green loop outside the outer wall: the goal's 3 m success ring, drawn in
the path's colour, where the goal stood near a wall. The ring now has its own colour and is
clipped to the house; the path is straight segments through its nodes.
"""

from __future__ import annotations

import numpy as np

from tinav.data import read_split
from tinav.data.episodes import SceneStore
from tinav.viz.colors import GOAL_RING, GREEN
from tinav.viz.panels import MapPanel
from tinav.viz.topdown import topdown_map


def _segment_distance(pts: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    d = np.full(len(pts), np.inf)
    for a, b in zip(nodes[:-1], nodes[1:]):
        ab = b - a
        t = np.clip(((pts - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(pts - (a + t[:, None] * ab), axis=1))
    return d


def test_reference_path_is_drawn_through_its_nodes_without_overshoot(tiny_dataset):
    store = SceneStore(tiny_dataset / "scenes")
    for e in read_split(tiny_dataset, "val_unseen")[0]:
        panel = MapPanel(store.get(e.scene_id), 320, 240)
        agent = (np.array([-50.0, 0.0, -50.0]), 0.0)  # off the panel: nothing drawn over the nodes
        base = panel.draw([], [], agent)
        img = panel.draw([(np.asarray(e.reference_path), GREEN, True)], [], agent)
        ys, xs = np.nonzero(np.any(img != base, axis=2))
        nodes = np.array([panel.px(p[0], p[2]) for p in e.reference_path], float)
        far = _segment_distance(np.stack([xs, ys], 1).astype(float), nodes)
        # 2 px line plus anti-aliasing, 3 px node dots: nothing farther than 4.5 px from the polyline.
        assert far.max() <= 4.5, f"episode {e.episode_id}: a path pixel {far.max():.1f} px from its nodes' polyline"
        for q in nodes.astype(int):
            assert tuple(img[q[1], q[0]]) == GREEN, f"episode {e.episode_id}: node {q} not marked"


def test_the_goal_ring_stays_inside_the_house_and_has_its_own_colour(houses):
    scene = houses[0]
    near_wall = np.array([0.4, 0.0, scene.depth / 2])  # a 3 m ring reaches 2.6 m past the outer wall
    base = topdown_map(scene, 20.0)
    img = topdown_map(scene, 20.0, points=[(near_wall, GOAL_RING, 3.0)])
    inside = np.zeros(base.shape[:2], bool)
    x0, z0 = round(0.3 * 20), round(0.3 * 20)
    x1, z1 = round((scene.width + 0.3) * 20), round((scene.depth + 0.3) * 20)
    inside[z0:z1, x0:x1] = True
    changed = np.any(img != base, axis=2)
    assert changed[inside].sum() > 100, "the ring is drawn inside the house"
    assert not changed[~inside].any(), f"{int(changed[~inside].sum())} ring pixels outside the house"
    assert GOAL_RING != GREEN


def test_a_building_map_shows_one_floor_and_views_write_every_floor(tmp_path):
    """tinav.views --floors 3 writes a map per floor; each floor's map differs, and the agent's floor is the default."""
    from tinav.report.views import Args, main
    from tinav.scene import generate_building

    paths = main(Args(out=tmp_path / "v", seed=3, views=5, size=48, images_only=True, floors=3, threads=1))
    assert [p.name for p in paths if p.name.startswith("map")] == ["map_floor_0.png", "map_floor_1.png", "map_floor_2.png"]
    scene = generate_building(5, floors=3, min_rooms=6, max_rooms=10, room_area=(16.0, 24.0))
    maps = [topdown_map(scene, 20, level=k) for k in range(3)]
    assert not np.array_equal(maps[0], maps[1]) and not np.array_equal(maps[1], maps[2])
    up = np.array(scene.levels[2].y)
    st = next(s for s in scene.stairs if s.upper == 2)
    on_top = topdown_map(scene, 20, agent=(np.array([st.path[-1][0], float(up), st.path[-1][2]]), 0.0))
    assert np.array_equal(on_top[40:], topdown_map(scene, 20, agent=(np.array(st.path[-1]), 0.0), level=2)[40:])
