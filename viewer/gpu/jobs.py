"""``psd render``: single frames, side-by-side comparisons and contact sheets, headless.

Everything is solved on the CPU first (``Rig``); one headless context is made for the whole job; one
:class:`MeshRenderer` per mode is uploaded once and then only re-posed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping

import numpy as np

from viewer.compose import contact_sheet, join_panels, overlay_label, overlay_legend
from viewer.core.camera import Camera, frame_points, framing_sample
from viewer.core.geometry import bounding_box
from viewer.core.modes import caption
from viewer.errors import PsdError
from viewer.gpu.context import create_headless_context
from viewer.gpu.offscreen import render_with
from viewer.gpu.renderer import DrawStyle, MeshRenderer
from viewer.io.images import (
    is_animation_file,
    save_animation,
    save_image,
    sequence_path,
    sequence_pattern,
)
from viewer.options import parse_camera, parse_triple

FRAME_SIZE = (960, 720)  # default size of a psd render frame (pixels)
SHEET_CELL = (300, 300)  # default panel size of a contact sheet (pixels)
SHEET_MAX_COLUMNS = 5  # a sheet wraps into bands of at most this many poses (each band: SSD/keys above PSD)
SHEET_BAND_GAP = 14  # pixels between bands, so a band's two rows read as one pair
SHEET_BACKGROUND = (24, 25, 28, 255)
SHEET_BAND_SEPARATOR = (48, 50, 56, 255)
#: The largest contact sheet drawn (pixels of all panels together: 256 MiB of RGBA); beyond it the panels shrink.
SHEET_MAX_PIXELS = 64_000_000


def pose_label(rig, values: Mapping[str, float] | None, mode: str, *, animation: int | None = None,
               time: float = 0.0, joints: Mapping | None = None) -> str:
    """``"PSD  elbow=90 twist=0"``: the mode and the axis values, as a rigger reads them; with an animation its name
    and time, and the axis values read back from it (``Rig.node_pose``)."""
    text = caption(mode, rig.solver if rig.pose_space is not None else None)
    if animation is not None:
        name = rig.scene.animations[animation].name or f"animation {animation}"
        text += f"  {name} t={time:.3g}s"
    if rig.pose_space is not None and (values is not None or animation is not None):
        full = rig.node_pose(values, animation=animation, time=time)[1] if animation is not None else \
            rig.pose_space.complete(values)
        text += "  " + " ".join(f"{k}={v:.3g}" for k, v in full.items())
    for name, angles in (joints or {}).items():
        text += f"  {name}=({','.join(f'{a:.3g}' for a in angles)})"
    return text


def _request_label(rig, request: Mapping) -> str:
    return pose_label(rig, request.get("pose"), request["mode"], animation=request.get("animation"),
                      time=request.get("time", 0.0), joints=request.get("joints"))


class _Job:
    """One context and one renderer per mode, re-posed per panel."""

    def __init__(self, rig, style: DrawStyle):
        self.rig = rig
        self.style = style
        self.ctx = create_headless_context()
        self.renderers: dict[str, MeshRenderer] = {}

    def renderer(self, mode: str) -> MeshRenderer:
        if mode not in self.renderers:
            self.renderers[mode] = MeshRenderer(self.ctx, self.rig.static_inputs(mode))
        return self.renderers[mode]

    def panel(self, request: Mapping, camera: Camera, size: tuple[int, int]) -> np.ndarray:
        r = self.renderer(request["mode"])
        r.update(self.rig.frame_inputs(request.get("pose"), mode=request["mode"], weights=request.get("weights"),
                                       animation=request.get("animation"), time=request.get("time", 0.0),
                                       joints=request.get("joints")))
        return render_with(self.ctx, lambda vp: r.draw(camera, vp, style=self.style), size)

    def close(self) -> None:
        for r in self.renderers.values():
            r.release()
        self.ctx.release()


@contextlib.contextmanager
def _job(rig, style: DrawStyle) -> Iterator[_Job]:
    job = _Job(rig, style)
    try:
        yield job
    finally:
        job.close()


#: An animated request is framed over this many times spread across its clip (plus its own), so the frames of a
#: clip, and renders of it made one at a time, share one camera.
CLIP_FRAMING_SAMPLES = 16


def clip_times(rig, animation: int, fps: float) -> list[float]:
    """The frame times of animation ``animation`` at ``fps``: 0, 1/fps, ... up to its duration (at least one)."""
    duration = float(rig.scene.animations[animation].duration)
    count = int(np.floor(duration * fps + 1e-9)) + 1
    return [k / fps for k in range(max(1, count))]


def _framing_requests(rig, requests) -> list[dict]:
    """The requests a camera is fitted to: each one, and for an animated one its clip sampled end to end."""
    out = []
    for r in requests:
        out.append(r)
        if r.get("animation") is not None:
            duration = float(rig.scene.animations[r["animation"]].duration)
            out += [dict(r, time=float(t)) for t in np.linspace(0.0, duration, CLIP_FRAMING_SAMPLES)]
    return out


def _deformed_points(rig, requests, warn: Callable[[str], None] | None = None, *, check=None) -> np.ndarray:
    """CPU-deformed vertices of every panel (subsampled), for one framing of every panel: panels stay comparable.

    The results of ``check`` (default: every request) are checked first (``Rig.check_result``: an error when not
    finite, warnings to ``warn``), so a picture is never drawn from garbage, and the solve's warnings are passed on
    once."""
    check = requests if check is None else check
    clouds = []
    for r in requests:
        keywords = dict(pose=r.get("pose"), mode=r["mode"], weights=r.get("weights"), animation=r.get("animation"),
                        time=r.get("time", 0.0), joints=r.get("joints"))
        points = rig.deform(**keywords)
        if any(r is c for c in check):
            problems = rig.check_result(points, **keywords)
            if warn is not None:
                mode_rig, kind = rig.for_mode(r["mode"])
                for text in (mode_rig.solved.warnings if kind == "psd" else []):
                    warn(f"solve: {text}")
                for text in problems:
                    warn(text)
        clouds.append(framing_sample(points))
    return np.concatenate(clouds)


def parse_target(text: str | None) -> np.ndarray | None:
    """``--target X,Y,Z`` (scene units), or None."""
    values = parse_triple(text, "--target")
    return None if values is None else np.array(values, dtype=np.float64)


def fit_view(camera_arg: str | None, points: np.ndarray, aspect: float, target: np.ndarray | None = None) -> Camera:
    """``--camera AZ,EL,DIST`` around ``target`` (default: the centre of the points' bounding box); without
    ``--camera``, a tight framing of the points from the default angles, looking at ``target`` when given."""
    if camera_arg:
        lo, hi = bounding_box(points)
        cam = parse_camera(camera_arg, lo, hi)
        if target is not None:
            cam.target = np.asarray(target, dtype=np.float64)
        return cam
    return frame_points(points, aspect=aspect, target=target)


def _legend_scale(job: _Job, mode: str) -> float:
    """The heat-map scale in world units: the renderer's (rest-space, mesh units) times the rig's world scale."""
    return (job.style.heatmap_scale or job.renderer(mode).auto_heatmap_scale()) * job.rig.world_scale()


def _panel_image(job: _Job, rig, request: Mapping, view: Camera, size: tuple[int, int], label: bool) -> np.ndarray:
    image = job.panel(request, view, size)
    if job.style.heatmap and request["mode"] != "ssd":
        image = overlay_legend(image, _legend_scale(job, request["mode"]), unit=" m")
    return overlay_label(image, _request_label(rig, request)) if label else image


def _frame_image(job: _Job, rig, requests, view: Camera, size: tuple[int, int], label: bool) -> np.ndarray:
    """One frame of exactly ``size``: one panel, or two of half the width each (the left one W // 2) edge to edge."""
    if len(requests) == 1:
        return _panel_image(job, rig, requests[0], view, size, label)
    left = size[0] // 2
    return join_panels([_panel_image(job, rig, requests[0], view, (left, size[1]), label),
                        _panel_image(job, rig, requests[1], view, (size[0] - left, size[1]), label)])


def frame_requests(rig, request: Mapping, compare: str | None) -> list[dict]:
    """The panels of one ``psd render`` frame: ``request``, with ``compare``'s mode on its left when given."""
    requests = [dict(request)]
    if compare:
        other = dict(request, mode=rig.check_mode(compare))
        if compare == "blend" and other.get("weights") is None and rig.pose_space is not None:
            other["weights"] = None  # the file's own morph weights: plain shape interpolation as authored
        requests = [other, dict(request)]
    return requests


def render_command(rig, request: Mapping, *, out, size: tuple[int, int] | None = None, compare: str | None = None,
                   camera: str | None = None, style: DrawStyle | None = None,
                   warn: Callable[[str], None] | None = None, label: bool = False, target=None,
                   fps: float | None = None) -> str:
    """``psd render``: one frame of ``request`` (``Rig.frame_inputs`` keywords plus ``mode``), or a ``compare``
    pair with that mode on the left, written to ``out``; with ``fps`` (an animated request) every frame of the clip,
    as numbered files (``out`` holds ``%04d``) or one animated GIF / APNG. Returns what was written, for the user.

    Parameters
    ----------
    size : (width, height) of the written image, :data:`FRAME_SIZE` when None; a compare pair splits the width
    camera : ``"AZIMUTH,ELEVATION,DISTANCE"`` or None (a tight framing of every panel's vertices, over the whole
        clip for an animated request)
    label : draw each panel's caption (mode and pose) inside it
    target : (3,) point the camera looks at (``--target``), or None
    warn : callable(str), optional: where the solve's and the result check's warnings go
    """
    style = style or DrawStyle()
    size = size or FRAME_SIZE
    sequence = fps is not None
    if sequence:
        if request.get("animation") is None:
            raise PsdError("--fps needs --animation NAME|INDEX (a clip to render frame by frame)")
        if not (np.isfinite(fps) and 0 < fps <= 1000):
            raise PsdError(f"--fps {fps:g}: expected a rate in (0, 1000] frames per second")
        times = clip_times(rig, request["animation"], fps)
        check_sequence_output(out, len(times))
        frames = [frame_requests(rig, dict(request, time=t), compare) for t in times]
    else:
        frames = [frame_requests(rig, request, compare)]
    panel_aspect = (size[0] // 2 if len(frames[0]) == 2 else size[0]) / size[1]
    checked = frames[0] if not sequence else [r for f in frames for r in f]
    framing = _framing_requests(rig, frames[0]) + ([r for f in frames[1:] for r in f] if sequence else [])
    view = fit_view(camera, _deformed_points(rig, framing, warn, check=checked), panel_aspect, target)
    with _job(rig, style) as job:
        images = [_frame_image(job, rig, f, view, size, label) for f in frames]
    if not sequence:
        save_image(out, images[0])
        return f"wrote {out}: {size[0]}x{size[1]}"
    return write_sequence(out, images, fps)


def check_sequence_output(out, count: int) -> None:
    """A clip goes to numbered files (``%04d`` in the name) or one animated ``.gif`` / ``.apng``."""
    name = str(out)
    if is_animation_file(name):
        return
    if sequence_pattern(name) is None:
        raise PsdError(f"--out {name!r}: a clip of {count} frames needs a numbered name such as frames/walk_%04d.png, "
                       "or an animated .gif or .apng")


def write_sequence(out, images: list[np.ndarray], fps: float) -> str:
    name = str(out)
    if is_animation_file(name):
        save_animation(name, images, fps)
        return f"wrote {name}: {len(images)} frames at {fps:g} fps, {images[0].shape[1]}x{images[0].shape[0]}"
    paths = [sequence_path(name, k) for k in range(len(images))]
    for path, image in zip(paths, images):
        save_image(path, image)
    return f"wrote {len(images)} frames {paths[0]} .. {paths[-1]}: {images[0].shape[1]}x{images[0].shape[0]}"


def render_sheet_command(rig, *, out, cell: tuple[int, int] | None = None, camera: str | None = None,
                         style: DrawStyle | None = None, warn: Callable[[str], None] | None = None,
                         target=None) -> str:
    """``psd render --sheet``: the contact sheet, each panel ``cell`` (:data:`SHEET_CELL` when None), each labelled
    inside its panel."""
    image = render_sheet(rig, cell=cell or SHEET_CELL, style=style, camera_arg=camera, warn=warn, target=target)
    save_image(out, image)
    return f"wrote {out}: contact sheet {image.shape[1]}x{image.shape[0]}"


def sheet_poses(rig) -> list[tuple[dict[str, float], int | None, tuple[int | None, int] | None]]:
    """Columns of a contact sheet: the default pose, then each example preceded by the midpoint between it and the
    column before (midpoints that coincide with a pose already shown are skipped).

    Returns ``(pose, example index or None, (a, b) for a midpoint or None)`` per column; ``a`` is None for the default.
    """
    ps = rig.pose_space
    columns: list = [(ps.default_pose(), None, None)]
    seen = [ps.normalise({})]
    previous: int | None = None
    for k, e in enumerate(ps.examples):
        a = ps.normalise(ps.examples[previous].pose) if previous is not None else seen[0]
        b = ps.normalise(e.pose)
        mid = (a + b) / 2
        if all(np.linalg.norm(mid - s) > 1e-9 for s in seen):
            columns.append((ps.denormalise(mid), None, (previous, k)))
            seen.append(mid)
        if all(np.linalg.norm(b - s) > 1e-9 for s in seen):
            columns.append((ps.complete(e.pose), k, None))
            seen.append(b)
        previous = k
    return columns


def check_sheet_size(columns: int, cell: tuple[int, int]) -> None:
    """Refuse a contact sheet over :data:`SHEET_MAX_PIXELS` before anything is drawn, with the cell that fits."""
    panels = 2 * columns
    pixels = panels * cell[0] * cell[1]
    if pixels > SHEET_MAX_PIXELS:
        side = int((SHEET_MAX_PIXELS / panels) ** 0.5)
        raise PsdError(f"a contact sheet of {panels} panels at {cell[0]}x{cell[1]} is {pixels / 1e6:.0f} Mpx, over "
                       f"the limit of {SHEET_MAX_PIXELS / 1e6:.0f} Mpx: expected --size of at most {side}x{side} "
                       "for this rig")


def render_sheet(rig, *, cell: tuple[int, int] = SHEET_CELL, style: DrawStyle | None = None,
                 camera_arg: str | None = None, warn: Callable[[str], None] | None = None,
                 target=None) -> np.ndarray:
    """Contact sheet: top row SSD (skinned rigs) or the keys blended directly (unskinned, e.g. a face), bottom row
    PSD, at each example and midway between consecutive examples; every panel labelled with its pose."""
    style = style or DrawStyle()
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("--sheet needs a rig with examples (extras.psd); this file has none", file=rig.source,
                       pointer="/extras/psd/examples")
    columns = sheet_poses(rig)
    check_sheet_size(len(columns), cell)
    n_targets = len(rig.geometry.targets)
    top, bottom = [], []
    for pose, k, pair in columns:
        if rig.is_skinned:
            top.append({"pose": pose, "mode": "ssd"})
        else:
            # The keys blended directly: one-hot at an example, 50/50 between two (the default key is the rest shape).
            w = np.zeros(n_targets)
            for idx in ([k] if k is not None else list(pair or ())):
                if idx is not None:
                    w[rig.pose_space.examples[idx].target] += 1.0 if k is not None else 0.5
            top.append({"pose": pose, "mode": "blend", "weights": w})
        bottom.append({"pose": pose, "mode": "psd"})
    camera = fit_view(camera_arg, _deformed_points(rig, top + bottom, warn), cell[0] / cell[1], target)
    with _job(rig, style) as job:
        top_images = [job.panel(r, camera, cell) for r in top]
        bottom_images = [job.panel(r, camera, cell) for r in bottom]
    top_row = "SSD" if rig.is_skinned else "keys"
    top_labels, bottom_labels = [], []
    for pose, k, pair in columns:
        name = rig.pose_space.examples[k].name if k is not None else ("between" if pair else "default")
        values = " ".join(f"{a}={v:.3g}" for a, v in pose.items())
        top_labels.append(f"{top_row} {name}: {values}")
        bottom_labels.append(f"PSD {name}: {values}")
    return _banded_sheet(top_images, top_labels, bottom_images, bottom_labels)


def _banded_sheet(top, top_labels, bottom, bottom_labels, *, max_columns: int = SHEET_MAX_COLUMNS) -> np.ndarray:
    """Pairs of rows (top above bottom, same pose in a column) wrapped into bands of at most ``max_columns``."""
    n = len(top)
    columns = min(max_columns, n)
    blank = np.zeros_like(top[0])
    blank[:] = SHEET_BACKGROUND
    bands = []
    for first in range(0, n, columns):
        span = slice(first, first + columns)
        pad = columns - len(top[span])
        images = [*top[span], *[blank] * pad, *bottom[span], *[blank] * pad]
        labels = [*top_labels[span], *[""] * pad, *bottom_labels[span], *[""] * pad]
        bands.append(contact_sheet(images, labels, columns=columns, background=SHEET_BACKGROUND))
    height = sum(b.shape[0] for b in bands) + SHEET_BAND_GAP * (len(bands) - 1)
    sheet = np.empty((height, bands[0].shape[1], 4), np.uint8)
    sheet[:] = SHEET_BAND_SEPARATOR
    y = 0
    for band in bands:
        sheet[y:y + band.shape[0]] = band
        y += band.shape[0] + SHEET_BAND_GAP
    return sheet


def render_sheet_file(rig, out_path) -> None:
    """The no-display fallback of ``psd view``: write the rig's contact sheet as a PNG."""
    save_image(out_path, render_sheet(rig))
