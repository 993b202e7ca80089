"""Dataset command line.

Usage::

    python -m tinav.data generate --out DATA --preset small [--seed 0]
    python -m tinav.data stats DATA
    python -m tinav.data replay DATA --split val_unseen
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from tinav.data.episodes import DatasetFormatError, read_split, split_path
from tinav.data.generate import PRESETS, SPLITS, generate_dataset
from tinav.data.stats import split_stats
from tinav.envs import make_vec
from tinav.io import replace_section
from tinav.metrics import aggregate
from tinav.scene import SceneFormatError


@dataclass
class Generate:
    """Generate an R2R-CE-style dataset (train, val_seen, val_unseen, test) from procedural houses."""

    out: Path
    """Output folder (the R2R_VLNCE_v1-3 layout)."""
    preset: str = "small"
    """tiny (tests, seconds), small (make demo, minutes) or r2r (R2R-CE sized)."""
    seed: int = 0
    """Dataset seed: the same seed gives the same dataset."""
    workers: int | None = None
    """Worker processes (default: one per core)."""


@dataclass
class Stats:
    """Print a table of statistics per split, with the landmark-visibility checks."""

    data: Annotated[Path, tyro.conf.Positional]
    """Dataset folder."""
    json: bool = False
    """Print JSON instead of a table."""
    no_visibility: bool = False
    """Skip the (rendering) landmark-visibility checks."""
    readme: Path | None = None
    """Also write the table into this README's data section."""


@dataclass
class Replay:
    """Replay the expert's ground-truth actions in tinav/VLNCE-v0 and print the VLN-CE metrics."""

    data: Annotated[Path, tyro.conf.Positional]
    """Dataset folder."""
    split: str = "val_unseen"
    """Which split to replay."""
    num_envs: int = 8
    """Episodes replayed at a time."""


def _fmt(v) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def main(cmd: Generate | Stats | Replay) -> None:
    """Run one dataset command."""
    try:
        if isinstance(cmd, Generate):
            if cmd.preset not in PRESETS:
                raise SystemExit(f"--preset: unknown preset {cmd.preset!r}; choose from {', '.join(PRESETS)}")
            t = time.time()
            summary = generate_dataset(cmd.out, cmd.preset, cmd.seed, cmd.workers)
            print(
                json.dumps(
                    {"out": str(cmd.out), "preset": cmd.preset, "seed": cmd.seed, "episodes": summary, "seconds": round(time.time() - t, 1)}
                )
            )
        elif isinstance(cmd, Stats):
            rows = [split_stats(cmd.data, s, not cmd.no_visibility) for s in SPLITS if split_path(cmd.data, s).exists()]
            if not rows:
                raise SystemExit(f"{cmd.data}: no split files found (expected e.g. {cmd.data}/train/train.json.gz)")
            if cmd.json:
                print(json.dumps(rows, indent=1))
            else:
                keys = list(dict.fromkeys(k for r in rows for k in r))
                lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
                lines += ["| " + " | ".join(_fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
                table = "\n".join(lines)
                print(table)
                if cmd.readme is not None:
                    replace_section(cmd.readme, "data", f"`python -m tinav.data stats {cmd.data} --readme {cmd.readme}`:\n\n{table}")
        else:
            # The short form of ``python -m tinav.eval --agent replay``: the same actor, printed rather than written.
            from tinav.agent.actors import ReplayActor, rollout  # lazy: pulls torch, which generate and stats never need

            episodes = ReplayActor.playable(read_split(cmd.data, cmd.split)[0])
            if not episodes:
                raise SystemExit(f"{split_path(cmd.data, cmd.split)}: no ground-truth actions to replay ({cmd.split}_gt.json.gz)")
            if cmd.num_envs < 1:
                raise SystemExit(f"--num-envs must be >= 1, got {cmd.num_envs}")
            env = make_vec("tinav/VLNCE-v0", min(cmd.num_envs, len(episodes)), data=cmd.data, split=cmd.split, **ReplayActor.ENV)
            rows = rollout(env, [e.episode_id for e in episodes], ReplayActor(episodes), progress=True, desc=f"replay {cmd.split}")
            print(json.dumps({"split": cmd.split, **aggregate(rows)}, indent=1))
    except (DatasetFormatError, SceneFormatError) as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main(
        tyro.extras.subcommand_cli_from_dict(
            {"generate": Generate, "stats": Stats, "replay": Replay}, description="tinav datasets in the R2R-CE format."
        )
    )
    sys.stdout.flush()
