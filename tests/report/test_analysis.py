import json
import math

import numpy as np
import pytest

from tinav.report.analysis import (
    Compare,
    Headings,
    attention_shares,
    compare,
    headings,
    hierarchical_interval,
    instruction_invariance,
    paired_clusters,
    sign_test,
    word_selectivity,
)
from tinav.report.analysis_tables import render
from tinav.scene.categories import CATEGORY_NAMES

NAMES = list(CATEGORY_NAMES)


def test_instruction_invariance_counts_paths_with_identical_rows():
    def row(steps, tl, ne):
        return {"steps": steps, "trajectory_length": tl, "navigation_error": ne}

    rows = {1: row(3, 5.0, 2.0), 2: row(3, 5.0, 2.0), 3: row(4, 6.0, 1.0), 4: row(4, 6.5, 1.0), 5: row(2, 1.0, 1.0)}
    paths = {1: 10, 2: 10, 3: 11, 4: 11, 5: 12}  # path 12 has one instruction: not counted
    assert instruction_invariance(rows, paths) == 0.5


def test_sign_test_is_the_exact_binomial():
    assert sign_test(0, 10) == pytest.approx(2 * 0.5**10)
    assert sign_test(5, 5) == pytest.approx(1.0)
    assert sign_test(0, 0) == 1.0


def test_attention_shares_against_uniform_and_all_on_the_named_object():
    sofa, bed, lamp = (NAMES.index(n) for n in ("sofa", "bed", "lamp"))
    conf = np.zeros(len(NAMES))
    conf[[sofa, bed, lamp]] = 0.9
    uniform = np.full(len(NAMES), 1 / len(NAMES))
    on_sofa = np.zeros(len(NAMES))
    on_sofa[sofa] = 1.0
    decisions = [(7, conf, uniform, on_sofa), (8, conf, on_sofa, uniform)]
    doc = attention_shares(decisions, {7: "stop by the sofa", 8: "walk to the sofa"}, NAMES)
    assert doc["decisions_with_a_named_detected_category"] == 2
    assert doc["named_share_if_uniform"] == pytest.approx(1 / 3)
    assert doc["named_share_text_keyed"] == pytest.approx((1 / 3 + 1.0) / 2)
    assert doc["named_share_h_keyed"] == pytest.approx((1.0 + 1 / 3) / 2)
    assert doc["detected_share_of_categories"] == pytest.approx(3 / len(NAMES))
    assert doc["entropy_text_keyed"] == pytest.approx(0.5)  # one uniform (1), one one-hot (0)
    assert dict(doc["most_attended"]) == {NAMES[0]: 1, "sofa": 1}  # the uniform one's argmax is the first category


def test_the_score_spread_is_that_of_the_scores_behind_the_softmax():
    scores = np.random.default_rng(0).normal(0.0, 0.7, len(NAMES))
    weights = np.exp(scores) / np.exp(scores).sum()
    conf = np.zeros(len(NAMES))
    conf[3] = 0.5
    uniform = np.full(len(NAMES), 1 / len(NAMES))
    doc = attention_shares([(1, conf, weights, uniform), (2, conf, uniform, uniform)], {1: "go", 2: "go"}, NAMES)
    assert doc["score_std_text_keyed"] == pytest.approx((np.std(scores) + 0.0) / 2)  # a uniform row's scores are level


def test_object_scale_of_an_erg_that_passes_no_message():
    import torch

    from tinav.agent.erg import ERG, NODE_DIM
    from tinav.report.analysis import object_scale

    erg = ERG(None)  # one-hot O: D_lab is the identity, whose rows have norm 1
    with torch.no_grad():
        erg.gcn.adjacency.copy_(torch.eye(len(NAMES)))  # no message between categories
    policy = torch.nn.Module()
    policy.attn_o = torch.nn.Module()
    policy.attn_o.k = torch.nn.Linear(erg.out_dim, 8, bias=False)
    agent = type("Agent", (), {"erg": erg, "policy": policy, "device": "cpu"})()
    nodes = np.zeros((len(NAMES), NODE_DIM), np.float32)
    for u in (2, 5):
        nodes[u, :3] = (0.0, 1.0, 0.8)
        nodes[u, 3 + u] = 1.0
    doc = object_scale(agent, [nodes])
    # An undetected category's node is zero, and with E = I nothing reaches it through the ReLU layers.
    assert doc["o_norm_undetected"] == 0.0
    assert doc["label_embedding_norm"] == pytest.approx(1.0)
    with torch.no_grad():
        o = erg(torch.from_numpy(nodes)[None])["O"][0]
    assert doc["o_norm_detected"] == pytest.approx(float(o[[2, 5]].norm(dim=-1).mean()), rel=1e-5)
    assert doc["adjacency_diagonal_mean"] == 1.0 and doc["adjacency_off_diagonal_std"] == 0.0
    with torch.no_grad():
        erg.gcn.adjacency.fill_(0.5).fill_diagonal_(2.0)
        erg.gcn.adjacency[0, 1] = 1.5  # one off-diagonal entry moved: off-diagonal values 0.5 (U² - U - 1 of them) and 1.5
    doc = object_scale(agent, [nodes])
    off = np.full(len(NAMES) * (len(NAMES) - 1), 0.5)
    off[0] = 1.5
    assert doc["adjacency_diagonal_mean"] == pytest.approx(2.0)
    assert doc["adjacency_off_diagonal_std"] == pytest.approx(np.std(off, ddof=1), rel=1e-5)
    assert object_scale(agent, []) == {}


def test_word_selectivity_is_one_for_uniform_rows_and_ignores_the_padding():
    uniform = np.array([0.25, 0.25, 0.25, 0.25, 0.0, 0.0])  # 4 words, 2 padding
    peaked = np.array([0.7, 0.1, 0.1, 0.1, 0.0, 0.0])
    single = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # one word: skipped
    doc = word_selectivity([uniform, peaked, single])
    h = -(0.7 * np.log(0.7) + 3 * 0.1 * np.log(0.1)) / np.log(4)
    assert doc["word_decisions"] == 2
    assert doc["word_entropy"] == pytest.approx((1.0 + h) / 2)
    assert doc["word_peak"] == pytest.approx((1.0 + 0.7 * 4) / 2)
    assert math.isnan(word_selectivity([single])["word_entropy"])


def test_recorder_keeps_the_word_rows_of_real_decisions_without_an_erg():
    import torch

    from tinav.report.analysis import _Recorder

    class Actor:  # a bg-cma actor: word attention, no ERG
        last: dict = {}

        def act(self, env, obs, info, fresh):
            self.last = {"attention": {"text": torch.tensor([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]])}}
            return np.zeros(2, np.int64)

        def idle(self, actions, rows):
            return actions

    rec = _Recorder(Actor())
    rec.act(None, None, {"episode_id": np.array([3, 4])}, None)
    rec.idle(np.zeros(2), np.array([1]))  # row 1 had finished its episode: not a real decision
    assert rec.decisions == [] and len(rec.words) == 1
    np.testing.assert_allclose(rec.words[0], [0.5, 0.5, 0.0])


def _eval_doc(name, seed, success, spl, steps, model="bg-cma"):
    rows = [
        {
            "episode_id": e,
            "steps": int(st),
            "trajectory_length": float(st),
            "navigation_error": 1.0,
            "success": float(s),
            "oracle_success": 1.0,
            "spl": float(p),
        }
        for e, (s, p, st) in enumerate(zip(success, spl, steps))
    ]
    return {
        "name": name,
        "split": "val_unseen",
        "metrics": {"SR": float(np.mean(success))},
        "episodes": rows,
        "train_seed": seed,
        "model": model,
    }


def _split(data, n):
    """A val_unseen split of ``n`` episodes, two instructions per path."""
    from tinav.data.episodes import DATASET_MARKER, DATASET_VERSION, Episode, Vocabulary, save_split

    vocab = Vocabulary.build(["go"])
    eps = [
        Episode(
            episode_id=e,
            trajectory_id=e // 2,
            scene_id="h",
            start_position=np.zeros(3),
            start_rotation=[0.0, 0.0, 0.0, 1.0],
            instruction_text="go",
            instruction_tokens=vocab.encode("go"),
        )
        for e in range(n)
    ]
    (data / "val_unseen").mkdir(parents=True)
    save_split(data / "val_unseen" / "val_unseen.json.gz", eps, vocab, with_gt=False)
    (data / DATASET_MARKER).write_text(json.dumps({"complete": True, "version": DATASET_VERSION}))  # as the generator marks a dataset


def test_compare_pairs_episodes_by_seed_and_counts_the_step_cap(tmp_path):
    _split(tmp_path / "data", 6)
    res = tmp_path / "res"
    res.mkdir()
    docs = [
        _eval_doc("a", 0, [1, 1, 0, 0, 0, 0], [0.5] * 2 + [0] * 4, [3, 3, 20, 20, 5, 6]),
        _eval_doc("a", 1, [1, 0, 0, 0, 0, 0], [0.5] + [0] * 5, [3, 4, 20, 5, 5, 5]),
        _eval_doc("b", 0, [1, 0, 1, 1, 1, 0], [1.0, 0, 1.0, 1.0, 1.0, 0], [2] * 6, model="graph-cma"),
        _eval_doc("b", 1, [0, 0, 1, 1, 1, 1], [0, 0, 1.0, 1.0, 1.0, 1.0], [2] * 6, model="graph-cma"),
    ]
    for k, d in enumerate(docs):
        (res / f"{k}.json").write_text(json.dumps(d))
    out = compare(Compare(folder=res, base="a", other="b", data=tmp_path / "data", bootstrap=200))
    # a: SR 2/6 and 1/6 -> 0.25; b: 4/6 and 4/6 -> 2/3
    assert out["delta_SR"] == pytest.approx(100 * (4 / 6 - 0.25))
    p = out["paired"]
    # seed 0: both {0}, only a {1}, only b {2,3,4}, neither {5}; seed 1: only a {0}, only b {2,3,4,5}, neither {1}
    assert (p["both"], p["only_base"], p["only_other"], p["neither"]) == (1, 2, 7, 2)
    assert p["sign_test_p"] == pytest.approx(sign_test(2, 7)) and p["seeds"] == [2, 2]
    lo, hi = out["delta_SR_95"]
    assert lo <= out["delta_SR"] <= hi
    a0 = out["seeds"]["a"][0]
    assert a0["hit_cap"] == pytest.approx(2 / 6) and a0["step_cap"] == 20
    assert a0["same_trajectory_for_all_instructions"] == pytest.approx(2 / 3)  # paths 0 and 1 identical, 2 not


def test_compare_names_a_missing_agent(tmp_path):
    _split(tmp_path / "data", 2)
    (tmp_path / "r.json").write_text(json.dumps(_eval_doc("a", 0, [1], [1.0], [2])))
    with pytest.raises(SystemExit, match="no val_unseen eval JSON named 'b'"):
        compare(Compare(folder=tmp_path, base="a", other="b", data=tmp_path / "data"))


def test_render_writes_both_tables_and_refuses_an_empty_folder(tmp_path):
    with pytest.raises(SystemExit, match="no analysis JSON"):
        render(tmp_path)
    comp = {
        "kind": "compare",
        "split": "val_unseen",
        "episodes": 6,
        "base": "a",
        "other": "b",
        "delta_SR": 41.7,
        "delta_SPL": 30.0,
        "delta_SR_95": [10.0, 70.0],
        "delta_SPL_95": [5.0, 50.0],
        "paired": {"both": 1, "only_base": 2, "only_other": 7, "neither": 2, "seed_pairs": 2, "seeds": [2, 3], "sign_test_p": 0.18},
        "seeds": {
            "a": [
                {
                    "file": "x",
                    "train_seed": 0,
                    "SR": 0.3,
                    "OSR": 0.5,
                    "near_goal_but_failed": 0.2,
                    "TL": 9.0,
                    "hit_cap": 0.1,
                    "step_cap": 20,
                    "same_trajectory_for_all_instructions": 0.5,
                }
            ],
            "b": [],
        },
    }
    att = {
        "kind": "attention",
        "name": "g",
        "split": "val_unseen",
        "episodes": 3,
        "decisions": 10,
        "decisions_with_a_named_detected_category": 4,
        "named_share_text_keyed": 0.5,
        "named_share_h_keyed": 0.25,
        "named_share_if_uniform": 0.25,
        "mass_on_detected_text_keyed": 0.4,
        "detected_share_of_categories": 0.1,
        "entropy_text_keyed": 0.9,
        "most_attended": [["sofa", 3]],
        "SR": 0.25,
        "word_decisions": 9,
        "word_entropy": 0.95,
        "word_peak": 1.5,
    }
    words_only = {**att, "name": "w", "decisions": 0, "decisions_with_a_named_detected_category": 0, "most_attended": []}
    (tmp_path / "w.json").write_text(json.dumps(words_only))
    (tmp_path / "c.json").write_text(json.dumps(comp))
    (tmp_path / "t.json").write_text(json.dumps(att))
    md = render(tmp_path)
    # A file from before the path-level statistics: its interval is the episodes' and the path columns are dashes.
    row = "| b − a (val_unseen, 6 episodes; seeds 3 vs 2, 2 paired) | +41.7 | [+10.0, +70.0] (episodes) | – | +30.0 | [+5.0, +50.0] "
    assert row + "| 2 | 7 | 0.18 | –, – | – |" in md
    assert "| a (seed 0, val_unseen) | 30.0 | 50.0 | 20.0 | 9.00 | 10.0 (cap 20) | 50.0 |" in md
    assert "| 50.0 | 25.0 | 25.0 | 2.00 | 40.0 | 10.0 | 0.900 | – | –, – | –, – | sofa (3) |" in md  # a file before the scale was measured
    scaled = {**att, "name": "s", "score_std_text_keyed": 0.05, "o_norm_detected": 0.36, "o_norm_undetected": 0.09}
    scaled |= {"adjacency_diagonal_mean": 0.995, "adjacency_off_diagonal_std": 0.017}
    (tmp_path / "s.json").write_text(json.dumps(scaled))
    assert "| 0.900 | 0.050 | 0.36, 0.09 | 0.995, 0.017 | sofa (3) |" in render(tmp_path)
    assert "| g (val_unseen, 3 episodes) | 25.0 | 9 | 0.950 | 1.50 |" in md  # SR on these episodes, then the words
    assert md.count("| w (val_unseen, 3 episodes) |") == 1  # a bg-cma file: in the word table only
    # A value the measurement could not compute (no decision with a detection: NaN) prints as a dash, not "nan".
    (tmp_path / "n.json").write_text(json.dumps({**att, "name": "n", "entropy_text_keyed": float("nan"), "most_attended": []}))
    md = render(tmp_path)
    assert "| 50.0 | 25.0 | 25.0 | 2.00 | 40.0 | 10.0 | – | – | –, – | –, – |  |" in md and "nan" not in md.lower()
    (tmp_path / "n.json").unlink()
    only = render(tmp_path, ("c.*",))  # --files: the comparison alone
    assert row in only and "sofa (3)" not in only and "| w (val_unseen, 3 episodes) |" not in only
    with pytest.raises(SystemExit, match=r"--files x\*: no analysis JSON file under"):
        render(tmp_path, ("x*",))
    del comp["paired"]["seeds"]
    (tmp_path / "c.json").write_text(json.dumps(comp))
    with pytest.raises(SystemExit, match=r"c.json: field 'paired.seeds' missing"):
        render(tmp_path)


def test_compare_can_leave_out_the_episodes_a_selection_saw(tmp_path):
    _split(tmp_path / "data", 6)
    res = tmp_path / "res"
    res.mkdir()
    # a succeeds on the first two episodes only, b on the last four only
    (res / "a.json").write_text(json.dumps(_eval_doc("a", 0, [1, 1, 0, 0, 0, 0], [1.0] * 2 + [0] * 4, [2] * 6)))
    (res / "b.json").write_text(json.dumps(_eval_doc("b", 0, [0, 0, 1, 1, 1, 1], [0] * 2 + [1.0] * 4, [2] * 6)))
    whole = compare(Compare(folder=res, base="a", other="b", data=tmp_path / "data", bootstrap=50))
    held = compare(Compare(folder=res, base="a", other="b", data=tmp_path / "data", bootstrap=50, skip_first=2))
    assert whole["episodes"] == 6 and whole["delta_SR"] == pytest.approx(100 * (4 / 6 - 2 / 6))
    assert held["episodes"] == 4 and held["skipped_first"] == 2 and held["delta_SR"] == pytest.approx(100.0)
    assert held["paired"]["only_base"] == 0 and held["paired"]["only_other"] == 4
    (tmp_path / "an").mkdir()
    (tmp_path / "an" / "held.json").write_text(json.dumps(held))
    assert "4 episodes after the first 2;" in render(tmp_path / "an")
    with pytest.raises(SystemExit, match="after the split's first 6"):
        compare(Compare(folder=res, base="a", other="b", data=tmp_path / "data", skip_first=6))


def test_curves_pick_the_best_spl_epoch_and_measure_the_last_third(tmp_path):
    from tinav.report.analysis_tables import render_curves
    from tinav.report.curves import curves

    sr = [0.05, 0.10, 0.20, 0.25, 0.22, 0.30, 0.26, 0.27, 0.31]  # 9 epochs: the last third is epochs 7-9
    spl = [0.04, 0.08, 0.15, 0.21, 0.18, 0.20, 0.22, 0.19, 0.22]  # the best SPL ties at epochs 7 and 9: training keeps 7
    rows = [
        {"epoch": i + 1, "loss": 1.0, "select_split": "val_select", "val_select_success": a, "val_select_spl": b,
         "val_select_episodes": 500, "seconds": 360.0}
        for i, (a, b) in enumerate(zip(sr, spl))
    ]  # fmt: skip
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    c = curves([log])["runs"][str(log)]
    assert (c["best_epoch"], c["best_SR"], c["best_SPL"]) == (7, 0.26, 0.22)
    assert c["last_third_epochs"] == [7, 9]
    assert c["last_third_max_move"] == pytest.approx(0.04) and c["last_third_range"] == [0.26, 0.31]
    assert c["last_third_mean_SR"] == pytest.approx(0.28) and c["wall_hours"] == pytest.approx(0.9)
    assert "| 9 | val_select (500) | 7, 26.0, 22.0 | epochs 7-9 | 4.0 | 26.0-31.0 | 28.0 | 0.90 |" in render_curves({"runs": {"x": c}})
    (tmp_path / "bad.jsonl").write_text(json.dumps({"epoch": 1, "loss": 1.0}) + "\n")
    with pytest.raises(SystemExit, match="field 'val_unseen_success' missing from epoch 1"):
        curves([tmp_path / "bad.jsonl"])
    (tmp_path / "list.jsonl").write_text("[1]\n")
    with pytest.raises(SystemExit, match="a line is not a JSON object"):
        curves([tmp_path / "list.jsonl"])
    (tmp_path / "null.jsonl").write_text(json.dumps({**rows[0], "val_select_spl": None}) + "\n")
    with pytest.raises(SystemExit, match="field 'val_select_spl' of epoch 1's row is not a number"):
        curves([tmp_path / "null.jsonl"])


def _forward_doc(turns, success, split="val_unseen"):
    doc = _eval_doc(f"forward {turns}", 0, success, [0.0] * len(success), [5] * len(success))
    return {**doc, "agent": "forward", "split": split, "config": {"level": "low", "forward_turns": turns}}


def test_headings_averages_the_headings_and_resamples_whole_paths(tmp_path):
    _split(tmp_path / "data", 6)  # paths {0, 1}, {2, 3}, {4, 5}
    res = tmp_path / "res"
    res.mkdir()
    for k, success in enumerate([[1, 1, 0, 0, 0, 0], [1, 1, 1, 1, 0, 0], [0, 0, 0, 0, 0, 0]]):
        (res / f"f{k}.json").write_text(json.dumps(_forward_doc(k, success)))
    (res / "other.json").write_text(json.dumps(_eval_doc("bg-cma", 0, [1] * 6, [1.0] * 6, [2] * 6)))  # not a forward eval: ignored
    out = headings(Headings(folder=res, data=tmp_path / "data", bootstrap=500))
    assert out["turns"] == [0, 1, 2] and out["degrees"] == [0, 15, 30] and out["paths"] == 3
    assert out["SR_by_heading"] == pytest.approx([1 / 3, 2 / 3, 0.0])
    assert out["SR"] == pytest.approx(1 / 3) and out["SR_range"] == pytest.approx([0.0, 2 / 3])
    assert out["paths_reached_at_some_heading"] == pytest.approx(2 / 3)
    # per path (mean over headings): 2/3, 1/3, 0; a resample of whole paths can only average those
    lo, hi = out["SR_95"]
    assert 0.0 <= lo <= 1 / 3 <= hi <= 2 / 3


def test_headings_refuses_a_heading_twice_and_an_empty_folder(tmp_path):
    _split(tmp_path / "data", 2)
    res = tmp_path / "res"
    res.mkdir()
    with pytest.raises(SystemExit, match="no low-level forward eval"):
        headings(Headings(folder=res, data=tmp_path / "data"))
    for name in ("a", "b"):
        (res / f"{name}.json").write_text(json.dumps(_forward_doc(4, [1, 0])))
    with pytest.raises(SystemExit, match="a second val_unseen forward eval at 4 turns"):
        headings(Headings(folder=res, data=tmp_path / "data"))


def test_the_forward_baseline_turns_then_walks_then_stops():
    from tinav.actions import MOVE_FORWARD, STOP, TURN_RIGHT
    from tinav.agent.actors import LowLevelBaseline

    actor = LowLevelBaseline("forward", np.ones(4), forward_steps=3, turns=2)
    fresh = np.array([True, False])
    seq = [actor.act(None, None, {}, fresh if t == 0 else np.array([False, t == 2])) for t in range(7)]
    row0 = [int(a[0]) for a in seq]
    assert row0 == [TURN_RIGHT] * 2 + [MOVE_FORWARD] * 3 + [STOP] * 2
    assert int(seq[2][1]) == TURN_RIGHT  # row 1 began a new episode at step 2: it turns again
    plain = LowLevelBaseline("forward", np.ones(4), forward_steps=2)
    assert [int(plain.act(None, None, {}, np.array([t == 0]))[0]) for t in range(3)] == [MOVE_FORWARD] * 2 + [STOP]


def _direct_interval(base, other, cluster, draws, seed=0):
    """The seeds-then-clusters bootstrap written out episode by episode (the same draws as hierarchical_interval)."""
    rng = np.random.default_rng(seed)
    ids = sorted(set(cluster))
    members = {c: [e for e in range(len(cluster)) if cluster[e] == c] for c in ids}
    gaps = []
    for _ in range(draws):
        sb = rng.integers(len(base), size=len(base))
        so = rng.integers(len(other), size=len(other))
        picked = rng.integers(len(ids), size=len(ids))
        episodes = [e for k in picked for e in members[ids[k]]]
        gaps.append(np.mean([np.mean([other[s][e] for s in so]) - np.mean([base[s][e] for s in sb]) for e in episodes]))
    return [np.quantile(gaps, 0.025), np.quantile(gaps, 0.975)]


def test_the_path_interval_equals_a_direct_computation_and_is_wider_than_the_episode_one():
    # 40 paths of 3 instructions each; an agent's outcome depends on the path, barely on the instruction, so the
    # three episodes of a path are correlated and the episode bootstrap overstates how much data there is.
    rng = np.random.default_rng(3)
    paths = np.repeat(np.arange(40), 3)
    easy_b, easy_o = rng.random(40) < 0.3, rng.random(40) < 0.4
    base = np.stack([(easy_b[paths] ^ (rng.random(120) < 0.05)).astype(float) for _ in range(3)])
    other = np.stack([(easy_o[paths] ^ (rng.random(120) < 0.05)).astype(float) for _ in range(2)])
    by_path, gaps = hierarchical_interval(base, other, paths, 300)
    np.testing.assert_allclose(by_path, _direct_interval(base, other, paths, 300), rtol=1e-12)
    by_episode, _ = hierarchical_interval(base.mean(0, keepdims=True), other.mean(0, keepdims=True), np.arange(120), 300)
    assert by_path[1] - by_path[0] > 1.4 * (by_episode[1] - by_episode[0])
    assert len(gaps) == 300


def test_paths_are_won_by_the_agent_with_more_successes_on_them():
    paths = np.array([0, 0, 1, 1, 2, 2])
    base = np.array([[1, 1, 0, 0, 1, 0]])
    other = np.array([[1, 0, 1, 1, 0, 1]])
    out = paired_clusters(base, other, paths)
    assert (out["only_base"], out["only_other"], out["level"], out["paths"]) == (1, 1, 1, 3)
    assert out["sign_test_p"] == pytest.approx(sign_test(1, 1))
