"""The renderer front-end: pack scenes for the raycast kernel and render batches of views.

Semantic ids: ``0`` is structure (walls, floor, ceiling); ``k >= 1`` is the instance id of
``scene.objects[k - 1]``. Depth is z-depth (distance along the optical axis) in metres,
clipped to ``[0, max_depth]``. Pixel ``(i, j)`` samples the ray through its centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tinav.errors import InputError
from tinav.runtime import init_taichi
from tinav.scene import Scene
from tinav.scene.levels import RAILING_COLOR, SLAB_COLOR, STEP_COLOR, Level

GRID_CELL = 0.5  # metres per cell of the kernel's 2D acceleration grid


@dataclass
class PackedScene:
    """One scene flattened into the arrays the kernel reads (see ``tinav.kernels.raycast``)."""

    fmeta: np.ndarray
    imeta: np.ndarray
    prims: np.ndarray
    psem: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    mats: np.ndarray
    levels: np.ndarray
    opens: np.ndarray


def pack_scene(scene: Scene) -> PackedScene:
    """Flatten a scene: primitives, a CSR grid of primitive lists, room materials and rectangles.

    A building adds its stairs and railings to the grid's primitives, its slabs as global primitives
    after them (their top faces shaded as the floor above, their bottom faces as the ceiling below),
    its storeys' heights and its stairwell openings.
    """
    levels = scene.levels or [Level(0, 0.0, scene.ceiling_height)]
    rows = []
    sems = []
    for box, r in zip(scene.walls, scene.wall_rooms, strict=True):
        lv = levels[scene.rooms[r].level]
        rows.append(_prim_row(box, scene.rooms[r].wall, lv.index + 1 if box.y0 <= lv.y and box.y1 >= lv.top else 0))
        sems.append(0)
    for obj in scene.objects:
        for part in obj.parts:
            rows.append(_prim_row(part, obj.color, 0))
            sems.append(obj.instance_id)
    for st in scene.stairs:
        for box in st.steps:
            rows.append(_prim_row(box, STEP_COLOR, 0))
            sems.append(0)
        for box in st.railings:
            rows.append(_prim_row(box, RAILING_COLOR, 0))
            sems.append(0)
    n_grid = len(rows)
    all_boxes = list(scene.walls) + [p for o in scene.objects for p in o.parts]
    all_boxes += [b for st in scene.stairs for b in (*st.steps, *st.railings)]
    for box, level in scene.slabs():
        # Its top is floor `level`'s floor, its underside the ceiling of the floor below.
        rows.append(_prim_row(box, SLAB_COLOR, 0, top_mark=-1 - 2 * level, bottom_mark=-2 - 2 * (level - 1)))
        sems.append(0)
    prims = np.asarray(rows, dtype=np.float32).reshape(-1, 14)
    psem = np.asarray(sems, dtype=np.int32)

    # Uniform grid over the house plus a margin; each primitive is listed in every cell its
    # footprint's bounding box touches.
    margin = 0.5
    gx0, gz0 = -margin, -margin
    ncx = int(math.ceil((scene.width + 2 * margin) / GRID_CELL))
    ncz = int(math.ceil((scene.depth + 2 * margin) / GRID_CELL))
    lists: list[list[int]] = [[] for _ in range(ncx * ncz)]
    for k, box in enumerate(all_boxes):
        x0, z0, x1, z1 = box.aabb()
        j0, j1 = int(math.floor((x0 - gx0) / GRID_CELL)), int(math.floor((x1 - gx0) / GRID_CELL))
        i0, i1 = int(math.floor((z0 - gz0) / GRID_CELL)), int(math.floor((z1 - gz0) / GRID_CELL))
        for i in range(max(i0, 0), min(i1, ncz - 1) + 1):
            for j in range(max(j0, 0), min(j1, ncx - 1) + 1):
                lists[i * ncx + j].append(k)
    counts = np.array([len(v) for v in lists], dtype=np.int32)
    cell_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    cell_items = np.array([k for v in lists for k in v], dtype=np.int32)

    mats = np.array([[*r.floor, *r.floor_alt, r.tile, *r.ceiling, *r.rect, r.level] for r in scene.rooms], dtype=np.float32)
    lv = np.array([[v.y, v.top] for v in levels], dtype=np.float32)
    opens = np.array([st.opening for st in scene.stairs], dtype=np.float32).reshape(-1, 4)

    fmeta = np.array([gx0, gz0, GRID_CELL, scene.height, scene.width, scene.depth, 0.0, 0.0], dtype=np.float32)
    n_global = len(prims) - n_grid
    imeta = np.array([0, 0, 0, len(scene.rooms), ncx, ncz, 0, 0, 0, n_grid, n_global, 0, len(lv), 0, len(opens)], dtype=np.int32)
    return PackedScene(fmeta, imeta, prims, psem, cell_start, cell_items.reshape(-1), mats, lv, opens)


def _prim_row(box, color, storey: int, top_mark: int = 0, bottom_mark: int = 0) -> list[float]:
    """A primitive's row; ``storey`` is ``k + 1`` for a wall spanning storey ``k`` from floor to ceiling, else 0."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    return [box.cx, box.cz, box.hx, box.hz, c, s, box.y0, box.y1, *color, float(storey), float(top_mark), float(bottom_mark)]


def _reuse(array: np.ndarray | None, shape: tuple[int, ...], dtype) -> np.ndarray:
    """``array`` if the kernel can fill it in place (shape, dtype, C order), else a new one."""
    if array is not None and array.shape == shape and array.dtype == dtype and array.flags.c_contiguous and array.flags.writeable:
        return array
    return np.empty(shape, dtype=dtype)


class Renderer:
    """Batched RGB, depth and semantic rendering of tinav scenes on the CPU.

    Args:
        width: image width in pixels.
        height: image height in pixels.
        hfov: horizontal field of view in degrees.
        sensor_height: camera height above the agent's floor position, metres.
        max_depth: depth is clipped to this, metres.
        threads: Taichi worker threads (``None``: ``TINAV_THREADS`` or every core).

    Example:
        >>> r = Renderer(128, 128)
        >>> out = r.render(scene, [[2.0, 0.0, 3.0]], [0.0])
        >>> out["rgb"].shape, out["depth"].shape, out["semantic"].shape
        ((1, 128, 128, 3), (1, 128, 128), (1, 128, 128))
    """

    def __init__(
        self,
        width: int = 256,
        height: int = 256,
        hfov: float = 90.0,
        sensor_height: float = 1.25,
        max_depth: float = 10.0,
        threads: int | None = None,
    ):
        for key, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"Renderer: {key} must be an integer >= 1, got {v!r}")
        for key, v in (("hfov", hfov), ("sensor_height", sensor_height), ("max_depth", max_depth)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"Renderer: {key} must be a finite number > 0, got {v!r}")
        if not hfov < 180.0:
            raise InputError(f"Renderer: hfov must be in (0, 180) degrees, got {hfov}")
        self.width, self.height = int(width), int(height)
        self.hfov = float(hfov)
        self.sensor_height = float(sensor_height)
        self.max_depth = float(max_depth)
        self.tan_h = math.tan(math.radians(hfov) / 2)
        self.tan_v = self.tan_h * self.height / self.width
        init_taichi(threads)
        from tinav.kernels import raycast  # lazy: taichi compiles the kernels on first use; importing the renderer stays cheap

        self._kernel = raycast.render_columns
        self._slots: dict[int, int] = {}  # id(scene) -> slot in the packed arrays
        self._scenes: list[Scene] = []  # keeps registered scenes alive, so ids stay unique
        self._packed: list[PackedScene] = []
        self._ceilings = np.zeros(0)  # per slot
        self._arrays: tuple[np.ndarray, ...] | None = None
        self._dummy_rgb = np.zeros((1, 1, 1, 3), dtype=np.uint8)
        self._scratch: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # -----------------------------------------------------------------------------------------
    def _slot(self, scene: Scene) -> int:
        slot = self._slots.get(id(scene))
        if slot is None:
            slot = len(self._scenes)
            self._slots[id(scene)] = slot
            self._scenes.append(scene)
            self._ceilings = np.append(self._ceilings, scene.height)
            self._packed.append(pack_scene(scene))
            self._arrays = None
        return slot

    def _concatenated(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None:
            fmeta, imeta = [], []
            offs = np.zeros(6, dtype=np.int64)  # prims, cells, items, mats, levels, openings
            for p in self._packed:
                im = p.imeta.copy()
                im[0], im[1], im[2], im[8], im[11], im[13] = offs
                fmeta.append(p.fmeta)
                imeta.append(im)
                # CSR starts are local to each scene; the kernel adds the cell offset to index
                # cell_start, so each scene keeps ncells + 1 entries.
                offs += [len(p.prims), len(p.cell_start), len(p.cell_items), len(p.mats), len(p.levels), len(p.opens)]
            self._arrays = (
                np.ascontiguousarray(np.stack(fmeta)),
                np.ascontiguousarray(np.stack(imeta)),
                np.ascontiguousarray(np.concatenate([p.prims for p in self._packed])),
                np.ascontiguousarray(np.concatenate([p.psem for p in self._packed])),
                np.ascontiguousarray(np.concatenate([p.cell_start for p in self._packed])),
                np.ascontiguousarray(np.concatenate([p.cell_items for p in self._packed]).astype(np.int32)),
                np.ascontiguousarray(np.concatenate([p.mats for p in self._packed])),
                np.ascontiguousarray(np.concatenate([p.levels for p in self._packed])),
                # one spare row, so that the array is never empty (a house of one floor has no openings)
                np.ascontiguousarray(np.concatenate([*(p.opens for p in self._packed), np.zeros((1, 4), np.float32)])),
            )
        return self._arrays

    def _buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat column-major z-buffer, id and colour scratch for ``n`` views (grown, never shrunk)."""
        size = n * self.width * self.height
        if self._scratch is None or self._scratch[0].shape[0] < size:
            self._scratch = (np.empty(size, np.float32), np.empty(size, np.int32), np.empty(size, np.uint32))
        return self._scratch

    def _prepare(self, scenes, positions, headings) -> tuple[np.ndarray, np.ndarray]:
        """Validate a batch and return scene slots ``(N,)`` and kernel poses ``(N, 4)``."""
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim == 1 and pos.shape == (3,):
            pos = pos[None]
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise InputError(f"render: positions must have shape (N, 3), got {pos.shape}")
        n = len(pos)
        head = np.asarray(headings, dtype=np.float64)
        if head.shape not in ((), (n,), (1,)):
            raise InputError(f"render: headings must have shape ({n},), got {head.shape}")
        head = np.broadcast_to(head.reshape(-1) if head.ndim else head, (n,))
        if isinstance(scenes, Scene):
            idx = np.full(n, self._slot(scenes), dtype=np.int32)
        else:
            if len(scenes) != n:
                raise InputError(f"render: got {len(scenes)} scenes for {n} positions")
            idx = np.array([self._slot(s) for s in scenes], dtype=np.int32)
        if not np.all(np.isfinite(pos)) or not np.all(np.isfinite(head)):
            raise InputError("render: positions and headings must be finite")
        # Depth is only defined between the floor (y = 0) and the (top) ceiling: outside, the planes face away.
        camera = pos[:, 1] + self.sensor_height
        ceiling = self._ceilings[idx]
        bad = np.flatnonzero(~((camera > 0.0) & (camera < ceiling)))
        if len(bad):
            k = int(bad[0])
            raise InputError(
                f"render: view {k}: the camera (position y {pos[k, 1]:g} + sensor_height {self.sensor_height:g} = {camera[k]:g} m) "
                f"must lie between the floor (0) and the ceiling ({ceiling[k]:g} m) of {self._scenes[idx[k]].scene_id}"
            )
        pose = np.empty((n, 4), dtype=np.float32)
        pose[:, 0] = pos[:, 0]
        pose[:, 1] = pos[:, 2]
        pose[:, 2] = pos[:, 1] + self.sensor_height
        pose[:, 3] = head
        return idx, pose

    def render_naive(self, scenes: Scene | Sequence[Scene], positions, headings) -> dict[str, np.ndarray]:
        """Render with the naive per-pixel kernel (every pixel tests every box): the baseline.

        Same arguments and outputs as :meth:`render`; used by the benchmark.
        """
        from tinav.kernels import naive  # lazy: taichi compiles the kernels on first use; importing the renderer stays cheap

        idx, pose = self._prepare(scenes, positions, headings)
        n, h, w = len(pose), self.height, self.width
        out = {
            "rgb": np.empty((n, h, w, 3), np.uint8),
            "depth": np.empty((n, h, w), np.float32),
            "semantic": np.empty((n, h, w), np.int32),
        }
        if any(self._scenes[i].multifloor for i in set(idx.tolist())):
            raise InputError("render_naive: the naive kernel renders houses of one floor only")
        fmeta, imeta, prims, psem, _, _, mats, _, _ = self._concatenated()
        counts = np.array([len(p.prims) for p in self._packed], dtype=np.int32)
        naive.render_pixels(
            idx, pose, fmeta, imeta, prims, psem, counts, mats, out["rgb"], out["depth"], out["semantic"],
            self.tan_h, self.tan_v, self.max_depth,
        )  # fmt: skip
        return out

    # -----------------------------------------------------------------------------------------
    def render(
        self,
        scenes: Scene | Sequence[Scene],
        positions: np.ndarray | Sequence,
        headings: np.ndarray | Sequence | float,
        rgb: bool = True,
        out: dict[str, np.ndarray] | None = None,
    ) -> dict[str, np.ndarray]:
        """Render N views in one kernel launch; row ``n`` may be a different house.

        Args:
            scenes: one scene for every row, or a sequence of N scenes.
            positions: ``(N, 3)`` agent floor positions ``[x, y, z]``; the camera is
                ``sensor_height`` above.
            headings: ``(N,)`` radians; 0 looks along -z, positive turns left.
            rgb: also shade colours (depth and semantic are always produced).
            out: optional preallocated ``rgb``/``depth``/``semantic`` arrays to fill; one of
                another shape or dtype, or not C-contiguous, is replaced by a new array.

        Returns:
            ``rgb`` ``(N, H, W, 3)`` uint8 (absent if ``rgb=False``), ``depth`` ``(N, H, W)``
            float32 metres, ``semantic`` ``(N, H, W)`` int32 instance ids.
        """
        idx, pose = self._prepare(scenes, positions, headings)
        n = len(pose)
        h, w = self.height, self.width
        if n * h * w * 3 >= 2**31:
            raise InputError(f"render: {n} views of {w}x{h} exceed the kernel's 32-bit pixel offsets; render fewer at a time")
        out = {} if out is None else out
        depth = _reuse(out.get("depth"), (n, h, w), np.float32)
        sem = _reuse(out.get("semantic"), (n, h, w), np.int32)
        color = _reuse(out.get("rgb"), (n, h, w, 3), np.uint8) if rgb else self._dummy_rgb
        if n == 0:
            result = {"depth": depth, "semantic": sem}
            if rgb:
                result["rgb"] = color
            return result
        flat = (color.reshape(-1), depth.reshape(-1), sem.reshape(-1))  # views: the arrays are C-contiguous
        self._kernel(idx, pose, *self._concatenated(), *flat, *self._buffers(n), h, w, self.tan_h, self.tan_v, self.max_depth, bool(rgb))
        result = {"depth": depth, "semantic": sem}
        if rgb:
            result["rgb"] = color
        return result
