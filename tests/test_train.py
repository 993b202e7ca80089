import json
import subprocess
import sys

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
