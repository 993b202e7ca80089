import gzip
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from tinav.scene import (
    AGENT_RADIUS,
    CATEGORY_NAMES,
    NUM_CATEGORIES,
    ROOM_TYPES,
    Scene,
    SceneFormatError,
    check_invariants,
    generate_scene,
)
from tinav.scene.categories import CATEGORIES, COLORS, category, look_alikes
from tinav.scene.generate import DOOR_CLEARANCE
from tinav.scene.geometry import boxes_overlap


@pytest.fixture(scope="module")
def house():
    return generate_scene(11)


# --- vocabulary -------------------------------------------------------------------------------
def test_vocabulary_has_about_100_distinct_words():
    assert NUM_CATEGORIES == 100
    assert len(set(CATEGORY_NAMES)) == NUM_CATEGORIES
    for cat in CATEGORIES:
        assert set(cat.colors) <= set(COLORS), cat.name
        assert set(cat.rooms) <= set(ROOM_TYPES), cat.name


def test_look_alikes_share_a_group():
    assert "armchair" in look_alikes("sofa")
    assert "desk" in look_alikes("table")
    assert look_alikes("toilet") == ()


# --- determinism and structure ----------------------------------------------------------------
def test_same_seed_same_house():
    assert generate_scene(5) == generate_scene(5)
    assert generate_scene(5) != generate_scene(6)


def test_rooms_have_real_types_and_rule_based_furniture(house):
    types = {r.type for r in house.rooms}
    assert types <= set(ROOM_TYPES)
    for obj in house.objects:
        room_type = house.rooms[obj.room].type
        if obj.category != "door":
            assert category(obj.category).rooms.get(room_type, 0) > 0, (obj.category, room_type)
    beds = [o for o in house.objects if o.category == "bed"]
    assert all(house.rooms[o.room].type == "bedroom" for o in beds)


def test_boxes_stand_or_hang_at_any_height():
    heights = {"floor": 0, "raised": 0}
    for seed in range(6):
        for obj in generate_scene(seed).objects:
            heights["floor" if obj.box.y0 == 0 else "raised"] += 1
    assert heights["floor"] > 0 and heights["raised"] > 0


def test_objects_expose_id_category_box_room(house):
    ids = [o.instance_id for o in house.objects]
    assert ids == list(range(1, len(ids) + 1))
    o = house.objects[0]
    assert o.category in CATEGORY_NAMES and 0 <= o.room < len(house.rooms)
    assert o.box.y1 > o.box.y0


def test_sample_navigable_fits_the_agent(house):
    rng = np.random.default_rng(0)
    obstacles = house.obstacles()
    for _ in range(50):
        p = house.sample_navigable(rng)
        assert p.shape == (3,) and p[1] == 0.0
        # Independent check against the boxes themselves, not the grid.
        d = min(float(b.distance(p[0], p[2])) for b in obstacles)
        assert d >= AGENT_RADIUS, d
        assert house.room_at(p[0], p[2]) >= 0


def test_sample_navigable_is_deterministic(house):
    a = [house.sample_navigable(np.random.default_rng(3)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])


# --- invariants ---------------------------------------------------------------------------------
def _check_independently(scene: Scene, max_rooms: int = 9) -> None:
    """Re-derive the invariants without the generator's own checker."""
    assert 3 <= len(scene.rooms) <= max_rooms
    # Every room is reachable through doorways.
    adj = {r.index: set() for r in scene.rooms}
    for d in scene.doorways:
        a, b = d.rooms
        adj[a].add(b)
        adj[b].add(a)
    seen, todo = {0}, [0]
    while todo:
        for nb in adj[todo.pop()] - seen:
            seen.add(nb)
            todo.append(nb)
    assert len(seen) == len(scene.rooms)
    # No wall crosses a doorway's opening below its lintel.
    for d in scene.doorways:
        probe_half = d.width / 2 - 0.01
        for w in scene.walls:
            if w.y0 <= 0.0:
                along = np.linspace(-probe_half, probe_half, 9)
                xs = d.center[0] + (along if d.axis == "x" else 0.0)
                zs = d.center[1] + (0.0 if d.axis == "x" else along)
                assert not np.any(w.contains(xs, zs)), "a wall blocks a doorway"
        clear = d.clearance(DOOR_CLEARANCE)
        for o in scene.objects:
            if o.category in ("door", "rug", "mat"):
                continue
            for p in o.parts:
                assert not (p.is_obstacle() and boxes_overlap(p, clear)), f"{o.category} blocks a doorway"
    # All free space near doorways is one connected component.
    grid = scene.navigability()
    labels, _ = ndimage.label(grid.free)
    comps = set()
    for d in scene.doorways:
        for s in (-0.45, 0.45):
            x = d.center[0] + (0.0 if d.axis == "x" else s)
            z = d.center[1] + (s if d.axis == "x" else 0.0)
            i, j = grid.cell_of(x, z)
            comps.add(int(labels[i, j]))
    assert len(comps) == 1 and 0 not in comps


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(min_value=0, max_value=2**31 - 1))
def test_generated_houses_keep_invariants(seed):
    scene = generate_scene(seed)
    check_invariants(scene)
    _check_independently(scene)


@pytest.mark.slow
def test_hundred_seeds_keep_invariants():
    for seed in range(100):
        scene = generate_scene(seed)
        _check_independently(scene)


def _building(seed: int):
    from tinav.data.trajectories import BUILDING_OPTIONS

    return generate_scene(seed, **BUILDING_OPTIONS)


def test_v2_buildings_keep_invariants_and_repeat_room_types():
    for seed in (0, 1):
        scene = _building(seed)
        check_invariants(scene)
        _check_independently(scene, max_rooms=34)
        types = [r.type for r in scene.rooms]
        assert len(types) >= 16 and types.count("hallway") >= 1
        assert types.count("bedroom") >= 2 and types.count("bathroom") >= 2
        # Look-alike rooms differ in colour: two bedrooms never share wall and floor colours.
        beds = [r for r in scene.rooms if r.type == "bedroom"]
        assert len({(r.wall, r.floor) for r in beds}) == len(beds)


@pytest.mark.slow
def test_hundred_v2_buildings_keep_invariants():
    areas = []
    for seed in range(100):
        scene = _building(seed)
        _check_independently(scene, max_rooms=34)
        areas.append(scene.navigability().free.sum() * 0.05**2)
        types = [r.type for r in scene.rooms]
        assert types.count("bedroom") + types.count("bathroom") >= 3
    assert np.mean(areas) >= 150, np.mean(areas)


def test_v1_houses_are_unchanged_by_the_v2_generator():
    # The default (v1) houses draw the same numbers as before the building layout existed.
    import hashlib

    d = generate_scene(7).to_dict()
    assert hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:10] == "7cb9c8b3b4"


@settings(max_examples=6, deadline=None)
@given(st.integers(3, 9), st.integers(0, 10_000))
@example(7, 454)  # a wall exactly as long as its widest door: the door's centre range rounded to below zero
def test_room_count_option(n, seed):
    scene = generate_scene(seed, min_rooms=n, max_rooms=n)
    assert len(scene.rooms) == n


def test_bad_options_are_refused():
    with pytest.raises(TypeError, match="unknown option"):
        generate_scene(0, rooms=4)
    with pytest.raises(ValueError, match="rooms"):
        generate_scene(0, min_rooms=2)
    with pytest.raises(ValueError, match="seed"):
        generate_scene(-1)


# --- files ----------------------------------------------------------------------------------
def test_save_load_round_trip(tmp_path, house):
    path = tmp_path / "h.scene.json.gz"
    house.save(path)
    again = Scene.load(path)
    assert again == house
    assert again.objects[3].box == house.objects[3].box
    assert not list(tmp_path.glob(".*tmp"))


def _write(path, data):
    with gzip.open(path, "wt") as f:
        json.dump(data, f)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(version=0), "version"),
        (lambda d: d.update(format="mesh"), "format"),
        (lambda d: d.pop("rooms"), "rooms"),
        (lambda d: d["objects"][2].update(category="spaceship"), "objects[2].category"),
        (lambda d: d["objects"][1].update(box=[1, 2, 3]), "objects[1].box"),
        (lambda d: d["walls"][0].__setitem__(7, 99), "walls[0][7]"),
        (lambda d: d["rooms"][0].update(wall=[300, 0, 0]), "rooms[0].wall"),
        (lambda d: d.update(width="wide"), "width"),
    ],
)
def test_malformed_file_names_file_and_field(tmp_path, house, mutate, field):
    data = house.to_dict()
    mutate(data)
    path = tmp_path / "bad.scene.json.gz"
    _write(path, data)
    with pytest.raises(SceneFormatError) as err:
        Scene.load(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg and field in msg, msg


def test_not_a_scene_file(tmp_path):
    path = tmp_path / "junk.gz"
    path.write_bytes(b"not gzip at all")
    with pytest.raises(SceneFormatError, match="junk.gz"):
        Scene.load(path)
    with pytest.raises(SceneFormatError, match="no such scene file"):
        Scene.load(tmp_path / "missing.gz")


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_export_mesh_in_metres_y_up(tmp_path, house, suffix):
    import trimesh

    path = tmp_path / f"house{suffix}"
    house.export_mesh(path)
    mesh = trimesh.load(path, force="mesh")
    lo, hi = mesh.bounds
    assert hi[1] == pytest.approx(house.ceiling_height, abs=1e-3)  # y up, in metres
    assert lo[1] == pytest.approx(-0.02, abs=1e-3)
    assert lo[0] >= -0.1 and hi[0] == pytest.approx(house.width, abs=0.1)
    assert hi[2] == pytest.approx(house.depth, abs=0.1)
    assert len(mesh.faces) >= 12 * len(house.walls)


def test_box_geometry_helpers():
    from tinav.scene import Box

    b = Box(1.0, 2.0, 0.5, 0.25, math.pi / 2, 0.0, 1.0)
    # Rotated by 90 degrees: the long side now runs along z.
    x0, z0, x1, z1 = b.aabb()
    assert (x1 - x0, z1 - z0) == pytest.approx((0.5, 1.0))
    assert b.contains(np.array([1.0]), np.array([2.45]))[0]
    assert not b.contains(np.array([1.45]), np.array([2.0]))[0]
    assert float(b.distance(1.0, 3.0)) == pytest.approx(0.5)
