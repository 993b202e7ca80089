"""The renderer on buildings of several floors, against the plain-numpy reference (tests/kernels/reference_render.py).

The reference knows nothing of the kernel's storeys, global slab boxes or opening-aware early exit: it intersects every
ray with the ground plane, the top ceiling and every box (walls, object parts, steps, railings and the slab pieces
around each opening), and shades a slab's top as the floor above and its underside as the ceiling below, by the room
of that floor under the hit point. Views are taken from every floor, and from the foot, the middle and the top of
every staircase, looking every way; the thresholds are test_render's.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from reference_render import render_reference
from test_render import check_agreement, compare

from tinav.render import Renderer
from tinav.scene.building import generate_building, level_grid

OPTIONS = {"min_rooms": 6, "max_rooms": 10, "room_area": (16.0, 24.0)}
SEEDS = (0, 1, 2, 3)  # 3 is drawn with three floors


@cache
def views(seed: int, per_floor: int = 2):
    scene = generate_building(seed, floors=3 if seed == 3 else None, **OPTIONS)
    rng = np.random.default_rng(seed)
    pos, where = [], []
    for k, lv in enumerate(scene.levels):
        grid = level_grid(scene, k)
        for _ in range(per_floor):
            i, j = grid.free_cells[rng.integers(len(grid.free_cells))]
            x, z = grid.cell_center(i, j)
            pos.append([x, lv.y, z])
            where.append(f"floor {k}")
    for s, st in enumerate(scene.stairs):
        for q, name in ((1, "foot"), (len(st.path) // 2, "middle"), (len(st.path) - 2, "top")):
            pos.append(list(st.path[q]))
            where.append(f"stairs {s} {name}")
    head = rng.uniform(-math.pi, math.pi, len(pos))
    return scene, np.array(pos), head, where


@pytest.mark.parametrize("seed", SEEDS)
def test_building_matches_reference_from_floors_and_stairs(seed):
    w, h = 64, 48
    scene, pos, head, where = views(seed)
    out = Renderer(w, h).render(scene, pos, head)
    for k in range(len(pos)):
        ref = render_reference(scene, pos[k], head[k], w, h)
        stats = compare(scene, out["rgb"][k], out["depth"][k], out["semantic"][k], ref)
        check_agreement(stats, f"building {seed} view {k} ({where[k]}) pos={pos[k].round(3).tolist()} heading={head[k]:.4f}")


def test_views_see_other_floors_through_the_opening():
    """From the top of a flight the camera sees down the stairwell, and from its foot up through the opening: the
    kernel shows surfaces more than a metre below the top step, and the ceiling of the floor above the foot."""
    scene, pos, head, where = views(0)
    st = scene.stairs[0]
    r = Renderer(48, 36)
    headings = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    top, foot = np.array(st.path[-2]), np.array(st.path[1])
    down = [render_reference(scene, top, a, 48, 36)["point"][..., 1] for a in headings]
    assert any((y < top[1] - 1.0).any() for y in down)
    out = r.render(scene, np.repeat(foot[None], 8, 0), headings)
    cam = foot[1] + 1.25
    ups = [render_reference(scene, foot, a, 48, 36) for a in headings]
    high = scene.levels[st.upper].y + 1.0
    seen_above = [(u["point"][..., 1] > high) & (np.abs(out["depth"][k] - u["depth"]) < 1e-3) for k, u in enumerate(ups)]
    assert cam < scene.levels[st.lower].top and any(s.any() for s in seen_above)


def test_naive_kernel_refuses_a_building():
    from tinav.errors import InputError

    scene, pos, head, _ = views(1)
    with pytest.raises(InputError, match="one floor"):
        Renderer(16, 16).render_naive(scene, pos[:1], head[:1])


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_building_matches_reference_full_size(seed):
    w, h = 96, 72
    scene, pos, head, where = views(seed, per_floor=4)
    out = Renderer(w, h).render(scene, pos, head)
    for k in range(len(pos)):
        ref = render_reference(scene, pos[k], head[k], w, h)
        stats = compare(scene, out["rgb"][k], out["depth"][k], out["semantic"][k], ref)
        check_agreement(stats, f"building {seed} view {k} ({where[k]})")
