"""The viewer's authoring actions: export the posed mesh, add an example at the shown pose from a sculpt file, and
the live link that re-imports a sculpt each time the artist saves it.

Every edit goes through :mod:`viewer.authoring`, the functions behind ``psd pose --obj`` and ``psd example add``,
on the worker thread; the rig is then reloaded with the pose, camera and view kept (:meth:`ViewerState.reload`).

Live link: each example added while the viewer is open remembers its sculpt file. :meth:`Sculpting.poll` (every
frame, at most every :data:`POLL_SECONDS`) and, for re-imports done in memory, a watcher thread of its own
(:meth:`Sculpting._watch`: a large rig's frame is a second) look at the files' modification time and size. When
one changed, the worker waits for it to stay the same for :data:`POLL_SECONDS` (the DCC has finished writing it:
:func:`_settled`, not two polls a frame apart, which on a million-vertex rig are two slow frames), the sculpt is
read again, its corrective replaces the example's own (``example_add(..., replace=True)``, same target), and the
rig is re-solved. A file that cannot be read (half written, welded) is reported once and retried at its next
change.

On a rig loaded ``editable`` (``psd view``: a large file mapped copy-on-write) whose views all blend the targets
themselves, a re-import is done in memory first (:meth:`Sculpting._reimport`): the new corrective replaces the
target in place (``MeshGeometry.replace_target``; the Lagrange form needs no new solve, as the example's pose did
not change), the window uploads the vertices it changed, and the file is written behind it on a worker of its own
(``ViewerState.saver``, at the lowest priority) once the picture shows it and the artist has paused
(:data:`WRITE_QUIET_SECONDS`), with no reload. Only the vertices the save moved are solved: the link keeps the sculpt
whose corrective the target holds (:attr:`LiveLink.baseline`) and compares the next save with it, so a brush stroke
costs the stroke (inverse skinning, the normal deltas around it: ``MeshGeometry.replace_target``), not the mesh.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from pathlib import Path

import numpy as np

POLL_SECONDS = 0.1  # how often the live link looks at the sculpt files
#: An in-memory re-import is written into the rig file once it is on the screen and its sculpt has not been saved
#: again for this long: an artist saving stroke after stroke gets each one shown without the write of the one before
#: (ten seconds of a core and a 1.6 GB file at 1M x 128) sharing the cores; the last one is written when they pause,
#: and everything when the window closes (save_now). The sculpt file itself is the artist's work, on disk already.
WRITE_QUIET_SECONDS = 3.0


@dataclasses.dataclass
class LiveLink:
    """One example's sculpt file, watched."""

    example: str
    sculpt: str
    pose: dict[str, float]
    space: str
    stamp: tuple[int, int] | None  # (mtime_ns, size) last imported
    imports: int = 0
    last_error: str | None = None
    saving: object | None = None  # the saver's job writing the last in-memory re-import into the file
    # (rig, sculpt (V, 3) float64): the sculpt whose corrective that rig's target holds now. The next save is
    # compared with it and only the vertices it moved are solved (the artist's stroke, not the mesh).
    baseline: tuple[object, np.ndarray] | None = None


def _background_priority() -> None:
    """Run the calling thread (the saver's) at the lowest CPU priority where the system sets it per thread
    (Linux): writing a 1.6 GB rig takes half a minute of a core, which the next re-import and its frames need
    more."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):
        pass


def _stamp(path: str) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


#: How long a changed sculpt is waited for to stop changing (the DCC still writing it) before it is read.
SETTLE_LIMIT_SECONDS = 10.0


def _settled(path: str, stamp: tuple[int, int] | None) -> tuple[int, int] | None:
    """The file's stamp once it has stayed the same for :data:`POLL_SECONDS` (at most
    :data:`SETTLE_LIMIT_SECONDS`), starting from ``stamp``: on the worker, so that a large rig's slow frames do
    not add to the wait as two polls a frame apart would."""
    deadline = time.perf_counter() + SETTLE_LIMIT_SECONDS
    while True:
        time.sleep(POLL_SECONDS)
        now = _stamp(path)
        if now == stamp or time.perf_counter() > deadline:
            return now
        stamp = now


class Sculpting:
    """Authoring from the window; ``state`` is the :class:`~viewer.app.state.ViewerState` it acts on."""

    def __init__(self, state):
        self.state = state
        self.links: dict[str, LiveLink] = {}
        self._last_poll = 0.0
        self._busy = False  # an import is on the worker: no second one until it has finished
        self._lock = threading.Lock()  # the busy flag and the stamps, between poll and the watcher thread
        self._watcher: threading.Thread | None = None
        self._ready: dict[str, tuple[object, int]] = {}  # example -> (rig, target) re-importable in memory
        # In-memory re-imports not written into the file yet, with the picture count and the time when they landed:
        # written by the saver once a picture shows them and the sculpt has been quiet (WRITE_QUIET_SECONDS).
        self._unsaved: dict[str, tuple[LiveLink, int, float]] = {}
        # The Sculpt panel's text fields (widget scratch values)
        self.obj_path = ""
        self.example_name = ""
        self.sculpt_path = ""
        self.space = 0  # 0 posed, 1 rest
        self.axis_name = ""
        self.axis_local = 0  # 0 X, 1 Y, 2 Z: the selected joint's local axis a new axis turns it about
        self.axis_range = (-90.0, 90.0)
        self.confirm_remove: str | None = None  # the example whose remove button was clicked once

    @property
    def busy(self) -> bool:
        """An import or re-import is on the worker."""
        return self._busy

    # ------------------------------------------------------------------------------------------ export
    def default_obj_path(self) -> str:
        p = Path(self.state.path)
        return str(p.with_name(f"{p.stem}_posed.obj"))

    def export_obj(self, path: str | None = None) -> None:
        """Write the mesh as shown on the main side (pose, joint sliders, mode) as OBJ, in the mesh's vertex
        order, to sculpt on (``psd pose --obj``'s function)."""
        from viewer.authoring.examples import write_posed_obj

        state = self.state
        path = str(path or self.default_obj_path())
        p = state.view("main")
        if p is None:
            state.report_error("export posed mesh: the view is still being solved; try again in a moment")
            return
        request = state.deform_request(p)

        def work(_job):
            positions = p.rig.deform(**request)
            return write_posed_obj(path, p.rig, positions, p.mode.kind)

        state.worker.submit(f"exporting {Path(path).name}", work, state.info)

    # ------------------------------------------------------------------------------------------ examples
    def add_example(self, name: str, sculpt: str, space: str = "posed", *, live: bool = True) -> None:
        """Add example ``name`` at the shown pose from ``sculpt`` (``psd example add``), then reload and, with
        ``live``, watch the file."""
        state = self.state
        name = str(name).strip()
        rig = state.base_rig
        if rig.pose_space is None or not rig.pose_space.axes:
            state.report_error("add example: this file has no pose-space axes (add one with psd axis add)")
            return
        if not name:
            state.report_error("add example: give the example a name")
            return
        if state.animation is not None:
            state.report_error("add example: stop the animation first (an example's pose is its axis values)")
            return
        if state.joint_rotations:
            names = ", ".join(rig.scene.nodes[j].name or str(j) for j in state.joint_rotations)
            state.report_error(f"add example: the joint sliders move {names}, which no axis records; reset them "
                               "or add an axis for the joint (psd axis add --joint)")
            return
        pose = rig.pose_space.complete(state.pose)
        self._import(LiveLink(name, str(sculpt), pose, space, _stamp(str(sculpt))), replace=False, live=live)

    def _edit(self, what: str, edit, then=None, failed=None, reloaded=None) -> None:
        """Every edit from the window: ``edit(path)`` (a ``viewer.authoring`` function, returning its one-line
        report) on the worker, then the file reloaded (``reloaded(rig)`` on the worker too) and installed keeping
        the view, ``then()``, and the report logged with the time it took. ``failed()`` runs after an error was
        reported."""
        state = self.state
        path = state.path
        started = time.perf_counter()

        def work(_job):
            state.saver.wait_idle()  # the live link's writes land first: this edit reads the file they wrote
            text = edit(path)
            rig = state.load_for_reload(path)
            if reloaded is not None:
                reloaded(rig)
            return text, rig

        def done(result):
            text, rig = result
            state.install_reloaded(rig)
            if then is not None:
                then()
            state.info(f"{text} ({time.perf_counter() - started:.2f} s)")

        state.worker.submit(what, work, done, failed)

    def _import(self, link: LiveLink, *, replace: bool, live: bool, settle: bool = False) -> None:
        from viewer.authoring.examples import example_add, read_rig_sculpt

        state = self.state
        self._busy = True
        stamp = _stamp(link.sculpt)
        kept: list[tuple[object, np.ndarray]] = []

        def keep(rig) -> None:
            """The sculpt the edit imported, as the live link's baseline: read again, and kept only if the file
            did not change from before the edit read it until now (else the next save is solved whole); and the
            vertex-triangle adjacency the saves' normal deltas are refreshed with."""
            if live and stamp is not None:
                sculpt = read_rig_sculpt(rig, link.sculpt, link.pose, link.space)
                if _stamp(link.sculpt) == stamp:
                    kept.append((rig, sculpt))
            if live:
                rig.geometry.triangles_of_vertices()  # for the normal deltas of each save's stroke, made now

        def then():
            self._busy = False
            link.imports += 1
            link.last_error = None
            link.baseline = kept[0] if kept else None
            if live:
                self.links[link.example] = link

        def failed():
            self._busy = False
            link.last_error = state.error
            if replace:  # keep watching: the next save may be good
                self.links[link.example] = link

        def edit(path):
            nonlocal stamp
            if settle:
                link.stamp = stamp = _settled(link.sculpt, stamp)
            return example_add(path, link.example, link.pose, link.sculpt, space=link.space, replace=replace,
                               warn=state.warn)

        self._edit(f"{'re-importing' if replace else 'adding'} {link.example}", edit, then, failed, keep)

    def _in_place_target(self, example: str) -> int | None:
        """The target a re-import of ``example`` may replace in place (its only one), or None: every view of the
        rig must blend the morph targets themselves (no weighted PSD, no half or sparse copies of them)."""
        state = self.state
        rig = state.base_rig
        e = next((x for x in rig.pose_space.examples if x.name == example), None) if rig.pose_space else None
        if e is None or len(e.targets) != 1:
            return None
        g = rig.geometry
        for p in state.prepared.values():
            st = p.static
            if st.weighted is not None or (st.coefficients.shape[1] and not np.may_share_memory(st.coefficients,
                                                                                               g.targets)):
                return None
        return e.targets[0]

    def _reimport(self, link: LiveLink) -> None:
        """A saved sculpt of a live-linked example: in memory first where :meth:`_in_place_target` allows (the
        target replaced, its vertices uploaded again, the file written behind by :meth:`_save`), else the edit
        and reload of :meth:`_import`."""
        k = self._in_place_target(link.example)
        if k is None:
            self._import(link, replace=True, live=True, settle=True)
            return
        self._busy = True
        self._in_place(link, self.state.base_rig, k)

    def _in_place(self, link: LiveLink, rig, k: int) -> None:
        """The in-memory re-import of :meth:`_reimport` into target ``k`` of ``rig``, submitted to the worker (from
        the main thread or the watcher, which has set :attr:`_busy`); installed only if ``rig`` is still the one
        shown, else done again as an edit and reload."""
        from viewer.authoring.examples import read_rig_sculpt, sculpt_to_delta

        state = self.state
        seen = time.perf_counter()
        stamp = link.stamp

        def work(_job):
            link.stamp = _settled(link.sculpt, stamp)
            sculpt = read_rig_sculpt(rig, link.sculpt, link.pose, link.space)
            before = link.baseline[1] if link.baseline is not None and link.baseline[0] is rig else None
            if before is None or before.shape != sculpt.shape:
                delta, report = sculpt_to_delta(rig, link.pose, sculpt, link.space)
            else:  # only the vertices this save moved: every other one keeps the corrective it has
                moved = np.flatnonzero((sculpt != before).any(axis=1))
                delta = np.array(rig.geometry.targets[k], np.float32)
                report = None
                if len(moved):
                    delta[moved], report = sculpt_to_delta(rig, link.pose, sculpt, link.space, vertices=moved)
            return rig.geometry.replace_target(k, delta), report, sculpt

        def done(result):
            changed, report, sculpt = result
            self._busy = False
            # Reloaded meanwhile (another edit: the file is the truth now), or not possible in place after all (a
            # file's own normal deltas): an edit and reload.
            if state.base_rig is not rig or changed is None:
                link.baseline = None
                self._import(link, replace=True, live=True)
                return
            link.baseline = (rig, sculpt)
            link.imports += 1
            link.last_error = None
            if report is not None and report.ill_conditioned:
                state.warn(report.describe())
            a, b = changed.range
            if b > a:
                state.targets_replaced(changed)
            state.info(f"re-imported {Path(link.sculpt).name} into {link.example}: {changed.vertex_count} vertices "
                       f"in {a}..{b - 1} changed, {time.perf_counter() - seen:.2f} s after the save was "
                       f"seen; the file is written once it is shown and the sculpt is left for "
                       f"{WRITE_QUIET_SECONDS:g} s")
            self._unsaved[link.example] = (link, state.solves.pictures, time.perf_counter())

        def failed():
            self._busy = False
            link.last_error = state.error

        state.worker.submit(f"re-importing {link.example}", work, done, failed)

    def save_now(self) -> None:
        """Write every in-memory re-import into the file now, shown or not (a full wait, closing the window)."""
        for link, _pictures, _landed in self._unsaved.values():
            self._save(link)
        self._unsaved.clear()

    def _save(self, link: LiveLink) -> None:
        """Write a re-imported sculpt into the file (``example_add(..., replace=True)``) on the saver, behind what
        the window shows; a save still queued for the link covers this one (it reads the sculpt when it runs)."""
        from viewer.authoring.examples import example_add

        state = self.state
        if link.saving is not None and not link.saving.future.running() and not link.saving.future.done():
            return
        path = state.path
        started = time.perf_counter()

        def work(_job):
            _background_priority()
            return example_add(path, link.example, link.pose, link.sculpt, space=link.space, replace=True,
                               warn=state.warn)

        link.saving = state.saver.submit(f"writing {link.example} into {Path(path).name}", work,
                                         lambda text: state.info(f"{text} ({time.perf_counter() - started:.1f} s)"))

    def unlink(self, example: str) -> None:
        self.links.pop(example, None)

    def remove_example(self, name: str) -> None:
        """``psd example remove`` (its target goes, later ones are renumbered), then reload."""
        from viewer.authoring.examples import example_remove

        self._edit(f"removing {name}", lambda path: example_remove(path, name),
                   lambda: self.links.pop(name, None))

    # ------------------------------------------------------------------------------------------ axes
    def suggest_axis(self, joint: int) -> None:
        """Fill the New-axis fields from the joint's sliders: the local axis turned most, a range from 0 to
        past the angle (a plain -90..90 when the joint is at rest)."""
        angles = self.state.joint_rotations.get(joint, (0.0, 0.0, 0.0))
        k = int(max(range(3), key=lambda i: abs(angles[i])))
        a = float(angles[k])
        self.axis_local = k
        self.axis_range = (min(0.0, a * 1.25), max(0.0, a * 1.25)) if a else (-90.0, 90.0)
        name = self.state.base_rig.scene.nodes[joint].name or f"joint{joint}"
        self.axis_name = self.axis_name or f"{name}_{'xyz'[k]}"

    def add_joint_axis(self, joint: int, name: str, local: int, minimum: float, maximum: float) -> None:
        """``psd axis add --joint`` about the joint's local X, Y or Z (a plain glTF becomes a rig), then reload;
        a joint turned by its sliders about that axis alone carries its angle over to the new axis's slider."""
        from viewer.authoring.axes import axis_add

        state = self.state
        name = str(name).strip()
        if not name:
            state.report_error("new axis: give it a name")
            return
        if not maximum > minimum:
            state.report_error(f"new axis {name}: expected max > min, got [{minimum:g}, {maximum:g}]")
            return
        angles = state.joint_rotations.get(joint, (0.0, 0.0, 0.0))
        carried = float(angles[local]) if all(a == 0 for i, a in enumerate(angles) if i != local) else None
        direction = tuple(1.0 if i == local else 0.0 for i in range(3))
        mesh = None  # a plain glTF becomes a rig of every mesh node the window shows (psd axis add's default)

        def then():
            if carried is not None:
                state.joint_rotations.pop(joint, None)
                state.set_axis(name, carried)
            self.axis_name = ""

        self._edit(f"adding axis {name}",
                   lambda path: axis_add(path, name, joint=joint, rotation_axis=direction, minimum=minimum,
                                         maximum=maximum, mesh=mesh,
                                         default=0.0 if minimum <= 0.0 <= maximum else minimum), then)

    # ------------------------------------------------------------------------------------------ live link
    def poll(self, now: float | None = None) -> None:
        """Look at the watched sculpt files (cheap: one ``stat`` each); import the ones saved since."""
        now = time.perf_counter() if now is None else now
        for name, (link, pictures, landed) in list(self._unsaved.items()):  # shown, and the artist paused: write
            if (self.state.solves.pictures > pictures and now - landed >= WRITE_QUIET_SECONDS and not self._busy
                    and _stamp(link.sculpt) == link.stamp):
                del self._unsaved[name]
                self._save(link)
        if not self.links or now - self._last_poll < POLL_SECONDS:
            return
        self._last_poll = now
        self._start_watcher()
        with self._lock:
            self._ready = {name: (self.state.base_rig, k) for name in self.links
                           if (k := self._in_place_target(name)) is not None}
            if self._busy:
                return
            for link in list(self.links.values()):
                stamp = _stamp(link.sculpt)
                if stamp is None or stamp == link.stamp:
                    continue
                link.stamp = stamp  # the re-import waits on the worker for the file to stop changing (_settled)
                if link.example not in self.state.base_rig.example_names:
                    self.links.pop(link.example)  # removed from the file meanwhile
                    continue
                self._reimport(link)
                return  # one import at a time

    def _start_watcher(self) -> None:
        if self._watcher is None or not self._watcher.is_alive():
            self._watcher = threading.Thread(target=self._watch, name="psd-live-link", daemon=True)
            self._watcher.start()

    def _watch(self) -> None:
        """The watcher thread: every :data:`POLL_SECONDS`, a saved sculpt whose re-import can be done in memory
        (:attr:`_ready`, found by :meth:`poll` on the main thread) is submitted to the worker at once, not at the
        next frame's poll: on a million-vertex rig a frame is a second. Everything else is left to :meth:`poll`."""
        closing = self.state.worker.closing
        while not closing.wait(POLL_SECONDS):
            if not self.links:
                continue
            with self._lock:
                if self._busy:
                    continue
                for link in list(self.links.values()):
                    ready = self._ready.get(link.example)
                    stamp = _stamp(link.sculpt)
                    if ready is None or stamp is None or stamp == link.stamp:
                        continue
                    link.stamp = stamp
                    self._busy = True
                    try:
                        self._in_place(link, *ready)
                    except RuntimeError:  # the worker was shut down meanwhile: the window is closing
                        self._busy = False
                        return
                    break
