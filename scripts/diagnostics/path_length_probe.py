"""What sets how far a trained agent walks: the goal's distance, or the instruction's length?

``python scripts/diagnostics/path_length_probe.py DATA SPLIT OUT.json EVAL.json...``: for each eval file (``tinav.eval``'s rows),
over the split's episodes, the Pearson correlations of the agent's path length (TL) with the goal's geodesic distance
from the start and with the instruction's word count, each also partial on the other (a word count says how long the
route is only through the route, so an agent that follows the route has little left to take from the count once the
distance is known), the correlation of its number of decisions with the distance, and its SR in each third of the
episodes by distance. The expert's rows, if given, show what following the route gives.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from tinav.data import read_split
from tinav.io import atomic_write, strict_json


def partial(r_xy: float, r_xz: float, r_yz: float) -> float:
    """The correlation of x and y with z held fixed, from the three pairwise correlations."""
    return float((r_xy - r_xz * r_yz) / np.sqrt((1 - r_xz**2) * (1 - r_yz**2)))


def probe(data: Path, split: str, evals: list[Path]) -> dict:
    episodes = {e.episode_id: e for e in read_split(data, split)[0]}
    out = {"data": str(data), "split": split, "agents": []}
    for path in evals:
        doc = json.loads(path.read_text())
        rows = [r for r in doc["episodes"] if r["episode_id"] in episodes]
        if len(rows) < 3:
            raise SystemExit(f"{path}: fewer than 3 episodes of {split} in {data}")
        tl = np.array([r["trajectory_length"] for r in rows])
        steps = np.array([r["steps"] for r in rows], float)
        ok = np.array([r["success"] for r in rows]) > 0
        geo = np.array([episodes[r["episode_id"]].geodesic_distance for r in rows])
        words = np.array([len(episodes[r["episode_id"]].instruction_text.split()) for r in rows], float)
        r_tg, r_tw, r_wg = np.corrcoef(tl, geo)[0, 1], np.corrcoef(tl, words)[0, 1], np.corrcoef(words, geo)[0, 1]
        edges = np.quantile(geo, [1 / 3, 2 / 3])
        third = np.digitize(geo, edges)
        out["agents"].append(
            {
                "file": str(path),
                "name": doc.get("name"),
                "episodes": len(rows),
                "corr_tl_geodesic": float(r_tg),
                "corr_tl_words": float(r_tw),
                "corr_words_geodesic": float(r_wg),
                "partial_tl_geodesic_given_words": partial(r_tg, r_tw, r_wg),
                "partial_tl_words_given_geodesic": partial(r_tw, r_tg, r_wg),
                "corr_decisions_geodesic": float(np.corrcoef(steps, geo)[0, 1]),
                "geodesic_third_edges_m": [float(v) for v in edges],
                "sr_by_geodesic_third": [float(ok[third == k].mean()) for k in range(3)],
            }
        )
    return out


def main(argv: list[str]) -> None:
    if len(argv) < 4:
        raise SystemExit("usage: python scripts/diagnostics/path_length_probe.py DATA SPLIT OUT.json EVAL.json...")
    data, split, out, evals = Path(argv[0]), argv[1], Path(argv[2]), [Path(p) for p in argv[3:]]
    if not data.is_dir():
        raise SystemExit(f"{data}: no such dataset folder")
    for p in evals:
        if not p.is_file():
            raise SystemExit(f"{p}: no such eval file")
    doc = probe(data, split, evals)
    atomic_write(out, strict_json(doc, indent=1) + "\n")
    for a in doc["agents"]:
        print(
            f"{a['name']}: corr(TL, geodesic) {a['corr_tl_geodesic']:.3f} (given words {a['partial_tl_geodesic_given_words']:.3f}), "
            f"corr(TL, words) {a['corr_tl_words']:.3f} (given geodesic {a['partial_tl_words_given_geodesic']:.3f}), "
            f"SR by distance third {', '.join(f'{v:.3f}' for v in a['sr_by_geodesic_third'])}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
