import heapq
import math
import time

import numpy as np
import pytest

from tinav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from tinav.nav import (
    DistanceField,
    ShortestPathFollower,
    distance_field,
    geodesic_distance,
    grid_graph,
    segments_free,
)
from tinav.nav import geodesic as nav
from tinav.scene import AGENT_RADIUS, generate_scene

TURN = math.radians(15)
STEP = 0.25
MAX_STEPS = 500


@pytest.fixture(scope="module")
def houses():
    return [generate_scene(seed) for seed in range(5)]


# --- helpers that do not use tinav.nav ------------------------------------------------------
def euclid(a, b) -> float:
    return float(math.hypot(a[0] - b[0], a[2] - b[2]))


def dense_line_free(grid, a, b, n: int = 400) -> bool:
    """Whether every one of n+1 samples of the segment a-b lies in a free cell (inside the grid)."""
    t = np.linspace(0.0, 1.0, n + 1)
    x = a[0] + (b[0] - a[0]) * t
    z = a[2] + (b[2] - a[2]) * t
    j = np.floor((x - grid.origin[0]) / grid.resolution).astype(int)
    i = np.floor((z - grid.origin[1]) / grid.resolution).astype(int)
    rows, cols = grid.free.shape
    if (i < 0).any() or (i >= rows).any() or (j < 0).any() or (j >= cols).any():
        return False
    return bool(grid.free[i, j].all())


def jitter(rng, p):
    """Move a cell-centre sample inside its cell, so that tests do not only see centres."""
    return p + np.array([rng.uniform(-0.024, 0.024), 0.0, rng.uniform(-0.024, 0.024)])


class TinySim:
    """The simplest agent: turns of 15 deg; a 0.25 m forward step is taken only if it lands in a
    free cell of the NavGrid (``strict``: only if the whole segment is free), else the agent stays.
    No sliding: the real movement with collisions lives in the environment, not here."""

    def __init__(self, scene, position, heading: float, strict: bool = False):
        self.grid = scene.navigability()
        self.position = np.asarray(position, dtype=np.float64).copy()
        self.heading = float(heading)
        self.strict = strict

    def step(self, action: int) -> None:
        if action == TURN_LEFT:
            self.heading += TURN
        elif action == TURN_RIGHT:
            self.heading -= TURN
        elif action == MOVE_FORWARD:
            new = self.position + STEP * np.array([-math.sin(self.heading), 0.0, -math.cos(self.heading)])
            if self.strict:
                ok = dense_line_free(self.grid, self.position, new)
            else:
                ok = dense_line_free(self.grid, new, new, 1)
            if ok:
                self.position = new


def run_episode(scene, follower, start, goal, heading, strict=False):
    """Return (stopped, final position, number of actions)."""
    sim = TinySim(scene, start, heading, strict)
    follower.reset()
    for k in range(MAX_STEPS):
        action = follower.get_next_action(sim.position, sim.heading, goal)
        if action == STOP:
            return True, sim.position, k
        sim.step(action)
    return False, sim.position, MAX_STEPS


def reachable_pairs(scene, rng, n):
    pairs = []
    while len(pairs) < n:
        a, b = scene.sample_navigable(rng), scene.sample_navigable(rng)
        if np.isfinite(geodesic_distance(scene, a, b)):
            pairs.append((a, b, rng.uniform(-math.pi, math.pi)))
    return pairs


def dijkstra8(free, source):
    """Independent 8-connected grid Dijkstra (a diagonal needs both side cells free), in cells."""
    rows, cols = free.shape
    dist = np.full(free.shape, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    moves = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for di, dj in moves:
            a, b = i + di, j + dj
            if not (0 <= a < rows and 0 <= b < cols) or not free[a, b]:
                continue
            if di and dj and not (free[i, b] and free[a, j]):
                continue
            nd = d + (math.sqrt(2) if di and dj else 1.0)
            if nd < dist[a, b]:
                dist[a, b] = nd
                heapq.heappush(heap, (nd, (a, b)))
    return dist


# --- distance field -------------------------------------------------------------------------
def test_straight_line_of_free_cells_gives_euclidean_distance(houses):
    rng = np.random.default_rng(0)
    ratios = []
    for scene in houses:
        grid = scene.navigability()
        n = 0
        while n < 20:
            a, b = jitter(rng, scene.sample_navigable(rng)), jitter(rng, scene.sample_navigable(rng))
            if euclid(a, b) < 1.0 or not dense_line_free(grid, a, b):
                continue
            n += 1
            ratios.append(geodesic_distance(scene, a, b) / euclid(a, b))
    assert min(ratios) >= 1.0 - 1e-6
    assert max(ratios) <= 1.03


def test_geodesic_is_never_below_euclidean_and_symmetric(houses):
    rng = np.random.default_rng(1)
    finite = 0
    for scene in houses:
        for _ in range(30):
            a, b = jitter(rng, scene.sample_navigable(rng)), jitter(rng, scene.sample_navigable(rng))
            ab, ba = geodesic_distance(scene, a, b), geodesic_distance(scene, b, a)
            assert np.isfinite(ab) == np.isfinite(ba)
            if not np.isfinite(ab):
                continue
            finite += 1
            assert ab >= euclid(a, b) - 1e-6
            assert ba >= euclid(a, b) - 1e-6
            assert abs(ab - ba) <= 0.03 * max(ab, ba) + 0.1
    assert finite >= 100


def test_triangle_inequality(houses):
    rng = np.random.default_rng(2)
    checked = 0
    for scene in houses:
        for _ in range(20):
            a, b, c = (jitter(rng, scene.sample_navigable(rng)) for _ in range(3))
            ab, ac, cb = geodesic_distance(scene, a, b), geodesic_distance(scene, a, c), geodesic_distance(scene, c, b)
            if not (np.isfinite(ac) and np.isfinite(cb)):
                continue
            checked += 1
            assert np.isfinite(ab)
            assert ab <= ac + cb + 0.1
    assert checked >= 50


def test_field_agrees_with_an_independent_8_connected_dijkstra(houses):
    """A 32-connected lattice path is at most as long as the 8-connected one (it has all of its
    moves), and not much shorter than the 8-connected one over 1.0824 (the 8-connected worst
    case in open space; next to obstacle corners it can be a little worse, hence the 5 cm)."""
    rng = np.random.default_rng(3)
    for scene in houses[:2]:
        grid = scene.navigability()
        goal = scene.sample_navigable(rng)
        field = distance_field(scene, goal)
        d8 = dijkstra8(grid.free, tuple(int(v) for v in grid.cell_of(goal[0], goal[2]))) * grid.resolution
        values = field.values
        # Same connected component: the knight-like moves never connect more.
        assert np.array_equal(np.isfinite(values), np.isfinite(d8))
        reach = np.isfinite(d8)
        assert (values[reach] <= d8[reach] + 1e-9).all()
        assert (values[reach] >= d8[reach] / math.sqrt(4 - 2 * math.sqrt(2)) - 0.05).all()
        # And clearly shorter on average: 8-connected errs by ~5 % on average, 32-connected <1.3 %.
        far = reach & (d8 > 2.0)
        assert np.mean(values[far] / d8[far]) < 0.99


def test_fields_sharing_a_grid_graph_equal_fields_on_a_fresh_graph(houses):
    """Each field writes its goal's links into the shared graph's virtual row: a field built
    after others (one goal with 25 links, one snapped with 1, one outside) must equal the same
    field on a graph of its own."""
    import copy

    scene = houses[0]
    grid = scene.navigability()
    rng = np.random.default_rng(11)
    open_goal = scene.sample_navigable(rng)
    blocked = np.argwhere(~grid.free[1:-1, 1:-1] & ndimage_dilated(grid.free)[1:-1, 1:-1]) + 1
    x, z = grid.cell_center(*blocked[0])
    goals = [open_goal, np.array([x, 0.0, z]), np.array([-5.0, 0.0, -5.0]), scene.sample_navigable(rng)]
    assert np.isfinite(DistanceField(grid, goals[1]).values).any()  # the snapped goal is linked
    for limit in (np.inf, 3.0):
        for goal in goals + goals[::-1]:
            shared = DistanceField(grid, goal, limit=limit)
            alone = DistanceField(copy.copy(grid), goal, limit=limit)
            np.testing.assert_array_equal(shared.values, alone.values)
            np.testing.assert_array_equal(shared._pred, alone._pred)


def ndimage_dilated(free: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return ndimage.binary_dilation(free)


def test_unreachable_points_are_infinite(houses):
    scene = houses[0]
    inside = scene.sample_navigable(np.random.default_rng(4))
    for outside in ([-5.0, 0.0, -5.0], [scene.width + 3.0, 0.0, 1.0], [-0.45, 0.0, scene.depth / 2]):
        assert geodesic_distance(scene, inside, outside) == np.inf
        assert geodesic_distance(scene, outside, inside) == np.inf
    field = DistanceField(scene.navigability(), [-5.0, 0.0, -5.0])
    assert field.goal_cell is None
    assert not np.isfinite(field.values).any()
    np.testing.assert_array_equal(field.next_point(inside), inside)


def test_points_just_off_the_free_cells_are_snapped(houses):
    scene = houses[1]
    grid = scene.navigability()
    rng = np.random.default_rng(5)
    goal = scene.sample_navigable(rng)
    field = distance_field(scene, goal)
    # Non-free cells right next to a reachable free cell.
    values = field.values
    rows, cols = grid.free.shape
    blocked = np.argwhere(~grid.free[1:-1, 1:-1]) + 1
    snapped = 0
    for i, j in blocked[rng.permutation(len(blocked))[:2000]]:
        if not np.isfinite(values[i - 1 : i + 2, j - 1 : j + 2]).any():
            continue
        x, z = grid.cell_center(i, j)
        p = np.array([x, 0.0, z])
        d = field.distance(p)
        assert np.isfinite(d)
        assert d >= euclid(p, goal) - 1e-6
        snapped += 1
    assert snapped > 50


def test_distance_shapes(houses):
    scene = houses[0]
    rng = np.random.default_rng(6)
    field = distance_field(scene, scene.sample_navigable(rng))
    p = np.stack([scene.sample_navigable(rng) for _ in range(10)]).reshape(2, 5, 3)
    assert isinstance(field.distance(p[0, 0]), float)
    out = field.distance(p)
    assert out.shape == (2, 5)
    assert out[1, 3] == field.distance(p[1, 3])
    with pytest.raises(ValueError):
        field.distance(np.zeros((4, 2)))


def test_next_point_goes_ahead_along_the_geodesic(houses):
    rng = np.random.default_rng(7)
    checked = seen = 0
    for scene in houses:
        grid = scene.navigability()
        goal = scene.sample_navigable(rng)
        field = distance_field(scene, goal)
        for _ in range(40):
            p = jitter(rng, scene.sample_navigable(rng))
            d = field.distance(p)
            if not np.isfinite(d) or d < 0.3:
                continue
            q = field.next_point(p, lookahead=0.5)
            checked += 1
            assert q.shape == (3,)
            assert q[1] == p[1]
            assert euclid(p, q) <= 0.5 + 1e-9
            assert field.distance(q) < d
            seen += dense_line_free(grid, p, q)
    assert checked >= 100
    assert seen >= 0.95 * checked
    # Near the goal, in sight: the goal point itself.
    near = goal + np.array([0.02, 0.0, 0.0])
    if grid.is_free(near[0], near[2]):
        np.testing.assert_allclose(field.next_point(near, 0.5)[[0, 2]], goal[[0, 2]])


def test_path_runs_from_the_position_to_the_goal(houses):
    scene = houses[2]
    rng = np.random.default_rng(8)
    a, b, _ = reachable_pairs(scene, rng, 1)[0]
    field = distance_field(scene, b)
    path = field.path(a)
    assert euclid(path[0], a) <= 2 * math.sqrt(2) * 0.05 + 1e-9  # an entry cell around a
    assert euclid(path[-1], b) < 1e-5
    length = np.sum(np.hypot(*np.diff(path[:, [0, 2]], axis=0).T))
    assert euclid(a, path[0]) + length == pytest.approx(field.distance(a), abs=1e-5)


def test_cache_returns_the_same_field_and_stays_bounded(houses, monkeypatch):
    scene = houses[3]
    rng = np.random.default_rng(9)
    goal = scene.sample_navigable(rng)
    f1 = distance_field(scene, goal)
    assert distance_field(scene, goal + 1e-8) is f1  # same micrometre
    assert distance_field(scene, goal + np.array([1e-5, 0, 0])) is not f1
    assert distance_field(scene, goal, radius=0.15) is not f1
    assert distance_field(generate_scene(3), goal) is not f1  # another Scene object
    monkeypatch.setattr(nav, "_CACHE_SIZE", 4)
    for _ in range(10):
        distance_field(scene, scene.sample_navigable(rng))
    assert len(nav._fields) <= 4
    nav.clear_cache()
    assert len(nav._fields) == 0
    assert distance_field(scene, goal) is not f1


def test_grid_graphs_are_built_once_per_grid_up_to_a_memory_budget(houses, monkeypatch):
    """A training run's envs cycle through many houses: each grid's graph must be built once, not
    once per episode start (a count-bounded cache of 8 rebuilt one at nearly every episode in the
    v2 buildings); only the byte budget evicts."""
    builds = []
    real = grid_graph.build_tables
    monkeypatch.setattr(grid_graph, "build_tables", lambda grid: builds.append(id(grid)) or real(grid))
    monkeypatch.setattr(grid_graph, "graphs", grid_graph.OrderedDict())
    grids = [h.navigability(r) for h in houses for r in (0.1, 0.15)]  # 10 grids, more than the old 8
    rng = np.random.default_rng(12)
    for _ in range(3):
        for scene, grid in zip([h for h in houses for _ in (0, 1)], grids):
            DistanceField(grid, scene.sample_navigable(rng))
    assert len(builds) == len(grids)
    # Over the budget, the least recently used graphs go, and at least the newest stays.
    monkeypatch.setattr(grid_graph, "GRAPH_CACHE_BYTES", 1)
    new = houses[0].navigability(0.2)
    DistanceField(new, houses[0].sample_navigable(rng))
    assert list(grid_graph.graphs) == [id(new)]


def test_field_build_time(houses):
    nav.clear_cache()
    rng = np.random.default_rng(10)
    first, later = [], []
    for scene in houses:
        grid = scene.navigability()
        t = time.perf_counter()
        DistanceField(grid, scene.sample_navigable(rng))  # builds the grid graph too
        first.append(time.perf_counter() - t)
        t = time.perf_counter()
        DistanceField(grid, scene.sample_navigable(rng))
        later.append(time.perf_counter() - t)
    print(f"field build: first on a grid {1e3 * np.median(first):.1f} ms, later {1e3 * np.median(later):.1f} ms (median)")
    assert np.median(first) < 0.3
    assert np.median(later) < 0.1


# --- follower -------------------------------------------------------------------------------
def open_spot(scene, clearance=1.0):
    grid = scene.navigability()
    i, j = np.unravel_index(np.argmax(grid.clearance), grid.clearance.shape)
    if grid.clearance[i, j] < clearance:
        return None
    x, z = grid.cell_center(i, j)
    return np.array([x, 0.0, z])


def test_follower_turns_toward_the_goal(houses):
    scene = next(s for s in houses if open_spot(s) is not None)
    p = open_spot(scene)
    follower = ShortestPathFollower(scene)
    # Heading 0 looks along -z; positive turns left, toward -x.
    assert follower.get_next_action(p, 0.0, p + [0.0, 0.0, -0.8]) == MOVE_FORWARD
    assert follower.get_next_action(p, 0.0, p + [-0.8, 0.0, 0.0]) == TURN_LEFT
    assert follower.get_next_action(p, 0.0, p + [0.8, 0.0, 0.0]) == TURN_RIGHT
    assert follower.get_next_action(p, math.pi / 2, p + [-0.8, 0.0, 0.0]) == MOVE_FORWARD
    assert follower.get_next_action(p, math.pi / 2, p + [0.0, 0.0, 0.8]) == TURN_LEFT
    assert follower.get_next_action(p, 0.0, p + [0.3, 0.0, 0.0]) == STOP
    # Within half a turn of the target: forward.
    assert follower.get_next_action(p, math.radians(7), p + [0.0, 0.0, -0.8]) == MOVE_FORWARD
    assert follower.get_next_action(p, math.radians(8), p + [0.0, 0.0, -0.8]) == TURN_RIGHT


def test_follower_stops_for_an_unreachable_goal(houses):
    scene = houses[0]
    follower = ShortestPathFollower(scene)
    start = scene.sample_navigable(np.random.default_rng(11))
    assert follower.get_next_action(start, 0.0, [-5.0, 0.0, -5.0]) == STOP


def _success_rate(seeds_or_scenes, pairs_per_house, strict, seed):
    rng = np.random.default_rng(seed)
    ok = total = 0
    failures = []
    for scene in seeds_or_scenes:
        scene = generate_scene(scene) if isinstance(scene, int) else scene
        follower = ShortestPathFollower(scene)
        for a, b, heading in reachable_pairs(scene, rng, pairs_per_house):
            stopped, pos, _ = run_episode(scene, follower, a, b, heading, strict)
            total += 1
            if stopped and euclid(pos, b) < 0.5:
                ok += 1
            else:
                failures.append((scene.seed, a.tolist(), b.tolist(), heading))
    return ok / total, failures


@pytest.mark.parametrize("strict", [False, True], ids=["endpoint", "segment"])
def test_follower_reaches_the_goal(houses, strict):
    t = time.perf_counter()
    rate, failures = _success_rate(houses, 10, strict, seed=12)
    print(f"follower success {rate:.3f} in {time.perf_counter() - t:.1f} s")
    assert rate >= 0.99, failures


@pytest.mark.slow
@pytest.mark.parametrize("strict", [False, True], ids=["endpoint", "segment"])
def test_follower_reaches_the_goal_in_50_houses(strict):
    rate, failures = _success_rate(range(100, 150), 4, strict, seed=13)
    print(f"follower success over 50 houses: {rate:.3f}")
    assert rate >= 0.99, failures


def test_path_following_visits_the_nodes_in_order(houses):
    rng = np.random.default_rng(14)
    for scene in houses[:3]:
        follower = ShortestPathFollower(scene)
        start = scene.sample_navigable(rng)
        field = distance_field(scene, start)
        # Three nodes in the start's component, each far from the one before.
        nodes = []
        prev = start
        while len(nodes) < 3:
            p = scene.sample_navigable(rng)
            if np.isfinite(field.distance(p)) and euclid(p, prev) > 1.5:
                nodes.append(p)
                prev = p
        nodes = np.stack(nodes)
        sim = TinySim(scene, start, rng.uniform(-math.pi, math.pi))
        follower.reset()
        index, passed = 0, []
        for _ in range(3 * MAX_STEPS):
            action, new_index = follower.get_next_action_path(sim.position, sim.heading, nodes, index)
            assert index <= new_index <= len(nodes) - 1
            for k in range(index, new_index):
                assert euclid(sim.position, nodes[k]) < 0.5  # passed only when reached
                passed.append(k)
            index = new_index
            if action == STOP:
                break
            sim.step(action)
        assert action == STOP
        assert index == len(nodes) - 1
        assert passed == list(range(len(nodes) - 1))
        assert euclid(sim.position, nodes[-1]) < 0.5


def _path_toward(scene, rng, n: int) -> np.ndarray:
    """``n`` reachable nodes, each 1 m or more from the next and 0.6 m geodesically nearer the last (the goal)."""
    goal = scene.sample_navigable(rng)
    nodes, to_goal = [goal], 0.0
    for _ in range(5000):
        p = scene.sample_navigable(rng)
        d = geodesic_distance(scene, p, goal)
        if np.isfinite(d) and d > to_goal + 0.6 and euclid(p, nodes[0]) > 1.0:
            nodes.insert(0, p)
            to_goal = d
            if len(nodes) == n:
                break
    assert len(nodes) == n
    return np.stack(nodes)


def test_distances_of_many_fields_at_one_point_are_each_fields_distance(houses):
    scene = houses[1]
    rng = np.random.default_rng(17)
    fields = [distance_field(scene, scene.sample_navigable(rng)) for _ in range(5)]
    fields.append(distance_field(scene, scene.sample_navigable(rng), radius=0.2))  # another grid: its own entries
    # Points on the floor, and up to 1.5 m off it (into walls and furniture: snapped, or unreachable).
    points = [scene.sample_navigable(rng) for _ in range(40)]
    points += [p + np.array([rng.uniform(-1.5, 1.5), 0.0, rng.uniform(-1.5, 1.5)]) for p in points]
    expected = np.array([[f.distance(p) for f in fields] for p in points])
    assert np.isinf(expected).any() and np.isfinite(expected).any()
    got = np.array([nav.distances(fields, p) for p in points])
    assert np.array_equal(got, expected)  # the same floats, inf included


def test_each_field_at_its_own_point_is_that_fields_distance(houses):
    # The vector env's batched query: fields of two houses and two grids, points on and off the floor.
    rng = np.random.default_rng(23)
    fields, points = [], []
    for k in range(24):
        scene = houses[k % 2]
        fields.append(distance_field(scene, scene.sample_navigable(rng), radius=0.2 if k % 5 == 0 else AGENT_RADIUS))
        p = scene.sample_navigable(rng)
        points.append(p if k % 3 else p + np.array([rng.uniform(-1.5, 1.5), 0.0, rng.uniform(-1.5, 1.5)]))
    expected = np.array([f.distance(p) for f, p in zip(fields, points, strict=True)])
    assert np.isinf(expected).any() and np.isfinite(expected).sum() > 12
    assert np.array_equal(nav.distance_each(fields, np.stack(points)), expected)  # the same floats, inf included
    with pytest.raises(ValueError, match="one per field"):
        nav.distance_each(fields, np.stack(points[:3]))


def test_law_oracle_heads_for_the_nearest_node_ahead_never_back(houses):
    rng = np.random.default_rng(16)
    for scene in houses[:3]:
        nodes = _path_toward(scene, rng, 4)
        goal_d = np.array([geodesic_distance(scene, q, nodes[-1]) for q in nodes])
        # Dropped on node 2, having never reached node 1 (a DAgger rollout that cut a corner): the in-order rule sends
        # the agent back to node 1; LAW's goes on to node 3, the only node nearer the goal.
        assert ShortestPathFollower(scene).get_next_action_path(nodes[2], 0.0, nodes, 1)[1] == 1
        action, k = ShortestPathFollower(scene).get_next_action_ahead(nodes[2], 0.0, nodes)
        assert (k, action != STOP) == (3, True)
        # Walked from node 0: every node headed for is nearer the goal than the agent and the nearest such one that
        # is not already reached (the rule, recomputed here with plain geodesic distances), and it ends in STOP there.
        follower = ShortestPathFollower(scene)
        sim = TinySim(scene, nodes[0], rng.uniform(-math.pi, math.pi))
        for _ in range(3 * MAX_STEPS):
            action, k = follower.get_next_action_ahead(sim.position, sim.heading, nodes)
            here = geodesic_distance(scene, sim.position, nodes[-1])
            near = np.array([geodesic_distance(scene, sim.position, q) for q in nodes])
            ok = (goal_d < here) & (near >= 0.5)
            if action == STOP:
                break
            assert ok.any() and k == int(np.flatnonzero(ok)[np.argmin(near[ok])])
            sim.step(action)
        assert action == STOP and k == 3
        assert geodesic_distance(scene, sim.position, nodes[-1]) < 0.5
    # No nodes: STOP; only the goal, reached: STOP.
    assert ShortestPathFollower(scene).get_next_action_ahead(nodes[-1], 0.0, np.zeros((0, 3))) == (STOP, 0)
    assert ShortestPathFollower(scene).get_next_action_ahead(nodes[-1], 0.0, nodes) == (STOP, 3)


def test_path_following_edge_cases(houses):
    scene = houses[0]
    follower = ShortestPathFollower(scene)
    p = scene.sample_navigable(np.random.default_rng(15))
    assert follower.get_next_action_path(p, 0.0, np.zeros((0, 3)), 0) == (STOP, 0)
    # A single node that is reached: STOP there; nodes reached at once are passed, but never the last.
    assert follower.get_next_action_path(p, 0.0, p[None], 0) == (STOP, 0)
    action, index = follower.get_next_action_path(p, 0.0, np.stack([p, p, p]), 0)
    assert (action, index) == (STOP, 2)
    # An unreachable node in the middle is passed, not stopped at.
    far = np.array([-5.0, 0.0, -5.0])
    q = next(x for x in (scene.sample_navigable(np.random.default_rng(s)) for s in range(100)) if geodesic_distance(scene, p, x) > 1.0)
    action, index = follower.get_next_action_path(p, 0.0, np.stack([far, q]), 0)
    assert index == 1
    assert action != STOP


def test_follower_plans_its_way_into_a_passage_one_cell_wide():
    # Found by the success-rate runs: the way to the goal squeezes between furniture and a wall
    # through free cells one cell wide, which no 15 deg heading from this start lines up with.
    # (Re-found by scanning seeds after the grid's clearance became exact near obstacles.)
    scene = generate_scene(1)
    start, goal, heading = np.array([1.675, 0.0, 0.425]), np.array([5.775, 0.0, 6.175]), -1.3797324654074306
    follower = ShortestPathFollower(scene)
    searches = []
    search = follower._search
    follower._search = lambda *a: searches.append(search(*a)) or searches[-1]
    stopped, pos, steps = run_episode(scene, follower, start, goal, heading, strict=True)
    assert stopped and euclid(pos, goal) < 0.5, (pos, steps)
    assert any(plan is not None for plan in searches)


def test_follower_does_not_push_again_into_a_refused_step(houses):
    scene = next(s for s in houses if open_spot(s) is not None)
    p = open_spot(scene)
    goal = p + [0.0, 0.0, -0.8]
    follower = ShortestPathFollower(scene)
    assert follower.get_next_action(p, 0.0, goal) == MOVE_FORWARD
    # The environment refused the step (the agent did not move): try something else.
    assert follower.get_next_action(p, 0.0, goal) in (TURN_LEFT, TURN_RIGHT)
    follower.reset()
    assert follower.get_next_action(p, 0.0, goal) == MOVE_FORWARD


def _brute_clearance(scene, x, z):
    d = np.minimum(np.minimum(x, scene.width - x), np.minimum(z, scene.depth - z))
    for b in scene.obstacles():
        d = np.minimum(d, b.distance(x, z))
    return d


@pytest.mark.parametrize("seed", [0, 7])
def test_grid_clearance_is_exact_near_obstacles_and_a_lower_bound_elsewhere(seed):
    scene = generate_scene(seed)
    grid = scene.navigability()
    rng = np.random.default_rng(seed)
    rows, cols = grid.clearance.shape
    i, j = rng.integers(0, rows, 4000), rng.integers(0, cols, 4000)
    x = grid.origin[0] + (j + 0.5) * grid.resolution
    z = grid.origin[1] + (i + 0.5) * grid.resolution
    inside = (x > 0) & (x < scene.width) & (z > 0) & (z < scene.depth)
    truth = _brute_clearance(scene, x[inside], z[inside])
    got = grid.clearance[i[inside], j[inside]]
    assert (got <= truth + 1e-9).all()  # never claims more room than there is
    near = truth < 0.5
    np.testing.assert_allclose(got[near], truth[near], atol=1e-9)
    assert (grid.clearance[i[~inside], j[~inside]] == 0).all()


def test_grid_sees_a_box_thinner_than_a_cell_between_cell_centres():
    from tinav.scene.scene import Box, Room, Scene, SceneObject

    room = Room(0, "bedroom", (0.0, 0.0, 4.0, 4.0), (150, 120, 90), (90, 60, 40), 0.5, (200, 190, 180), (230, 230, 220))
    # 2 cm thick, between the centres at x = 1.975 and 2.025 of the 5 cm grid.
    panel = Box(2.0, 2.0, 0.01, 0.8, 0.0, 0.0, 2.0)
    scene = Scene(0, 4.0, 4.0, 2.5, [room], [], [], [0], [SceneObject(1, "door", 0, panel, (panel,), (10, 10, 10), "black")])
    grid = scene.navigability()
    # Cell centres at 11.5, 6.5, 1.5 cm from the panel on each side: free only beyond the 10 cm radius.
    free = [grid.is_free(x, 2.0) for x in (1.875, 1.925, 1.975, 2.025, 2.075, 2.125)]
    assert free == [True, False, False, False, False, True]
    assert not segments_free(grid, np.array([1.5, 2.0]), np.array([[2.5, 2.0]]))[0]
    assert segments_free(grid, np.array([1.5, 1.0]), np.array([[2.5, 1.0]]))[0]  # past the panel's end


def test_distance_snapped_moves_unreachable_points_to_the_nearest_reachable_cell(houses):
    scene = houses[0]
    grid = scene.navigability()
    rng = np.random.default_rng(3)
    goal = scene.sample_navigable(rng)
    field = distance_field(scene, goal)
    reach = np.isfinite(field.values)
    # A point outside the house, farther than the snap distance from any free cell, is
    # unreachable; snapped it gets the nearest reachable cell's value plus the offset (by brute
    # force over the reachable cells).
    p = np.array([-0.45, 0.0, scene.depth / 2])
    cells = np.argwhere(reach)
    centres = np.stack([grid.origin[0] + (cells[:, 1] + 0.5) * grid.resolution, grid.origin[1] + (cells[:, 0] + 0.5) * grid.resolution], 1)
    off = np.hypot(centres[:, 0] - p[0], centres[:, 1] - p[2])
    k = np.argmin(off)
    assert field.distance(p) == np.inf
    assert field.distance_snapped(p) == pytest.approx(field.values[tuple(cells[k])] + off[k])
    q = scene.sample_navigable(rng)
    assert field.distance_snapped(q) == field.distance(q)  # reachable points are unchanged
