"""The expert's replay on every split, from ``python -m tinav.data replay``'s JSON files, to the README.

Usage::

    python scripts/replay_table.py results/r2r_v2 [--readme docs/dataset.md] [--section replay-v2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tinav.data.generate import SPLITS
from tinav.io import replace_section, section_bounds

COLUMNS = ("episodes", "trajectory_length", "navigation_error", "success", "spl", "ndtw")

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--readme", type=Path, default=Path("docs/dataset.md"))
    ap.add_argument("--section", default="replay-v2")
    args = ap.parse_args()
    section_bounds(args.readme, args.section)
    files = [args.folder / f"replay_{s}.json" for s in SPLITS if (args.folder / f"replay_{s}.json").is_file()]
    if not files:
        raise SystemExit(f"{args.folder}: no replay_SPLIT.json files (write them with python -m tinav.data replay)")
    rows = [json.loads(f.read_text()) for f in files]
    lines = ["| split | " + " | ".join(COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = [str(r[c]) if isinstance(r[c], int) else f"{r[c]:.3f}" for c in COLUMNS]
        lines.append(f"| {r['split']} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    print(table)
    command = f"python scripts/replay_table.py {args.folder} --readme {args.readme} --section {args.section}"
    replace_section(args.readme, args.section, f"`{command}` (the files are `python -m tinav.data replay`'s):\n\n{table}")
