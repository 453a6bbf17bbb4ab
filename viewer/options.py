"""Values given on the command line (and typed in the viewer): sizes and cameras, parsed once, here.

Each parser raises :class:`~viewer.errors.PsdError` naming the option and what was expected.
"""

from __future__ import annotations

import numpy as np

from viewer.core.camera import Camera
from viewer.errors import PsdError

#: Image sizes (``psd render --size``): limits keep a typo from allocating gigabytes.
IMAGE_SIZE_RANGE = ((16, 16), (8192, 8192))


def parse_size(text: str, *, option: str = "--size", minimum: tuple[int, int] = IMAGE_SIZE_RANGE[0],
               maximum: tuple[int, int] = IMAGE_SIZE_RANGE[1], example: str = "960x720") -> tuple[int, int]:
    """``"960x720"`` → ``(960, 720)``, each side within ``minimum .. maximum``."""
    w, sep, h = str(text).strip().lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else None
    except ValueError:
        size = None
    if size is None:
        raise PsdError(f"{option} {text!r} is not WIDTHxHEIGHT, e.g. {example}")
    if not (minimum[0] <= size[0] <= maximum[0] and minimum[1] <= size[1] <= maximum[1]):
        raise PsdError(f"{option} {text!r}: expected WIDTHxHEIGHT between {minimum[0]}x{minimum[1]} and "
                       f"{maximum[0]}x{maximum[1]}, e.g. {example}")
    return size


def parse_camera(text: str, lo: np.ndarray, hi: np.ndarray) -> Camera:
    """``"AZIMUTH,ELEVATION,DISTANCE"`` (degrees, degrees, scene units) around the centre of ``lo..hi``."""
    try:
        az, el, dist = (float(x) for x in str(text).split(","))
    except ValueError:
        raise PsdError(f"--camera {text!r} is not AZIMUTH,ELEVATION,DISTANCE, e.g. 20,12,1.5") from None
    if not all(np.isfinite([az, el, dist])) or dist <= 0:
        raise PsdError(f"--camera {text!r}: expected finite angles and a distance > 0")
    return Camera(az, el, dist, (np.asarray(lo) + np.asarray(hi)) / 2)


def parse_triple(text: str | None, option: str) -> tuple[float, float, float] | None:
    """``"X,Y,Z"`` → three finite floats (``--target``, ``--rotation-axis``), or None for None."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise PsdError(f"{option} {text!r} is not X,Y,Z (three finite numbers)")
    return values  # type: ignore[return-value]


def parse_pose_items(items) -> dict[str, float]:
    """``["elbow=90", "twist=-45"]`` (repeated ``--pose AXIS=VALUE``) → ``{"elbow": 90.0, "twist": -45.0}``; an axis
    given twice is refused. Names and finiteness are checked against the pose space by ``PoseSpace.complete``."""
    pose: dict[str, float] = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        if not sep:
            raise PsdError(f"--pose {item!r} is not AXIS=VALUE")
        name = name.strip()
        try:
            number = float(value)
        except ValueError:
            raise PsdError(f"--pose {item!r}: {value!r} is not a number") from None
        if name in pose:
            raise PsdError(f"--pose {name} is given twice ({pose[name]:g} and {number:g}); expected each axis once")
        pose[name] = number
    return pose
