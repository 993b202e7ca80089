"""Which paired comparisons change their verdict when the interval resamples seeds and paths instead of episodes.

Reads every ``compare`` file of FOLDER as committed at BASE (``git show``: the episode-level intervals) and as it is
now (seeds, then paths), and writes one row per file: the gap, both intervals, whether each excludes 0, and both sign
tests (episodes, paths). A verdict is the interval's sign: ``+`` (all above 0), ``-`` (all below) or ``0``.

Usage: python scripts/interval_verdicts.py [--base 0fbc981] [--folder results/analysis_v2] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path


def verdict(interval: list[float]) -> str:
    return "+" if interval[0] > 0 else "-" if interval[1] < 0 else "0"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="0fbc981", help="the commit whose compare files have the episode-level intervals")
    ap.add_argument("--folder", type=Path, default=Path("results/analysis_v2"))
    ap.add_argument("--out", type=Path, default=None, help="write the JSON here (it is always printed)")
    args = ap.parse_args()
    rows = []
    for path in sorted(args.folder.glob("*.json")):
        new = json.loads(path.read_text())
        if new.get("kind") != "compare":
            continue
        shown = subprocess.run(["git", "show", f"{args.base}:{path}"], capture_output=True, text=True)
        if shown.returncode != 0:
            continue  # a comparison the base commit did not have
        old = json.loads(shown.stdout)
        row = {"file": str(path), "delta_SR": new["delta_SR"], "delta_SPL": new["delta_SPL"]}
        for key in ("SR", "SPL"):
            o, n = old[f"delta_{key}_95"], new[f"delta_{key}_95"]
            row[key] = {"episodes": o, "seeds_then_paths": n, "verdict_episodes": verdict(o), "verdict_paths": verdict(n)}
            row[key]["changed"] = verdict(o) != verdict(n)
        row["sign_test_p_episodes"] = new["paired"]["sign_test_p"]
        row["sign_test_p_paths"] = new["paired_paths"]["sign_test_p"]
        rows.append(row)
    doc = {
        "base": args.base,
        "folder": str(args.folder),
        "rows": rows,
        "changed": [r["file"] for r in rows if r["SR"]["changed"] or r["SPL"]["changed"]],
    }
    text = json.dumps(doc, indent=1) + "\n"
    if args.out is not None:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.out)
    print(text, end="")


if __name__ == "__main__":
    main()
