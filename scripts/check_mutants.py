"""Mutation check (issues 19, 40 and 43): each mutant below must make its test file(s) fail.

For each mutant the checkout (tinav/, kernels/, envs/, tests/ and pyproject.toml) is copied to a temporary folder, one
exact piece of text is replaced there, and pytest runs the named test files with ``-x -q`` under this interpreter
(``sys.executable``) with ``PYTHONPATH`` set to the copy. A failing run means the mutant was caught. The same test
files must pass on an unmutated copy first (the baseline); the checkout itself is never edited.

Prints a JSON list of ``{mutant, test, caught, seconds, failed}`` (``failed``: the first failing test; the baseline
rows first, ``caught`` false when they pass) and exits non-zero if the baseline fails or any mutant survives.

Usage: ``python scripts/check_mutants.py [--only NAME ...] [--out results/robustness/mutants.json]``
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import tyro

ROOT = Path(__file__).resolve().parents[1]
COPIED = ("tinav", "kernels", "envs", "tests", "pyproject.toml")


@dataclass(frozen=True)
class Mutant:
    """One edit of the code and the test files that must fail on it."""

    name: str
    """What the mutant breaks."""
    file: str
    """The edited file, relative to the checkout."""
    old: str
    """Text that occurs exactly once in ``file``."""
    new: str
    """Its replacement."""
    tests: tuple[str, ...]
    """Test files or test ids (relative to the checkout) that must catch the mutant."""


MUTANTS = (
    Mutant(
        "sliding reflects the motion off the wall",
        "tinav/sim.py",
        "slide[k] = rem[k] - min(float(rem[k] @ normal), 0.0) * normal",
        "slide[k] = rem[k] - 2.0 * min(float(rem[k] @ normal), 0.0) * normal",
        ("tests/test_sim.py",),
    ),
    Mutant("sliding makes one pass", "tinav/sim.py", "for _ in range(2):", "for _ in range(1):", ("tests/test_sim.py",)),
    Mutant(
        "collision grows the x faces by 1.5 r",
        "kernels/collision.py",
        "_rect_entry(lx, lz, ldx, ldz, hx + radius, hz)",
        "_rect_entry(lx, lz, ldx, ldz, hx + 1.5 * radius, hz)",
        ("tests/kernels/test_collision.py",),
    ),
    Mutant(
        "NMS without the angle wrap-around",
        "tinav/agent/waypoints.py",
        "ks = np.arange(k - angle_radius, k + angle_radius + 1) % NUM_ANGLES",
        "ks = np.arange(max(k - angle_radius, 0), min(k + angle_radius + 1, NUM_ANGLES))",
        ("tests/agent/test_waypoints.py",),
    ),
    Mutant(
        "NMS without suppression along distance",
        "tinav/agent/waypoints.py",
        "i0, i1 = max(i - distance_radius, 0), min(i + distance_radius + 1, NUM_DISTANCES)",
        "i0, i1 = i, i + 1",
        ("tests/agent/test_waypoints.py",),
    ),
    Mutant(
        "nDTW de-duplication drops moves under 0.3 m",
        "tinav/metrics.py",
        "keep[1:] = np.any(points[1:] != points[:-1], axis=1)",
        "keep[1:] = np.linalg.norm(points[1:] - points[:-1], axis=1) >= 0.3",
        ("tests/test_metrics.py",),
    ),
    Mutant(
        "L_G pairs are the first 64",
        "tinav/agent/erg.py",
        "pairs = pairs[np.sort(rng.choice(len(pairs), max_pairs, replace=False))]",
        "pairs = pairs[:max_pairs]",
        ("tests/agent/test_erg.py",),
    ),
    Mutant(
        "renderer rounds a side face's top row",
        "kernels/raycast.py",
        "lo = ti.max(ti.cast(ti.ceil(_row_of((y1 - cy) / f_in, tan_v, H)), ti.i32), 0)",
        "lo = ti.max(ti.cast(ti.round(_row_of((y1 - cy) / f_in, tan_v, H)), ti.i32), 0)",
        ("tests/kernels/test_render.py",),
    ),
    Mutant(
        "CMA's ablate_depth keeps the depth",
        "tinav/agent/cma.py",
        "flags = (policy.ablate_instruction, policy.ablate_rgb, policy.ablate_depth)",
        "flags = (policy.ablate_instruction, policy.ablate_rgb, False)",
        ("tests/agent/test_cma.py",),
    ),
    # The ERG issue: its anchor and its mask, and the trust issue's schedule-sampling beta.
    Mutant(
        "the ERG's anchor dropped",
        "tinav/agent/erg.py",
        "h = h + torch.diag_embed(x[..., 2])",
        "h = h + 0.0 * torch.diag_embed(x[..., 2])",
        ("tests/agent/test_erg_design.py",),
    ),
    Mutant(
        "Graph-CMA's object mask dropped",
        "tinav/agent/policy.py",
        "object_mask = detected if self.object_mask else None",
        "object_mask = None",
        ("tests/agent/test_erg_design.py",),
    ),
    Mutant(
        "BG-CMA's beta schedule one step late",
        "tinav/agent/oracles.py",
        "return 0.75 ** (epoch // 5 + 1)",
        "return 0.75 ** (epoch // 5)",
        ("tests/agent/test_cma.py",),
    ),
    # The trust issue's other five: each caught by the test named for its property.
    Mutant(
        "the instructions' left and right swapped",
        "tinav/data/trajectories.py",
        'side = "left" if delta > 0 else "right"',
        'side = "left" if delta < 0 else "right"',
        ("tests/data/test_grammar.py",),
    ),
    Mutant(
        "the twin ordinal off by one",
        "tinav/data/trajectories.py",
        "order = twins_passed + 1",
        "order = twins_passed",
        ("tests/data/test_grammar.py",),
    ),
    Mutant(
        "HFOV taken in degrees in the free-space cut",
        "tinav/agent/candidates.py",
        "tan_h = math.tan(math.radians(camera.hfov) / 2)",
        "tan_h = math.tan(camera.hfov / 2)",
        ("tests/agent/test_decision.py::test_observed_reach_of_a_narrow_post_blocks_only_the_headings_near_its_bearing",),
    ),
    Mutant(
        "an idle env overwrites a finished episode's row",
        "tinav/agent/actors.py",
        "for i in np.flatnonzero(ended & queued):",
        "for i in np.flatnonzero(ended):",
        ("tests/agent/test_actors.py",),
    ),
    Mutant(
        "the camera 1.5 m high",
        "envs/core.py",
        "    sensor_height: float = 1.25",
        "    sensor_height: float = 1.5",
        ("tests/envs/test_envs.py::test_the_camera_is_1_25_m_above_the_floor_it_sees",),
    ),
)


@dataclass
class Args:
    """Options of the mutation check."""

    only: list[str] = field(default_factory=list)
    """Run only the mutants with these names (default: all)."""
    out: Path | None = None
    """Also write the JSON list here."""


def _copy(dest: Path) -> None:
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", ".pytest_cache"))
        else:
            shutil.copy2(src, dest / name)
    # pyproject maps kernels/ and envs/ into the package; in a plain copy on PYTHONPATH that mapping
    # is the editable install's, which points at the checkout (unmutated): link them in the copy.
    for sub in ("kernels", "envs"):
        link = dest / "tinav" / sub
        if not link.exists():
            link.symlink_to(Path("..") / sub)


def _pytest(where: Path, tests: tuple[str, ...]) -> tuple[bool, float, str | None]:
    """Whether pytest passes the test files in the copy ``where``, the seconds it took and the first failing test."""
    env = {**os.environ, "PYTHONPATH": str(where), "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
        cwd=where,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    seconds = round(time.perf_counter() - t0, 1)
    tail = run.stdout.strip().splitlines()[-1:] or ["(no output)"]
    print(f"  {' '.join(tests)}: rc {run.returncode} in {seconds} s: {tail[0]}", file=sys.stderr)
    failed = [line.split()[1] for line in run.stdout.splitlines() if line.startswith(("FAILED ", "ERROR "))]
    return run.returncode == 0, seconds, failed[0] if failed else None


def _apply(copy: Path, m: Mutant) -> None:
    path = copy / m.file
    text = path.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(f"{m.name}: the text to replace occurs {text.count(m.old)} times in {m.file}, not once")
    path.write_text(text.replace(m.old, m.new))


def main(args: Args) -> int:
    unknown = set(args.only) - {m.name for m in MUTANTS}
    if unknown:
        raise SystemExit(f"--only: no mutant named {sorted(unknown)}")
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    for m in mutants:  # every edit must apply to the checkout as it is
        if (ROOT / m.file).read_text().count(m.old) != 1:
            raise SystemExit(f"{m.name}: the text to replace is not in {m.file} exactly once")
    rows, ok = [], True
    with tempfile.TemporaryDirectory(prefix="tinav-mutants-") as tmp:
        base = Path(tmp) / "baseline"
        base.mkdir()
        _copy(base)
        for tests in dict.fromkeys(m.tests for m in mutants):
            print(f"baseline: {' '.join(tests)}", file=sys.stderr)
            passed, seconds, failed = _pytest(base, tests)
            rows.append({"mutant": "baseline (unmutated)", "test": list(tests), "caught": not passed, "seconds": seconds, "failed": failed})
            ok &= passed
        for k, m in enumerate(mutants):
            copy = Path(tmp) / f"mutant{k}"
            copy.mkdir()
            _copy(copy)
            _apply(copy, m)
            print(f"mutant: {m.name}", file=sys.stderr)
            passed, seconds, failed = _pytest(copy, m.tests)
            rows.append({"mutant": m.name, "test": list(m.tests), "caught": not passed, "seconds": seconds, "failed": failed})
            ok &= not passed
            shutil.rmtree(copy)
    text = json.dumps(rows, indent=1)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
