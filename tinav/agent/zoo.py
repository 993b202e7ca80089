r"""The trained agents shipped with tinav as package data: ``python -m tinav.agent.zoo {list,ship}``.

A shipped agent is an agent-only checkpoint in ``tinav/agent/weights/NAME.pt``: the policy, its
frozen RGB encoder and its waypoint predictor, with the run's config, and no optimizer state. It
is plain data, read with ``weights_only=True`` like every checkpoint (:func:`tinav.agent.checkpoint.load_agent`).
``weights/agents.json`` records, for each name, the file's SHA-256, the run it was taken from
(checkpoint, epoch, training seed, commit) and the metrics of its committed evals, so a number in
the README can be traced to the file that made it::

    python -m tinav.agent.zoo list
    python -m tinav.agent.zoo ship --name graph-cma-r2r --checkpoint runs/RUN/best.pt \
        --eval results/r2r_v2/val_unseen/RUN_s0.json results/r2r_v2/val_seen/RUN_s0.json

``tinav.demo`` and ``tinav.eval`` take a shipped name as ``--agent NAME``, with no training.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from tinav import cli
from tinav.io import atomic_torch_save, atomic_write, commit_id, markdown_table, replace_section, sha256_file, strict_json

MODELS = {"graph-cma-r2r": "graph-cma", "bg-cma-r2r": "bg-cma"}
"""The shipped agents, in the order ``list`` shows them, and the model each name must hold: the one place they are named."""
SHIPPED: tuple[str, ...] = tuple(MODELS)
ShippedName = Literal[SHIPPED]  # the flag's choices, from the same names
WEIGHTS = Path(__file__).resolve().parent / "weights"
MANIFEST = "agents.json"
MAX_BYTES = 20_000_000
"""A shipped file's size limit (the comparison issue's 'at most about 20 MB')."""


def manifest(folder: Path = WEIGHTS) -> dict[str, dict]:
    """The manifest of ``folder`` (``{name: record}``); empty if there is none."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
    except ValueError as e:
        raise SystemExit(f"{path}: not JSON ({e})") from None
    if not isinstance(doc, dict) or not all(isinstance(v, dict) for v in doc.values()):
        raise SystemExit(f"{path}: expected {{name: record}}")
    return doc


def shipped_checkpoint(name: str, folder: Path = WEIGHTS) -> Path:
    """The file of shipped agent ``name``, checked against its manifest record (a one-line ``SystemExit`` otherwise)."""
    if name not in SHIPPED:
        raise SystemExit(f"--agent {name}: not a shipped agent (shipped: {', '.join(SHIPPED)})")
    record = manifest(folder).get(name)
    path = Path(folder) / f"{name}.pt"
    if record is None or not path.is_file():
        raise SystemExit(f"--agent {name}: not shipped in this install ({path} or its entry in {MANIFEST} is missing)")
    if sha256_file(path) != record.get("sha256"):
        raise SystemExit(f"{path}: its SHA-256 does not match {Path(folder) / MANIFEST} (a corrupt or partial copy; reinstall tinav)")
    return path


# ---------------------------------------------------------------------------------------------
# Shipping a trained run
# ---------------------------------------------------------------------------------------------
def _eval_metrics(path: Path, checkpoint: Path) -> dict:
    """The split, episode count and metrics of an eval of ``checkpoint`` (refused if it evaluated another file)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"--eval {path}: not a readable eval JSON ({type(e).__name__})") from None
    if not isinstance(doc, dict) or doc.get("partial") or "metrics" not in doc or "episodes" not in doc:
        raise SystemExit(f"--eval {path}: not a complete tinav.eval result")
    evaluated = (doc.get("config") or {}).get("checkpoint")
    if evaluated is None or Path(evaluated).resolve() != Path(checkpoint).resolve():
        raise SystemExit(f"--eval {path}: evaluates {evaluated}, not --checkpoint {checkpoint}")
    return {
        "file": str(path),
        "split": doc.get("split"),
        "episodes": len(doc["episodes"]),
        "commit": doc.get("commit"),
        "metrics": doc["metrics"],
    }


def ship(name: str, checkpoint: Path, evals: list[Path], folder: Path = WEIGHTS) -> dict:
    """Write ``checkpoint``'s agent as shipped agent ``name`` into ``folder`` and record it in the manifest.

    Returns:
        The manifest record.
    """
    from tinav.agent.checkpoint import read_checkpoint, tensor_checksum  # lazy: torch

    ck = read_checkpoint(checkpoint)
    model = ck["config"]["model"]
    if model != MODELS[name]:
        raise SystemExit(f"--checkpoint {checkpoint}: holds a {model} model, and {name} ships a {MODELS[name]}")
    results = [_eval_metrics(p, checkpoint) for p in evals]
    doc = manifest(folder)  # a bad manifest is refused before anything is written
    out = Path(folder) / f"{name}.pt"
    staged = out.with_name(f".{out.name}.staged")  # the shipped file is replaced only once the new one passes
    slim = {k: ck[k] for k in ("agent", "epoch", "best_spl", "config", "world_size") if k in ck}
    slim["checksum"] = tensor_checksum(ck["agent"], None)  # of what it keeps: the optimizer stays behind
    try:
        atomic_torch_save(slim, staged)
        size = staged.stat().st_size
        if size > MAX_BYTES:
            raise SystemExit(f"--checkpoint {checkpoint}: its agent takes {size / 1e6:.1f} MB, over the {MAX_BYTES / 1e6:.0f} MB limit")
        record = {
            "model": model,
            "sha256": sha256_file(staged),
            "bytes": size,
            "source": str(checkpoint),
            "epoch": ck.get("epoch"),
            "train_seed": ck["config"].get("seed"),
            "shipped_at_commit": commit_id(),
            "evals": results,
        }
        os.replace(staged, out)
    finally:
        staged.unlink(missing_ok=True)
    doc[name] = record
    atomic_write(Path(folder) / MANIFEST, strict_json({k: doc[k] for k in sorted(doc, key=_order)}, indent=1) + "\n")
    return record


def summary(record: dict) -> dict:
    """What ``list`` shows of a manifest record: the model, its size, its source and each split's SR and SPL."""
    splits = {e["split"]: {k: round(e["metrics"][k], 3) for k in ("SR", "SPL") if k in e["metrics"]} for e in record.get("evals", [])}
    return {"model": record.get("model"), "MB": round(record.get("bytes", 0) / 1e6, 1), "source": record.get("source"), **splits}


def _order(name: str) -> int:
    return SHIPPED.index(name) if name in SHIPPED else len(SHIPPED)


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
@dataclass
class List:
    """List the shipped agents: model, size, source run and the metrics of their evals."""

    readme: Path | None = None
    """Also write them as a table into this README's ``shipped`` section."""


def readme_table(doc: dict[str, dict]) -> str:
    """The Markdown table of the shipped agents (``list --readme``)."""
    header = ["agent", "model", "MB", "source run", "epoch", "val_unseen SR", "val_unseen SPL", "val_seen SR", "val_seen SPL"]
    rows = []
    for name, r in doc.items():
        s = summary(r)
        cells = [f"{100 * s.get(sp, {}).get(k, float('nan')):.1f}" for sp in ("val_unseen", "val_seen") for k in ("SR", "SPL")]
        rows.append([f"`{name}`", s["model"], s["MB"], f"`{s['source']}`", r.get("epoch"), *cells])
    return "\n".join(["`python -m tinav.agent.zoo list --readme README.md`:", "", *markdown_table(header, rows)]) + "\n"


@dataclass
class Ship:
    """Copy a trained run's agent (no optimizer state) into the package as a shipped agent, with its evals' metrics."""

    name: ShippedName
    """The shipped name; it must match the checkpoint's model."""
    checkpoint: Path
    """The run's checkpoint (``best.pt``)."""
    eval: list[Path] = field(default_factory=list)
    """``tinav.eval`` results of this checkpoint, one per split."""


def main(cmd: List | Ship) -> dict:
    """Run the subcommand and print its JSON."""
    if isinstance(cmd, Ship):
        cli.check_input_file(cmd.checkpoint, "--checkpoint")
        for p in cmd.eval:
            cli.check_input_file(p, "--eval")
        out = {cmd.name: ship(cmd.name, cmd.checkpoint, cmd.eval)}
    else:
        if cmd.readme is not None:
            cli.check_input_file(cmd.readme, "--readme")
        doc = manifest()
        out = {name: summary(r) for name, r in doc.items()}
        if cmd.readme is not None:
            replace_section(cmd.readme, "shipped", readme_table(doc))
    print(strict_json(out, indent=1))
    return out


if __name__ == "__main__":
    cli.run(main, {"list": List, "ship": Ship}, description="The trained agents shipped with tinav.")
