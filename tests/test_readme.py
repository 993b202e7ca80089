"""The Python examples of the README and of docs/api.md run as written, each on its own, in a fresh interpreter (issue 41)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = [b for f in ("README.md", "docs/api.md") for b in re.findall(r"```python\n(.*?)```", (ROOT / f).read_text(), flags=re.S)]


def test_the_readme_has_python_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_a_readme_example_runs_alone(k, tmp_path):
    r = subprocess.run([sys.executable, "-c", BLOCKS[k]], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"README example {k + 1}:\n{BLOCKS[k]}\n{r.stderr[-3000:]}"
