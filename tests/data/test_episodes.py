import copy
import gzip
import json
import math

import numpy as np
import pytest

from tinav.data import DatasetFormatError, Vocabulary, heading_to_quaternion, load_split, quaternion_to_heading, save_split, tokenize


def test_tokenize_like_vlnce():
    assert tokenize("Exit the bedroom, and turn LEFT.") == ["exit", "the", "bedroom", "and", "turn", "left", "."]
    assert tokenize("walk-in closet?") == ["walk-in", "closet"]


def test_vocabulary_pad_unk_and_padding():
    v = Vocabulary.build(["go to the bed", "stop by the sink"])
    assert v.words[:2] == ["<pad>", "<unk>"]
    ids = v.encode("go to the sofa", length=8)
    assert len(ids) == 8 and ids[3] == 1 and ids[4:] == [0, 0, 0, 0]
    assert ids[0] == v.index["go"]


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5, math.pi - 1e-6])
def test_quaternion_round_trip(heading):
    assert quaternion_to_heading(heading_to_quaternion(heading)) == pytest.approx(heading, abs=1e-9)


# Habitat-lab's convention: [x, y, z, w], a rotation by theta about +y is [0, sin(theta/2), 0, cos(theta/2)],
# heading 0 looks along -z and a positive heading turns left (seen from above, -z turns toward -x).
C45, S45 = math.cos(math.pi / 4), math.sin(math.pi / 4)
KNOWN = [
    (0.0, [0.0, 0.0, 0.0, 1.0]),
    (math.pi / 2, [0.0, S45, 0.0, C45]),
    (-math.pi / 2, [0.0, -S45, 0.0, C45]),
    (math.pi, [0.0, 1.0, 0.0, 0.0]),
    (math.pi / 3, [0.0, 0.5, 0.0, math.sqrt(3) / 2]),
]


@pytest.mark.parametrize("heading,quaternion", KNOWN)
def test_known_headings_give_known_quaternions(heading, quaternion):
    np.testing.assert_allclose(heading_to_quaternion(heading), quaternion, atol=1e-12)
    assert quaternion_to_heading(quaternion) == pytest.approx(heading, abs=1e-12)
    # q and -q are the same rotation (habitat files hold either sign).
    assert quaternion_to_heading([-v for v in quaternion]) == pytest.approx(heading, abs=1e-12)


def _rotate(q, v) -> np.ndarray:
    """v rotated by the unit quaternion q = [x, y, z, w]: v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)."""
    u, w = np.asarray(q[:3], dtype=float), float(q[3])
    t = 2.0 * np.cross(u, v)
    return np.asarray(v, dtype=float) + w * t + np.cross(u, t)


@pytest.mark.parametrize("heading", [0.0, 0.3, math.pi / 2, 2.0, -1.0, -math.pi / 2])
def test_quaternion_turns_the_camera_forward_axis_as_the_heading_says(heading):
    """The quaternion rotates the camera's forward axis -z to (-sin h, 0, -cos h), the mover's forward direction."""
    forward = _rotate(heading_to_quaternion(heading), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(forward, [-math.sin(heading), 0.0, -math.cos(heading)], atol=1e-12)
    if heading == math.pi / 2:  # a left turn from -z faces -x
        np.testing.assert_allclose(forward, [-1.0, 0.0, 0.0], atol=1e-12)


def test_split_round_trip(tmp_path, episodes):
    episodes = copy.deepcopy(episodes)
    vocab = Vocabulary.build([e.instruction_text for e in episodes])
    for e in episodes:
        e.gt_locations = np.stack([e.start_position, e.goal_position])
        e.gt_actions = [1, 0]
    path = tmp_path / "val_seen" / "val_seen.json.gz"
    save_split(path, episodes, vocab)
    loaded, vocab2 = load_split(path)
    assert vocab2.words == vocab.words
    assert [e.episode_id for e in loaded] == [e.episode_id for e in episodes]
    for a, b in zip(loaded, episodes):
        np.testing.assert_allclose(a.start_position, b.start_position)
        np.testing.assert_allclose(a.reference_path, b.reference_path)
        np.testing.assert_allclose(a.gt_locations, b.gt_locations)
        assert a.start_heading == pytest.approx(b.start_heading)
        assert a.gt_actions == [1, 0]
    save_split(tmp_path / "again.json.gz", loaded, vocab2)
    again, _ = load_split(tmp_path / "again.json.gz")
    assert [e.to_dict() for e in again] == [e.to_dict() for e in loaded]
    assert not list(path.parent.glob(".*tmp"))


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda e: e.update(start_position=[1, 2]), "start_position"),
        (lambda e: e.update(start_rotation=[0, 0, 0, 2]), "start_rotation"),
        (lambda e: e["goals"][0].update(position="here"), "goals[0].position"),
        (lambda e: e.pop("scene_id"), "scene_id"),
        (lambda e: e["instruction"].update(instruction_tokens=[1, 99999]), "instruction.instruction_tokens"),
        (lambda e: e.update(reference_path=[[0, 0, 0]]), "reference_path"),
        # Issue 43: a scored split's episode without goals was scored 0 on every metric; an empty
        # instruction crashed or ran depending on its batch. Both are refused at load.
        (lambda e: e.pop("goals"), "goals"),
        (lambda e: e["instruction"].update(instruction_text=""), "instruction.instruction_text"),
        (lambda e: e["instruction"].update(instruction_text=" \t\n"), "instruction.instruction_text"),
    ],
)
def test_malformed_episode_names_file_episode_and_field(tmp_path, episodes, mutate, field):
    vocab = Vocabulary.build([e.instruction_text for e in episodes])
    path = tmp_path / "train.json.gz"
    save_split(path, episodes, vocab, with_gt=False)
    with gzip.open(path, "rt") as f:
        data = json.load(f)
    mutate(data["episodes"][2])
    with gzip.open(path, "wt") as f:
        json.dump(data, f)
    with pytest.raises(DatasetFormatError) as err:
        load_split(path)
    msg = str(err.value)
    assert str(path) in msg and f"episode {episodes[2].episode_id}" in msg and field in msg, msg
    assert "\n" not in msg


def test_not_a_dataset_file(tmp_path):
    p = tmp_path / "x.json.gz"
    p.write_text("nope")
    with pytest.raises(DatasetFormatError, match="x.json.gz"):
        load_split(p)


def test_saving_without_gt_removes_a_stale_gt_file_and_names_must_end_json_gz(tmp_path, episodes):
    eps = copy.deepcopy(episodes)
    vocab = Vocabulary.build([e.instruction_text for e in eps])
    for e in eps:
        e.gt_locations, e.gt_actions = np.stack([e.start_position, e.goal_position]), [1, 0]
    path = tmp_path / "s" / "s.json.gz"
    save_split(path, eps, vocab)
    assert (tmp_path / "s" / "s_gt.json.gz").exists()
    save_split(path, eps, vocab, with_gt=False)
    assert not (tmp_path / "s" / "s_gt.json.gz").exists()
    assert load_split(path)[0][0].gt_locations is None
    with pytest.raises(ValueError, match="json.gz"):
        save_split(tmp_path / "s.json", eps, vocab)


def test_a_split_without_any_goals_or_ground_truth_loads_as_a_test_split(tmp_path, episodes):
    # The rule behind the goals check: only a split with ground truth is scored. A test split (no
    # goals anywhere, no _gt file) loads; the same split with a _gt file must have every goal.
    eps = copy.deepcopy(episodes)
    vocab = Vocabulary.build([e.instruction_text for e in eps])
    for e in eps:
        e.goal_position = None
    path = tmp_path / "test" / "test.json.gz"
    save_split(path, eps, vocab, with_gt=False)
    assert all(e.goal_position is None for e in load_split(path)[0])
    for e in eps:
        e.gt_locations, e.gt_actions = np.stack([e.start_position, e.start_position]), [0]
    save_split(path, eps, vocab, with_gt=True)
    with pytest.raises(DatasetFormatError, match=f"episode {eps[0].episode_id}: field 'goals'"):
        load_split(path)
