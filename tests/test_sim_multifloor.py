"""Movement in buildings of several floors: the feet follow the walkable surface, the stairs are the only way between floors.

A random walk of many agents over several buildings checks after every action that no agent is inside an obstacle,
below a floor, in a slab or above its ceiling, that its feet are on a surface (the ground, a slab's top, a tread), and
that its height changes only on the stairs, by at most the climb limit per part of a move. Some agents start at the
foot or the top of a staircase, facing it, so that the walk crosses stairs. A scripted walk along each staircase's
walking line climbs it and comes down again without a collision.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from tinav.scene import AGENT_HEIGHT
from tinav.scene.building import generate_building, level_grid, surface_height
from tinav.scene.levels import MAX_CLIMB
from tinav.sim import CLIMB_PARTS, Mover

OPTIONS = {"min_rooms": 6, "max_rooms": 10, "room_area": (16.0, 24.0)}
SENSOR = 1.25


@cache
def building(seed: int):
    return generate_building(seed, floors=3 if seed % 3 == 2 else None, **OPTIONS)


def _heading_to(p, q) -> float:
    return math.atan2(-(q[0] - p[0]), -(q[2] - p[2]))


def _on_steps(scene, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    on = np.zeros(len(x), dtype=bool)
    for st in scene.stairs:
        for b in st.steps:
            x0, z0, x1, z1 = b.aabb()
            on |= (x0 - 1e-6 <= x) & (x <= x1 + 1e-6) & (z0 - 1e-6 <= z) & (z <= z1 + 1e-6)
    return on


def _starts(scene, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Half the agents on random free floor cells of random floors, half at a staircase's foot or top, facing it."""
    pos, head = [], []
    for k in range(n):
        if k % 2 and scene.stairs:
            st = scene.stairs[rng.integers(len(scene.stairs))]
            path = st.path if rng.random() < 0.5 else st.path[::-1]
            pos.append(path[0])
            head.append(_heading_to(path[0], path[1]))
        else:
            level = int(rng.integers(len(scene.levels)))
            grid = level_grid(scene, level)
            i, j = grid.free_cells[rng.integers(len(grid.free_cells))]
            x, z = grid.cell_center(i, j)
            pos.append((x, scene.levels[level].y, z))
            head.append(rng.uniform(-math.pi, math.pi))
    return np.array(pos, dtype=np.float64), np.array(head)


def random_walk(seeds, agents: int, actions: int, rng_seed: int = 0) -> dict[str, int]:
    """Walk ``agents`` agents per building for ``actions`` actions each (forward twice as often as a turn)."""
    mover = Mover(threads=1)
    rng = np.random.default_rng(rng_seed)
    counts = {"actions": 0, "on_stairs": 0, "floor_changes": 0}
    for seed in seeds:
        scene = building(seed)
        floors = np.array([lv.y for lv in scene.levels])
        slabs = scene.slabs()
        pos, head = _starts(scene, agents, rng)
        slots = np.array([mover.collider.slot(scene)] * agents, dtype=np.int32)
        level = np.searchsorted(floors, pos[:, 1] + 1e-6) - 1
        for _ in range(actions):
            act = rng.integers(4, size=agents)  # 0, 1: forward; 2: left; 3: right
            fwd = act < 2
            new, _ = mover.forward([scene] * agents, pos, head, distance=np.where(fwd, 0.25, 0.0))
            head = mover.turn(head, np.where(act == 2, 1.0, np.where(act == 3, -1.0, 0.0)))
            x, y, z = new[:, 0], new[:, 1], new[:, 2]
            where = f"building {seed}"
            assert mover.collider.is_free(slots, new[:, [0, 2]], heights=y).all(), f"{where}: an agent inside an obstacle"
            assert np.allclose(surface_height(scene, x, z, y), y), f"{where}: feet not on a surface"
            assert (y >= -1e-9).all() and (y + SENSOR < scene.height).all(), f"{where}: below the ground or above the roof"
            for b, _ in slabs:  # no camera, no body in a slab
                inside = b.contains(x, z, margin=-1e-6)
                assert not (inside & (y < b.y1 - 1e-6) & (y + AGENT_HEIGHT > b.y0)).any(), f"{where}: an agent in a slab"
            off_floor = np.abs(y[:, None] - floors[None]).min(1) > 1e-6
            steps = _on_steps(scene, x, z)
            assert not (off_floor & ~steps).any(), f"{where}: off every floor but not on the stairs"
            dy = np.abs(y - pos[:, 1])
            assert (dy <= CLIMB_PARTS * MAX_CLIMB + 1e-6).all(), f"{where}: a move changed height by more than the climb limit"
            changed = dy > 1e-9
            assert not (changed & ~(steps | _on_steps(scene, pos[:, 0], pos[:, 2]))).any(), f"{where}: height changed off the stairs"
            new_level = np.searchsorted(floors, y + 1e-6) - 1
            counts["floor_changes"] += int((new_level != level).sum())
            counts["on_stairs"] += int(steps.sum())
            counts["actions"] += agents
            pos, level = new, new_level
    return counts


def test_random_walk_small():
    counts = random_walk([0, 2], agents=16, actions=60)
    assert counts["actions"] == 2 * 16 * 60
    assert counts["on_stairs"] > 0 and counts["floor_changes"] > 0  # the walk used the stairs


@pytest.mark.slow
def test_random_walk_100k_actions_over_10_buildings():
    counts = random_walk(range(10), agents=50, actions=200)
    assert counts["actions"] == 100_000
    assert counts["on_stairs"] > 0 and counts["floor_changes"] > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walk_up_and_down_every_staircase(seed):
    scene = building(seed)
    mover = Mover(threads=1)
    for st in scene.stairs:
        for path in (list(st.path), list(st.path)[::-1]):
            pos, head = np.array([path[0]], dtype=np.float64), np.array([_heading_to(path[0], path[1])])
            k, hits = 1, 0
            for _ in range(300):
                if k == len(path):
                    break
                gap = math.hypot(path[k][0] - pos[0, 0], path[k][2] - pos[0, 2])
                if gap < 0.2:
                    k += 1
                    continue
                head = np.array([_heading_to(pos[0], path[k])])
                pos, c = mover.forward([scene], pos, head, distance=min(0.25, gap))
                hits += int(c[0])
            assert k == len(path) and hits == 0
            assert abs(pos[0, 1] - path[-1][1]) < 1e-6  # on the other floor


def test_a_house_of_one_floor_moves_as_before():
    """The mover's single-floor path is unchanged: its feet stay at 0 and no part-wise sweep runs."""
    from tinav.scene import generate_scene

    scene = generate_scene(0)
    mover = Mover(threads=1)
    rng = np.random.default_rng(0)
    pos = np.array([scene.sample_navigable(rng) for _ in range(8)])
    new, _ = mover.forward([scene] * 8, pos, rng.uniform(-3, 3, 8))
    assert (new[:, 1] == 0.0).all()
