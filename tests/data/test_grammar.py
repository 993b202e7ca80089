"""The generated instructions against their paths: turn words and the twin ordinals (issue 43, bugs 1 and 2).

The ``grammar`` preset is small enough for the default run and reaches every branch of the instruction grammar.
"""

import re

import numpy as np
import pytest

from tinav.actions import TURN_LEFT, TURN_RIGHT
from tinav.data import read_split
from tinav.data.generate import generate_dataset
from tinav.data.sample import twin_doors_passed
from tinav.data.trajectories import goal_room_phrase
from tinav.scene import Scene

SPLITS_WITH_PATHS = ("train", "val_seen", "val_unseen", "val_select")
# Written out here, not read from the generator: the ordinal that names the goal room after n look-alikes.
ORDINAL_AFTER = {1: "second", 2: "third", 3: "fourth"}


@pytest.fixture(scope="module")
def grammar_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("grammar")
    generate_dataset(out, "grammar", seed=0, workers=1, progress=False)
    return out


def _episodes(data):
    return [e for split in SPLITS_WITH_PATHS for e in read_split(data, split)[0]]


@pytest.mark.parametrize(("twins", "phrase"), [(0, None), (1, "second bedroom"), (2, "third bedroom"), (5, "sixth bedroom"), (6, None)])
def test_the_goal_room_is_named_by_the_twins_passed_before_it(twins, phrase):
    assert goal_room_phrase("bedroom", twins) == phrase


def test_the_grammar_preset_reaches_every_branch_of_the_grammar(grammar_dataset):
    text = " ".join(e.instruction_text.lower() for e in _episodes(grammar_dataset))
    slight = r"\b(?:slight|slightly|slightly to the|a little to the|veer|bear) {}\b"
    branches = {
        "second": r"\bsecond\b",
        "third": r"\bthird\b",
        "left": r"\b(?:turn|make a|take a|hang a|go|to your|to the|face) left\b",
        "right": r"\b(?:turn|make a|take a|hang a|go|to your|to the|face) right\b",
        "slight left": slight.format("left"),
        "slight right": slight.format("right"),
        "around": r"\b(?:around|u-turn)\b",
    }
    missing = [name for name, pattern in branches.items() if not re.search(pattern, text)]
    assert not missing, missing


def test_an_instruction_names_the_goal_room_by_the_twins_its_path_passes(grammar_dataset):
    seen = {1: 0, 2: 0}
    for e in _episodes(grammar_dataset):
        scene = Scene.load(grammar_dataset / "scenes" / f"{e.scene_id}.scene.json.gz")
        twins = twin_doors_passed(scene, e.reference_path)
        if not twins:
            continue
        goal = e.reference_path[-1]
        kind = scene.rooms[scene.room_at(goal[0], goal[2])].type
        assert f"{ORDINAL_AFTER[len(twins)]} {kind}" in e.instruction_text.lower(), (e.episode_id, twins, e.instruction_text)
        seen[min(len(twins), 2)] += 1
    assert seen[1] >= 1 and seen[2] >= 1, seen  # one twin and two twins both reached


@pytest.mark.parametrize("which", ["tiny", "grammar"])
def test_an_instruction_s_first_turn_word_is_the_expert_s_first_turn(which, tiny_dataset, grammar_dataset):
    # An expert that opens with 5 to 8 turns of 15 degrees (75 to 120 degrees) faces a full left or right turn,
    # which the instruction names first: its first "left" or "right" must be the expert's side.
    data = tiny_dataset if which == "tiny" else grammar_dataset
    checked = 0
    for e in _episodes(data):
        actions = np.asarray(e.gt_actions)
        if actions[0] not in (TURN_LEFT, TURN_RIGHT):
            continue
        opening = int(np.argmax(actions != actions[0])) if (actions != actions[0]).any() else len(actions)
        if not 5 <= opening <= 8:
            continue
        side = "left" if actions[0] == TURN_LEFT else "right"
        words = re.findall(r"\b(left|right)\b", e.instruction_text.lower())
        assert words and words[0] == side, (e.episode_id, side, e.instruction_text)
        checked += 1
    assert checked >= 5, checked
