"""The one place where Taichi is initialised.

Taichi is initialised once per process, on the CPU, with a thread count taken from the first
caller or from ``TINAV_THREADS`` (default: every core). Taichi does not survive ``fork``, so
tinav vectorises inside kernel launches instead of across processes.
"""

from __future__ import annotations

import contextlib
import os
import sys

from tinav.errors import InputError

_initialised_threads: int | None = None


def init_taichi(threads: int | None = None) -> int:
    """Initialise Taichi on the CPU once; later calls return the thread count in use.

    Args:
        threads: worker threads for kernels; ``None`` reads ``TINAV_THREADS`` or uses every core.

    Returns:
        The thread count Taichi runs with.
    """
    global _initialised_threads
    if _initialised_threads is not None:
        return _initialised_threads
    if threads is None:
        env = os.environ.get("TINAV_THREADS")
        if env and not env.strip().isdigit():
            raise InputError(f"TINAV_THREADS: must be an integer >= 1, got {env!r}")
        threads = int(env) if env else (os.cpu_count() or 1)
        if threads < 1:
            raise InputError(f"TINAV_THREADS: must be an integer >= 1, got {env!r}")
    if threads < 1:
        raise InputError(f"threads: must be >= 1, got {threads}")
    # Taichi prints a banner on import and init; keep stdout clean for JSON-printing tools.
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "false")
    import taichi as ti

    with contextlib.redirect_stdout(sys.stderr):  # "[Taichi] Starting on arch=x64"
        ti.init(arch=ti.cpu, cpu_max_num_threads=threads, default_fp=ti.f32, log_level=ti.WARN, offline_cache=True)
    _initialised_threads = threads
    return threads
