from pathlib import Path

import numpy as np
import pytest

from tinav.data import SceneStore
from tinav.data.generate import generate_dataset
from tinav.data.sample import random_episode
from tinav.scene import generate_scene


@pytest.fixture(scope="session")
def houses():
    return [generate_scene(s) for s in range(3)]


@pytest.fixture(scope="session")
def store(houses):
    s = SceneStore()
    for h in houses:
        s.add(h)
    return s


@pytest.fixture(scope="session")
def episodes(houses):
    rng = np.random.default_rng(0)
    return [random_episode(houses[k % len(houses)], rng, k) for k in range(9)]


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """The ``tiny`` preset (seed 0), generated once per session; tests read it and never write into it."""
    out = tmp_path_factory.mktemp("tiny")
    generate_dataset(out, "tiny", seed=0, workers=1, progress=False)
    return out


@pytest.fixture(scope="session")
def predictor(tiny_dataset, tmp_path_factory):
    """One quick waypoint predictor shared by the tests (pretraining itself is tested by the bg-cma smoke run)."""
    from tinav.agent.pretrain import PretrainConfig, pretrain

    out = tmp_path_factory.mktemp("predictor")
    pretrain(PretrainConfig(data=tiny_dataset, out=out, poses_per_house=4, eval_poses_per_house=2, epochs=1), progress=False)
    return out / "waypoint_predictor.pt"


@pytest.fixture(scope="session")
def rgb(tiny_dataset, tmp_path_factory):
    """One quick pretrained RGB encoder shared by the tests (the bg-cma smoke run pretrains its own)."""
    from tinav.agent.pretrain_rgb import RGBPretrainConfig, pretrain_rgb

    out = tmp_path_factory.mktemp("rgb")
    pretrain_rgb(RGBPretrainConfig(data=tiny_dataset, out=out, poses_per_house=4, eval_poses_per_house=2, epochs=1), progress=False)
    return out / "rgb_encoder.pt"
