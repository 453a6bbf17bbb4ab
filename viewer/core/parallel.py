"""The one worker pool for splitting array work across the CPU's cores.

numpy releases the GIL inside its array loops, so a large array's independent parts (vertex ranges of the CPU
deform, chunks of a reduction over a file's morph targets) run on several cores from plain threads. One pool for
the process: two modules with a pool each would put twice as many threads on two cores.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import itertools
import os
from collections.abc import Iterator

from threadpoolctl import ThreadpoolController

#: The most threads the pool runs (the machines this is built on have 2 cores; more threads than cores only
#: add switching).
MAX_WORKERS = 4
_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_BLAS: ThreadpoolController | None = None


def workers() -> int:
    """How many threads :func:`pool` runs: the CPU's cores, at most :data:`MAX_WORKERS`."""
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1))


def _forget_pool() -> None:
    """In a forked child: none of the parent's threads exist there, so its pool would wait forever for workers
    that never take the work (a fork after a large file was read, as a test harness or a ``fork`` start method
    does): the child makes its own on first use."""
    global _POOL
    _POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def pool() -> concurrent.futures.ThreadPoolExecutor:
    """The process's worker pool (made on first use, and again in a forked child)."""
    global _POOL
    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=workers(), thread_name_prefix="psd-worker")
    return _POOL


def split(n: int, parts: int) -> list[tuple[int, int]]:
    """``[0, n)`` as ``parts`` consecutive ``(start, stop)`` ranges of nearly equal length (fewer when ``n`` is
    smaller than ``parts``; none when ``n`` is 0)."""
    parts = max(1, min(parts, n))
    bounds = [n * k // parts for k in range(parts + 1)]
    return [(a, b) for a, b in itertools.pairwise(bounds) if b > a]


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS (numpy's and scipy's OpenBLAS) held to one thread inside the block.

    For work already split over :func:`pool` (each range's products would otherwise start BLAS threads of their
    own on the same cores), and for small dense algebra: OpenBLAS's threads busy-wait after a product, and on two
    cores shared with other work they made the 129 x 129 solve of a 128-example pose space take 0.1-0.5 s instead
    of 0.02 s. The controller is made on first use, when the BLAS libraries it controls are loaded."""
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    with _BLAS.limit(limits=1, user_api="blas"):
        yield
