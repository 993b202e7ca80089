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

from tinav import cli
from tinav.agent.registry import MODELS
from tinav.io import markdown_table, replace_section, section_bounds

COLUMNS = ("TL", "NE", "nDTW", "SDTW", "OSR", "SR", "SPL")
PERCENT = {"nDTW", "SDTW", "OSR", "SR", "SPL"}


@dataclass
class Args:
    """Make the Markdown results table from eval JSON files."""

    folder: Annotated[Path, tyro.conf.Positional]
    """Folder of eval JSON files (searched recursively)."""
    readme: Path | None = None
    """Also write the table into this README's section."""
    section: str = "results"
    """Which README section --readme replaces (between <!-- NAME:start --> and <!-- NAME:end -->)."""


def json_documents(folder: Path, keep) -> list[tuple[Path, dict]]:
    """``(path, document)`` of every JSON object under ``folder`` for which ``keep(document)`` holds, by path.

    Raises:
        SystemExit: naming a file that is not JSON.
    """
    out = []
    for path in sorted(folder.rglob("*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"{path}: not a JSON file ({e})") from None
        if isinstance(doc, dict) and keep(doc):
            out.append((path, doc))
    return out


def load_results(folder: Path) -> list[dict]:
    """Every eval result under ``folder`` (files with ``metrics`` and ``split``).

    Raises:
        SystemExit: naming a partial result (an evaluation that stopped at a failed episode).
    """
    docs = json_documents(folder, lambda doc: "metrics" in doc and "split" in doc)
    for path, doc in docs:
        if doc.get("partial"):
            raise SystemExit(f"{path}: a partial evaluation ({doc.get('error')}); rerun it with python -m tinav.eval, or remove it")
    return [{**doc, "_path": str(path)} for path, doc in docs]


def _groups(results: list[dict], split: str) -> dict[str, list[dict]]:
    """Results of ``split`` by name: the runs of one agent with different training seeds share a name."""
    out: dict[str, list[dict]] = {}
    for r in results:
        if r["split"] == split:
            group = out.setdefault(r["name"], [])
            twin = next((g for g in group if g.get("train_seed") == r.get("train_seed")), None)
            if twin is not None:
                raise SystemExit(
                    f"{r['_path']}: same name, split and training seed as {twin['_path']} ({r['name']!r}); give one --name or remove one"
                )
            group.append(r)
    return out


def _cell(docs: list[dict], column: str) -> str:
    vals = [d["metrics"].get(column) for d in docs]
    vals = [v for v in vals if v is not None]
    if not vals:
        return "–"
    scale = 100.0 if column in PERCENT else 1.0
    mean = scale * sum(vals) / len(vals)
    text = f"{mean:.1f}" if column in PERCENT else f"{mean:.2f}"
    if len(vals) > 1:
        spread = scale * (max(vals) - min(vals)) / 2
        text += f" ± {spread:.1f}" if column in PERCENT else f" ± {spread:.2f}"
    return text


# The paper's Table 1 rows, in its order (the waypoint baselines and the expert bound it).
TABLE1 = (
    "random",
    "forward",
    "cma",
    "law",
    "sasra",
    "waypoint-models",
    "bg-cma",
    "graph-cma",
    "graph-cma (fixed ERG)",
    "graph-cma+",
    "expert",
)


def table(results: list[dict], names=None, exclude=(), title: str = "") -> str:
    """One Markdown table per split; rates in percent, lengths in metres.

    Runs of one agent with several training seeds (the same name) are one row: the mean, ± half
    the range over the seeds, and the number of seeds. ``names`` picks the rows and their order
    (default: every name, sorted); ``exclude`` drops rows.
    """
    lines = []
    for split in sorted({r["split"] for r in results}):
        groups = _groups(results, split)
        order = [n for n in (names if names is not None else sorted(groups)) if n in groups and n not in exclude]
        if not order:
            continue
        lines.append(f"**{title}{split}**\n")
        rows = []
        for name, docs in ((n, groups[n]) for n in order):
            files = ", ".join(f"`{d['_path']}`" for d in docs)
            episodes = "/".join(sorted({str(len(d.get("episodes", []))) for d in docs}))
            rows.append([name, *(_cell(docs, c) for c in COLUMNS), len(docs), episodes, files])
        lines += markdown_table(["agent", *COLUMNS, "seeds", "episodes", "files"], rows)
        lines.append("")
    return "\n".join(lines)


ERG_PAIRS = tuple((spec.erg_of, name) for name, spec in MODELS.items() if spec.erg_of)  # Table 3: each model and its +ERG
# Table 3's rows: the models' pairs, and Graph-CMA with the ERG's fixed design (a row name: the ERG issue's runs).
TABLE3_PAIRS = ERG_PAIRS + (("bg-cma", "graph-cma (fixed ERG)"),)


def erg_table(results: list[dict], split: str = "val_unseen") -> str:
    """The paper's Table 3: SR and SPL of each agent without and with the ERG, and the gains (points)."""
    groups = _groups(results, split)
    rows = []
    for base, erg in TABLE3_PAIRS:
        if base not in groups or erg not in groups:
            continue

        def mean(docs, c):
            vals = [d["metrics"].get(c) for d in docs if d["metrics"].get(c) is not None]
            return 100.0 * sum(vals) / len(vals) if vals else float("nan")

        b, e = groups[base], groups[erg]
        d_sr, d_spl = mean(e, "SR") - mean(b, "SR"), mean(e, "SPL") - mean(b, "SPL")
        rows.append([base, _cell(b, "SR"), _cell(b, "SPL"), erg, _cell(e, "SR"), _cell(e, "SPL"), f"{d_sr:+.1f}", f"{d_spl:+.1f}"])
    header = ["agent", "SR", "SPL", "+ ERG", "SR", "SPL", "ΔSR", "ΔSPL"]
    return "\n".join(markdown_table(header, rows)) + "\n" if rows else ""


def main(args: Args) -> str:
    """Print (and optionally write) the table."""
    if not args.folder.is_dir():
        raise SystemExit(f"{args.folder}: no such folder")
    if args.readme is not None:
        section_bounds(args.readme, args.section)
    results = load_results(args.folder)
    if not results:
        raise SystemExit(f"{args.folder}: no eval JSON files (write them with python -m tinav.eval)")
    text = table(results, names=TABLE1, title="Table 1, ")
    erg = erg_table(results)
    if erg:
        text += f"\n**Table 3: with and without the ERG (val_unseen)**\n\n{erg}"
    rest = table(results, exclude=TABLE1, title="Ablations and other agents, ")
    if rest:
        text += "\n" + rest
    print(text)
    if args.readme is not None:
        flag = "" if args.section == "results" else f" --section {args.section}"
        replace_section(args.readme, args.section, f"`python -m tinav.results {args.folder} --readme {args.readme}{flag}`:\n\n{text}")
    return text


if __name__ == "__main__":
    cli.run(main, Args)
