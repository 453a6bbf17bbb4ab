"""The viewer's UI state: a plain class the widgets *and* scripted tests drive through the same methods.

Nothing here imports glfw, imgui or moderngl. The window (``viewer.app.app``) reads this state each frame, draws the
widgets, and calls the methods below when the user moves something; tests call the same methods directly.

Slow work (loading a file, solving the pose space) runs on the worker thread (``viewer.app.worker``); solved views are
kept by ``viewer.app.solves``. Results are installed by :meth:`ViewerState.poll` on the main thread, so the window
keeps rendering the rig it has meanwhile.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from viewer.app.solves import Prepared, SolveCache, prepared_key
from viewer.app.worker import Worker
from viewer.core.camera import Camera, fit_camera, framing_sample
from viewer.core.frame import FrameInputs
from viewer.core.kernels import KERNEL_NAMES
from viewer.core.modes import MODES, mode_of_settings
from viewer.core import skeleton
from viewer.core.rig import Rig
from viewer.core.shading import LIGHTING_PRESETS
from viewer.errors import PsdError
from viewer.io.rigs import load_rig
from viewer.paths import rig_display_name

log = logging.getLogger("psd.viewer")


NUDGE_FRACTION = 0.01  # one arrow-key press moves an axis by 1 % of its range (10 % with shift)
SWEEP_SAMPLES = 65  # points along the activation sweep curve
FRAMING_VERTEX_POSES = 4_000_000  # the framing deforms at most this many vertices x poses (every example below)
MAX_MESSAGES = 200  # log lines kept for the in-window log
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
        self.messages: list[tuple[str, str]] = []  # (level, text), newest last
        self.error: str | None = None  # the latest error, shown in a banner until dismissed
        self.worker = Worker(self.report_error)
        self.saver = Worker(self.report_error)  # the live link's writes of the file, behind what is shown
        self.solves = SolveCache(self.worker, self.info, self.warn)
        self.content_version = 0  # bumps when a morph target was replaced in place (the live link)
        self.replaced_targets: list = []  # what they changed (TargetReplacement), for the GPU to upload again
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
        self.open_sections: set[str] = set()  # panel sections to open once (scripts, screenshots)
        self.closed_sections: set[str] = set()  # and to close once
        self.plotted: dict[str, float] = {}  # what the activation bar plot drew last frame (tests compare it)
        self._sweep_cache: tuple | None = None
        self._frame_cache: dict[tuple, FrameInputs] = {}
        self.joint_rotations: dict[int, tuple[float, float, float]] = {}  # the skeleton sliders (--joint)
        self.selected_joint: int | None = None
        self.joint_scroll = False
        from viewer.app.sculpting import Sculpting

        self.sculpting = Sculpting(self)
        self._install_rig(rig, path)

    # ============================================================== file
    def _install_rig(self, rig: Rig, path: str) -> None:
        self.base_rig = rig
        self.joint_rotations = {}
        self.selected_joint = None
        self.sculpting.links.clear()
        self.path = str(path)
        # The Tune panel's settings, one per driver; method and weighted come from the mode (psd / wpsd / shepard).
        self.solvers = tuple(x.replace(method="rbf", weighted=False) for x in rig.solvers)
        self.tune_driver = 0  # which driver the Tune panel edits
        self.pose: dict[str, float] = rig.pose_space.default_pose() if rig.pose_space else {}
        self.blend_weights: list[float] | None = None  # None: the file's (or the animation's) morph weights
        self.animation: int | None = None
        self.time = 0.0
        self.playing = False
        self.speed = 1.0
        modes = self.available_modes()
        # A rig opens in the file's own method (a weighted rig in weighted PSD); a plain glTF in what psd render
        # and psd pose show for it (Rig.default_mode: its morph weights blended, or skinning only), so a picture and
        # the window say the same thing.
        preferred = mode_of_settings(rig.solver) if rig.pose_space is not None else rig.default_mode
        self.mode = preferred if preferred in modes else ("psd" if "psd" in modes else modes[0])
        self.compare_mode = "ssd" if rig.is_skinned else "blend"
        if self.compare_mode not in modes:
            self.compare_mode = modes[0]
        self.sweep_axis = rig.pose_space.axis_names[0] if rig.pose_space and rig.pose_space.axes else None
        self.solves.clear()
        self._frame_cache.clear()
        self._sweep_cache = None
        self.generation += 1
        self._example_cloud = None  # (generation, animation, time) and the examples' framing points
        self.camera = self._framing_camera()
        self._request(self.mode)
        if self.split:
            self._request(self.compare_mode)
        self._request_analysis()

    def open_file(self, path: str) -> None:
        """Load another file on the worker thread; the current rig stays until it has loaded (and on failure)."""
        path = str(path)

        def work(_job):
            return load_rig(path, whole_scene=True, editable=True)

        def done(rig):
            self._install_rig(rig, path)
            self.info(f"opened {path}: {rig.vertex_count} vertices, "
                      f"{len(rig.example_names)} examples, modes {', '.join(self.available_modes())}")

        self.worker.submit(f"loading {path}", work, done)

    @staticmethod
    def load_for_reload(path: str) -> Rig:
        """Load a file for :meth:`install_reloaded` (the worker's half of a reload)."""
        return load_rig(path, whole_scene=True, editable=True)

    def install_reloaded(self, rig: Rig) -> None:
        """Install the same file again after an edit (an example added, a sculpt re-imported): pose, joint
        sliders, animation, modes and camera stay as they are."""
        keep = (dict(self.pose), dict(self.joint_rotations), self.selected_joint, self.animation, self.time,
                self.playing, self.mode, self.compare_mode, self.camera, dict(self.sculpting.links))
        self._install_rig(rig, self.path)
        (pose, joints, selected, self.animation, self.time, self.playing, mode, compare, self.camera,
         links) = keep
        self.pose.update({k: v for k, v in pose.items() if k in self.pose})
        self.joint_rotations, self.selected_joint = joints, selected
        self.sculpting.links.update(links)
        modes = self.available_modes()
        if mode in modes and mode != self.mode:
            self.set_mode(mode)
        if compare in modes:
            self.set_compare_mode(compare)

    def reload(self) -> None:
        """Read the file again (it was edited elsewhere) keeping the view (:meth:`install_reloaded`)."""
        path = self.path
        self.worker.submit(f"reloading {path}", lambda _job: self.load_for_reload(path), self.install_reloaded)

    @property
    def rig_name(self) -> str:
        return rig_display_name(self.path)

    def available_modes(self) -> list[str]:
        """The view modes this rig supports, in menu order (``Rig.available_modes``, the one mode policy)."""
        return self.base_rig.available_modes()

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
        """The first two abstract (non-joint) axes of one driver, for the 2-D pad; None when no driver has two."""
        for driver in self.base_rig.pose_space.drivers if self.base_rig.pose_space else ():
            abstract = [a.name for a in driver.axes if a.joint is None]
            if len(abstract) >= 2:
                return abstract[0], abstract[1]
        return None

    def pad_examples(self, pad: tuple[str, str]) -> list:
        """The examples the pad shows: those of the driver of its axes (another driver's sit elsewhere)."""
        ps = self.base_rig.pose_space
        return list(ps.drivers[ps.driver_of_axis(pad[0])].examples)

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

    # ============================================================== skeleton sliders
    def joint_tree(self) -> list[tuple[int, int, str]]:
        """Every node as ``(index, depth, name)`` in tree order (the skeleton panel; ``skeleton.tree_rows``)."""
        nodes = self.base_rig.scene.nodes
        return [(i, depth, nodes[i].name or f"node {i}") for i, depth, _ in skeleton.tree_rows(self.base_rig.scene)]

    def axis_driving(self, joint: int) -> str | None:
        """The pose-space axis that turns ``joint`` (its sliders are the axis's then), or None."""
        for a in self.axes:
            if a.joint == joint:
                return a.name
        return None

    def select_joint(self, joint: int | None) -> None:
        if joint is not None and not 0 <= joint < len(self.base_rig.scene.nodes):
            self.report_error(f"node {joint} does not exist")
            return
        self.selected_joint = joint
        self.joint_scroll = joint is not None  # the Skeleton tree scrolls to it on its next draw

    def set_joint_rotation(self, joint: int, degrees) -> None:
        """Rotate a node about its local X, Y, Z axes on top of its rest rotation (``--joint`` semantics:
        ``q_rest · qz · qy · qx``); refused on a joint a pose-space axis drives."""
        angles = tuple(float(x) for x in degrees)
        if len(angles) != 3 or not all(math.isfinite(x) for x in angles):
            self.report_error(f"joint {joint}: expected three finite angles, got {degrees!r}")
            return
        driver = self.axis_driving(joint)
        if driver is not None:
            self.report_error(f"joint {self.base_rig.scene.nodes[joint].name or joint} is driven by axis {driver!r}: "
                              "use its slider")
            return
        if angles == (0.0, 0.0, 0.0):
            self.joint_rotations.pop(joint, None)
        else:
            self.joint_rotations[joint] = angles

    def reset_joints(self) -> None:
        self.joint_rotations = {}

    def deform_request(self, p: Prepared) -> dict:
        """The keyword arguments of ``Rig.deform`` / ``frame_inputs`` for what a prepared view shows now."""
        weights = tuple(self.blend_weights) if (self.blend_weights is not None and p.mode.kind == "blend") else None
        return {"pose": self._request_pose(), "mode": p.mode.kind, "weights": weights, "animation": self.animation,
                "time": self.time, "joints": dict(self.joint_rotations) or None}

    # ============================================================== modes and solver
    def set_mode(self, mode: str) -> None:
        """Choose the view mode (a key of :data:`viewer.core.modes.MODES` that :meth:`available_modes` lists)."""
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

    @property
    def solver(self) -> SolverSettings:
        """The settings the Tune panel shows: its driver's (:attr:`tune_driver`)."""
        return self.solvers[self.tune_driver]

    def set_tune_driver(self, name: str) -> None:
        """Choose the driver the Tune panel edits (a rig of several drivers tunes each on its own)."""
        names = [d.name for d in self.base_rig.pose_space.drivers] if self.base_rig.pose_space else []
        if name not in names:
            self.report_error(f"unknown driver {name!r}; the rig has {', '.join(names) or 'none'}")
            return
        self.tune_driver = names.index(name)

    def set_solver(self, **overrides) -> None:
        """Change kernel / sigma (number or "auto") / smoothing / polynomial / power and re-solve on the worker.

        Invalid values are reported (in the window and the log) and not applied.
        """
        unknown = set(overrides) - {"kernel", "sigma", "smoothing", "polynomial", "power"}
        if unknown:
            self.report_error(f"unknown solver setting(s) {', '.join(sorted(unknown))}")
            return
        try:
            settings = self.solver.replace(**overrides).validate()  # the Tune panel's driver's
        except PsdError as e:
            self.report_error(str(e.located(pointer="viewer Tune panel")))
            return
        if settings == self.solver:
            return
        self.solvers = tuple(settings if k == self.tune_driver else x for k, x in enumerate(self.solvers))
        self._request(self.mode)
        if self.split:
            self._request(self.compare_mode)
        self._request_analysis()

    def _key(self, mode: str) -> tuple:
        return prepared_key(self.generation, mode, self.solvers, self.base_rig.storage)

    @property
    def half_precision(self) -> bool:
        return self.base_rig.storage.precision == "half"

    def set_half_precision(self, on: bool) -> None:
        """Store the correctives as float16 (RGBA16F) or float32; the storage error is logged when half."""
        precision = "half" if on else "float"
        if precision == self.base_rig.storage.precision:
            return
        try:
            self.base_rig = self.base_rig.with_storage(precision=precision)
        except PsdError as e:
            self.report_error(str(e))
            return
        self._frame_cache.clear()
        self._request(self.mode)
        if self.split:
            self._request(self.compare_mode)
        self._request_analysis()

    def _request(self, mode: str) -> None:
        self.solves.request(self.base_rig, self.generation, mode, self.solvers, lambda: self.generation)

    def _request_analysis(self) -> None:
        if "psd" in self.available_modes() and MODES[self.mode].kind != "psd":
            self._request("psd")

    @property
    def prepared(self) -> dict[tuple, Prepared]:
        """Every prepared view, by key (tests and the viewport read it)."""
        return self.solves.prepared

    def view(self, side: str = "main") -> Prepared | None:
        """What a side shows: the requested mode if solved, else the last prepared one of that rig (or None)."""
        return self.solves.find(self.generation, self.mode if side == "main" else self.compare_mode, self.solvers,
                                self.base_rig.storage)

    def analysis(self) -> Prepared | None:
        """The solved PSD whose activations the plots show (the main mode's, or plain PSD in SSD/keys modes)."""
        if MODES[self.mode].kind == "psd":
            return self.view("main")
        return self.solves.latest_psd(self.generation, self.solvers, self.base_rig.storage)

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
        request = self.deform_request(p)
        ckey = (p.key, tuple(sorted(request["pose"].items())), request["weights"], self.animation,
                round(self.time, 6), tuple(sorted(self.joint_rotations.items())))
        frame = self._frame_cache.get(ckey)
        if frame is None:
            try:
                frame = p.rig.frame_inputs(**request)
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
        small), so posing does not leave the frame (:func:`fit_camera`). The examples' points are kept for the
        file, animation and time, so framing again (the first frame's aspect, the F key) deforms the shown pose
        only: a 1M-vertex rig was deformed at 17 poses twice on opening, 6 s."""
        rig = self.base_rig
        key = (self.generation, self.animation, self.time)
        if self._example_cloud is None or self._example_cloud[0] != key:
            names = list(rig.example_names)
            most = max(1, FRAMING_VERTEX_POSES // max(rig.vertex_count, 1))  # a big rig: a spread of examples
            if len(names) > most:
                names = [names[i] for i in np.linspace(0, len(names) - 1, most).round().astype(int)]
            self._example_cloud = (key, [self._framing_points(rig.example_pose(n)) for n in names])
        clouds = [self._framing_points(self._request_pose() or None)] + self._example_cloud[1]
        return fit_camera(np.concatenate(clouds), aspect=aspect)

    def _framing_points(self, pose) -> np.ndarray:
        try:
            return framing_sample(self.base_rig.deform(pose, mode="ssd", animation=self.animation, time=self.time))
        except PsdError:
            return framing_sample(self.base_rig.geometry.positions)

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
    @property
    def jobs(self):
        """The worker's jobs in flight (the spinner reads them)."""
        return self.worker.jobs

    @property
    def busy(self) -> bool:
        return self.worker.busy

    def poll(self) -> None:
        """Install finished worker results and look at live-linked sculpt files (main thread, once per frame)."""
        self.worker.poll()
        self.saver.poll()
        self.solves.tick()
        self.sculpting.poll()

    def targets_replaced(self, replaced) -> None:
        """A morph target of the shown rig was replaced in place (the live link, ``MeshGeometry.replace_target``,
        which says what changed: ``replaced``): the window uploads it again and draws anew."""
        self.replaced_targets.append(replaced)
        self.content_version += 1
        self._frame_cache.clear()

    @property
    def change_pending(self) -> bool:
        """A change of what is shown is being made on the worker (the live link re-importing a sculpt): the
        viewport does not start its slow antialiased redraw of a picture about to change."""
        return self.sculpting.busy

    def take_replaced_targets(self) -> list:
        """The targets replaced since the last call (the viewport uploads them once)."""
        out, self.replaced_targets = self.replaced_targets, []
        return out

    def wait_idle(self, timeout: float = 120.0, *, background: bool = True) -> None:
        """Block until the worker has finished everything queued, then install it (scripts and ``--frames``);
        ``background=False`` leaves refinements running (``Job.background``: a large rig's normal deltas), else
        they are started first if the window has not drawn a picture yet."""
        if background:
            self.worker.wait_idle(timeout, background=False)
            self.solves.tick(now=True)
        self.worker.wait_idle(timeout, background=background)
        if background:
            self.sculpting.save_now()
            self.saver.wait_idle(timeout)

    def picture_drawn(self) -> None:
        """The window drew a picture of the mesh (refinements wait for the first: ``SolveCache.tick``)."""
        self.solves.pictures += 1

    def close(self) -> None:
        self.worker.close()
        self.sculpting.save_now()
        self.saver.close(cancel=False)  # a sculpt being saved into the file is finished first, never lost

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


__all__ = ["KERNEL_NAMES", "LIGHTING_PRESETS", "MODES", "Prepared", "ViewerState"]
