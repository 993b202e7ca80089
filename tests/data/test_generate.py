import gzip
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tinav.data import DATASET_MARKER, DATASET_VERSION, DatasetFormatError, load_split, read_split, save_split
from tinav.data.generate import PRESETS, SPLITS, generate_dataset, house_seeds
from tinav.data.instructions import FORBIDDEN_OBJECT_WORDS
from tinav.data.stats import split_stats
from tinav.data.trajectories import HOUSE_OPTIONS
from tinav.errors import InputError
from tinav.scene.categories import CATEGORY_NAMES


def test_layout_and_counts(tiny_dataset):
    out = tiny_dataset
    for split in SPLITS:
        assert (out / split / f"{split}.json.gz").exists()
        assert len(load_split(out / split / f"{split}.json.gz")[0]) == 3 * PRESETS["tiny"].trajectories[split]
    assert (out / "val_unseen" / "val_unseen_gt.json.gz").exists()
    assert not (out / "test" / "test_gt.json.gz").exists()
    assert len(list((out / "scenes").glob("*.scene.json.gz"))) == 5  # 2 train, 1 val_unseen, 1 val_select, 1 test


def test_three_instructions_per_trajectory_all_different(tiny_dataset):
    out = tiny_dataset
    eps, _ = load_split(out / "train" / "train.json.gz")
    by_traj = {}
    for e in eps:
        by_traj.setdefault(e.trajectory_id, []).append(e)
    for group in by_traj.values():
        assert len(group) == 3
        assert len({e.instruction_text for e in group}) == 3
        assert len({tuple(e.start_position) for e in group}) == 1


def test_houses_of_unseen_and_test_are_disjoint_from_train(tiny_dataset):
    out = tiny_dataset
    scenes = {s: {e.scene_id for e in load_split(out / s / f"{s}.json.gz")[0]} for s in SPLITS}
    assert scenes["val_seen"] <= scenes["train"]
    assert not scenes["val_unseen"] & scenes["train"]
    assert not scenes["test"] & (scenes["train"] | scenes["val_unseen"])
    assert not scenes["val_select"] & (scenes["train"] | scenes["val_unseen"] | scenes["test"])
    seeds = house_seeds(PRESETS["r2r"], 0)
    assert not set(seeds["val_unseen"]) & set(seeds["train"]) and not set(seeds["test"]) & set(seeds["train"])
    others = set(seeds["train"]) | set(seeds["val_unseen"]) | set(seeds["test"])
    assert len(seeds["val_select"]) == 8 and not set(seeds["val_select"]) & others
    assert 3 * PRESETS["r2r"].trajectories["val_select"] >= 500


def test_test_split_hides_goals_paths_and_info(tiny_dataset):
    out = tiny_dataset
    with gzip.open(out / "test" / "test.json.gz", "rt") as f:
        raw = json.load(f)
    for e in raw["episodes"]:
        assert "goals" not in e and "reference_path" not in e and "info" not in e and "tinav" not in e


def test_round_trip(tiny_dataset, tmp_path):
    out = tiny_dataset
    eps, vocab = load_split(out / "val_seen" / "val_seen.json.gz")
    save_split(tmp_path / "x" / "x.json.gz", eps, vocab)
    again, vocab2 = load_split(tmp_path / "x" / "x.json.gz")
    assert vocab2.words == vocab.words
    assert [e.to_dict() for e in again] == [e.to_dict() for e in eps]
    for a, b in zip(again, eps):
        np.testing.assert_array_equal(a.gt_locations, b.gt_locations)
        assert a.gt_actions == b.gt_actions


def test_paths_are_room_to_room_and_r2r_shaped(tiny_dataset):
    out = tiny_dataset
    from tinav.scene import Scene

    for split in ("train", "val_unseen"):
        for e in load_split(out / split / f"{split}.json.gz")[0]:
            assert 4 <= len(e.reference_path) <= 7
            assert 5.0 <= e.geodesic_distance <= 20.0
            rooms = e.extra["tinav"]["rooms"]
            assert 2 <= len(set(rooms)) <= 5
            scene = Scene.load(out / "scenes" / f"{e.scene_id}.scene.json.gz")
            first, last = scene.room_at(*e.start_position[[0, 2]]), scene.room_at(*e.goal_position[[0, 2]])
            assert first != last  # it really goes from one room to another
            assert e.gt_actions[-1] == 0 and len(e.gt_locations) == len(e.gt_actions)


def test_instruction_words_are_category_words(tiny_dataset):
    out = tiny_dataset
    eps, vocab = load_split(out / "train" / "train.json.gz")
    words = set(vocab.words)
    assert not words & FORBIDDEN_OBJECT_WORDS
    for e in eps:
        for m in e.extra["tinav"]["landmarks"]:
            assert m["category"] in CATEGORY_NAMES
            assert m["category"] in e.instruction_text.lower()


def test_landmarks_are_visible_and_stop_landmark_seen_from_goal(tiny_dataset):
    out = tiny_dataset
    row = split_stats(out, "val_unseen")
    assert row["share_two_visible_landmarks"] >= 0.95, row
    assert row["share_stop_landmark_visible_from_goal"] >= 0.95, row


def test_expert_replay_succeeds_in_the_env(tiny_dataset):
    out = tiny_dataset
    from tinav.eval import EvalConfig, evaluate
    from tinav.metrics import aggregate

    m = aggregate(evaluate(EvalConfig(data=out, out=Path("-"), agent="replay", split="val_unseen"), progress=False)["episodes"])
    assert m["success"] >= 0.98 and m["spl"] >= 0.90, m
    assert m["ndtw"] > 0.99  # replaying the ground truth follows it exactly


def _assert_same_files(a: Path, b: Path) -> None:
    for split in SPLITS:
        fa = gzip.decompress((a / split / f"{split}.json.gz").read_bytes())
        fb = gzip.decompress((b / split / f"{split}.json.gz").read_bytes())
        assert fa == fb, split


def test_same_seed_same_dataset_replacing_a_folder_as_a_whole(tiny_dataset, tmp_path):
    # Regenerating over a folder with a truncated house, a split of another seed and a stray
    # file gives exactly the fresh dataset: nothing of the old folder survives.
    out = tmp_path / "data"
    (out / "scenes").mkdir(parents=True)
    scene = next((tiny_dataset / "scenes").iterdir())
    (out / "scenes" / scene.name).write_bytes(scene.read_bytes()[:100])
    (out / "stray.txt").write_text("old")
    with pytest.raises(InputError, match="not empty; pass --force"):
        generate_dataset(out, "tiny", seed=0, workers=1, progress=False)
    assert (out / "stray.txt").exists(), "a refused regeneration must leave the folder as it was"
    generate_dataset(out, "tiny", seed=0, workers=1, progress=False, force=True)
    _assert_same_files(tiny_dataset, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in tiny_dataset.iterdir())
    assert (out / "scenes" / scene.name).read_bytes() == scene.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == ["data"], "temporary folders left behind"
    marker = json.loads((out / DATASET_MARKER).read_text())
    assert marker["complete"] is True and marker["preset"] == "tiny" and marker["seed"] == 0 and marker["version"] == DATASET_VERSION
    assert marker["episodes"] == {"train": 12, "val_seen": 6, "val_unseen": 6, "val_select": 6, "test": 6}


def test_an_interrupted_regeneration_leaves_the_old_dataset_as_it_was(tiny_dataset, tmp_path, monkeypatch):
    # Interrupted while writing its splits, over a complete dataset of another seed: before, the
    # folder kept a train split of the new seed beside val splits of the old one, and no marker said so.
    import shutil

    import tinav.data.generate as gen

    out = tmp_path / "data"
    shutil.copytree(tiny_dataset, out)
    saved = []

    def interrupted(path, *args, **kwargs):
        saved.append(path)
        if len(saved) == 2:
            raise KeyboardInterrupt
        return save_split(path, *args, **kwargs)

    monkeypatch.setattr(gen, "save_split", interrupted)
    one_each = gen.Preset(1, 1, 1, {"train": 1, "val_seen": 1, "val_unseen": 1, "test": 1})
    with pytest.raises(KeyboardInterrupt):
        gen.generate_dataset(out, one_each, seed=1, workers=1, progress=False, force=True)
    assert len(saved) == 2
    _assert_same_files(tiny_dataset, out)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == sorted(
        str(p.relative_to(tiny_dataset)) for p in tiny_dataset.rglob("*")
    )
    assert [p.name for p in tmp_path.iterdir()] == ["data"], "an interrupted generation must leave no temporary folder"


def test_a_dataset_generated_through_a_link_goes_to_its_target_and_the_link_stays(tmp_path):
    # Before, the finished folder was renamed over the link itself: the data landed beside the link, not on the
    # disk it pointed to, and the temporary folder was made there too.
    import tinav.data.generate as gen

    (tmp_path / "disk").mkdir()
    (tmp_path / "work").mkdir()
    link = tmp_path / "work" / "data"
    link.symlink_to(tmp_path / "disk" / "data")  # dangling until the generation ends
    one_each = gen.Preset(1, 1, 1, {"train": 1, "val_seen": 1, "val_unseen": 1, "test": 1})
    gen.generate_dataset(link, one_each, seed=0, workers=1, progress=False)
    assert link.is_symlink()
    assert (tmp_path / "disk" / "data" / DATASET_MARKER).is_file()
    assert [p.name for p in (tmp_path / "work").iterdir()] == ["data"]
    assert [p.name for p in (tmp_path / "disk").iterdir()] == ["data"], "temporary folders left behind"
    assert read_split(link, "val_unseen")[0], "the split reads through the link"


def test_a_folder_without_its_marker_is_refused(tiny_dataset, tmp_path):
    import shutil

    import gymnasium as gym

    import tinav.envs  # noqa: F401

    copy = tmp_path / "copy"
    shutil.copytree(tiny_dataset, copy)
    (copy / DATASET_MARKER).unlink()
    with pytest.raises(DatasetFormatError, match=f"{DATASET_MARKER}: missing"):
        read_split(copy, "val_unseen")
    with pytest.raises(DatasetFormatError, match="not a complete tinav dataset"):
        gym.make("tinav/VLNCE-v0", data=copy, split="val_unseen")
    (copy / DATASET_MARKER).write_text(json.dumps({"complete": False, "version": DATASET_VERSION}))
    with pytest.raises(DatasetFormatError, match="not marked complete"):
        read_split(copy, "val_unseen")
    (copy / DATASET_MARKER).write_text(json.dumps({"complete": True, "version": 99}))
    with pytest.raises(DatasetFormatError, match="version 99"):
        read_split(copy, "val_unseen")


@pytest.mark.parametrize(
    "kwargs,field", [({"seed": -5}, "seed: must be an integer >= 0, got -5"), ({"workers": 0}, "workers"), ({"preset": "huge"}, "huge")]
)
def test_bad_generation_options_are_refused_before_any_work(kwargs, field, tmp_path):
    with pytest.raises(InputError, match=field):
        generate_dataset(tmp_path / "data", **{"preset": "tiny", **kwargs})
    assert not (tmp_path / "data").exists()


def test_cli_stats_and_errors(tiny_dataset, tmp_path):
    out = tiny_dataset
    r = subprocess.run([sys.executable, "-m", "tinav.data", "stats", str(out), "--no-visibility"], capture_output=True, text=True)
    assert r.returncode == 0 and "| val_unseen |" in r.stdout, r.stderr
    # --json with --readme: JSON on stdout, the table (and the command that made it) in the named section.
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- data:start -->\nold\n<!-- data:end -->\n<!-- splits:start -->\nold\n<!-- splits:end -->\n")
    cmd = ["stats", str(out), "--no-visibility", "--blind-starts", "0", "--splits", "val_unseen", "--json"]
    r = subprocess.run(
        [sys.executable, "-m", "tinav.data", *cmd, "--readme", str(readme), "--section", "splits"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [row["split"] for row in rows] == ["val_unseen"] and "blind_bound" not in rows[0]
    text = readme.read_text()
    assert "<!-- data:start -->\nold\n" in text and "| val_unseen |" in text.split("<!-- splits:start -->")[1]
    assert "--json" not in text and "--section splits" in text and "--blind-starts 0" in text
    bad = tmp_path / "bad" / "train"
    bad.mkdir(parents=True)
    (bad.parent / DATASET_MARKER).write_text(json.dumps({"complete": True, "version": DATASET_VERSION}))  # complete, but a bad split
    (bad / "train.json.gz").write_bytes(
        gzip.compress(b'{"format_version": 2, "episodes": [{"episode_id": 1}], "instruction_vocab": {"word_list": ["<pad>", "<unk>"]}}')
    )
    r = subprocess.run([sys.executable, "-m", "tinav.data", "stats", str(tmp_path / "bad")], capture_output=True, text=True)
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert "train.json.gz" in last and "episode 1" in last and "trajectory_id" in last and "Traceback" not in r.stderr


def test_env_reads_the_dataset(tiny_dataset):
    import gymnasium as gym

    import tinav.envs  # noqa: F401

    out = tiny_dataset
    env = gym.make("tinav/VLNCE-v0", data=Path(out), split="val_seen", width=16, height=16)
    obs, info = env.reset(seed=0)
    assert obs["instruction"].max() > 1 and info["distance_to_goal"] > 3.0


def test_house_options_stay_within_the_generator_rules():
    assert 3 <= HOUSE_OPTIONS["min_rooms"] <= HOUSE_OPTIONS["max_rooms"] <= 9


def test_parallel_generation_gives_the_same_files(tiny_dataset, tmp_path):
    out = tiny_dataset
    generate_dataset(tmp_path, "tiny", seed=0, workers=2, progress=False)
    _assert_same_files(out, tmp_path)


def test_every_start_and_goal_fits_the_agent_by_the_exact_collider(tiny_dataset):
    # The env refuses a start inside geometry; a thin wall-mounted box once slipped between the
    # navigability grid's cell centres and left 30 r2r starts 6 cm from it.
    from tinav.data import SceneStore
    from tinav.sim import Collider

    root = tiny_dataset
    store, collider = SceneStore(root / "scenes"), Collider()
    for split in ("train", "val_seen", "val_unseen", "test"):
        eps, _ = load_split(root / split / f"{split}.json.gz")
        for e in eps:
            pts = np.array([e.start_position] + ([e.goal_position] if e.goal_position is not None else []))[:, [0, 2]]
            slot = collider.slot(store.get(e.scene_id))
            clearance, _ = collider.query(np.full(len(pts), slot, np.int32), pts)
            assert (clearance >= collider.radius - 1e-4).all(), (split, e.episode_id, clearance)


def test_chance_success_is_the_share_of_reachable_floor_near_the_goal(tiny_dataset):
    from tinav.data import SceneStore
    from tinav.nav import distance_field

    root = tiny_dataset
    row = split_stats(root, "val_unseen", check_visibility=False)
    assert 0.0 < row["chance_success_mean"] < 1.0 and row["reachable_area_mean"] > 1.0
    # By hand, per episode: reachable cells within 3 m of the goal over reachable cells.
    store, shares = SceneStore(root / "scenes"), []
    for e in load_split(root / "val_unseen" / "val_unseen.json.gz")[0]:
        d = distance_field(store.get(e.scene_id), e.goal_position).values
        shares.append((np.isfinite(d) & (d < 3.0)).sum() / np.isfinite(d).sum())
    assert row["chance_success_mean"] == pytest.approx(np.mean(shares))
