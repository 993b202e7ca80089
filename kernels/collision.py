"""Batched circle-versus-boxes queries: clearance at a point and time of impact of a move.

For each query ``q`` (an agent disc of radius ``r`` at ``p`` moving by ``m``):

- ``clearance[q]``: the distance from ``p`` to the nearest obstacle footprint (0 inside one);
  the position is free when ``clearance >= r``;
- ``toi[q]``: the largest ``t`` in ``[0, 1]`` such that the disc at ``p + s m`` stays clear
  for every ``s <= t`` (1 when the whole move is free). A disc already touching a box may
  move away from it or along it.

Obstacles (``boxes[k] = cx, cz, hx, hz, cos(yaw), sin(yaw), y0, y1``) of all scenes are
concatenated; ``ranges[s] = (first, count)`` selects scene ``s``'s boxes. A query's
``band[q] = (lo, hi)`` is the height range of the agent's body that collides (in a building, from
the climb limit above its feet to its height); a box counts when ``y1 > lo`` and ``y0 < hi``. A
house of one floor registers its obstacles with an unbounded height, so each counts. Every query
tests every box of its scene: a house has ~200 obstacles, so a grid would not pay for itself here.
"""

import taichi as ti

BIG = 1e30


@ti.func
def _box_distance(lx: ti.f32, lz: ti.f32, hx: ti.f32, hz: ti.f32) -> ti.f32:
    qx = ti.abs(lx) - hx
    qz = ti.abs(lz) - hz
    return ti.sqrt(ti.max(qx, 0.0) ** 2 + ti.max(qz, 0.0) ** 2)


@ti.func
def _slab_entry(o: ti.f32, d: ti.f32, lo: ti.f32, hi: ti.f32):
    t0 = -BIG
    t1 = BIG
    if ti.abs(d) < 1e-12:
        if o < lo or o > hi:
            t0 = BIG
            t1 = -BIG
    else:
        a = (lo - o) / d
        b = (hi - o) / d
        t0 = ti.min(a, b)
        t1 = ti.max(a, b)
    return t0, t1


@ti.func
def _rect_entry(ox: ti.f32, oz: ti.f32, dx: ti.f32, dz: ti.f32, hx: ti.f32, hz: ti.f32) -> ti.f32:
    ax0, ax1 = _slab_entry(ox, dx, -hx, hx)
    az0, az1 = _slab_entry(oz, dz, -hz, hz)
    t0 = ti.max(ax0, az0)
    t1 = ti.min(ax1, az1)
    out = BIG
    if t0 <= t1 and t1 >= 0.0:
        out = t0
    return out


@ti.func
def _circle_entry(ox: ti.f32, oz: ti.f32, dx: ti.f32, dz: ti.f32, cx: ti.f32, cz: ti.f32, r: ti.f32) -> ti.f32:
    fx = ox - cx
    fz = oz - cz
    a = dx * dx + dz * dz
    b = 2.0 * (fx * dx + fz * dz)
    c = fx * fx + fz * fz - r * r
    disc = b * b - 4.0 * a * c
    out = BIG
    if a > 1e-20 and disc >= 0.0:
        out = (-b - ti.sqrt(disc)) / (2.0 * a)
    return out


@ti.kernel
def sweep_circles(
    scene_idx: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.f32, ndim=2),
    move: ti.types.ndarray(dtype=ti.f32, ndim=2),
    radius: ti.f32,
    boxes: ti.types.ndarray(dtype=ti.f32, ndim=2),
    ranges: ti.types.ndarray(dtype=ti.i32, ndim=2),
    band: ti.types.ndarray(dtype=ti.f32, ndim=2),
    clearance: ti.types.ndarray(dtype=ti.f32, ndim=1),
    toi: ti.types.ndarray(dtype=ti.f32, ndim=1),
):
    for q in range(start.shape[0]):
        s = scene_idx[q]
        px = start[q, 0]
        pz = start[q, 1]
        mx = move[q, 0]
        mz = move[q, 1]
        best_clear = BIG
        best_t = 1.0
        for k in range(ranges[s, 0], ranges[s, 0] + ranges[s, 1]):
            # Only the boxes that meet the body's heights (a house of one floor: every box).
            if boxes[k, 7] > band[q, 0] and boxes[k, 6] < band[q, 1]:
                co = boxes[k, 4]
                si = boxes[k, 5]
                hx = boxes[k, 2]
                hz = boxes[k, 3]
                ox = px - boxes[k, 0]
                oz = pz - boxes[k, 1]
                lx = co * ox - si * oz
                lz = si * ox + co * oz
                ldx = co * mx - si * mz
                ldz = si * mx + co * mz
                dist = _box_distance(lx, lz, hx, hz)
                best_clear = ti.min(best_clear, dist)
                t = BIG
                if dist < radius + 1e-4:
                    # Touching or overlapping already: only a move that brings it closer is blocked.
                    e = 1e-4
                    ahead = _box_distance(lx + ldx * e, lz + ldz * e, hx, hz)
                    if ahead < dist:
                        t = 0.0
                else:
                    # Entry into the box grown by the radius (a rounded rectangle).
                    t = ti.min(t, _rect_entry(lx, lz, ldx, ldz, hx + radius, hz))
                    t = ti.min(t, _rect_entry(lx, lz, ldx, ldz, hx, hz + radius))
                    for cxs in ti.static((-1.0, 1.0)):
                        for czs in ti.static((-1.0, 1.0)):
                            t = ti.min(t, _circle_entry(lx, lz, ldx, ldz, cxs * hx, czs * hz, radius))
                    if t < 0.0:
                        t = BIG  # entries behind the start (exits) do not block
                best_t = ti.min(best_t, ti.max(t, 0.0))
        clearance[q] = best_clear
        toi[q] = best_t
