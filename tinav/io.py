"""Files that tinav writes and reads: atomic writes, strict JSON, README sections, torch files, the commit id.

Every output goes through a temporary file and a rename, so an interrupted run never leaves a
half-written file. Checkpoints are plain data (tensors, numbers, strings, lists and dicts) and are
read with ``torch.load(..., weights_only=True)``: a file can never run code.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any


class WriteError(OSError):
    """A file could not be written (disk full, file too large, read-only): one line naming it.

    An ``OSError`` raised by a write often carries no file name (``[Errno 27] File too large``), and
    ``torch.save`` reports a failed write as a ``RuntimeError``; both become this, naming the file
    the caller meant to write. The earlier file at that path is left as it was.
    """

    def __init__(self, path: Path, cause: BaseException):
        lines = str(cause).strip().splitlines() or [type(cause).__name__]
        if isinstance(cause, OSError) and cause.strerror:
            why = cause.strerror
        elif isinstance(cause, RuntimeError):  # torch.save's writer stopped part-way, without an errno
            why = "the write stopped part-way: disk full, or a file-size limit?"
        else:
            why = lines[0]
        super().__init__(f"{path}: could not be written ({why[:200]}); the earlier file, if any, is unchanged")
        self.path = path


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    Raises:
        WriteError: naming ``path``, if the write fails (the earlier file stays as it was).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)  # never leave a stray temporary file
        raise WriteError(path, e) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def append_line(path: Path, line: str) -> None:
    """Append one line to a log file (``log.jsonl``); a :class:`WriteError` naming it if the disk refuses."""
    try:
        with Path(path).open("a") as f:
            f.write(line + "\n")
    except OSError as e:
        raise WriteError(Path(path), e) from None


def sha256_file(path: Path) -> str:
    """The hex SHA-256 of a file's bytes (what a feature store records of the encoders it was made with)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` through a temporary file and a rename; a :class:`WriteError` naming ``path`` if it fails."""
    import torch  # lazy: torch is heavy and most importers of io never save a tensor

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as e:  # torch reports a failed write (disk full) as a RuntimeError
        tmp.unlink(missing_ok=True)
        raise WriteError(path, e) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def torch_load(path: Path, what: str, device: str = "cpu") -> Any:
    """Load a torch file as plain data (``weights_only=True``); a one-line ``SystemExit`` naming ``path`` if it is not one.

    Args:
        path: the file.
        what: what the file should be, for the message (e.g. "a tinav training checkpoint").
        device: where tensors go.
    """
    import torch  # lazy: see atomic_torch_save

    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"{path}: no such file ({what} was expected)")
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch.load raises many kinds on a bad file: all mean the same here
        if "Weights only load failed" in str(e):  # torch's advice (load it with weights_only=False) is not ours to give
            raise SystemExit(f"{path}: not {what} (it is not plain tensors and data, and tinav never unpickles code)") from None
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise SystemExit(f"{path}: not {what} ({type(e).__name__}: {first[:200]})") from None


def finite_or_none(x: Any) -> Any:
    """A copy of nested dicts and lists where every non-finite float is ``None``, so the JSON is strict."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def strict_json(x: Any, indent: int | None = None) -> str:
    """``x`` as strict JSON: every non-finite float becomes ``null`` (never ``NaN`` or ``Infinity``)."""
    return json.dumps(finite_or_none(x), indent=indent, allow_nan=False)


def section_bounds(path: Path, name: str) -> tuple[str, str]:
    """The start and end markers of section ``name``, checked to be in ``path``.

    Raises:
        SystemExit: one line, if the file is missing or has no such section.
    """
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if not Path(path).is_file():
        raise SystemExit(f"{path}: no such file (a README with a {start} ... {end} section was expected)")
    text = Path(path).read_text()
    if start not in text or end not in text:
        raise SystemExit(f"{path}: no {start} ... {end} section to replace")
    return start, end


def markdown_table(header: Sequence[object], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a Markdown table: the header, its rule, and one line per row (each cell as ``str``).

    Every table tinav writes into its docs is made here.
    """
    line = lambda cells: "| " + " | ".join(str(c) for c in cells) + " |"  # noqa: E731
    return [line(header), "|" + "---|" * len(header), *(line(r) for r in rows)]


def replace_section(path: Path, name: str, body: str) -> None:
    """Replace the text between the ``<!-- name:start -->`` and ``<!-- name:end -->`` markers of ``path`` with ``body``.

    Raises:
        SystemExit: if the file has no such section.
    """
    start, end = section_bounds(path, name)
    text = Path(path).read_text()
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    atomic_write(Path(path), head + start + "\n" + body.rstrip() + "\n" + end + tail)


def commit_id() -> str:
    """The git commit of the tinav checkout (``"unknown"`` outside one)."""
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
