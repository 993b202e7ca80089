"""R2R-style navigation instructions from a structured description of a route.

A :class:`Route` is what a path planner knows about a trajectory: the room it starts in, an
optional initial turn, and the ordered :class:`Event` list (exit a room, enter a room, turn, pass
a landmark, go through a door, stop). :func:`generate_instructions` turns one route into several
different instructions such as

    "Exit the bedroom and turn left. Walk straight passing the grey couch and stop near the rug."

The text comes from a small generative grammar rather than one template: every event has many
realisations (verb synonyms, prepositions, side phrases, "you will see ..." statements), adjacent
events may merge into one clause ("walk out of the bedroom into the hallway"), clauses combine
into sentences in several ways ("X and Y", "X, then Y", "After X-ing, Y", "Once you X, Y"), and
optional landmark mentions are dropped or kept so that lengths follow R2R (about 27 words, std
about 10). Exits, entries, turns and the stop are always said, in route order; "pass" and "door"
events are optional. The stop landmark, when there is one, is always named.

Object words. The only nouns for things an instruction uses are the route's own landmark
categories, its room types and the word "door" (a scene category). Everything else comes from
:data:`NON_OBJECT_WORDS`: function words, verbs, directions and generic non-object nouns such as
"room", "way", "end", "side", "front", "corner", "middle". :func:`object_words_ok` (also exported
as :data:`OBJECT_WORDS_OK`) checks a text against that rule, and :data:`FORBIDDEN_OBJECT_WORDS`
lists tempting object nouns that are not scene categories ("doorway", "stairs", "hall", ...).

All randomness comes from the ``np.random.Generator`` passed in, so a route and a seed give the
same instructions every time.
"""

from __future__ import annotations

import re
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import accumulate

import numpy as np

from tinav.scene.categories import CATEGORIES, CATEGORY_NAMES, COLORS, ROOM_TYPES

__all__ = [
    "EVENT_KINDS",
    "FORBIDDEN_OBJECT_WORDS",
    "NON_OBJECT_WORDS",
    "OBJECT_WORDS_OK",
    "SIDES",
    "SIZES",
    "STAIR_WORDS",
    "TURN_DIRECTIONS",
    "Event",
    "Landmark",
    "Route",
    "generate_instructions",
    "mentioned_landmarks",
    "object_words_ok",
    "route_landmarks",
    "synthetic_route",
    "word_count",
]

EVENT_KINDS: tuple[str, ...] = ("exit", "enter", "turn", "pass", "door", "stop", "stairs")
TURN_DIRECTIONS: tuple[str, ...] = ("left", "right", "slight left", "slight right", "around")
SIDES: tuple[str, ...] = ("left", "right", "ahead")
SIZES: tuple[str, ...] = ("large", "small")

# Object nouns people reach for that are NOT scene categories; no instruction may contain them.
FORBIDDEN_OBJECT_WORDS: frozenset[str] = frozenset(
    {
        "doorway",
        "doorways",
        "stairs",
        "staircase",
        "stairway",
        "steps",
        "hall",
        "corridor",
        "couchette",
        "entrance",
        "entryway",
        "archway",
        "foyer",
        "landing",
        "floor",
        "carpet",
        "furniture",
        "passage",
        "threshold",
        "cupboard",
        "couches",
    }
)

# Every word the grammar itself may emit (besides the route's categories, rooms, colours and
# sizes). "door" is a scene category; "side" and "stand" also occur inside category names
# ("side table", "tv stand") but are used here only as a generic noun and a verb.
NON_OBJECT_WORDS: frozenset[str] = frozenset(
    """
    a across after afterwards again ahead all alongside an and are around arrive as at be bear
    bearing begin beside between beyond bit by carry close come continue continuing corner cross
    crossing directly door down end enter entering exit exiting face facing few finally first follow
    for forward from front get getting go going halt hang hanging have head heading here immediately
    in inside into is it just keep keeping leave leaving left left-hand little look make making
    meters middle move moving near next notice now of on once open opposite other out outside pass
    passed passing past point proceed proceeding reach reaching right right-hand room rotate
    rotating see should side slight slightly soon spin spinning stand start starting stay step stepping
    stop straight take taking that the then there through to toward towards turn turning u-turn
    until up upon using veer veering via wait walk walking way when will with you your yourself
    """.split()
)

# The words of a "stairs" event (a building's stairs are structure, not objects): allowed in an instruction only when
# its route takes the stairs, so a house of one floor's instructions keep the rule above.
STAIR_WORDS: frozenset[str] = frozenset(
    """
    stairs staircase steps landing floor upstairs downstairs flight climb climbing descend descending second third top
    ground bottom upper below level
    """.split()
)
# What a floor is called, by its index (the ground floor is 0) and whether it is the top one.
_FLOOR_NAMES = {0: ("ground floor", "bottom floor", "first floor"), 1: ("second floor",), 2: ("third floor",)}

_VOWELS = "aeiou"

# ---------------------------------------------------------------------------------------------
# Input types
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Landmark:
    """An object the route passes, goes through or stops at.

    Attributes:
        category: object category name (an entry of ``CATEGORY_NAMES``), e.g. "coffee table".
        color: colour adjective to use when it disambiguates ("grey"), else None.
        size: "large" or "small" when it disambiguates, else None.
        side: "left", "right" or "ahead", relative to the walking direction.
        instance_id: the object's id in the house (bookkeeping only, never in text).
    """

    category: str
    color: str | None
    size: str | None
    side: str
    instance_id: int


@dataclass(frozen=True)
class Event:
    """One step of a route.

    Attributes:
        kind: one of :data:`EVENT_KINDS`.
        room: room type for "exit" / "enter" / "stop".
        direction: for "turn": one of :data:`TURN_DIRECTIONS`; for "stairs": "up" or "down".
        landmark: the passed object ("pass"), the door ("door"), or the stop object ("stop", may be None).
        through: "door" events may carry the door here instead of in ``landmark``.
        floor: for "stairs": the floor they lead to (0 is the ground floor).
        top: for "stairs": whether that floor is the building's top one.
        landing: for "stairs": the turn on the landing ("left" or "right"), None for a straight flight.
    """

    kind: str
    room: str | None = None
    direction: str | None = None
    landmark: Landmark | None = None
    through: Landmark | None = None
    floor: int | None = None
    top: bool = False
    landing: str | None = None


@dataclass(frozen=True)
class Route:
    """What the instruction describes.

    Attributes:
        start_room: room type of the start position.
        initial_turn: a turn made before walking ("left", "around", ...), or None.
        events: the events in path order; the last has kind "stop".
    """

    start_room: str
    initial_turn: str | None
    events: tuple[Event, ...]


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------

_GERUNDS = {
    "stop": "stopping",
    "step": "stepping",
    "get": "getting",
    "spin": "spinning",
    "be": "being",
    "see": "seeing",
}


def _gerund(verb: str) -> str:
    if verb in _GERUNDS:
        return _GERUNDS[verb]
    if verb.endswith("e") and not verb.endswith("ee"):
        return verb[:-1] + "ing"
    return verb + "ing"


def _join(*parts: str) -> str:
    return " ".join(" ".join(parts).split()).replace(" ,", ",")


def _with_article(phrase: str, article: str) -> str:
    if article == "a":
        article = "an" if phrase[:1] in _VOWELS else "a"
    return f"{article} {phrase}"


def _phrase(lm: Landmark) -> str:
    """The landmark's words without article: "large grey sofa"."""
    return " ".join(w for w in (lm.size, lm.color, lm.category) if w)


def _door_landmark(ev: Event) -> Landmark | None:
    return ev.landmark if ev.landmark is not None else ev.through


def word_count(text: str) -> int:
    """Words of an instruction as R2R statistics count them (whitespace split)."""
    return len(text.split())


class _G:
    """Random choices of the grammar, all drawn from one generator."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def pick(self, options: Sequence, weights: Sequence[float] | None = None):
        if weights is None:
            return options[int(self.rng.integers(len(options)))]
        # What ``rng.choice(len(options), p=w / w.sum())`` draws, from the same one uniform, without
        # its argument checks (twice this method's cost): the cumulative shares, normalised by the
        # last, searched on the right. The sum stays numpy's (pairwise), so every draw is the same.
        total = float(np.asarray(weights, dtype=float).sum())
        cdf = list(accumulate(float(w) / total for w in weights))
        last = cdf[-1]
        return options[bisect_right([c / last for c in cdf], self.rng.random())]


@dataclass
class _Unit:
    """One imperative clause (``verb rest``), or a full statement ("you will see ...")."""

    kind: str
    verb: str
    rest: str = ""
    leads: tuple[str, ...] = ()  # subordinate forms: "once you are in the kitchen"
    gerund_ok: bool = True  # "after <verb>ing <rest>" / "once you <verb> <rest>" read well
    statement: bool = False

    @property
    def text(self) -> str:
        return _join(self.verb, self.rest)

    def lead_options(self) -> list[str]:
        opts = list(self.leads)
        if self.gerund_ok and not self.statement:
            opts += [_join("after", _gerund(self.verb), self.rest), _join("once you", self.text), _join("when you", self.text)]
        return opts

    def gerund(self) -> str:
        return _join(_gerund(self.verb), self.rest)


# ---------------------------------------------------------------------------------------------
# Phrase inventories
# ---------------------------------------------------------------------------------------------

# (verb, adverbs that read well after it)
_MOTIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("walk", ("", "straight", "forward", "ahead")),
    ("go", ("", "straight", "forward", "ahead")),
    ("head", ("", "straight", "forward")),
    ("move", ("", "forward", "ahead", "straight")),
    ("continue", ("", "straight", "forward", "ahead")),
    ("proceed", ("", "straight", "forward", "ahead")),
    ("keep walking", ("", "straight", "forward")),
    ("carry on", ("", "straight")),
)


def _motion(g: _G, adverb_p: float = 0.5, plain: bool = False) -> tuple[str, str]:
    """A walking verb and an adverb: ("walk", "straight"). ``plain`` keeps to one-word verbs."""
    motions = _MOTIONS[:6] if plain else _MOTIONS
    verb, advs = g.pick(motions, [4, 4, 3, 2, 3, 2, 1, 1][: len(motions)])
    adv = g.pick(advs[1:]) if g.chance(adverb_p) else ""
    first, _, more = verb.partition(" ")
    return first, _join(more, adv)


def _side_phrase(g: _G, side: str) -> str:
    if side == "ahead":
        return g.pick(("ahead of you", "in front of you", "straight ahead", "up ahead"))
    return g.pick(
        (f"on your {side}", f"to your {side}", f"on the {side}", f"to the {side}", f"on your {side} side", f"on your {side}-hand side"),
        [5, 3, 2, 1, 1, 0.5],
    )


def _adv(adv: str, side_text: str) -> str:
    """Drop an adverb the side phrase repeats ("go ahead ... up ahead")."""
    return "" if adv and adv in side_text.split() else adv


def _lm_np(g: _G, lm: Landmark, article_a_p: float = 0.0) -> str:
    return _with_article(_phrase(lm), "a" if g.chance(article_a_p) else "the")


def _door_np(g: _G, lm: Landmark | None) -> str:
    if lm is None or (lm.color is None and lm.size is None):
        return g.pick(("the door", "the open door", "the door"))
    return f"the {_phrase(lm)}"


def _room_np(room: str | None, fallback: str = "the room") -> str:
    return f"the {room}" if room else fallback


_TURN_LR = (
    ("turn", "{d}"),
    ("make", "a {d}"),
    ("take", "a {d}"),
    ("hang", "a {d}"),
    ("go", "{d}"),
    ("turn", "to your {d}"),
    ("turn", "to the {d}"),
    ("make", "a {d} turn"),
    ("take", "a {d} turn"),
    ("rotate", "to the {d}"),
    ("face", "{d}"),
)
_TURN_LR_W = (8, 3, 3, 1.5, 1.5, 2, 1, 1, 1, 0.4, 0.4)
_TURN_SLIGHT = (
    ("veer", "slightly {d}"),
    ("veer", "{d}"),
    ("bear", "{d}"),
    ("turn", "slightly {d}"),
    ("turn", "slightly to the {d}"),
    ("make", "a slight {d}"),
    ("go", "slightly {d}"),
    ("turn", "a little to the {d}"),
)
_TURN_AROUND = (
    ("turn", "around"),
    ("make", "a u-turn"),
    ("turn", "all the way around"),
    ("spin", "around"),
    ("turn", "yourself around"),
    ("turn", "around to face the opposite way"),
)


def _turn_unit(g: _G, direction: str, again: bool, v: float) -> _Unit:
    if direction not in TURN_DIRECTIONS:
        raise ValueError(f"unknown turn direction {direction!r}")
    if direction == "around":
        verb, rest = g.pick(_TURN_AROUND, [6, 2, 1, 1, 1, 1])
    elif direction.startswith("slight"):
        verb, rest = g.pick(_TURN_SLIGHT)
        rest = rest.format(d=direction.split()[1])
    else:
        verb, rest = g.pick(_TURN_LR, _TURN_LR_W)
        rest = rest.format(d=direction)
    if again and g.chance(0.5):
        rest += " again"
    elif g.chance(0.08 + 0.1 * v):
        return _Unit("turn", verb, rest + g.pick((" immediately", " here")), gerund_ok=False)
    return _Unit("turn", verb, rest)


_EXIT = (
    ("exit", "{X}"),
    ("leave", "{X}"),
    ("go", "out of {X}"),
    ("walk", "out of {X}"),
    ("step", "out of {X}"),
    ("head", "out of {X}"),
    ("get", "out of {X}"),
    ("move", "out of {X}"),
)
_EXIT_W = (5, 4, 2, 3, 1, 1, 0.5, 0.5)


def _exit_unit(g: _G, room: str | None) -> _Unit:
    x = _room_np(room, "the room")
    verb, rest = g.pick(_EXIT, _EXIT_W)
    leads = (
        f"after leaving {x}",
        f"once you are out of {x}",
        f"as soon as you leave {x}",
        f"once outside {x}",
        f"when you exit {x}",
    )
    return _Unit("exit", verb, rest.format(X=x), leads)


def _exit_door_unit(g: _G, room: str | None, door: Landmark | None) -> _Unit:
    x = _room_np(room, "the room")
    d = _door_np(g, door)
    verb, rest = g.pick(_EXIT[:4], _EXIT_W[:4])
    prep = g.pick(("through", "via", "using"), [5, 1, 1])
    return _Unit("exit", verb, _join(rest.format(X=x), prep, d), (f"once you are out of {x}", f"after leaving {x}"))


_ENTER = (
    ("enter", "{Y}"),
    ("walk", "into {Y}"),
    ("go", "into {Y}"),
    ("step", "into {Y}"),
    ("head", "into {Y}"),
    ("continue", "into {Y}"),
    ("proceed", "into {Y}"),
    ("move", "into {Y}"),
    ("make", "your way into {Y}"),
    ("go", "to {Y}"),
    ("head", "to {Y}"),
    ("walk", "to {Y}"),
    ("come", "into {Y}"),
    ("arrive", "in {Y}"),
    ("go", "inside {Y}"),
)
_ENTER_W = (6, 4, 3, 1, 1.5, 1.5, 1, 1, 0.7, 1, 1, 1, 0.5, 0.5, 0.5)


def _enter_leads(y: str) -> tuple[str, ...]:
    return (
        f"once you are in {y}",
        f"once inside {y}",
        f"when you reach {y}",
        f"when you get to {y}",
        f"upon entering {y}",
        f"after entering {y}",
        f"as soon as you enter {y}",
        f"as you enter {y}",
        f"upon reaching {y}",
        f"once you reach {y}",
    )


def _enter_unit(g: _G, room: str | None) -> _Unit:
    y = _room_np(room, "the next room")
    verb, rest = g.pick(_ENTER, _ENTER_W)
    return _Unit("enter", verb, rest.format(Y=y), _enter_leads(y), gerund_ok=False)


_EXIT_ENTER = (
    ("exit", "{X} into {Y}"),
    ("walk", "out of {X} into {Y}"),
    ("go", "out of {X} and into {Y}"),
    ("go", "from {X} into {Y}"),
    ("move", "from {X} to {Y}"),
    ("head", "out of {X} and into {Y}"),
    ("leave", "{X} and enter {Y}"),
    ("leave", "{X} and go into {Y}"),
    ("step", "out of {X} into {Y}"),
)


def _exit_enter_unit(g: _G, x_room: str | None, y_room: str | None, through_door: bool, door: Landmark | None = None) -> _Unit:
    x, y = _room_np(x_room), _room_np(y_room, "the next room")
    if through_door:
        d = _door_np(g, door)
        verb, rest = g.pick(
            (
                ("exit", "{X} through {D} into {Y}"),
                ("go", "out of {X} through {D} and into {Y}"),
                ("leave", "{X} through {D} and enter {Y}"),
            )
        )
        return _Unit("exit", verb, rest.format(X=x, Y=y, D=d), gerund_ok=verb != "leave")
    verb, rest = g.pick(_EXIT_ENTER, [4, 3, 2, 2, 1, 1, 3, 1, 1])
    return _Unit("exit", verb, rest.format(X=x, Y=y), gerund_ok=verb != "leave")


_DOOR = (
    ("go", "through {D}"),
    ("walk", "through {D}"),
    ("pass", "through {D}"),
    ("step", "through {D}"),
    ("head", "through {D}"),
    ("continue", "through {D}"),
    ("take", "{D}"),
    ("exit", "through {D}"),
)


def _door_unit(g: _G, door: Landmark | None, v: float, exit_ok: bool) -> _Unit:
    d = _door_np(g, door)
    if door is not None and door.side in ("left", "right") and g.chance(0.25 + 0.4 * v):
        d = _join(d, _side_phrase(g, door.side))
    elif door is not None and door.side == "ahead" and g.chance(0.2 * v):
        d = _join(d, _side_phrase(g, "ahead"))
    n = len(_DOOR) if exit_ok else len(_DOOR) - 1
    verb, rest = g.pick(_DOOR[:n], [5, 4, 2, 1, 1, 1, 1.5, 1][:n])
    leads = (f"once through {d}", f"once you are through {d}", f"after going through {d}")
    return _Unit("door", verb, rest.format(D=d), leads)


def _door_enter_unit(g: _G, door: Landmark | None, room: str | None) -> _Unit:
    d, y = _door_np(g, door), _room_np(room, "the next room")
    verb, rest = g.pick((("go", "through {D} into {Y}"), ("walk", "through {D} into {Y}"), ("step", "through {D} into {Y}")), [3, 3, 1])
    return _Unit("enter", verb, rest.format(D=d, Y=y), _enter_leads(y)[:3])


def _pass_unit(g: _G, lm: Landmark, v: float) -> _Unit:
    o = _lm_np(g, lm)
    side = lm.side
    with_side = g.chance(0.25 + 0.55 * v)
    s = _side_phrase(g, side) if with_side else ""
    leads = [
        f"after passing {o}",
        f"once you pass {o}",
        f"once you are past {o}",
        f"when you reach {o}",
        f"when you get to {o}",
        f"as soon as you pass {o}",
        f"once you have passed {o}",
    ]
    if side != "ahead":
        leads.append(f"when you see {o} {_side_phrase(g, side)}")
    leads_t = tuple(leads)

    # "you will see the sofa on your left" style statements
    if g.chance(0.12 + 0.1 * v):
        s2 = s or _side_phrase(g, side)
        a = _lm_np(g, lm, article_a_p=1.0)
        forms = [
            ("you", f"will see {o} {s2}"),
            ("you", f"will pass {o} {s2}"),
            ("you", f"should see {o} {s2}"),
            ("there", f"is {a} {s2}"),
            (o, f"will be {s2}"),
            ("you", f"will notice {o} {s2}"),
            ("you", f"will walk past {o} {s2}"),
            ("look", f"for {o} {s2}"),
        ]
        verb, rest = g.pick(forms, [4, 2, 1, 2, 1, 0.7, 0.7, 0.5])
        return _Unit("pass", verb, rest, statement=True)

    r = g.rng.random()
    if side == "ahead" and r < 0.45:
        verb, adv = _motion(g, 0.3, plain=True)
        prep = g.pick(("toward", "towards", "up to", "straight toward"))
        s = s if g.chance(0.5) else ""
        rest = _join(_adv(adv, s) if prep != "straight toward" else "", prep, o, s)
        return _Unit("pass", verb, rest, leads_t)
    if r < 0.45:
        verb, adv = _motion(g, 0.4)
        prep = g.pick(("past", "by", "alongside", "beside"), [6, 3, 1.5, 1]) if side != "ahead" else "past"
        return _Unit("pass", verb, _join(_adv(adv, s), prep, o, s), leads_t, gerund_ok=verb not in ("keep", "carry"))
    if r < 0.62:
        verb, adv = _motion(g, 1.0)
        comma = "," if g.chance(0.3) else ""
        s = "" if adv and adv.split()[-1] in s.split() else s
        return _Unit("pass", verb, _join(adv + comma, "passing", o, s), leads_t, gerund_ok=False)
    if r < 0.75:
        return _Unit("pass", "pass", _join(g.pick(("", "by"), [4, 1]), o, s), leads_t)
    if side != "ahead" and r < 0.9:
        verb, adv = _motion(g, 0.7, plain=True)
        if g.chance(0.5):
            verb = g.pick(("walk", "go", "continue", "move"))
            return _Unit("pass", verb, _join(adv, "with", o, _side_phrase(g, side)), leads_t, gerund_ok=False)
        prep = g.pick(("past", "by"))
        keep = g.pick((f"keeping it {_side_phrase(g, side)}", f"keeping it on your {side}"))
        return _Unit("pass", verb, _join(adv, prep, f"{o},", keep), leads_t, gerund_ok=False)
    verb, adv = _motion(g, 0.5, plain=True)
    return _Unit("pass", verb, _join(_adv(adv, s), g.pick(("past", "by", "beyond", "on past"), [3, 2, 1, 1]), o, s), leads_t)


def _pass_pair_unit(g: _G, a: Landmark, b: Landmark) -> _Unit:
    oa, ob = _lm_np(g, a), _lm_np(g, b)
    verb, adv = _motion(g, 0.5, plain=True)
    if {a.side, b.side} == {"left", "right"} and g.chance(0.5):
        return _Unit("pass", verb, _join(adv, "between", oa, "and", ob), (f"once you are between {oa} and {ob}",))
    form = g.pick((f"past {oa} and {ob}", f"past {oa}, then {ob}", f"by {oa} and {ob}", f"past {oa} and then {ob}"))
    return _Unit("pass", verb, _join(adv, form), (f"after passing {oa} and {ob}", f"once you are past {oa} and {ob}"))


def _floor_name(g: _G, floor: int, top: bool, direction: str) -> str:
    names = list(_FLOOR_NAMES.get(floor, ("next floor",)))
    if top and floor > 0:
        names.append("top floor")
    if direction == "up":
        names.append("next floor")
    elif floor == 0:
        names.append("floor below")
    return g.pick(names)


def _stairs_unit(g: _G, ev: Event) -> _Unit:
    """Taking the stairs: "go up the stairs to the second floor", "walk down the stairs, turning left at the landing"."""
    if ev.direction == "up":
        forms = [("go", "up the stairs"), ("walk", "up the stairs"), ("head", "up the stairs"), ("climb", "the stairs"),
                 ("take", "the stairs up"), ("go", "upstairs"), ("walk", "upstairs"), ("climb", "up the steps")]  # fmt: skip
        leads = ("at the top of the stairs", "once you are upstairs", "when you reach the top of the stairs")
    else:
        forms = [("go", "down the stairs"), ("walk", "down the stairs"), ("head", "down the stairs"), ("descend", "the stairs"),
                 ("take", "the stairs down"), ("go", "downstairs"), ("head", "downstairs"), ("walk", "down the steps")]  # fmt: skip
        leads = ("at the bottom of the stairs", "once you are downstairs", "when you reach the bottom of the stairs")
    verb, rest = g.pick(forms)
    if ev.floor is not None and g.chance(0.6):
        rest = _join(rest, "to the", _floor_name(g, ev.floor, ev.top, ev.direction))
    if ev.landing and g.chance(0.6):
        rest = _join(rest + ",", g.pick((f"turning {ev.landing} at the landing", f"turning {ev.landing} on the landing")))
    return _Unit("stairs", verb, rest, leads)


def _filler_unit(g: _G, room: str | None) -> _Unit:
    """A plain motion ("walk straight", "go down the hallway")."""
    if room and g.chance(0.45):
        r = f"the {room}"
        if room == "hallway" and g.chance(0.6):
            verb, rest = g.pick(
                (("walk", "down the hallway"), ("go", "down the hallway"), ("continue", "down the hallway"), ("follow", "the hallway"))
            )
        else:
            verb, rest = g.pick(
                (
                    ("walk", f"across {r}"),
                    ("go", f"through {r}"),
                    ("cross", r),
                    ("continue", f"through {r}"),
                    ("walk", f"to the other end of {r}"),
                ),
                [3, 2, 2, 2, 1],
            )
        return _Unit("move", verb, rest, gerund_ok=verb != "follow")
    verb, rest = g.pick(
        (
            ("walk", "straight"),
            ("go", "straight ahead"),
            ("continue", "forward"),
            ("keep", "walking"),
            ("walk", "forward a little"),
            ("head", "straight"),
            ("proceed", "forward"),
            ("move", "ahead"),
            ("keep", "going straight"),
            ("go", "forward a bit"),
            ("walk", "straight ahead"),
            ("continue", "straight"),
            ("walk", "forward a few meters"),
            ("go", "straight for a few meters"),
        )
    )
    return _Unit("move", verb, rest, gerund_ok=False)


def _stop_unit(g: _G, ev: Event, current_room: str | None, just_entered: bool, v: float) -> _Unit:
    lm = ev.landmark
    room = ev.room
    if lm is not None:
        o = _lm_np(g, lm, article_a_p=0.05)
        forms = [
            ("stop", f"next to {o}"),
            ("stop", f"by {o}"),
            ("stop", f"in front of {o}"),
            ("stop", f"beside {o}"),
            ("stop", f"near {o}"),
            ("stop", f"at {o}"),
            ("wait", f"by {o}"),
            ("wait", f"next to {o}"),
            ("wait", f"near {o}"),
            ("stand", f"near {o}"),
            ("stand", f"next to {o}"),
            ("stop", f"once you reach {o}"),
            ("stop", f"when you get to {o}"),
            ("stop", f"when you reach {o}"),
            ("come", f"to a stop next to {o}"),
            ("stop", f"just in front of {o}"),
            ("stop", f"directly in front of {o}"),
            ("stop", f"close to {o}"),
            ("wait", f"in front of {o}"),
            ("stop", f"facing {o}"),
            ("walk", f"up to {o} and stop"),
            ("go", f"to {o} and wait there"),
            ("head", f"toward {o} and stop there"),
            ("keep", f"walking until you reach {o} and stop"),
            ("halt", f"next to {o}"),
        ]
        if lm.side in ("left", "right"):
            forms.append(("stop", f"with {o} {_side_phrase(g, lm.side)}"))
        verb, rest = g.pick(forms)
        if room and verb in ("stop", "wait", "stand", "halt") and (room != current_room or g.chance(0.15 + 0.2 * v)):
            r = f"the {room}"
            if g.chance(0.5) and not rest.startswith(("once", "when")):
                rest = _join(rest, "in", r)
            else:
                rest = _join(f"in {r}", rest)
        return _Unit("stop", verb, rest, gerund_ok=False)
    if room:
        r = f"the {room}"
        forms = [
            ("stop", f"in {r}"),
            ("wait", f"in {r}"),
            ("stop", f"inside {r}"),
            ("wait", f"inside {r}"),
            ("stand", f"in the middle of {r}"),
            ("wait", f"in the middle of {r}"),
        ]
        if room != current_room:
            forms += [
                ("stop", f"once you are in {r}"),
                ("stop", f"as soon as you enter {r}"),
                ("stop", f"once you enter {r}"),
                ("stop", f"just inside {r}"),
                ("continue", f"until you are in {r}, then stop"),
            ]
        elif just_entered:
            forms += [("stop", "there"), ("wait", "there"), ("stop", f"just inside {r}"), ("wait", f"just inside {r}")]
        verb, rest = g.pick(forms)
        return _Unit("stop", verb, rest, gerund_ok=False)
    verb, rest = g.pick(
        (("stop", "there"), ("wait", "there"), ("stop", ""), ("stay", "there"), ("come", "to a stop"), ("stop", "and wait"))
    )
    return _Unit("stop", verb, rest, gerund_ok=False)


# ---------------------------------------------------------------------------------------------
# Clause planning and sentence assembly
# ---------------------------------------------------------------------------------------------


def _validate(route: Route) -> None:
    if not route.events or route.events[-1].kind != "stop":
        raise ValueError("a route's last event must have kind 'stop'")
    for ev in route.events:
        if ev.kind not in EVENT_KINDS:
            raise ValueError(f"unknown event kind {ev.kind!r}")
        if ev.kind == "turn" and ev.direction not in TURN_DIRECTIONS:
            raise ValueError(f"unknown turn direction {ev.direction!r}")
        if ev.kind == "pass" and ev.landmark is None:
            raise ValueError("a 'pass' event needs a landmark")
        if ev.kind == "stairs" and (ev.direction not in ("up", "down") or ev.landing not in (None, "left", "right")):
            raise ValueError(f"a 'stairs' event goes 'up' or 'down' and turns left, right or not at the landing, got {ev}")
    if route.initial_turn is not None and route.initial_turn not in TURN_DIRECTIONS:
        raise ValueError(f"unknown initial turn {route.initial_turn!r}")
    if any(ev.kind == "stop" for ev in route.events[:-1]):
        raise ValueError("only the last event may have kind 'stop'")


def _plan(route: Route, g: _G, v: float) -> tuple[list[_Unit], tuple[int, ...]]:
    """Choose optional mentions and realise events as clauses; returns (units, included optional event indices)."""
    events = route.events
    crowd = max(0, len(events) - 5) * 0.07
    p_pass = float(np.clip(0.3 + 0.65 * v - crowd, 0.1, 0.97))
    p_door = float(np.clip(0.45 + 0.5 * v - crowd, 0.15, 0.97))
    active = []
    for i, ev in enumerate(events):
        if ev.kind == "pass" and not g.chance(p_pass):
            continue
        if ev.kind == "door" and not g.chance(p_door):
            continue
        active.append(i)
    included = tuple(i for i in active if events[i].kind in ("pass", "door"))

    units: list[_Unit] = []
    last_turn = None
    if route.initial_turn:
        units.append(_turn_unit(g, route.initial_turn, False, v))
        last_turn = route.initial_turn
    room: str | None = route.start_room
    p_fill = 0.1 + 0.45 * v - crowd
    j = 0
    while j < len(active):
        ev = events[active[j]]
        nxt = events[active[j + 1]] if j + 1 < len(active) else None
        nxt2 = events[active[j + 2]] if j + 2 < len(active) else None
        step = 1
        if ev.kind == "exit":
            if nxt is not None and nxt.kind == "door" and nxt2 is not None and nxt2.kind == "enter" and g.chance(0.3):
                units.append(_exit_enter_unit(g, ev.room, nxt2.room, True, _door_landmark(nxt)))
                room, step = nxt2.room, 3
            elif nxt is not None and nxt.kind == "enter" and g.chance(0.4):
                units.append(_exit_enter_unit(g, ev.room, nxt.room, False))
                room, step = nxt.room, 2
            elif nxt is not None and nxt.kind == "door" and g.chance(0.35):
                units.append(_exit_door_unit(g, ev.room, _door_landmark(nxt)))
                room, step = None, 2
            else:
                units.append(_exit_unit(g, ev.room))
                room = None
        elif ev.kind == "door":
            if nxt is not None and nxt.kind == "enter" and g.chance(0.4):
                units.append(_door_enter_unit(g, _door_landmark(ev), nxt.room))
                room, step = nxt.room, 2
            else:
                exit_ok = nxt is not None and nxt.kind == "enter"
                units.append(_door_unit(g, _door_landmark(ev), v, exit_ok))
        elif ev.kind == "enter":
            units.append(_enter_unit(g, ev.room))
            room = ev.room
            if nxt is not None and nxt.kind not in ("pass", "exit", "door") and g.chance(p_fill * 0.8):
                units.append(_filler_unit(g, room))
        elif ev.kind == "turn":
            units.append(_turn_unit(g, ev.direction, ev.direction == last_turn, v))
            last_turn = ev.direction
            if nxt is not None and nxt.kind in ("turn", "stop", "enter") and g.chance(p_fill):
                units.append(_filler_unit(g, room if nxt.kind != "enter" else None))
        elif ev.kind == "stairs":
            units.append(_stairs_unit(g, ev))
            room = None
        elif ev.kind == "pass":
            if nxt is not None and nxt.kind == "pass" and g.chance(0.3):
                units.append(_pass_pair_unit(g, ev.landmark, nxt.landmark))
                step = 2
            else:
                units.append(_pass_unit(g, ev.landmark, v))
        else:  # stop
            just_entered = bool(units) and units[-1].kind in ("enter", "exit") and room is not None
            units.append(_stop_unit(g, ev, room, just_entered, v))
        j += step
    return units, included


_OPENERS = ("then", "next", "now", "after that", "from there", "from here", "afterwards", "at that point")
_OPENERS_W = (4, 2, 1.5, 2, 1.5, 0.5, 0.7, 0.5)


def _lead(g: _G, u: _Unit, nxt: _Unit) -> str | None:
    if nxt.kind == "move" or any(w in f" {nxt.text} " for w in (" when ", " once ", " as soon as ", " until ")):
        return None
    opts = u.lead_options()
    return g.pick(opts) if opts else None


def _has_and(u: _Unit) -> bool:
    return " and " in f" {u.text} " or ", then " in u.text


def _conj(g: _G, a: _Unit, b: _Unit) -> str:
    """The joint between clauses ``a`` and ``b``; no "X and Y and Z" chains."""
    if " then " in f" {a.text} {b.text} ":
        return " and "
    if _has_and(a) or _has_and(b):
        return ", then "
    return g.pick((" and ", ", then ", " and then ", ", and "), (5, 3, 1.5, 0.5))


def _sentence(g: _G, group: list[_Unit], first: bool, last: bool) -> str:
    """Combine one to three clauses into a sentence (without the final full stop)."""
    a = group[0]
    body = None
    lead_p = 0.3 if len(group) > 1 else 0.0
    if len(group) == 1:
        if first and not a.statement and a.gerund_ok and a.kind != "stop" and g.chance(0.06):
            return g.pick(("start by", "begin by")) + " " + a.gerund()
        body = a.text
        if first and not a.statement and g.chance(0.05):
            body = f"first, {body}"
    elif len(group) == 2:
        b = group[1]
        lead = _lead(g, a, b) if not a.statement and g.chance(lead_p) else None
        if lead:
            body = f"{lead}, {b.text}"
        elif b.statement:
            body = g.pick((f"{a.text} and {b.text}", f"{a.text}, and {b.text}"))
        elif first and a.gerund_ok and g.chance(0.07):
            body = f"{g.pick(('start by', 'begin by'))} {a.gerund()}, then {b.text}"
        else:
            body = f"{a.text}{_conj(g, a, b)}{b.text}"
    else:
        b, c = group[1], group[2]
        lead = _lead(g, a, b) if g.chance(lead_p) else None
        if lead:
            body = f"{lead}, {b.text}{_conj(g, b, c)}{c.text}"
        else:
            first_joint = g.pick((", ", " and ", ", then "), (5, 2, 2))
            if first_joint == ", ":
                second_joint = g.pick((" and ", ", then ", ", and "), (4, 2, 0.7))
            else:
                second_joint = ", then " if "and" in first_joint else " and "
            body = f"{a.text}{first_joint}{b.text}{second_joint}{c.text}"
    plain_start = body.startswith(a.text)
    if not first and plain_start and not a.statement:
        if last and g.chance(0.25):
            body = f"finally, {body}"
        elif g.chance(0.22) and "then" not in body.split()[:3]:
            opener = g.pick(_OPENERS, _OPENERS_W)
            if opener == "then" and ", then " in body:
                opener = "after that"
            body = f"{opener}{',' if opener != 'then' and g.chance(0.6) else ''} {body}"
    return body


def _group(g: _G, units: list[_Unit], v: float) -> list[list[_Unit]]:
    groups: list[list[_Unit]] = []
    i = 0
    while i < len(units):
        if units[i].statement:
            groups.append([units[i]])
            i += 1
            continue
        k = int(g.pick((1, 2, 3), (0.3, 0.5, 0.2 + 0.1 * v)))
        grp = [units[i]]
        while len(grp) < k and i + len(grp) < len(units):
            nxt = units[i + len(grp)]
            if nxt.statement:
                if len(grp) == 1 and nxt.verb == "you" and g.chance(0.4):
                    grp.append(nxt)
                break
            if (len(grp) == 2 and any(_has_and(u) for u in (*grp, nxt))) or (_has_and(grp[-1]) and _has_and(nxt)):
                break  # three clauses only when none has its own "and" / "then"; never two such clauses
            grp.append(nxt)
        groups.append(grp)
        i += len(grp)
    return groups


def _cap(s: str) -> str:
    return s[:1].upper() + s[1:]


def _realise(route: Route, g: _G, v: float) -> tuple[str, tuple[int, ...]]:
    units, included = _plan(route, g, v)
    groups = _group(g, units, v)
    sentences = [_sentence(g, grp, k == 0, k == len(groups) - 1) for k, grp in enumerate(groups)]
    first_exit = route.events[0].kind == "exit" and not route.initial_turn
    if route.start_room and not first_exit and sentences and g.chance(0.12 + 0.25 * v):
        style = g.rng.random()
        if style < 0.35:
            sentences.insert(0, g.pick((f"you are in the {route.start_room}", f"you start in the {route.start_room}")))
        elif units[0].text and sentences[0].startswith(units[0].text):
            sentences[0] = (
                g.pick((f"starting in the {route.start_room}, ", f"in the {route.start_room}, ", f"from the {route.start_room}, "))
                + sentences[0]
            )
    return " ".join(_cap(s) + "." for s in sentences), included


def _key(text: str) -> str:
    return " ".join(re.findall(r"[a-z-]+", text.lower()))


def generate_instructions(
    route: Route, rng: np.random.Generator, n: int = 3, mean_words: float = 27.0, std_words: float = 12.0
) -> list[str]:
    """Return ``n`` pairwise-different R2R-style instructions for ``route``.

    Every instruction says the exits, entries and turns in route order and names the stop
    landmark when the route has one; "pass" and "door" mentions are optional and vary between
    the instructions (different subsets when the route allows). Lengths are steered towards
    R2R's distribution (mean about 27 words) by drawing a target length per instruction and
    keeping the candidate realisation closest to it.

    Args:
        route: the route to describe.
        rng: source of all randomness; the same route and generator state give the same output.
        n: how many instructions (R2R has three per path).
        mean_words: mean of the drawn target lengths.
        std_words: spread of the drawn target lengths.

    Returns:
        ``n`` distinct instruction strings.

    Raises:
        ValueError: if the route is malformed (no final "stop", unknown kind or direction).
    """
    _validate(route)
    g = _G(rng)
    out: list[str] = []
    keys: set[str] = set()
    used_subsets: list[tuple[int, ...]] = []
    n_candidates = 16
    for _ in range(n):
        target = float(np.clip(rng.normal(mean_words, std_words), 8.0, 64.0))
        best, best_cost, best_subset = None, np.inf, ()
        tries = 0
        while best is None or tries < n_candidates:
            tries += 1
            text, subset = _realise(route, g, 1.3 * float(rng.random()))
            key = _key(text)
            if key in keys:
                if tries > 200:
                    raise RuntimeError("could not realise enough different instructions")  # pragma: no cover
                continue
            cost = abs(word_count(text) - target) + 5.0 * used_subsets.count(subset)
            if cost < best_cost:
                best, best_cost, best_subset = text, cost, subset
        out.append(best)
        keys.add(_key(best))
        used_subsets.append(best_subset)
    return out


# ---------------------------------------------------------------------------------------------
# Reading instructions back: mentions and the object-word rule
# ---------------------------------------------------------------------------------------------

_TOKEN_RE = re.compile(r"[a-z]+(?:-[a-z]+)*|[^\sa-z]")


def _tokens(text: str) -> list[str]:
    return _TOKEN_RE.findall(text.lower())


def route_landmarks(route: Route) -> list[Landmark]:
    """The route's landmarks (pass, door and stop), each once, in path order."""
    out: list[Landmark] = []
    for ev in route.events:
        lm = _door_landmark(ev) if ev.kind == "door" else ev.landmark if ev.kind in ("pass", "stop") else None
        if lm is not None and lm not in out:
            out.append(lm)
    return out


@dataclass(frozen=True)
class _Mention:
    start: int  # token index of the first adjective (or of the phrase)
    phrase: str
    color: str | None
    size: str | None


def _scan(text: str, phrases: Sequence[str]) -> list[_Mention]:
    """Find ``phrases`` in ``text``, longest first, so "chair" inside "office chair" is not a chair."""
    table = {tuple(p.split()): p for p in phrases}
    longest = max((len(k) for k in table), default=1)
    toks = _tokens(text)
    out: list[_Mention] = []
    i = 0
    while i < len(toks):
        for length in range(min(longest, len(toks) - i), 0, -1):
            key = tuple(toks[i : i + length])
            if key in table:
                j = i
                color = size = None
                if j > 0 and toks[j - 1] in COLORS:
                    j -= 1
                    color = toks[j]
                if j > 0 and toks[j - 1] in SIZES:
                    j -= 1
                    size = toks[j]
                out.append(_Mention(j, table[key], color, size))
                i += length
                break
        else:
            i += 1
    return out


def _all_phrases(route: Route) -> list[str]:
    extra = [lm.category for lm in route_landmarks(route)]
    extra += [r for r in [route.start_room, *(ev.room for ev in route.events)] if r]
    return sorted(set(CATEGORY_NAMES) | set(ROOM_TYPES) | set(extra))


def _compatible(m: _Mention, lm: Landmark) -> bool:
    return m.phrase == lm.category and (lm.color is None or m.color == lm.color) and (lm.size is None or m.size == lm.size)


def mentioned_landmarks(text: str, route: Route) -> list[Landmark]:
    """Which of the route's landmarks (pass / door / stop) ``text`` names, in path order.

    A landmark counts as named when its category phrase occurs as a whole phrase (so "chair"
    inside "office chair" does not count) with the landmark's colour and size adjectives in
    front of it when the landmark has them ("the grey sofa" names a grey sofa; "the sofa" does
    not, since the adjective is what tells it apart). A mention whose adjectives equal those of
    some route landmark names only that one ("the white lamp" names the white lamp, not also a
    plain lamp of the same route); otherwise it names every landmark it is compatible with.
    """
    lms = route_landmarks(route)
    named: set[int] = set()
    for m in _scan(text, _all_phrases(route)):
        fits = [k for k, lm in enumerate(lms) if _compatible(m, lm)]
        exact = [k for k in fits if (lms[k].color, lms[k].size) == (m.color, m.size)]
        named.update(exact or fits)
    return [lm for k, lm in enumerate(lms) if k in named]


def object_words_ok(text: str, route: Route) -> bool:
    """Whether every word of ``text`` is a route phrase or a non-object word of the grammar.

    Route phrases are the categories of the route's landmarks, its room types, and their colour
    and size adjectives; all other words must be in :data:`NON_OBJECT_WORDS` (whose only object
    noun is the scene category "door") and none may be in :data:`FORBIDDEN_OBJECT_WORDS`; a route that takes the
    stairs may also use :data:`STAIR_WORDS`.
    """
    lms = route_landmarks(route)
    rooms = {r for r in [route.start_room, *(ev.room for ev in route.events)] if r}
    stairs = any(ev.kind == "stairs" for ev in route.events)
    phrases = sorted({lm.category for lm in lms} | rooms)
    adjectives = {w for lm in lms for w in (lm.color, lm.size) if w}
    toks = [t for t in _tokens(text) if re.match(r"[a-z]", t)]
    table = {tuple(p.split()) for p in phrases}
    longest = max((len(k) for k in table), default=1)
    i = 0
    while i < len(toks):
        for length in range(min(longest, len(toks) - i), 0, -1):
            if tuple(toks[i : i + length]) in table:
                i += length
                break
        else:
            w = toks[i]
            if stairs and w in STAIR_WORDS:
                i += 1
                continue
            if w in FORBIDDEN_OBJECT_WORDS or (w not in NON_OBJECT_WORDS and w not in adjectives):
                return False
            i += 1
    return True


OBJECT_WORDS_OK: Callable[[str, Route], bool] = object_words_ok
"""Alias of :func:`object_words_ok`: the rule that the only object nouns are scene categories."""


# ---------------------------------------------------------------------------------------------
# Synthetic routes (tests and statistics)
# ---------------------------------------------------------------------------------------------

_ROOM_CATS: dict[str, tuple[str, ...]] = {
    room: tuple(c.name for c in CATEGORIES if c.rooms.get(room, 0.0) > 0 and c.name != "door") for room in ROOM_TYPES
}
_CAT_COLORS: dict[str, tuple[str, ...]] = {c.name: c.colors for c in CATEGORIES}


def _random_landmark(rng: np.random.Generator, room: str | None, ident: int, category: str | None = None) -> Landmark:
    pool = _ROOM_CATS.get(room or "", ()) or tuple(c for c in CATEGORY_NAMES if c != "door")
    cat = category or pool[int(rng.integers(len(pool)))]
    colors = _CAT_COLORS.get(cat, ()) or tuple(COLORS)
    color = colors[int(rng.integers(len(colors)))] if rng.random() < 0.3 else None
    size = SIZES[int(rng.integers(2))] if rng.random() < 0.12 else None
    side = SIDES[int(rng.choice(3, p=[0.4, 0.4, 0.2]))]
    return Landmark(cat, color, size, side, ident)


def synthetic_route(rng: np.random.Generator, n_events: int | None = None) -> Route:
    """A plausible random route (3 to 7 events including the stop unless ``n_events`` is given).

    Rooms come from ``ROOM_TYPES`` and landmarks from the categories found in the room they are
    in; about a third of the landmarks carry a colour and one in eight a size.
    """
    total = int(n_events) if n_events is not None else int(rng.integers(3, 8))
    room = ROOM_TYPES[int(rng.integers(len(ROOM_TYPES)))]
    start = room
    initial = None if rng.random() < 0.5 else TURN_DIRECTIONS[int(rng.choice(5, p=[0.3, 0.3, 0.1, 0.1, 0.2]))]
    events: list[Event] = []
    ident = 0
    last_kind = None
    while len(events) < total - 1:
        left = total - 1 - len(events)
        r = rng.random()
        leave_p = 0.6 if last_kind is None else 0.0 if last_kind == "enter" else 0.4
        if left >= 2 and r < leave_p:
            nxt = [t for t in ROOM_TYPES if t != room]
            new = nxt[int(rng.integers(len(nxt)))]
            events.append(Event("exit", room=room))
            if left >= 3 and rng.random() < 0.4:
                ident += 1
                events.append(Event("door", landmark=_random_landmark(rng, None, ident, "door")))
            events.append(Event("enter", room=new))
            room, last_kind = new, "enter"
        elif r < 0.7 or last_kind == "turn":
            ident += 1
            events.append(Event("pass", landmark=_random_landmark(rng, room, ident)))
            last_kind = "pass"
        else:
            d = TURN_DIRECTIONS[int(rng.choice(5, p=[0.35, 0.35, 0.1, 0.1, 0.1]))]
            events.append(Event("turn", direction=d))
            last_kind = "turn"
    ident += 1
    stop_lm = _random_landmark(rng, room, ident) if rng.random() < 0.8 else None
    events.append(Event("stop", room=room, landmark=stop_lm))
    return Route(start, initial, tuple(events))
