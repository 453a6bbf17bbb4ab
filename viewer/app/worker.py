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


class Cancelled(Exception):
    """Raised inside a job's work to stop it (the window is closing, or its file was replaced); not an error."""


@dataclasses.dataclass
class Job:
    """Work running on the worker thread."""

    what: str
    future: concurrent.futures.Future | None  # set by Worker.submit right after the job is made
    started: float
    progress: float | None = None  # fraction reported by the work (Rig.solve(progress=...)), None until the first
    on_done: Callable | None = None
    on_fail: Callable | None = None
    #: A refinement of what is shown already (the normals of a large rig's correctives): frames of a scripted run
    #: do not wait for it (Worker.wait_idle(background=False)), and closing the window stops it.
    background: bool = False
    closing: threading.Event | None = None

    def check(self) -> None:
        """Stop here (:class:`Cancelled`) when the window is closing: long work calls it between its steps."""
        if self.closing is not None and self.closing.is_set():
            raise Cancelled(self.what)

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
        self.closing = threading.Event()

    def submit(self, what: str, work: Callable[[Job], object], on_done: Callable | None = None,
               on_fail: Callable | None = None, *, background: bool = False) -> Job:
        """Run ``work(job)`` on the worker; the job exists before the work starts, so no progress report is lost.
        ``background``: a refinement (see :attr:`Job.background`)."""
        job = Job(what, None, time.perf_counter(), on_done=on_done, on_fail=on_fail, background=background,
                  closing=self.closing)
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
            except (Cancelled, concurrent.futures.CancelledError):
                continue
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

    def wait_idle(self, timeout: float = 120.0, *, background: bool = True) -> None:
        """Block until everything queued has finished, then install it (scripts and ``--frames``); without
        ``background``, refinements (:attr:`Job.background`) are not waited for."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            waiting = [job for job in self.jobs if background or not job.background]
            if not waiting:
                break
            for job in waiting:
                try:
                    job.future.result(timeout=max(0.0, deadline - time.perf_counter()))
                except Exception:  # noqa: BLE001 — reported by poll()
                    pass
            self.poll()

    def close(self, *, cancel: bool = True) -> None:
        """Stop: queued jobs are dropped, and running ones that check (:meth:`Job.check`) stop at their next step;
        without ``cancel``, everything queued still runs (the process waits for it before it exits)."""
        if cancel:
            self.closing.set()
        self._executor.shutdown(wait=False, cancel_futures=cancel)
