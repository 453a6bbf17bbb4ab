"""The one worker pool for splitting array work across the CPU's cores.

numpy releases the GIL inside its array loops, so a large array's independent parts (vertex ranges of the CPU
deform, chunks of a reduction over a file's morph targets) run on several cores from plain threads. One pool for
the process: two modules with a pool each would put twice as many threads on two cores.
"""

from __future__ import annotations

import concurrent.futures
import os

#: The most threads the pool runs (the machines this is built on have 2 cores; more threads than cores only
#: add switching).
MAX_WORKERS = 4
_POOL: concurrent.futures.ThreadPoolExecutor | None = None


def workers() -> int:
    """How many threads :func:`pool` runs: the CPU's cores, at most :data:`MAX_WORKERS`."""
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1))


def pool() -> concurrent.futures.ThreadPoolExecutor:
    """The process's worker pool (made on first use)."""
    global _POOL
    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=workers(), thread_name_prefix="psd-worker")
    return _POOL


def split(n: int, parts: int) -> list[tuple[int, int]]:
    """``[0, n)`` as ``parts`` consecutive ``(start, stop)`` ranges of nearly equal length (fewer when ``n`` is
    smaller than ``parts``; none when ``n`` is 0)."""
    parts = max(1, min(parts, n))
    bounds = [n * k // parts for k in range(parts + 1)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
