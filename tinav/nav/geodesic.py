"""Geodesic distances on a scene's :class:`~tinav.scene.NavGrid`.

* :class:`DistanceField`: the geodesic distance from one goal point to every free cell, by
  Dijkstra (``scipy.sparse.csgraph``) on a 32-connected grid graph, with the shortest-path tree
  toward the goal kept for :meth:`DistanceField.next_point` and :meth:`DistanceField.path`.
* :func:`distance_field`: a per-process LRU cache of fields, keyed on scene, goal and radius.
* :func:`geodesic_distance`: metres from ``a`` to ``b``, ``inf`` when unreachable.

Everything is 2-D on the floor: only ``x`` and ``z`` of a point are read; ``y`` is ignored.

Metric: a move between the centres of two free cells ``(di, dj)`` apart costs
``resolution * hypot(di, dj)`` and is allowed only if every cell the straight segment between
the centres touches (corners included) is free. The moves are the 32 offsets with
``|di|, |dj| <= 3`` and ``gcd = 1``; the worst angle between two neighbouring move directions is
18.4 deg, so in open space a straight line is over-estimated by at most
``1 / cos(9.2 deg) - 1 = 1.3 %`` (16-connected: 2.8 %, 8-connected: 8.2 %); along walls, where
some moves are not allowed, a little more (2.6 % at worst over 590 pairs 1 m or more apart in
straight sight, 0.65 % on average). The ends are joined exactly: the goal and a query point
connect to the cells around them in straight free sight (see :class:`DistanceField`). Every
piece is at least as long as the straight line, so a distance is never below the Euclidean
distance.

Snapping: a point whose cell is not free (inside the inflated obstacles, or outside the house)
is moved to the nearest free cell centre if that is within ``snap_distance`` (0.3 m), else it
is unreachable. The same rule places the goal, so :func:`geodesic_distance` is symmetric up to
the lattice error. The nearest free cell is the Euclidean nearest one, which next to a thin
wall can be on the wall's other side; the goal's field then covers that side's connected
component. (The brief asked for "the nearest free cell in the same connected component"; a
goal off the free cells has no component of its own, so the nearest one decides it.)
"""

from __future__ import annotations

import math
import threading
import weakref
from collections import OrderedDict

import numpy as np
import numpy.typing as npt
from scipy.sparse import csgraph

from tinav.nav.grid_graph import STENCIL, clear_graphs, grid_graph, search_lock, snap
from tinav.scene.scene import AGENT_RADIUS, NavGrid, Scene

__all__ = [
    "SNAP_DISTANCE",
    "DistanceField",
    "clear_cache",
    "coverage_counts",
    "distance_each",
    "distance_field",
    "geodesic_distance",
    "reachable",
    "segments_free",
]


SNAP_DISTANCE = 0.3
"""How far (metres) a point off the free cells may be snapped onto the nearest free cell."""

_CACHE_SIZE = 256


class DistanceField:
    """Geodesic distance from one goal point to every free cell of a :class:`NavGrid`.

    Build with :func:`distance_field` to share fields between callers. See the module
    docstring for the metric and the snapping rule.

    Both ends are exact in open space: Dijkstra starts from a virtual node linked to the cells
    around the goal that it sees in a straight line (up to two cells away), each at its
    Euclidean distance from the goal; a query point likewise takes the best of the cells
    around it, ``min field(c) + |p - centre(c)|``. Only the lattice between them errs.

    Attributes:
        grid: the navigability grid.
        goal: the goal point ``[x, y, z]`` as given.
        goal_cell: ``(i, j)`` of the goal's cell if it is free, else of the free cell it was
            snapped to, or None if it is farther than ``snap_distance`` from every free cell
            (then everything is unreachable).
        snap_distance: how far a point off the free cells is snapped onto them.
    """

    def __init__(self, grid: NavGrid, goal: npt.ArrayLike, snap_distance: float = SNAP_DISTANCE, limit: float = np.inf):
        """Run Dijkstra from the goal.

        Args:
            grid: the grid, e.g. ``scene.navigability(radius)``.
            goal: the goal point ``(3,)``; only ``x`` and ``z`` are used.
            snap_distance: see the module docstring.
            limit: cells farther than this (metres) are left unreached (``inf``); a local field
                is much cheaper in a big house.
        """
        self.grid = grid
        self.goal = np.asarray(goal, dtype=np.float64).reshape(3).copy()
        self.snap_distance = float(snap_distance)
        self._tables, graph = grid_graph(grid)
        n = len(self._tables.cells)
        self._dist = np.full(n, np.inf)
        self._pred = np.full(n, -9999, dtype=np.int32)
        self.goal_cell: tuple[int, int] | None = None
        self._goal_in_cell = False
        gxz = self.goal[None, [0, 2]]
        nodes, offsets, own = self._entries(gxz)
        if not (nodes[0] >= 0).any():
            return
        cell = self._snap(gxz)[0][0]
        self.goal_cell = tuple(int(v) for v in self._tables.cells[cell])
        self._goal_in_cell = bool(own[0])
        # Link the virtual node n to the goal's entry cells (its row's slots, in node order; the
        # rest stay self-loops), then search from it.
        keep = nodes[0] >= 0
        src, w = nodes[0][keep], offsets[0][keep]
        order = np.argsort(src)
        a, k = graph.indptr[n], len(src)
        with search_lock:
            graph.indices[a : a + k] = src[order]
            graph.data[a : a + k] = w[order]
            graph.indices[a + k :] = n
            graph.data[a + k :] = 0.0
            dist, pred = csgraph.dijkstra(graph, directed=True, indices=n, return_predecessors=True, limit=float(limit))
        self._dist = dist[:n]
        self._pred = pred[:n].astype(np.int32)  # n: the goal is next; -9999: unreachable

    # -----------------------------------------------------------------------------------------
    # Queries
    # -----------------------------------------------------------------------------------------
    @property
    def values(self) -> np.ndarray:
        """The field as a ``(rows, cols)`` array in metres, ``inf`` off the reachable cells."""
        out = np.full(self.grid.free.shape, np.inf)
        cells = self._tables.cells
        out[cells[:, 0], cells[:, 1]] = self._dist
        return out

    def distance_snapped(self, points: npt.ArrayLike) -> float | np.ndarray:
        """:meth:`distance`, but a point the goal cannot be reached from is first moved to the nearest reachable cell.

        It gets ``field(c) + |p - centre(c)|`` of the nearest cell ``c`` connected to the goal, as
        Habitat snaps a point to the navmesh island nearest it. The episode metrics use this: the
        physics (exact shapes) can squeeze an agent into a pocket that the 5 cm grid does not
        connect to the goal, and its navigation error is then finite, not ``inf``.
        """
        p = np.asarray(points, dtype=np.float64)
        out = np.atleast_1d(np.asarray(self.distance(p), dtype=np.float64)).copy()
        lost = ~np.isfinite(out)
        reachable = np.flatnonzero(np.isfinite(self._dist))
        if lost.any() and len(reachable):
            from scipy.spatial import cKDTree

            if not hasattr(self, "_reach_tree"):
                self._reach_tree = cKDTree(self._tables.centers(reachable))
            xz = p.reshape(-1, 3)[lost][:, [0, 2]]
            off, k = self._reach_tree.query(xz)
            out[lost] = self._dist[reachable[k]] + off
        return float(out[0]) if p.ndim == 1 else out.reshape(p.shape[:-1])

    def distance(self, points: npt.ArrayLike) -> float | np.ndarray:
        """Return the geodesic distance from points to the goal in metres.

        A point in a free cell gets ``min field(c) + |p - centre(c)|`` over the cells ``c``
        around it that it sees in a straight free line (its own, free side neighbours, and the
        3x3 or 5x5 block when that is all free). A point in a non-free cell is snapped first
        (see the module docstring) and gets ``field(c) + |p - centre(c)|`` of that cell.

        Args:
            points: ``(3,)`` or ``(..., 3)`` points ``[x, y, z]``.

        Returns:
            A float for one point, else an array of shape ``points.shape[:-1]``; ``np.inf``
            where the goal cannot be reached.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ValueError(f"points: expected shape (..., 3), got {p.shape}")
        xz = p.reshape(-1, 3)[:, [0, 2]]
        out = self.distance_xz(xz)
        if p.ndim == 1:
            return float(out[0])
        return out.reshape(p.shape[:-1])

    def next_point(self, position: npt.ArrayLike, lookahead: float = 0.5) -> np.ndarray:
        """Return a point about ``lookahead`` metres ahead along the geodesic toward the goal.

        Walks the shortest-path tree from the position's best entry cell toward the goal and
        returns the last of its points (the goal point itself at the end) that is at most
        ``lookahead`` away and in straight line of sight over free cells; the walk stops at the
        first point farther than ``lookahead``. If none is in sight (the position hugs a wall)
        it returns the last point the entry cell's centre sees, else the tree's next cell.

        Args:
            position: ``[x, y, z]``.
            lookahead: the largest distance of the returned point, in metres.

        Returns:
            ``[x, y, z]`` with the position's ``y``; a copy of the position itself when the
            goal is unreachable from it.
        """
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        chain = self._chain(pos[None, [0, 2]], max_length=2.0 * lookahead + 4.0 * self.grid.resolution)
        if chain is None:
            return pos.copy()
        if len(chain) == 1:
            return np.array([chain[0, 0], pos[1], chain[0, 1]])
        # chain[0] is the entry cell's centre, at most two cells away: a poor target.
        d = np.hypot(chain[:, 0] - pos[0], chain[:, 1] - pos[2])
        far = np.nonzero(d[1:] > lookahead)[0]
        end = 1 + (int(far[0]) if len(far) else len(chain) - 1)
        best = 1
        if end > 1:
            visible = np.nonzero(segments_free(self.grid, pos[[0, 2]], chain[1:end]))[0]
            if len(visible) == 0:
                # Hugging a wall: aim at what the entry cell's centre sees, as the tree's edges
                # out of it are free by construction.
                visible = np.nonzero(segments_free(self.grid, chain[0], chain[1:end]))[0]
            if len(visible):
                best = 1 + int(visible[-1])
        return np.array([chain[best, 0], pos[1], chain[best, 1]])

    def path(self, position: npt.ArrayLike) -> np.ndarray:
        """Return the shortest grid path from ``position`` to the goal as ``(K, 3)`` points.

        The points are the cell centres of the shortest-path tree (``y`` of the position) from
        the position's best entry cell on, the goal point last (unless it was snapped). Its
        length plus the distance from the position to the first point is
        :meth:`distance`. Empty when unreachable.
        """
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        chain = self._chain(pos[None, [0, 2]], max_length=np.inf)
        if chain is None:
            return np.zeros((0, 3))
        return np.stack([chain[:, 0], np.full(len(chain), pos[1]), chain[:, 1]], axis=1)

    # -----------------------------------------------------------------------------------------
    # Internals
    # -----------------------------------------------------------------------------------------
    def _snap(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return each point's node (-1 if none), the distance to its centre, and whether in it.

        The node is the point's own cell when that is free, else the nearest free cell if its
        centre is within ``snap_distance``.
        """
        return snap(self._tables, xz, self.snap_distance)

    def _entries(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(m, 25)`` entry nodes of points (-1 for none), their distances, and ``own``.

        A point in a free cell enters the graph at any stencil cell; a snapped point only at
        the cell it is snapped to.
        """
        node, off, own = self._snap(xz)
        m = len(xz)
        nodes = np.full((m, len(STENCIL)), -1, dtype=np.int64)
        dist = np.full((m, len(STENCIL)), np.inf)
        snapped = (node >= 0) & ~own
        nodes[snapped, 0] = node[snapped]
        dist[snapped, 0] = off[snapped]
        sel = np.nonzero(own & (node >= 0))[0]
        if len(sel):
            nb = self._tables.stencil(node[sel])
            c = self._tables.centers(nb)
            d = np.hypot(xz[sel, 0, None] - c[..., 0], xz[sel, 1, None] - c[..., 1])
            nodes[sel] = nb
            dist[sel] = np.where(nb >= 0, d, np.inf)
        return nodes, dist, own

    def distance_xz(self, xz: np.ndarray) -> np.ndarray:
        """Geodesic distances to the goal of ``(n, 2)`` x-z points (``inf`` where unreachable)."""
        return self._best_entry(xz)[1]

    def _best_entry(self, xz: np.ndarray, entries: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return each point's best entry node (-1 if unreachable) and its distance to the goal.

        ``entries``: :meth:`_entries` of ``xz`` already computed (they depend on the grid, not the goal).
        """
        nodes, d, _ = self._entries(xz) if entries is None else entries
        total = np.where(nodes >= 0, self._dist[nodes] + d, np.inf) if len(self._dist) else np.full(d.shape, np.inf)
        k = np.argmin(total, axis=1)
        rows = np.arange(len(xz))
        best = total[rows, k]
        return np.where(np.isfinite(best), nodes[rows, k], -1), best

    def _chain(self, xz: np.ndarray, max_length: float) -> np.ndarray | None:
        """Return ``(K, 2)`` xz points along the tree from the point's entry, goal point last."""
        start = int(self._best_entry(xz)[0][0])
        if start < 0:
            return None
        n = len(self._dist)
        nodes = [start]
        length = 0.0
        # Memoryviews give Python ints at a third of a numpy scalar's cost, on a walk of hundreds of cells.
        pred, cells = memoryview(self._pred), memoryview(self._tables.cells)
        res = self.grid.resolution
        cur = start
        nxt = pred[cur]
        while nxt != n and length <= max_length:
            length += res * math.hypot(cells[nxt, 0] - cells[cur, 0], cells[nxt, 1] - cells[cur, 1])
            nodes.append(nxt)
            cur = nxt
            nxt = pred[cur]
        pts = self._tables.centers(np.asarray(nodes))
        if nxt == n and self._goal_in_cell:
            pts = np.concatenate([pts, self.goal[None, [0, 2]]])
        return pts


def distances(fields: list[DistanceField], point: npt.ArrayLike) -> np.ndarray:
    """``[f.distance(point) for f in fields]``, computing the point's grid entries once for the fields that share a grid.

    A point's entry cells and their offsets depend on the grid, not on the goal, so K goals on one
    house cost one entry computation and K gathers; the values are the same floats as
    :meth:`DistanceField.distance`'s.
    """
    xz = np.asarray(point, dtype=np.float64).reshape(1, 3)[:, [0, 2]]
    out = np.empty(len(fields))
    shared: dict[tuple[int, float], tuple] = {}
    for i, f in enumerate(fields):
        key = (id(f._tables), f.snap_distance)
        if key not in shared:
            shared[key] = f._entries(xz)
        out[i] = f._best_entry(xz, shared[key])[1][0]
    return out


def distance_each(fields: list[DistanceField], points: npt.ArrayLike) -> np.ndarray:
    """``[f.distance(p) for f, p in zip(fields, points)]``: each field at its own point, one entry batch per grid.

    The points of fields that share a grid (the agents of one house) get their entry cells in one
    vectorised :meth:`DistanceField._entries` call, which is elementwise, so the values are the same
    floats as :meth:`DistanceField.distance`'s; a vector env's step asks this once, not once per agent.

    Args:
        fields: K distance fields.
        points: ``(K, 3)`` points ``[x, y, z]``, row k for field k.
    """
    xz = np.asarray(points, dtype=np.float64).reshape(-1, 3)[:, [0, 2]]
    if len(xz) != len(fields):
        raise ValueError(f"points: expected {len(fields)} rows, one per field, got {len(xz)}")
    out = np.empty(len(fields))
    groups: dict[tuple[int, float], list[int]] = {}
    for k, f in enumerate(fields):
        groups.setdefault((id(f._tables), f.snap_distance), []).append(k)
    for ks in groups.values():
        nodes, dist, own = fields[ks[0]]._entries(xz[ks])
        for m, k in enumerate(ks):
            out[k] = fields[k]._best_entry(xz[k : k + 1], (nodes[m : m + 1], dist[m : m + 1], own[m : m + 1]))[1][0]
    return out


def reachable(scene: Scene, a: npt.ArrayLike, b: npt.ArrayLike, radius: float = AGENT_RADIUS) -> np.ndarray:
    """Return whether each ``b[k]`` can be reached from ``a[k]``: both snap onto free cells of one connected component.

    The same rule as :func:`geodesic_distance` being finite (up to the cells a point in a free
    cell sees around it), at the cost of one connected-components pass per grid instead of
    one Dijkstra per goal: loaders use it to check thousands of episodes at once.

    Args:
        scene: the house.
        a: ``(3,)`` or ``(K, 3)`` points ``[x, y, z]``.
        b: the same shape as ``a``.
        radius: the agent radius of the grid.

    Returns:
        ``(K,)`` bool (``(1,)`` for single points).
    """
    pa = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    pb = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if pa.shape != pb.shape:
        raise ValueError(f"reachable: a and b must have the same shape, got {pa.shape} and {pb.shape}")
    tables, graph = grid_graph(scene.navigability(radius))
    if tables.graph_component is None:
        with search_lock:  # the virtual row is rewritten by each field
            tables.graph_component = csgraph.connected_components(graph, directed=False)[1][:-1]  # the last node is the virtual goal
    na = snap(tables, pa[:, [0, 2]], SNAP_DISTANCE)[0]
    nb = snap(tables, pb[:, [0, 2]], SNAP_DISTANCE)[0]
    comp = tables.graph_component
    ok = (na >= 0) & (nb >= 0)
    return ok & (comp[np.maximum(na, 0)] == comp[np.maximum(nb, 0)])


def segments_free(grid: NavGrid, a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Return whether each straight segment from ``a`` ``(2,)`` to ``b[k]`` ``(K, 2)`` is free.

    Points are ``(x, z)``. The test is exact: the segment is cut where it crosses the grid
    lines and the cell of every piece's midpoint must be free (and inside the grid). So the
    answer for one segment never depends on the others in the batch.
    """
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    a = np.asarray(a, dtype=np.float64).reshape(1, 2)
    if len(b) == 0:
        return np.zeros(0, dtype=bool)
    res = grid.resolution
    # Grid coordinates: cell (i, j) covers [j, j+1) x [i, i+1).
    fa = (a - np.asarray(grid.origin)) / res  # (1, 2) as (col, row)
    fb = (b - np.asarray(grid.origin)) / res  # (K, 2)
    ts = [np.zeros((len(b), 1)), np.ones((len(b), 1))]
    for axis in (0, 1):
        lo = np.minimum(fa[:, axis], fb[:, axis])
        hi = np.maximum(fa[:, axis], fb[:, axis])
        span = fb[:, axis] - fa[:, axis]
        m = int(np.ceil(np.max(hi - lo))) + 1
        lines = np.floor(lo)[:, None] + 1 + np.arange(m)[None, :]  # (K, m) integer grid lines
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (lines - fa[:, axis]) / span[:, None]
        ts.append(np.where((lines < hi[:, None]) & (span[:, None] != 0), t, 1.0))
    t = np.sort(np.concatenate(ts, axis=1), axis=1)
    mid = 0.5 * (t[:, :-1] + t[:, 1:])  # (K, n): one sample inside every piece
    col = fa[:, 0, None] + (fb[:, 0, None] - fa[:, 0, None]) * mid
    row = fa[:, 1, None] + (fb[:, 1, None] - fa[:, 1, None]) * mid
    rows, cols = grid.free.shape
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    i = np.clip(np.floor(row), 0, rows - 1).astype(int)
    j = np.clip(np.floor(col), 0, cols - 1).astype(int)
    return np.all(inside & grid.free[i, j], axis=1)


# ---------------------------------------------------------------------------------------------
# Cache
# ---------------------------------------------------------------------------------------------
_fields: OrderedDict[tuple, tuple[weakref.ref, DistanceField]] = OrderedDict()
_fields_lock = threading.Lock()


def distance_field(scene: Scene, goal: npt.ArrayLike, radius: float = AGENT_RADIUS, limit: float = np.inf) -> DistanceField:
    """Return the (cached) :class:`DistanceField` of ``goal`` on ``scene.navigability(radius)``.

    The per-process LRU cache holds the 256 most recently used fields (about 12 bytes per free
    cell each, 0.25 MB for a typical house), keyed on the scene's identity, the goal rounded to
    the micrometre (the field is built for the rounded goal) and the radius. A weak reference
    to the scene makes sure that a recycled ``id()`` of a dead scene never returns a stale
    field. Thread-safe; two threads may both build a missing field, and one of them is kept.

    Args:
        scene: the house.
        goal: ``[x, y, z]``.
        radius: the agent radius of the grid (resolution 0.05 m).
        limit: see :class:`DistanceField`; part of the cache key, so a local field never
            answers for a full one.
    """
    # The field is built for the rounded goal, so that it never depends on who asked first.
    g = np.round(np.asarray(goal, dtype=np.float64).reshape(3), 6)
    key = (id(scene), *(float(v) for v in g), round(float(radius), 4), float(limit))
    with _fields_lock:
        hit = _fields.get(key)
        if hit is not None and hit[0]() is scene:
            _fields.move_to_end(key)
            return hit[1]
    field = DistanceField(scene.navigability(radius), g, limit=limit)
    with _fields_lock:
        _fields[key] = (weakref.ref(scene), field)
        _fields.move_to_end(key)
        while len(_fields) > _CACHE_SIZE:
            _fields.popitem(last=False)
    return field


def coverage_counts(grid: NavGrid, points: npt.ArrayLike, radius: float, chunk: int = 16) -> np.ndarray:
    """Count, for every cell, the points within geodesic ``radius`` (strict ``<``) of its centre.

    Each point is taken at the centre of its own free cell (points off the free cells are
    skipped), and distances are the grid graph's, as :class:`DistanceField` has them between
    cell centres. One Dijkstra per point, each stopped at ``radius``, so it is cheap for a small
    radius in a big house.

    Args:
        grid: the navigability grid.
        points: ``(K, 3)`` points.
        radius: metres.
        chunk: points per Dijkstra call (memory: ``chunk`` x free cells floats).

    Returns:
        ``(rows, cols)`` int array; 0 off the free cells.
    """
    tables, graph = grid_graph(grid)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    i, j = grid.cell_of(p[:, 0], p[:, 2])
    rows, cols = tables.node.shape
    inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
    src = tables.node[i[inside], j[inside]]
    src = src[src >= 0]
    n = len(tables.cells)
    hits = np.zeros(n + 1, dtype=np.int64)
    for k in range(0, len(src), chunk):
        d = csgraph.dijkstra(graph, directed=True, indices=src[k : k + chunk], limit=float(radius))
        hits += (d < radius).sum(axis=0)
    out = np.zeros((rows, cols), dtype=np.int64)
    out[tables.cells[:, 0], tables.cells[:, 1]] = hits[:n]
    return out


def clear_cache() -> None:
    """Forget every cached field and grid graph (for tests and memory)."""
    with _fields_lock:
        _fields.clear()
    clear_graphs()


def geodesic_distance(scene: Scene, a: npt.ArrayLike, b: npt.ArrayLike, radius: float = AGENT_RADIUS) -> float:
    """Return the geodesic distance in metres from ``a`` to ``b``, ``inf`` if unreachable.

    Uses the cached field of ``b``, so many starts toward one goal are cheap.
    """
    return float(distance_field(scene, b, radius).distance(np.asarray(a, dtype=np.float64).reshape(3)))
