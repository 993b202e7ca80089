import math

import numpy as np
import pytest

from tinav.agent.waypoints import (
    NUM_ANGLES,
    NUM_DISTANCES,
    free_profile,
    ground_truth_waypoints,
    nms,
    relative_xz,
    target_heatmap,
    waypoint_metrics,
)
from tinav.scene import generate_scene


@pytest.fixture(scope="module")
def house():
    return generate_scene(1003, min_rooms=6, max_rooms=9, room_area=(12.0, 20.0))


def test_free_profile_stops_at_obstacles(house):
    rng = np.random.default_rng(0)
    obstacles = house.obstacles()
    for _ in range(5):
        p = house.sample_navigable(rng)
        prof = free_profile(house, p, 0.0)
        assert prof.shape == (NUM_ANGLES,) and prof.min() >= 0 and prof.max() <= 3.0
        for k in range(0, NUM_ANGLES, 10):
            if prof[k] >= 3.0:
                continue
            # Independent check: just past the reach, the disc touches an obstacle box.
            q = p[[0, 2]] + relative_xz(0.0, k * 2 * math.pi / NUM_ANGLES, prof[k] + 0.1)
            d = min(float(b.distance(q[0], q[1])) for b in obstacles)
            assert d < 0.1 + 0.1, (k, prof[k], d)


def test_ground_truth_waypoints_are_reachable_open_points(house):
    rng = np.random.default_rng(1)
    from tinav.nav import segments_free

    grid = house.navigability()
    total = 0
    for _ in range(8):
        p = house.sample_navigable(rng)
        wps = ground_truth_waypoints(house, p, 0.4)
        total += len(wps)
        for rel, dist in wps:
            q = p[[0, 2]] + relative_xz(0.4, rel, dist)
            assert 0 < dist <= 3.0
            assert segments_free(grid, p[[0, 2]], q[None])[0]
    assert total >= 8  # about one or more per pose


def test_heatmap_peaks_where_the_waypoints_are_and_wraps():
    wps = np.array([[0.0, 1.0], [math.pi, 2.5]])
    hm = target_heatmap(wps)
    assert hm.shape == (NUM_ANGLES, NUM_DISTANCES)
    assert hm[0, 3] == pytest.approx(1.0) and hm[60, 9] == pytest.approx(1.0)
    assert hm[NUM_ANGLES - 1, 3] == pytest.approx(hm[1, 3])  # circular in angle
    assert hm[30, 3] < 1e-3


def test_nms_keeps_separated_peaks_and_caps_the_count():
    wps = np.array([[0.0, 1.0], [0.05, 1.0], [math.pi / 2, 2.0], [math.pi, 2.5], [4.0, 1.5], [5.0, 0.5], [5.8, 3.0]])
    out = nms(target_heatmap(wps), max_candidates=5)
    assert len(out) == 5
    angles = sorted(out[:, 0])
    gaps = np.diff(angles + [angles[0] + 2 * math.pi])
    assert gaps.min() > 7 * 2 * math.pi / NUM_ANGLES  # suppressed within 7 bins
    assert out[0, 2] == pytest.approx(1.0)


def _peaks(*cells: tuple[int, int, float]) -> np.ndarray:
    heat = np.zeros((NUM_ANGLES, NUM_DISTANCES))
    for k, i, v in cells:
        heat[k, i] = v
    return heat


def _cell(k: int, i: int, v: float) -> list[float]:
    return [k * 2 * math.pi / NUM_ANGLES, (i + 1) * 0.25, v]


def test_nms_suppresses_across_the_angle_wrap_around():
    """Bins 2 and 116 are 6 bins apart through bin 0 (within the radius of 7): the weaker is suppressed. Bins 2 and
    110 are 12 apart, and 116 and 108 are 8 apart: both stay. Exact output, strongest first; the zero cells end the search."""
    out = nms(_peaks((2, 5, 1.0), (116, 5, 0.9), (60, 3, 0.8)), max_candidates=5)
    np.testing.assert_allclose(out, [_cell(2, 5, 1.0), _cell(60, 3, 0.8)], rtol=0, atol=1e-12)
    out = nms(_peaks((116, 4, 1.0), (2, 4, 0.9), (108, 4, 0.8)), max_candidates=5)
    np.testing.assert_allclose(out, [_cell(116, 4, 1.0), _cell(108, 4, 0.8)], rtol=0, atol=1e-12)
    out = nms(_peaks((2, 5, 1.0), (110, 5, 0.9)), max_candidates=5)
    np.testing.assert_allclose(out, [_cell(2, 5, 1.0), _cell(110, 5, 0.9)], rtol=0, atol=1e-12)


def test_nms_suppresses_along_distance_at_the_same_angle():
    """The distance radius (12 bins) covers the whole 12-bin axis: a second peak at the same angle bin, or a
    neighbouring one, is suppressed wherever it lies along distance; one 8 bins away in angle is kept."""
    out = nms(_peaks((30, 0, 1.0), (30, 11, 0.9), (33, 6, 0.85), (38, 11, 0.7)), max_candidates=5)
    np.testing.assert_allclose(out, [_cell(30, 0, 1.0), _cell(38, 11, 0.7)], rtol=0, atol=1e-12)
    out = nms(_peaks((30, 0, 1.0), (30, 11, 0.9)), max_candidates=5, distance_radius=5)
    np.testing.assert_allclose(out, [_cell(30, 0, 1.0), _cell(30, 11, 0.9)], rtol=0, atol=1e-12)
    out = nms(_peaks((30, 0, 1.0), (30, 5, 0.9), (30, 6, 0.8)), max_candidates=5, distance_radius=5)
    np.testing.assert_allclose(out, [_cell(30, 0, 1.0), _cell(30, 6, 0.8)], rtol=0, atol=1e-12)


def test_waypoint_metrics_on_perfect_predictions(house):
    p = house.sample_navigable(np.random.default_rng(2))
    gt = ground_truth_waypoints(house, p, 0.0)
    assert len(gt) > 0
    perfect = waypoint_metrics(house, p, 0.0, gt, gt)
    assert perfect["chamfer"] == pytest.approx(0.0, abs=1e-9) and perfect["open_space"] == 1.0


def test_waypoint_metrics_exact_on_hand_placed_points(house):
    """Truth 1 m ahead and 1 m behind (2 m apart), one prediction 1.5 m ahead: prediction to truth 0.5 m; truth to
    prediction 0.5 and 2.5 m, mean 1.5; Chamfer = (0.5 + 1.5) / 2 = 1.0. The heading turns all points alike."""
    p = house.sample_navigable(np.random.default_rng(2))
    truth = np.array([[0.0, 1.0], [math.pi, 1.0]])
    predicted = np.array([[0.0, 1.5]])
    for heading in (0.0, 1.1):
        m = waypoint_metrics(house, p, heading, predicted, truth)
        assert m["nearest_gt"] == pytest.approx(0.5, abs=1e-12)
        assert m["chamfer"] == pytest.approx(1.0, abs=1e-12)
        swapped = waypoint_metrics(house, p, heading, truth, predicted)
        assert swapped["chamfer"] == pytest.approx(1.0, abs=1e-12) and swapped["nearest_gt"] == pytest.approx(1.5, abs=1e-12)


def test_minilm_features_are_cached_and_meaningful(tmp_path):
    from tinav.agent.text import MiniLM

    m = MiniLM(cache_dir=tmp_path)
    a = m.tokens("walk past the grey sofa and stop by the bed")
    assert a.shape[1] == 384 and a.dtype == np.float32 and a.shape[0] >= 9
    assert len(list(tmp_path.glob("*.npy"))) == 1
    np.testing.assert_array_equal(a, m.tokens("walk past the grey sofa and stop by the bed"))
    sofa, couch, toilet = (m.sentence(w) for w in ("sofa", "couch", "toilet"))
    assert float(sofa @ couch) > float(sofa @ toilet) + 0.2
    import sys

    assert "site-packages" in sys.modules["kernels"].__file__  # Hugging Face's package, not tinav's kernels/


def test_predictor_shapes_and_neighbour_attention():
    import torch

    from tinav.agent.encoders import WaypointPredictor, neighbour_mask

    m = neighbour_mask()
    assert m.shape == (12, 12) and not m[0, 11] and not m[0, 1] and m[0, 2]  # circular ±1
    model = WaypointPredictor()
    out = model(torch.rand(2, 12, 32, 32, 1))
    assert out.shape == (2, 120, 12)
    # A view's features only reach bins within its neighbours' wedges after 2 layers (±2 views = ±60°, +15°).
    x = torch.rand(1, 12, 32, 32, 1)
    y = x.clone()
    y[0, 0] = torch.rand(32, 32, 1)
    d = (model(x) - model(y)).abs().sum(-1)[0]
    assert d[60].item() == 0.0 and d[0].item() > 0.0


def test_pretraining_smoke_learns_and_writes_a_checkpoint(tiny_dataset, tmp_path):
    from tinav.agent.pretrain import PretrainConfig, pretrain

    data = tiny_dataset
    cfg = PretrainConfig(
        data=data, out=tmp_path / "run", poses_per_house=6, eval_poses_per_house=3, view_size=32, epochs=3, batch_size=4, eval_every=2
    )
    res = pretrain(cfg, progress=False)
    assert (tmp_path / "run" / "waypoint_predictor.pt").exists() and (tmp_path / "run" / "metrics.json").exists()
    losses = [r["loss"] for r in res["log"]]
    assert losses[-1] < losses[0]
    assert set(res["val_unseen"]) == {"predictor", "candidates", "fixed"}
    # The curve: the waypoint metrics at every eval_every-th epoch and at the last, equal to the final ones at the end.
    assert ["open_space" in r for r in res["log"]] == [False, True, True]
    assert res["log"][-1]["open_space"] == res["val_unseen"]["predictor"]["open_space"]
    from tinav.agent.checkpoint import load_predictor

    assert load_predictor(tmp_path / "run" / "waypoint_predictor.pt")[0].depth.pool.output_size == 2  # the 2 x 2 layout


def test_waypoint_cma_shapes_masks_and_ablation():
    import torch

    from tinav.agent.policy import WaypointCMA

    torch.manual_seed(0)
    b, m, k = 3, 7, 5
    pol = WaypointCMA()
    tokens = torch.randn(b, m, 384)
    tmask = torch.ones(b, m, dtype=torch.bool)
    tmask[0, 4:] = False
    text = pol.text(tokens, tmask)
    assert text.shape == (b, m, 256) and text[0, 4:].abs().sum() == 0
    cand = pol.candidates(torch.randn(b, k, 256), torch.randn(b, k, 128), torch.rand(b, k) * 6)
    assert cand.shape == (b, k, 256)
    cmask = torch.ones(b, k, dtype=torch.bool)
    cmask[1, 3:] = False
    h0 = torch.zeros(b, 256)
    logits, h, attn = pol(text, tmask, cand, cmask, torch.zeros(b), h0, torch.ones(b))
    assert logits.shape == (b, k + 1) and h.shape == (b, 256)
    assert torch.isinf(logits[1, 3:5]).all() and torch.isfinite(logits[1, 5])  # STOP always allowed
    assert attn["text"].shape == (b, m) and attn["text"][0, 4:].sum() == 0
    # not_done = 0 resets the state: the same inputs give the same output as from zeros.
    l2, _, _ = pol(text, tmask, cand, cmask, torch.zeros(b), torch.randn(b, 256), torch.zeros(b))
    torch.testing.assert_close(l2, logits)
    # The instruction matters unless ablated.
    other = pol.text(torch.randn(b, m, 384), tmask)
    l3, _, _ = pol(other, tmask, cand, cmask, torch.zeros(b), h0, torch.ones(b))
    assert not torch.allclose(l3[0, :5], logits[0, :5])
    pol.ablate_instruction = True
    la, _, _ = pol(text, tmask, cand, cmask, torch.zeros(b), h0, torch.ones(b))
    lb, _, _ = pol(other, tmask, cand, cmask, torch.zeros(b), h0, torch.ones(b))
    torch.testing.assert_close(la, lb)


def _ground_truth_candidates(view, rows: np.ndarray, k: int):
    """Candidates from the ground-truth waypoints, to check the oracle alone (the agents propose their own)."""
    import math

    from tinav.agent.candidates import Candidates
    from tinav.agent.waypoints import ground_truth_waypoints, nms, target_heatmap
    from tinav.envs.waypoint import NUM_VIEWS

    n = len(rows)
    heading, distance = np.zeros((n, k)), np.zeros((n, k))
    mask = np.zeros((n, k), dtype=bool)
    for i, r in enumerate(rows):
        c = nms(target_heatmap(ground_truth_waypoints(view.scene[r], view.position[r], float(view.heading[r]))), k)
        heading[i, : len(c)], distance[i, : len(c)], mask[i, : len(c)] = c[:, 0], c[:, 1], True
    view = np.rint(heading / (2 * math.pi / NUM_VIEWS)).astype(np.int64) % NUM_VIEWS
    return Candidates(heading, distance, view, mask)


def test_oracle_over_ground_truth_candidates_reaches_goals(tiny_dataset, tmp_path):
    import gymnasium as gym

    import tinav.envs  # noqa: F401
    from tinav.agent.candidates import to_env_actions
    from tinav.agent.oracles import waypoint_oracle as oracle

    # Over the trajectories of three splits (eight of them in the tiny preset), not one split's
    # three, so that one hard trajectory is an eighth of the result, not a third.
    results: dict[tuple[str, int], float] = {}
    n = 3
    rows = np.arange(n)
    for split in ("train", "val_unseen", "val_select"):
        env = gym.make_vec(
            "tinav/VLNCE-Waypoint-v0",
            num_envs=n,
            vectorization_mode="vector_entry_point",
            data=tiny_dataset,
            split=split,
            width=16,
            height=16,
        )
        env.reset(seed=0)
        for _ in range(60):
            view = env.unwrapped.privileged()
            cands = _ground_truth_candidates(view, rows, 5)
            _, _, term, trunc, info = env.step(to_env_actions(cands, oracle(view, rows, cands)))
            for i in np.flatnonzero(term | trunc):
                results.setdefault((split, int(info["episode_id"][i])), float(info["success"][i]))
        env.close()
    assert len(results) >= 12, len(results)
    assert np.mean(list(results.values())) >= 0.8, results


def test_average_precision_by_hand():
    from tinav.agent.pretrain_rgb import average_precision

    scores = np.array([[0.9, 0.1], [0.8, 0.7], [0.3, 0.6], [0.1, 0.2]])
    labels = np.array([[1, 0], [0, 1], [1, 0], [0, 0]], dtype=float)
    # Category 0: hits at ranks 1 and 3 -> (1/1 + 2/3) / 2; category 1: hit at rank 1 -> 1.
    assert average_precision(scores, labels) == pytest.approx(((1 + 2 / 3) / 2 + 1.0) / 2)


def test_rgb_pretraining_learns_room_and_categories_and_train_loads_it(tiny_dataset, tmp_path):
    import subprocess
    import sys

    from tinav.agent.pretrain_rgb import RGBPretrainConfig, pretrain_rgb

    data = tiny_dataset
    res = pretrain_rgb(RGBPretrainConfig(data=data, out=tmp_path / "rgb", poses_per_house=40, eval_poses_per_house=20, epochs=3), False)
    m = res["val_unseen"]
    assert m["category_map"] > m["category_map_chance"]  # it learnt something about what is in view
    assert (tmp_path / "rgb" / "rgb_encoder.pt").exists() and (tmp_path / "rgb" / "metrics.json").exists()
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    args = ["--data", str(data), "--out", str(tmp_path / "run"), "--preset", "quick", "--rgb-encoder", str(bad)]
    r = subprocess.run([sys.executable, "-m", "tinav.train", *args], capture_output=True, text=True)
    assert r.returncode != 0 and "bad.pt" in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr


def test_minilm_batched_features_match_one_by_one(tmp_path):
    from tinav.agent.text import MiniLM

    texts = ["go left", "walk past the grey sofa and stop by the bed", "go left", "turn around and leave the kitchen"]
    batched = MiniLM(cache_dir=None).tokens_many(texts, batch_size=3)
    single = MiniLM(cache_dir=None)
    for t, b in zip(texts, batched):
        np.testing.assert_allclose(b, single.tokens(t), atol=2e-5)
    cached = MiniLM(cache_dir=tmp_path)
    first = cached.tokens_many(texts)
    assert len(list(tmp_path.glob("*.npy"))) == 3  # one file per distinct text
    for a, b in zip(first, cached.tokens_many(texts)):
        np.testing.assert_array_equal(a, b)


def test_an_agent_the_physics_left_on_a_blocked_cell_still_gets_waypoints():
    # The collision kernel lets the agent's disc end a few cm nearer an obstacle than the grid's
    # conservative cells allow; from such a cell every line test would fail.
    from tinav.agent.waypoints import ground_truth_waypoints, ray_origin
    from tinav.nav import SNAP_DISTANCE
    from tinav.scene import generate_scene

    scene = generate_scene(4)
    grid = scene.navigability()
    # A blocked cell next to a free one, in the middle of open floor's edge.
    edge = np.argwhere(~grid.free[1:-1, 1:-1] & grid.free[1:-1, 2:]) + 1
    i, j = edge[len(edge) // 2]
    x, z = grid.cell_center(i, j)
    pos = np.array([x, 0.0, z])
    origin = ray_origin(scene, pos)
    assert grid.is_free(origin[0], origin[2]) and np.hypot(*(origin - pos)[[0, 2]]) <= SNAP_DISTANCE
    assert len(ground_truth_waypoints(scene, pos, 0.0)) >= 1
    fx, fz = grid.cell_center(i, j + 1)
    free_pos = np.array([fx, 0.0, fz])
    assert np.array_equal(ray_origin(scene, free_pos), free_pos)  # a free cell is its own origin
