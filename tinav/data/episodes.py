"""Episodes in the R2R-CE (R2R_VLNCE_v1-3) format, with strict validation.

``{split}/{split}.json.gz`` holds ``{"episodes": [...], "instruction_vocab": {...}}``; an episode is
``{episode_id, trajectory_id, scene_id, start_position, start_rotation, info: {geodesic_distance},
goals: [{position, radius}], instruction: {instruction_text, instruction_tokens}, reference_path}``.
``{split}/{split}_gt.json.gz`` maps ``str(episode_id)`` to ``{locations, actions, forward_steps}``.
The test split has no ``goals``, ``reference_path`` or ``info``.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tinav.errors import InputError
from tinav.nav import building_field, reachable
from tinav.nav.floors import locate
from tinav.scene import AGENT_RADIUS, Scene, generate_scene
from tinav.scene.building import level_grid

PAD, UNK = "<pad>", "<unk>"
# 2: benchmark v2 (building-scale houses, the val_select split). A split file without the
# field is version 1.
FORMAT_VERSION = 2
INSTRUCTION_LENGTH = 200
_SPLIT_RE = re.compile(r"([^\w-]+)")


class DatasetFormatError(InputError):
    """A dataset file is malformed; the message names the file, the episode and the field."""


def tokenize(text: str) -> list[str]:
    r"""Split as habitat's ``VocabDict.tokenize``: lowercase, detach "'s", drop "," and "?", split on ``([^\w-]+)``."""
    text = text.lower().replace("'s", " 's")
    for token in (",", "?"):
        text = text.replace(token, "")
    return [t.strip() for t in _SPLIT_RE.split(text) if t.strip()]


def heading_to_quaternion(heading: float) -> list[float]:
    """Rotation about +y by ``heading`` as ``[x, y, z, w]``."""
    return [0.0, math.sin(heading / 2), 0.0, math.cos(heading / 2)]


def quaternion_to_heading(q) -> float:
    """Heading (radians, in ``(-pi, pi]``) of a rotation about +y given as ``[x, y, z, w]``."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * y + x * z), 1.0 - 2.0 * (y * y + x * x))


@dataclass
class Vocabulary:
    """Word list with ``<pad>`` = 0 and ``<unk>`` = 1, serialised as VLN-CE's ``instruction_vocab``."""

    words: list[str]

    def __post_init__(self) -> None:
        if self.words[:2] != [PAD, UNK]:
            raise ValueError("Vocabulary: the first two words must be <pad> and <unk>")
        self.index = {w: i for i, w in enumerate(self.words)}

    @classmethod
    def build(cls, texts: list[str]) -> Vocabulary:
        """Sorted vocabulary of every token in ``texts``."""
        words = sorted({w for t in texts for w in tokenize(t)})
        return cls([PAD, UNK, *words])

    def __len__(self) -> int:
        return len(self.words)

    def encode(self, text: str, length: int = INSTRUCTION_LENGTH) -> list[int]:
        """Token ids of ``text``, truncated or 0-padded to ``length``."""
        ids = [self.index.get(w, 1) for w in tokenize(text)][:length]
        return ids + [0] * (length - len(ids))

    def to_dict(self) -> dict[str, Any]:
        return {
            "word_list": self.words,
            "word2idx_dict": self.index,
            "stoi": self.index,
            "itos": self.words,
            "num_vocab": len(self.words),
            "UNK_INDEX": 1,
            "PAD_INDEX": 0,
        }


@dataclass
class Episode:
    """One navigation episode.

    Attributes:
        episode_id: unique id within the split.
        trajectory_id: the path it shares with its sibling instructions.
        scene_id: which house (a file ``{scene_id}.scene.json.gz`` under the scenes folder).
        start_position: ``(3,)`` floor position.
        start_rotation: ``[x, y, z, w]`` quaternion about +y.
        instruction_text: the instruction.
        instruction_tokens: ids, 0-padded to 200.
        goal_position: ``(3,)``, or None on the test split.
        goal_radius: success radius stored with the goal.
        geodesic_distance: start-to-goal geodesic distance, or None.
        reference_path: ``(K, 3)`` path nodes, or None.
        gt_locations: the expert's per-step positions ``(T, 3)``, or None.
        gt_actions: the expert's actions, or None.
    """

    episode_id: int
    trajectory_id: int
    scene_id: str
    start_position: np.ndarray
    start_rotation: list[float]
    instruction_text: str
    instruction_tokens: list[int]
    goal_position: np.ndarray | None = None
    goal_radius: float = 3.0
    geodesic_distance: float | None = None
    reference_path: np.ndarray | None = None
    gt_locations: np.ndarray | None = None
    gt_actions: list[int] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def start_heading(self) -> float:
        """The start heading in radians."""
        return quaternion_to_heading(self.start_rotation)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "episode_id": self.episode_id,
            "trajectory_id": self.trajectory_id,
            "scene_id": self.scene_id,
            "start_position": [float(v) for v in self.start_position],
            "start_rotation": [float(v) for v in self.start_rotation],
            "instruction": {"instruction_text": self.instruction_text, "instruction_tokens": list(self.instruction_tokens)},
        }
        if self.goal_position is not None:
            d["goals"] = [{"position": [float(v) for v in self.goal_position], "radius": self.goal_radius}]
        if self.geodesic_distance is not None:
            d["info"] = {"geodesic_distance": float(self.geodesic_distance)}
        if self.reference_path is not None:
            d["reference_path"] = [[float(v) for v in p] for p in self.reference_path]
        d.update(self.extra)
        return d


# =============================================================================================
# Loading and saving
# =============================================================================================
class _Check:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, episode: Any, field_name: str, why: str) -> None:
        where = f"episode {episode}: " if episode is not None else ""
        raise DatasetFormatError(f"{self.path}: {where}field '{field_name}': {why}")

    def vec(self, ep: Any, d: dict, key: str, n: int, name: str | None = None) -> list[float]:
        x = d.get(key)
        name = name or key
        if not (isinstance(x, list) and len(x) == n and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)):
            self.fail(ep, name, f"expected {n} numbers, got {x!r}"[:200])
        if not all(math.isfinite(v) for v in x):
            self.fail(ep, name, "numbers must be finite")
        return [float(v) for v in x]


def _read_json_gz(path: Path) -> Any:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise DatasetFormatError(f"{path}: no such file") from None
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetFormatError(f"{path}: not a gzipped JSON file ({e})") from None


def _write_json_gz(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
            f.write(json.dumps(data, separators=(",", ":")).encode())
        os.chmod(tmp, 0o644)  # mkstemp makes it owner-only; a dataset is shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def split_path(data: str | os.PathLike, split: str) -> Path:
    """The episodes file of ``split`` in the dataset folder ``data``: ``{data}/{split}/{split}.json.gz``."""
    return Path(data) / split / f"{split}.json.gz"


DATASET_MARKER = "tinav_dataset.json"
"""Written last by the generator into a dataset folder: what made it, and that it is complete."""
DATASET_VERSION = FORMAT_VERSION  # the marker and each split file carry the same version


def check_dataset(data: str | os.PathLike) -> dict[str, Any]:
    """Return a dataset folder's marker, refusing a folder that has none or an incomplete or foreign one.

    Raises:
        DatasetFormatError: one line naming the folder and what is wrong with it.
    """
    folder = Path(data)
    if not folder.is_dir():
        raise DatasetFormatError(f"{folder}: no such dataset folder")
    path = folder / DATASET_MARKER
    again = f"regenerate it: python -m tinav.data generate --out {folder} --force"
    if not path.is_file():
        raise DatasetFormatError(f"{path}: missing, so {folder} is not a complete tinav dataset (interrupted generation?); {again}")
    try:
        marker = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetFormatError(f"{path}: unreadable dataset marker ({e}); {again}") from None
    if not isinstance(marker, dict) or marker.get("complete") is not True:
        raise DatasetFormatError(f"{path}: the dataset is not marked complete; {again}")
    if marker.get("version") != DATASET_VERSION:
        raise DatasetFormatError(f"{path}: dataset format version {marker.get('version')!r}, this tinav reads {DATASET_VERSION}; {again}")
    return marker


def read_split(data: str | os.PathLike, split: str) -> tuple[list[Episode], Vocabulary]:
    """:func:`load_split` of ``split`` in the dataset folder ``data``, once :func:`check_dataset` accepts the folder.

    Raises:
        DatasetFormatError: one line naming the file, if it is missing or malformed, or the
            folder is not a complete dataset.
    """
    check_dataset(data)
    path = split_path(data, split)
    if not path.is_file():
        raise DatasetFormatError(f"{path}: no such split file (dataset {data}, split {split!r})")
    return load_split(path)


def load_split(
    path: str | os.PathLike, gt_path: str | os.PathLike | None = None, version: int | None = FORMAT_VERSION
) -> tuple[list[Episode], Vocabulary]:
    """Load ``{split}.json.gz`` (and its ``_gt`` file when it exists), validating every field.

    Args:
        path: the episodes file.
        gt_path: the ground-truth file; default: ``{split}_gt.json.gz`` beside ``path`` if present.
        version: the dataset format version required (``format_version``; 1 when absent), or
            None to read any.

    Raises:
        DatasetFormatError: naming the file, the episode id and the field.
    """
    path = Path(path)
    data = _read_json_gz(path)
    c = _Check(path)
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        c.fail(None, "episodes", "expected a JSON object with a list 'episodes'")
    found = data.get("format_version", 1)
    if version is not None and found != version:
        c.fail(
            None,
            "format_version",
            f"dataset format version {found!r}, expected {version}; regenerate it with `python -m tinav.data generate`",
        )
    vocab_d = data.get("instruction_vocab")
    if not isinstance(vocab_d, dict) or not isinstance(vocab_d.get("word_list"), list):
        c.fail(None, "instruction_vocab.word_list", "missing or not a list")
    try:
        vocab = Vocabulary(list(vocab_d["word_list"]))
    except ValueError as e:
        c.fail(None, "instruction_vocab.word_list", str(e))
    episodes = []
    seen = set()
    for k, e in enumerate(data["episodes"]):
        if not isinstance(e, dict):
            c.fail(f"#{k}", "", "expected an object")
        ep = e.get("episode_id", f"#{k}")
        if not isinstance(ep, int) or isinstance(ep, bool):
            c.fail(ep, "episode_id", f"expected an integer, got {ep!r}")
        if ep in seen:
            c.fail(ep, "episode_id", "duplicate id")
        seen.add(ep)
        traj = e.get("trajectory_id")
        if not isinstance(traj, int) or isinstance(traj, bool):
            c.fail(ep, "trajectory_id", f"expected an integer, got {traj!r}")
        scene_id = e.get("scene_id")
        if not isinstance(scene_id, str) or not scene_id:
            c.fail(ep, "scene_id", f"expected a non-empty string, got {scene_id!r}")
        start = c.vec(ep, e, "start_position", 3)
        rot = c.vec(ep, e, "start_rotation", 4)
        if abs(math.sqrt(sum(v * v for v in rot)) - 1.0) > 1e-3:
            c.fail(ep, "start_rotation", "quaternion is not unit length")
        ins = e.get("instruction")
        if not isinstance(ins, dict) or not isinstance(ins.get("instruction_text"), str):
            c.fail(ep, "instruction.instruction_text", "missing or not a string")
        if not ins["instruction_text"].strip():
            c.fail(ep, "instruction.instruction_text", "empty (an episode needs an instruction to follow)")
        toks = ins.get("instruction_tokens")
        if not (isinstance(toks, list) and all(isinstance(t, int) and 0 <= t < len(vocab) for t in toks)):
            c.fail(ep, "instruction.instruction_tokens", f"expected token ids in [0, {len(vocab)})")
        goal, radius = None, 3.0
        if "goals" in e:
            goals = e["goals"]
            if not (isinstance(goals, list) and goals and isinstance(goals[0], dict)):
                c.fail(ep, "goals", "expected a non-empty list of objects")
            goal = np.array(c.vec(ep, goals[0], "position", 3, "goals[0].position"))
            radius = goals[0].get("radius", 3.0)
            if not isinstance(radius, (int, float)) or radius <= 0:
                c.fail(ep, "goals[0].radius", f"expected a positive number, got {radius!r}")
        geo = None
        if "info" in e:
            info = e["info"]
            geo = info.get("geodesic_distance") if isinstance(info, dict) else None
            if not isinstance(geo, (int, float)) or not math.isfinite(geo) or geo < 0:
                c.fail(ep, "info.geodesic_distance", f"expected a non-negative number, got {geo!r}")
        ref = None
        if "reference_path" in e:
            rp = e["reference_path"]
            if not (isinstance(rp, list) and len(rp) >= 2):
                c.fail(ep, "reference_path", "expected a list of at least 2 points")
            ref = np.array([c.vec(ep, {"p": p}, "p", 3, f"reference_path[{i}]") for i, p in enumerate(rp)])
        extra = {k2: v for k2, v in e.items() if k2 not in _KNOWN}
        episodes.append(
            Episode(ep, traj, scene_id, np.array(start), rot, ins["instruction_text"], toks, goal, float(radius), geo, ref, extra=extra)
        )
    if gt_path is None:
        candidate = path.with_name(path.name.replace(".json.gz", "_gt.json.gz"))
        gt_path = candidate if candidate.exists() else None
    # A split with ground truth (a _gt file, or goals on any episode) is scored: an episode of it
    # without goals would be scored 0 on every metric and averaged in, so it is refused here.
    if gt_path is not None or any(e.goal_position is not None for e in episodes):
        lacking = next((e for e in episodes if e.goal_position is None), None)
        if lacking is not None:
            c.fail(lacking.episode_id, "goals", "missing, though the split has ground truth (every scored episode needs its goal)")
    if gt_path is not None:
        _attach_gt(Path(gt_path), episodes)
    return episodes, vocab


_KNOWN = {"episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "instruction", "goals", "info", "reference_path"}


def _attach_gt(path: Path, episodes: list[Episode]) -> None:
    gt = _read_json_gz(path)
    c = _Check(path)
    if not isinstance(gt, dict):
        c.fail(None, "", "expected an object mapping episode ids to ground truth")
    for e in episodes:
        g = gt.get(str(e.episode_id))
        if g is None:
            continue
        if not isinstance(g, dict):
            c.fail(e.episode_id, "", "expected an object")
        locs = g.get("locations")
        if not (isinstance(locs, list) and locs):
            c.fail(e.episode_id, "locations", "expected a non-empty list of points")
        e.gt_locations = np.array([c.vec(e.episode_id, {"p": p}, "p", 3, f"locations[{i}]") for i, p in enumerate(locs)])
        acts = g.get("actions")
        if not (isinstance(acts, list) and all(isinstance(a, int) and 0 <= a <= 3 for a in acts)):
            c.fail(e.episode_id, "actions", "expected a list of action ids in 0..3")
        e.gt_actions = acts


def save_split(path: str | os.PathLike, episodes: list[Episode], vocab: Vocabulary, with_gt: bool = True) -> None:
    """Write ``{split}.json.gz`` (and ``{split}_gt.json.gz`` if ``with_gt``), atomically.

    Without ``with_gt``, a ground-truth file left from an earlier save is removed, so that it is
    never attached to other episodes.
    """
    path = Path(path)
    if not path.name.endswith(".json.gz"):
        raise ValueError(f"{path}: a split file must be named '<split>.json.gz'")
    _write_json_gz(
        path, {"format_version": FORMAT_VERSION, "episodes": [e.to_dict() for e in episodes], "instruction_vocab": vocab.to_dict()}
    )
    gt_path = path.with_name(path.name.replace(".json.gz", "_gt.json.gz"))
    if not with_gt:
        gt_path.unlink(missing_ok=True)
    if with_gt:
        gt = {}
        for e in episodes:
            if e.gt_locations is None:
                continue
            acts = list(e.gt_actions or [])
            gt[str(e.episode_id)] = {
                "locations": [[float(v) for v in p] for p in e.gt_locations],
                "actions": acts,
                "forward_steps": sum(1 for a in acts if a == 1),
            }
        _write_json_gz(gt_path, gt)


FLOOR_TOLERANCE = 0.1
"""Metres: an episode's start and goal lie on the floor (y = 0), within a step's height."""


def check_episodes(episodes: list[Episode], scenes: SceneStore, source: str, radius: float = AGENT_RADIUS) -> None:
    """Check every episode against its house: start and goal on the floor, inside, on free floor, and the goal reachable.

    "Free" and "reachable" use the navigability grid's rule (a point snaps onto a free cell
    within 0.3 m; both ends in one connected component), so a goal inside furniture or in a
    closed-off pocket is refused here rather than giving an infinite navigation error later.
    One connected-components pass per house, so a whole split is checked in about the time its
    houses take to load.

    Raises:
        DatasetFormatError: naming ``source``, the episode id, the field and the reason.
    """
    by_scene: dict[str, list[Episode]] = {}
    for e in episodes:
        by_scene.setdefault(e.scene_id, []).append(e)
    for scene_id, group in by_scene.items():
        scene = scenes.get(scene_id)
        if scene.multifloor:
            _check_building_episodes(group, scene, source)
            continue
        for e in group:
            for name, p in (("start_position", e.start_position), ("goals[0].position", e.goal_position)):
                if p is None:
                    continue
                where = f"{source}: episode {e.episode_id} ({scene_id}): field {name!r} {[round(float(v), 3) for v in p]}"
                if not (0.0 <= p[0] <= scene.width and 0.0 <= p[2] <= scene.depth):
                    raise DatasetFormatError(f"{where} is outside the house ({scene.width:g} x {scene.depth:g} m)")
                if abs(p[1]) > FLOOR_TOLERANCE:
                    raise DatasetFormatError(f"{where} is not on the floor (y must be within {FLOOR_TOLERANCE} m of 0)")
        starts = np.stack([e.start_position for e in group])
        ok = reachable(scene, starts, starts, radius)
        if not ok.all():
            e = group[int(np.flatnonzero(~ok)[0])]
            raise DatasetFormatError(
                f"{source}: episode {e.episode_id} ({scene_id}): field 'start_position' {e.start_position.tolist()} is not on free floor"
            )
        with_goal = [e for e in group if e.goal_position is not None]
        if with_goal:
            goals = np.stack([e.goal_position for e in with_goal])
            ok = reachable(scene, np.stack([e.start_position for e in with_goal]), goals, radius)
            if not ok.all():
                e = with_goal[int(np.flatnonzero(~ok)[0])]
                raise DatasetFormatError(
                    f"{source}: episode {e.episode_id} ({scene_id}): field 'goals[0].position' {e.goal_position.tolist()} "
                    "cannot be reached from the start (inside geometry, or in another part of the house)"
                )


def _check_building_episodes(group: list[Episode], scene, source: str) -> None:
    """:func:`check_episodes` in a building: start and goal on one of its floors, free there, and the goal reachable."""
    for e in group:
        for name, p in (("start_position", e.start_position), ("goals[0].position", e.goal_position)):
            if p is None:
                continue
            where = f"{source}: episode {e.episode_id} ({scene.scene_id}): field {name!r} {[round(float(v), 3) for v in p]}"
            if not (0.0 <= p[0] <= scene.width and 0.0 <= p[2] <= scene.depth):
                raise DatasetFormatError(f"{where} is outside the building ({scene.width:g} x {scene.depth:g} m)")
            kind, level = locate(scene, p)
            if kind != "floor":
                floors = ", ".join(f"{lv.y:g}" for lv in scene.levels)
                raise DatasetFormatError(f"{where} is not on a floor (y must be within 1 mm of one of {floors})")
            if not level_grid(scene, level).is_free(p[0], p[2]):
                raise DatasetFormatError(f"{where} is not on free floor")
        if e.goal_position is not None and not np.isfinite(building_field(scene, e.goal_position).distance(e.start_position)):
            raise DatasetFormatError(
                f"{source}: episode {e.episode_id} ({scene.scene_id}): field 'goals[0].position' {e.goal_position.tolist()} "
                "cannot be reached from the start"
            )


class SceneStore:
    """Scenes by ``scene_id``: loaded from ``{scenes_dir}/{scene_id}.scene.json.gz``, or generated.

    Without a scenes folder, an id ``house_<seed>`` is generated from its seed (houses are
    deterministic per seed). Loaded scenes are kept for the life of the store.
    """

    def __init__(self, scenes_dir: str | os.PathLike | None = None):
        self.scenes_dir = Path(scenes_dir) if scenes_dir is not None else None
        self._scenes: dict[str, Any] = {}

    def get(self, scene_id: str):
        """Return the scene called ``scene_id``."""
        scene = self._scenes.get(scene_id)
        if scene is None:
            if self.scenes_dir is not None:
                scene = Scene.load(self.scenes_dir / f"{scene_id}.scene.json.gz")
            else:
                m = re.fullmatch(r"house_(\d+)", scene_id)
                if m is None:
                    raise DatasetFormatError(f"scene_id {scene_id!r}: no scenes folder given and not a generated id 'house_<seed>'")
                scene = generate_scene(int(m.group(1)))
            self._scenes[scene_id] = scene
        return scene

    def add(self, scene) -> None:
        """Register an in-memory scene under its ``scene_id``."""
        self._scenes[scene.scene_id] = scene
