"""The viewer's solved rigs: one :class:`Prepared` per (file generation, mode, solver settings), solved on the
worker thread and kept for a few settings so that switching back and forth does not re-solve.

Nothing here imports glfw, imgui or moderngl.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from viewer.app.worker import Job, Worker
from viewer.core.frame import StaticInputs
from viewer.core.modes import MODES, Mode
from viewer.core.posespace import SolverSettings
from viewer.core.rig import Rig

PREPARED_CACHE = 6  # solved (mode, settings) pairs kept, so switching modes back and forth does not re-solve


@dataclasses.dataclass
class Prepared:
    """A rig solved for one mode, with its upload-once inputs."""

    key: tuple
    rig: Rig
    mode: Mode
    static: StaticInputs
    seconds: float  # how long preparing took


def prepared_key(generation: int, mode: str, solvers, storage=None) -> tuple:
    """What identifies a prepared view: the file, the deformation kind, the storage and (psd modes) the settings of
    every driver (``solvers``: one per driver, or one for all)."""
    m = MODES[mode]
    if m.kind != "psd":
        return (generation, m.kind, storage)
    if isinstance(solvers, SolverSettings):
        solvers = (solvers,)
    return (generation, "psd", tuple(s.replace(**dict(m.overrides)) for s in solvers), storage)


class SolveCache:
    """Prepared views of the open file.

    Parameters
    ----------
    worker : Worker
    info, warn : callable(str)
        The viewer's log (a landed solve reports its time, condition number and warnings).
    """

    def __init__(self, worker: Worker, info: Callable[[str], None], warn: Callable[[str], None]):
        self.worker = worker
        self.info = info
        self.warn = warn
        self.prepared: dict[tuple, Prepared] = {}
        self._pending: set[tuple] = set()

    def clear(self) -> None:
        self.prepared.clear()

    def request(self, base: Rig, generation: int, mode: str, solver,
                current: Callable[[], int]) -> None:
        """Prepare ``mode`` of ``base`` with ``solver`` on the worker, unless it is prepared or on its way.

        ``current()`` is the generation shown when the result lands; a result for an older file is dropped.
        """
        key = prepared_key(generation, mode, solver, base.storage)
        if key in self.prepared or key in self._pending:
            return
        m = MODES[mode]
        self._pending.add(key)

        def work(job: Job):
            t0 = time.perf_counter()
            rig = base.with_solvers(key[2]) if m.kind == "psd" else base
            if m.kind == "psd":
                def progress(fraction: float) -> None:
                    job.progress = min(max(float(fraction), 0.0), 1.0)
                rig.solve(progress=progress)
                if rig.pose_space.examples:
                    rig.example_activations(rig.pose_space.default_pose())  # builds the cardinal basis here too
            static = rig.static_inputs(m.kind)
            return Prepared(key, rig, m, static, time.perf_counter() - t0)

        def done(prep: Prepared):
            self._pending.discard(key)
            if key[0] != current():
                return
            self.prepared[key] = prep
            while len(self.prepared) > PREPARED_CACHE:
                self.prepared.pop(next(iter(self.prepared)))
            if m.kind == "psd":
                d = prep.rig.solved.diagnostics
                cond = f", condition number {d.condition_number:.3g}" if d is not None else ""
                self.info(f"solved {m.label} ({prep.rig.solved.settings.describe()}) in {prep.seconds:.2f} s{cond}")
                for w in prep.rig.solved.warnings:
                    self.warn(w)

        def failed():
            self._pending.discard(key)

        label = f"solving {m.label}" if m.kind == "psd" else f"preparing {m.label}"
        self.worker.submit(label, work, done, failed)

    def find(self, generation: int, mode: str, solver: SolverSettings, storage=None) -> Prepared | None:
        """The prepared view of ``mode`` if solved, else the last prepared one of that mode, else of that kind."""
        key = prepared_key(generation, mode, solver, storage)
        if key in self.prepared:
            return self.prepared[key]
        same_mode = [p for k, p in self.prepared.items() if k[0] == generation and p.mode.key == mode]
        if same_mode:
            return same_mode[-1]
        same_kind = [p for k, p in self.prepared.items() if k[0] == generation and p.mode.kind == MODES[mode].kind]
        return same_kind[-1] if same_kind else None

    def latest_psd(self, generation: int, solver: SolverSettings, storage=None) -> Prepared | None:
        """Plain PSD with ``solver`` if prepared, else any prepared pose-space view of the file."""
        key = prepared_key(generation, "psd", solver, storage)
        if key in self.prepared:
            return self.prepared[key]
        psd = [p for k, p in self.prepared.items() if k[0] == generation and p.mode.kind == "psd"]
        return psd[-1] if psd else None
