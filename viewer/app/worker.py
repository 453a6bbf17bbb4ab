"""The viewer's one worker thread: slow jobs (loading a file, solving the pose space) run here while the window keeps
drawing what it has. Results are installed on the main thread by :meth:`Worker.poll`, once per frame.

Nothing here imports glfw, imgui or moderngl.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import threading
import time
from collections.abc import Callable

from viewer.errors import PsdError

log = logging.getLogger("psd.viewer")


@dataclasses.dataclass
class Job:
    """Work running on the worker thread."""

    what: str
    future: concurrent.futures.Future | None  # set by Worker.submit right after the job is made
    started: float
    progress: float | None = None  # fraction reported by the work (Rig.solve(progress=...)), None until the first
    on_done: Callable | None = None
    on_fail: Callable | None = None

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started


class Worker:
    """One worker thread and the jobs queued on it.

    Parameters
    ----------
    report_error : callable(str)
        Where a failed job's message goes (the viewer's banner and log).
    """

    def __init__(self, report_error: Callable[[str], None]):
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="psd-solve")
        self._lock = threading.Lock()
        self._report_error = report_error
        self.jobs: list[Job] = []

    def submit(self, what: str, work: Callable[[Job], object], on_done: Callable | None = None,
               on_fail: Callable | None = None) -> Job:
        """Run ``work(job)`` on the worker; the job exists before the work starts, so no progress report is lost."""
        job = Job(what, None, time.perf_counter(), on_done=on_done, on_fail=on_fail)
        with self._lock:
            job.future = self._executor.submit(work, job)
            self.jobs.append(job)
        return job

    @property
    def busy(self) -> bool:
        return bool(self.jobs)

    def poll(self) -> None:
        """Install finished results (main thread): ``on_done(result)``, or the error reported and ``on_fail()``."""
        with self._lock:
            finished = [j for j in self.jobs if j.future.done()]
            self.jobs = [j for j in self.jobs if not j.future.done()]
        for job in finished:
            try:
                result = job.future.result()
            except PsdError as e:
                self._report_error(f"{job.what} failed: {e}")
                if job.on_fail:
                    job.on_fail()
                continue
            except Exception as e:  # noqa: BLE001 — a bug in a solver must not take the window down
                log.exception("%s failed", job.what)
                self._report_error(f"{job.what} failed: {type(e).__name__}: {e}")
                if job.on_fail:
                    job.on_fail()
                continue
            if job.on_done:
                job.on_done(result)

    def wait_idle(self, timeout: float = 120.0) -> None:
        """Block until everything queued has finished, then install it (scripts and ``--frames``)."""
        deadline = time.perf_counter() + timeout
        while self.jobs and time.perf_counter() < deadline:
            for job in list(self.jobs):
                try:
                    job.future.result(timeout=max(0.0, deadline - time.perf_counter()))
                except Exception:  # noqa: BLE001 — reported by poll()
                    pass
            self.poll()

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
