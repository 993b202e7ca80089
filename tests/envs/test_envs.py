import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import SyncVectorEnv

import tinav.envs
from tinav.data import Episode
from tinav.envs.waypoint import NUM_VIEWS
from tinav.scene import AGENT_RADIUS, generate_scene
from tinav.sim import Mover

# Warnings check_env may raise that are expected for this env: none so far.
ALLOWED_WARNINGS: tuple[str, ...] = ()


@pytest.mark.parametrize("env_id", tinav.envs.ENV_IDS)
def test_check_env_passes_without_warnings(env_id, episodes, store):
    env = gym.make(env_id, episodes=episodes, scenes=store, width=32, height=32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert unexpected == []


def _rollout(env, seed, steps):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [(obs, 0.0, info)]
    for _ in range(steps):
        obs, r, te, tr, info = env.step(env.action_space.sample())
        trace.append((obs, r, info))
        if te or tr:
            obs, info = env.reset()
            trace.append((obs, 0.0, info))
    return trace


def test_same_seed_same_rollout_for_100_steps(episodes, store):
    a = _rollout(gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=48, height=48, semantic=True), 7, 100)
    b = _rollout(gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=48, height=48, semantic=True), 7, 100)
    assert len(a) == len(b) >= 101
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        assert ra == rb
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_array_equal(ia[k], ib[k])
    moved = {tuple(np.round(i["position"], 3)) for _, _, i in a}
    assert len(moved) > 5  # the rollout really moved


@pytest.mark.parametrize("env_id", tinav.envs.ENV_IDS)
def test_native_vector_env_matches_sync_vector_env(env_id, episodes, store):
    n = 3
    kw = dict(episodes=episodes, scenes=store, width=40, height=40, step_measures=True)  # the same info keys on every step
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    sync = SyncVectorEnv([lambda: gym.make(env_id, **kw) for _ in range(n)])
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"]
    on, inn = native.reset(seed=3)
    os_, ins = sync.reset(seed=3)
    sync.action_space.seed(5)
    steps = 60 if env_id == "tinav/VLNCE-v0" else 25
    ends = 0
    for _ in range(steps):
        for k in on:
            np.testing.assert_array_equal(on[k], os_[k])
        for k in ins:
            for kk in ins[k] if isinstance(ins[k], dict) else [None]:  # collisions: {count, is_collision}
                a, b = (inn[k], ins[k]) if kk is None else (inn[k][kk], ins[k][kk])
                np.testing.assert_array_equal(a, b)
        act = sync.action_space.sample()
        if env_id == "tinav/VLNCE-v0":
            act = np.where(np.random.default_rng(len(str(act))).random(n) < 0.04, 0, act)  # a few STOPs
        on, rn, tn, trn, inn = native.step(act)
        os_, rs, ts, trs, ins = sync.step(act)
        np.testing.assert_array_equal(rn, rs)
        np.testing.assert_array_equal(tn, ts)
        np.testing.assert_array_equal(trn, trs)
        assert inn.keys() == ins.keys()
        ends += int(tn.sum() + trn.sum())
    assert ends > 0  # autoreset was exercised


# --- movement ------------------------------------------------------------------------------------
def _min_clearance(obstacles, p):
    return min(float(b.distance(p[0], p[2])) for b in obstacles)


def _random_walk(n_houses, n_actions, seed, **options):
    scenes = [generate_scene(1000 + s, **options) for s in range(n_houses)]
    obstacles = [s.obstacles() for s in scenes]
    rng = np.random.default_rng(seed)
    mover = Mover()
    pos = np.stack([s.sample_navigable(rng) for s in scenes])
    head = rng.uniform(-np.pi, np.pi, n_houses)
    worst = np.inf
    steps = n_actions // n_houses
    for t in range(steps):
        a = rng.integers(1, 4, n_houses)
        new, _ = mover.forward(scenes, pos, head, np.where(a == 1, 0.25, 0.0))
        assert np.all(np.hypot(*(new - pos)[:, [0, 2]].T) <= 0.25 + 1e-6)
        pos = new
        head = mover.turn(head, np.where(a == 2, 1.0, np.where(a == 3, -1.0, 0.0)))
        if t % 50 == 0:  # occasionally restart somewhere else, to see more of each house
            k = int(rng.integers(n_houses))
            pos[k] = scenes[k].sample_navigable(rng)
        for i in range(n_houses):
            worst = min(worst, _min_clearance(obstacles[i], pos[i]))
            assert 0 <= pos[i, 0] <= scenes[i].width and 0 <= pos[i, 2] <= scenes[i].depth
    return worst


def test_random_actions_never_end_inside_an_obstacle():
    worst = _random_walk(n_houses=4, n_actions=6000, seed=0)
    assert worst >= AGENT_RADIUS - 1e-3, worst


@pytest.mark.slow
def test_100k_random_actions_over_10_v2_buildings_never_inside():
    from tinav.data.trajectories import BUILDING_OPTIONS

    worst = _random_walk(n_houses=10, n_actions=100_000, seed=2, **BUILDING_OPTIONS)
    assert worst >= AGENT_RADIUS - 1e-3, worst


@pytest.mark.slow
def test_100k_random_actions_over_20_houses_never_inside():
    worst = _random_walk(n_houses=20, n_actions=100_000, seed=1)
    assert worst >= AGENT_RADIUS - 1e-3, worst


def test_sliding_keeps_the_motion_along_a_wall():
    scene = generate_scene(0)
    room = max(scene.rooms, key=lambda r: r.area)
    x0, z0, x1, z1 = room.rect
    mover = Mover()
    # 0.2 m from the inner face of the room's -z wall, in the middle of it, heading 45° into it.
    z = z0 + 0.05 + 0.2
    xs = np.linspace(x0 + 1.0, x1 - 1.0, 25)
    obstacles = scene.obstacles()
    for x in xs:
        p = np.array([[x, 0.0, z]])
        lane = [np.array([x - s, 0.0, z0 + 0.05 + 0.102]) for s in np.linspace(0.0, 0.7, 15)]
        if _min_clearance(obstacles, p[0]) < 0.199 or min(_min_clearance(obstacles, q) for q in lane) < 0.1015:
            continue  # furniture or a wall-mounted item here: try another stretch
        heading = np.array([math.radians(45.0)])  # forward = (-sin, -cos): toward -x and -z
        pos = p
        for _ in range(3):
            pos, hit = mover.forward([scene], pos, heading)
        moved = pos[0] - p[0]
        assert hit[0], "the third step should touch the wall"
        assert moved[0] < -0.35, f"should slide along -x, moved {moved}"
        assert _min_clearance(obstacles, pos[0]) >= AGENT_RADIUS - 1e-3
        return
    pytest.fail("found no clear wall stretch to test")


# --- waypoint env ------------------------------------------------------------------------------------
def test_waypoint_step_is_turn_then_forward_steps(episodes, store):
    env = gym.make("tinav/VLNCE-Waypoint-v0", episodes=episodes, scenes=store, width=32, height=32).unwrapped
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (NUM_VIEWS, 32, 32, 3) and obs["depth"].shape == (NUM_VIEWS, 32, 32, 1)
    h0 = info["heading"]
    before = len(env.core.path[0])
    _, _, te, tr, info = env.step({"stop": 0, "heading": np.float32(0.5), "distance": np.float32(1.1)})
    assert len(env.core.path[0]) - before == 4  # int(1.1 / 0.25) forward steps, each recorded
    assert math.isclose(math.remainder(info["heading"] - h0 - 0.5, 2 * math.pi), 0.0, abs_tol=1e-6)
    for _ in range(25):
        if te or tr:
            break
        _, _, te, tr, info = env.step({"stop": 0, "heading": np.float32(0.0), "distance": np.float32(0.0)})
    assert tr and not te and env.core.steps[0] == 20  # at most 20 decisions
    assert "spl" in info


def _clear_move(env, seed, heading, distance):
    """Reset ``env`` and return the start pose, if a straight move of ``heading, distance`` there is collision-free."""
    _, info = env.reset(seed=seed)
    mover = Mover(AGENT_RADIUS, 0.05)
    p, h = np.array(info["position"], float), info["heading"] + heading
    for _ in range(int(distance / 0.05) + 2):
        new, hit = mover.forward([env.core.scene[0]], p[None], np.array([h]))
        if hit[0]:
            return None
        p = new[0]
    return np.array(info["position"], float), info["heading"]


def test_waypoint_follower_walks_to_the_waypoint_in_low_level_actions(episodes, store):
    kw = {"episodes": episodes, "scenes": store, "width": 16, "height": 16}
    env = gym.make("tinav/VLNCE-Waypoint-v0", waypoint_follower=True, **kw).unwrapped
    low = gym.make("tinav/VLNCE-v0", **kw).unwrapped
    heading, distance = 0.6, 1.5
    for seed in range(20):
        start = _clear_move(env, seed, heading, distance)
        if start is not None:
            break
    else:
        pytest.fail("found no clear straight move to test")
    env.reset(seed=seed)
    _, _, _, _, info = env.step({"stop": 0, "heading": np.float32(heading), "distance": np.float32(distance)})
    acts = env.follower_actions[0]
    # first the turns toward the waypoint (0.6 rad is 34.4 degrees: two of 15), then at most int(1.5 / 0.25) steps
    assert acts[:2] == [2, 2] and 0 < acts.count(1) <= 6
    target = start[0] + distance * np.array([-math.sin(start[1] + heading), 0.0, -math.cos(start[1] + heading)])
    end = np.array(info["position"])
    assert math.hypot(*(end - target)[[0, 2]]) < 0.125 + distance * math.sin(math.radians(7.5))
    # the same actions in tinav/VLNCE-v0 from the same start give the same pose and path (a turn there logs its pose again)
    _, linfo = low.reset(seed=seed)
    np.testing.assert_array_equal(linfo["position"], start[0])
    for a in acts:
        _, _, _, _, linfo = low.step(a)
    np.testing.assert_array_equal(linfo["position"], info["position"])
    assert linfo["heading"] == info["heading"]
    path = np.array(low.core.path[0])
    moved = np.r_[True, np.any(path[1:] != path[:-1], axis=1)]
    np.testing.assert_array_equal(path[moved], np.array(env.core.path[0]))


def test_panorama_view_k_equals_single_view_turned(episodes, store):
    env = gym.make("tinav/VLNCE-Waypoint-v0", episodes=episodes, scenes=store, width=32, height=32).unwrapped
    obs, info = env.reset(seed=1)
    r = env.core.renderer
    k = 3
    single = r.render(env.core.scene[0], info["position"][None], [info["heading"] + k * math.pi / 6])
    np.testing.assert_array_equal(obs["rgb"][k], single["rgb"][0])


# --- bad input ---------------------------------------------------------------------------------------
def test_out_of_range_actions_give_one_line_errors(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=16, height=16).unwrapped
    env.reset(seed=0)
    for bad in (4, -1, 1.5, "left"):
        with pytest.raises(ValueError) as e:
            env.step(bad)
        assert "\n" not in str(e.value) and "Discrete(4)" in str(e.value)
    wenv = gym.make("tinav/VLNCE-Waypoint-v0", episodes=episodes, scenes=store, width=16, height=16).unwrapped
    wenv.reset(seed=0)
    with pytest.raises(ValueError, match="distance"):
        wenv.step({"stop": 0, "heading": 0.0, "distance": 7.0})
    with pytest.raises(ValueError, match="keys"):
        wenv.step(2)


def _with_start(ep: Episode, start) -> Episode:
    return Episode(**{**ep.__dict__, "start_position": np.asarray(start, float), "episode_id": 999})


def test_episode_starting_inside_geometry_is_refused(episodes, store, houses):
    ep = episodes[0]
    scene = store.get(ep.scene_id)
    obj = next(o for o in scene.objects if o.box.is_obstacle() and o.category != "door")
    bad = _with_start(ep, [obj.box.cx, 0.0, obj.box.cz])
    # Refused when the env loads its episodes (off the free floor), or at the latest on reset (exact shapes).
    with pytest.raises(ValueError, match=r"episode 999 .*start_position.*(inside geometry|not on free floor)"):
        gym.make("tinav/VLNCE-v0", episodes=[bad], scenes=store, width=16, height=16).reset(seed=0)


def test_episode_starting_outside_the_house_is_refused(episodes, store):
    bad = _with_start(episodes[0], [-5.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="episode 999 .*outside the house"):
        gym.make("tinav/VLNCE-v0", episodes=[bad], scenes=store, width=16, height=16)


def test_topdown_and_render(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=24, height=24, render_mode="rgb_array").unwrapped
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), obs["rgb"])
    top = env.topdown()
    assert top.ndim == 3 and top.shape[2] == 3 and top.std() > 10


def test_episode_end_info_has_all_metrics(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=16, height=16).unwrapped
    env.reset(seed=0)
    _, _, te, _, info = env.step(0)
    assert te
    for key in ("trajectory_length", "navigation_error", "oracle_success", "success", "spl", "distance_to_goal", "collided", "heading"):
        assert key in info
    assert info["trajectory_length"] == 0.0


# --- the expert in the real physics -------------------------------------------------------------------
def _expert_success_rate(n_houses: int, pairs: int, seed: int) -> float:
    from tinav.nav import ShortestPathFollower, geodesic_distance

    rng = np.random.default_rng(seed)
    mover = Mover()
    reached = total = 0
    for h in range(n_houses):
        scene = generate_scene(5000 + h)
        follower = ShortestPathFollower(scene)
        for _ in range(pairs):
            start, goal = scene.sample_navigable(rng), scene.sample_navigable(rng)
            if not np.isfinite(geodesic_distance(scene, start, goal)):
                continue
            follower.reset()
            pos, head = start[None].copy(), np.array([rng.uniform(-np.pi, np.pi)])
            for _ in range(500):
                a = follower.get_next_action(pos[0], head[0], goal)
                if a == 0:
                    break
                if a == 1:
                    pos, _ = mover.forward([scene], pos, head)
                else:
                    head = mover.turn(head, np.array([1.0 if a == 2 else -1.0]))
            total += 1
            # Judged independently of the follower's own geodesic: straight-line distance.
            reached += int(np.hypot(pos[0, 0] - goal[0], pos[0, 2] - goal[2]) < 0.5)
    return reached / total


def test_follower_reaches_goals_with_sliding_physics():
    rate = _expert_success_rate(n_houses=4, pairs=6, seed=0)
    assert rate >= 0.99, rate


@pytest.mark.slow
def test_follower_reaches_99_percent_of_goals_in_50_houses():
    rate = _expert_success_rate(n_houses=50, pairs=4, seed=1)
    assert rate >= 0.99, rate


def test_sensors_have_their_own_resolutions(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=40, height=30, depth_width=24, depth_height=20, semantic=True)
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == (30, 40, 3) and obs["semantic"].shape == (30, 40) and obs["depth"].shape == (20, 24, 1)
    assert env.observation_space.contains(obs)
    # The depth image is a real render at its own size, not a resize: it matches a direct render.
    from tinav.render import Renderer

    u = env.unwrapped
    direct = Renderer(24, 20).render(u.core.scene[0], u.core.position[:1], u.core.heading[:1], rgb=False)["depth"][0]
    np.testing.assert_allclose(obs["depth"][..., 0], direct / 10.0, rtol=1e-6)


def test_vector_step_before_reset_and_fractional_stop_are_one_line_errors(episodes, store):
    venv = gym.make_vec(
        "tinav/VLNCE-v0", num_envs=2, vectorization_mode="vector_entry_point", episodes=episodes, scenes=store, width=16, height=16
    )
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.array([1, 1]))
    wenv = gym.make("tinav/VLNCE-Waypoint-v0", episodes=episodes, scenes=store, width=16, height=16).unwrapped
    wenv.reset(seed=0)
    with pytest.raises(ValueError, match="stop"):
        wenv.step({"stop": 0.7, "heading": 0.0, "distance": 1.0})


def test_a_refused_episode_leaves_the_row_as_it_was(episodes, store):
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=16, height=16).unwrapped
    env.reset(seed=0)
    before = (env.core.episode[0], env.core.position[0].copy(), env.core.distance[0])
    bad = Episode(**{**episodes[1].__dict__, "goal_position": np.array([-3.0, 0.0, 1.0]), "episode_id": 998})
    with pytest.raises(ValueError, match="goals"):
        env.core.begin(0, bad)
    assert env.core.episode[0] is before[0] and env.core.distance[0] == before[2]
    np.testing.assert_array_equal(env.core.position[0], before[1])


def test_the_camera_is_1_25_m_above_the_floor_it_sees(episodes, store):
    # VLN-CE's camera height, read back from the depth of the floor (issue 43, bug 6): the bottom-centre pixel of a
    # pinhole camera looks down at tan(vfov / 2) (h - 1) / h, so where it sees the floor, z-depth times that slope is
    # the height. An obstacle in front of the floor is nearer; the highest value over 24 headings is the floor's.
    h = w = 64
    env = gym.make("tinav/VLNCE-v0", episodes=episodes, scenes=store, width=w, height=h)
    obs, _ = env.reset(seed=0)
    slope = math.tan(math.radians(90.0) / 2) * (h - 1) / h
    seen = []
    for _ in range(24):
        seen.append(float(obs["depth"][h - 1, w // 2 - 1 : w // 2 + 1, 0].mean()) * 10.0 * slope)  # depth is normalised by 10 m
        obs, *_ = env.step(2)  # TURN_LEFT, 15 degrees
    seen = np.array(seen)
    assert abs(seen.max() - 1.25) < 0.005, seen
    assert (np.abs(seen - 1.25) < 0.005).sum() >= 6, seen  # the floor, seen from several headings
