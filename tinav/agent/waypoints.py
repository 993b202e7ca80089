"""Ground-truth waypoints, heatmap targets, NMS and BG-CMA's waypoint metrics.

The waypoint predictor (BG-CMA) outputs a heatmap over 120 angles (3° each, angle ``k`` at
relative heading ``k * 3°``, counter-clockwise like the panorama) × 12 distances
(``(i + 1) * 0.25`` m). Its targets come from the navigability grid:

1. the free-ray profile: for every angle, how far the agent's disc can travel in a straight
   line (at most 3 m);
2. **open directions**: the local maxima of that profile (after a circular smoothing) that reach
   at least ``MIN_REACH``, placed a little short of the first obstacle; a person walks toward
   the far, open parts of a room;
3. **doorways**: every doorway centre within 3 m that is in a straight free line;
4. the two are merged by NMS in metric space and blurred with a Gaussian into the target map.

The rays and line tests start from the agent's cell, or, where the physics left the agent on a
cell the (conservative) grid marks blocked, from the nearest free cell within ``SNAP_DISTANCE``
(from a blocked cell every line would read as blocked, and the agent would get no waypoint).
"""

from __future__ import annotations

import math

import numpy as np

from tinav.nav import SNAP_DISTANCE, segments_free
from tinav.scene import Scene

NUM_ANGLES = 120
NUM_DISTANCES = 12
DISTANCE_STEP = 0.25
MAX_DISTANCE = NUM_DISTANCES * DISTANCE_STEP
MIN_REACH = 1.0  # metres: shorter open directions are not worth a waypoint
BACKOFF = 0.25  # metres short of the first obstacle along an open direction
MERGE_RADIUS = 0.6  # metres: ground-truth waypoints closer than this merge


def angle_of(k: np.ndarray | int) -> np.ndarray | float:
    """Relative heading (radians) of angle bin ``k``."""
    return np.asarray(k) * (2 * math.pi / NUM_ANGLES)


def distance_of(i: np.ndarray | int) -> np.ndarray | float:
    """Distance (metres) of distance bin ``i``."""
    return (np.asarray(i) + 1) * DISTANCE_STEP


def relative_xz(heading: float, rel: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """World (x, z) offsets of points at relative headings ``rel`` and distances ``dist``."""
    h = heading + np.asarray(rel)
    return np.stack([-np.sin(h) * dist, -np.cos(h) * dist], axis=-1)


def free_profile(scene: Scene, position: np.ndarray, heading: float, step: float = 0.05) -> np.ndarray:
    """How far (m, at most 3) the agent can go in a straight line at each of the 120 angles."""
    grid = scene.navigability()
    ts = np.arange(step, MAX_DISTANCE + 1e-9, step)
    rel = angle_of(np.arange(NUM_ANGLES))
    pts = position[[0, 2]] + relative_xz(heading, rel[:, None], ts[None, :])  # (120, T, 2)
    i, j = grid.cell_of(pts[..., 0], pts[..., 1])
    free = grid.free[i, j]
    blocked = ~free
    first = blocked.argmax(axis=1)  # index of the first blocked sample along each ray
    reach = np.where(first > 0, ts[np.maximum(first - 1, 0)], 0.0)
    return np.where(blocked.any(axis=1), reach, MAX_DISTANCE)


def ray_origin(scene: Scene, position: np.ndarray) -> np.ndarray:
    """``position`` if its cell is free, else the centre of the nearest free cell within ``SNAP_DISTANCE`` (or ``position``)."""
    grid = scene.navigability()
    i, j = grid.cell_of(position[0], position[2])
    if grid.free[i, j]:
        return position
    r = int(math.ceil(SNAP_DISTANCE / grid.resolution))
    i0, j0 = max(int(i) - r, 0), max(int(j) - r, 0)
    ii, jj = np.nonzero(grid.free[i0 : int(i) + r + 1, j0 : int(j) + r + 1])
    if len(ii) == 0:
        return position
    x, z = grid.cell_center(ii + i0, jj + j0)
    k = int(np.argmin(np.hypot(x - position[0], z - position[2])))
    if math.hypot(x[k] - position[0], z[k] - position[2]) > SNAP_DISTANCE:
        return position
    return np.array([x[k], position[1], z[k]])


def ground_truth_waypoints(scene: Scene, position: np.ndarray, heading: float) -> np.ndarray:
    """Ground-truth waypoints around an agent, as ``(K, 2)`` (relative heading, distance)."""
    position = ray_origin(scene, np.asarray(position, dtype=np.float64))
    prof = free_profile(scene, position, heading)
    # Circular smoothing, then local maxima of the reach.
    kernel = np.array([1, 2, 3, 2, 1], dtype=float) / 9.0
    padded = np.concatenate([prof[-2:], prof, prof[:2]])
    smooth = np.convolve(padded, kernel, mode="valid")
    left, right = np.roll(smooth, 1), np.roll(smooth, -1)
    peaks = np.flatnonzero((smooth >= left) & (smooth > right) & (prof >= MIN_REACH))
    grid = scene.navigability()
    p = position[[0, 2]]
    cands = []
    for k in peaks:
        rel = float(angle_of(k))
        dist = float(max(min(prof[k] - BACKOFF, MAX_DISTANCE), DISTANCE_STEP))
        # The ray samples can slip past a grazed cell: back off until the exact line test agrees.
        while dist > DISTANCE_STEP and not segments_free(grid, p, (p + relative_xz(heading, rel, dist))[None])[0]:
            dist -= 0.1
        if dist >= MIN_REACH - BACKOFF:
            cands.append((rel, dist, float(prof[k])))
    # Doorways in a straight free line within reach: people aim for them.
    for d in scene.doorways:
        v = np.array(d.center) - p
        dist = float(np.hypot(*v))
        if 0.3 < dist <= MAX_DISTANCE and segments_free(grid, p, np.array(d.center)[None])[0]:
            rel = math.atan2(-v[0], -v[1]) - heading
            cands.append((rel % (2 * math.pi), dist, MAX_DISTANCE + 1.0))  # doorways win the merge
    if not cands:
        return np.zeros((0, 2))
    cands.sort(key=lambda c: -c[2])
    kept: list[tuple[float, float]] = []
    for rel, dist, _ in cands:
        xy = relative_xz(0.0, rel, dist)
        if all(np.hypot(*(xy - relative_xz(0.0, r2, d2))) >= MERGE_RADIUS for r2, d2 in kept):
            kept.append((rel % (2 * math.pi), dist))
    return np.array(kept)


def target_heatmap(waypoints: np.ndarray, sigma_angle: float = 2.0, sigma_distance: float = 1.0) -> np.ndarray:
    """Gaussian-blurred ``(120, 12)`` target map of ground-truth waypoints (max 1 at each)."""
    k = np.arange(NUM_ANGLES)[:, None]
    i = np.arange(NUM_DISTANCES)[None, :]
    out = np.zeros((NUM_ANGLES, NUM_DISTANCES))
    for rel, dist in np.asarray(waypoints).reshape(-1, 2):
        ka = rel / (2 * math.pi / NUM_ANGLES)
        da = np.abs(k - ka)
        da = np.minimum(da, NUM_ANGLES - da)  # the angle axis wraps around
        di = i - (dist / DISTANCE_STEP - 1)
        out = np.maximum(out, np.exp(-0.5 * ((da / sigma_angle) ** 2 + (di / sigma_distance) ** 2)))
    return out


def nms(heatmap: np.ndarray, max_candidates: int = 5, angle_radius: int = 7, distance_radius: int = 12) -> np.ndarray:
    """Keep the strongest cells, suppressing neighbours; ``(<=K, 3)`` (relative heading, distance, score).

    The angle axis wraps around (BG-CMA pads it circularly); a kept cell suppresses every cell
    within ``angle_radius`` angle bins (and ``distance_radius`` distance bins).
    """
    h = np.array(heatmap, dtype=np.float64, copy=True)
    out = []
    for _ in range(max_candidates):
        k, i = np.unravel_index(int(np.argmax(h)), h.shape)
        if not np.isfinite(h[k, i]) or h[k, i] <= 0:
            break
        out.append((float(angle_of(k)), float(distance_of(i)), float(heatmap[k, i])))
        ks = np.arange(k - angle_radius, k + angle_radius + 1) % NUM_ANGLES
        i0, i1 = max(i - distance_radius, 0), min(i + distance_radius + 1, NUM_DISTANCES)
        h[np.ix_(ks, np.arange(i0, i1))] = -np.inf
    return np.array(out).reshape(-1, 3)


def nms_batch(heatmaps: np.ndarray, max_candidates: int = 5, angle_radius: int = 7, distance_radius: int = 12):
    """:func:`nms` of ``(N, 120, 12)`` heatmaps at once: ``(N, K)`` headings, distances, scores and the valid mask.

    Row ``i``'s first ``mask[i].sum()`` entries are ``nms(heatmaps[i], ...)``'s rows, in its order.
    """
    h = np.array(heatmaps, dtype=np.float64, copy=True)
    n = len(h)
    flat = h.reshape(n, -1)
    rows = np.arange(n)
    heading, distance, score = (np.zeros((n, max_candidates)) for _ in range(3))
    mask = np.zeros((n, max_candidates), dtype=bool)
    alive = np.ones(n, dtype=bool)
    ks_all, is_all = np.arange(NUM_ANGLES), np.arange(NUM_DISTANCES)
    for j in range(max_candidates):
        best = flat.argmax(axis=1)
        k, i = np.divmod(best, NUM_DISTANCES)
        value = flat[rows, best]
        alive &= np.isfinite(value) & (value > 0)  # a row that stops once keeps nothing more
        heading[:, j], distance[:, j] = angle_of(k), distance_of(i)
        score[:, j], mask[:, j] = heatmaps.reshape(n, -1)[rows, best], alive
        da = np.abs(ks_all[None, :] - k[:, None])
        near_a = np.minimum(da, NUM_ANGLES - da) <= angle_radius  # (N, 120), the angle axis wraps
        near_i = np.abs(is_all[None, :] - i[:, None]) <= distance_radius  # (N, 12)
        h[near_a[:, :, None] & near_i[:, None, :]] = -np.inf
    return np.where(mask, heading, 0.0), np.where(mask, distance, 0.0), np.where(mask, score, 0.0), mask


def waypoint_metrics(scene: Scene, position: np.ndarray, heading: float, predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """BG-CMA's waypoint metrics for one pose.

    Returns:
        ``open_space``: share of predicted waypoints on free cells reachable in a straight line;
        ``nearest_gt``: mean distance (m) from each prediction to its nearest ground truth;
        ``chamfer``: symmetric Chamfer distance (m) between the two point sets.
    """
    grid = scene.navigability()
    p = position[[0, 2]]
    pred = p + relative_xz(heading, predicted[:, 0], predicted[:, 1]) if len(predicted) else np.zeros((0, 2))
    gt = p + relative_xz(heading, truth[:, 0], truth[:, 1]) if len(truth) else np.zeros((0, 2))
    out = {"open_space": float("nan"), "nearest_gt": float("nan"), "chamfer": float("nan")}
    if len(pred):
        out["open_space"] = float(np.mean(segments_free(grid, p, pred)))
    if len(pred) and len(gt):
        d = np.hypot(*(pred[:, None, :] - gt[None, :, :]).transpose(2, 0, 1))
        out["nearest_gt"] = float(d.min(axis=1).mean())
        out["chamfer"] = float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))
    return out
