"""The viewer's UI state: a plain class the widgets *and* scripted tests drive through the same methods.

Nothing here imports glfw, imgui or moderngl. The window (``viewer.app.app``) reads this state each frame, draws the
widgets, and calls the methods below when the user moves something; tests call the same methods directly.

Slow work (loading a file, solving the pose space) runs on one worker thread. Its results are installed by
:meth:`ViewerState.poll` on the main thread, so the window keeps rendering the rig it has meanwhile.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from viewer.core.camera import Camera, fit_camera
from viewer.core.frame import FrameInputs, StaticInputs
from viewer.core.kernels import KERNEL_NAMES
from viewer.core.rig import Rig
from viewer.io.rigs import load_rig
from viewer.core.shading import LIGHTING_PRESETS
from viewer.errors import PsdError

log = logging.getLogger("psd.viewer")


@dataclasses.dataclass(frozen=True)
class ViewMode:
    """One entry of the mode selector: a rig mode plus the solver settings it forces."""

    key: str
    label: str
    rig_mode: str  # "ssd" | "blend" | "psd"
    overrides: tuple[tuple[str, object], ...] = ()


VIEW_MODES = {
    "ssd": ViewMode("ssd", "SSD (skinning only)", "ssd"),
    "psd": ViewMode("psd", "PSD", "psd", (("method", "rbf"), ("weighted", False))),
    "wpsd": ViewMode("wpsd", "Weighted PSD", "psd", (("method", "rbf"), ("weighted", True))),
    "shepard": ViewMode("shepard", "Shepard", "psd", (("method", "shepard"),)),
    "blend": ViewMode("blend", "Shape interpolation (keys)", "blend"),
}


NUDGE_FRACTION = 0.01  # one arrow-key press moves an axis by 1 % of its range (10 % with shift)
SWEEP_SAMPLES = 65  # points along the activation sweep curve
MAX_MESSAGES = 200  # log lines kept for the in-window log
PREPARED_CACHE = 6  # solved (mode, settings) pairs kept, so switching modes back and forth does not re-solve


@dataclasses.dataclass
class Prepared:
    """A rig solved for one view mode, with its upload-once inputs."""

    key: tuple
    rig: Rig
    mode: ViewMode
    static: StaticInputs
    seconds: float  # how long preparing took


@dataclasses.dataclass
class Job:
    """Work running on the worker thread."""

    what: str
    future: concurrent.futures.Future | None  # set by ViewerState._submit right after the job is made
    started: float
    progress: float | None = None  # fraction from Rig.solve(progress=...), None until the first report
    on_done: Callable | None = None

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started


class ViewerState:
    """Everything the viewer shows, and every change a user can make.

    Parameters
    ----------
    rig : Rig
        The loaded rig (its file's solver settings are the starting point of the Tune panel).
    path : str
        Where it was loaded from (shown in the title, remembered between runs).
    """

    def __init__(self, rig: Rig, path: str):
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="psd-solve")
        self._lock = threading.Lock()
        self.jobs: list[Job] = []
        self.messages: list[tuple[str, str]] = []  # (level, text), newest last
        self.error: str | None = None  # the latest error, shown in a banner until dismissed
        self.prepared: dict[tuple, Prepared] = {}
        self._pending_keys: set[tuple] = set()
        self.generation = 0  # bumps when a new file is installed (the window re-frames and rebuilds renderers)
        self.frame_count = 0
        # Display
        self.split = False
        self.heatmap = False
        self.heatmap_scale: float | None = None  # None: the renderer's automatic scale
        self.wireframe = False
        self.lighting = LIGHTING_PRESETS[0]
        self.background = (0.16, 0.17, 0.20)
        self.overlay = True  # labels and spinner drawn over the 3-D viewport
        self.viewport_aspect = 1.0  # width / height of one side of the 3-D view, set by the window each frame
        self.sweep_axis: str | None = None
        self.screenshot_requests: list[str] = []
        self.plotted: dict[str, float] = {}  # what the activation bar plot drew last frame (tests compare it)
        self._sweep_cache: tuple | None = None
        self._frame_cache: dict[tuple, FrameInputs] = {}
        self._install_rig(rig, path)

    # ============================================================== file
    def _install_rig(self, rig: Rig, path: str) -> None:
        self.base_rig = rig
        self.path = str(path)
        self.solver = rig.solver  # the Tune panel's settings (method/weighted come from the view mode)
        self.pose: dict[str, float] = rig.pose_space.default_pose() if rig.pose_space else {}
        self.blend_weights: list[float] | None = None  # None: the file's (or the animation's) morph weights
        self.animation: int | None = None
        self.time = 0.0
        self.playing = False
        self.speed = 1.0
        modes = self.available_modes()
        self.mode = "psd" if "psd" in modes else modes[0]
        self.compare_mode = "ssd" if rig.is_skinned else "blend"
        if self.compare_mode not in modes:
            self.compare_mode = modes[0]
        self.sweep_axis = rig.pose_space.axis_names[0] if rig.pose_space and rig.pose_space.axes else None
        self.prepared.clear()
        self._frame_cache.clear()
        self._sweep_cache = None
        self.camera = self._framing_camera()
        self.generation += 1
        self._request(self.mode)
        if self.split:
            self._request(self.compare_mode)
        self._request_analysis()

    def open_file(self, path: str) -> None:
        """Load another file on the worker thread; the current rig stays until it has loaded (and on failure)."""
        path = str(path)

        def work(_job):
            return load_rig(path, whole_scene=True)

        def done(rig):
            self._install_rig(rig, path)
            self.info(f"opened {path}: {rig.vertex_count} vertices, "
                      f"{len(rig.example_names)} examples, modes {', '.join(self.available_modes())}")

        self._submit(f"loading {path}", work, done)

    @property
    def rig_name(self) -> str:
        import os

        return os.path.splitext(os.path.basename(self.path))[0]

    def available_modes(self) -> list[str]:
        """The view modes this rig supports, in menu order."""
        rig = self.base_rig
        out = []
        if rig.is_skinned:
            out.append("ssd")
        if rig.pose_space is not None and rig.pose_space.examples:
            out += ["psd", "wpsd", "shepard"] if rig.is_skinned else ["psd", "shepard"]
        if len(rig.geometry.targets) and (not rig.is_skinned or rig.pose_space is None):
            out.append("blend")  # blend shapes proper (a face); a skinned rig's targets are rest-space correctives
        return out or ["blend"]

    # ============================================================== pose
    @property
    def axes(self):
        return list(self.base_rig.pose_space.axes) if self.base_rig.pose_space else []

    def set_axis(self, name: str, value: float) -> None:
        """Set one pose axis (its own units), clamped to the axis range."""
        axis = self.base_rig.pose_space.axis(name)
        value = float(value)
        if not math.isfinite(value):
            self.report_error(f"axis {name}: {value} is not a finite number")
            return
        self.pose[name] = min(max(value, axis.min), axis.max)

    def reset_axis(self, name: str) -> None:
        self.pose[name] = self.base_rig.pose_space.axis(name).default

    def reset_pose(self) -> None:
        self.pose = self.base_rig.pose_space.default_pose() if self.base_rig.pose_space else {}

    def nudge_axis(self, name: str, steps: float) -> None:
        """Move an axis by ``steps`` × :data:`NUDGE_FRACTION` of its range (the arrow keys)."""
        axis = self.base_rig.pose_space.axis(name)
        self.set_axis(name, self.pose[name] + steps * NUDGE_FRACTION * axis.span)

    def go_to_example(self, name: str) -> None:
        """Jump to a named example's pose (axes it does not name return to their defaults)."""
        self.pose = dict(self.base_rig.example_pose(name))
        if "blend" in self.available_modes():  # the keys view shows that example's shape, alone
            example = next(e for e in self.base_rig.pose_space.examples if e.name == name)
            self.blend_weights = [1.0 if k == example.target else 0.0 for k in range(len(self.base_rig.geometry.targets))]
        if self.animation is not None:
            self.playing = False

    def pad_axes(self) -> tuple[str, str] | None:
        """The first two abstract (non-joint) axes, for the 2-D pad; None when there are fewer than two."""
        abstract = [a.name for a in self.axes if a.joint is None]
        return (abstract[0], abstract[1]) if len(abstract) >= 2 else None

    def effective_pose(self) -> dict[str, float]:
        """The axis values the mesh shows: the sliders, with joint axes read from a playing animation."""
        rig = self.base_rig
        if rig.pose_space is None:
            return {}
        if self.animation is None:
            return dict(self.pose)
        _, values = rig.node_pose(self._request_pose(), animation=self.animation, time=self.time)
        return values

    def _request_pose(self) -> dict[str, float]:
        """The pose handed to ``Rig.frame_inputs``: with an animation, joint axes are left to the animation."""
        if self.animation is None:
            return dict(self.pose)
        return {a.name: self.pose[a.name] for a in self.axes if a.joint is None}

    # ============================================================== modes and solver
    def set_mode(self, mode: str) -> None:
        """Choose the view mode (a key of :data:`VIEW_MODES` that :meth:`available_modes` lists)."""
        if mode not in self.available_modes():
            self.report_error(f"mode {mode!r} is not available for {self.rig_name}; "
                              f"expected one of {', '.join(self.available_modes())}")
            return
        self.mode = mode
        self._request(mode)
        self._request_analysis()

    def set_compare_mode(self, mode: str) -> None:
        if mode not in self.available_modes():
            self.report_error(f"compare mode {mode!r} is not available for {self.rig_name}")
            return
        self.compare_mode = mode
        if self.split:
            self._request(mode)

    def set_split(self, on: bool) -> None:
        """Side-by-side view: :attr:`compare_mode` on the left, :attr:`mode` on the right, one camera."""
        self.split = bool(on)
        if self.split:
            self._request(self.compare_mode)

    def set_solver(self, **overrides) -> None:
        """Change kernel / sigma (number or "auto") / smoothing / polynomial / power and re-solve on the worker.

        Invalid values are reported (in the window and the log) and not applied.
        """
        unknown = set(overrides) - {"kernel", "sigma", "smoothing", "polynomial", "power"}
        if unknown:
            self.report_error(f"unknown solver setting(s) {', '.join(sorted(unknown))}")
            return
        try:
            settings = self.solver.replace(**overrides).validate()
        except PsdError as e:
            e = e.located(pointer="viewer Tune panel")
            self.report_error(str(e))
            return
        if settings == self.solver:
            return
        self.solver = settings
        self._request(self.mode)
        if self.split:
            self._request(self.compare_mode)
        self._request_analysis()

    def _key(self, mode: str) -> tuple:
        vm = VIEW_MODES[mode]
        if vm.rig_mode != "psd":
            return (self.generation, vm.rig_mode)
        settings = self.solver.replace(**dict(vm.overrides))
        return (self.generation, "psd", settings)

    def _request(self, mode: str) -> None:
        key = self._key(mode)
        if key in self.prepared or key in self._pending_keys:
            return
        vm = VIEW_MODES[mode]
        base = self.base_rig
        self._pending_keys.add(key)

        def work(job: Job):
            t0 = time.perf_counter()
            rig = base.with_solver(**dataclasses.asdict(key[2])) if vm.rig_mode == "psd" else base
            if vm.rig_mode == "psd":
                def progress(fraction: float) -> None:
                    job.progress = min(max(float(fraction), 0.0), 1.0)
                rig.solve(progress=progress)
                if rig.pose_space.examples:
                    rig.example_activations(rig.pose_space.default_pose())  # builds the cardinal basis here too
            static = rig.static_inputs(vm.rig_mode)
            return Prepared(key, rig, vm, static, time.perf_counter() - t0)

        def done(prep: Prepared):
            self._pending_keys.discard(key)
            if key[0] != self.generation:
                return
            self.prepared[key] = prep
            while len(self.prepared) > PREPARED_CACHE:
                self.prepared.pop(next(iter(self.prepared)))
            if vm.rig_mode == "psd":
                d = prep.rig.solved.diagnostics
                cond = f", condition number {d.condition_number:.3g}" if d is not None else ""
                self.info(f"solved {vm.label} ({prep.rig.solved.settings.describe()}) in {prep.seconds:.2f} s{cond}")
                for w in prep.rig.solved.warnings:
                    self.warn(w)

        def failed():
            self._pending_keys.discard(key)

        label = f"solving {vm.label}" if vm.rig_mode == "psd" else f"preparing {vm.label}"
        self._submit(label, work, done, failed)

    def _request_analysis(self) -> None:
        if "psd" in self.available_modes() and VIEW_MODES[self.mode].rig_mode != "psd":
            self._request("psd")

    def view(self, side: str = "main") -> Prepared | None:
        """What a side shows: the requested mode if solved, else the last prepared one of that rig (or None)."""
        mode = self.mode if side == "main" else self.compare_mode
        key = self._key(mode)
        if key in self.prepared:
            return self.prepared[key]
        same_mode = [p for k, p in self.prepared.items() if k[0] == self.generation and p.mode.key == mode]
        if same_mode:
            return same_mode[-1]
        same_kind = [p for k, p in self.prepared.items()
                     if k[0] == self.generation and p.mode.rig_mode == VIEW_MODES[mode].rig_mode]
        return same_kind[-1] if same_kind else None

    def analysis(self) -> Prepared | None:
        """The solved PSD whose activations the plots show (the main mode's, or plain PSD in SSD/keys modes)."""
        if VIEW_MODES[self.mode].rig_mode == "psd":
            return self.view("main")
        key = self._key("psd")
        if key in self.prepared:
            return self.prepared[key]
        psd = [p for k, p in self.prepared.items() if k[0] == self.generation and p.mode.rig_mode == "psd"]
        return psd[-1] if psd else None

    def is_current(self, side: str = "main") -> bool:
        """True when the side shows exactly the requested mode and settings (not an older solve)."""
        p = self.view(side)
        return p is not None and p.key == self._key(self.mode if side == "main" else self.compare_mode)

    # ============================================================== per-frame inputs
    def frame_inputs(self, side: str = "main") -> tuple[Prepared, FrameInputs] | None:
        """The rig view of a side and its frame inputs at the current pose / animation time (cached)."""
        p = self.view(side)
        if p is None:
            return None
        pose = self._request_pose()
        weights = tuple(self.blend_weights) if (self.blend_weights is not None and p.mode.rig_mode == "blend") else None
        ckey = (p.key, tuple(sorted(pose.items())), weights, self.animation, round(self.time, 6))
        frame = self._frame_cache.get(ckey)
        if frame is None:
            try:
                frame = p.rig.frame_inputs(pose, mode=p.mode.rig_mode, weights=weights, animation=self.animation,
                                           time=self.time)
            except PsdError as e:
                self.report_error(str(e))
                return None
            if len(self._frame_cache) > 8:
                self._frame_cache.clear()
            self._frame_cache[ckey] = frame
        return p, frame

    def activations(self) -> dict[str, float]:
        """Each example's activation at the shown pose (``Rig.example_activations`` of :meth:`analysis`)."""
        p = self.analysis()
        if p is None or p.rig.pose_space is None or not p.rig.pose_space.examples:
            return {}
        return p.rig.example_activations(self.effective_pose())

    def sweep(self, axis: str | None = None, samples: int = SWEEP_SAMPLES):
        """Activations along a sweep of one axis (others at the shown pose).

        Returns
        -------
        xs : (samples,) float64, axis values in its units
        curves : dict name -> (samples,) float64
        """
        axis = axis or self.sweep_axis
        p = self.analysis()
        if p is None or axis is None or not p.rig.pose_space.examples:
            return np.zeros(0), {}
        pose = self.effective_pose()
        key = (p.key, axis, samples, tuple(sorted((k, v) for k, v in pose.items() if k != axis)))
        if self._sweep_cache is not None and self._sweep_cache[0] == key:
            return self._sweep_cache[1]
        a = p.rig.pose_space.axis(axis)
        xs = np.linspace(a.min, a.max, samples)
        rows = [p.rig.example_activations({**pose, axis: float(x)}) for x in xs]
        curves = {name: np.array([r[name] for r in rows]) for name in rows[0]}
        self._sweep_cache = (key, (xs, curves))
        return xs, curves

    def set_sweep_axis(self, name: str) -> None:
        self.base_rig.pose_space.axis(name)
        self.sweep_axis = name

    # ============================================================== animation
    def animation_names(self) -> list[str]:
        return [a.name or f"animation {i}" for i, a in enumerate(self.base_rig.scene.animations)]

    def animation_duration(self) -> float:
        if self.animation is None:
            return 0.0
        return float(self.base_rig.scene.animations[self.animation].duration)

    def set_animation(self, index: int | None) -> None:
        """Choose a glTF animation (None: the sliders drive every axis)."""
        if index is not None and not 0 <= index < len(self.base_rig.scene.animations):
            self.report_error(f"animation {index} does not exist; the file has {len(self.base_rig.scene.animations)}")
            return
        self.animation = index
        self.time = 0.0
        self.playing = index is not None

    def play(self, on: bool = True) -> None:
        self.playing = bool(on) and self.animation is not None

    def set_time(self, t: float) -> None:
        d = self.animation_duration()
        self.time = float(min(max(t, 0.0), d)) if d > 0 else 0.0

    def set_speed(self, speed: float) -> None:
        self.speed = float(min(max(speed, 0.0), 10.0))

    def advance(self, dt: float) -> None:
        """Move the animation clock by ``dt`` seconds of wall time (looping)."""
        if not self.playing or self.animation is None:
            return
        d = self.animation_duration()
        self.time = float((self.time + dt * self.speed) % d) if d > 0 else 0.0

    def set_blend_weight(self, index: int, value: float) -> None:
        """Set one morph weight of the keys (shape interpolation) mode."""
        n = len(self.base_rig.geometry.targets)
        if self.blend_weights is None:
            self.blend_weights = [float(w) for w in self.base_rig.morph_weights()] if n else []
            self.blend_weights += [0.0] * (n - len(self.blend_weights))
        self.blend_weights[index] = float(value)

    def use_file_weights(self) -> None:
        self.blend_weights = None

    # ============================================================== display and camera
    def set_display(self, *, heatmap=None, heatmap_scale=..., wireframe=None, lighting=None, background=None,
                    overlay=None) -> None:
        """Display toggles (None / ... leave a setting as it is)."""
        if heatmap is not None:
            self.heatmap = bool(heatmap)
        if heatmap_scale is not ...:
            self.heatmap_scale = None if heatmap_scale is None else float(heatmap_scale)
        if wireframe is not None:
            self.wireframe = bool(wireframe)
        if lighting is not None:
            if lighting not in LIGHTING_PRESETS:
                self.report_error(f"unknown lighting preset {lighting!r}; expected one of {', '.join(LIGHTING_PRESETS)}")
            else:
                self.lighting = lighting
        if background is not None:
            self.background = tuple(float(c) for c in background[:3])
        if overlay is not None:
            self.overlay = bool(overlay)

    def _framing_camera(self, aspect: float = 1.0) -> Camera:
        """A camera fitted to the mesh at the shown pose and at every example (skinning only: correctives are
        small), so posing does not leave the frame (:func:`fit_camera`)."""
        rig = self.base_rig
        poses = [self._request_pose() or None] + [rig.example_pose(n) for n in rig.example_names]
        clouds = []
        for pose in poses:
            try:
                clouds.append(rig.deform(pose, mode="ssd", animation=self.animation, time=self.time))
            except PsdError:
                clouds.append(rig.geometry.positions)
        return fit_camera(np.concatenate(clouds), aspect=aspect)

    def frame_mesh(self, aspect: float | None = None) -> None:
        """Fit the camera to the mesh (the F key); ``aspect`` defaults to the last drawn (half) viewport's."""
        self.camera = self._framing_camera(self.viewport_aspect if aspect is None else aspect)

    def orbit(self, d_az: float, d_el: float) -> None:
        self.camera.orbit(d_az, d_el)

    def pan(self, dx: float, dy: float) -> None:
        self.camera.pan(dx, dy)

    def zoom(self, factor: float) -> None:
        if factor > 0 and math.isfinite(factor):
            self.camera.zoom(factor)

    def request_screenshot(self, path: str) -> None:
        """Save the whole window (mesh and panels) as PNG after the next frame is drawn."""
        self.screenshot_requests.append(str(path))

    # ============================================================== diagnostics text
    def diagnostics(self) -> dict:
        """Condition number, σ, LOO error and warnings of the analysed solve (empty before it is solved)."""
        p = self.analysis()
        if p is None:
            return {}
        s = p.rig.solved
        d = s.diagnostics
        out = {"settings": s.settings.describe(), "sigma": s.settings.sigma, "warnings": list(s.warnings),
               "examples": len(s.names)}
        if d is not None:
            from viewer.core.rbf import CONDITION_WARN

            out.update(condition_number=d.condition_number, relative_residual=d.relative_residual,
                       sigma_chosen_by_loo=d.sigma_chosen_by_loo, loo_error=d.loo_error,
                       nearest_pair=d.nearest_pair, ill_conditioned=d.condition_number > CONDITION_WARN)
        return out

    # ============================================================== worker and log
    def _submit(self, what: str, work: Callable, on_done: Callable | None = None,
                on_fail: Callable | None = None) -> Job:
        """Run ``work(job)`` on the worker; the job exists before the work starts, so no progress report is lost."""
        job = Job(what, None, time.perf_counter(), on_done=(on_done, on_fail))
        with self._lock:
            job.future = self._executor.submit(work, job)
            self.jobs.append(job)
        return job

    @property
    def busy(self) -> bool:
        return bool(self.jobs)

    def poll(self) -> None:
        """Install finished worker results (main thread, once per frame)."""
        with self._lock:
            finished = [j for j in self.jobs if j.future.done()]
            self.jobs = [j for j in self.jobs if not j.future.done()]
        for job in finished:
            on_done, on_fail = job.on_done
            try:
                result = job.future.result()
            except PsdError as e:
                self.report_error(f"{job.what} failed: {e}")
                if on_fail:
                    on_fail()
                continue
            except Exception as e:  # noqa: BLE001 — a bug in a solver must not take the window down
                log.exception("%s failed", job.what)
                self.report_error(f"{job.what} failed: {type(e).__name__}: {e}")
                if on_fail:
                    on_fail()
                continue
            if on_done:
                on_done(result)

    def wait_idle(self, timeout: float = 120.0) -> None:
        """Block until the worker has finished everything queued, then install it (scripts and ``--frames``)."""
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

    def info(self, text: str) -> None:
        log.info(text)
        self._message("info", text)

    def warn(self, text: str) -> None:
        log.warning(text)
        self._message("warning", text)

    def report_error(self, text: str) -> None:
        """Show an error in the window (banner + log) and the Python log; the viewer keeps what it had."""
        log.error(text)
        self.error = text
        self._message("error", text)

    def _message(self, level: str, text: str) -> None:
        self.messages.append((level, text))
        del self.messages[:-MAX_MESSAGES]


__all__ = ["KERNEL_NAMES", "LIGHTING_PRESETS", "VIEW_MODES", "Prepared", "ViewMode", "ViewerState"]
