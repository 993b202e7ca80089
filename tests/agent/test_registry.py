import typing

import pytest
import torch

from tinav.agent.agents import AgentConfig, GraphAgent, GraphPlusAgent, WaypointAgent
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.lowlevel import LowLevelAgent
from tinav.agent.registry import MODELS, ModelName, model_spec
from tinav.agent.wpn_agent import WPNAgent
from tinav.report.results import ERG_PAIRS


def test_the_cli_literal_lists_exactly_the_registered_models():
    assert set(typing.get_args(ModelName)) == set(MODELS)


@pytest.mark.parametrize("name", list(MODELS))
def test_each_spec_builds_its_family(name):
    spec = model_spec(name)
    torch.manual_seed(0)
    agent = spec.build(AgentConfig(model=name, label_embedding=False), WaypointPredictor())
    assert agent.spec is spec
    waypoint = {"waypoint-models": WPNAgent, "graph-cma+": GraphPlusAgent}.get(name, GraphAgent if spec.with_erg else WaypointAgent)
    expected = {"waypoint": waypoint, "low": LowLevelAgent}[spec.level]
    assert type(agent) is expected
    assert hasattr(agent, "erg") == spec.with_erg
    assert spec.env_id == ("tinav/VLNCE-Waypoint-v0" if spec.level == "waypoint" else "tinav/VLNCE-v0")
    assert spec.step_cap == (20 if spec.level == "waypoint" else 500)
    assert set(spec.presets) == {"quick", "demo", "default"}
    # The weights round-trip through the agent's state dict.
    again = spec.build(AgentConfig(model=name, label_embedding=False), WaypointPredictor())
    again.load_state_dict(agent.state_dict())
    for part, state in agent.state_dict().items():
        for k, v in state.items():
            assert torch.equal(v, again.state_dict()[part][k]), (part, k)


def test_the_erg_pairs_come_from_the_registry():
    assert ERG_PAIRS == (("cma", "cma+erg"), ("law", "law+erg"), ("bg-cma", "graph-cma"))
    assert model_spec("law").along_path and model_spec("law+erg").along_path and not model_spec("cma").along_path


def test_an_unknown_model_is_one_line():
    with pytest.raises(SystemExit, match=r"model 'seq2seq': unknown \(known: cma, law"):
        model_spec("seq2seq")


def test_agent_config_keeps_only_its_fields():
    cfg = AgentConfig.from_dict({"model": "cma", "seed": 3, "lr": 1.0, "out": "x"})
    assert cfg.model == "cma" and cfg.seed == 3 and not hasattr(cfg, "lr")


def test_the_quick_selection_cuts_a_low_level_episode_at_its_step_cap(tiny_dataset):
    import numpy as np

    from tinav.actions import TURN_LEFT
    from tinav.train import TrainConfig

    for loop in ("store", "online"):
        assert TrainConfig(data=tiny_dataset, out=tiny_dataset / "x", model="cma", preset="quick", loop=loop).sizes.eval_max_steps == 100
    assert TrainConfig(data=tiny_dataset, out=tiny_dataset / "x", model="cma", preset="default").sizes.eval_max_steps is None
    env = model_spec("cma").make_env(tiny_dataset, "val_unseen", 1, 16, max_steps=7)
    env.reset(seed=0)
    for step in range(1, 8):  # an agent that only turns is truncated at the cap, not before
        _, _, term, trunc, _ = env.step(np.array([TURN_LEFT]))
        assert not term[0] and bool(trunc[0]) == (step == 7), step
    with pytest.raises(ValueError, match="max_steps: bg-cma"):
        model_spec("bg-cma").make_env(tiny_dataset, "val_unseen", 1, 16, max_steps=7)


def test_eval_and_demo_build_a_trained_agent_s_env_through_its_model_spec(tiny_dataset, tmp_path, monkeypatch):
    from tinav.agent.registry import ModelSpec
    from tinav.demo import DemoConfig, render_demo
    from tinav.eval import EvalConfig, evaluate

    built = []
    real = ModelSpec.make_env

    def counted(self, *args, **kwargs):
        built.append(self.name)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ModelSpec, "make_env", counted)
    evaluate(EvalConfig(data=tiny_dataset, out=tmp_path / "e.json", agent="bg-cma-r2r", episodes=2), progress=False)
    render_demo(DemoConfig(data=tiny_dataset, out=tmp_path / "d.mp4", agent="graph-cma-r2r", max_frames=3), progress=False)
    assert built == ["bg-cma", "graph-cma"]
