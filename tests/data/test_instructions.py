import re

import numpy as np
import pytest

from tinav.data.instructions import (
    FORBIDDEN_OBJECT_WORDS,
    NON_OBJECT_WORDS,
    OBJECT_WORDS_OK,
    Event,
    Landmark,
    Route,
    generate_instructions,
    mentioned_landmarks,
    object_words_ok,
    route_landmarks,
    synthetic_route,
    word_count,
)
from tinav.scene.categories import CATEGORY_NAMES, COLORS, ROOM_TYPES

CATEGORY_WORDS = {w for c in CATEGORY_NAMES for w in c.split()}
ROOM_WORDS = {w for r in ROOM_TYPES for w in r.split()}
SCENE_WORDS = CATEGORY_WORDS | ROOM_WORDS | set(COLORS) | {"large", "small"}


def words(text):
    return re.findall(r"[a-z]+(?:-[a-z]+)*", text.lower())


def example_route():
    couch = Landmark("couch", "grey", None, "left", 7)
    rug = Landmark("rug", None, None, "ahead", 9)
    return Route(
        start_room="bedroom",
        initial_turn=None,
        events=(
            Event("exit", room="bedroom"),
            Event("enter", room="hallway"),
            Event("turn", direction="left"),
            Event("pass", landmark=couch),
            Event("stop", room="hallway", landmark=rug),
        ),
    )


@pytest.fixture(scope="module")
def corpus():
    """200 synthetic routes with their three instructions each."""
    rng = np.random.default_rng(2024)
    out = []
    for _ in range(200):
        route = synthetic_route(rng)
        out.append((route, generate_instructions(route, rng)))
    return out


def test_three_different_instructions(corpus):
    for _, ins in corpus:
        assert len(ins) == 3
        assert len(set(ins)) == 3, ins
        assert len({" ".join(words(t)) for t in ins}) == 3, ins


def test_n_instructions():
    rng = np.random.default_rng(0)
    ins = generate_instructions(example_route(), rng, n=6)
    assert len(ins) == 6 and len(set(ins)) == 6


def test_sentences_well_formed(corpus):
    for _, ins in corpus:
        for t in ins:
            assert t.endswith("."), t
            assert "  " not in t and " ," not in t and ".." not in t, t
            for sentence in t.split(". "):
                assert sentence[:1].isupper(), t
            assert not re.search(r"\ba [aeio]", t), t  # "an armchair", not "a armchair"
            assert not re.search(r"\ban [^aeiou]", t), t


def test_stop_landmark_always_named(corpus):
    n_checked = 0
    for route, ins in corpus:
        stop = route.events[-1].landmark
        if stop is None:
            continue
        for t in ins:
            assert stop in mentioned_landmarks(t, route), (t, stop)
            n_checked += 1
    assert n_checked > 300


def _anchors(route, text):
    """Phrases that must appear in this order: rooms of exits/entries, turn words, named landmarks."""
    named = mentioned_landmarks(text, route)
    phrases = [_lm_phrase(lm) for lm in route_landmarks(route)]
    out = []
    if route.initial_turn:
        out.append(_turn_words(route.initial_turn))
    for ev in route.events:
        if ev.kind in ("exit", "enter") and ev.room:
            out.append({ev.room})
        elif ev.kind == "turn":
            out.append(_turn_words(ev.direction))
        elif ev.kind in ("pass", "door", "stop"):
            lm = ev.landmark if ev.landmark is not None else ev.through
            # a landmark whose phrase another route landmark shares ("the mirror" twice) is no anchor
            if lm is not None and lm in named and phrases.count(_lm_phrase(lm)) == 1:
                out.append({_lm_phrase(lm)})
    return out


def _lm_phrase(lm):
    return " ".join(w for w in (lm.size, lm.color, lm.category) if w)


def _turn_words(direction):
    return {"around", "u-turn"} if direction == "around" else {direction.split()[-1]}


def _in_order(text, anchors):
    toks = words(text)
    pos = 0
    for options in anchors:
        best = None
        for phrase in options:
            p = phrase.split()
            for i in range(pos, len(toks) - len(p) + 1):
                if toks[i : i + len(p)] == p:
                    best = i + len(p) if best is None else min(best, i + len(p))
                    break
        if best is None:
            return False
        pos = best
    return True


def test_route_covered_in_order(corpus):
    for route, ins in corpus:
        for t in ins:
            assert _in_order(t, _anchors(route, t)), (t, route)


def test_order_check_can_fail():
    route = example_route()
    assert not _in_order("Enter the hallway, leave the bedroom and turn left.", _anchors(route, "x"))


def test_exit_room_before_enter_room():
    rng = np.random.default_rng(1)
    route = example_route()
    for _ in range(30):
        for t in generate_instructions(route, rng):
            toks = words(t)
            assert "bedroom" in toks and "hallway" in toks, t
            assert toks.index("bedroom") < toks.index("hallway"), t
            assert "left" in toks, t
            assert "right" not in toks, t
            assert "rug" in toks, t


def test_left_only_route_never_says_right():
    lamp = Landmark("lamp", None, None, "left", 1)
    sofa = Landmark("sofa", "blue", None, "ahead", 2)
    bed = Landmark("bed", None, None, "left", 3)
    door = Landmark("door", None, None, "left", 4)
    route = Route(
        "living room",
        "slight left",
        (
            Event("pass", landmark=lamp),
            Event("turn", direction="left"),
            Event("pass", landmark=sofa),
            Event("exit", room="living room"),
            Event("door", landmark=door),
            Event("enter", room="bedroom"),
            Event("turn", direction="left"),
            Event("stop", room="bedroom", landmark=bed),
        ),
    )
    rng = np.random.default_rng(3)
    for _ in range(100):
        for t in generate_instructions(route, rng):
            toks = words(t)
            assert "left" in toks, t
            assert not any(w.startswith("right") for w in toks), t


def test_turn_around_and_right():
    route = Route("kitchen", "around", (Event("turn", direction="right"), Event("stop", room="kitchen")))
    rng = np.random.default_rng(4)
    for _ in range(30):
        for t in generate_instructions(route, rng):
            toks = words(t)
            assert "around" in toks or "u-turn" in toks, t
            assert "right" in toks and "left" not in toks, t
            assert "kitchen" in toks or "there" in toks, t


def test_mean_length_r2r_like(corpus):
    lengths = np.array([word_count(t) for _, ins in corpus for t in ins])
    assert 20 <= lengths.mean() <= 34, lengths.mean()
    assert 5 <= lengths.std() <= 15, lengths.std()
    assert lengths.min() >= 5


def test_length_follows_route_size():
    rng = np.random.default_rng(5)
    short = [word_count(t) for _ in range(60) for t in generate_instructions(synthetic_route(rng, 3), rng)]
    long = [word_count(t) for _ in range(60) for t in generate_instructions(synthetic_route(rng, 7), rng)]
    assert np.mean(short) < np.mean(long)
    assert np.mean(long) < 45  # long routes drop optional mentions


def test_vocabulary(corpus):
    vocab = {w for _, ins in corpus for t in ins for w in words(t)}
    own = vocab - SCENE_WORDS
    assert len(own) >= 120, len(own)
    assert len(vocab) >= 220, len(vocab)


def test_surface_variety(corpus):
    texts = [t.lower() for _, ins in corpus for t in ins]
    joined = " ".join(texts)
    for verb in ("walk", "go", "head", "move", "continue", "proceed"):
        assert re.search(rf"\b{verb}\b", joined), verb
    for phrase in ("past", " by ", "passing", "alongside", "make a", "take a", "hang a", "veer", "turn around"):
        assert phrase in joined, phrase
    for phrase in ("exit the", "leave the", "out of the", "enter the", "into the", "through the"):
        assert phrase in joined, phrase
    for phrase in ("after ", "once you", " then ", "you will see", "on your", "to your", "stop ", "wait "):
        assert phrase in joined, phrase
    starts = {re.split(r"[ ,]", t)[0] for t in texts}
    assert len(starts) >= 12, starts


def test_optional_mentions_vary(corpus):
    total = varied = 0
    for route, ins in corpus:
        if sum(ev.kind in ("pass", "door") for ev in route.events) >= 2:
            total += 1
            sets = {tuple(lm.instance_id for lm in mentioned_landmarks(t, route)) for t in ins}
            varied += len(sets) > 1
    assert total > 30
    assert varied / total > 0.8


def test_adjectives_used():
    big = Landmark("sofa", "grey", "large", "right", 1)
    brown = Landmark("desk", "brown", None, "left", 2)
    small = Landmark("table", None, "small", "ahead", 3)
    events = (Event("pass", landmark=big), Event("pass", landmark=brown), Event("stop", room="office", landmark=small))
    route = Route("office", None, events)
    rng = np.random.default_rng(6)
    for _ in range(30):
        for t in generate_instructions(route, rng):
            low = t.lower()
            assert "small table" in low, t
            assert ("sofa" not in low) or ("large grey sofa" in low), t
            assert ("desk" not in low) or ("brown desk" in low), t


def test_no_forbidden_or_invented_object_words(corpus):
    assert OBJECT_WORDS_OK is object_words_ok
    for route, ins in corpus:
        for t in ins:
            assert not set(words(t)) & FORBIDDEN_OBJECT_WORDS, t
            assert object_words_ok(t, route), t
            # nouns for things are only the route's own categories, its rooms, and "door"
            allowed = {w for lm in route_landmarks(route) for w in lm.category.split()}
            allowed |= {w for r in [route.start_room, *(ev.room for ev in route.events)] if r for w in r.split()}
            allowed |= {"door", "side", "stand"}
            stray = (set(words(t)) & CATEGORY_WORDS) - allowed
            assert not stray, (stray, t)


def test_word_lists_are_consistent():
    assert not NON_OBJECT_WORDS & FORBIDDEN_OBJECT_WORDS
    assert not FORBIDDEN_OBJECT_WORDS & CATEGORY_WORDS
    assert NON_OBJECT_WORDS & CATEGORY_WORDS <= {"door", "side", "stand"}
    assert not NON_OBJECT_WORDS & (set(COLORS) | {"large", "small"})


def test_object_words_ok_rejects_invented_nouns():
    route = example_route()
    assert object_words_ok("Exit the bedroom and walk past the grey couch. Stop near the rug.", route)
    assert not object_words_ok("Exit the bedroom through the doorway and stop near the rug.", route)
    assert not object_words_ok("Walk down the hall and stop near the rug.", route)
    assert not object_words_ok("Walk past the table and stop near the rug.", route)  # table is not on this route
    assert not object_words_ok("Go up the stairs and stop near the rug.", route)


def test_mentioned_landmarks():
    grey_sofa = Landmark("sofa", "grey", None, "left", 1)
    chair = Landmark("chair", None, None, "right", 2)
    office_chair = Landmark("office chair", None, None, "ahead", 3)
    lamp = Landmark("lamp", None, None, "left", 4)
    white_lamp = Landmark("lamp", "white", None, "ahead", 5)
    door = Landmark("door", None, None, "left", 6)
    route = Route(
        "office",
        None,
        (
            Event("pass", landmark=grey_sofa),
            Event("pass", landmark=chair),
            Event("door", through=door),
            Event("pass", landmark=lamp),
            Event("stop", room="office", landmark=office_chair),
        ),
    )
    assert route_landmarks(route) == [grey_sofa, chair, door, lamp, office_chair]
    assert mentioned_landmarks("Walk past the grey sofa and stop by the office chair.", route) == [grey_sofa, office_chair]
    assert mentioned_landmarks("Walk past the sofa and stop by the chair.", route) == [chair]
    assert mentioned_landmarks("Go through the open door, pass the lamp.", route) == [door, lamp]
    assert mentioned_landmarks("Turn left.", route) == []
    route2 = Route("office", None, (Event("pass", landmark=lamp), Event("stop", landmark=white_lamp)))
    assert mentioned_landmarks("Stop next to the white lamp.", route2) == [white_lamp]
    assert mentioned_landmarks("Pass the lamp, then stop next to the white lamp.", route2) == [lamp, white_lamp]


def test_deterministic():
    route = example_route()
    a = generate_instructions(route, np.random.default_rng(42))
    b = generate_instructions(route, np.random.default_rng(42))
    c = generate_instructions(route, np.random.default_rng(43))
    assert a == b
    assert a != c
    r1 = [generate_instructions(synthetic_route(rng), rng) for rng in [np.random.default_rng(9)] for _ in range(20)]
    r2 = [generate_instructions(synthetic_route(rng), rng) for rng in [np.random.default_rng(9)] for _ in range(20)]
    assert r1 == r2


def test_minimal_routes():
    rng = np.random.default_rng(7)
    bare = Route("", None, (Event("stop"),))
    assert len(set(generate_instructions(bare, rng))) == 3
    one = Route("kitchen", None, (Event("stop", room="kitchen", landmark=Landmark("sink", None, None, "ahead", 1)),))
    for t in generate_instructions(one, rng):
        assert "sink" in words(t)
    no_rooms = Route("", "left", (Event("exit"), Event("enter"), Event("door"), Event("stop")))
    for t in generate_instructions(no_rooms, rng):
        assert "left" in words(t) and object_words_ok(t, no_rooms), t


def test_invalid_routes():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        generate_instructions(Route("kitchen", None, (Event("turn", direction="left"),)), rng)
    with pytest.raises(ValueError):
        generate_instructions(Route("kitchen", None, (Event("turn", direction="sideways"), Event("stop"))), rng)
    with pytest.raises(ValueError):
        generate_instructions(Route("kitchen", None, (Event("jump"), Event("stop"))), rng)
    with pytest.raises(ValueError):
        generate_instructions(Route("kitchen", None, (Event("pass"), Event("stop"))), rng)
