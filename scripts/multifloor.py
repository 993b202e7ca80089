"""The multi-floor benchmark's report: agents' SR and SPL on paths that change floor and on those that do not.

Usage: python scripts/multifloor.py --data DATA_r2r_mf --split val_unseen EVAL.json... --out results/multifloor/summary.json
           [--readme docs/multifloor.md --section multifloor]

Each EVAL.json is a ``tinav.eval`` result on the split (its per-episode rows). A path changes floor when its start and
goal are more than 1 m apart in height (R2R-CE's definition). Intervals resample paths (trajectories), each path's
three instructions together, 2,000 times; with one seed an agent's interval is over paths only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from tinav.data import read_split
from tinav.io import atomic_write, markdown_table, replace_section, strict_json


def _interval(values: np.ndarray, groups: np.ndarray, rng: np.random.Generator, draws: int = 2000) -> list[float]:
    ids = np.unique(groups)
    by = {g: values[groups == g] for g in ids}
    means = [np.concatenate([by[g] for g in rng.choice(ids, len(ids))]).mean() for _ in range(draws)]
    return [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))]


def summarise(data: Path, split: str, evals: list[Path]) -> dict:
    episodes, _ = read_split(data, split)
    change = {e.episode_id: abs(e.goal_position[1] - e.start_position[1]) > 1.0 for e in episodes}
    path_of = {e.episode_id: e.trajectory_id for e in episodes}
    rows = []
    for f in evals:
        result = json.loads(Path(f).read_text())
        eps = result["episodes"]
        missing = [r["episode_id"] for r in eps if r["episode_id"] not in change]
        if missing:
            raise SystemExit(f"{f}: episode {missing[0]} is not in {data}/{split}")
        rng = np.random.default_rng(0)
        row = {"agent": result.get("name", Path(f).stem), "file": str(f)}
        for part, keep in (("all", lambda e: True), ("floor change", lambda e: change[e]), ("same floor", lambda e: not change[e])):
            sel = [r for r in eps if keep(r["episode_id"])]
            if not sel:
                continue
            sr = np.array([r["success"] for r in sel], dtype=float)
            spl = np.array([r["spl"] for r in sel], dtype=float)
            groups = np.array([path_of[r["episode_id"]] for r in sel])
            row[part] = {
                "episodes": len(sel),
                "SR": float(sr.mean()),
                "SR_95": _interval(sr, groups, rng),
                "SPL": float(spl.mean()),
                "SPL_95": _interval(spl, groups, rng),
            }
        rows.append(row)
    share = float(np.mean(list(change.values()))) if change else 0.0
    return {"kind": "multifloor", "data": str(data), "split": split, "episodes": len(episodes), "floor_change_share": share, "agents": rows}


def table(summary: dict) -> str:
    head = ["agent", "part", "episodes", "SR", "SR 95 % (paths)", "SPL", "SPL 95 % (paths)", "file"]
    body = []
    for row in summary["agents"]:
        for part in ("all", "floor change", "same floor"):
            if part in row:
                m = row[part]
                body.append(
                    [
                        row["agent"], part, str(m["episodes"]), f"{100 * m['SR']:.1f}",
                        "[{:.1f}, {:.1f}]".format(*(100 * v for v in m["SR_95"])), f"{100 * m['SPL']:.1f}",
                        "[{:.1f}, {:.1f}]".format(*(100 * v for v in m["SPL_95"])), f"`{row['file']}`",
                    ]
                )  # fmt: skip
    note = (
        f"{summary['split']} of `{summary['data']}`: {summary['episodes']} episodes, "
        f"{100 * summary['floor_change_share']:.1f} % of them change floor. Written by `python scripts/multifloor.py`."
    )
    return note + "\n\n" + "\n".join(markdown_table(head, body))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("evals", nargs="+", type=Path)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--readme", type=Path)
    ap.add_argument("--section", default="multifloor")
    args = ap.parse_args(argv)
    for f in args.evals:
        if not f.is_file():
            print(f"error: {f}: no such eval file", file=sys.stderr)
            return 2
    summary = summarise(args.data, args.split, args.evals)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(args.out, strict_json(summary, indent=1))
    if args.readme:
        replace_section(args.readme, args.section, table(summary))
    print(table(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
