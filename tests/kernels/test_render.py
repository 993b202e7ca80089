"""Tests of tinav.render.Renderer against the plain-numpy reference in tests/reference_render.py.

The reference casts one float64 ray per pixel against every box and the floor/ceiling planes;
the kernel is a float32 2.5D column raycaster with a grid walk. They implement the same spec
(see reference_render's docstring), so they must agree pixel for pixel up to float32 rounding,
with one documented exception that the comparisons allow for: coplanar faces of different ids
(a door's head jamb under the wall lintel, both at the doorway height) tie; the spec leaves the
winner open, so either id is accepted there. Floor colours follow the room rectangles exactly
(the last test pins a boundary off any grid).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from reference_render import KIND_BOX, KIND_CEILING, KIND_FLOOR, render_reference

from tinav.render import Renderer
from tinav.scene import Box, Room, Scene, SceneObject, generate_scene

W, H = 96, 72  # non-square on purpose
SEEDS = (0, 1, 2, 3, 4)
POSES_PER_HOUSE = 5

# Agreement thresholds, set at what is measured. Measured on the 25 poses below: depth within 1e-3 m on 100 % of the
# pixels (max error 1.5e-5 m), semantic with ties 100 %, raw semantic >= 99.9 % (ties up to 0.81 % of a view), RGB MAD
# 0.0 per channel, RGB within 1 level on 100 % of the pixels checked. One wrong row along a box's edge is ~0.3 % of a
# view: a side face whose top row is rounded instead of taking its ceiling fails the depth and semantic checks.
DEPTH_TOL = 1e-3  # m
MIN_DEPTH_OK = 0.999
MIN_SEM_OK = 0.999
MIN_SEM_RAW = 0.99  # without accepting the coplanar-tie id
MAX_RGB_MAD = 0.2  # per channel, on agreeing pixels; a wrong normal or shading term gives >> 1
MIN_RGB_EXACT = 0.999  # fraction of agreeing pixels within 1 level on every channel
BOUNDARY_BAND = 0.0  # floor colours follow room rectangles exactly: no pixel is left out


# ---------------------------------------------------------------------------------------------
# Shared data: houses, poses, references (cached: the reference is the slow part)
# ---------------------------------------------------------------------------------------------
@cache
def house(seed: int):
    scene = generate_scene(seed)
    rng = np.random.default_rng(seed)
    pos = np.array([scene.sample_navigable(rng) for _ in range(POSES_PER_HOUSE)])
    head = rng.uniform(-math.pi, math.pi, POSES_PER_HOUSE)
    return scene, pos, head


@cache
def reference(seed: int, k: int, width: int = W, height: int = H, hfov: float = 90.0, max_depth: float = 10.0):
    scene, pos, head = house(seed)
    return render_reference(scene, pos[k], head[k], width, height, hfov, 1.25, max_depth)


@pytest.fixture(scope="module")
def renderer():
    return Renderer(width=W, height=H)


@pytest.fixture(scope="module")
def rendered(renderer):
    """Kernel output per house, all poses of a house in one call."""
    out = {}
    for seed in SEEDS:
        scene, pos, head = house(seed)
        out[seed] = {k: v.copy() for k, v in renderer.render(scene, pos, head).items()}
    return out


def boundary_distance(scene, point: np.ndarray) -> np.ndarray:
    """Distance in x/z from hit points to the nearest room-rectangle edge line."""
    xs = np.array(sorted({v for r in scene.rooms for v in (r.rect[0], r.rect[2])}))
    zs = np.array(sorted({v for r in scene.rooms for v in (r.rect[1], r.rect[3])}))
    dx = np.abs(point[..., 0, None] - xs).min(-1)
    dz = np.abs(point[..., 2, None] - zs).min(-1)
    return np.minimum(dx, dz)


def compare(scene, rgb, depth, sem, ref) -> dict[str, float]:
    """Agreement statistics of one kernel view against its reference."""
    rd = ref["depth"]
    depth_ok = np.abs(depth.astype(np.float64) - rd) <= DEPTH_TOL
    sem_raw = sem == ref["semantic"]
    tie = ref["semantic_alt"] >= 0
    sem_ok = sem_raw | (tie & (sem == ref["semantic_alt"]))
    agree = sem_raw & ~tie & depth_ok
    diff = np.abs(rgb.astype(np.int64) - ref["rgb"].astype(np.int64))
    if agree.any():
        mad = diff[agree].mean(axis=0)
        exact_mask = agree & ((ref["kind"] == KIND_BOX) | (boundary_distance(scene, ref["point"]) > BOUNDARY_BAND))
        exact = float((diff.max(-1)[exact_mask] <= 1).mean()) if exact_mask.any() else 1.0
    else:
        mad, exact = np.full(3, np.inf), 0.0
    return {
        "depth": float(depth_ok.mean()),
        "sem": float(sem_ok.mean()),
        "sem_raw": float(sem_raw.mean()),
        "tie": float(tie.mean()),
        "mad": float(np.max(mad)),
        "rgb_exact": float(exact),
        "depth_err": float(np.abs(depth.astype(np.float64) - rd).max()),
    }


def check_agreement(stats: dict[str, float], where: str, max_rgb_mad: float = MAX_RGB_MAD, min_rgb_exact: float = MIN_RGB_EXACT) -> None:
    msg = f"{where}: " + ", ".join(f"{k}={v:.4f}" for k, v in stats.items())
    assert stats["depth"] >= MIN_DEPTH_OK, "depth agreement too low; " + msg
    assert stats["sem"] >= MIN_SEM_OK, "semantic agreement too low; " + msg
    assert stats["sem_raw"] >= MIN_SEM_RAW, "raw semantic agreement too low; " + msg
    assert stats["mad"] < max_rgb_mad, "RGB mean absolute difference too high; " + msg
    assert stats["rgb_exact"] >= min_rgb_exact, "too few RGB pixels within 1 level; " + msg


# ---------------------------------------------------------------------------------------------
# Random houses, random poses
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_matches_reference_on_random_poses(seed, rendered):
    scene, pos, head = house(seed)
    out = rendered[seed]
    for k in range(POSES_PER_HOUSE):
        ref = reference(seed, k)
        stats = compare(scene, out["rgb"][k], out["depth"][k], out["semantic"][k], ref)
        check_agreement(stats, f"house {seed} pose {k} pos={pos[k].round(3).tolist()} heading={head[k]:.4f}")


def test_poses_cover_every_surface_kind(rendered):
    # The comparisons above mean something only if the views show floors, ceilings, walls and
    # objects, with both horizontal and vertical object faces.
    kinds, ids, top_faces, side_faces = set(), set(), 0, 0
    for seed in SEEDS:
        for k in range(POSES_PER_HOUSE):
            ref = reference(seed, k)
            kinds |= set(np.unique(ref["kind"]).tolist())
            ids |= set(np.unique(ref["semantic"]).tolist())
            obj = ref["semantic"] > 0
            top_faces += int((obj & (np.abs(ref["normal"][..., 1]) > 0.5)).sum())
            side_faces += int((obj & (np.abs(ref["normal"][..., 1]) < 0.5)).sum())
    assert {KIND_FLOOR, KIND_CEILING, KIND_BOX} <= kinds, f"surface kinds seen: {kinds}"
    assert len(ids - {0}) >= 20, f"only {len(ids - {0})} distinct objects seen"
    assert top_faces > 500 and side_faces > 5000, f"object pixels: {top_faces} horizontal, {side_faces} vertical"


def test_batch_of_different_houses_in_one_call(rendered):
    # Interleave houses so that neighbouring rows use different packed scenes; a fresh renderer
    # registers them in another order than the module one.
    rows = [(s, k) for k in range(2) for s in reversed(SEEDS)]
    scenes = [house(s)[0] for s, _ in rows]
    pos = np.array([house(s)[1][k] for s, k in rows])
    head = np.array([house(s)[2][k] for s, k in rows])
    r = Renderer(width=W, height=H)
    r.render(house(2)[0], pos[:1], head[:1])  # house 2 registered first, alone
    out = r.render(scenes, pos, head)
    assert out["depth"].shape == (len(rows), H, W)
    for n, (s, k) in enumerate(rows):
        stats = compare(scenes[n], out["rgb"][n], out["depth"][n], out["semantic"][n], reference(s, k))
        check_agreement(stats, f"batch row {n} (house {s} pose {k})")
        # A row must not depend on what else is in the batch.
        for key in ("rgb", "depth", "semantic"):
            assert np.array_equal(out[key][n], rendered[s][key][k]), f"batch row {n} {key} differs from the single-house render"


def test_deterministic(renderer):
    scene, pos, head = house(1)
    a = renderer.render(scene, pos, head)
    a = {k: v.copy() for k, v in a.items()}
    b = renderer.render(scene, pos, head)
    for key in ("rgb", "depth", "semantic"):
        assert np.array_equal(a[key], b[key]), f"{key} differs between two identical calls"
    c = renderer.render(scene, pos, head, rgb=False)
    assert "rgb" not in c
    assert np.array_equal(a["depth"], c["depth"]) and np.array_equal(a["semantic"], c["semantic"]), "rgb=False changed depth/semantic"


def test_dtypes_shapes_and_ranges(renderer):
    scene, pos, head = house(3)
    out = renderer.render(scene, pos, head)
    n = len(pos)
    assert out["rgb"].shape == (n, H, W, 3) and out["rgb"].dtype == np.uint8
    assert out["depth"].shape == (n, H, W) and out["depth"].dtype == np.float32
    assert out["semantic"].shape == (n, H, W) and out["semantic"].dtype == np.int32
    d = out["depth"]
    assert np.all(np.isfinite(d)) and d.min() >= 0.0 and d.max() <= renderer.max_depth, f"depth range [{d.min()}, {d.max()}]"
    valid = {0} | {o.instance_id for o in scene.objects}
    got = set(np.unique(out["semantic"]).tolist())
    assert got <= valid, f"unknown semantic ids {sorted(got - valid)}"
    one = renderer.render(scene, pos[0], head[0])  # a single pose as (3,) and a scalar heading
    assert one["depth"].shape == (1, H, W) and np.array_equal(one["depth"][0], out["depth"][0])


@pytest.mark.parametrize(
    "width,height,hfov",
    [
        (60, 90, 70.0),  # portrait, narrower field of view
        (75, 49, 70.0),  # odd sizes: a centre column and an exactly horizontal centre row
        (64, 48, 120.0),  # wide angle
    ],
)
def test_other_cameras(width, height, hfov):
    r = Renderer(width=width, height=height, hfov=hfov)
    for seed in (0, 3):
        scene, pos, head = house(seed)
        out = r.render(scene, pos[:2], head[:2])
        for k in range(2):
            ref = reference(seed, k, width, height, hfov)
            stats = compare(scene, out["rgb"][k], out["depth"][k], out["semantic"][k], ref)
            check_agreement(stats, f"{width}x{height} hfov={hfov} house {seed} pose {k}")


def test_depth_clipped_at_max_depth(rendered):
    max_depth = 2.5
    r = Renderer(width=W, height=H, max_depth=max_depth)
    seed = 4
    scene, pos, head = house(seed)
    out = r.render(scene, pos, head)
    d = out["depth"]
    assert d.max() <= np.float32(max_depth), f"depth {d.max()} beyond max_depth"
    far_total = 0
    for k in range(POSES_PER_HOUSE):
        t = reference(seed, k)["t"]
        far = t > max_depth + 0.05
        near = t < max_depth - 0.05
        far_total += int(far.sum())
        if far.any():
            frac = float((d[k][far] == np.float32(max_depth)).mean())
            assert frac >= 0.99, f"pose {k}: only {frac:.4f} of far pixels read exactly max_depth"
        ok = float((np.abs(d[k][near] - t[near]) <= DEPTH_TOL).mean())
        assert ok >= MIN_DEPTH_OK, f"pose {k}: near pixels changed by clipping ({ok:.4f} agree)"
    assert far_total > 1000, f"only {far_total} pixels beyond max_depth: the test needs a farther view"
    # Clipping is a depth-sensor matter: colours (shaded with the unclipped depth) and ids stay.
    assert np.array_equal(out["rgb"], rendered[seed]["rgb"]), "clipping max_depth changed the colours"
    assert np.array_equal(out["semantic"], rendered[seed]["semantic"]), "clipping max_depth changed the semantic ids"


# ---------------------------------------------------------------------------------------------
# A hand-built scene: the reference itself against hand-computed values
# ---------------------------------------------------------------------------------------------
HW, HH = 33, 25  # odd: pixel (12, 16) looks straight along the forward axis
TAN_H = 1.0  # hfov 90
TAN_V = TAN_H * HH / HW
L_HAT = np.array([0.3, 0.8, 0.5]) / math.sqrt(0.3**2 + 0.8**2 + 0.5**2)
CEIL = 2.8


def _yc(i: int) -> float:
    return (1.0 - (2 * i + 1) / HH) * TAN_V


def _xc(j: int) -> float:
    return ((j + 0.5) / HW * 2 - 1) * TAN_H


def _shade(base, n, t) -> np.ndarray:
    k = (0.6 + 0.4 * max(0.0, float(np.dot(n, L_HAT)))) * max(0.5, 1 - 0.035 * t)
    return np.minimum(np.asarray(base, dtype=np.float64) * k, 255).astype(np.uint8)


def _obj(iid, category, box, color):
    return SceneObject(iid, category, 0, box, (box,), color, "custom")


# Cameras and boxes at deliberately non-round coordinates, so that no pixel ray grazes an edge.
AX, AZ = 4.137, 6.071  # camera A: under the wall cabinet, on the rug
BX, BZ = 6.613, 7.889  # camera B: in the open
CAM_A = np.array([AX, 0.0, AZ])
CAM_B = np.array([BX, 0.0, BZ])
CY = 1.25  # camera height above the floor
WARDROBE_FRONT = 3.263  # z of the wardrobe's front face
CHEST_X, CHEST_H = 3.017, 0.3  # the rotated chest: centre x (at z = BZ) and half size
EAST_WALL = 7.9  # x of the east wall's inner face


@cache
def hand_scene() -> Scene:
    room = Room(0, "bedroom", (0.0, 0.0, 8.0, 10.0), (150, 120, 90), (90, 60, 40), 0.5, (200, 190, 180), (230, 230, 220))
    walls = [
        Box(4.0, 0.05, 4.0, 0.05, 0.0, 0.0, CEIL),
        Box(4.0, 9.95, 4.0, 0.05, 0.0, 0.0, CEIL),
        Box(0.05, 5.0, 0.05, 5.0, 0.0, 0.0, CEIL),
        Box(EAST_WALL + 0.05, 5.0, 0.05, 5.0, 0.0, 0.0, CEIL),
    ]
    objects = [
        _obj(1, "wardrobe", Box(AX + 0.031, WARDROBE_FRONT - 0.25, 0.457, 0.25, 0.0, 0.0, 2.013), (200, 40, 40)),
        _obj(2, "rug", Box(AX - 0.023, AZ + 0.047, 1.513, 2.011, 0.0, 0.0, 0.02), (40, 200, 40)),  # under A
        _obj(3, "coffee table", Box(AX + 0.019, AZ + 1.493, 0.507, 1.003, 0.0, 0.0, 0.5), (40, 40, 200)),  # behind A
        _obj(4, "wall cabinet", Box(AX + 0.027, AZ - 0.033, 0.807, 0.811, 0.0, 1.6, 2.8), (220, 200, 60)),  # above A
        _obj(5, "chest", Box(CHEST_X, BZ, CHEST_H, CHEST_H, math.pi / 4, 0.0, 1.5), (160, 100, 200)),  # yaw 45 deg
    ]
    return Scene(0, 8.0, 10.0, CEIL, [room], [], walls, [0, 0, 0, 0], objects)


def hand_cases():
    """(name, position, heading, pixel, expected depth, expected id, expected rgb or None)."""
    ic, jc = HH // 2, HW // 2
    assert _yc(ic) == 0.0 and _xc(jc) == 0.0
    bottom, top = HH - 1, 0
    room = hand_scene().rooms[0]
    cases = []
    # Straight ahead (-z) from A: the wardrobe's front face, normal +z.
    t = AZ - WARDROBE_FRONT
    cases.append(("front face", CAM_A, 0.0, (ic, jc), t, 1, _shade((200, 40, 40), (0, 0, 1), t)))
    # Its front face is perpendicular to the axis: the same z-depth off-centre too.
    cases.append(("front face off-centre", CAM_A, 0.0, (ic + 2, jc - 1), t, 1, _shade((200, 40, 40), (0, 0, 1), t)))
    # The bottom row from A meets the rug's top (camera inside its footprint, above it).
    t = (CY - 0.02) / -_yc(bottom)
    cases.append(("rug top", CAM_A, 0.0, (bottom, jc), t, 2, _shade((40, 200, 40), (0, 1, 0), t)))
    # The top row from A meets the cabinet's bottom (camera inside its footprint, below it),
    # at the same z-depth in every column.
    t = (1.6 - CY) / _yc(top)
    cases.append(("cabinet bottom", CAM_A, 0.0, (top, jc), t, 4, _shade((220, 200, 60), (0, -1, 0), t)))
    cases.append(("cabinet bottom, corner pixel", CAM_A, 1.0, (top, 0), t, 4, _shade((220, 200, 60), (0, -1, 0), t)))
    # Looking +z (heading pi) from A: the bottom row meets the coffee table's top at y = 0.5.
    t = (CY - 0.5) / -_yc(bottom)
    cases.append(("table top", CAM_A, math.pi, (bottom, jc), t, 3, _shade((40, 40, 200), (0, 1, 0), t)))
    # From B looking -z: the ceiling (normal -y: ambient only) and the floor (both tile tones).
    t = (CEIL - CY) / _yc(top)
    cases.append(("ceiling", CAM_B, 0.0, (top, jc), t, 0, _shade(room.ceiling, (0, -1, 0), t)))
    for i in (bottom, bottom - 1, bottom - 2):
        t = CY / -_yc(i)
        parity = (math.floor(BX / 0.5) + math.floor((BZ - t) / 0.5)) % 2
        base = room.floor if parity == 0 else room.floor_alt
        cases.append((f"floor row {i}, parity {parity}", CAM_B, 0.0, (i, jc), t, 0, _shade(base, (0, 1, 0), t)))
    # From B looking -x (heading pi/2): the rotated chest's near corner on the axis ...
    corner = CHEST_X + CHEST_H * math.sqrt(2)
    cases.append(("rotated corner", CAM_B, math.pi / 2, (ic, jc), BX - corner, 5, None))
    # ... one column left of it, its face x + z = corner + BZ (normal (1, 0, 1)/sqrt 2, lit).
    # The ray is (x, z) = (BX - t, BZ - xc t): right is -z at heading pi/2.
    xc = _xc(jc - 1)
    t = (BX - corner) / (1 + xc)
    n = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    cases.append(("rotated face, lit", CAM_B, math.pi / 2, (ic, jc - 1), t, 5, _shade((160, 100, 200), n, t)))
    # ... one column right, its face x - z = corner - BZ (normal (1, 0, -1)/sqrt 2, unlit).
    xc = _xc(jc + 1)
    t = (BX - corner) / (1 - xc)
    n = np.array([1.0, 0.0, -1.0]) / math.sqrt(2)
    assert np.dot(n, L_HAT) < 0
    cases.append(("rotated face, unlit", CAM_B, math.pi / 2, (ic, jc + 1), t, 5, _shade((160, 100, 200), n, t)))
    # Looking +x (heading -pi/2) from B: the east wall's inner face, normal -x.
    t = EAST_WALL - BX
    cases.append(("wall", CAM_B, -math.pi / 2, (ic, jc), t, 0, _shade(room.wall, (-1, 0, 0), t)))
    return cases


HAND_CASES = hand_cases()


@pytest.mark.parametrize("case", HAND_CASES, ids=[c[0] for c in HAND_CASES])
def test_reference_against_hand_computation(case):
    name, pos, heading, (i, j), t, iid, color = case
    ref = render_reference(hand_scene(), pos, heading, HW, HH, 90.0, 1.25, 10.0)
    assert abs(ref["t"][i, j] - t) < 1e-9, f"{name}: reference depth {ref['t'][i, j]} != hand value {t}"
    assert ref["semantic"][i, j] == iid, f"{name}: reference id {ref['semantic'][i, j]} != {iid}"
    if color is not None:
        assert np.array_equal(ref["rgb"][i, j], color), f"{name}: reference rgb {ref['rgb'][i, j]} != hand value {color}"


@pytest.mark.parametrize("case", HAND_CASES, ids=[c[0] for c in HAND_CASES])
def test_renderer_against_hand_computation(case):
    name, pos, heading, (i, j), t, iid, color = case
    out = Renderer(width=HW, height=HH).render(hand_scene(), [pos], [heading])
    got = float(out["depth"][0, i, j])
    assert abs(got - t) < 1e-4 * (1 + t), f"{name}: kernel depth {got} != hand value {t}"
    assert out["semantic"][0, i, j] == iid, f"{name}: kernel id {out['semantic'][0, i, j]} != {iid}"
    if color is not None:
        diff = np.abs(out["rgb"][0, i, j].astype(int) - color.astype(int)).max()
        assert diff <= 1, f"{name}: kernel rgb {out['rgb'][0, i, j]} != hand value {color}"


@pytest.mark.parametrize("heading", [0.0, 0.7, math.pi / 2, 2.5, -math.pi / 2, -2.0])
def test_hand_scene_full_images(heading):
    scene = hand_scene()
    r = Renderer(width=HW, height=HH)
    for pos in (CAM_A, CAM_B):
        out = r.render(scene, [pos], [heading])
        ref = render_reference(scene, pos, heading, HW, HH)
        stats = compare(scene, out["rgb"][0], out["depth"][0], out["semantic"][0], ref)
        # At heading pi/2 from B the chest's corner edge lies on the centre column (the "rotated corner" case): either
        # face's normal is right there, so that column's colour may differ (0.7 % of the view, 41 levels).
        check_agreement(stats, f"hand scene pos={pos.tolist()} heading={heading}", max_rgb_mad=1.0, min_rgb_exact=0.99)
        assert stats["depth_err"] < 1e-3, f"hand scene: max depth error {stats['depth_err']}"


# ---------------------------------------------------------------------------------------------
# Room colours right at a room boundary
# ---------------------------------------------------------------------------------------------
def test_floor_colour_follows_room_rect_exactly():
    rooms = [
        Room(0, "bedroom", (0.0, 0.0, 3.04, 4.0), (200, 40, 40), (200, 40, 40), 10.0, (200, 200, 200), (230, 230, 230)),
        Room(1, "kitchen", (3.04, 0.0, 6.0, 4.0), (40, 40, 200), (40, 40, 200), 10.0, (200, 200, 200), (230, 230, 230)),
    ]
    walls = [
        Box(3.0, 0.05, 3.0, 0.05, 0.0, 0.0, CEIL),
        Box(3.0, 3.95, 3.0, 0.05, 0.0, 0.0, CEIL),
        Box(0.05, 2.0, 0.05, 2.0, 0.0, 0.0, CEIL),
        Box(5.95, 2.0, 0.05, 2.0, 0.0, 0.0, CEIL),
    ]
    scene = Scene(0, 6.0, 4.0, CEIL, rooms, [], walls, [0, 0, 0, 1], [])
    pos, heading = np.array([1.0, 0.0, 2.0]), -math.pi / 2 + 0.4  # looking about +x, across the boundary
    ref = render_reference(scene, pos, heading, 128, 96)
    out = Renderer(width=128, height=96).render(scene, [pos], [heading])
    x = ref["point"][..., 0]
    band = (ref["kind"] == KIND_FLOOR) & (x > 3.0) & (x < 3.04)
    assert band.sum() >= 20, f"only {band.sum()} floor pixels in the band"
    diff = np.abs(out["rgb"][0].astype(int) - ref["rgb"].astype(int)).max(-1)
    wrong = int((diff[band] > 1).sum())
    assert wrong == 0, f"{wrong} of {int(band.sum())} floor pixels with 3.0 < x < 3.04 show the other room's floor"
