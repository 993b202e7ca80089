"""Rewrite a generated section of the README (between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``)."""

from __future__ import annotations

import os
from pathlib import Path


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def replace_section(path: Path, name: str, body: str) -> None:
    """Replace the text between the ``name`` markers of ``path`` with ``body``.

    Raises:
        SystemExit: if the file has no such section.
    """
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = Path(path).read_text()
    if start not in text or end not in text:
        raise SystemExit(f"{path}: no {start} ... {end} section to replace")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    atomic_write(Path(path), head + start + "\n" + body.rstrip() + "\n" + end + tail)
