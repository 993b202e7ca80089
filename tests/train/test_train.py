import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch


# SASRA's smoke (about a minute) is slow: its store path is tested by tests/agent/test_store.py (teacher forcing over a SASRA
# store gives the online loss), its CLI path is the other low-level models'.
@pytest.mark.parametrize(
    "model", ["bg-cma", "cma", "graph-cma", "law+erg", pytest.param("sasra", marks=pytest.mark.slow), "waypoint-models"]
)
def test_train_cli_smoke_writes_log_curve_and_checkpoints(tiny_dataset, predictor, rgb, tmp_path, model):
    run = tmp_path / "run"
    # bg-cma pretrains its own predictor and RGB encoder (the default path); the others share one.
    extra = [] if model == "bg-cma" else ["--predictor", str(predictor), "--rgb-encoder", str(rgb)]
    r = subprocess.run(
        [sys.executable, "-m", "tinav.train", "--model", model, "--data", str(tiny_dataset), "--out", str(run), "--preset", "quick"]
        + extra,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [x["epoch"] for x in rows] == [1, 2]
    assert all(x["loss"] > 0 for x in rows) and "val_select_spl" in rows[-1]
    assert {x["select_split"] for x in rows} == {"val_select"}  # best.pt is not picked on val_unseen
    for f in ("last.pt", "curve.png") + (("predictor/waypoint_predictor.pt", "rgb/rgb_encoder.pt") if model == "bg-cma" else ()):
        assert (run / f).exists(), f
    assert not list(run.glob(".*tmp*"))


@pytest.mark.parametrize("model", ["bg-cma", "cma", "graph-cma"])
def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tiny_dataset, predictor, rgb, tmp_path, model):
    from tinav.train import TrainConfig, train

    def run(out, **kw):  # a constant lr: the cut is made by --epochs (the cosine's resume is tested below)
        kw = {"lr_schedule": "constant", **kw}
        return TrainConfig(data=tiny_dataset, out=out, model=model, preset="quick", chunk=4, predictor=predictor, rgb_encoder=rgb, **kw)

    full = run(tmp_path / "full", epochs=2)
    full.out.mkdir()
    train(full)
    # The first run is "killed" after epoch 1: only its epoch-1 checkpoint survives.
    train(run(tmp_path / "half", epochs=1))
    train(run(tmp_path / "half", epochs=2, resume=True))
    ck_a = torch.load(full.out / "last.pt", weights_only=True)
    ck_b = torch.load(tmp_path / "half" / "last.pt", weights_only=True)
    for part in ck_a["agent"]:
        a, b = ck_a["agent"][part], ck_b["agent"][part]
        assert a.keys() == b.keys()
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    assert ck_a["epoch"] == ck_b["epoch"] == 2
    # Training moved the weights (the equality above is not between two untouched inits).
    init = TrainConfig(data=tiny_dataset, out=tmp_path / "x", model=model, preset="quick")
    from tinav.agent.encoders import WaypointPredictor
    from tinav.agent.registry import model_spec

    torch.manual_seed(init.seed)
    fresh = model_spec(model).build(init.agent_config(), WaypointPredictor()).policy.state_dict()
    assert any(not torch.equal(fresh[k], ck_a["agent"]["policy"][k]) for k in fresh)
    # The RGB encoder is the pretrained one, untouched by training (frozen).
    pretrained = torch.load(rgb, weights_only=True)["model"]
    for k, v in pretrained.items():
        assert torch.equal(ck_a["agent"]["rgb"][k], v), k


def test_finetune_rgb_trains_the_rgb_encoder_from_the_pretrained_one(tiny_dataset, predictor, rgb, tmp_path):
    from tinav.train import TrainConfig, train

    cfg = TrainConfig(
        data=tiny_dataset, out=tmp_path / "ft", preset="quick", epochs=1, predictor=predictor, rgb_encoder=rgb, finetune_rgb=True
    )
    train(cfg)
    tuned = torch.load(cfg.out / "last.pt", weights_only=True)["agent"]["rgb"]
    pretrained = torch.load(rgb, weights_only=True)["model"]
    assert any(not torch.equal(tuned[k], pretrained[k]) for k in pretrained)
    assert not (cfg.out / "rgb").exists()  # nothing pretrained when one is named


def test_two_rank_ddp_keeps_the_weights_identical(tiny_dataset, predictor, tmp_path):
    import os

    run = tmp_path / "ddp"
    torchrun = Path(sys.executable).with_name("torchrun")
    r = subprocess.run(
        [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "tinav.train", "--model", "cma", "--data", str(tiny_dataset)]
        + ["--out", str(run), "--preset", "quick", "--chunk", "4", "--threads", "1", "--predictor", str(predictor), "--loop", "online"],
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [x["epoch"] for x in rows] == [1, 2]  # only rank 0 logs
    for x in rows:
        assert x["world_size"] == 2
        a, b = x["rank_losses"]
        assert a != b  # each rank learnt from its own episodes...
        assert x["rank_weight_spread"] == 0.0  # ...and the averaged updates kept the weights equal
    assert torch.load(run / "last.pt", weights_only=True)["world_size"] == 2


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--model", "bg-cma", "--loop", "store"], "--loop store: bg-cma trains online only"),
        (["--model", "cma", "--finetune-rgb"], "--finetune-rgb: a feature store holds"),
        (["--model", "cma", "--store", "NOTSTORE"], "is not a feature store"),
    ],
)
def test_store_flags_that_cannot_work_are_one_line_errors(tiny_dataset, tmp_path, flags, message):
    (tmp_path / "NOTSTORE").mkdir()
    flags = [str(tmp_path / f) if f == "NOTSTORE" else f for f in flags]
    r = subprocess.run(
        [sys.executable, "-m", "tinav.train", "--data", str(tiny_dataset), "--out", str(tmp_path / "r"), "--preset", "quick"] + flags,
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and message in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


@pytest.mark.parametrize("flag", ["--predictor", "--rgb-encoder"])
def test_bad_checkpoint_is_a_one_line_error_and_leaves_no_run_folder(tiny_dataset, tmp_path, flag):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "r"
    argv = ["--data", str(tiny_dataset), "--out", str(out), "--preset", "quick", flag, str(bad)]
    r = subprocess.run([sys.executable, "-m", "tinav.train", *argv], capture_output=True, text=True)
    lines = [x for x in r.stderr.strip().splitlines() if not x.startswith("[Taichi]")]
    assert r.returncode == 2 and len(lines) == 1 and "bad.pt" in lines[0] and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not out.exists()  # refused before the run folder is made (issue 43: it was left behind empty)


def test_ctrl_c_ends_training_with_one_line_that_resumes_it(tiny_dataset, predictor, rgb, tmp_path):
    import shlex
    import signal
    import time

    out = tmp_path / "r"
    argv = ["--data", str(tiny_dataset), "--out", str(out), "--preset", "quick", "--epochs", "3"]
    argv += ["--predictor", str(predictor), "--rgb-encoder", str(rgb), "--threads", "1"]
    # A shell starts a background job with SIGINT ignored, and Python then keeps ignoring it: restore the default first.
    restore = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    proc = subprocess.Popen(
        [sys.executable, "-m", "tinav.train", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=restore
    )
    t0 = time.time()
    while not (out / "last.pt").exists() and proc.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # during epoch 2, after epoch 1's checkpoint
    _, err = proc.communicate(timeout=300)
    lines = [x for x in err.replace("\r", "\n").splitlines() if x.startswith(("interrupted", "error", "Traceback", "KeyboardInterrupt"))]
    assert proc.returncode == 130 and len(lines) == 1 and "Traceback" not in err, err[-2000:]
    assert lines[0].startswith(f"interrupted: {out / 'last.pt'} holds the last finished epoch; resume with: "), lines[0]
    command = shlex.split(lines[0].split("resume with: ", 1)[1])
    assert command[1:4] == ["-m", "tinav.train", *argv[:1]] and command[-1] == "--resume" and command[3:-1] == argv
    assert not list(out.glob(".*tmp*"))
    r = subprocess.run([sys.executable, *command[1:]], capture_output=True, text=True)  # the printed command does resume it
    assert r.returncode == 0, r.stderr[-2000:]
    assert [json.loads(x)["epoch"] for x in (out / "log.jsonl").read_text().splitlines()] == [1, 2, 3]


@pytest.fixture(scope="module")
def quick_run(tiny_dataset, predictor, rgb, tmp_path_factory):
    from tinav.train import TrainConfig, train

    runs = []
    for model in ("bg-cma", "cma"):
        out = tmp_path_factory.mktemp(f"quick_{model}")
        (out / "predictor").mkdir()
        (out / "predictor" / "waypoint_predictor.pt").write_bytes(predictor.read_bytes())  # found there, not pretrained again
        (out / "rgb").mkdir()
        (out / "rgb" / "rgb_encoder.pt").write_bytes(rgb.read_bytes())
        train(TrainConfig(data=tiny_dataset, out=out, model=model, preset="quick"))
        runs.append(out)
    return tuple(runs)


def test_eval_writes_metrics_rows_commit_and_the_results_table(tiny_dataset, quick_run, tmp_path):
    from tinav.report.results import load_results, table

    bg, cma = quick_run
    res = tmp_path / "results"
    with_pred = ["--predictor", str(bg / "predictor" / "waypoint_predictor.pt")]
    runs = {
        "bg-cma": ["--agent", "checkpoint", "--checkpoint", str(bg / "last.pt"), "--name", "bg-cma"],
        "cma": ["--agent", "checkpoint", "--checkpoint", str(cma / "last.pt"), "--name", "cma", "--num-envs", "3"],
        "expert": ["--agent", "expert", *with_pred],
        "random": ["--agent", "random", *with_pred],
        "forward": ["--agent", "forward", *with_pred],
        "random (low-level)": ["--agent", "random", "--level", "low"],
        "forward (low-level)": ["--agent", "forward", "--level", "low"],
        "expert (low-level)": ["--agent", "expert", "--level", "low"],
    }
    # Two at a time, one thread each (the suite's slowest test was these eight start-ups one after the other).
    items = list(enumerate(runs.items()))
    for pair in (items[i : i + 2] for i in range(0, len(items), 2)):
        procs = []
        for k, (name, extra) in pair:
            args = [*extra, "--data", str(tiny_dataset), "--split", "val_unseen", "--threads", "1", "--out", str(res / f"{k}.json")]
            cmd = [sys.executable, "-m", "tinav.eval", *args]
            procs.append((name, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        for name, proc in procs:
            _, err = proc.communicate()
            assert proc.returncode == 0, (name, err[-2000:])
    docs = {d["name"]: d for d in load_results(res)}
    assert set(docs) == set(runs)
    for d in docs.values():
        assert set(d["metrics"]) >= {"TL", "NE", "nDTW", "SDTW", "OSR", "SR", "SPL"}
        assert len(d["episodes"]) == 6 and len(d["commit"]) >= 7 and d["seed"] == 0
        assert sorted(r["episode_id"] for r in d["episodes"]) == sorted(docs["cma"]["episodes"][i]["episode_id"] for i in range(6))
    # Per-episode rows and the aggregate agree (the aggregate is their mean).
    sr = np.mean([row["success"] for row in docs["random"]["episodes"]])
    assert docs["random"]["metrics"]["SR"] == pytest.approx(sr)
    # The low-level expert is the shortest-path follower: it reaches the goals; forward stops
    # after the train split's mean number of forward steps.
    assert docs["expert (low-level)"]["metrics"]["SR"] >= 5 / 6
    assert len({r["steps"] for r in docs["forward (low-level)"]["episodes"]}) == 1
    md = table(load_results(res))
    assert "| expert |" in md and "| random |" in md and "| cma |" in md


def test_eval_refuses_a_bad_checkpoint(tiny_dataset, tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"junk")
    r = subprocess.run(
        [sys.executable, "-m", "tinav.eval", "--checkpoint", str(bad), "--data", str(tiny_dataset), "--out", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "x.pt" in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr
    assert not (tmp_path / "o.json").exists()


def test_results_table_groups_seeds_and_the_erg_table_gives_the_gains(tmp_path):
    from tinav.report.results import erg_table, load_results, table

    def doc(name, seed, sr, spl):
        m = {"TL": 10.0, "NE": 5.0, "nDTW": 0.5, "SDTW": 0.3, "OSR": 0.5, "SR": sr, "SPL": spl}
        return {"name": name, "split": "val_unseen", "metrics": m, "episodes": [{}] * 4, "train_seed": seed}

    docs = [doc("bg-cma", 0, 0.30, 0.25), doc("bg-cma", 1, 0.40, 0.35), doc("graph-cma", 0, 0.36, 0.30)]
    for k, d in enumerate(docs):
        (tmp_path / f"{k}.json").write_text(json.dumps(d))
    res = load_results(tmp_path)
    md = table(res)
    row = next(line for line in md.splitlines() if line.startswith("| bg-cma |"))
    assert "35.0 ± 5.0" in row and "| 2 |" in row  # SR mean and half range over 2 seeds
    erg = erg_table(res)
    assert "| bg-cma |" in erg and "+1.0 | +0.0 |" in erg  # 36 - 35 SR, 30 - 30 SPL


def test_results_refuse_two_files_of_the_same_agent_and_seed(tmp_path):
    from tinav.report.results import load_results, table

    doc = {"name": "bg-cma", "split": "val_unseen", "metrics": {"SR": 0.3}, "episodes": [], "train_seed": 0}
    for k in range(2):
        (tmp_path / f"{k}.json").write_text(json.dumps(doc))
    with pytest.raises(SystemExit, match="same name, split and training seed"):
        table(load_results(tmp_path))


def test_resume_refuses_a_run_with_other_settings(tiny_dataset, quick_run, tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    (run / "last.pt").write_bytes((quick_run[0] / "last.pt").read_bytes())
    (run / "predictor").mkdir()
    (run / "predictor" / "waypoint_predictor.pt").write_bytes((quick_run[0] / "predictor" / "waypoint_predictor.pt").read_bytes())
    # --lr differs from the run's (the waypoint default, 1e-3)
    args = ["--data", str(tiny_dataset), "--out", str(run), "--preset", "quick", "--resume", "--lr", "0.005", "--epochs", "3"]
    r = subprocess.run([sys.executable, "-m", "tinav.train", *args], capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "config.lr" in r.stderr.strip().splitlines()[-1]


def test_the_cosine_schedule_falls_from_lr_to_a_tenth_and_the_constant_one_stays(tmp_path):
    import math

    from tinav.training.config import TrainConfig
    from tinav.training.loop import scheduled_lr

    cfg = TrainConfig(data=tmp_path, out=tmp_path, preset="quick", lr=1e-3, lr_schedule="cosine", epochs=4)
    total = 10
    lrs = [scheduled_lr(cfg, e, t, total) for e in range(4) for t in range(total)]
    assert all(a > b for a, b in zip(lrs, lrs[1:]))  # strictly falling
    assert lrs[-1] == pytest.approx(1e-4, rel=1e-12) and lrs[0] == pytest.approx(1e-4 + 0.45e-3 * (1 + math.cos(math.pi / 40)))
    assert scheduled_lr(cfg, 1, total - 1, total) == pytest.approx(5.5e-4)  # half way: the mean of the ends
    flat = TrainConfig(data=tmp_path, out=tmp_path, preset="quick", lr=3e-4, lr_schedule="constant")
    assert {scheduled_lr(flat, e, t, total) for e in range(2) for t in range(total)} == {3e-4}
    # The defaults: the model's (cosine for the waypoint models, chosen on val_select; VLN-CE's constant lr for the others).
    models = ("bg-cma", "graph-cma", "waypoint-models", "cma", "sasra")
    defaults = {m: TrainConfig(data=tmp_path, out=tmp_path, model=m).lr_schedule for m in models}
    assert defaults == {"bg-cma": "cosine", "graph-cma": "cosine", "waypoint-models": "cosine", "cma": "constant", "sasra": "constant"}


def test_each_update_steps_at_the_scheduled_lr(tmp_path):
    from tinav.distributed import Dist
    from tinav.training.config import TrainConfig
    from tinav.training.loop import Updater, scheduled_lr

    cfg = TrainConfig(data=tmp_path, out=tmp_path, preset="quick", lr=1e-2, lr_schedule="cosine", chunk=2, epochs=3)
    w = torch.nn.Parameter(torch.ones(1))

    class _Agent:
        params = [w]

    opt = torch.optim.SGD([w], lr=cfg.lr)
    upd = Updater(cfg, _Agent(), opt, Dist("cpu"), epoch=1, total=6)
    for t in range(6):
        before = w.detach().clone()
        made = upd.add(w.sum(), t)  # d(loss)/dw = 1, so SGD moves w by exactly the step's lr
        if made:
            assert opt.param_groups[0]["lr"] == scheduled_lr(cfg, 1, t, 6)
            torch.testing.assert_close(before - w.detach(), torch.tensor([scheduled_lr(cfg, 1, t, 6)]))
    assert opt.param_groups[0]["lr"] < cfg.lr


def test_resume_continues_the_cosine_schedule_exactly(tiny_dataset, predictor, rgb, tmp_path, monkeypatch):
    import tinav.train as T

    def run(out, **kw):
        kw = {
            "model": "bg-cma",
            "preset": "quick",
            "chunk": 4,
            "predictor": predictor,
            "rgb_encoder": rgb,
            "epochs": 2,
            "lr_schedule": "cosine",
            **kw,
        }
        return T.TrainConfig(data=tiny_dataset, out=out, **kw)

    T.train(run(tmp_path / "full"))

    # The same run "killed" right after its epoch-1 checkpoint (the curve is drawn after it), then resumed.
    def killed(*a, **k):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(T, "learning_curve", killed)
        with pytest.raises(KeyboardInterrupt):
            T.train(run(tmp_path / "half"))
    assert torch.load(tmp_path / "half" / "last.pt", weights_only=True)["epoch"] == 1
    T.train(run(tmp_path / "half", resume=True))
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["agent"]["policy"]
    b = torch.load(tmp_path / "half" / "last.pt", weights_only=True)["agent"]["policy"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    # A constant-schedule run is not let resume it (its updates would not continue the run's).
    with pytest.raises(SystemExit, match="config.lr_schedule"):
        T.train(run(tmp_path / "half", resume=True, epochs=3, lr_schedule="constant"))
    # Nor is a run of more epochs: the cosine would jump.
    with pytest.raises(SystemExit, match=r"config.sizes.epochs' is 2, this run has 3 \(a cosine lr spans"):
        T.train(run(tmp_path / "half", resume=True, epochs=3))
    # Nor is a run from before the option, whose checkpoint has no lr_schedule: its lr was constant.
    ck = torch.load(tmp_path / "half" / "last.pt", weights_only=True)
    del ck["config"]["lr_schedule"]
    torch.save(ck, tmp_path / "half" / "last.pt")
    with pytest.raises(SystemExit, match="config.lr_schedule' is 'constant', this run has 'cosine'; pass --lr-schedule constant"):
        T.train(run(tmp_path / "half", resume=True))


def test_a_non_finite_loss_stops_training_with_a_message(tmp_path):
    from tinav.distributed import Dist
    from tinav.training.config import TrainConfig
    from tinav.training.loop import Updater

    cfg = TrainConfig(data=tmp_path, out=tmp_path, preset="quick")
    w = torch.nn.Parameter(torch.ones(2))

    class _Agent:
        params = [w]

    upd = Updater(cfg, _Agent(), torch.optim.SGD([w], lr=0.1), Dist("cpu"), epoch=3)
    assert upd.add((w * 2).sum(), 0) is False  # finite: accumulated
    with pytest.raises(SystemExit, match=r"loss became nan at epoch 4, step 1; lower --lr"):
        upd.add(w.sum() * float("nan"), 1)


def test_results_put_table1_rows_in_the_papers_order_and_the_rest_after(tmp_path):
    from tinav.report.results import TABLE1, load_results, table

    def doc(name):
        return {"name": name, "split": "val_unseen", "metrics": {"SR": 0.1}, "episodes": [{}], "train_seed": 0}

    for k, name in enumerate(["graph-cma", "random", "graph-cma, no L_G", "cma", "expert"]):
        (tmp_path / f"{k}.json").write_text(json.dumps(doc(name)))
    res = load_results(tmp_path)
    rows = [line.split(" | ")[0][2:] for line in table(res, names=TABLE1).splitlines() if line.startswith("| ") and "---" not in line]
    assert rows == ["agent", "random", "cma", "graph-cma", "expert"]
    rest = table(res, exclude=TABLE1)
    assert "graph-cma, no L_G" in rest and "| random |" not in rest


def test_results_write_the_named_readme_section_and_leave_the_others(tmp_path):
    from tinav.report.results import Args, main

    doc = {"name": "random", "split": "val_unseen", "metrics": {"SR": 0.02}, "episodes": [{}], "train_seed": 0}
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "random.json").write_text(json.dumps(doc))
    readme = tmp_path / "README.md"
    readme.write_text("<!-- results:start -->\nv1\n<!-- results:end -->\n<!-- results-v2:start -->\nold\n<!-- results-v2:end -->\n")
    main(Args(tmp_path / "res", readme=readme, section="results-v2"))
    text = readme.read_text()
    assert text.startswith("<!-- results:start -->\nv1\n") and "old" not in text
    assert "--section results-v2`" in text and "| random |" in text.split("results-v2:start")[1]
    with pytest.raises(SystemExit, match="no <!-- v3:start -->"):
        main(Args(tmp_path / "res", readme=readme, section="v3"))


def test_selection_is_on_val_select_and_a_resumed_run_keeps_its_logs_split(tiny_dataset, tmp_path):
    from tinav.train import selection_split

    assert selection_split(tiny_dataset) == "val_select"
    log = tmp_path / "log.jsonl"
    log.write_text(json.dumps({"epoch": 1, "loss": 1.0, "val_unseen_spl": 0.1}) + "\n")  # a log from before val_select
    assert selection_split(tiny_dataset, log) == "val_unseen"
    log.write_text(json.dumps({"epoch": 1, "select_split": "val_select", "val_select_spl": 0.1}) + "\n")
    assert selection_split(tiny_dataset, log) == "val_select"
    assert selection_split(tiny_dataset, tmp_path / "none.jsonl") == "val_select"


def test_a_run_writes_tensorboard_events_and_a_config_that_starts_it_again(tiny_dataset, predictor, rgb, tmp_path):
    pytest.importorskip("tensorboard")
    argv = ["--data", str(tiny_dataset), "--preset", "quick", "--epochs", "1", "--threads", "1"]
    argv += ["--predictor", str(predictor), "--rgb-encoder", str(rgb)]
    first = subprocess.run([sys.executable, "-m", "tinav.train", *argv, "--out", str(tmp_path / "a")], capture_output=True, text=True)
    assert first.returncode == 0, first.stderr[-2000:]
    assert list((tmp_path / "a" / "tensorboard").glob("events.out.tfevents.*"))
    again = [sys.executable, "-m", "tinav.train", "--config", str(tmp_path / "a" / "config.yaml"), "--out", str(tmp_path / "b")]
    second = subprocess.run(again, capture_output=True, text=True)
    assert second.returncode == 0, second.stderr[-2000:]
    loss = [json.loads((tmp_path / r / "log.jsonl").read_text().splitlines()[0])["loss"] for r in ("a", "b")]
    assert loss[0] == loss[1]
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: bg-cma\nlearning_rate: 3\n")
    r = subprocess.run([sys.executable, "-m", "tinav.train", "--config", str(bad)], capture_output=True, text=True)
    lines = [x for x in r.stderr.strip().splitlines() if not x.startswith("[Taichi]")]
    assert r.returncode == 2 and lines == [f"error: --config {bad}: field 'learning_rate' is not a train option"], r.stderr


def test_the_grounding_loss_enters_the_loss_and_is_refused_where_it_cannot_apply(tiny_dataset, predictor, rgb, tmp_path):
    from tinav.agent.agents import text_features
    from tinav.agent.checkpoint import load_predictor
    from tinav.agent.pretrain_rgb import load_rgb_encoder
    from tinav.agent.registry import model_spec
    from tinav.agent.text import MiniLM
    from tinav.data import read_split
    from tinav.training.config import TrainConfig
    from tinav.training.loop import make_optimizer, run_epoch

    for kw, message in (
        ({"model": "bg-cma"}, "only for graph-cma"),
        ({"model": "graph-cma", "erg_mask": False}, "only with --erg-mask True"),
    ):
        with pytest.raises(SystemExit, match=message):
            TrainConfig(data=tiny_dataset, out=tmp_path, grounding_loss=1.0, **kw)
    feats = text_features(MiniLM(), read_split(tiny_dataset, "train")[0], progress=False)

    def first_epoch(weight: float) -> dict:
        cfg = TrainConfig(data=tiny_dataset, out=tmp_path, model="graph-cma+", preset="quick", grounding_loss=weight)
        spec = model_spec(cfg.model)
        torch.manual_seed(0)
        agent = spec.build(cfg.agent_config(), load_predictor(predictor)[0])
        load_rgb_encoder(agent, rgb, "cpu")
        env = spec.make_env(cfg.data, "train", cfg.sizes.num_envs, cfg.view_size, 1)
        return run_epoch(cfg, agent, make_optimizer(cfg, agent.params), env, feats, 0)

    off, on = first_epoch(0.0), first_epoch(1.0)
    assert "loss_grounding" not in off and np.isfinite(on["loss_grounding"]) and on["loss_grounding"] > 0
    assert on["loss"] > off["loss"]  # the same decisions until the first update, and the term is added to what is backpropagated
