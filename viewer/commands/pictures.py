"""Pictures made of panels: a frame (one panel, or two side by side), its caption and heat-map legend, and the
contact sheet. Panels are drawn by a :class:`~viewer.gpu.session.RenderSession`; composing them is Pillow's
(``viewer.commands.compose``). ``psd render``, ``psd check``, the ``psd_snapshot`` fixture and ``psd view``'s
no-display fallback all draw through here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from viewer.commands.compose import contact_sheet, join_panels, overlay_label, overlay_legend
from viewer.commands.framing import check_sheet_size, deformed_points, fit_view, sheet_poses
from viewer.core.camera import Camera
from viewer.core.modes import caption
from viewer.errors import PsdError
from viewer.gpu.renderer import DrawStyle
from viewer.gpu.session import RenderSession

FRAME_SIZE = (960, 720)  # default size of a psd render frame (pixels)
SHEET_CELL = (300, 300)  # default panel size of a contact sheet (pixels)
SHEET_MAX_COLUMNS = 5  # a sheet wraps into bands of at most this many poses (each band: SSD/keys above PSD)
SHEET_BAND_GAP = 14  # pixels between bands, so a band's two rows read as one pair
SHEET_BACKGROUND = (24, 25, 28, 255)
SHEET_BAND_SEPARATOR = (48, 50, 56, 255)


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


def request_label(rig, request: Mapping) -> str:
    return pose_label(rig, request.get("pose"), request["mode"], animation=request.get("animation"),
                      time=request.get("time", 0.0), joints=request.get("joints"))


def panel_image(session: RenderSession, request: Mapping, view: Camera, size: tuple[int, int],
                label: bool) -> np.ndarray:
    """One panel, with the heat map's legend (world units) and, with ``label``, its caption inside it."""
    image = session.panel(request, view, size)
    if session.style.heatmap and request["mode"] != "ssd":
        image = overlay_legend(image, session.heatmap_scale(request["mode"]), unit=" m")
    return overlay_label(image, request_label(session.rig, request)) if label else image


def frame_image(session: RenderSession, requests: Sequence[Mapping], view: Camera, size: tuple[int, int],
                label: bool) -> np.ndarray:
    """One frame of exactly ``size``: one panel, or two of half the width each (the left one W // 2) edge to edge."""
    if len(requests) == 1:
        return panel_image(session, requests[0], view, size, label)
    left = size[0] // 2
    return join_panels([panel_image(session, requests[0], view, (left, size[1]), label),
                        panel_image(session, requests[1], view, (size[0] - left, size[1]), label)])


def render_sheet(rig, *, cell: tuple[int, int] = SHEET_CELL, style: DrawStyle | None = None,
                 orbit: tuple[float, float, float] | None = None, warn: Callable[[str], None] | None = None,
                 target=None) -> np.ndarray:
    """Contact sheet: top row SSD (skinned rigs) or the keys blended directly (unskinned, e.g. a face), bottom row
    PSD, at each example and midway between consecutive examples; every panel labelled with its pose."""
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("a contact sheet needs a rig with examples (extras.psd); this file has none", file=rig.source,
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
    camera = fit_view(orbit, deformed_points(rig, top + bottom, warn), cell[0] / cell[1], target)
    with RenderSession(rig, style) as session:
        top_images = [session.panel(r, camera, cell) for r in top]
        bottom_images = [session.panel(r, camera, cell) for r in bottom]
    top_row = "SSD" if rig.is_skinned else "keys"
    top_labels, bottom_labels = [], []
    for pose, k, pair in columns:
        name = rig.pose_space.examples[k].name if k is not None else ("between" if pair else "default")
        values = " ".join(f"{a}={v:.3g}" for a, v in pose.items())
        top_labels.append(f"{top_row} {name}: {values}")
        bottom_labels.append(f"PSD {name}: {values}")
    return banded_sheet(top_images, top_labels, bottom_images, bottom_labels)


def banded_sheet(top, top_labels, bottom, bottom_labels, *, max_columns: int = SHEET_MAX_COLUMNS) -> np.ndarray:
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
