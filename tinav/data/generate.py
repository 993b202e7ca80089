"""The R2R-CE-style dataset: room-to-room paths, expert trajectories, grounded instructions, splits.

Per trajectory (one house, one seeded generator):

1. **Path.** A goal and a few candidate starts are drawn on the navigability grid; the start whose
   geodesic distance is nearest a draw from the R2R-CE distribution (mean 8.9 m, 5-20 m) is kept
   if the shortest route crosses 2-5 rooms. The reference path is that route cut into 4-7 nodes:
   the start, the route's point in every doorway it passes (so turns happen at doorways), points along
   the route 1.5-3 m apart where the route bends, and the goal. Every straight segment between nodes is free.
2. **Expert.** A shortest-path follower with VLN-CE's actions walks the nodes in order in the
   real physics (collision, sliding) and stops within 0.5 m of the goal; its per-step positions
   and actions are the ground truth (``{split}_gt.json.gz``).
3. **What is visible.** The semantic sensor is rendered along the reference path (looking ahead,
   left and right) and in a panorama at the goal. Landmarks are chosen only among objects that
   cover enough pixels and stand near the path; the stop landmark is the one nearest the goal
   among those visible from it.
4. **Instructions.** The route becomes a sequence of events (exit/enter rooms, doors, turns with
   their real direction from the path geometry, landmarks passed on a side, the stop) that
   ``tinav.data.instructions`` turns into three different instructions.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tinav.data.episodes import DATASET_MARKER, DATASET_VERSION, Episode, Vocabulary, heading_to_quaternion, save_split
from tinav.data.floors import building_parts
from tinav.data.trajectories import BUILDING_OPTIONS, HOUSE_OPTIONS, MULTIFLOOR_OPTIONS, Trajectory, house_parts, make_house
from tinav.errors import InputError
from tinav.io import atomic_write

SPLITS = ("train", "val_seen", "val_unseen", "val_select", "test")


@dataclass(frozen=True)
class Preset:
    """Sizes of a dataset: houses per split, trajectories per split (3 instructions each), house options."""

    train_houses: int
    unseen_houses: int
    test_houses: int
    trajectories: dict[str, int]
    select_houses: int = 1
    house: dict = field(default_factory=lambda: dict(HOUSE_OPTIONS))


PRESETS: dict[str, Preset] = {
    "tiny": Preset(2, 1, 1, {"train": 4, "val_seen": 2, "val_unseen": 2, "val_select": 2, "test": 2}),
    "small": Preset(8, 3, 2, {"train": 60, "val_seen": 12, "val_unseen": 24, "val_select": 12, "test": 12}),
    # R2R-CE: 10,819 / 778 / 1,839 / 3,408 episodes on 61 / 53 (of the 61) / 11 / 18 scenes;
    # val_select (tinav's own, for choosing checkpoints) has 510 episodes on 8 more houses.
    "r2r": Preset(
        61, 11, 18, {"train": 3606, "val_seen": 259, "val_unseen": 613, "val_select": 170, "test": 1136}, 8, dict(BUILDING_OPTIONS)
    ),
    # Test data that reaches every branch of the instruction grammar (twins and their ordinals, left, right, slight
    # and around turns) in about 20 s: benchmark v2's buildings, few paths.
    "grammar": Preset(1, 2, 1, {"train": 4, "val_seen": 2, "val_unseen": 8, "val_select": 2, "test": 2}, 1, dict(BUILDING_OPTIONS)),
    # Buildings of two or three floors joined by stairs (the multi-floor issue): about 14 % of the paths change floor,
    # as on real R2R-CE val_unseen. val_unseen as big as r2r's; train smaller (training on it is optional).
    "r2r-mf": Preset(
        40, 11, 10, {"train": 1500, "val_seen": 100, "val_unseen": 613, "val_select": 170, "test": 300}, 8, dict(MULTIFLOOR_OPTIONS)
    ),
    "tiny-mf": Preset(2, 1, 1, {"train": 4, "val_seen": 2, "val_unseen": 4, "val_select": 2, "test": 2}, 1, dict(MULTIFLOOR_OPTIONS)),
}


def house_seeds(preset: Preset, seed: int) -> dict[str, list[int]]:
    """House seeds per split: train and val_seen share houses; the others are disjoint."""
    base = 1000 * (seed + 1)
    train = [base + k for k in range(preset.train_houses)]
    unseen = [base + 500 + k for k in range(preset.unseen_houses)]
    test = [base + 800 + k for k in range(preset.test_houses)]
    select = [base + 900 + k for k in range(preset.select_houses)]
    return {"train": train, "val_seen": train, "val_unseen": unseen, "val_select": select, "test": test}


# =============================================================================================
# The whole dataset
# =============================================================================================
def generate_dataset(
    out: Path, preset: str | Preset, seed: int = 0, workers: int | None = None, progress: bool = True, force: bool = False
) -> dict:
    """Generate every split of a preset as the folder ``out`` (the R2R_VLNCE_v1-3 layout), all or nothing.

    Everything is written into a fresh temporary folder beside ``out``, the marker
    (:data:`~tinav.data.episodes.DATASET_MARKER`: preset, seed, version, episodes) last, and the
    folder is then renamed into place. An interrupted run leaves ``out`` as it was, and
    loaders refuse a folder without a complete marker. An existing non-empty ``out`` is
    replaced as a whole with ``force``, else refused.

    Returns:
        A summary: episodes per split.

    Raises:
        InputError: a bad preset, seed or worker count, or an ``out`` that exists without ``force``.
    """
    # Through a symbolic link (a dataset kept on another disk): into its target, and the link stays.
    out = Path(os.path.realpath(out)) if Path(out).is_symlink() else Path(out)
    if isinstance(preset, str) and preset not in PRESETS:
        raise InputError(f"preset: unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed: must be an integer >= 0, got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers: must be an integer >= 1, got {workers!r}")
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(f"{out}: the folder exists and is not empty; pass --force to replace it as a whole")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        summary = _generate_into(tmp, preset, seed, workers, progress)
        marker = {
            "complete": True,
            "version": DATASET_VERSION,
            "preset": preset if isinstance(preset, str) else asdict(preset),
            "seed": seed,
        }
        atomic_write(tmp / DATASET_MARKER, json.dumps({**marker, "episodes": summary}, indent=1) + "\n")
        if out.is_dir() and any(out.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old / "data")
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)  # onto an empty folder too
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def _generate_into(out: Path, preset: str | Preset, seed: int, workers: int | None, progress: bool) -> dict:
    from tqdm import tqdm

    p = PRESETS[preset] if isinstance(preset, str) else preset
    houses = house_seeds(p, seed)
    scenes_dir = out / "scenes"
    scenes_dir.mkdir(parents=True, exist_ok=True)
    # One task per house: (house seed, its parts, options, scene path), each part (split, count,
    # seed). val_seen's episodes are in train's houses, so they are a second part of those tasks
    # and each house is built once.
    tasks: dict[int, tuple] = {}
    for si, split in enumerate(SPLITS):
        hs = houses[split]
        n = p.trajectories.get(split, 0)
        for k, h in enumerate(hs):
            count = n // len(hs) + (1 if k < n % len(hs) else 0)
            if count:
                if h not in tasks:
                    tasks[h] = (h, [], dict(p.house), str(scenes_dir / f"house_{h:06d}.scene.json.gz"))
                tasks[h][1].append((split, count, seed * 10 + si))
    jobs = [(h, tuple((c, sd) for _, c, sd in parts), opts, path) for h, parts, opts, path in tasks.values()]
    splits_of = [[sp for sp, _, _ in parts] for _, parts, _, _ in tasks.values()]
    workers = workers or min(mp.cpu_count(), len(jobs))
    parts_of = building_parts if p.house.get("multifloor") else house_parts
    done: list[list[list[Trajectory]]] = [[] for _ in jobs]
    bar = tqdm(total=len(jobs), desc="houses", unit="house", disable=not progress)
    if workers > 1:
        # Taichi does not survive fork: each worker is a fresh (spawned) interpreter. The biggest
        # tasks go first, so that no worker is left with a big one at the end while the others idle;
        # each part is seeded on its own, so the order changes no output.
        order = sorted(range(len(jobs)), key=lambda k: -sum(c for c, _ in jobs[k][1]))
        with mp.get_context("spawn").Pool(workers) as pool:
            for k, parts in zip(order, pool.imap(parts_of, [jobs[k] for k in order])):
                done[k] = parts
                bar.update()
    else:
        for k, job in enumerate(jobs):
            done[k] = parts_of(job)
            bar.update()
    bar.close()
    results: dict[str, list[Trajectory]] = {s: [] for s in SPLITS}
    for splits, parts in zip(splits_of, done, strict=True):
        for split, trajs in zip(splits, parts, strict=True):
            results[split].extend(trajs)

    # Vocabulary over every instruction, as R2R's is one fixed word list.
    vocab = Vocabulary.build([text for trajs in results.values() for t in trajs for text in t.instructions])
    for h in sorted({h for hs in houses.values() for h in hs}):
        path = scenes_dir / f"house_{h:06d}.scene.json.gz"
        if not path.exists():
            make_house(h, p.house).save(path)
    summary = {}
    for split in SPLITS:
        episodes = []
        eid = 1
        for tid, t in enumerate(results[split], start=1):
            for text, mentions in zip(t.instructions, t.landmarks):
                test = split == "test"
                ep = Episode(
                    episode_id=eid,
                    trajectory_id=tid,
                    scene_id=t.scene_id,
                    start_position=t.start,
                    start_rotation=heading_to_quaternion(t.heading),
                    instruction_text=text,
                    instruction_tokens=vocab.encode(text),
                    goal_position=None if test else t.goal,
                    geodesic_distance=None if test else t.geodesic,
                    reference_path=None if test else t.nodes,
                    gt_locations=None if test else t.locations,
                    gt_actions=None if test else t.actions,
                    extra={} if test else {"tinav": {"landmarks": mentions, "stop_landmark": t.stop_landmark, "rooms": t.rooms}},
                )
                episodes.append(ep)
                eid += 1
        save_split(out / split / f"{split}.json.gz", episodes, vocab, with_gt=split != "test")
        summary[split] = len(episodes)
    return summary
