"""Buildings of several floors (tinav.scene.building): what generation promises, the file format, and the checks that catch a bad one."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from tinav.scene import Scene, SceneFormatError, SceneInvariantError, generate_scene
from tinav.scene.box import Box
from tinav.scene.building import check_building, generate_building, level_grid
from tinav.scene.levels import HEADROOM, RISE, SLAB, TREAD, rect_minus

OPTIONS = {"min_rooms": 6, "max_rooms": 10, "room_area": (16.0, 24.0)}


@cache
def building(seed: int, floors: int | None = None) -> Scene:
    return generate_building(seed, floors=floors, **OPTIONS)


def test_same_seed_same_building_and_floors_as_asked():
    a, b = building(3), generate_building(3, **OPTIONS)
    assert a.to_dict() == b.to_dict()
    assert len(building(5, 3).levels) == 3
    assert len(building(6, 2).levels) == 2
    assert a.to_dict() != building(4).to_dict()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stairs_geometry(seed):
    s = building(seed)
    assert s.multifloor and s.stairs
    for st in s.stairs:
        tops = [b.y1 for b in st.steps] + [s.levels[st.upper].y]
        rises = np.diff([s.levels[st.lower].y, *tops])
        assert np.allclose(rises, rises[0]) and RISE[0] <= rises[0] <= RISE[1]
        treads = [b for k, b in enumerate(st.steps) if k != st.landing]
        assert all(abs(min(2 * b.hx, 2 * b.hz) - TREAD) < 1e-6 for b in treads)
        # the walking line climbs from one floor to the other, never down
        ys = [p[1] for p in st.path]
        assert ys[0] == s.levels[st.lower].y and abs(ys[-1] - s.levels[st.upper].y) < 1e-6
        assert all(b >= a for a, b in zip(ys, ys[1:], strict=False))
    for a, b in zip(s.levels, s.levels[1:], strict=False):
        assert abs(b.y - a.top - SLAB) < 1e-6


def test_each_floor_is_a_plan_and_stairs_reach_both_floors():
    s = building(5, 3)
    for k in range(3):
        grid = level_grid(s, k)
        assert grid.free.any()
        assert {r.level for r in s.rooms} == {0, 1, 2}
    check_building(s)  # reachable from both floors, headroom, guards: raises otherwise


def test_file_round_trip(tmp_path):
    s = building(1)
    s.save(tmp_path / "b.json.gz")
    t = Scene.load(tmp_path / "b.json.gz")
    assert t == s and t.levels == s.levels and t.stairs == s.stairs
    assert t.slabs() == s.slabs()


def test_a_house_of_one_floor_writes_what_it_wrote():
    d = generate_scene(0).to_dict()
    assert "levels" not in d and "stairs" not in d
    assert all("level" not in r for r in d["rooms"])
    assert not generate_scene(0).multifloor


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["levels"].__setitem__(1, [1.0, 2.8]), "levels[1]"),
        (lambda d: d["rooms"][0].__setitem__("level", 7), "rooms[0].level"),
        (lambda d: d["stairs"][0].__setitem__("upper", 2), "stairs[0].upper"),
        (lambda d: d["stairs"][0].__setitem__("kind", "spiral"), "stairs[0].kind"),
        (lambda d: d["stairs"][0].__setitem__("opening", [1, 1, 0, 2]), "stairs[0].opening"),
        (lambda d: d["stairs"][0]["steps"].__setitem__(0, [0, 0, 1]), "stairs[0].steps[0]"),
    ],
)
def test_bad_building_file_names_the_field(edit, field):
    d = building(1).to_dict()
    edit(d)
    with pytest.raises(SceneFormatError, match=field.replace("[", r"\[").replace("]", r"\]")):
        Scene.from_dict(d, source="b.json.gz")


def _with_stairs(s: Scene, **changes) -> Scene:
    st = dataclasses.replace(s.stairs[0], **changes)
    return dataclasses.replace(s, stairs=[st, *s.stairs[1:]], _cache={})


def test_check_catches_an_unguarded_opening():
    s = building(2)
    guards = s.stairs[0].railings[-2:]  # the opening's edge railings
    with pytest.raises(SceneInvariantError, match="unguarded"):
        check_building(_with_stairs(s, railings=tuple(r for r in s.stairs[0].railings if r not in guards)))


def test_check_catches_low_headroom_and_unequal_risers():
    s = building(2)
    step = s.stairs[0].steps[3]
    beam = Box(step.cx, step.cz, 0.05, 0.05, 0.0, step.y1 + HEADROOM - 0.3, step.y1 + HEADROOM)  # over this step only
    low = dataclasses.replace(s, objects=s.objects, walls=[*s.walls, beam], wall_rooms=[*s.wall_rooms, 0], _cache={})
    with pytest.raises(SceneInvariantError, match="headroom over step 3"):
        check_building(low)
    steps = list(s.stairs[0].steps)
    steps[2] = dataclasses.replace(steps[2], y1=steps[2].y1 + 0.05)
    with pytest.raises(SceneInvariantError, match="unequal risers"):
        check_building(_with_stairs(s, steps=tuple(steps)))


def test_check_catches_stairs_cut_off_from_a_floor():
    s = building(2)
    st = s.stairs[0]
    x, _, z = st.path[-1]
    wall = Box(x, z, 1.5, 1.5, 0.0, s.levels[st.upper].y, s.levels[st.upper].top)  # a block over the arrival
    bad = dataclasses.replace(s, walls=[*s.walls, wall], wall_rooms=[*s.wall_rooms, 0], _cache={})
    with pytest.raises(SceneInvariantError, match=f"floor {st.upper}"):
        check_building(bad)


def test_rect_minus():
    pieces = rect_minus((0, 0, 10, 6), [(2, 1, 4, 5)])
    area = sum((p[2] - p[0]) * (p[3] - p[1]) for p in pieces)
    assert abs(area - (60 - 8)) < 1e-9
    for x, z in [(3, 3), (2.5, 1.5)]:
        assert not any(p[0] < x < p[2] and p[1] < z < p[3] for p in pieces)
    assert rect_minus((0, 0, 1, 1), []) == [(0, 0, 1, 1)]
