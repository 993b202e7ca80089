"""The multi-floor dataset: tiny-mf generated end to end, its trajectories, the stairs in the words, its checks and stats."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tinav.data.episodes import DatasetFormatError, SceneStore, check_episodes, read_split
from tinav.data.floors import FloorTrajectoryMaker, room_on
from tinav.data.generate import PRESETS, generate_dataset
from tinav.data.instructions import (
    FORBIDDEN_OBJECT_WORDS,
    STAIR_WORDS,
    Event,
    Landmark,
    Route,
    generate_instructions,
    object_words_ok,
)
from tinav.data.trajectories import MULTIFLOOR_OPTIONS
from tinav.nav.floors import building_field, locate
from tinav.scene import generate_building


@pytest.fixture(scope="module")
def tinymf(tmp_path_factory):
    out = tmp_path_factory.mktemp("tinymf") / "data"
    generate_dataset(out, "tiny-mf", workers=1, progress=False)
    return out


def test_tiny_mf_generates_loads_and_replays(tinymf):
    from tinav.eval import EvalConfig, evaluate

    episodes, _ = read_split(tinymf, "val_unseen")
    assert len(episodes) == 3 * PRESETS["tiny-mf"].trajectories["val_unseen"]
    store = SceneStore(tinymf / "scenes")
    assert all(store.get(e.scene_id).multifloor for e in episodes)
    check_episodes(episodes, store, "val_unseen")
    result = evaluate(EvalConfig(data=tinymf, out=tinymf / "replay.json", agent="replay", split="val_unseen", num_envs=2), progress=False)
    assert result["metrics"]["SR"] == 1.0 and result["metrics"]["nDTW"] > 0.99


def test_a_start_off_every_floor_is_refused(tinymf):
    episodes, _ = read_split(tinymf, "val_unseen")
    store = SceneStore(tinymf / "scenes")
    bad = dataclasses.replace(episodes[0], start_position=episodes[0].start_position + np.array([0.0, 0.7, 0.0]))
    with pytest.raises(DatasetFormatError, match="start_position.*not on a floor"):
        check_episodes([bad], store, "val_unseen")


@pytest.fixture(scope="module")
def trajectories():
    import tinav.data.floors as floors

    scene = generate_building(3, **{k: v for k, v in MULTIFLOOR_OPTIONS.items() if k != "multifloor"})
    maker = FloorTrajectoryMaker(scene)
    rng = np.random.default_rng(0)
    old, floors.FLOOR_CHANGE = floors.FLOOR_CHANGE, 0.5  # more floor changes, for the test
    try:
        out = [t for t in (maker.make(rng) for _ in range(40)) if t is not None]
    finally:
        floors.FLOOR_CHANGE = old
    return scene, out


def test_trajectories_change_floor_by_the_stairs_and_say_so(trajectories):
    scene, trajs = trajectories
    change = [t for t in trajs if abs(t.goal[1] - t.start[1]) > 1.0]
    same = [t for t in trajs if abs(t.goal[1] - t.start[1]) <= 1.0]
    assert len(change) >= 3 and len(same) >= 3
    for t in trajs:
        assert abs(building_field(scene, t.goal).distance(t.locations[-1])) < 0.5  # the expert ends at the goal
        assert t.actions[-1] == 0 and len(t.locations) == len(t.actions)
        assert locate(scene, t.start)[0] == "floor" and locate(scene, t.goal)[0] == "floor"
        assert room_on(scene, t.goal) >= 0
    for t in change:
        assert any(locate(scene, p)[0] == "stairs" for p in t.locations)  # it walked the stairs
        words = {w.strip(".,").lower() for text in t.instructions for w in text.split()}
        assert words & {"stairs", "upstairs", "downstairs", "steps"}
    for t in same:
        words = {w.strip(".,").lower() for text in t.instructions for w in text.split()}
        assert not words & STAIR_WORDS - {"second", "third", "top", "bottom", "ground", "upper", "below", "level", "flight"}


def test_stairs_event_grammar():
    stop = Landmark("bed", None, None, "ahead", 5)
    up = Route(
        "hallway", None, (Event("stairs", direction="up", floor=1, top=True, landing="right"), Event("stop", room="bedroom", landmark=stop))
    )
    texts = generate_instructions(up, np.random.default_rng(1), 8)
    assert all(object_words_ok(t, up) for t in texts)
    joined = " ".join(texts).lower()
    assert "up" in joined and ("stairs" in joined or "steps" in joined or "upstairs" in joined)
    assert "landing" in joined and "second floor" in joined or "top floor" in joined or "next floor" in joined
    flat = Route("hallway", None, (Event("stop", room="bedroom", landmark=stop),))
    assert not object_words_ok("Go up the stairs and stop by the bed.", flat)  # stair words need a stairs route
    assert {"stairs", "landing", "floor"} <= FORBIDDEN_OBJECT_WORDS & STAIR_WORDS
    with pytest.raises(ValueError, match="stairs"):
        generate_instructions(Route("hallway", None, (Event("stairs", direction="sideways"), Event("stop"))), np.random.default_rng(0))


def test_stats_report_the_floor_change_share(tinymf):
    from tinav.data.stats import split_stats

    row = split_stats(tinymf, "val_unseen", check_visibility=False, blind_starts=2)
    assert 0.0 <= row["floor_change_share"] <= 1.0
    assert 0.0 < row["chance_success_mean"] < 1.0 and row["reachable_area_mean"] > 50.0
    assert 0.0 < row["blind_bound"] <= 1.0 and row["blind_bound_starts"] == 2
    json.dumps(row)
