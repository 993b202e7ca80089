"""A plain-numpy reference renderer for tinav scenes, used to test :class:`tinav.render.Renderer`.

It shares no code with ``tinav.render`` or ``tinav.kernels.raycast``: it casts one ray per pixel
(the pixel centre) and intersects it analytically, in float64, with the floor plane ``y = 0``,
the ceiling plane ``y = scene.ceiling_height`` and every box of the scene (walls and object
parts) with a 3D slab test in the box's own frame. It is slow-but-obvious: a Python loop over
boxes, numpy over all pixels at once.

Conventions (the spec the kernel implements too):

- Habitat frame, ``y`` up. Heading ``theta``: 0 looks along ``-z``, positive turns left.
  ``forward = (-sin, 0, -cos)``, ``right = (cos, 0, -sin)``, ``up = (0, 1, 0)``.
- Pixel ``(i, j)``: ``x_c = ((j + 0.5) / W * 2 - 1) tan_h``, ``y_c = (1 - (2 i + 1) / H) tan_v``
  with ``tan_v = tan_h H / W``; ray ``d = right x_c + up y_c + forward``, so the ray parameter
  ``t`` is the z-depth.
- Hits with ``t <= NEAR`` are ignored. Depth is clipped to ``[0, max_depth]``; shading uses the
  unclipped ``t``.
- Shading: ``base * (0.6 + 0.4 max(0, n . L)) * max(0.5, 1 - 0.035 t)``, clipped at 255 and
  truncated to uint8.
"""

from __future__ import annotations

import math

import numpy as np

NEAR = 1e-3
# The spec's colours of a building's stairs, railings and slab edges, and the slab thickness.
STEP_COLOR = (168, 140, 110)
RAILING_COLOR = (90, 80, 72)
SLAB_COLOR = (200, 196, 188)
SLAB = 0.2
LIGHT = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
AMBIENT = 0.6
DIFFUSE = 0.4
FOG = 0.035
FOG_MIN = 0.5

# Surface kinds in the returned ``kind`` map.
KIND_NONE = -1
KIND_FLOOR = 0
KIND_CEILING = 1
KIND_BOX = 2


def camera_rays(width: int, height: int, hfov: float, heading: float) -> np.ndarray:
    """Return the ``(H, W, 3)`` unnormalised world ray directions (unit forward component)."""
    tan_h = math.tan(math.radians(hfov) / 2)
    tan_v = tan_h * height / width
    j = np.arange(width, dtype=np.float64)
    i = np.arange(height, dtype=np.float64)
    xc = ((j + 0.5) / width * 2.0 - 1.0) * tan_h  # (W,)
    yc = (1.0 - (2.0 * i + 1.0) / height) * tan_v  # (H,)
    forward = np.array([-math.sin(heading), 0.0, -math.cos(heading)])
    right = np.array([math.cos(heading), 0.0, -math.sin(heading)])
    up = np.array([0.0, 1.0, 0.0])
    return right * xc[None, :, None] + up * yc[:, None, None] + forward  # (H, W, 3)


def _shade(base: np.ndarray, normal: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``base`` (..., 3), ``normal`` (..., 3) unit world normals, ``t`` (...) z-depth -> float RGB."""
    lam = np.maximum(0.0, normal @ LIGHT)
    k = (AMBIENT + DIFFUSE * lam) * np.maximum(FOG_MIN, 1.0 - FOG * t)
    return np.minimum(base * k[..., None], 255.0)


def scene_boxes(scene) -> list[tuple]:
    """Return ``(box, colour, semantic id, slab level)`` for every wall, object part, step, railing and slab.

    The slab level is -1 but for the slab under floor ``k`` of a building, where it is ``k``: its top face is
    floor ``k``'s floor, its underside the ceiling of floor ``k - 1``, both coloured by the room there.
    """
    out = [(b, scene.rooms[r].wall, 0, -1) for b, r in zip(scene.walls, scene.wall_rooms)]
    for obj in scene.objects:
        out.extend((p, obj.color, obj.instance_id, -1) for p in obj.parts)
    for st in scene.stairs:
        out.extend((b, STEP_COLOR, 0, -1) for b in st.steps)
        out.extend((b, RAILING_COLOR, 0, -1) for b in st.railings)
    for k in range(1, len(scene.levels)):
        y = scene.levels[k].y
        holes = [st.opening for st in scene.stairs if st.upper == k]
        out.extend((b, SLAB_COLOR, 0, k) for b in _slab_pieces(scene.width, scene.depth, y, holes))
    return out


def _slab_pieces(width: float, depth: float, y: float, holes: list) -> list:
    """The slab under a floor at height ``y``: the footprint less the openings, as boxes (one per grid cell the
    openings' edges cut; the kernel merges them, which changes no pixel)."""
    from tinav.scene import Box

    xs = sorted({0.0, width, *(h[0] for h in holes), *(h[2] for h in holes)})
    zs = sorted({0.0, depth, *(h[1] for h in holes), *(h[3] for h in holes)})
    out = []
    for xa, xb in zip(xs[:-1], xs[1:]):
        for za, zb in zip(zs[:-1], zs[1:]):
            cx, cz = (xa + xb) / 2, (za + zb) / 2
            if not any(h[0] <= cx <= h[2] and h[1] <= cz <= h[3] for h in holes):
                out.append(Box(cx, cz, (xb - xa) / 2, (zb - za) / 2, 0.0, y - SLAB, y))
    return out


def _slab(o: np.ndarray | float, d: np.ndarray, lo: float, hi: float):
    """1D slab ``[lo, hi]`` for origin ``o`` and direction ``d`` (array): entry, exit, ok."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo - o) / d
        b = (hi - o) / d
    parallel = np.abs(d) < 1e-12
    inside = (o >= lo) & (o <= hi)
    t0 = np.where(parallel, -np.inf, np.minimum(a, b))
    t1 = np.where(parallel, np.inf, np.maximum(a, b))
    ok = ~parallel | inside
    return t0, t1, ok


def _box_hits(scene, cam: np.ndarray, d: np.ndarray, ceil_h: float):
    """Yield ``(box, colour, id, slab level, t_in, hit, normal)`` per box: the entry z-depth ``t_in`` (H, W),
    whether the ray enters the box beyond the near plane, and the world normal of the face
    entered (H, W, 3)."""
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    for box, color, sid, slab in scene_boxes(scene):
        y0 = max(box.y0, 0.0)
        y1 = min(box.y1, ceil_h)
        if y1 < y0:
            continue
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        ox, oz = cam[0] - box.cx, cam[2] - box.cz
        # World -> box frame: the inverse of world = (c lx + s lz, -s lx + c lz).
        lox, loz = c * ox - s * oz, s * ox + c * oz
        ldx, ldz = c * dx - s * dz, s * dx + c * dz
        tx0, tx1, okx = _slab(lox, ldx, -box.hx, box.hx)
        ty0, ty1, oky = _slab(cam[1], dy, y0, y1)
        tz0, tz1, okz = _slab(loz, ldz, -box.hz, box.hz)
        t_in = np.maximum(np.maximum(tx0, ty0), tz0)
        t_out = np.minimum(np.minimum(tx1, ty1), tz1)
        hit = okx & oky & okz & (t_in <= t_out) & (t_in > NEAR)
        if not hit.any():
            continue
        # The face entered: the slab whose entry is the latest.
        axis = np.argmax(np.stack([tx0, ty0, tz0]), axis=0)
        lnx = np.where(axis == 0, -np.sign(ldx), 0.0)
        lny = np.where(axis == 1, -np.sign(dy), 0.0)
        lnz = np.where(axis == 2, -np.sign(ldz), 0.0)
        # Box frame -> world: local x axis is (c, 0, -s), local z axis is (s, 0, c).
        n = np.stack([c * lnx + s * lnz, lny, -s * lnx + c * lnz], axis=-1)
        yield box, color, sid, slab, t_in, hit, n


def render_reference(
    scene,
    position,
    heading: float,
    width: int,
    height: int,
    hfov: float = 90.0,
    sensor_height: float = 1.25,
    max_depth: float = 10.0,
) -> dict[str, np.ndarray]:
    """Render one view of ``scene`` by brute force.

    Args:
        scene: a :class:`tinav.scene.Scene` (only its data attributes are read).
        position: agent floor position ``[x, y, z]``.
        heading: radians.
        width, height, hfov, sensor_height, max_depth: as for ``Renderer``.

    Returns:
        ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float64 clipped, ``t`` (H, W) unclipped
        z-depth, ``semantic`` (H, W) int64, ``semantic_alt`` (H, W) the id of another
        surface at the same depth (a coplanar tie, which the spec leaves open), else -1,
        ``kind`` (H, W) (floor / ceiling / box / none), ``normal`` (H, W, 3) world normal of the surface hit.
    """
    pos = np.asarray(position, dtype=np.float64)
    cam = np.array([pos[0], pos[1] + sensor_height, pos[2]])
    d = camera_rays(width, height, hfov, heading)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    shape = (height, width)
    levels = [(lv.y, lv.top) for lv in scene.levels] or [(0.0, float(scene.ceiling_height))]
    ceil_h = levels[-1][1]

    best = np.full(shape, np.inf)
    sem = np.zeros(shape, dtype=np.int64)
    kind = np.full(shape, KIND_NONE, dtype=np.int64)
    normal = np.zeros(shape + (3,))
    base = np.zeros(shape + (3,))
    plane_level = np.zeros(shape, dtype=np.int64)  # the floor whose floor or ceiling a plane pixel shows

    # Floor and ceiling planes.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dy < 0, (0.0 - cam[1]) / dy, np.inf)
        t_ceil = np.where(dy > 0, (ceil_h - cam[1]) / dy, np.inf)
    for t_plane, k, ny in ((t_floor, KIND_FLOOR, 1.0), (t_ceil, KIND_CEILING, -1.0)):
        hit = (t_plane > NEAR) & (t_plane < best)
        best[hit] = t_plane[hit]
        kind[hit] = k
        normal[hit] = (0.0, ny, 0.0)
        plane_level[hit] = 0 if k == KIND_FLOOR else len(levels) - 1

    # Boxes, nearest hit wins (strictly nearer: on exact ties the earlier box stays).
    entries = []  # (id, entry depth or inf) per box, for the tie pass below
    for _, color, sid, slab, t_in, hit, n in _box_hits(scene, cam, d, ceil_h):
        entries.append((sid, np.where(hit, t_in, np.inf)))
        hit = hit & (t_in < best)
        best[hit] = t_in[hit]
        sem[hit] = sid
        kind[hit] = KIND_BOX
        normal[hit] = n[hit]
        base[hit] = color
        if slab >= 0:  # a slab's top is a floor, its underside a ceiling
            top, under = hit & (n[..., 1] > 0.5), hit & (n[..., 1] < -0.5)
            kind[top], plane_level[top] = KIND_FLOOR, slab
            kind[under], plane_level[under] = KIND_CEILING, slab - 1

    # Coplanar faces of different ids (e.g. a door's head jamb under a wall lintel) tie: the
    # spec does not say which wins, so record the other id there.
    tie_tol = 1e-6 * (1.0 + np.where(np.isfinite(best), best, 0.0))
    alt = np.full(shape, -1, dtype=np.int64)
    for sid, t_in in entries:
        tied = (np.abs(t_in - best) <= tie_tol) & (sem != sid)
        alt[tied] = sid

    # Floor and ceiling materials from the room under the hit point.
    plane = (kind == KIND_FLOOR) | (kind == KIND_CEILING)
    tt = np.where(plane, best, 0.0)
    hx = cam[0] + tt * dx
    hz = cam[2] + tt * dz
    rects = np.array([r.rect for r in scene.rooms], dtype=np.float64)  # (R, 4)
    # Distance to each room rectangle (0 inside); the first room at distance 0 wins, and
    # points outside the house take the nearest room.
    ddx = np.maximum(np.maximum(rects[:, 0, None, None] - hx, hx - rects[:, 2, None, None]), 0.0)
    ddz = np.maximum(np.maximum(rects[:, 1, None, None] - hz, hz - rects[:, 3, None, None]), 0.0)
    dist = np.hypot(ddx, ddz)
    room_levels = np.array([getattr(r, "level", 0) for r in scene.rooms])
    dist = np.where(room_levels[:, None, None] == plane_level[None], dist, np.inf)  # rooms of the floor shown
    room = np.argmin(dist, axis=0)
    floor = np.array([r.floor for r in scene.rooms], dtype=np.float64)
    floor_alt = np.array([r.floor_alt for r in scene.rooms], dtype=np.float64)
    tile = np.array([r.tile for r in scene.rooms], dtype=np.float64)
    ceil_col = np.array([r.ceiling for r in scene.rooms], dtype=np.float64)
    tr = tile[room]
    even = (np.floor(hx / tr) + np.floor(hz / tr)) % 2 == 0
    fcol = np.where(even[..., None], floor[room], floor_alt[room])
    is_floor = kind == KIND_FLOOR
    is_ceil = kind == KIND_CEILING
    base[is_floor] = fcol[is_floor]
    base[is_ceil] = ceil_col[room][is_ceil]

    t_shade = np.where(np.isfinite(best), best, 0.0)
    rgb = _shade(base, normal, t_shade)
    rgb[kind == KIND_NONE] = 0.0
    return {
        "rgb": rgb.astype(np.uint8),
        "depth": np.clip(best, 0.0, max_depth),
        "t": best,
        "semantic": sem,
        "semantic_alt": alt,
        "kind": kind,
        "normal": normal,
        "point": cam + np.where(np.isfinite(best), best, 0.0)[..., None] * d,
    }
