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
