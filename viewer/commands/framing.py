"""Planning pictures, without GL: the panels of a frame, the frames of a clip, the columns of a contact sheet, and
one camera fitted to every panel's deformed vertices (so panels, and renders made one at a time, stay comparable).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from viewer.core.camera import Camera, frame_points, framing_sample
from viewer.core.geometry import bounding_box
from viewer.errors import PsdError

#: An animated request is framed over this many times spread across its clip (plus its own), so the frames of a
#: clip, and renders of it made one at a time, share one camera.
CLIP_FRAMING_SAMPLES = 16
#: The largest contact sheet drawn (pixels of all panels together: 256 MiB of RGBA); beyond it the panels shrink.
SHEET_MAX_PIXELS = 64_000_000


def clip_times(rig, animation: int, fps: float) -> list[float]:
    """The frame times of animation ``animation`` at ``fps``: 0, 1/fps, ... up to its duration (at least one)."""
    duration = float(rig.scene.animations[animation].duration)
    count = int(np.floor(duration * fps + 1e-9)) + 1
    return [k / fps for k in range(max(1, count))]


#: The most frames a clip command (``psd render --fps``, ``psd pose --fps``) makes unless ``--max-frames`` says
#: otherwise (7 minutes at 24 fps).
MAX_FRAMES = 10_000


def check_clip_length(rig, animation: int, fps: float, max_frames: int = MAX_FRAMES) -> int:
    """The number of frames of clip ``animation`` at ``fps`` (``clip_times``), refused before any is computed when
    ``fps`` is not a rate in (0, 1000] or the count is over ``max_frames`` (``--max-frames``)."""
    if not (np.isfinite(fps) and 0 < fps <= 1000):
        raise PsdError(f"--fps {fps:g}: expected a rate in (0, 1000] frames per second")
    if max_frames < 1:
        raise PsdError(f"--max-frames {max_frames}: expected a positive number of frames")
    clip = rig.scene.animations[animation]
    duration = float(clip.duration)
    frames = duration * fps + 1  # a float: a key at 1e30 s is 2.4e31 frames, never a list of them
    if not frames <= max_frames:
        raise PsdError(f"--fps {fps:g} over clip {clip.name!r} ({duration:.6g} s) is {frames:.4g} frames, more than "
                       f"the limit of {max_frames}: lower --fps, or raise the limit with --max-frames N")
    return len(clip_times(rig, animation, fps))


def frame_requests(rig, request: Mapping, compare: str | None) -> list[dict]:
    """The panels of one frame: ``request``, with ``compare``'s mode on its left when given."""
    requests = [dict(request)]
    if compare:
        other = dict(request, mode=rig.check_mode(compare))
        if compare == "blend" and other.get("weights") is None and rig.pose_space is not None:
            other["weights"] = None  # the file's own morph weights: plain shape interpolation as authored
        requests = [other, dict(request)]
    return requests


def framing_requests(rig, requests: Sequence[Mapping]) -> list[dict]:
    """The requests a camera is fitted to: each one (the same objects, so :func:`deformed_points` knows which it
    checks), and for an animated one its clip sampled end to end."""
    out = []
    for r in requests:
        out.append(r)
        if r.get("animation") is not None:
            duration = float(rig.scene.animations[r["animation"]].duration)
            out += [dict(r, time=float(t)) for t in np.linspace(0.0, duration, CLIP_FRAMING_SAMPLES)]
    return out


def deform_keywords(request: Mapping) -> dict:
    """``Rig.deform``'s keywords of a request."""
    return dict(pose=request.get("pose"), mode=request["mode"], weights=request.get("weights"),
                animation=request.get("animation"), time=request.get("time", 0.0), joints=request.get("joints"))


def deformed_points(rig, requests: Sequence[Mapping], warn=None, *, check: Sequence[Mapping] | None = None) -> np.ndarray:
    """CPU-deformed vertices of every request (subsampled), for one framing of every panel.

    The results of ``check`` (default: every request) are reported first (``Rig.result_warnings``: an error when
    not finite, warnings to ``warn``), so a picture is never drawn from garbage."""
    check = requests if check is None else check
    clouds = []
    for r in requests:
        keywords = deform_keywords(r)
        points = rig.deform(**keywords)
        if any(r is c for c in check):
            for text in rig.result_warnings(points, **keywords):
                if warn is not None:
                    warn(text)
        clouds.append(framing_sample(points))
    return np.concatenate(clouds)


def fit_view(orbit: tuple[float, float, float] | None, points: np.ndarray, aspect: float,
             target: np.ndarray | None = None) -> Camera:
    """The camera of a picture: ``orbit`` = (azimuth°, elevation°, distance) around ``target`` (default: the centre
    of the points' bounding box); without ``orbit``, a tight framing of the points from the default angles, looking
    at ``target`` when given."""
    if orbit is not None:
        if target is None:
            lo, hi = bounding_box(points)
            target = (np.asarray(lo) + np.asarray(hi)) / 2
        return Camera(*orbit, np.asarray(target, dtype=np.float64))
    return frame_points(points, aspect=aspect, target=target)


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


def check_sheet_size(columns: int, cell: tuple[int, int], *, option: str = "a panel size") -> None:
    """Refuse a contact sheet over :data:`SHEET_MAX_PIXELS` before anything is drawn, with the cell that fits
    (``option``: how the caller's user sets the panel size)."""
    panels = 2 * columns
    pixels = panels * cell[0] * cell[1]
    if pixels > SHEET_MAX_PIXELS:
        side = int((SHEET_MAX_PIXELS / panels) ** 0.5)
        raise PsdError(f"a contact sheet of {panels} panels at {cell[0]}x{cell[1]} is {pixels / 1e6:.0f} Mpx, over "
                       f"the limit of {SHEET_MAX_PIXELS / 1e6:.0f} Mpx: expected {option} of at most "
                       f"{side}x{side} for this rig")
