"""Graph-CMA's parts: the detector, Algorithm 1's ERG nodes, the GCN, L_G and the policy's tensors."""

import math

import numpy as np
import pytest
import torch

from tinav.agent.detect import Detection, Detector, DetectorConfig
from tinav.agent.erg import (
    ERG,
    GCN,
    NODE_DIM,
    NamedCategories,
    batched_info_nce,
    detected_pairs,
    erg_nodes,
    grounding_loss,
    mentioned_categories,
)
from tinav.agent.policy import GraphCMA
from tinav.scene import NUM_CATEGORIES
from tinav.scene.categories import CATEGORY_INDEX, CATEGORY_NAMES, look_alikes


def _det(cat, q, heading, view=0):
    return Detection(cat, q, heading, (0, 0, 1, 1), view)


def test_erg_nodes_by_hand_keep_the_most_confident_detection_first_view_on_ties():
    dets = [
        _det(3, 0.4, 0.0, 0),
        _det(7, 0.9, math.pi / 2, 0),
        _det(3, 0.8, -math.pi / 2, 1),  # more confident: replaces the first
        _det(7, 0.9, math.pi, 1),  # a tie: the first view's detection stays
        _det(3, 0.5, math.pi, 2),  # less confident: ignored
    ]
    x = erg_nodes(dets)
    assert x.shape == (NUM_CATEGORIES, 3 + NUM_CATEGORIES) == (NUM_CATEGORIES, NODE_DIM)
    expect = np.zeros_like(x)
    expect[3, :3] = (math.sin(-math.pi / 2), math.cos(-math.pi / 2), 0.8)
    expect[3, 3 + 3] = 1.0
    expect[7, :3] = (1.0, 0.0, 0.9)
    expect[7, 3 + 7] = 1.0
    np.testing.assert_allclose(x, expect, atol=1e-6)
    assert not x[[u for u in range(NUM_CATEGORIES) if u not in (3, 7)]].any()  # undetected nodes are zero


def test_gcn_stacks_five_layers_with_a_shared_adjacency_and_outputs_u_by_u():
    torch.manual_seed(0)
    gcn = GCN(hidden=16)
    assert len(gcn.weights) == 5
    x = torch.randn(2, NUM_CATEGORIES, NODE_DIM)
    z, hidden = gcn(x)
    assert z.shape == (2, NUM_CATEGORIES, NUM_CATEGORIES) and hidden.shape == (2, NUM_CATEGORIES, 16)
    # Against a direct computation of ReLU(E · H · W) layer by layer.
    e = gcn.adjacency.detach()
    h = x
    for k, w in enumerate(gcn.weights):
        if k == 4:
            torch.testing.assert_close(hidden, h)
        h = torch.relu(e @ (h @ w.weight.detach().T))
    torch.testing.assert_close(z, h)


def _sparse_nodes(rng, batch=16, detected=13):
    """Node matrices like a step's: ``detected`` categories seen, the others zero rows."""
    x = np.zeros((batch, NUM_CATEGORIES, NODE_DIM), np.float32)
    for b in range(batch):
        for u in rng.choice(NUM_CATEGORIES, detected, replace=False):
            phi = rng.uniform(-math.pi, math.pi)
            x[b, u, :3] = (math.sin(phi), math.cos(phi), rng.uniform(0.2, 1.0))
            x[b, u, 3 + u] = 1.0
    return torch.from_numpy(x)


@pytest.mark.parametrize("seed", range(3))
def test_gcn_keeps_the_signal_through_its_five_layers_at_initialisation(seed):
    # With PyTorch's default Linear init the output Z was ~50x smaller than the first layer's output,
    # so O was ~0 and the object attention exactly uniform: the ERG told the policy nothing.
    torch.manual_seed(seed)
    gcn = GCN()
    x = _sparse_nodes(np.random.default_rng(seed))
    with torch.no_grad():
        first = torch.relu(torch.einsum("uv,bvd->bud", gcn.adjacency, gcn.weights[0](x)))
        z, _ = gcn(x)
    detected = x[..., 2] > 0
    rms = lambda t: t[detected].pow(2).mean().sqrt().item()  # noqa: E731
    assert rms(z) > 0.3 * rms(first)
    # and the nodes differ, so attention over O = ReLU(Z · D_lab) can prefer some of them
    o = ERG(np.random.default_rng(seed).normal(0, 0.05, (NUM_CATEGORIES, 384)).astype(np.float32))(x)["O"]
    assert o[detected].std(0).mean().item() > 1e-2


def test_label_attention_has_no_parameters_and_one_hot_o_is_relu_z():
    torch.manual_seed(0)
    labels = np.random.default_rng(0).normal(size=(NUM_CATEGORIES, 8)).astype(np.float32)
    erg = ERG(labels, hidden=16)
    assert sum(p.numel() for n, p in erg.named_parameters() if not n.startswith("gcn.")) == 0
    x = torch.randn(1, NUM_CATEGORIES, NODE_DIM)
    out = erg(x)
    torch.testing.assert_close(out["O"], torch.relu(out["Z"] @ torch.from_numpy(labels)))
    one_hot = ERG(None, hidden=16)
    one_hot.gcn.load_state_dict(erg.gcn.state_dict())
    torch.testing.assert_close(one_hot(x)["O"], torch.relu(out["Z"]))


def _numpy_info_nce(a, b, tau):
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    logits = a @ b.T / tau
    out = []
    for p in range(len(a)):
        m = logits[p].max()
        out.append(-(logits[p, p] - m - np.log(np.exp(logits[p] - m).sum())))
    return float(np.mean(out))


@pytest.mark.parametrize("seed", range(5))
def test_l_g_of_one_graph_matches_a_direct_numpy_computation(seed):
    rng = np.random.default_rng(seed)
    u, h = 12, int(rng.integers(2, 64))
    iu, iv = np.triu_indices(u, k=1)
    keep = np.sort(rng.choice(len(iu), int(rng.integers(2, 30)), replace=False))
    pairs = np.stack([iu[keep], iv[keep]], axis=1)
    now, nxt = rng.normal(size=(1, u, h)), rng.normal(size=(1, u, h))
    tau = float(rng.uniform(0.05, 1.0))
    edges = [x[0][pairs[:, 0]] * x[0][pairs[:, 1]] for x in (now, nxt)]  # e_uv = H[u] * H[v], at t and t+1
    got = batched_info_nce(torch.from_numpy(now), torch.from_numpy(nxt), [pairs], tau)
    assert float(got) == pytest.approx(_numpy_info_nce(*edges, tau), rel=1e-9, abs=1e-9)


def test_l_g_vanishes_when_each_pair_keeps_its_own_direction():
    # Pairs (0, 1), (2, 3), ... whose states are 10 e_k: each edge is 100 e_k, its positive the same, all others orthogonal.
    k = 6
    hidden = np.zeros((1, 2 * k, k))
    for j in range(k):
        hidden[0, 2 * j, j] = hidden[0, 2 * j + 1, j] = 10.0
    pairs = np.stack([np.arange(0, 2 * k, 2), np.arange(1, 2 * k, 2)], axis=1)
    h = torch.from_numpy(hidden)
    assert float(batched_info_nce(h, h, [pairs], 0.01)) < 1e-6


@pytest.mark.parametrize("seed", range(4))
def test_batched_l_g_is_the_mean_of_each_graphs_own_numpy_l_g(seed):
    rng = np.random.default_rng(seed)
    t, u, h = int(rng.integers(1, 7)), 12, int(rng.integers(2, 40))
    now, nxt = rng.normal(size=(t, u, h)), rng.normal(size=(t, u, h))
    pairs = []
    for _ in range(t):
        iu, iv = np.triu_indices(u, k=1)
        keep = np.sort(rng.choice(len(iu), int(rng.integers(2, 30)), replace=False))
        pairs.append(np.stack([iu[keep], iv[keep]], axis=1))
    tau = float(rng.uniform(0.05, 1.0))
    edges = [(now[k][p[:, 0]] * now[k][p[:, 1]], nxt[k][p[:, 0]] * nxt[k][p[:, 1]]) for k, p in enumerate(pairs)]
    want = np.mean([_numpy_info_nce(a, b, tau) for a, b in edges])
    got = batched_info_nce(torch.from_numpy(now), torch.from_numpy(nxt), pairs, tau)
    assert float(got) == pytest.approx(want, rel=1e-9, abs=1e-9)
    # The gradient reaches both steps' states, and no padded pair's.
    a, b = torch.from_numpy(now).requires_grad_(), torch.from_numpy(nxt).requires_grad_()
    batched_info_nce(a, b, pairs, tau).backward()
    used = np.zeros((t, u), bool)
    for k, p in enumerate(pairs):
        used[k, p.ravel()] = True
    assert (a.grad.abs().sum(-1).numpy() > 0)[used].all() and (a.grad.abs().sum(-1).numpy()[~used] == 0).all()


def test_pairs_are_the_categories_detected_at_both_steps():
    now, nxt = np.zeros((NUM_CATEGORIES, NODE_DIM)), np.zeros((NUM_CATEGORIES, NODE_DIM))
    now[[2, 5, 9], 2] = 0.5
    nxt[[5, 9, 11, 2], 2] = 0.7
    pairs = detected_pairs(now, nxt)
    assert pairs.tolist() == [[2, 5], [2, 9], [5, 9]]
    assert len(detected_pairs(now, np.zeros_like(nxt))) == 0


def test_pairs_beyond_the_cap_are_a_uniform_sample_of_all_pairs():
    """20 categories seen at both steps make 190 pairs; the cap keeps 64, drawn uniformly without replacement (each pair
    with probability 64 / 190 = 0.337), in (u, v) order. Over 300 draws every pair is seen, about as often as any other
    (binomial: 101 +- 8 draws; "the first 64" would never draw a pair of the 5th category and up)."""
    now, nxt = np.zeros((NUM_CATEGORIES, NODE_DIM)), np.zeros((NUM_CATEGORIES, NODE_DIM))
    seen = np.arange(4, NUM_CATEGORIES, 5)  # 4, 9, ..., 99
    now[seen, 2], nxt[seen, 2] = 0.5, 0.6
    everything = [(int(u), int(v)) for k, u in enumerate(seen) for v in seen[k + 1 :]]
    assert len(everything) == 190
    rng = np.random.default_rng(0)
    counts = dict.fromkeys(everything, 0)
    for _ in range(300):
        pairs = detected_pairs(now, nxt, max_pairs=64, rng=rng)
        rows = [tuple(p) for p in pairs.tolist()]
        assert len(rows) == len(set(rows)) == 64 and rows == sorted(rows)
        for row in rows:
            counts[row] += 1
    hits = np.array(list(counts.values()))
    assert hits.sum() == 300 * 64
    assert hits.min() >= 60 and hits.max() <= 145, (hits.min(), hits.max())
    # Under the cap, every pair, in order.
    assert len(detected_pairs(now, nxt, max_pairs=190)) == 190


def test_graph_cma_tensor_shapes():
    torch.manual_seed(0)
    pol = GraphCMA(object_dim=384)
    b, m, k = 3, 9, 5
    text = pol.text(torch.randn(b, m, 384), torch.ones(b, m, dtype=torch.bool))
    cand = pol.candidates(torch.randn(b, k, 256), torch.randn(b, k, 128), torch.randn(b, k))
    assert text.shape == (b, m, 256) and cand.shape == (b, k, pol.hidden)
    mask = torch.ones(b, k, dtype=torch.bool)
    mask[0, 3:] = False
    objects = torch.relu(torch.randn(b, NUM_CATEGORIES, 384))
    logits, h, attn = pol(
        text, torch.ones(b, m, dtype=torch.bool), cand, mask, torch.zeros(b), torch.zeros(b, pol.hidden), torch.ones(b), objects
    )
    assert logits.shape == (b, k + 1) and h.shape == (b, pol.hidden)
    assert torch.isinf(logits[0, 3:5]).all() and torch.isfinite(logits[0, 5])  # masked candidates, STOP kept
    assert attn["objects"].shape == (b, NUM_CATEGORIES) and attn["objects_text"].shape == (b, NUM_CATEGORIES)
    torch.testing.assert_close(attn["objects"].sum(-1), torch.ones(b))
    # The objects matter: other O, other logits.
    other, _, _ = pol(
        text, torch.ones(b, m, dtype=torch.bool), cand, mask, torch.zeros(b), torch.zeros(b, pol.hidden), torch.ones(b), objects * 3
    )
    assert not torch.allclose(other, logits)


def _semantic_scene():
    sem = np.zeros((1, 40, 40), np.int32)
    sem[0, 5:25, 5:25] = 1  # big and near
    sem[0, 30:33, 30:34] = 2  # 12 pixels, far
    sem[0, 0:2, 38:40] = 3  # 4 pixels: too small
    depth = np.full((1, 40, 40), 2.0)
    depth[0, 30:33, 30:34] = 8.0
    cats = {1: CATEGORY_INDEX["sofa"], 2: CATEGORY_INDEX["table"], 3: CATEGORY_INDEX["bed"]}
    return sem, depth, cats


def test_oracle_detector_thresholds_pixels_and_confidence_grows_with_area_falls_with_distance():
    sem, depth, cats = _semantic_scene()
    dets = Detector(DetectorConfig(kind="oracle")).detect(sem, depth, np.array([0.3]), cats)
    by_cat = {d.category: d for d in dets}
    assert set(by_cat) == {CATEGORY_INDEX["sofa"], CATEGORY_INDEX["table"]}
    sofa, table = by_cat[CATEGORY_INDEX["sofa"]], by_cat[CATEGORY_INDEX["table"]]
    assert sofa.bbox == (5, 5, 24, 24) and table.bbox == (30, 30, 33, 32)
    assert sofa.heading == pytest.approx(0.3) and 0 < table.confidence < sofa.confidence <= 1
    near = Detector(DetectorConfig(kind="oracle")).detect(sem, np.full_like(depth, 2.0), np.array([0.3]), cats)
    assert {d.category: d for d in near}[CATEGORY_INDEX["table"]].confidence > table.confidence


def test_noisy_detector_confuses_only_look_alikes_and_is_deterministic_per_key():
    sem, depth, cats = _semantic_scene()
    det = Detector(DetectorConfig(kind="semantic", confuse=1.0, miss=0.0, false_positives=0.0))
    dets = det.detect(sem, depth, np.array([0.0]), cats, key=(4, 2))
    sofa_like = {CATEGORY_INDEX[n] for n in look_alikes("sofa")}
    assert any(d.category in sofa_like for d in dets)
    noisy = Detector(DetectorConfig(kind="semantic", false_positives=3.0))
    a = noisy.detect(sem, depth, np.array([0.0]), cats, key=(1, 5))
    assert a == noisy.detect(sem, depth, np.array([0.0]), cats, key=(1, 5))
    runs = [noisy.detect(sem, depth, np.array([0.0]), cats, key=(1, s)) for s in range(20)]
    assert any(len(r) > 2 for r in runs)  # false positives appear
    assert len({len(r) for r in runs}) > 1  # and vary with the step


def _reference_detect(cfg, semantic, depth, headings, categories, key=()):
    """The detector as first written: one pass over the pixels per instance (the independent reference)."""
    import math

    from tinav.agent.detect import _LOOK_ALIKES, Detection

    rng = np.random.default_rng([cfg.seed, *[int(x) % (2**31) for x in key]]) if cfg.kind == "semantic" else None
    out = []
    for j in range(len(semantic)):
        sem = semantic[j]
        ids, counts = np.unique(sem[sem > 0], return_counts=True)
        for inst, count in zip(ids.tolist(), counts.tolist()):
            if count < cfg.min_pixels or inst not in categories:
                continue
            ys, xs = np.nonzero(sem == inst)
            dist = float(np.median(depth[j][ys, xs]))
            q = (1.0 - math.exp(-count / sem.size / cfg.area_scale)) * math.exp(-max(dist - 1.0, 0.0) / cfg.distance_scale)
            cat = categories[inst]
            if rng is not None:
                if rng.random() < cfg.miss * (1.0 - q):
                    continue
                alikes = _LOOK_ALIKES[cat]
                if len(alikes) and rng.random() < cfg.confuse:
                    cat = int(alikes[rng.integers(len(alikes))])
            box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
            out.append(Detection(int(cat), float(q), float(headings[j]), box, j, int(inst)))
        if rng is not None:
            h, w = sem.shape
            for _ in range(rng.poisson(cfg.false_positives)):
                x0, y0 = int(rng.integers(w)), int(rng.integers(h))
                box = (x0, y0, min(w - 1, x0 + int(rng.integers(1, w // 2 + 1))), min(h - 1, y0 + int(rng.integers(1, h // 2 + 1))))
                out.append(Detection(int(rng.integers(NUM_CATEGORIES)), float(rng.uniform(0.05, 0.3)), float(headings[j]), box, j))
    return out


@pytest.mark.parametrize("kind", ["semantic", "oracle"])
def test_detector_equals_the_per_instance_reference(kind):
    # Blocky random views (instances of even and odd pixel counts, some unknown to the house,
    # some below min_pixels) with float32 depth, as the envs give them.
    rng = np.random.default_rng(3)
    cfg = DetectorConfig(kind=kind, false_positives=1.0)
    cats = {i: int(rng.integers(NUM_CATEGORIES)) for i in range(1, 40) if i % 7}
    for trial in range(12):
        k = int(rng.integers(1, 6))
        sem = np.repeat(np.repeat(rng.integers(0, 45, (k, 8, 8)), 4, axis=1), 4, axis=2).astype(np.int32)
        sem[:, :, :3] = rng.integers(0, 45, (k, 32, 3))  # ragged edges: odd counts
        depth = rng.uniform(0.2, 9.0, (k, 32, 32)).astype(np.float32)
        heads = rng.uniform(-3, 3, k)
        got = Detector(cfg).detect(sem, depth, heads, cats, key=(trial, 2))
        assert got == _reference_detect(cfg, sem, depth, heads, cats, key=(trial, 2))
        assert len(got) > k
    # Off the envs' path too: integer depth (a float median) and a NaN pixel (a NaN median), as np.median.
    int_depth = rng.integers(1, 9, (k, 32, 32))
    assert Detector(cfg).detect(sem, int_depth, heads, cats, key=(0, 1)) == _reference_detect(cfg, sem, int_depth, heads, cats, key=(0, 1))
    nan_depth = depth.copy()
    nan_depth[0, 0, 5] = np.nan
    got = Detector(DetectorConfig(kind="oracle")).detect(sem, nan_depth, heads, cats)
    want = _reference_detect(DetectorConfig(kind="oracle"), sem, nan_depth, heads, cats)
    assert [d.bbox for d in got] == [d.bbox for d in want]
    assert np.array_equal([d.confidence for d in got], [d.confidence for d in want], equal_nan=True)
    assert np.isnan([d.confidence for d in got]).any()
    empty = np.zeros((2, 16, 16), np.int32)
    assert Detector(DetectorConfig(kind="oracle")).detect(empty, np.ones((2, 16, 16)), np.zeros(2), cats) == []


def test_explain_dumps_the_erg_and_attention_of_every_decision(tiny_dataset, tmp_path):
    import json

    from tinav.report.explain import ExplainConfig, explain
    from tinav.train import TrainConfig, train

    data = tiny_dataset
    train(TrainConfig(data=data, out=tmp_path / "run", model="graph-cma", preset="quick", epochs=1))
    doc = explain(ExplainConfig(checkpoint=tmp_path / "run" / "last.pt", data=data, out=tmp_path / "x"))
    n = len(doc["decisions"])
    assert n >= 1 and len(list((tmp_path / "x").glob("decision_*.png"))) == n
    z = np.load(tmp_path / "x" / "erg.npz")
    assert z["Z"].shape == (n, NUM_CATEGORIES, NUM_CATEGORIES) and z["beta"].shape == (n, 2, NUM_CATEGORIES)
    np.testing.assert_allclose(z["beta"].sum(-1), 1.0, rtol=1e-5)
    d0 = json.loads((tmp_path / "x" / "erg.json").read_text())["decisions"][0]
    assert len(d0["text_attention"]) == len(doc["instruction"].split())
    assert all(0 < d["confidence"] <= 1 for d in d0["detected"])
    # the attention analysis plays the same checkpoint: one word row and one object row per real decision
    from tinav.report.analysis import Attention, attention

    att = attention(Attention(checkpoint=tmp_path / "run" / "last.pt", data=data, episodes=2, num_envs=2))
    assert att["model"] == "graph-cma" and att["word_decisions"] == att["decisions"] >= 1
    assert 0 < att["word_entropy"] <= 1 + 1e-9 and att["word_peak"] >= 1 - 1e-9
    # and the scale of O on the recorded node matrices: the label embeddings are MiniLM's unit sentence vectors
    assert att["scale_decisions"] == min(512, att["decisions"]) and att["o_norm_detected"] > 0
    assert att["label_embedding_norm"] == pytest.approx(1.0, abs=1e-4) and att["score_std_text_keyed"] >= 0


def test_mentioned_categories_prefer_the_longest_name():
    names = list(CATEGORY_NAMES)
    found = {names[u] for u in mentioned_categories("Walk past the dining table, then stop by the Table near the sofa.")}
    assert found == {"dining table", "table", "sofa"}
    assert {names[u] for u in mentioned_categories("go to the dining table", names)} == {"dining table"}
    assert mentioned_categories("turn left and stop") == set()


def test_grounding_loss_is_minus_log_the_named_share_over_the_rows_that_have_one():
    w = torch.tensor([[0.5, 0.25, 0.25, 0.0], [0.1, 0.2, 0.3, 0.4], [0.25, 0.25, 0.25, 0.25]], requires_grad=True)
    target = torch.tensor([[True, False, True, False], [False, False, False, False], [False, True, False, False]])
    loss = grounding_loss(w, target)  # row 1 names nothing detected: left out
    assert loss.item() == pytest.approx(-(math.log(0.75) + math.log(0.25)) / 2)
    loss.backward()
    assert w.grad[1].abs().sum() == 0 and w.grad[0, 0] < 0  # more weight on a named category lowers it
    none = grounding_loss(w, torch.zeros_like(target))
    assert none.item() == 0.0 and none.requires_grad


def test_named_categories_cache_each_episode_s_mask():
    from types import SimpleNamespace

    a = SimpleNamespace(episode_id=7, instruction_text="Stop by the sofa next to the lamp.")
    b = SimpleNamespace(episode_id=8, instruction_text="Turn left and stop.")
    masks = NamedCategories().of([a, None, b])
    assert masks.shape == (3, NUM_CATEGORIES) and masks.dtype == bool
    assert {CATEGORY_NAMES[u] for u in np.flatnonzero(masks[0])} == {"sofa", "lamp"}
    assert not masks[1].any() and not masks[2].any()
