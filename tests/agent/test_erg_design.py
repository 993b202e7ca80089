"""The ERG's design options (the ERG issue): the anchor, the centred labels, the mask, L_G's features, graph-cma+."""

import json

import numpy as np
import pytest
import torch

from tinav.agent.agents import AgentConfig
from tinav.agent.detect import Detection
from tinav.agent.erg import ERG, ERGDesign, candidate_columns, centred_labels, erg_nodes
from tinav.agent.policy import Attention, GraphCMA, GraphCMAPlus
from tinav.report.grounding import selectivity
from tinav.scene import NUM_CATEGORIES


def _labels(seed=0, m=384):
    """Unit rows sharing a mean direction of norm about 0.4, as MiniLM's label embeddings do."""
    rng = np.random.default_rng(seed)
    common = rng.normal(size=m)
    lab = 0.4 * common / np.linalg.norm(common) + rng.normal(size=(NUM_CATEGORIES, m)) / np.sqrt(m)
    return (lab / np.linalg.norm(lab, axis=1, keepdims=True)).astype(np.float32)


def _nodes(rng, batch=8, detected=13):
    """Algorithm 1's node matrices of ``batch`` steps, each with ``detected`` categories seen once at a random heading."""

    def step():
        cats = rng.choice(NUM_CATEGORIES, detected, replace=False)
        return erg_nodes(
            [Detection(int(u), float(rng.uniform(0.3, 1.0)), float(rng.uniform(-np.pi, np.pi)), (0, 0, 1, 1), 0) for u in cats]
        )

    return torch.from_numpy(np.stack([step() for _ in range(batch)]))


def _own_label_top1(design, seed=0):
    """The share of detected rows of O whose nearest label embedding (cosine) is their own category's."""
    torch.manual_seed(seed)
    lab = _labels(seed)
    erg = ERG(lab, design=design)
    x = _nodes(np.random.default_rng(seed))
    with torch.no_grad():
        o = erg(x)["O"]
    det = (x[..., 2] > 0).numpy()
    ref = erg.labels.numpy()
    o = o.numpy()[det]
    own = np.nonzero(det)[1]
    cos = (o / np.maximum(np.linalg.norm(o, axis=1, keepdims=True), 1e-12)) @ (ref / np.linalg.norm(ref, axis=1, keepdims=True)).T
    return float(np.mean(cos.argmax(1) == own))


def test_the_anchor_makes_each_row_of_o_its_own_categorys_label_at_initialisation():
    # The fixed design: every detected row of O is nearest its own label; without the anchor (the legacy
    # design, or the fixed one less the anchor) the random last layer mixes the labels.
    assert _own_label_top1(ERGDesign()) >= 0.95
    assert _own_label_top1(ERGDesign(anchor=False)) < 0.3
    assert _own_label_top1(ERGDesign.legacy()) < 0.3


def test_the_anchor_adds_the_confidences_on_z_s_diagonal():
    torch.manual_seed(0)
    erg = ERG(_labels(), design=ERGDesign())
    x = _nodes(np.random.default_rng(1))
    with torch.no_grad():
        for w in erg.gcn.weights:
            w.weight.zero_()
        z = erg(x)["Z"]
    np.testing.assert_allclose(z.numpy(), np.stack([np.diag(q) for q in x[..., 2].numpy()]), atol=0)


def test_centred_labels_remove_the_shared_direction_and_stay_unit():
    lab = _labels()
    c = centred_labels(lab)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, rtol=1e-5)
    assert np.linalg.norm(lab.mean(0)) > 0.3
    assert np.linalg.norm(c.mean(0)) < 0.05
    # Centred rows differ pairwise more than the raw rows do.
    off = ~np.eye(len(lab), dtype=bool)
    assert (c @ c.T)[off].mean() < 0.05 < (lab @ lab.T)[off].mean()


def test_the_mask_keeps_the_object_attention_on_detected_categories_and_none_gives_zero():
    torch.manual_seed(0)
    attn = Attention(8, 16, scaled=False)
    keys = torch.randn(3, 10, 16, requires_grad=True)
    query = torch.randn(3, 8)
    mask = torch.zeros(3, 10, dtype=torch.bool)
    mask[0, [1, 4]] = True
    mask[1, :] = True  # row 2: nothing detected
    pooled, w = attn(query, keys, mask)
    assert torch.all(w[~mask] == 0)
    np.testing.assert_allclose(w[:2].sum(1).detach().numpy(), 1.0, rtol=1e-6)
    assert torch.all(pooled[2] == 0) and torch.all(w[2] == 0)
    pooled.sum().backward()
    assert torch.isfinite(keys.grad).all()
    # Unmasked, the same weights spread over all ten keys.
    _, w_all = attn(query, keys)
    assert torch.all(w_all > 0)


def _graph_inputs(b=2, k=3, m=12):
    torch.manual_seed(0)
    text = torch.randn(b, 5, 256)
    tmask = torch.ones(b, 5, dtype=torch.bool)
    cand = torch.randn(b, k, 256)
    cmask = torch.ones(b, k, dtype=torch.bool)
    objects = torch.rand(b, NUM_CATEGORIES, m)
    detected = torch.zeros(b, NUM_CATEGORIES, dtype=torch.bool)
    detected[:, :4] = True
    return text, tmask, cand, cmask, torch.zeros(b), torch.zeros(b, 256), torch.ones(b), objects, detected


def test_graph_cma_with_the_mask_attends_only_to_detected_objects_and_without_it_to_all():
    args = _graph_inputs()
    torch.manual_seed(1)
    masked = GraphCMA(object_dim=12, object_mask=True)
    _, _, attn = masked(*args)
    assert torch.all(attn["objects_text"][:, 4:] == 0) and torch.all(attn["objects"][:, 4:] == 0)
    torch.manual_seed(1)
    legacy = GraphCMA(object_dim=12)
    _, _, attn = legacy(*args)
    assert torch.all(attn["objects_text"][:, 4:] > 0)


def test_candidate_columns_put_each_confidence_under_its_own_candidate():
    dets = [Detection(7, 0.4, 0.0, (0, 0, 1, 1), 0), Detection(7, 0.9, 1.0, (0, 0, 1, 1), 1), Detection(3, 0.2, 1.0, (0, 0, 1, 1), 1)]
    q = candidate_columns(dets, np.array([0, 2]), k=4)
    assert q.shape == (NUM_CATEGORIES, 4)
    expected = np.zeros_like(q)
    expected[7, 0], expected[7, 2], expected[3, 2] = 0.4, 0.9, 0.2
    np.testing.assert_array_equal(q, expected)


def test_graph_cma_plus_adds_the_attended_objects_of_each_candidates_own_view_to_its_logit():
    text, tmask, cand, cmask, prev, h, nd, objects, detected = _graph_inputs()
    per_cand = torch.zeros(2, 3, NUM_CATEGORIES)
    per_cand[:, 1, 2] = 1.0  # category 2 is seen in candidate 1's view only
    torch.manual_seed(1)
    plus = GraphCMAPlus(object_dim=12, object_mask=True)
    logits, _, attn = plus(text, tmask, cand, cmask, prev, h, nd, objects, detected, per_cand)
    torch.manual_seed(1)
    base = GraphCMA(object_dim=12, object_mask=True)
    base_logits, _, _ = base(text, tmask, cand, cmask, prev, h, nd, objects, detected)
    delta = (logits - base_logits).detach()
    np.testing.assert_allclose(delta[:, 1].numpy(), attn["objects_text"][:, 2].detach().numpy(), rtol=1e-5)
    assert torch.all(delta[:, [0, 2, 3]].abs() < 1e-6)  # the other candidates and STOP
    with pytest.raises(ValueError, match="candidate_objects"):
        plus(text, tmask, cand, cmask, prev, h, nd, objects, detected)


def test_a_checkpoint_without_the_design_fields_loads_the_legacy_design_and_new_configs_the_fixed_one():
    assert AgentConfig.from_dict({"model": "graph-cma"}).erg_design() == ERGDesign.legacy()
    assert AgentConfig(model="graph-cma").erg_design() == ERGDesign()
    shipped = json.loads(json.dumps({"model": "graph-cma", "erg_mask": True}))
    assert AgentConfig.from_dict(shipped).erg_design() == ERGDesign(
        anchor=False, labels="sentence", mask=True, lg_on="hidden", scale="scaled"
    )


def test_the_train_config_gives_graph_cma_the_fixed_design_and_refuses_design_flags_elsewhere(tmp_path):
    from tinav.train import TrainConfig

    assert TrainConfig(data=tmp_path, out=tmp_path, model="graph-cma").agent_config().erg_design() == ERGDesign()
    assert TrainConfig(data=tmp_path, out=tmp_path, model="cma+erg").agent_config().erg_design() == ERGDesign.legacy()
    with pytest.raises(SystemExit, match="--erg-mask"):
        TrainConfig(data=tmp_path, out=tmp_path, model="cma+erg", erg_mask=True)


def test_l_g_reads_o_with_lg_on_objects_and_h4_in_the_legacy_design():
    x = _nodes(np.random.default_rng(2))
    out = ERG(_labels(), design=ERGDesign())(x)
    assert out["G"] is out["O"]
    out = ERG(_labels(), design=ERGDesign.legacy())(x)
    assert out["G"] is out["H"]


def test_selectivity_by_hand():
    detected = np.array([[1, 1, 1, 1, 0], [1, 1, 0, 0, 0], [1, 0, 0, 0, 0]], bool)
    named = np.array([[1, 0, 0, 0, 1], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]], bool)
    w = np.array([[0.7, 0.1, 0.1, 0.1, 0.0], [0.5, 0.5, 0, 0, 0], [0.2, 0.0, 0.0, 0.0, 0.8]])
    s = selectivity(w, detected, named)
    # Rows 0 and 2 name a detected category: shares 0.7 and 1.0 against uniform 1/4 and 1/1.
    assert s["decisions_with_a_named_detected_category"] == 2
    assert s["named_share"] == pytest.approx(0.85)
    assert s["named_share_if_uniform"] == pytest.approx(0.625)
    assert s["selectivity"] == pytest.approx(0.85 / 0.625)


def test_the_grounding_probe_runs_small_and_the_fixed_design_learns_to_select_the_named_objects(tiny_dataset, predictor, rgb):
    from tinav.report.grounding import Grounding, grounding

    cfg = Grounding(
        data=tiny_dataset,
        predictor=predictor,
        rgb_encoder=rgb,
        train_episodes=12,
        eval_episodes=6,
        select_episodes=6,
        steps=40,
        batch=8,
        variants=["legacy", "all fixes"],
        num_envs=4,
        threads=1,
    )
    doc = grounding(cfg)
    assert set(doc["probes"]) == {"legacy", "all fixes"} and doc["train_decisions"] > 0 and doc["eval_decisions"] > 0
    fixed = doc["probes"]["all fixes"]
    assert fixed["design"] == ERGDesign().as_dict()
    # At initialisation the attention is near uniform; trained on the instruction's own words it is selective.
    assert 0.7 < fixed["before_training"]["selectivity"] < 1.3
    assert fixed["after_training"]["selectivity"] > 1.5
    h = doc["headroom"]
    assert 0.0 <= h["named_singles_out_expert_view"] <= h["named_in_expert_view"] <= 1.0
    with pytest.raises(SystemExit, match="--variants"):
        grounding(Grounding(data=tiny_dataset, predictor=predictor, rgb_encoder=rgb, variants=["bogus"]))
