import json
import os

import pytest
import torch

from tinav.agent import zoo
from tinav.agent.agents import AgentConfig
from tinav.agent.checkpoint import load_agent, save_checkpoint
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.registry import model_spec


def _checkpoint(tmp_path, model: str):
    torch.manual_seed(0)
    agent = model_spec(model).build(AgentConfig(model=model, label_embedding=False), WaypointPredictor())
    path = tmp_path / f"{model}.pt"
    save_checkpoint(path, agent, torch.optim.AdamW(agent.params), 7, 0.25, {"model": model, "label_embedding": False, "seed": 3})
    return agent, path


def _eval(tmp_path, checkpoint, split="val_unseen"):
    path = tmp_path / f"eval_{split}.json"
    doc = {"split": split, "metrics": {"SR": 0.5, "SPL": 0.4}, "episodes": [{}, {}], "commit": "abc"}
    doc["config"] = {"checkpoint": str(checkpoint)}
    path.write_text(json.dumps(doc))
    return path


def test_ship_writes_the_agent_alone_and_a_manifest_that_checks_it(tmp_path):
    agent, ck = _checkpoint(tmp_path, "graph-cma")
    folder = tmp_path / "weights"
    record = zoo.ship("graph-cma-r2r", ck, [_eval(tmp_path, ck)], folder)
    shipped = zoo.shipped_checkpoint("graph-cma-r2r", folder)
    assert "optimizer" not in torch.load(shipped, weights_only=True)
    assert record["epoch"] == 7 and record["train_seed"] == 3 and record["model"] == "graph-cma"
    assert record["evals"][0]["metrics"]["SR"] == 0.5 and record["evals"][0]["episodes"] == 2
    assert zoo.manifest(folder)["graph-cma-r2r"]["sha256"] == record["sha256"]
    loaded, cfg = load_agent(shipped)
    assert cfg.model == "graph-cma"
    for part, state in agent.state_dict().items():
        assert all(torch.equal(v, loaded.state_dict()[part][k]) for k, v in state.items()), part
    # A changed byte is caught before the file is used.
    with shipped.open("ab") as f:
        f.write(b"\0")
    with pytest.raises(SystemExit, match="SHA-256 does not match"):
        zoo.shipped_checkpoint("graph-cma-r2r", folder)


def test_ship_refuses_a_wrong_model_an_eval_of_another_file_and_unknown_names(tmp_path):
    _, bg = _checkpoint(tmp_path, "bg-cma")
    folder = tmp_path / "weights"
    with pytest.raises(SystemExit, match="holds a bg-cma model, and graph-cma-r2r ships a graph-cma"):
        zoo.ship("graph-cma-r2r", bg, [], folder)
    with pytest.raises(SystemExit, match="evaluates /elsewhere/best.pt"):
        zoo.ship("bg-cma-r2r", bg, [_eval(tmp_path, "/elsewhere/best.pt")], folder)
    assert not (folder / "bg-cma-r2r.pt").exists()
    with pytest.raises(SystemExit, match="not shipped in this install"):
        zoo.shipped_checkpoint("bg-cma-r2r", folder)
    with pytest.raises(SystemExit, match="not a shipped agent"):
        zoo.shipped_checkpoint("seq2seq", folder)


@pytest.mark.parametrize("name", zoo.SHIPPED)
def test_the_packaged_agents_load_fit_the_size_limit_and_match_their_committed_evals(name):
    path = zoo.shipped_checkpoint(name)
    assert path.stat().st_size <= zoo.MAX_BYTES
    agent, cfg = load_agent(path)
    record = zoo.manifest()[name]
    assert cfg.model == zoo.MODELS[name] == record["model"]
    splits = set()
    for ev in record["evals"]:  # the recorded numbers are those of a committed eval file
        doc = json.loads((zoo.WEIGHTS.parents[2] / ev["file"]).read_text())
        assert doc["metrics"] == ev["metrics"] and len(doc["episodes"]) == ev["episodes"]
        splits.add(doc["split"])
    assert {"val_unseen", "val_seen"} <= splits


def test_eval_plays_a_shipped_agent_and_refuses_a_checkpoint_beside_it(tiny_dataset, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "shipped.json"
    base = [sys.executable, "-m", "tinav.eval", "--data", str(tiny_dataset), "--agent", "graph-cma-r2r", "--threads", "1"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    r = subprocess.run([*base, "--episodes", "2", "--out", str(out)], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["name"] == "graph-cma-r2r (shipped)" and doc["model"] == "graph-cma" and len(doc["episodes"]) == 2
    assert doc["shipped"] == {
        "name": "graph-cma-r2r",
        "file": "tinav/agent/weights/graph-cma-r2r.pt",
        "sha256": zoo.manifest()["graph-cma-r2r"]["sha256"],
    }
    r = subprocess.run([*base, "--checkpoint", str(out), "--out", str(tmp_path / "x.json")], capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "--checkpoint: not with --agent graph-cma-r2r" in r.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["ship", "--name", "bg-cma-r2r", "--checkpoint", "/nonexistent/best.pt"], "--checkpoint"),
        (["ship", "--name", "bg-cma-r2r", "--checkpoint", "JUNK"], "not a tinav training checkpoint"),
        (["list", "--readme", "/nonexistent/README.md"], "--readme"),
    ],
)
def test_zoo_cli_errors_are_one_line_and_touch_no_shipped_file(tmp_path, argv, message):
    import subprocess
    import sys

    (tmp_path / "junk.pt").write_bytes(b"junk")
    argv = [str(tmp_path / "junk.pt") if a == "JUNK" else a for a in argv]
    before = {p.name: p.stat().st_mtime_ns for p in zoo.WEIGHTS.iterdir()}
    r = subprocess.run([sys.executable, "-m", "tinav.agent.zoo", *argv], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert message in r.stderr.strip().splitlines()[-1]
    assert {p.name: p.stat().st_mtime_ns for p in zoo.WEIGHTS.iterdir()} == before


def test_a_refused_ship_keeps_the_shipped_agent_usable(tmp_path, monkeypatch):
    _, ck = _checkpoint(tmp_path, "bg-cma")
    folder = tmp_path / "weights"
    zoo.ship("bg-cma-r2r", ck, [], folder)
    good = (folder / "bg-cma-r2r.pt").read_bytes()
    monkeypatch.setattr(zoo, "MAX_BYTES", 1000)
    with pytest.raises(SystemExit, match="over the 0 MB limit"):
        zoo.ship("bg-cma-r2r", ck, [], folder)
    assert zoo.shipped_checkpoint("bg-cma-r2r", folder).read_bytes() == good
    assert sorted(p.name for p in folder.iterdir()) == ["agents.json", "bg-cma-r2r.pt"]  # no staged file left
    monkeypatch.undo()
    (folder / "agents.json").write_text("{not json")
    with pytest.raises(SystemExit, match="agents.json: not JSON"):
        zoo.ship("bg-cma-r2r", ck, [], folder)
    assert (folder / "bg-cma-r2r.pt").read_bytes() == good
