"""Benchmark v2: the format version, the blind bound on a hand-built house, look-alike rooms in the text."""

import gzip
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tinav.data import DATASET_MARKER, FORMAT_VERSION, DatasetFormatError, Vocabulary, load_split, save_split
from tinav.data.instructions import Event, Route, generate_instructions, object_words_ok
from tinav.data.sample import GEODESIC_MEDIAN, GEODESIC_SIGMA, random_episode
from tinav.data.stats import blind_bound_at
from tinav.scene import Scene, generate_scene
from tinav.scene.scene import Room


def _corridor(length: float = 20.0, width: float = 1.2, room: float = 4.0) -> Scene:
    """A straight corridor cut into rooms of ``room`` metres, with nothing in it."""
    grey = (128, 128, 128)
    rooms = [Room(k, "hallway", (k * room, 0.0, (k + 1) * room, width), grey, grey, 0.5, grey, grey) for k in range(int(length / room))]
    return Scene(0, length, width, 2.8, rooms, [], [], [], [])


def _lognormal_cdf(x: float) -> float:
    return 0.5 * (1 + math.erf((math.log(x) - math.log(GEODESIC_MEDIAN)) / (GEODESIC_SIGMA * math.sqrt(2))))


def test_blind_bound_in_a_corridor_is_the_best_6_m_window_of_the_distance_distribution():
    # From one end of a straight corridor, a goal at geodesic distance D lies at x = D; a stop
    # point at x succeeds for the goals within 3 m of it, so the bound is the largest mass that a
    # window of width 6 m holds: max over c of F(c + 3) - F(c - 3), F the log-normal CDF.
    scene = _corridor()
    start = np.array([0.3, 0.0, 0.6])
    bound = blind_bound_at(scene, start, np.random.default_rng(0), goals=400)
    expected = max(_lognormal_cdf(c + 3) - _lognormal_cdf(max(c - 3, 1e-6)) for c in np.linspace(4, 16, 241))
    assert abs(bound - expected) < 0.05, (bound, expected)
    assert 0.6 < expected < 0.8  # a corridor is the worst case: the goal is nearly guessable


def test_blind_bound_falls_in_a_building():
    scene = generate_scene(0, min_rooms=14, max_rooms=14, room_area=(16.0, 26.0))
    rng = np.random.default_rng(1)
    corridor = blind_bound_at(_corridor(), np.array([0.3, 0.0, 0.6]), rng, goals=100)
    building = np.mean([blind_bound_at(scene, scene.sample_navigable(rng), rng, goals=60) for _ in range(3)])
    assert building < corridor - 0.2, (building, corridor)


def test_a_v1_split_is_refused_with_one_line(tmp_path):
    scene = generate_scene(3)
    rng = np.random.default_rng(0)
    episodes = [random_episode(scene, rng, k + 1) for k in range(3)]
    vocab = Vocabulary.build([e.instruction_text for e in episodes])
    path = tmp_path / "data" / "val_unseen" / "val_unseen.json.gz"
    path.parent.mkdir(parents=True)
    save_split(path, episodes, vocab, with_gt=False)
    assert load_split(path)[0][0].episode_id == 1
    with gzip.open(path, "rt") as f:
        data = json.load(f)
    assert data["format_version"] == FORMAT_VERSION == 2
    del data["format_version"]  # as benchmark v1 wrote it
    with gzip.open(path, "wt") as f:
        json.dump(data, f)
    with pytest.raises(DatasetFormatError) as err:
        load_split(path)
    msg = str(err.value)
    assert str(path) in msg and "format_version" in msg and "version 1" in msg and "expected 2" in msg and "\n" not in msg
    assert len(load_split(path, version=None)[0]) == 3  # readable on purpose
    # A whole v1 dataset folder: its marker says version 1, and the CLI refuses it in one line.
    (tmp_path / "data" / DATASET_MARKER).write_text(json.dumps({"complete": True, "version": 1}))
    cmd = [sys.executable, "-m", "tinav.data", "stats", str(tmp_path / "data"), "--no-visibility"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "version 1" in r.stderr and "reads 2" in r.stderr, r.stderr
    (tmp_path / "data" / DATASET_MARKER).write_text(json.dumps({"complete": True, "version": 2}))  # a v2 marker over a v1 file
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "expected 2" in r.stderr, r.stderr


@pytest.mark.parametrize("seed", range(5))
def test_the_goal_room_twin_is_resolved_in_every_instruction(seed):
    # Where a look-alike room is passed on the way, the generator names the goal room by its
    # order ("the second bedroom"); every instruction of the route must carry that phrase.
    route = Route(
        "kitchen",
        None,
        (
            Event("exit", room="kitchen"),
            Event("enter", room="hallway"),
            Event("turn", direction="left"),
            Event("enter", room="second bedroom"),
            Event("stop", room="second bedroom"),
        ),
    )
    texts = generate_instructions(route, np.random.default_rng(seed), 3)
    for text in texts:
        assert "second bedroom" in text.lower(), text
        assert object_words_ok(text, route), text


@pytest.mark.slow
def test_generated_v2_instructions_name_the_goal_room_by_its_order():
    from tinav.data.sample import ORDINALS, twin_doors_passed
    from tinav.data.trajectories import BUILDING_OPTIONS, house_trajectories

    checked = 0
    for house in (1500, 1501, 1502):
        scene = generate_scene(house, **BUILDING_OPTIONS)
        for t in house_trajectories((house, 12, 0, BUILDING_OPTIONS)):
            twins = twin_doors_passed(scene, t.nodes)
            if not twins:
                continue
            kind = scene.rooms[scene.room_at(t.goal[0], t.goal[2])].type
            phrase = f"{ORDINALS[len(twins) + 1]} {kind}"
            assert all(phrase in text.lower() for text in t.instructions), (phrase, t.instructions)
            checked += 1
    assert checked >= 1


def test_the_generator_s_starts_leave_a_blind_agent_less_than_random_starts():
    # The start picker keeps starts whose goals no one stopping point covers well (estimated on a
    # coarse grid); measured again on the 5 cm grid with independent draws, their bound must be
    # lower than that of starts drawn uniformly in the same building, and near the picker's bar.
    from tinav.data.trajectories import BUILDING_OPTIONS, MAX_START_SHARE, generated_starts

    scene = generate_scene(1, **BUILDING_OPTIONS)
    rng = np.random.default_rng(5)
    picked = generated_starts(scene, rng, 4)
    assert len(picked) == 4
    uniform = [scene.sample_navigable(rng) for _ in range(8)]
    b_picked = np.mean([blind_bound_at(scene, s, rng, goals=150) for s in picked])
    b_uniform = np.mean([blind_bound_at(scene, s, rng, goals=150) for s in uniform])
    assert b_picked < b_uniform - 0.03, (b_picked, b_uniform)  # 0.175 vs 0.24 when written
    assert b_picked < MAX_START_SHARE + 0.06, b_picked


def test_blind_share_is_none_where_no_goal_can_be_drawn():
    from tinav.data.sample import GoalSampler, blind_share
    from tinav.nav import distance_field

    scene = _corridor(length=4.0)  # one 4 m room: nothing lies 4-20 m away
    sampler = GoalSampler(distance_field(scene, np.array([0.3, 0.0, 0.6])))
    assert blind_share(scene, sampler, np.random.default_rng(0), 10) is None
    assert blind_bound_at(scene, np.array([0.3, 0.0, 0.6]), np.random.default_rng(0), goals=10) == 0.0
