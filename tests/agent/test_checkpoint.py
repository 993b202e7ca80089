import collections
import math

import pytest
import torch

from tinav.agent.agents import AgentConfig
from tinav.agent.checkpoint import load_agent, load_predictor, save_checkpoint
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.registry import model_spec
from tinav.errors import InputError


def _agent(model: str, seed: int = 0):
    torch.manual_seed(seed)
    return model_spec(model).build(AgentConfig(model=model, label_embedding=False), WaypointPredictor())


def test_a_checkpoint_of_the_pre_registry_layout_loads(tmp_path):
    # What tinav.train wrote before the agent package moved out of it: the run's TrainConfig as a dict
    # (Paths as strings, the preset sizes as a dict) beside the agent's parts.
    agent = _agent("cma+erg")
    config = {
        "data": "DATA", "out": "runs/x", "model": "cma+erg", "preset": "quick", "seed": 0, "device": "cpu", "view_size": 64,
        "max_candidates": 5, "lr": 2.5e-4, "chunk": 25, "predictor": None, "rgb_init": None, "ablate_instruction": False,
        "ablate_rgb": False, "ablate_depth": False, "detector": "semantic", "lambda_g": 1.0, "tau": 0.1, "label_embedding": False,
        "resume": False, "epochs": None, "threads": 1,
        "sizes": {"epochs": 2, "steps_per_epoch": 12, "num_envs": 2, "eval_episodes": 2},
    }  # fmt: skip
    opt = torch.optim.Adam(agent.params)
    torch.save({"agent": agent.state_dict(), "optimizer": opt.state_dict(), "epoch": 2, "best_spl": 0.0, "config": config,
                "world_size": 1}, tmp_path / "old.pt")  # fmt: skip
    loaded, cfg = load_agent(tmp_path / "old.pt")
    assert cfg.model == "cma+erg" and loaded.spec.with_erg and loaded.spec.level == "low"
    for part, state in agent.state_dict().items():
        for k, v in state.items():
            assert torch.equal(v, loaded.state_dict()[part][k]), (part, k)


def test_save_and_load_round_trip(tmp_path):
    agent = _agent("graph-cma")
    save_checkpoint(tmp_path / "c.pt", agent, torch.optim.Adam(agent.params), 3, 0.5, {"model": "graph-cma", "label_embedding": False})
    loaded, cfg = load_agent(tmp_path / "c.pt")
    assert type(loaded) is type(agent) and cfg.model == "graph-cma"
    for part, state in agent.state_dict().items():
        assert all(torch.equal(v, loaded.state_dict()[part][k]) for k, v in state.items()), part


class _Payload:
    def __reduce__(self):
        return (print, ("a checkpoint ran code",))


@pytest.mark.parametrize(
    "content, why",
    [
        (b"junk", "not a tinav training checkpoint"),
        ({"agent": {}, "config": {"model": "seq2seq"}}, "model 'seq2seq': unknown"),
        ({"agent": {}, "config": {}}, "config.model"),
        ({"agent": {"rgb": {}}, "config": {"model": "cma"}}, "do not fit model 'cma'"),
        ({"agent": {}, "config": {"model": "cma"}, "x": _Payload()}, "not a tinav training checkpoint"),
    ],
)
def test_bad_checkpoints_are_one_line_errors_and_never_run_code(tmp_path, capsys, content, why):
    path = tmp_path / "bad.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(SystemExit) as e:
        load_agent(path)
    msg = str(e.value)
    assert why in msg and "\n" not in msg
    assert "ran code" not in capsys.readouterr().out  # weights_only=True: the payload's reduce never ran


def test_predictor_round_trip_and_bad_file(tmp_path):
    model = WaypointPredictor()
    torch.save({"model": model.state_dict(), "config": {"view_size": 32}}, tmp_path / "p.pt")
    loaded, cfg = load_predictor(tmp_path / "p.pt")
    assert cfg["view_size"] == 32 and not loaded.training
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), loaded.state_dict().values()))
    torch.save(collections.OrderedDict(x=torch.zeros(1)), tmp_path / "q.pt")
    with pytest.raises(SystemExit, match="q.pt: not a waypoint predictor"):
        load_predictor(tmp_path / "q.pt")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_weights_are_refused_naming_the_file_and_the_tensor(tmp_path, bad):
    agent = _agent("cma")
    part, state = next(iter(agent.state_dict().items()))
    name = next(k for k, v in state.items() if v.is_floating_point())
    with torch.no_grad():
        state[name].view(-1)[0] = bad  # the state dict shares the parameters' storage
    save_checkpoint(tmp_path / "diverged.pt", agent, torch.optim.Adam(agent.params), 1, 0.0, {"model": "cma", "label_embedding": False})
    with pytest.raises(InputError) as e:
        load_agent(tmp_path / "diverged.pt")
    msg = str(e.value)
    assert "diverged.pt" in msg and f"agent.{part}.{name}" in msg and ("NaN" if math.isnan(bad) else "inf") in msg and "\n" not in msg

    model = WaypointPredictor()
    state = model.state_dict()
    first = next(iter(state))
    state[first].view(-1)[0] = bad
    torch.save({"model": state, "config": {}}, tmp_path / "p.pt")
    with pytest.raises(InputError, match=rf"p.pt: tensor 'model.{first}' holds"):
        load_predictor(tmp_path / "p.pt")


def test_a_checkpoint_whose_tensors_changed_after_writing_is_refused(tmp_path):
    # Issue 43: a file with flipped exponent bits loaded without a word and changed TL from 20.27 to
    # 5.51. The checksum written with the tensors catches any change to them, finite or not.
    agent = _agent("bg-cma")
    path = tmp_path / "c.pt"
    save_checkpoint(path, agent, torch.optim.AdamW(agent.params), 1, 0.0, {"model": "bg-cma", "label_embedding": False})
    load_agent(path)  # as written, it loads
    ck = torch.load(path, weights_only=True)
    part = next(p for p, s in ck["agent"].items() if any(v.is_floating_point() and v.numel() > 100 for v in s.values()))
    name = next(k for k, v in ck["agent"][part].items() if v.is_floating_point() and v.numel() > 100)
    bits = ck["agent"][part][name].view(-1).view(torch.int32)
    bits[:: max(bits.numel() // 50, 1)] ^= 1 << 24  # one exponent bit of every 50th weight: still finite, silently wrong
    assert torch.isfinite(ck["agent"][part][name]).all()
    torch.save(ck, path)
    with pytest.raises(InputError) as e:
        load_agent(path)
    msg = str(e.value)
    assert str(path) in msg and "checksum" in msg and "\n" not in msg


def test_the_checksum_covers_every_tensor_and_not_the_order_of_keys():
    from tinav.agent.checkpoint import tensor_checksum

    a = {"x": torch.arange(4.0), "y": {"z": torch.ones(2, 2)}}
    assert tensor_checksum(a) == tensor_checksum({"y": {"z": torch.ones(2, 2)}, "x": torch.arange(4.0)})
    assert tensor_checksum(a) != tensor_checksum({**a, "x": torch.tensor([0.0, 1.0, 2.0, 3.0000002])})
    assert tensor_checksum(a) != tensor_checksum({**a, "x": torch.arange(4.0).reshape(2, 2)})  # shape counts
    assert tensor_checksum(a) != tensor_checksum({**a, "x": torch.arange(4.0).double()})  # dtype counts
    assert tensor_checksum(a, None) != tensor_checksum(a, {"s": torch.zeros(1)})


WRITE_UNDER_A_SIZE_LIMIT = """
import sys, torch
from pathlib import Path
from tinav.agent.agents import AgentConfig
from tinav.agent.checkpoint import save_checkpoint
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.registry import model_spec
from tinav.cli import boundary
from tinav.io import atomic_write
agent = model_spec("cma").build(AgentConfig(model="cma", label_embedding=False), WaypointPredictor())
with boundary():
    if sys.argv[1] == "checkpoint":
        save_checkpoint(Path(sys.argv[2]), agent, torch.optim.Adam(agent.params), 1, 0.0, {"model": "cma"})
    else:
        atomic_write(Path(sys.argv[2]), "x" * 200_000)
"""


@pytest.mark.parametrize("what", ["checkpoint", "text"])
def test_a_failed_write_is_one_line_naming_the_file_and_the_earlier_file_stays(tmp_path, what):
    # A real fault: the process may write at most 64 KB per file (RLIMIT_FSIZE; Python ignores
    # SIGXFSZ, so the write fails with "File too large", an OSError without a file name, or, inside
    # torch.save, a RuntimeError). The earlier file must stay as it was, with no temporary file left.
    import resource
    import subprocess
    import sys

    path = tmp_path / "out.pt"
    path.write_bytes(b"the earlier file")

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))

    r = subprocess.run(
        [sys.executable, "-c", WRITE_UNDER_A_SIZE_LIMIT, what, str(path)], capture_output=True, text=True, preexec_fn=limit, timeout=300
    )
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"error: {path}: could not be written (") and "earlier file" in lines[0], lines[0]
    if what == "text":  # torch's own wording of a failed write is its stream writer's, not the OS's
        assert "File too large" in lines[0], lines[0]
    assert path.read_bytes() == b"the earlier file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.pt"]
