"""Dataset command line.

Usage::

    python -m tinav.data generate --out DATA --preset small [--seed 0] [--force]
    python -m tinav.data stats DATA
    python -m tinav.data replay DATA --split val_unseen
"""

from __future__ import annotations

import runpy
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from tinav import cli
from tinav.data.episodes import split_path
from tinav.data.generate import PRESETS, SPLITS, generate_dataset
from tinav.data.stats import BLIND_STARTS, split_stats
from tinav.errors import InputError
from tinav.io import markdown_table, replace_section, section_bounds, strict_json


@dataclass
class Generate:
    """Generate an R2R-CE-style dataset (train, val_seen, val_unseen, test) from procedural houses."""

    out: Path
    """Output folder (the R2R_VLNCE_v1-3 layout)."""
    preset: str = "small"
    """tiny (tests, seconds), small (make demo, minutes), r2r (R2R-CE sized, benchmark v2), r2r-mf (buildings of 2-3
    floors joined by stairs) or tiny-mf."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Dataset seed (>= 0): the same seed gives the same dataset."""
    workers: Annotated[int | None, cli.at_least(1)] = None
    """Worker processes (>= 1; default: one per core)."""
    force: bool = False
    """Replace an existing non-empty --out as a whole (without it, such a folder is refused)."""


@dataclass
class Stats:
    """Print a table of statistics per split, with the landmark-visibility checks."""

    data: Annotated[Path, tyro.conf.Positional]
    """Dataset folder."""
    json: bool = False
    """Print JSON instead of a table."""
    no_visibility: bool = False
    """Skip the (rendering) landmark-visibility checks."""
    splits: tuple[str, ...] = SPLITS
    """Which splits to summarise (those present; default: all)."""
    blind_starts: Annotated[int, cli.at_least(0)] = BLIND_STARTS
    """Trajectories the blind bound is averaged over, evenly spread (0: leave the bound out; it costs ~2 s each)."""
    readme: Path | None = None
    """Also write the table into this README's section (with --json too)."""
    section: str = "data"
    """Which README section --readme replaces (between <!-- NAME:start --> and <!-- NAME:end -->)."""


@dataclass
class Replay:
    """Replay the expert's ground-truth actions in tinav/VLNCE-v0 and print the VLN-CE metrics (``tinav.eval --agent replay``)."""

    data: Annotated[Path, tyro.conf.Positional]
    """Dataset folder."""
    split: str = "val_unseen"
    """Which split to replay."""
    num_envs: Annotated[int, cli.at_least(1)] = 8
    """Episodes replayed at a time."""


def _fmt(v) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def main(cmd: Generate | Stats | Replay) -> None:
    """Run one dataset command (its flags and output paths are checked first)."""
    cli.check_flags(cmd)
    if isinstance(cmd, Generate):
        if cmd.preset not in PRESETS:
            raise SystemExit(f"--preset: unknown preset {cmd.preset!r}; choose from {', '.join(PRESETS)}")
        cli.check_output_folder(cmd.out, "--out")
        if cmd.out.is_dir() and any(cmd.out.iterdir()) and not cmd.force:
            raise InputError(f"--out {cmd.out}: the folder exists and is not empty; pass --force to replace it as a whole")
        t = time.time()
        summary = generate_dataset(cmd.out, cmd.preset, cmd.seed, cmd.workers, force=cmd.force)
        print(
            strict_json(
                {"out": str(cmd.out), "preset": cmd.preset, "seed": cmd.seed, "episodes": summary, "seconds": round(time.time() - t, 1)}
            )
        )
    elif isinstance(cmd, Stats):
        if cmd.readme is not None:
            section_bounds(cmd.readme, cmd.section)  # before the statistics: a README without the section fails at once
            cli.check_output_file(cmd.readme, "--readme")
        unknown = [s for s in cmd.splits if s not in SPLITS]
        if unknown:
            raise InputError(f"--splits: unknown split {unknown[0]!r}; choose from {', '.join(SPLITS)}")
        found = [s for s in SPLITS if s in cmd.splits and split_path(cmd.data, s).exists()]
        if not found:
            raise SystemExit(f"{cmd.data}: no split files found (expected e.g. {cmd.data}/train/train.json.gz)")
        rows = [split_stats(cmd.data, s, not cmd.no_visibility, cmd.blind_starts) for s in found]
        rows = [r for r in rows if r["episodes"]] or rows  # a subset of a preset leaves some splits empty
        keys = list(dict.fromkeys(k for r in rows for k in r))
        table = "\n".join(markdown_table(keys, ([_fmt(r.get(k, "")) for k in keys] for r in rows)))
        print(strict_json(rows, indent=1) if cmd.json else table)
        if cmd.readme is not None:
            command = shlex.join(["python", "-m", "tinav.data", *(a for a in sys.argv[1:] if a != "--json")])
            replace_section(cmd.readme, cmd.section, f"`{command}`:\n\n{table}")
    else:
        # A thin alias of ``python -m tinav.eval --agent replay`` (the same actor and rows), printing the summary
        # and writing no file; run by name, as the other aliases, so the data layer imports nothing above it.
        argv = ["--agent", "replay", "--data", str(cmd.data), "--split", cmd.split, "--num-envs", str(cmd.num_envs), "--out", "-"]
        sys.argv = ["python -m tinav.eval", *argv]
        runpy.run_module("tinav.eval", run_name="__main__", alter_sys=True)


COMMANDS = {"generate": Generate, "stats": Stats, "replay": Replay}

if __name__ == "__main__":
    cli.run(main, COMMANDS, description="tinav datasets in the R2R-CE format.")
