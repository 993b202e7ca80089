"""2.5D column raycaster: RGB, z-depth and instance ids for a batch of pinhole cameras.

The camera never pitches, so each image column is a vertical plane and its rays share one 2D
direction. A thread owns one column of one image: it walks the scene's uniform 2D grid front to
back once (Amanatides-Woo DDA, parameterised by the forward distance ``f``, which *is* the
z-depth), tests the boxes listed in each cell, and fills rows from the box's faces:

- the side face the column enters at ``f_in`` covers the rows whose height at ``f_in`` lies in
  ``[y0, y1]``; its z-depth is ``f_in`` for every row;
- the top face (camera above it) covers the rows whose ray meets ``y = y1`` for ``f`` in
  ``[f_in, f_out]``; likewise the bottom face when the camera is below.

The image is a z-buffer seeded with the floor (``y = 0``) and ceiling planes (in a building of
several floors: the ground floor and the top ceiling; the slabs between floors are *global*
boxes, drawn for every column before the walk, and their faces are shaded as floor and ceiling). It lives in
column-major scratch buffers (one contiguous run of ``H`` entries per image column, so a column's
pixels stay in L1 while it is drawn); the outputs are written once, at the end. The per-pixel
arrays (outputs and scratch) are passed flat and indexed with offsets kept here: Taichi's
multi-dimensional ndarray indexing recomputes each access's strides, and the flat form renders
about 1.4 times faster with the same output. A box is handled
in the cell where the column enters it, so each face is drawn once; the walk stops after the
cell where a wall spanning the camera's storey was hit, since nothing behind it can show: every
ray above or below the wall met the storey's slab or floor first, unless the column passes over
a stairwell opening before the wall (then the walk goes on). Floors and ceilings
are shaded last, from the material of the room whose rectangle holds the hit point.

Packed scene arrays (built by ``tinav.render``; ``S`` scenes concatenated):

- ``fmeta[s]``: grid origin x, z, cell size, top ceiling height, house width, house depth, unused x2;
- ``imeta[s]``: prim offset, cell offset, item offset, room count, grid cols, grid rows, unused x2,
  room (material) offset, global prim start (local to the scene), global prim count, level offset,
  level count, opening offset, opening count;
- ``prims[p]``: cx, cz, hx, hz, cos(yaw), sin(yaw), y0, y1, r, g, b, storey flag (``k + 1`` for a
  wall that spans storey ``k`` from floor to ceiling, else 0), top-face mark, bottom-face mark
  (0, or the floor / ceiling mark its face is shaded as);
- ``psem[p]``: instance id (0 for walls);
- ``cell_start[c]``/``cell_items[k]``: CSR lists of prim indices (local to the scene) per cell;
- ``mats[m]``: floor r, g, b, floor_alt r, g, b, tile, ceiling r, g, b, then the room rectangle
  x0, z0, x1, z1, and the room's floor (level);
- ``levels[l]``: a storey's floor and ceiling heights;
- ``opens[o]``: a stairwell opening's rectangle x0, z0, x1, z1.

Marks: a z-buffer entry that is a floor or a ceiling holds ``-1 - 2 k`` (floor of level ``k``) or
``-2 - 2 k`` (its ceiling); ``FLOOR_MARK`` and ``CEIL_MARK`` are level 0's.
"""

import taichi as ti

NEAR = 1e-3
# Light: a fixed direction, with an ambient floor; shade = AMBIENT + DIFFUSE * max(0, n . L).
LIGHT = (0.3, 0.8, 0.5)
AMBIENT = 0.6
DIFFUSE = 0.4
# Distance attenuation of colour: max(FOG_MIN, 1 - FOG * depth).
FOG = 0.035
FOG_MIN = 0.5
FLOOR_MARK = -1
CEIL_MARK = -2
INF = 1e30


@ti.func
def shade(base_r: ti.f32, base_g: ti.f32, base_b: ti.f32, nx: ti.f32, ny: ti.f32, nz: ti.f32, depth: ti.f32):
    inv = 1.0 / ti.sqrt(LIGHT[0] ** 2 + LIGHT[1] ** 2 + LIGHT[2] ** 2)
    lam = ti.max(0.0, (nx * LIGHT[0] + ny * LIGHT[1] + nz * LIGHT[2]) * inv)
    k = (AMBIENT + DIFFUSE * lam) * ti.max(FOG_MIN, 1.0 - FOG * depth)
    return ti.Vector([ti.min(base_r * k, 255.0), ti.min(base_g * k, 255.0), ti.min(base_b * k, 255.0)])


@ti.func
def _in_room(mats: ti.template(), k: ti.i32, x: ti.f32, z: ti.f32, level: ti.i32) -> ti.i32:
    return mats[k, 10] <= x and x <= mats[k, 12] and mats[k, 11] <= z and z <= mats[k, 13] and ti.cast(mats[k, 14], ti.i32) == level


@ti.func
def plane_color(
    mats: ti.template(), imeta: ti.template(), fmeta: ti.template(), s: ti.i32, x: ti.f32, z: ti.f32, mark: ti.i32, d: ti.f32, hint: ti.i32
):
    # The room of the mark's floor whose rectangle holds the hit point (clamped into the house: a
    # floor point under an exterior wall belongs to the room inside it). Neighbouring pixels of a
    # column are mostly in the same room, so the caller's hint is tried first.
    cx = ti.min(ti.max(x, 0.0), fmeta[s, 4])
    cz = ti.min(ti.max(z, 0.0), fmeta[s, 5])
    level = (-mark - 1) // 2
    moff = imeta[s, 8]
    q = hint
    if not _in_room(mats, hint, cx, cz, level):
        q = moff
        for r in range(imeta[s, 3]):
            if _in_room(mats, moff + r, cx, cz, level):
                q = moff + r
                break
    col = ti.Vector([0.0, 0.0, 0.0])
    if (-mark - 1) % 2 == 0:
        tile = mats[q, 6]
        parity = (ti.cast(ti.floor(x / tile), ti.i32) + ti.cast(ti.floor(z / tile), ti.i32)) & 1
        if parity == 0:
            col = shade(mats[q, 0], mats[q, 1], mats[q, 2], 0.0, 1.0, 0.0, d)
        else:
            col = shade(mats[q, 3], mats[q, 4], mats[q, 5], 0.0, 1.0, 0.0, d)
    else:
        col = shade(mats[q, 7], mats[q, 8], mats[q, 9], 0.0, -1.0, 0.0, d)
    return col, q


@ti.func
def _pack(col) -> ti.u32:
    return ti.cast(col[0], ti.u32) | (ti.cast(col[1], ti.u32) << 8) | (ti.cast(col[2], ti.u32) << 16)


@ti.func
def _row_of(yc: ti.f32, tan_v: ti.f32, H: ti.i32) -> ti.f32:
    # Inverse of yc(i) = (1 - (2 i + 1) / H) * tan_v, as a real row coordinate.
    return (H * (1.0 - yc / tan_v) - 1.0) * 0.5


@ti.func
def _draw_box(
    prims: ti.template(),
    psem: ti.template(),
    p: ti.i32,
    px: ti.f32,
    pz: ti.f32,
    cy: ti.f32,
    dx: ti.f32,
    dz: ti.f32,
    f_lo: ti.f32,
    f_hi: ti.f32,
    ceil_h: ti.f32,
    tan_v: ti.f32,
    H: ti.i32,
    qb: ti.i32,
    zbuf: ti.template(),
    zsem: ti.template(),
    zcol: ti.template(),
    with_rgb: ti.template(),
):
    """Draw box ``p``'s faces into one column if the column enters it at a forward distance in ``[f_lo, f_hi]``.

    Returns ``(drawn, f_in)``: whether it was drawn, and where the column enters it.
    """
    co = prims[p, 4]
    si = prims[p, 5]
    ox = px - prims[p, 0]
    oz = pz - prims[p, 1]
    # Into the box frame (inverse yaw rotation).
    lox = co * ox - si * oz
    loz = si * ox + co * oz
    ldx = co * dx - si * dz
    ldz = si * dx + co * dz
    hx = prims[p, 2]
    hz = prims[p, 3]
    tx0 = -INF
    tx1 = INF
    tz0 = -INF
    tz1 = INF
    miss = False
    if ti.abs(ldx) < 1e-12:
        if ti.abs(lox) > hx:
            miss = True
    else:
        a = (-hx - lox) / ldx
        b = (hx - lox) / ldx
        tx0 = ti.min(a, b)
        tx1 = ti.max(a, b)
    if ti.abs(ldz) < 1e-12:
        if ti.abs(loz) > hz:
            miss = True
    else:
        a = (-hz - loz) / ldz
        b = (hz - loz) / ldz
        tz0 = ti.min(a, b)
        tz1 = ti.max(a, b)
    f_in = ti.max(tx0, tz0)
    f_out = ti.min(tx1, tz1)
    drawn = False
    if not (miss or f_in >= f_out or f_out <= NEAR):
        f_first = ti.max(f_in, NEAR)
        if not (f_first < f_lo - 1e-4 or f_first >= f_hi + 1e-4):
            drawn = True
            y0 = ti.max(prims[p, 6], 0.0)
            y1 = ti.min(prims[p, 7], ceil_h)
            sid = psem[p]
            br = prims[p, 8]
            bg = prims[p, 9]
            bb = prims[p, 10]
            top_mark = ti.cast(prims[p, 12], ti.i32)
            bottom_mark = ti.cast(prims[p, 13], ti.i32)
            # Side face.
            if f_in > NEAR:
                lnx = 0.0
                lnz = 0.0
                if tx0 > tz0:
                    lnx = -1.0 if ldx > 0 else 1.0
                else:
                    lnz = -1.0 if ldz > 0 else 1.0
                wnx = co * lnx + si * lnz
                wnz = -si * lnx + co * lnz
                col = shade(br, bg, bb, wnx, 0.0, wnz, f_in)
                packed = _pack(col)
                lo = ti.max(ti.cast(ti.ceil(_row_of((y1 - cy) / f_in, tan_v, H)), ti.i32), 0)
                hi = ti.min(ti.cast(ti.floor(_row_of((y0 - cy) / f_in, tan_v, H)), ti.i32), H - 1)
                for i in range(lo, hi + 1):
                    if f_in < zbuf[qb + i]:
                        zbuf[qb + i] = f_in
                        zsem[qb + i] = sid
                        if ti.static(with_rgb):
                            zcol[qb + i] = packed
            # Top face, seen from above (a slab's is a floor: its mark, shaded at the end).
            if y1 < cy:
                lo = ti.max(ti.cast(ti.ceil(_row_of((y1 - cy) / f_out, tan_v, H)), ti.i32), 0)
                hi = ti.min(ti.cast(ti.floor(_row_of((y1 - cy) / f_first, tan_v, H)), ti.i32), H - 1)
                for i in range(lo, hi + 1):
                    yc = (1.0 - (2.0 * i + 1.0) / H) * tan_v
                    f = (y1 - cy) / yc
                    if f < zbuf[qb + i]:
                        zbuf[qb + i] = f
                        if top_mark != 0:
                            zsem[qb + i] = top_mark
                        else:
                            zsem[qb + i] = sid
                            if ti.static(with_rgb):
                                zcol[qb + i] = _pack(shade(br, bg, bb, 0.0, 1.0, 0.0, f))
            # Bottom face, seen from below (a slab's is a ceiling).
            if y0 > cy:
                lo = ti.max(ti.cast(ti.ceil(_row_of((y0 - cy) / f_first, tan_v, H)), ti.i32), 0)
                hi = ti.min(ti.cast(ti.floor(_row_of((y0 - cy) / f_out, tan_v, H)), ti.i32), H - 1)
                for i in range(lo, hi + 1):
                    yc = (1.0 - (2.0 * i + 1.0) / H) * tan_v
                    f = (y0 - cy) / yc
                    if f < zbuf[qb + i]:
                        zbuf[qb + i] = f
                        if bottom_mark != 0:
                            zsem[qb + i] = bottom_mark
                        else:
                            zsem[qb + i] = sid
                            if ti.static(with_rgb):
                                zcol[qb + i] = _pack(shade(br, bg, bb, 0.0, -1.0, 0.0, f))
    return drawn, f_in


@ti.func
def _rect_entry(px: ti.f32, pz: ti.f32, dx: ti.f32, dz: ti.f32, x0: ti.f32, z0: ti.f32, x1: ti.f32, z1: ti.f32) -> ti.f32:
    """The forward distance at which a column's 2D ray enters an axis-aligned rectangle (0 inside it; INF: never)."""
    t0 = -INF
    t1 = INF
    miss = False
    if ti.abs(dx) < 1e-12:
        if px < x0 or px > x1:
            miss = True
    else:
        a = (x0 - px) / dx
        b = (x1 - px) / dx
        t0 = ti.max(t0, ti.min(a, b))
        t1 = ti.min(t1, ti.max(a, b))
    if ti.abs(dz) < 1e-12:
        if pz < z0 or pz > z1:
            miss = True
    else:
        a = (z0 - pz) / dz
        b = (z1 - pz) / dz
        t0 = ti.max(t0, ti.min(a, b))
        t1 = ti.min(t1, ti.max(a, b))
    out = INF
    if not miss and t0 <= t1 and t1 >= 0.0:
        out = ti.max(t0, 0.0)
    return out


@ti.kernel
def render_columns(
    scene_idx: ti.types.ndarray(dtype=ti.i32, ndim=1),
    pose: ti.types.ndarray(dtype=ti.f32, ndim=2),
    fmeta: ti.types.ndarray(dtype=ti.f32, ndim=2),
    imeta: ti.types.ndarray(dtype=ti.i32, ndim=2),
    prims: ti.types.ndarray(dtype=ti.f32, ndim=2),
    psem: ti.types.ndarray(dtype=ti.i32, ndim=1),
    cell_start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    cell_items: ti.types.ndarray(dtype=ti.i32, ndim=1),
    mats: ti.types.ndarray(dtype=ti.f32, ndim=2),
    levels: ti.types.ndarray(dtype=ti.f32, ndim=2),
    opens: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rgb: ti.types.ndarray(dtype=ti.u8, ndim=1),
    depth: ti.types.ndarray(dtype=ti.f32, ndim=1),
    sem: ti.types.ndarray(dtype=ti.i32, ndim=1),
    zbuf: ti.types.ndarray(dtype=ti.f32, ndim=1),
    zsem: ti.types.ndarray(dtype=ti.i32, ndim=1),
    zcol: ti.types.ndarray(dtype=ti.u32, ndim=1),
    H: ti.i32,
    W: ti.i32,
    tan_h: ti.f32,
    tan_v: ti.f32,
    max_depth: ti.f32,
    with_rgb: ti.template(),
):
    # Flat layouts: rgb[((n * H + i) * W + j) * 3 + c], depth and sem[(n * H + i) * W + j],
    # scratch[(n * W + j) * H + i].
    N = depth.shape[0] // (H * W)
    # Chunks of 256 consecutive columns per thread: neighbouring columns share cache lines.
    ti.loop_config(block_dim=256)
    for n, j in ti.ndrange(N, W):
        s = scene_idx[n]
        qb = (n * W + j) * H  # this column's first entry in the column-major scratch buffers
        px = pose[n, 0]
        pz = pose[n, 1]
        cy = pose[n, 2]
        ch = ti.cos(pose[n, 3])
        sh = ti.sin(pose[n, 3])
        xc = ((j + 0.5) / W * 2.0 - 1.0) * tan_h
        # Horizontal ray per unit of forward distance: right * xc + forward.
        dx = xc * ch - sh
        dz = -xc * sh - ch
        ceil_h = fmeta[s, 3]
        n_levels = imeta[s, 12]
        top_mark = CEIL_MARK - 2 * (n_levels - 1)  # the top floor's ceiling

        # --- seed the z-buffer with the ground floor and the top ceiling ------------------
        for i in range(H):
            yc = (1.0 - (2.0 * i + 1.0) / H) * tan_v
            d = INF
            mark = FLOOR_MARK
            if yc < 0.0:
                d = cy / -yc
            elif yc > 0.0:
                d = (ceil_h - cy) / yc
                mark = top_mark
            zbuf[qb + i] = d
            zsem[qb + i] = mark

        # --- the camera's storey, and how far the column runs before it passes over an opening
        cam_level = -1
        loff = imeta[s, 11]
        for lv in range(n_levels):
            if levels[loff + lv, 0] <= cy and cy <= levels[loff + lv, 1]:
                cam_level = lv
        f_open = INF
        ooff = imeta[s, 13]
        for o in range(imeta[s, 14]):
            e = _rect_entry(px, pz, dx, dz, opens[ooff + o, 0], opens[ooff + o, 1], opens[ooff + o, 2], opens[ooff + o, 3])
            f_open = ti.min(f_open, e)

        # --- the global boxes (slabs), then the grid front to back ------------------------
        gx0 = fmeta[s, 0]
        gz0 = fmeta[s, 1]
        cell = fmeta[s, 2]
        poff = imeta[s, 0]
        for g in range(imeta[s, 10]):
            _draw_box(prims, psem, poff + imeta[s, 9] + g, px, pz, cy, dx, dz, -INF, INF, ceil_h, tan_v, H, qb, zbuf, zsem, zcol, with_rgb)
        coff = imeta[s, 1]
        ioff = imeta[s, 2]
        ncx = imeta[s, 4]
        ncz = imeta[s, 5]
        ix = ti.cast(ti.floor((px - gx0) / cell), ti.i32)
        iz = ti.cast(ti.floor((pz - gz0) / cell), ti.i32)
        step_x = 1 if dx > 0 else -1
        step_z = 1 if dz > 0 else -1
        t_dx = INF
        t_mx = INF
        if ti.abs(dx) > 1e-12:
            t_dx = cell / ti.abs(dx)
            t_mx = ((ix + (1 if dx > 0 else 0)) * cell + gx0 - px) / dx
        t_dz = INF
        t_mz = INF
        if ti.abs(dz) > 1e-12:
            t_dz = cell / ti.abs(dz)
            t_mz = ((iz + (1 if dz > 0 else 0)) * cell + gz0 - pz) / dz
        f_enter = 0.0
        done = False
        steps = 0
        while not done and ix >= 0 and ix < ncx and iz >= 0 and iz < ncz and steps < ncx + ncz + 4:
            steps += 1
            f_exit = ti.min(t_mx, t_mz)
            c = coff + iz * ncx + ix
            hit_full = False
            for k in range(cell_start[c], cell_start[c + 1]):
                p = poff + cell_items[ioff + k]
                # Handle the box only in the cell where the column enters it.
                drawn, f_in = _draw_box(
                    prims, psem, p, px, pz, cy, dx, dz, f_enter, f_exit, ceil_h, tan_v, H, qb, zbuf, zsem, zcol, with_rgb
                )
                if drawn and f_in > NEAR and ti.cast(prims[p, 11], ti.i32) == cam_level + 1 and f_in < f_open:
                    hit_full = True
            if hit_full:
                done = True
            else:
                f_enter = f_exit
                if t_mx < t_mz:
                    t_mx += t_dx
                    ix += step_x
                else:
                    t_mz += t_dz
                    iz += step_z

        # --- floor and ceiling colours, depth clipping ------------------------------------
        hint = imeta[s, 8]
        o = n * H * W + j  # pixel (n, 0, j); one image row is W pixels further
        for i in range(H):
            d = zbuf[qb + i]
            m = zsem[qb + i]
            if ti.static(with_rgb):
                packed_col = ti.u32(0)
                if m < 0:
                    col, hint = plane_color(mats, imeta, fmeta, s, px + d * dx, pz + d * dz, m, d, hint)
                    packed_col = _pack(col)
                else:
                    packed_col = zcol[qb + i]
                rgb[3 * o] = ti.cast(packed_col & 0xFF, ti.u8)
                rgb[3 * o + 1] = ti.cast((packed_col >> 8) & 0xFF, ti.u8)
                rgb[3 * o + 2] = ti.cast((packed_col >> 16) & 0xFF, ti.u8)
            sem[o] = ti.max(m, 0)
            depth[o] = ti.min(d, max_depth)
            o += W
