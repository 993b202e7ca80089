"""The collision kernel (tinav.kernels.collision, driven by tinav.sim.Collider) against a float64 numpy reference.

The reference below shares no code with the kernel. It works in the world frame: a box footprint is the convex polygon
of its four corners (the frame documented in tinav.scene.scene, checked against ``Box.corners``).

- clearance: 0 inside the polygon, else the distance to its nearest edge segment.
- toi: the disc of radius r is clear while its centre stays out of the polygon grown by r, a rounded rectangle whose
  boundary is the four edges pushed out by r along their outward normals and arcs of the four corner circles. From a
  start outside it, the time of impact is the first boundary crossing of the ray p + s m: the earliest hit of those
  offset segments and circles (a hit on a circle's part inside the shape comes later, so the min is exact). The
  reference itself is checked against a brute-force sweep of 20 001 samples of s, and its clearance against points
  sampled on the box outlines. The kernel's toi is also checked directly against such a sweep (the last test).
- A disc already touching a box (within TOUCH of contact, or overlapping it) "may move away from it or along it": the box
  then stops the move at t = 0 if the move brings the disc closer (the distance's rate along the move is negative) and
  does not limit it otherwise (distance to a convex set is convex along a line: once not decreasing, it never comes back).
  A centre inside a box is left out of the toi check: the docstring does not say what toi is there.

Tolerances. The kernel runs in float32 on coordinates up to 8 m (an ulp of 5e-7 to 1e-6 m there), so:
- clearance agrees within CLEAR_TOL = 1e-5 m;
- toi agrees when the two stop points p + t m are within STOP_TOL = 1e-4 m of each other along the move, or, where the
  entry point is ill-conditioned (grazing rays, whose entry moves by gap error / sin(angle)), when every point between
  the two stop points is within CLEAR_TOL of contact: float32 cannot tell them apart;
- a touching disc whose move is within GRAZE (~3 degrees) of tangent: the kernel tells "closer" from "along" by the
  distance after 1e-4 of the move, and float32 cannot resolve a rate below ~0.05 that way (at a corner, an exact tangent
  gains 5e-10 m, under an ulp of r); either answer (0, or the other boxes' toi) is accepted there.
Every query must match: ~860 per radius, two radii. Measured: clearance within 5e-7 m, stop points within 5e-6 m for
99 % of the moves and 5e-5 m for the worst (grazing ones). A mutant that grows the box by 1.5 r on its x faces stops
head-on moves 5 cm early, 500 times STOP_TOL (and 1.01 r, 1 mm, is caught as well).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from tinav.scene import Box
from tinav.sim import Collider

SEED = 20240613
EXTENT = 8.0  # scenes span [0, EXTENT]^2 metres
N_SCENES = 4
RADII = (0.1, 0.23)  # AGENT_RADIUS and a fat disc, whose corner arcs are larger than the thin walls
TOUCH = 1e-4  # "touching" means within this of contact (m)
CLEAR_TOL = 1e-5  # m; ~10 float32 ulps at 8 m
STOP_TOL = 1e-4  # m along the move
GRAZE = 0.05  # |d distance / d path| at contact above which "closer" (blocked) and "away" (free) are strict
SWEEP_SAMPLES = 20_001


# ---------------------------------------------------------------------------------------------
# The float64 reference
# ---------------------------------------------------------------------------------------------
def box_corners(boxes: np.ndarray) -> np.ndarray:
    """``(B, 5)`` rows ``cx, cz, hx, hz, yaw`` -> ``(B, 4, 2)`` world corners, per tinav.scene.scene's frame docstring."""
    cx, cz, hx, hz, yaw = boxes.T
    lx = np.stack([-hx, hx, hx, -hx], 1)
    lz = np.stack([-hz, -hz, hz, hz], 1)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([cx[:, None] + c * lx + s * lz, cz[:, None] - s * lx + c * lz], -1)


@dataclass
class Polygons:
    """Edges of B convex quadrilaterals: start points, unit directions, lengths and outward unit normals ``(B, 4, ...)``."""

    a: np.ndarray
    u: np.ndarray
    length: np.ndarray
    n: np.ndarray

    @classmethod
    def of(cls, corners: np.ndarray) -> Polygons:
        a = corners
        ab = np.roll(corners, -1, axis=1) - a
        length = np.linalg.norm(ab, axis=-1)
        u = ab / length[..., None]
        n = np.stack([u[..., 1], -u[..., 0]], -1)
        centre = corners.mean(1, keepdims=True)
        outward = np.sign(np.einsum("bkd,bkd->bk", n, a - centre))[..., None]  # either winding
        return cls(a, u, length, n * outward)


def clearance_ref(p: np.ndarray, poly: Polygons) -> tuple[np.ndarray, np.ndarray]:
    """Distance ``(Q, B)`` from points ``(Q, 2)`` to each polygon (0 inside), and the nearest boundary points ``(Q, B, 2)``."""
    rel = p[:, None, None, :] - poly.a[None]  # (Q, B, 4, 2)
    along = np.clip(np.einsum("qbkd,bkd->qbk", rel, poly.u), 0.0, poly.length[None])
    foot = poly.a[None] + along[..., None] * poly.u[None]
    dist = np.linalg.norm(p[:, None, None, :] - foot, axis=-1)
    k = dist.argmin(-1)
    nearest = np.take_along_axis(foot, k[..., None, None], axis=2)[:, :, 0]
    inside = np.all(np.einsum("qbkd,bkd->qbk", rel, poly.n) <= 0.0, axis=-1)
    return np.where(inside, 0.0, dist.min(-1)), nearest


def entry_ref(p: np.ndarray, m: np.ndarray, poly: Polygons, r: float) -> np.ndarray:
    """First ``s >= 0`` ``(Q, B)`` at which ``p + s m`` meets each polygon grown by ``r`` (inf: never), from outside it."""
    rel = p[:, None, None, :] - poly.a[None]
    height = np.einsum("qbkd,bkd->qbk", rel, poly.n) - r  # above each offset edge line
    closing = -np.einsum("qd,bkd->qbk", m, poly.n)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_edge = np.where((closing > 0) & (height >= 0), height / closing, np.inf)
    hit = p[:, None, None, :] + np.where(np.isfinite(s_edge), s_edge, 0.0)[..., None] * m[:, None, None, :]
    along = np.einsum("qbkd,bkd->qbk", hit - poly.a[None], poly.u)
    s_edge = np.where((along >= 0) & (along <= poly.length[None]), s_edge, np.inf)
    # Corner circles: the smaller root of |f + s m|^2 = r^2.
    f = rel
    aa = np.einsum("qd,qd->q", m, m)[:, None, None]
    bb = 2.0 * np.einsum("qbkd,qd->qbk", f, m)
    cc = np.einsum("qbkd,qbkd->qbk", f, f) - r * r
    disc = bb * bb - 4.0 * aa * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (-bb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * aa)
    s_corner = np.where((aa > 0) & (disc >= 0) & (root >= 0), root, np.inf)
    return np.minimum(s_edge, s_corner).min(-1)


@dataclass
class Expected:
    clearance: np.ndarray  # (Q,)
    toi: np.ndarray  # (Q,) the answer; NaN where unspecified (centre inside a box)
    alt: np.ndarray  # (Q,) a second accepted answer (0) for near-tangent moves from contact; NaN if none
    touching: np.ndarray  # (Q, B) the box is within TOUCH of contact
    rate: np.ndarray  # (Q, B) d distance / d path along the move, at the start
    per_box: np.ndarray  # (Q, B) the entry time per box (inf: none), for boxes not touching
    first_entry: np.ndarray  # (Q,) min of per_box


def reference(p: np.ndarray, m: np.ndarray, boxes: np.ndarray, r: float) -> Expected:
    poly = Polygons.of(box_corners(boxes))
    dist, nearest = clearance_ref(p, poly)
    length = np.linalg.norm(m, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = (p[:, None, :] - nearest) / dist[..., None]
        rate = np.einsum("qbd,qd->qb", normal, m) / length[:, None]
    rate = np.where(length[:, None] > 0, rate, 0.0)
    rate = np.where(dist > 0, rate, np.nan)  # no direction out of a box from inside it
    touching = dist < r + TOUCH
    per_box = np.where(touching, np.inf, entry_ref(p, m, poly, r))
    limit = np.where(touching & (rate < -GRAZE), 0.0, per_box)
    toi = np.minimum(limit.min(1), 1.0)
    unsure = touching & (np.abs(rate) <= GRAZE)
    alt = np.where(unsure.any(1), 0.0, np.nan)
    toi = np.where((touching & (dist == 0) & (length[:, None] > 0)).any(1), np.nan, toi)
    return Expected(dist.min(1), toi, alt, touching, rate, per_box, per_box.min(1))


# ---------------------------------------------------------------------------------------------
# Random scenes and queries
# ---------------------------------------------------------------------------------------------
def f32(x) -> np.ndarray:
    """What the kernel sees: float32 values, back in float64 for the reference."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_boxes(rng: np.random.Generator) -> np.ndarray:
    n = int(rng.integers(5, 11))
    yaw = rng.uniform(-math.pi, math.pi, n)
    yaw[: n // 3] = rng.choice([0.0, math.pi / 2, -math.pi], n // 3)  # walls are mostly axis aligned
    hx, hz = rng.uniform(0.03, 0.8, n), rng.uniform(0.03, 0.8, n)  # a furnished room: ~15 % covered
    thin = rng.random(n) < 0.3
    hx[thin] = 0.05  # wall-like: thinner than the disc
    return np.stack([f32(rng.uniform(1, EXTENT - 1, n)), f32(rng.uniform(1, EXTENT - 1, n)), f32(hx), f32(hz), yaw], 1)


def to_world(box: np.ndarray, local: np.ndarray) -> np.ndarray:
    c, s = math.cos(box[4]), math.sin(box[4])
    return np.array([box[0] + c * local[0] + s * local[1], box[1] - s * local[0] + c * local[1]])


def rot(v: np.ndarray, a: float) -> np.ndarray:
    return np.array([math.cos(a) * v[0] - math.sin(a) * v[1], math.sin(a) * v[0] + math.cos(a) * v[1]])


def unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def random_queries(rng: np.random.Generator, boxes: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Starts, moves (world) and a label per query: random, head-on and grazing hits, contact, overlap, inside."""
    starts, moves, kinds = [], [], []

    def add(kind: str, box: np.ndarray, p_local: np.ndarray, m_local: np.ndarray) -> None:
        starts.append(to_world(box, p_local))
        moves.append(to_world(np.r_[0.0, 0.0, box[2:]], m_local))  # rotate only
        kinds.append(kind)

    free, _ = clearance_ref(candidates := rng.uniform(0, EXTENT, (400, 2)), Polygons.of(box_corners(boxes)))
    for p in candidates[free.min(1) > 0][:60]:  # centres inside boxes come below, ten of them
        length = 0.0 if rng.random() < 0.1 else rng.uniform(0.01, 0.6)
        starts.append(p)
        moves.append(length * unit(rng.uniform(-math.pi, math.pi)))
        kinds.append("random")
    for _ in range(50):
        box = boxes[rng.integers(len(boxes))]
        hx, hz = box[2], box[3]
        face = rng.integers(4)  # 0, 1: the x faces (what the 1.5 r mutant breaks); 2, 3: the z faces
        sign = 1.0 if face % 2 == 0 else -1.0
        gap = rng.uniform(0.002, 0.3)
        if face < 2:
            p, normal = np.array([sign * (hx + r + gap), rng.uniform(-hz, hz)]), np.array([sign, 0.0])
        else:
            p, normal = np.array([rng.uniform(-hx, hx), sign * (hz + r + gap)]), np.array([0.0, sign])
        angle = rng.uniform(-1.2, 1.2)
        add("head-on", box, p, rot(-normal, angle) * gap / math.cos(angle) * rng.uniform(1.05, 2.5))
    for _ in range(30):
        box = boxes[rng.integers(len(boxes))]
        hx, hz = box[2], box[3]
        if rng.random() < 0.5:  # along an x face, nearly parallel, drifting in
            gap = rng.uniform(2 * TOUCH, 2e-3)
            tilt = rng.uniform(1e-4, 2e-2) * rng.choice([-1, 1, 1])  # mostly inward
            p = np.array([hx + r + gap, -hz - rng.uniform(0, 0.3)])
            add("graze-face", box, p, rot(np.array([0.0, 1.0]), tilt) * rng.uniform(0.3, 2.0))
        else:  # along a tangent of the corner circle, passing the corner at r (1 +- 1e-3)
            normal = unit(rng.uniform(0.05, math.pi / 2 - 0.05))
            tangent = rot(normal, math.pi / 2) * rng.choice([-1, 1])
            closest = np.array([hx, hz]) + normal * r * (1 + rng.uniform(-1e-3, 1e-3))
            before = rng.uniform(0.05, 0.4)
            add("graze-corner", box, closest - before * tangent, tangent * (before + rng.uniform(0.0, 0.3)))
    for _ in range(50):
        box = boxes[rng.integers(len(boxes))]
        hx, hz = box[2], box[3]
        if rng.random() < 0.6:  # on a face
            face = rng.integers(4)
            sign = 1.0 if face % 2 == 0 else -1.0
            if face < 2:
                p, normal = np.array([sign * (hx + r), rng.uniform(-hz, hz)]), np.array([sign, 0.0])
            else:
                p, normal = np.array([rng.uniform(-hx, hx), sign * (hz + r)]), np.array([0.0, sign])
        else:  # at a corner
            normal = unit(rng.uniform(0, math.pi / 2)) * rng.choice([-1, 1], 2)
            p = np.array([hx, hz]) * np.sign(normal) + r * normal
        how = rng.choice(["into", "along", "away", "any"])
        angle = {"into": math.pi + rng.uniform(-1.4, 1.4), "along": rng.choice([-1, 1]) * math.pi / 2, "away": rng.uniform(-1.4, 1.4)}
        direction = rot(normal, angle.get(how, rng.uniform(-math.pi, math.pi)))
        add(f"contact-{how}", box, p, direction * rng.uniform(0.05, 0.5))
    for _ in range(15):
        box = boxes[rng.integers(len(boxes))]
        p = np.array([box[2] + r * rng.uniform(0.05, 0.95), rng.uniform(-box[3], box[3])]) * rng.choice([-1, 1], 2)
        add("overlap", box, p, unit(rng.uniform(-math.pi, math.pi)) * rng.uniform(0.05, 0.5))
    for _ in range(10):
        box = boxes[rng.integers(len(boxes))]
        add("inside", box, rng.uniform(-1, 1, 2) * box[2:4] * 0.9, unit(rng.uniform(-math.pi, math.pi)) * rng.uniform(0, 0.5))
    return f32(starts), f32(moves), kinds


class _Footprints:
    """What Collider reads of a scene: its obstacle boxes."""

    def __init__(self, boxes: np.ndarray):
        self.boxes = [Box(*map(float, b), y0=0.0, y1=1.0) for b in boxes]

    def obstacles(self) -> list[Box]:
        return self.boxes


@dataclass
class Case:
    r: float
    scenes: list[np.ndarray]
    slot: np.ndarray
    start: np.ndarray
    move: np.ndarray
    kind: np.ndarray
    want: list[Expected]  # per scene, over that scene's queries
    rows: list[np.ndarray]  # per scene, its query rows
    clearance: np.ndarray  # kernel
    toi: np.ndarray  # kernel


@pytest.fixture(scope="module", params=RADII, ids=lambda r: f"r={r}")
def case(request) -> Case:
    r = request.param
    rng = np.random.default_rng(SEED + int(r * 1000))
    scenes = [random_boxes(rng) for _ in range(N_SCENES)]
    slot, start, move, kind = [], [], [], []
    for s, boxes in enumerate(scenes):
        p, m, k = random_queries(rng, boxes, r)
        # Leave out the few starts at the edge of "touching", where either reading is right.
        d, _ = clearance_ref(p, Polygons.of(box_corners(boxes)))
        keep = ~np.any(np.abs(d - (r + TOUCH)) < 0.3 * TOUCH, axis=1)
        slot += [s] * int(keep.sum())
        start.append(p[keep])
        move.append(m[keep])
        kind += [k[i] for i in np.flatnonzero(keep)]
    slot, start, move, kind = np.array(slot), np.concatenate(start), np.concatenate(move), np.array(kind)
    order = rng.permutation(len(slot))  # interleave the scenes in one launch
    slot, start, move, kind = slot[order], start[order], move[order], kind[order]

    collider = Collider(radius=r)
    for boxes in scenes:
        collider.slot(_Footprints(boxes))
    clearance, toi = collider.query(slot.astype(np.int32), start, move)
    rows = [np.flatnonzero(slot == s) for s in range(N_SCENES)]
    want = [reference(start[i], move[i], scenes[s], r) for s, i in enumerate(rows)]
    return Case(r, scenes, slot, start, move, kind, want, rows, clearance.astype(np.float64), toi.astype(np.float64))


def expected(case: Case, field: str) -> np.ndarray:
    out = np.empty(len(case.slot))
    for rows, want in zip(case.rows, case.want):
        out[rows] = getattr(want, field)
    return out


def min_clearance_between(case: Case, q: int, t0: float, t1: float) -> tuple[float, float]:
    """(min, max) of the reference clearance along the move between fractions t0 and t1 of query q."""
    s = np.linspace(min(t0, t1), max(t0, t1), 257)
    pts = case.start[q] + s[:, None] * case.move[q]
    d, _ = clearance_ref(pts, Polygons.of(box_corners(case.scenes[case.slot[q]])))
    d = d.min(1)
    return float(d.min()), float(d.max())


def stop_points_agree(case: Case, q: int, got: float, want: float) -> bool:
    length = float(np.linalg.norm(case.move[q]))
    if abs(got - want) * length <= STOP_TOL:
        return True
    lo, hi = min_clearance_between(case, q, got, want)
    return lo >= case.r - CLEAR_TOL and hi <= case.r + CLEAR_TOL


# ---------------------------------------------------------------------------------------------
# The reference, checked by brute force
# ---------------------------------------------------------------------------------------------
def test_reference_corners_follow_the_scene_frame(case):
    boxes = case.scenes[0]
    for b, corners in zip(boxes, box_corners(boxes)):
        np.testing.assert_allclose(corners, Box(*b, y0=0.0, y1=1.0).corners(), atol=1e-12)


def test_reference_clearance_matches_sampled_outlines():
    rng = np.random.default_rng(SEED)
    for _ in range(2):
        boxes = random_boxes(rng)
        corners = box_corners(boxes)
        p = rng.uniform(0, EXTENT, (150, 2))
        d, _ = clearance_ref(p, Polygons.of(corners))
        w = np.linspace(0, 1, 1001)[:, None]  # (W, 1) against edges (B, 4, 1, 2)
        a, b = corners[:, :, None], np.roll(corners, -1, 1)[:, :, None]
        outline = ((1 - w) * a + w * b).reshape(len(boxes), -1, 2)
        inside = np.stack([Box(*b, y0=0.0, y1=1.0).contains(p[:, 0], p[:, 1]) for b in boxes], 1)
        assert np.array_equal(d == 0, inside)
        for b in range(len(boxes)):
            brute = np.linalg.norm(p[:, None] - outline[b][None], axis=-1).min(1)
            spacing = np.linalg.norm(np.roll(corners[b], -1, 0) - corners[b], axis=-1).max() / 1000
            out = ~inside[:, b]
            assert np.all(brute[out] >= d[out, b] - 1e-12)
            assert np.all(brute[out] <= d[out, b] + spacing)


def test_reference_toi_matches_a_fine_sweep(case):
    """Per (query, box) not touching: the first sampled s with the disc overlapping lies within one sample after the exact
    entry; and the exact entry has the centre exactly r from the footprint (a grazing dip between samples may be missed)."""
    s = np.linspace(0.0, 1.0, SWEEP_SAMPLES)
    step = 1.0 / (SWEEP_SAMPLES - 1)
    checked = hit = missed = 0
    for scene, rows, want in zip(case.scenes, case.rows, case.want):
        poly = Polygons.of(box_corners(scene))
        kinds = case.kind[rows]
        meets = np.flatnonzero(want.first_entry <= 1.0)
        grazes = meets[np.char.startswith(kinds[meets], "graze")]
        contact = np.flatnonzero(np.any(want.touching, 1))
        for j in np.unique(np.r_[grazes[:3], meets[:4], contact[:2]]):  # moves that meet a box, grazing ones first
            q = rows[j]
            d0, _ = clearance_ref(case.start[q][None], poly)
            near = np.flatnonzero(d0[0] <= np.linalg.norm(case.move[q]) + case.r + 0.01)
            assert np.all(want.per_box[j, np.setdiff1d(np.arange(len(scene)), near)] > 1.0)  # out of reach
            pts = case.start[q] + s[:, None] * case.move[q]
            d, _ = clearance_ref(pts, Polygons.of(box_corners(scene[near])))  # (S, near)
            for i, b in enumerate(near):
                if want.touching[j, b]:
                    # At contact, the sign of the rate is what the first samples show.
                    if abs(want.rate[j, b]) > GRAZE:
                        assert np.sign(d[20, i] - d[0, i]) == np.sign(want.rate[j, b]), (case.kind[q], b)
                    continue
                exact = want.per_box[j, b]
                hits = np.flatnonzero(d[:, i] <= case.r)
                checked += 1
                if len(hits):
                    hit += 1
                    assert exact - 1e-9 <= s[hits[0]] <= exact + step + 1e-9, (case.kind[q], b, exact, s[hits[0]])
                elif exact <= 1.0:
                    missed += 1  # a dip shorter than one sample
                if exact <= 1.0:
                    at, _ = clearance_ref((case.start[q] + exact * case.move[q])[None], Polygons.of(box_corners(scene[b : b + 1])))
                    assert abs(at[0, 0] - case.r) < 1e-9
    print(f"{checked} (query, box) pairs swept, {hit} hits, {missed} dips between samples")
    assert checked >= 30 and hit >= 20
    assert missed <= 0.01 * checked


def test_the_sample_covers_the_cases(case):
    """The comparisons below only mean something if the queries hit boxes head-on, graze them, and start at contact."""
    toi = expected(case, "toi")
    kinds = case.kind
    assert len(kinds) >= 800
    assert np.sum((toi > 0) & (toi < 1)) >= 150  # blocked part-way
    assert np.sum((kinds == "head-on") & (toi < 1)) >= 120
    assert np.sum(np.char.startswith(kinds, "graze") & (toi < 1)) >= 20
    assert np.sum(np.char.startswith(kinds, "graze") & (toi == 1)) >= 10
    assert np.sum((kinds == "contact-into") & (toi == 0)) >= 30
    assert np.sum(np.isin(kinds, ["contact-along", "contact-away"]) & (toi > 0)) >= 60
    assert np.sum(np.isnan(toi)) >= 20  # centres inside
    unsure = ~np.isnan(expected(case, "alt"))
    # A random direction from contact is within GRAZE of a tangent with probability ~2 GRAZE / (pi / 2), 6 %.
    assert np.mean(unsure[kinds != "contact-along"]) <= 0.03


# ---------------------------------------------------------------------------------------------
# The kernel against the reference
# ---------------------------------------------------------------------------------------------
def test_clearance_matches_the_reference(case):
    want = expected(case, "clearance")
    bad = np.flatnonzero(np.abs(case.clearance - want) > CLEAR_TOL)
    lines = [f"{case.kind[q]} q={q}: kernel {case.clearance[q]:.7f} reference {want[q]:.7f}" for q in bad[:20]]
    assert not len(bad), f"{len(bad)}/{len(want)} clearances differ:\n" + "\n".join(lines)


def test_toi_matches_the_reference(case):
    want, alt = expected(case, "toi"), expected(case, "alt")
    bad = []
    for q in np.flatnonzero(~np.isnan(want)):
        got = case.toi[q]
        if not (stop_points_agree(case, q, got, want[q]) or (not np.isnan(alt[q]) and stop_points_agree(case, q, got, alt[q]))):
            bad.append(q)
    lines = [
        f"{case.kind[q]} q={q}: kernel {case.toi[q]:.6f} reference {want[q]:.6f}, |move| {np.linalg.norm(case.move[q]):.3f} m"
        for q in bad[:20]
    ]
    assert not bad, f"{len(bad)}/{np.sum(~np.isnan(want))} tois differ:\n" + "\n".join(lines)


def test_a_free_move_is_whole_and_a_zero_move_is_free(case):
    """Toi is 1 exactly when the whole move is free: the sim tests toi < 1 to find collisions."""
    want, alt, first = expected(case, "toi"), expected(case, "alt"), expected(case, "first_entry")
    length = np.linalg.norm(case.move, axis=1)
    free = (want == 1.0) & np.isnan(alt) & (first > 1.001)
    assert np.sum(free & (length > 0)) >= 200
    assert np.all(case.toi[free & (length > 0)] == 1.0)
    assert np.all(case.toi[length == 0] == 1.0)


def test_toi_matches_a_brute_force_float64_sweep():
    """The kernel's stop point against the first overlap of a fine float64 sweep of the move (2001 samples), which
    knows nothing of entry times: the disc at each sample is tested against every box's outline.

    Starts are clear (by 1 mm to 40 cm), moves aim near the nearest point of the nearest box (so both the x and the z
    faces are hit) or go anywhere. The kernel's stop must lie between the last clear sample and the first overlapping one (within
    STOP_TOL), and a move the sweep finds clear must be whole. Moves whose closest approach is within 1e-4 m of
    contact either way are left out (float32 cannot tell those apart); they are rare.
    """
    rng = np.random.default_rng(SEED + 7)
    r, samples = 0.1, 2001
    s = np.linspace(0.0, 1.0, samples)
    hits = clear = skipped = x_faces = 0
    for _ in range(2):
        boxes = random_boxes(rng)
        poly = Polygons.of(box_corners(boxes))
        starts = rng.uniform(0.5, EXTENT - 0.5, (3000, 2))
        d0, nearest = clearance_ref(starts, poly)
        near = (d0.min(1) > r + 1e-3) & (d0.min(1) < r + 0.4)
        starts, aim = starts[near][:120], nearest[near, d0[near].argmin(1)][:120]  # the nearest point of the nearest box
        aim = aim + rng.normal(0.0, 0.1, aim.shape)
        direction = np.where(rng.random((len(starts), 1)) < 0.7, aim - starts, rng.normal(size=(len(starts), 2)))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        moves = f32(direction * rng.uniform(0.05, 0.6, (len(starts), 1)))
        starts = f32(starts)
        collider = Collider(radius=r)
        _, toi = collider.query(np.full(len(starts), collider.slot(_Footprints(boxes)), np.int32), starts, moves)
        d0, _ = clearance_ref(starts, poly)
        for q in range(len(starts)):
            length = float(np.linalg.norm(moves[q]))
            reach = np.flatnonzero(d0[q] <= length + r + 0.01)  # the other boxes are out of reach
            pts = starts[q] + s[:, None] * moves[q]
            d = clearance_ref(pts, Polygons.of(box_corners(boxes[reach])))[0].min(1) if len(reach) else np.full(samples, np.inf)
            if abs(d.min() - r) < 1e-4:
                skipped += 1
                continue
            over = np.flatnonzero(d < r)
            if len(over) == 0:
                clear += 1
                assert toi[q] == 1.0, (q, toi[q], d.min())
                continue
            hits += 1
            first = s[over[0]]
            last_clear = first - 1.0 / (samples - 1)
            stop = float(toi[q]) * length
            assert last_clear * length - STOP_TOL <= stop <= first * length + STOP_TOL, (q, toi[q], last_clear, first, length)
            # Did it meet a box's local x face? (What a mutant growing only the x faces gets wrong.)
            k = reach[int(np.argmin(clearance_ref(pts[over[0]][None], Polygons.of(box_corners(boxes[reach])))[0][0]))]
            (dx, dz), c, sn = pts[over[0]] - boxes[k, :2], math.cos(boxes[k, 4]), math.sin(boxes[k, 4])
            lx, lz = c * dx - sn * dz, sn * dx + c * dz  # the inverse of box_corners' frame
            x_faces += int(abs(abs(lx) - boxes[k, 2] - r) < 1e-3 and abs(lz) < boxes[k, 3])
    print(f"{hits} moves stopped, {clear} clear, {skipped} grazing left out, {x_faces} stopped on an x face")
    assert hits >= 100 and clear >= 40 and x_faces >= 20
    assert skipped <= 0.03 * (hits + clear + skipped)
