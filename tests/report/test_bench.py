"""python -m tinav.bench train: the parts of a decision add up to the loop's wall time (--profile), and the feature store's rates."""

from __future__ import annotations

from tinav.agent.registry import model_spec
from tinav.report.bench import Policy, Train, bench_policy, bench_train


def test_train_profile_splits_a_decision_into_its_parts(tiny_dataset):
    out = bench_train(Train(data=tiny_dataset, models=("graph-cma",), chunks=1, chunk_steps=2, epoch=False, profile=True, threads=1))
    row = out["train"][0]
    assert row["model"] == "graph-cma" and row["train_steps_per_s"] > 0 and row["env_steps_per_s"] > 0
    parts = {r["part"]: r for r in out["profile"]}
    expected = {"env: render", "env: move", "env: episode start (distance field)", "env: other (python)", "rgb encoder", "depth encoder"}
    expected |= {"waypoint predictor + NMS", "detector + ERG nodes", "ERG (GCN)", "policy forward", "oracle", "L_G", "backward"}
    expected |= {"instruction encoder", "optimizer", "other (python, glue)", "total"}
    assert set(parts) == expected
    assert all(r["ms_per_decision"] >= 0 for r in out["profile"])
    shares = sum(r["share"] for k, r in parts.items() if k != "total")
    assert abs(shares - 1.0) < 0.01, shares


def test_train_bench_of_a_low_level_model_reports_the_feature_store_rates(tiny_dataset):
    out = bench_train(Train(data=tiny_dataset, models=("cma",), chunks=2, chunk_steps=2, epoch=False, threads=1))
    row = out["train"][0]
    # Two chunks of the tiny split's 5 train episodes, teacher-forced, every frame stored, then trained over by the
    # default preset's lanes.
    assert row["store_frames"] > 2 * 5 * 10 and row["store_lanes"] == model_spec("cma").store_presets["default"].lanes
    assert row["store_collect_frames_per_s"] > 0 and row["store_train_frames_per_s"] > 0


def test_train_profile_of_a_low_level_erg_model_splits_the_store_epoch(tiny_dataset):
    out = bench_train(Train(data=tiny_dataset, models=("cma+erg",), chunks=1, chunk_steps=2, epoch=False, profile=True, threads=1))
    store = {r["part"]: r for r in out["profile"] if r["model"] == "cma+erg (store)"}
    # Training over the store renders nothing and asks no oracle: only the learner's sections, and they add up.
    assert {"ERG (GCN)", "policy forward", "L_G", "backward", "optimizer", "total"} <= set(store)
    assert not any(k.startswith("env") or k == "oracle" for k in store)
    assert abs(sum(r["share"] for k, r in store.items() if k != "total") - 1.0) < 0.01


def test_policy_bench_times_both_forms_of_the_scores_and_finds_the_same_logits():
    result = bench_policy(Policy(rows=3, steps=2, objects=7, repeats=1, threads=1))
    rows = {r["model"]: r for r in result["policy"]}
    assert set(rows) == {"bg-cma", "graph-cma"}
    assert rows["graph-cma"]["objects"] == 7 and rows["bg-cma"]["objects"] == 0
    for r in rows.values():
        assert r["projected_ms"] > 0 and r["through_ms"] > 0
        assert abs(r["speedup"] - r["projected_ms"] / r["through_ms"]) < 0.02
        # The same sum in another order: equal up to rounding, and not bit for bit (so the naive form did run).
        assert 0 < r["max_logit_diff"] < 1e-4
