"""python -m tinav.bench train --profile: the parts of a decision add up to the loop's wall time."""

from __future__ import annotations

from tinav.report.bench import Train, bench_train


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
