"""``psd render``: single frames, side-by-side comparisons and contact sheets, headless.

Everything is solved on the CPU first (``Rig``); one headless context is made for the whole job; one
:class:`MeshRenderer` per mode is uploaded once and then only re-posed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping

import numpy as np

from viewer.compose import contact_sheet, heat_legend, label_image, side_by_side
from viewer.core.camera import Camera, frame_points, framing_sample
from viewer.core.geometry import bounding_box
from viewer.core.modes import caption
from viewer.errors import PsdError
from viewer.gpu.context import create_headless_context
from viewer.gpu.offscreen import render_with
from viewer.gpu.renderer import DrawStyle, MeshRenderer
from viewer.io.images import save_image
from viewer.options import parse_camera

FRAME_SIZE = (960, 720)  # default size of a psd render frame (pixels)
SHEET_CELL = (300, 300)  # default panel size of a contact sheet (pixels)
SHEET_MAX_COLUMNS = 5  # a sheet wraps into bands of at most this many poses (each band: SSD/keys above PSD)
SHEET_BAND_GAP = 14  # pixels between bands, so a band's two rows read as one pair
SHEET_BACKGROUND = (24, 25, 28, 255)
SHEET_BAND_SEPARATOR = (48, 50, 56, 255)
#: The largest contact sheet drawn (pixels of all panels together: 256 MiB of RGBA); beyond it the panels shrink.
SHEET_MAX_PIXELS = 64_000_000


def pose_label(rig, values: Mapping[str, float] | None, mode: str, *, animation: int | None = None,
               time: float = 0.0) -> str:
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
    return text


def _request_label(rig, request: Mapping) -> str:
    return pose_label(rig, request.get("pose"), request["mode"], animation=request.get("animation"),
                      time=request.get("time", 0.0))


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
                                       animation=request.get("animation"), time=request.get("time", 0.0)))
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


def _deformed_points(rig, requests, warn: Callable[[str], None] | None = None) -> np.ndarray:
    """CPU-deformed vertices of every panel (subsampled), for one framing of every panel: panels stay comparable.

    Each panel's result is checked first (``Rig.check_result``: an error when not finite, warnings to ``warn``), so
    a picture is never drawn from garbage, and the solve's warnings are passed on once."""
    clouds = []
    for r in requests:
        keywords = dict(pose=r.get("pose"), mode=r["mode"], weights=r.get("weights"), animation=r.get("animation"),
                        time=r.get("time", 0.0))
        points = rig.deform(**keywords)
        problems = rig.check_result(points, **keywords)
        if warn is not None:
            mode_rig, kind = rig.for_mode(r["mode"])
            for text in (mode_rig.solved.warnings if kind == "psd" else []):
                warn(f"solve: {text}")
            for text in problems:
                warn(text)
        clouds.append(framing_sample(points))
    return np.concatenate(clouds)


def _camera(camera_arg: str | None, points: np.ndarray, aspect: float) -> Camera:
    """``--camera`` around the centre of the points' bounding box, else a tight default framing."""
    if camera_arg:
        lo, hi = bounding_box(points)
        return parse_camera(camera_arg, lo, hi)
    return frame_points(points, aspect=aspect)


def _with_legend(image: np.ndarray, job: _Job, mode: str) -> np.ndarray:
    """Heat-map images carry their colour scale (metres of rest-space displacement)."""
    if not job.style.heatmap or mode == "ssd":
        return image
    scale = job.style.heatmap_scale or job.renderer(mode).auto_heatmap_scale()
    legend = heat_legend(min(image.shape[1], 320), 34, scale, unit=" m")
    out = np.empty((image.shape[0] + legend.shape[0], image.shape[1], 4), np.uint8)
    out[:] = (24, 25, 28, 255)
    out[: image.shape[0]] = image
    out[image.shape[0]:, : legend.shape[1]] = legend
    return out


def render_command(rig, request: Mapping, *, out, size: tuple[int, int] | None = None, compare: str | None = None,
                   camera: str | None = None, style: DrawStyle | None = None,
                   warn: Callable[[str], None] | None = None) -> str:
    """``psd render``: one frame of ``request`` (``Rig.frame_inputs`` keywords plus ``mode``), or a ``compare``
    pair with that mode on the left, written to ``out``. Returns what was written, for the user.

    Parameters
    ----------
    size : (width, height) of a frame, :data:`FRAME_SIZE` when None; a pair splits the width
    camera : ``"AZIMUTH,ELEVATION,DISTANCE"`` or None (a tight framing of every panel's vertices)
    warn : callable(str), optional: where the solve's and the result check's warnings go
    """
    style = style or DrawStyle()
    size = size or FRAME_SIZE
    requests = [dict(request)]
    if compare:
        other = dict(request, mode=rig.check_mode(compare))
        if compare == "blend" and other.get("weights") is None and rig.pose_space is not None:
            other["weights"] = None  # the file's own morph weights: plain shape interpolation as authored
        requests = [other, dict(request)]
    panel_size = size if len(requests) == 1 else (size[0] // 2, size[1])
    view = _camera(camera, _deformed_points(rig, requests, warn), panel_size[0] / panel_size[1])
    with _job(rig, style) as job:
        panels = [_with_legend(job.panel(r, view, panel_size), job, r["mode"]) for r in requests]
    if len(panels) == 1:
        image = label_image(panels[0], _request_label(rig, request))
    else:
        image = side_by_side(panels, [_request_label(rig, r) for r in requests])
    save_image(out, image)
    return f"wrote {out}: {image.shape[1]}x{image.shape[0]}"


def render_sheet_command(rig, *, out, cell: tuple[int, int] | None = None, camera: str | None = None,
                         style: DrawStyle | None = None, warn: Callable[[str], None] | None = None) -> str:
    """``psd render --sheet``: the contact sheet, each panel ``cell`` (:data:`SHEET_CELL` when None)."""
    image = render_sheet(rig, cell=cell or SHEET_CELL, style=style, camera_arg=camera, warn=warn)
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
                 camera_arg: str | None = None, warn: Callable[[str], None] | None = None) -> np.ndarray:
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
    camera = _camera(camera_arg, _deformed_points(rig, top + bottom, warn), cell[0] / cell[1])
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
