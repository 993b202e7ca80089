"""Where a training step's time goes: named sections, timed only while a :func:`record` is open.

    with timing.record() as totals:
        run_epoch(...)
    totals  # {"env": 12.1, "rgb encoder": 3.4, ...}: seconds, each section's own time

Code marks its parts with ``with timing.section("env"): ...``, which costs one check of a flag
when nothing records. Sections nest; a section's time excludes the sections opened inside it, so
the totals add up to the wall time of what ran inside them. torch on the CPU runs each op
synchronously, so the time of a forward or backward pass lands in the section that ran it.
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Iterator

_totals: dict[str, float] | None = None  # None: nothing records
_stack: list[list] = []  # [name, time spent in children]


@contextlib.contextmanager
def section(name: str) -> Iterator[None]:
    """Time the block as ``name`` (its own time, without nested sections) while a :func:`record` is open."""
    if _totals is None:
        yield
        return
    t0 = time.perf_counter()
    _stack.append([name, 0.0])
    try:
        yield
    finally:
        dt = time.perf_counter() - t0
        _, children = _stack.pop()
        _totals[name] += dt - children
        if _stack:
            _stack[-1][1] += dt


@contextlib.contextmanager
def record() -> Iterator[dict[str, float]]:
    """Collect the sections' own seconds into the yielded dict, plus ``"total"`` (the block's wall time)."""
    global _totals
    if _totals is not None:
        raise RuntimeError("timing.record: already recording")
    _totals = defaultdict(float)
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        yield out
    finally:
        out.update(_totals)
        out["total"] = time.perf_counter() - t0
        _totals = None
        _stack.clear()
