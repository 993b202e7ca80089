import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from tinav.data.generate import generate_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    generate_dataset(out, "tiny", workers=1, progress=False)
    return out


def test_train_cli_smoke_writes_log_curve_and_checkpoints(tiny, tmp_path):
    run = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "tinav.train", "--data", str(tiny), "--out", str(run), "--preset", "quick"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [x["epoch"] for x in rows] == [1, 2]
    assert all(x["loss"] > 0 for x in rows) and "val_unseen_spl" in rows[-1]
    for f in ("last.pt", "curve.png", "predictor/waypoint_predictor.pt"):
        assert (run / f).exists(), f
    assert not list(run.glob(".*tmp*"))


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tiny, tmp_path):
    from tinav.train import TrainConfig, train

    full = TrainConfig(data=tiny, out=tmp_path / "full", preset="quick", epochs=2, predictor=None)
    full.out.mkdir()
    train(full)
    # Share the pretrained predictor, so both runs start from the same one.
    (tmp_path / "half" / "predictor").mkdir(parents=True)
    (tmp_path / "half" / "predictor" / "waypoint_predictor.pt").write_bytes((full.out / "predictor" / "waypoint_predictor.pt").read_bytes())
    train(TrainConfig(data=tiny, out=tmp_path / "half", preset="quick", epochs=1))
    train(TrainConfig(data=tiny, out=tmp_path / "half", preset="quick", epochs=2, resume=True))
    a = torch.load(full.out / "last.pt", weights_only=False)["agent"]["policy"]
    b = torch.load(tmp_path / "half" / "last.pt", weights_only=False)["agent"]["policy"]
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_bad_checkpoint_is_a_one_line_error(tiny, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "tinav.train",
            "--data",
            str(tiny),
            "--out",
            str(tmp_path / "r"),
            "--preset",
            "quick",
            "--predictor",
            str(bad),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert "bad.pt" in last and "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def quick_run(tiny, tmp_path_factory):
    from tinav.train import TrainConfig, train

    out = tmp_path_factory.mktemp("quick")
    train(TrainConfig(data=tiny, out=out, preset="quick"))
    return out


def test_eval_writes_metrics_rows_commit_and_the_results_table(tiny, quick_run, tmp_path):
    from tinav.results import load_results, table

    res = tmp_path / "results"
    pred = quick_run / "predictor" / "waypoint_predictor.pt"
    with_pred = ["--predictor", str(pred)]
    agents = {"checkpoint": ["--checkpoint", str(quick_run / "last.pt")], "expert": with_pred, "random": with_pred}
    for agent, extra in agents.items():
        args = ["--agent", agent, *extra, "--data", str(tiny), "--split", "val_unseen", "--out", str(res / f"{agent}.json")]
        r = subprocess.run(
            [sys.executable, "-m", "tinav.eval", *args],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, r.stderr[-2000:]
    docs = {d["agent"]: d for d in load_results(res)}
    assert set(docs) == {"checkpoint", "expert", "random"}
    for d in docs.values():
        assert set(d["metrics"]) >= {"TL", "NE", "nDTW", "SDTW", "OSR", "SR", "SPL"}
        assert len(d["episodes"]) == 6 and len(d["commit"]) >= 7 and d["seed"] == 0
    # Per-episode rows and the aggregate agree (the aggregate is their mean).
    sr = np.mean([row["success"] for row in docs["random"]["episodes"]])
    assert docs["random"]["metrics"]["SR"] == pytest.approx(sr)
    md = table(load_results(res))
    assert "| expert |" in md and "| random |" in md


def test_eval_refuses_a_bad_checkpoint(tiny, tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"junk")
    r = subprocess.run(
        [sys.executable, "-m", "tinav.eval", "--checkpoint", str(bad), "--data", str(tiny), "--out", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "x.pt" in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr
    assert not (tmp_path / "o.json").exists()
