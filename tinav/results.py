"""Render the results table from eval JSON files: ``python -m tinav.results results/ [--readme README.md]``.

No number in the README's results table is typed by hand: each row comes from a file written by
``python -m tinav.eval``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

COLUMNS = ("TL", "NE", "nDTW", "SDTW", "OSR", "SR", "SPL")
PERCENT = {"nDTW", "SDTW", "OSR", "SR", "SPL"}


@dataclass
class Args:
    """Make the Markdown results table from eval JSON files."""

    folder: Annotated[Path, tyro.conf.Positional]
    """Folder of eval JSON files (searched recursively)."""
    readme: Path | None = None
    """Also write the table into this README's results section."""


def load_results(folder: Path) -> list[dict]:
    """Every eval result under ``folder`` (files with ``metrics`` and ``split``)."""
    out = []
    for path in sorted(folder.rglob("*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"{path}: not a JSON file ({e})") from None
        if isinstance(doc, dict) and "metrics" in doc and "split" in doc:
            doc["_path"] = str(path)
            out.append(doc)
    return out


def table(results: list[dict]) -> str:
    """One Markdown table per split; rates in percent, lengths in metres."""
    lines = []
    for split in sorted({r["split"] for r in results}):
        rows = [r for r in results if r["split"] == split]
        lines.append(f"**{split}**\n")
        lines.append("| agent | " + " | ".join(COLUMNS) + " | episodes | file |")
        lines.append("|---|" + "---|" * (len(COLUMNS) + 2))
        for r in sorted(rows, key=lambda r: r["name"]):
            cells = []
            for c in COLUMNS:
                v = r["metrics"].get(c)
                cells.append("–" if v is None else (f"{100 * v:.1f}" if c in PERCENT else f"{v:.2f}"))
            lines.append(f"| {r['name']} | " + " | ".join(cells) + f" | {len(r.get('episodes', []))} | `{r['_path']}` |")
        lines.append("")
    return "\n".join(lines)


def main(args: Args) -> str:
    """Print (and optionally write) the table."""
    results = load_results(args.folder)
    if not results:
        raise SystemExit(f"{args.folder}: no eval JSON files (write them with python -m tinav.eval)")
    text = table(results)
    print(text)
    if args.readme is not None:
        from tinav.readme import replace_section

        replace_section(args.readme, "results", f"`python -m tinav.results {args.folder} --readme {args.readme}`:\n\n{text}")
    return text


if __name__ == "__main__":
    main(tyro.cli(Args))
