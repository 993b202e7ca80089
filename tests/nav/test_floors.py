"""Geodesics, routes and the route follower in buildings of several floors (tinav.nav.floors).

The distances are checked against what they must be, not against themselves: a route's own length in 3D equals the
distance it realises; a distance is symmetric; it is never below the straight line, and between floors never below
the walking line of the stairs it must take; on the goal's floor, when no staircase can shorten the way, it is the
floor's own geodesic. The follower is played out in the simulator.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from tinav.actions import MOVE_FORWARD, STOP, TURN_LEFT
from tinav.nav import building_field, distance_field, goal_field
from tinav.nav.floors import RouteFollower, locate, stair_length
from tinav.scene import generate_scene
from tinav.scene.building import generate_building, level_grid
from tinav.sim import Mover

OPTIONS = {"min_rooms": 6, "max_rooms": 10, "room_area": (16.0, 24.0)}


@cache
def building(seed: int, floors: int | None = None):
    return generate_building(seed, floors=floors, **OPTIONS)


def _points(scene, rng, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        k = int(rng.integers(len(scene.levels)))
        grid = level_grid(scene, k)
        i, j = grid.free_cells[rng.integers(len(grid.free_cells))]
        x, z = grid.cell_center(i, j)
        out.append(np.array([x, scene.levels[k].y, z]))
    return out


def _length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


@pytest.mark.parametrize("seed, floors", [(5, 3), (1, 2)])
def test_distances_routes_and_symmetry(seed, floors):
    scene = building(seed, floors)
    rng = np.random.default_rng(seed)
    pts = _points(scene, rng, 8)
    shortest_stairs = min(stair_length(st.path)[-1] for st in scene.stairs)
    for a, b in zip(pts[::2], pts[1::2], strict=True):
        f = building_field(scene, b)
        d = f.distance(a)
        assert np.isfinite(d)
        route = f.route(a)
        assert route.shape[1] == 3 and np.allclose(route[-1][[0, 2]], b[[0, 2]], atol=1e-6) and abs(route[-1][1] - b[1]) < 1e-6
        assert abs(_length(np.vstack([a, route])) - d) < 1e-6 * max(d, 1.0)
        assert abs(building_field(scene, a).distance(b) - d) < 0.03 * d + 0.05  # the lattice errs a little each way
        assert d >= np.linalg.norm(a - b) - 1e-9
        if locate(scene, a)[1] != locate(scene, b)[1]:
            assert d >= shortest_stairs
            assert (np.abs(np.diff(route[:, 1])) > 0).any()  # the route climbs or descends


def test_same_floor_without_a_second_staircase_is_the_floor_geodesic():
    scene = next(building(k, 2) for k in range(20) if len(building(k, 2).stairs) == 1)
    rng = np.random.default_rng(3)
    grid = level_grid(scene, 0)
    from tinav.nav.geodesic import DistanceField

    compared = 0
    while compared < 3:
        a, b = (np.array([*grid.cell_center(*grid.free_cells[rng.integers(len(grid.free_cells))])]) for _ in range(2))
        a, b = np.array([a[0], 0.0, a[1]]), np.array([b[0], 0.0, b[1]])
        floor = DistanceField(grid, b).distance(a)
        if np.isfinite(floor):  # (a free cell may lie in a pocket no doorway reaches)
            assert abs(building_field(scene, b).distance(a) - floor) < 1e-9
            compared += 1


def test_a_point_on_the_stairs_and_off_everything():
    scene = building(5, 3)
    st = scene.stairs[0]
    mid = np.array(st.path[len(st.path) // 2])
    assert locate(scene, mid) == ("stairs", 0)
    goal_up = np.array(st.path[-1])
    f = building_field(scene, goal_up)
    along = stair_length(st.path)
    k = len(st.path) // 2
    assert abs(f.distance(mid) - (along[-1] - along[k])) < 0.05
    assert np.isinf(f.distance(np.array([1.0, 1.0, 1.0])))  # between floors, not on a stair
    with pytest.raises(ValueError, match="not on a floor"):
        building_field(scene, mid)


def test_goal_field_dispatches():
    house = generate_scene(0)
    p = house.sample_navigable(np.random.default_rng(0))
    assert goal_field(house, p) is distance_field(house, p)
    b = building(1, 2)
    q = _points(b, np.random.default_rng(1), 1)[0]
    assert goal_field(b, q) is building_field(b, q)


def _play(scene, follower, start, heading, goal, mover, max_steps=900):
    pos, head = start[None].copy(), np.array([heading])
    for step in range(max_steps):
        act = follower.get_next_action(pos[0], head[0], goal)
        if act == STOP:
            return pos[0], step
        if act == MOVE_FORWARD:
            pos, _ = mover.forward([scene], pos, head)
        else:
            head = mover.turn(head, np.array([1.0 if act == TURN_LEFT else -1.0]))
    return pos[0], max_steps


@pytest.mark.parametrize("seed, floors, episodes", [(5, 3, 6), (2, 2, 6)])
def test_route_follower_reaches_goals_on_other_floors(seed, floors, episodes):
    scene = building(seed, floors)
    rng = np.random.default_rng(seed + 10)
    mover = Mover(threads=1)
    reached = 0
    for _ in range(episodes):
        a, b = _points(scene, rng, 2)
        if locate(scene, a)[1] == locate(scene, b)[1]:
            b = np.array(scene.stairs[0].path[-1] if locate(scene, a)[1] == scene.stairs[0].lower else scene.stairs[0].path[0])
        follower = RouteFollower(scene)
        end, _ = _play(scene, follower, a, float(rng.uniform(-3, 3)), b, mover)
        reached += building_field(scene, b).distance(end) < 0.5
    assert reached == episodes
