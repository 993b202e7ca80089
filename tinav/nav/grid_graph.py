"""The lattice under every geodesic field (``tinav.nav.geodesic``): a grid's 32-connected graph and snapping tables.

The moves, the segment rule and the stencil that joins a point to the cells around it are described in
``tinav.nav.geodesic``'s docstring. :func:`grid_graph` builds a grid's tables and graph once and keeps
the grids used last up to a memory budget.
"""

from __future__ import annotations

import functools
import math
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse

from tinav.scene.scene import NavGrid

# The move offsets (di, dj) of one half-plane; the graph holds each in both directions.
OFFSETS: tuple[tuple[int, int], ...] = tuple(
    (di, dj) for di in range(0, 4) for dj in range(-3, 4) if (di > 0 or dj > 0) and math.gcd(di, abs(dj)) == 1
)
PAD = 3  # the longest move, so that shifted views of a padded grid never leave it


@functools.cache
def touched_cells(di: int, dj: int) -> tuple[tuple[int, int], ...]:
    """Return the cells a centre-to-centre segment ``(0,0) -> (di,dj)`` touches, ends excluded.

    Cells are unit squares around integer centres; a cell touched only at a corner counts, so a
    diagonal move needs both side cells free (no cutting of obstacle corners).
    """
    cells: set[tuple[int, int]] = set()
    norm = math.hypot(di, dj)
    perp = (-dj / norm, di / norm)
    for t in np.linspace(0.0, 1.0, 401):
        for eps in (-1e-7, 0.0, 1e-7):
            i = t * di + eps * perp[0]
            j = t * dj + eps * perp[1]
            cells.add((int(math.floor(i + 0.5)), int(math.floor(j + 0.5))))
    cells.discard((0, 0))
    cells.discard((di, dj))
    return tuple(sorted(cells))


# Both directions of every move, sorted by (di, dj), and their lengths in cells.
MOVES: list[tuple[int, int]] = sorted([*OFFSETS, *((-di, -dj) for di, dj in OFFSETS)])
MOVE_LENGTHS = np.array([math.hypot(di, dj) for di, dj in MOVES])


# The stencil of cells around a point's cell that the point connects to in a straight line:
# offsets (di, dj) within two cells, and the "block level" each needs (below).
STENCIL = np.array([(di, dj) for di in range(-2, 3) for dj in range(-2, 3)], dtype=np.int32)
STENCIL_NEED = np.where(np.abs(STENCIL).max(axis=1) == 2, 2, np.where(np.abs(STENCIL).sum(axis=1) == 2, 1, 0)).astype(np.int8)


@dataclass
class GridTables:
    """The node numbering and snapping tables that every goal's field on one grid shares.

    ``block`` is 2 where the 5x5 cells around a free cell are all free, 1 where its 3x3 cells
    are, else 0. A straight segment from any point of the cell to the centre of a cell of such
    a free block stays in the block (a convex square), so it is free; so is a segment to the
    centre of a free side neighbour (two cells make a rectangle).
    """

    free: np.ndarray  # (rows, cols) bool, the grid's
    origin: np.ndarray  # (2,) x, z of the grid corner
    resolution: float
    node: np.ndarray  # (rows, cols) int32: node id of a free cell, -1 elsewhere
    cells: np.ndarray  # (n, 2) int32: row, column of each node
    nearest: np.ndarray  # (rows, cols) int32: node of the nearest free cell of every cell, -1 if none
    block: np.ndarray  # (rows, cols) int8, see above
    graph_component: np.ndarray | None = None  # (n,) connected component of each node, filled by reachable()

    def centers(self, nodes: np.ndarray) -> np.ndarray:
        """Return the ``(..., 2)`` ``(x, z)`` cell centres of ``nodes``."""
        c = self.cells[nodes]
        return self.origin + (c[..., ::-1] + 0.5) * self.resolution

    def stencil(self, nodes: np.ndarray) -> np.ndarray:
        """Return ``(m, 25)`` nodes in straight free sight of every point of ``nodes``' cells, -1 else."""
        rows, cols = self.node.shape
        c = self.cells[nodes]
        ii = c[:, 0, None] + STENCIL[None, :, 0]
        jj = c[:, 1, None] + STENCIL[None, :, 1]
        inside = (ii >= 0) & (ii < rows) & (jj >= 0) & (jj < cols)
        out = self.node[np.clip(ii, 0, rows - 1), np.clip(jj, 0, cols - 1)]
        ok = inside & (self.block[c[:, 0], c[:, 1], None] >= STENCIL_NEED[None, :])
        return np.where(ok, out, -1)


def build_tables(grid: NavGrid) -> tuple[GridTables, sparse.csr_matrix]:
    """Number the free cells and build the grid graph (weights in metres, both directions).

    The graph has one extra node, ``n``: each field links it to the cells around its goal (see
    :class:`DistanceField`). Its row holds ``len(STENCIL)`` slots, self-loops of weight 0 (which
    no search can use) until a field writes its goal's links into them, so that a field never
    copies the whole graph.
    """
    free = grid.free
    rows, cols = free.shape
    node = np.full(free.shape, -1, dtype=np.int32)
    cells = np.argwhere(free).astype(np.int32)
    n = len(cells)
    node[cells[:, 0], cells[:, 1]] = np.arange(n, dtype=np.int32)
    padded = np.zeros((rows + 2 * PAD, cols + 2 * PAD), dtype=bool)
    padded[PAD:-PAD, PAD:-PAD] = free

    def shifted(di: int, dj: int) -> np.ndarray:
        return padded[PAD + di : PAD + di + rows, PAD + dj : PAD + dj + cols]

    # Each node's neighbours, in the 32 move directions sorted by (di, dj): since nodes are
    # numbered in row-major cell order, every row's neighbours then come out in increasing node
    # order, which is the canonical CSR that a COO build with sorted indices gives, built directly.
    nodes_padded = np.full((rows + 2 * PAD, cols + 2 * PAD), -1, dtype=np.int32)
    nodes_padded[PAD:-PAD, PAD:-PAD] = node
    valid = np.zeros((n, len(MOVES)), dtype=bool)
    neighbour = np.empty((n, len(MOVES)), dtype=np.int32)
    ci, cj = cells[:, 0] + PAD, cells[:, 1] + PAD
    for di, dj in OFFSETS:
        ok = free & shifted(di, dj)
        for ti, tj in touched_cells(di, dj):
            ok &= shifted(ti, tj)
        ok_padded = np.zeros_like(padded)
        ok_padded[PAD:-PAD, PAD:-PAD] = ok
        forward, backward = MOVES.index((di, dj)), MOVES.index((-di, -dj))
        valid[:, forward] = ok_padded[ci, cj]  # this cell -> the one (di, dj) away
        valid[:, backward] = ok_padded[ci - di, cj - dj]  # the cell (di, dj) back -> this cell, reversed
        neighbour[:, forward] = nodes_padded[ci + di, cj + dj]
        neighbour[:, backward] = nodes_padded[ci - di, cj - dj]
    # The virtual node's row holds its slots as they are (a COO build would sum the duplicate
    # self-loops into one).
    slots = len(STENCIL)
    counts = np.append(valid.sum(axis=1), slots)
    indptr = np.zeros(n + 2, dtype=np.int32)
    np.cumsum(counts, out=indptr[1:])
    data = np.concatenate([np.broadcast_to(MOVE_LENGTHS * grid.resolution, valid.shape)[valid], np.zeros(slots)])
    indices = np.concatenate([neighbour[valid], np.full(slots, n, dtype=np.int32)])
    graph = sparse.csr_matrix((data, indices, indptr), shape=(n + 1, n + 1))
    if n:
        _, (ni, nj) = ndimage.distance_transform_edt(~free, return_indices=True)
        nearest = node[ni, nj]
    else:
        nearest = np.full(free.shape, -1, dtype=np.int32)
    block3 = ndimage.binary_erosion(free, np.ones((3, 3), dtype=bool), border_value=0)
    block5 = ndimage.binary_erosion(free, np.ones((5, 5), dtype=bool), border_value=0)
    block = block3.astype(np.int8) + block5.astype(np.int8)
    tables = GridTables(free, np.asarray(grid.origin, dtype=np.float64), float(grid.resolution), node, cells, nearest, block)
    return tables, graph


# The tables and graphs of the grids used last, up to a memory budget. Fields keep their tables
# (0.6-3 MB a grid) but not the graph (6 MB for a benchmark-v1 house, 25-45 MB for a v2 building),
# which is only needed to build a field. A training run's envs visit every train house in turn,
# and a graph costs more to build than its field's search (0.2 s against 0.05 s in a building), so
# the budget holds all 61 train buildings of the r2r preset: with room for only a few graphs,
# nearly every episode start rebuilt one.
GRAPH_CACHE_BYTES = 3 << 30
graphs: OrderedDict[int, tuple[weakref.ref, GridTables, sparse.csr_matrix, int]] = OrderedDict()
graphs_lock = threading.Lock()
search_lock = threading.Lock()  # a field writes its goal into the shared graph's virtual row, then searches


def grid_graph(grid: NavGrid) -> tuple[GridTables, sparse.csr_matrix]:
    key = id(grid)
    with graphs_lock:
        hit = graphs.get(key)
        if hit is not None and hit[0]() is grid:  # a weak reference detects a recycled id()
            graphs.move_to_end(key)
            return hit[1], hit[2]
    tables, graph = build_tables(grid)
    size = nbytes(graph.data, graph.indices, graph.indptr, *(v for v in vars(tables).values() if isinstance(v, np.ndarray)))
    with graphs_lock:
        graphs[key] = (weakref.ref(grid), tables, graph, size)
        graphs.move_to_end(key)
        while len(graphs) > 1 and sum(e[3] for e in graphs.values()) > GRAPH_CACHE_BYTES:
            graphs.popitem(last=False)
    return tables, graph


def nbytes(*arrays: np.ndarray) -> int:
    return sum(int(a.nbytes) for a in arrays)


def clear_graphs() -> None:
    """Forget every cached grid graph."""
    with graphs_lock:
        graphs.clear()


def snap(tables: GridTables, xz: np.ndarray, snap_distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :meth:`DistanceField._snap`."""
    rows, cols = tables.free.shape
    fj = (xz[:, 0] - tables.origin[0]) / tables.resolution
    fi = (xz[:, 1] - tables.origin[1]) / tables.resolution
    inside = (fi >= 0) & (fi < rows) & (fj >= 0) & (fj < cols)  # False for nan too
    i = np.floor(np.where(inside, fi, 0)).astype(np.intp)
    j = np.floor(np.where(inside, fj, 0)).astype(np.intp)
    node = tables.nearest[i, j]
    if len(tables.cells) == 0:  # no free cell at all
        return np.full(len(xz), -1), np.full(len(xz), np.inf), np.zeros(len(xz), dtype=bool)
    c = tables.centers(node)
    off = np.hypot(xz[:, 0] - c[:, 0], xz[:, 1] - c[:, 1])
    own = inside & tables.free[i, j]
    node = np.where(inside & (node >= 0) & (own | (off <= snap_distance)), node, -1)
    return node, off, own
