"""Whether training runs' selection curves have settled (``python -m tinav.analysis curves``), from their ``log.jsonl``.

Per run: the selection SR and SPL per epoch, the epoch ``best.pt`` holds (the highest selection SPL, as
training picks it), and over the last third of the epochs the largest move of the SR between consecutive
epochs, its range and its mean, with the run's wall time (the sum of the epochs' ``seconds``, the
selection evaluations included).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tinav import cli


def curve_summary(rows: list[dict]) -> dict:
    """The settledness of one run's selection curve (see the module's ``curves``), from its log rows."""
    split = rows[0].get("select_split", "val_unseen")
    sr = [float(r[f"{split}_success"]) for r in rows]
    spl = [float(r[f"{split}_spl"]) for r in rows]
    n = len(rows)
    tail = list(range(n - max(2, (n + 2) // 3), n)) if n >= 2 else [0]  # the last third, at least two epochs
    moves = [abs(sr[i] - sr[i - 1]) for i in tail[1:]]
    best = max(range(n), key=lambda i: (spl[i], -i))  # ties: the first, as training keeps it
    return {
        "epochs": n,
        "select_split": split,
        "select_episodes": rows[0].get(f"{split}_episodes"),
        "SR": sr,
        "SPL": spl,
        "loss": [float(r["loss"]) for r in rows if "loss" in r],
        "best_epoch": int(rows[best]["epoch"]),
        "best_SR": sr[best],
        "best_SPL": spl[best],
        "last_third_epochs": [int(rows[tail[0]]["epoch"]), int(rows[tail[-1]]["epoch"])],
        "last_third_max_move": max(moves) if moves else 0.0,
        "last_third_range": [min(sr[i] for i in tail), max(sr[i] for i in tail)],
        "last_third_mean_SR": float(np.mean([sr[i] for i in tail])),
        "wall_hours": sum(float(r.get("seconds", 0.0)) for r in rows) / 3600,
    }


def curves(logs: list[Path]) -> dict:
    """The curve summary of every training log, by log file (one line naming the file and field of a bad one)."""
    out = {}
    for path in logs:
        cli.check_input_file(path, "LOGS")
    for path in logs:
        try:
            rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
        except ValueError as e:
            raise SystemExit(f"{path}: not a JSON-lines training log ({e})") from None
        if not rows:
            raise SystemExit(f"{path}: no epochs logged")
        if not all(isinstance(r, dict) for r in rows):
            raise SystemExit(f"{path}: not a training log (a line is not a JSON object)")
        split = rows[0].get("select_split", "val_unseen")
        for r in rows:
            need = ("epoch", f"{split}_success", f"{split}_spl")
            missing = [k for k in need if k not in r]
            if missing:
                raise SystemExit(f"{path}: field {missing[0]!r} missing from epoch {r.get('epoch', '?')}'s row")
            bad = [k for k in (*need, "loss", "seconds") if k in r and (isinstance(r[k], bool) or not isinstance(r[k], int | float))]
            if bad:
                raise SystemExit(f"{path}: field {bad[0]!r} of epoch {r.get('epoch', '?')}'s row is not a number")
        out[str(path)] = curve_summary(rows)
    return {"kind": "curves", "runs": out}
