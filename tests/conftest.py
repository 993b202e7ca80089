import numpy as np
import pytest

from tinav.data import SceneStore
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
