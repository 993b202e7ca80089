"""The pieces that make a decision cheap: batched NMS, the instruction cache, each used view encoded once,
the predictor's depth features reused, and the frozen RGB encoder."""

import math

import numpy as np
import pytest
import torch

from tinav.agent.agents import AgentConfig, InstructionCache, batch_text, encode_frozen, used_view_features
from tinav.agent.candidates import Candidates, propose
from tinav.agent.encoders import RGBEncoder, WaypointPredictor
from tinav.agent.policy import InstructionEncoder
from tinav.agent.registry import model_spec
from tinav.agent.waypoints import nms, nms_batch


def test_batched_nms_matches_nms_row_by_row():
    rng = np.random.default_rng(0)
    for trial in range(50):
        h = rng.random((5, 120, 12)) * (rng.random((5, 120, 12)) < 0.04)
        h[0] = 0.0  # a row with no peak keeps nothing
        h[1, 3, 4] = h[1, 100, 2] = 0.9  # a tie: the first cell in row-major order wins, as in nms
        if trial % 2:
            h = np.round(h, 1)  # many ties
        heading, distance, score, mask = nms_batch(h, 6)
        for i in range(5):
            got = np.stack([heading[i], distance[i], score[i]], 1)[mask[i]]
            np.testing.assert_array_equal(got, nms(h[i], 6))
            assert not mask[i, mask[i].sum() :].any()  # the valid entries come first
        assert mask[0].sum() == 0 and (heading[~mask] == 0).all()


def test_instruction_encoder_matches_the_packed_bidirectional_lstm():
    torch.manual_seed(3)
    enc = InstructionEncoder()
    tokens = torch.randn(4, 9, 384)
    lengths = torch.tensor([9, 4, 1, 6])
    mask = torch.arange(9)[None, :] < lengths[:, None]
    tokens = tokens * mask[..., None]
    packed = torch.nn.utils.rnn.pack_padded_sequence(tokens, lengths, batch_first=True, enforce_sorted=False)
    ref, _ = torch.nn.utils.rnn.pad_packed_sequence(enc.lstm(packed)[0], batch_first=True, total_length=9)
    out = enc(tokens, mask)
    torch.testing.assert_close(out, ref * mask[..., None], rtol=1e-5, atol=1e-6)
    out.pow(2).sum().backward()
    assert enc.lstm.weight_hh_l0_reverse.grad.abs().sum() > 0  # both directions train


def test_instruction_cache_encodes_each_episode_once_and_matches_a_full_batch():
    torch.manual_seed(0)
    enc = InstructionEncoder()
    rng = np.random.default_rng(1)
    feats = {i: rng.normal(size=(int(rng.integers(3, 12)), 384)).astype(np.float32) for i in range(10)}
    calls = []

    def encode(text, mask):
        calls.append(len(text))
        return enc(text, mask)

    cache = InstructionCache(encode, feats, 4, torch.device("cpu"))
    for ids, encoded in (([0, 1, 2, 3], 4), ([0, 1, 2, 3], 0), ([0, 7, 2, 9], 2), ([5, 7, 2, 9], 1)):
        n_calls = len(calls)
        c, mask = cache(ids)
        assert sum(calls[n_calls:]) == encoded  # only the rows whose episode changed
        text, ref_mask = batch_text(feats, ids)
        ref = enc(text, ref_mask)
        assert torch.equal(mask, ref_mask)
        torch.testing.assert_close(c, ref, rtol=1e-5, atol=1e-6)
    cache.clear()
    cache([5, 7, 2, 9])
    assert calls[-1] == 4  # after an update every row is encoded again
    c.sum().backward()  # the cached encodings carry the encoder's gradient
    assert enc.lstm.weight_ih_l0.grad is not None


def test_each_used_view_is_encoded_once_and_padded_candidates_get_zeros():
    rng = np.random.default_rng(2)
    views = rng.integers(0, 255, size=(3, 12, 8, 8, 3), dtype=np.uint8)
    view = np.array([[0, 0, 5, 0], [11, 3, 3, 3], [2, 0, 0, 0]])
    mask = np.array([[True, True, True, False], [True, True, True, False], [True, False, False, False]])
    cands = Candidates(np.zeros((3, 4)), np.ones((3, 4)), view, mask)
    seen = []

    def encode(x):
        seen.append(len(x))
        return x.float().mean(dim=(1, 2, 3))[:, None].repeat(1, 2)

    out = used_view_features(encode, views, cands)
    assert seen == [5]  # (0,0), (0,5), (1,3), (1,11), (2,2)
    for i in range(3):
        for j in range(4):
            want = views[i, view[i, j]].astype(np.float32).mean() if mask[i, j] else 0.0
            np.testing.assert_allclose(out[i, j].numpy(), [want, want], rtol=1e-6)


def test_predictor_depth_features_are_the_depth_encoder_of_each_view():
    torch.manual_seed(0)
    pred = WaypointPredictor().eval()
    depth = torch.rand(2, 12, 16, 16, 1)
    logits, feats = pred.score(depth)
    torch.testing.assert_close(logits, pred(depth))
    torch.testing.assert_close(feats, pred.depth(depth.reshape(24, 16, 16, 1)).reshape(2, 12, -1), rtol=1e-5, atol=1e-6)
    cands = propose(pred, depth.numpy(), 5)
    torch.testing.assert_close(cands.depth_features, feats, rtol=1e-5, atol=1e-6)
    assert cands.view.shape == (2, 5) and ((cands.view >= 0) & (cands.view < 12)).all()
    assert np.allclose(cands.view[cands.mask], np.rint(cands.heading[cands.mask] / (math.pi / 6)) % 12)


@pytest.mark.parametrize("model", ["bg-cma", "graph-cma", "cma"])
def test_the_rgb_encoder_is_frozen_unless_finetuned(model):
    spec = model_spec(model)
    frozen = spec.build(AgentConfig(model=model, label_embedding=False), WaypointPredictor())
    tuned = spec.build(AgentConfig(model=model, label_embedding=False, finetune_rgb=True), WaypointPredictor())
    ids = {id(p) for p in frozen.params}
    assert not any(id(p) in ids for p in frozen.rgb.parameters())
    assert all(not p.requires_grad for p in frozen.rgb.parameters())
    tuned_ids = {id(p) for p in tuned.params}
    assert all(id(p) in tuned_ids for p in tuned.rgb.parameters())
    x = torch.randint(0, 255, (2, 16, 16, 3), dtype=torch.uint8)
    y = encode_frozen(frozen.rgb, x, trainable=False)
    assert not y.requires_grad and not y.is_inference()  # usable as an input to trainable layers
    assert encode_frozen(tuned.rgb, x, trainable=True).requires_grad


def test_encode_frozen_output_feeds_a_trainable_layer():
    enc, head = RGBEncoder(8), torch.nn.Linear(8, 1)
    for p in enc.parameters():
        p.requires_grad_(False)
    y = head(encode_frozen(enc, torch.zeros(1, 16, 16, 3, dtype=torch.uint8), trainable=False))
    y.sum().backward()
    assert head.weight.grad is not None


def test_observed_reach_of_a_flat_wall_and_of_open_floor():
    from tinav.agent.candidates import CLEARANCE, Camera, observed_reach

    cam = Camera(normalized=False)
    h = w = 64
    depth = np.zeros((1, 12, h, w, 1), np.float32)
    depth[0, 0] = 3.0  # a flat wall 3 m ahead of view 0 fills it: z-depth 3 at every pixel
    yc = (1 - (2 * np.arange(h) + 1) / h) * math.tan(math.radians(45))
    floor = np.where(yc < 0, cam.sensor_height / np.maximum(-yc, 1e-6), cam.max_depth)  # view 1 sees only floor
    depth[0, 1] = np.minimum(floor, cam.max_depth)[:, None, None]
    phi = np.radians([0.0, 10.0, -12.0])
    reach = observed_reach(depth, np.array([[0, 0, 0, 1]]), np.array([[*phi, math.radians(30)]]), cam)[0]
    want = 3.0 / np.cos(phi) - cam.radius - CLEARANCE
    np.testing.assert_allclose(reach[:3], want, atol=0.03)  # within a pixel's width at 3 m
    assert np.isinf(reach[3])  # the floor blocks nothing


def test_observed_reach_of_a_narrow_post_blocks_only_the_headings_near_its_bearing():
    # A post 5 cm wide, 2 m away at 20 degrees to the left of view 0 (issue 43: with the HFOV taken in degrees the
    # lifted points turn by about 10 degrees, and the post blocks the wrong headings). The post's centre in the agent's
    # frame is 2 (sin 20, cos 20) (left, forward); a heading theta passes it at 2 |sin(20 - theta)|.
    from tinav.agent.candidates import CLEARANCE, Camera, observed_reach

    cam = Camera(normalized=False)
    h = w = 256
    bearing, dist, half_width = math.radians(20.0), 2.0, 0.025
    depth = np.full((1, 12, h, w, 1), cam.max_depth, np.float32)
    ray = -np.arctan(((np.arange(w) + 0.5) / w * 2 - 1) * math.tan(math.radians(cam.hfov) / 2))  # column bearings, left +
    cols = np.abs(dist * np.sin(ray - bearing)) < half_width
    depth[0, 0, :, cols] = dist * np.cos(bearing)  # z-depth of the post's face (a thin post: one depth)
    thetas = np.radians(np.arange(-40.0, 41.0, 1.0))
    reach = observed_reach(depth, np.zeros((1, len(thetas)), np.int64), thetas[None], cam)[0]
    miss = dist * np.abs(np.sin(bearing - thetas))  # how far each heading's line passes from the post's centre
    blocked = miss < cam.radius - half_width  # surely inside the footprint
    free = miss > cam.radius + half_width + 0.01  # surely clear of it
    assert blocked.sum() >= 3 and free.sum() >= 60, (blocked.sum(), free.sum())
    assert np.isfinite(reach[blocked]).all() and np.isinf(reach[free]).all(), np.degrees(thetas[np.isfinite(reach)])
    want = dist * np.cos(bearing - thetas[blocked]) - cam.radius - CLEARANCE
    np.testing.assert_allclose(reach[blocked], want, atol=0.12)  # the footprint touches the post's edge first


def test_candidates_are_cut_to_the_observed_reach():
    from tinav.agent.candidates import Camera, observed_reach

    torch.manual_seed(0)
    pred = WaypointPredictor().eval()
    depth = np.full((2, 12, 16, 16, 1), 0.08, np.float32)  # walls 0.8 m away all around (normalised by 10 m)
    free = propose(pred, depth, 5)
    cut = propose(pred, depth, 5, Camera())
    assert np.array_equal(free.mask, cut.mask) and np.array_equal(free.heading, cut.heading)
    reach = observed_reach(depth, cut.view, cut.heading, Camera())
    m = cut.mask
    assert (cut.distance[m] <= np.maximum(np.minimum(free.distance[m], reach[m]), 0.25) + 1e-9).all()
    assert (cut.distance[m] <= 0.8).all() and (cut.distance[m] >= 0.25).all()
