"""How the blind bound falls as houses grow: the bound of `stats` on a few house kinds, to JSON and the README.

For each kind, ``--houses`` houses and ``--starts`` starts per house; a start is drawn uniformly on
the free floor or, where the kind says "as generated", as the dataset generator picks it (its
coarse band and blind-share tests, ``tinav.data.trajectories.generated_starts``), and its bound
is ``tinav.data.stats.blind_bound_at`` (400 goals, on the 5 cm grid, independent of the draws
the generator's test made). Writes ``results/bench/blind_bound_by_size.json`` and the README section between the
``blind`` markers.

Usage::

    python scripts/blind_bound_by_size.py [--houses 5] [--starts 8]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tinav.data.sample import SUCCESS_DISTANCE
from tinav.data.stats import blind_bound_at
from tinav.data.trajectories import BUILDING_OPTIONS, HOUSE_OPTIONS, generated_starts
from tinav.io import atomic_write, replace_section
from tinav.nav import distance_field
from tinav.scene import generate_scene

KINDS = {
    "v1 (6-9 rooms, 12-20 m²)": (HOUSE_OPTIONS, False),
    "v2 buildings, any start": (BUILDING_OPTIONS, False),
    "v2 buildings, starts as generated (r2r preset)": (BUILDING_OPTIONS, True),
    "bigger buildings (24-30 rooms, 26-34 m²), starts as generated": ({"min_rooms": 24, "max_rooms": 30, "room_area": (26.0, 34.0)}, True),
}


def measure(options: dict, filtered: bool, houses: int, starts: int, seed: int) -> dict:
    bounds, free, chance = [], [], []
    for h in range(houses):
        scene = generate_scene(seed + h, **options)
        grid = scene.navigability()
        area = float(grid.free.sum() * grid.resolution**2)
        rng = np.random.default_rng([seed, h])
        picks = generated_starts(scene, rng, starts) if filtered else [scene.sample_navigable(rng) for _ in range(starts)]
        for start in picks:
            bounds.append(blind_bound_at(scene, start, rng))
            d = distance_field(scene, start).values
            chance.append(float((d[np.isfinite(d)] < SUCCESS_DISTANCE).mean()))
        free.append(area)
    return {
        "houses": houses,
        "starts": len(bounds),
        "free_floor_m2_mean": round(float(np.mean(free)), 1),
        "blind_bound_mean": round(float(np.mean(bounds)), 3),
        "blind_bound_p90": round(float(np.percentile(bounds, 90)), 3),
        "chance_success_mean": round(float(np.mean(chance)), 3),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=5)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--out", type=Path, default=Path("results/bench/blind_bound_by_size.json"))
    ap.add_argument("--readme", type=Path, default=Path("docs/dataset.md"))
    args = ap.parse_args()
    rows = [{"houses_kind": k, **measure(o, f, args.houses, args.starts, args.seed)} for k, (o, f) in KINDS.items()]
    atomic_write(args.out, json.dumps({"rows": rows, "seed": args.seed}, indent=1) + "\n")
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    table = "\n".join(lines)
    print(table)
    command = f"python scripts/blind_bound_by_size.py --houses {args.houses} --starts {args.starts} --seed {args.seed}"
    replace_section(args.readme, "blind", f"`{command}` (`{args.out}`):\n\n{table}")
