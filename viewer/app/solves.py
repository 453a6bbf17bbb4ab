"""The viewer's solved rigs: one :class:`Prepared` per (file generation, mode, solver settings), solved on the
worker thread and kept for a few settings so that switching back and forth does not re-solve.

Nothing here imports glfw, imgui or moderngl.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from viewer.app.worker import Cancelled, Job, Worker
from viewer.core.frame import StaticInputs
from viewer.core.modes import MODES, Mode
from viewer.core.posespace import SolverSettings
from viewer.core.rig import Rig

PREPARED_CACHE = 6  # solved (mode, settings) pairs kept, so switching modes back and forth does not re-solve
#: A rig of at least this many vertices x morph targets whose normal deltas must be derived (the file has none)
#: is shown first without them, its correctives shading like the rest mesh, while they are derived in the
#: background (Prepared.normals): 1M x 128 took 25-30 s to derive, the rest of opening it a few seconds.
DEFER_NORMALS_VERTEX_TARGETS = 8_000_000


@dataclasses.dataclass
class Prepared:
    """A rig solved for one mode, with its upload-once inputs."""

    key: tuple
    rig: Rig
    mode: Mode
    static: StaticInputs
    seconds: float  # how long preparing took
    normals: bool = True  # False: the normal deltas are still being derived (the static has none meanwhile)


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
        self._unrefined: list[tuple[Prepared, Callable[[], int], int]] = []  # shown without normals, and the
        # picture count (tick) when they landed
        self.pictures = 0  # pictures of the mesh drawn so far (the window counts them: ViewerState.picture_drawn)

    def clear(self) -> None:
        self.prepared.clear()
        self._unrefined.clear()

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
            normals = not defer_normals(rig, m.kind)
            static = rig.static_inputs(m.kind, normals=normals)
            return Prepared(key, rig, m, static, time.perf_counter() - t0, normals=normals)

        def done(prep: Prepared):
            self._pending.discard(key)
            if key[0] != current():
                return
            self.prepared[key] = prep
            while len(self.prepared) > PREPARED_CACHE:
                self.prepared.pop(next(iter(self.prepared)))
            if not prep.normals:
                self._unrefined.append((prep, current, self.pictures))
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

    def tick(self, *, now: bool = False) -> None:
        """Start deriving the normal deltas of views shown without them (main thread, once per frame): once a
        picture has been drawn since they landed (their first picture is not slowed by the worker taking the
        second core and the memory bandwidth), or at once with ``now``."""
        waiting = []
        for prep, current, pictures in self._unrefined:
            if not (now or self.pictures > pictures):
                waiting.append((prep, current, pictures))
            elif prep.key[0] == current() and self.prepared.get(prep.key) is prep:
                self._derive_normals(prep, current)
        self._unrefined = waiting

    def _derive_normals(self, prep: Prepared, current: Callable[[], int]) -> None:
        """The refinement of a view shown without normal deltas: derive them in the background (stopping when the
        window closes or another file is opened), then replace the view with one that has them."""
        def work(job: Job):
            t0 = time.perf_counter()

            def progress(fraction: float) -> None:
                job.progress = fraction
                job.check()
                if prep.key[0] != current():
                    raise Cancelled(job.what)

            prep.rig.geometry.normal_deltas(progress=progress)
            static = prep.rig.static_inputs(prep.mode.kind)
            return dataclasses.replace(prep, static=static, seconds=time.perf_counter() - t0, normals=True)

        def done(full: Prepared):
            if full.key[0] == current() and self.prepared.get(full.key) is prep:
                self.prepared[full.key] = full
                self.info(f"derived the normal deltas of {full.rig.geometry.target_count} morph targets in "
                          f"{full.seconds:.1f} s; shading them now")

        self.worker.submit("deriving normal deltas", work, done, background=True)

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


def defer_normals(rig: Rig, kind: str) -> bool:
    """Whether a view of ``rig`` is shown first without normal deltas (:data:`DEFER_NORMALS_VERTEX_TARGETS`):
    the kinds that blend morph targets, on a large rig whose normal deltas are not known yet."""
    g = rig.geometry
    return (kind in ("psd", "blend") and not g.normals_known
            and g.vertex_count * g.target_count >= DEFER_NORMALS_VERTEX_TARGETS)
