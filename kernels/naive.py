"""Naive per-pixel 3D raycaster: every pixel tests every box. The benchmark's baseline.

Same scene arrays, outputs and shading as ``raycast.render_columns``, but no 2D grid, no column
coherence, no early exit and the outputs indexed as ``(N, H, W[, 3])`` arrays: the design a first
attempt would take.
"""

import taichi as ti

from tinav.kernels.raycast import CEIL_MARK, FLOOR_MARK, INF, NEAR, plane_color, shade


@ti.kernel
def render_pixels(
    scene_idx: ti.types.ndarray(dtype=ti.i32, ndim=1),
    pose: ti.types.ndarray(dtype=ti.f32, ndim=2),
    fmeta: ti.types.ndarray(dtype=ti.f32, ndim=2),
    imeta: ti.types.ndarray(dtype=ti.i32, ndim=2),
    prims: ti.types.ndarray(dtype=ti.f32, ndim=2),
    psem: ti.types.ndarray(dtype=ti.i32, ndim=1),
    prim_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
    mats: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rgb: ti.types.ndarray(dtype=ti.u8, ndim=4),
    depth: ti.types.ndarray(dtype=ti.f32, ndim=3),
    sem: ti.types.ndarray(dtype=ti.i32, ndim=3),
    tan_h: ti.f32,
    tan_v: ti.f32,
    max_depth: ti.f32,
):
    N = depth.shape[0]
    H = depth.shape[1]
    W = depth.shape[2]
    for n, i, j in ti.ndrange(N, H, W):
        s = scene_idx[n]
        px = pose[n, 0]
        pz = pose[n, 1]
        cy = pose[n, 2]
        ch = ti.cos(pose[n, 3])
        sh = ti.sin(pose[n, 3])
        xc = ((j + 0.5) / W * 2.0 - 1.0) * tan_h
        yc = (1.0 - (2.0 * i + 1.0) / H) * tan_v
        dx = xc * ch - sh
        dz = -xc * sh - ch
        ceil_h = fmeta[s, 3]
        best = INF
        bid = FLOOR_MARK
        col = ti.Vector([0.0, 0.0, 0.0])
        if yc < 0.0:
            best = cy / -yc
        elif yc > 0.0:
            best = (ceil_h - cy) / yc
            bid = CEIL_MARK
        poff = imeta[s, 0]
        for q in range(prim_count[s]):
            p = poff + q
            co = prims[p, 4]
            si = prims[p, 5]
            ox = px - prims[p, 0]
            oz = pz - prims[p, 1]
            lo = ti.Vector([co * ox - si * oz, cy, si * ox + co * oz])
            ld = ti.Vector([co * dx - si * dz, yc, si * dx + co * dz])
            bmin = ti.Vector([-prims[p, 2], ti.max(prims[p, 6], 0.0), -prims[p, 3]])
            bmax = ti.Vector([prims[p, 2], ti.min(prims[p, 7], ceil_h), prims[p, 3]])
            t0 = -INF
            t1 = INF
            axis = 0
            sign = 1.0
            ok = True
            for a in ti.static(range(3)):
                if ti.abs(ld[a]) < 1e-12:
                    if lo[a] < bmin[a] or lo[a] > bmax[a]:
                        ok = False
                else:
                    ta = (bmin[a] - lo[a]) / ld[a]
                    tb = (bmax[a] - lo[a]) / ld[a]
                    if ta > tb:
                        ta, tb = tb, ta
                    if ta > t0:
                        t0 = ta
                        axis = a
                        sign = -1.0 if ld[a] > 0 else 1.0
                    t1 = ti.min(t1, tb)
            if ok and t0 < t1 and t0 > NEAR and t0 < best:
                best = t0
                bid = psem[p]
                ln = ti.Vector([0.0, 0.0, 0.0])
                ln[axis] = sign
                col = shade(prims[p, 8], prims[p, 9], prims[p, 10], co * ln[0] + si * ln[2], ln[1], -si * ln[0] + co * ln[2], t0)
        if bid < 0:
            col, _ = plane_color(mats, imeta, fmeta, s, px + best * dx, pz + best * dz, bid, best, imeta[s, 8])
            bid = 0
        depth[n, i, j] = ti.min(best, max_depth)
        sem[n, i, j] = bid
        rgb[n, i, j, 0] = ti.cast(col[0], ti.u8)
        rgb[n, i, j, 1] = ti.cast(col[1], ti.u8)
        rgb[n, i, j, 2] = ti.cast(col[2], ti.u8)
