"""Agents, experts, analyses and the demo read the simulator through ``env.privileged()`` and the observations only.

``BatchCore``'s fields are the env's own business (STYLE.md, item 12): outside ``envs/`` (and its tests,
``tests/envs/``), no file may reach ``env.core`` or name ``BatchCore``. Read with ``ast``, as the layering test
reads imports, so a string or a comment that mentions them does not count; a symlinked folder (a checkout that
links ``tinav/envs`` to ``envs/``) is not followed.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCOPE = ("tinav", "scripts", "demos", "tests")
OWNERS = {ROOT / "envs", ROOT / "kernels", ROOT / "tests" / "envs"}  # the env's own code and its tests


def core_reads(source: str) -> list[tuple[int, str]]:
    """``(line, what)`` of every read of a ``.core`` attribute or of the name ``BatchCore`` in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr == "core" and ast.unparse(node.value) != "tinav.envs":  # not the module
            out.append((node.lineno, f"reads .core of {ast.unparse(node.value)}"))
        elif isinstance(node, ast.Name) and node.id == "BatchCore":
            out.append((node.lineno, "names BatchCore"))
        elif isinstance(node, ast.ImportFrom) and any(a.name == "BatchCore" for a in node.names):
            out.append((node.lineno, f"imports BatchCore from {node.module}"))
    return out


def scoped_files() -> list[Path]:
    files = []
    for top in SCOPE:
        for folder, dirs, names in os.walk(ROOT / top):  # followlinks=False: a linked tinav/envs is envs/ itself
            here = Path(folder)
            dirs[:] = [d for d in dirs if here / d not in OWNERS and not d.startswith(".")]
            files += [here / n for n in names if n.endswith(".py")]
    return sorted(files)


def test_the_scope_is_read():
    files = {p.relative_to(ROOT).as_posix() for p in scoped_files()}
    assert {"tinav/agent/agents.py", "tinav/agent/oracles.py", "tinav/demo.py", "tinav/train.py"} <= files
    assert not any(f.startswith(("envs/", "tinav/envs/", "tests/envs/")) for f in files)


def test_no_file_outside_envs_reads_the_simulator_core():
    found = [f"{p.relative_to(ROOT)}:{line}: {what}" for p in scoped_files() for line, what in core_reads(p.read_text())]
    assert not found, "read env.privileged() instead:\n" + "\n".join(found)


def test_the_check_catches_the_old_reads():
    old = (
        "def oracle(env, rows):\n"
        "    core = env.core\n"  # line 2
        "    return core.fields[rows[0]], env.unwrapped.core.position\n"  # line 3
        "from tinav.envs.core import BatchCore\n"  # line 4
        "x: BatchCore = None\n"  # line 5
        "s = 'env.core in a string'  # env.core in a comment\n"
        "import tinav.envs.core\n"
        "f = tinav.envs.core.distance_field  # the module, not an env's core\n"
    )
    assert sorted(core_reads(old)) == [
        (2, "reads .core of env"),
        (3, "reads .core of env.unwrapped"),
        (4, "imports BatchCore from tinav.envs.core"),
        (5, "names BatchCore"),
    ]
