"""``scripts/comparison_v2.sh``: the commands that need no dataset (the run list, the file names, bad input)."""

import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(ROOT / "scripts" / "comparison_v2.sh"), *args], cwd=cwd, capture_output=True, text=True)


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    """A folder with the script's relative paths (results/r2r_v2/...) and nothing evaluated."""
    (tmp_path / "results" / "r2r_v2" / "val_unseen").mkdir(parents=True)
    (tmp_path / "results" / "r2r_v2" / "val_seen").mkdir(parents=True)
    return tmp_path


def test_list_marks_a_run_evaluated_only_when_its_eval_file_exists(workdir: Path):
    out = _run("list", cwd=workdir)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line for line in out.stdout.splitlines()}
    assert {"bgcma", "graphcma_s2", "graphcma_nolg", "cma_store", "wpn"} <= set(rows)
    assert all(line.endswith(" -") for line in rows.values())
    # The eval of run graphcma_nolg is "graph-cma (no L_G)" with seed 0: " (" becomes ", " and ")" goes.
    (workdir / "results" / "r2r_v2" / "val_unseen" / "graph-cma, no L_G_s0.json").write_text(json.dumps({}))
    rows = {line.split()[0]: line for line in _run("list", cwd=workdir).stdout.splitlines()}
    assert rows["graphcma_nolg"].endswith("evaluated")
    assert rows["graphcma"].endswith(" -")
    # A run cut off before its evals says how far it got.
    (workdir / "runs" / "graphcma_r2r_v2").mkdir(parents=True)
    (workdir / "runs" / "graphcma_r2r_v2" / "log.jsonl").write_text('{"epoch": 1}\n{"epoch": 2}\n{"epoch": 3}\n')
    rows = {line.split()[0]: line for line in _run("list", cwd=workdir).stdout.splitlines()}
    assert rows["graphcma"].endswith("3 epochs logged")


def test_the_store_runs_are_the_rows_of_tables_1_and_3(workdir: Path):
    rows = {line.split()[0]: line.split() for line in _run("list", cwd=workdir).stdout.splitlines()}
    # "cma" and "cma+erg", not "cma (store)": tinav.results pairs these names in Table 3.
    assert rows["cma_store"][4] == "cma" and rows["cmaerg_store"][4] == "cma+erg"


@pytest.mark.parametrize(
    "args, word",
    [
        (["bogus"], "unknown command 'bogus'"),
        (["train", "nosuch"], "unknown run 'nosuch'"),
        (["pair", "bgcma", "graphcma", "wpn"], "one or two runs"),
    ],
)
def test_bad_input_is_one_line_before_any_work(workdir: Path, args: list[str], word: str):
    out = _run(*args, cwd=workdir)
    assert out.returncode == 2
    assert word in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (workdir / "runs").exists()  # nothing was started


def test_compare_skips_the_pairs_without_evals(workdir: Path):
    out = _run("compare", cwd=workdir)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""
