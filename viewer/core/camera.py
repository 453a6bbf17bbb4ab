"""An orbit camera: pure numpy camera math, no GL.

Conventions (CONVENTIONS.md): right-handed, +Y up, column vectors, the camera looks down its own −Z. Angles are
degrees at this boundary (the UI and the CLI speak degrees). At azimuth 0 and elevation 0 the eye sits on the
+Z side of the target looking towards −Z; positive azimuth swings the eye towards +X, positive elevation lifts
it towards +Y.

Matrices are ``(4, 4) float64`` for column vectors (``clip = P @ V @ [x, y, z, 1]``); transpose them for pyrr
(row vectors). The projection is OpenGL's (clip z in [−w, w]).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

ELEVATION_LIMIT_DEG = 89.0  # orbit stops short of the poles, where "up" would flip
NEAR_FRACTION = 0.01  # near plane = distance * NEAR_FRACTION
FAR_FACTOR = 100.0  # far plane = distance * FAR_FACTOR (depth ratio 1e4: ample for a 24-bit depth buffer)
FRAMING_MARGIN = 1.15  # framing leaves this much room around the bounding sphere
# Tight framings (fit the projected points, not the bounding sphere):
FRAMING_FILL = 0.86  # fit_camera (the viewer): the mesh reaches 86 % of the viewport's half-extent
FRAMING_AZIMUTH_DEG = 30.0  # the viewer's three-quarter view: the arm's bend and the face's profile both read
FRAMING_ELEVATION_DEG = 15.0
FRAMING_CENTRING_STEPS = 3  # target shifts towards the projected centre (converges in 2-3 steps)
TIGHT_FRAMING_MARGIN = 1.08  # frame_points (psd render): the mesh fills the frame up to this margin
RENDER_AZIMUTH_DEG = 20.0  # psd render's three-quarter view: depth shows without hiding the bend plane
RENDER_ELEVATION_DEG = 12.0
FRAMING_SAMPLE = 20000  # vertices per pose used to choose a framing (framing_sample)


def fit_distance(x: np.ndarray, y: np.ndarray, z: np.ndarray, tan_x: float, tan_y: float) -> float:
    """Smallest eye-to-target distance at which every point lies inside the view cone (the framing core).

    The camera looks along −back from ``target + distance * back``; a point at camera-frame offsets ``(x, y, z)``
    from the target (along right, up, back) is inside the frame when ``|x| <= tan_x * (distance − z)`` and
    ``|y| <= tan_y * (distance − z)``. Used by :func:`fit_camera` (the viewer) and :func:`frame_points` (``psd render``).

    Parameters
    ----------
    x, y, z : (n,) float64
        Offsets from the target along the camera's right, up and back axes (n >= 1).
    tan_x, tan_y : float
        Tangents of the horizontal and vertical half-angles the points may reach (> 0).

    Returns
    -------
    float
        May be at most ``max(z)``; callers keep the eye in front of the points themselves.
    """
    return float(max(np.max(z + np.abs(x) / tan_x), np.max(z + np.abs(y) / tan_y)))


@dataclasses.dataclass
class Camera:
    """Orbit camera around ``target``.

    Parameters
    ----------
    azimuth_deg, elevation_deg : float
        Eye direction from the target, degrees.
    distance : float
        Eye to target, scene units (> 0).
    target : (3,) float
    fov_deg : float
        Vertical field of view, degrees.
    """

    azimuth_deg: float
    elevation_deg: float
    distance: float
    target: np.ndarray
    fov_deg: float = 35.0

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3)

    # ---- frame -------------------------------------------------------------------------------------------------
    def direction(self) -> np.ndarray:
        """Unit vector from the target to the eye, ``(3,) float64``."""
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])

    def eye(self) -> np.ndarray:
        """Eye position, ``(3,) float64``."""
        return self.target + self.distance * self.direction()

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera axes in world space: ``right``, ``up``, ``back`` (unit, right-handed; the camera looks along −back)."""
        back = self.direction()
        right = np.cross([0.0, 1.0, 0.0], back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        return right, up, back

    def near_far(self) -> tuple[float, float]:
        return self.distance * NEAR_FRACTION, self.distance * FAR_FACTOR

    # ---- matrices ----------------------------------------------------------------------------------------------
    def view_matrix(self) -> np.ndarray:
        """World → camera, ``(4, 4) float64`` (a look-at with +Y up)."""
        right, up, back = self.basis()
        eye = self.eye()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = right, up, back
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """Camera → clip, OpenGL perspective, ``(4, 4) float64``.

        Parameters
        ----------
        aspect : float
            Viewport width / height.
        """
        near, far = self.near_far()
        f = 1.0 / math.tan(math.radians(self.fov_deg) / 2.0)
        m = np.zeros((4, 4))
        m[0, 0] = f / aspect
        m[1, 1] = f
        m[2, 2] = (far + near) / (near - far)
        m[2, 3] = 2.0 * far * near / (near - far)
        m[3, 2] = -1.0
        return m

    def view_projection(self, aspect: float) -> np.ndarray:
        return self.projection_matrix(aspect) @ self.view_matrix()

    # ---- construction and interaction (mutate in place, return self) -------------------------------------------
    @classmethod
    def framing(cls, lo, hi, *, azimuth_deg: float = 30.0, elevation_deg: float = 15.0, fov_deg: float = 35.0,
                aspect: float = 1.0) -> Camera:
        """A camera that sees the box ``[lo, hi]`` whole, looking at its centre.

        Parameters
        ----------
        lo, hi : (3,) float
            Bounding box corners.
        aspect : float
            Viewport width / height; a narrow viewport (< 1) moves the eye back so the box fits horizontally.
        """
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
        half = math.radians(fov_deg) / 2.0
        half = min(half, math.atan(math.tan(half) * min(aspect, 1.0)))
        distance = FRAMING_MARGIN * radius / math.sin(half)
        return cls(azimuth_deg, elevation_deg, distance, 0.5 * (lo + hi), fov_deg)

    def orbit(self, d_azimuth_deg: float, d_elevation_deg: float) -> Camera:
        """Turn around the target; elevation is clamped to ±:data:`ELEVATION_LIMIT_DEG`."""
        self.azimuth_deg = (self.azimuth_deg + d_azimuth_deg + 180.0) % 360.0 - 180.0
        self.elevation_deg = float(np.clip(self.elevation_deg + d_elevation_deg, -ELEVATION_LIMIT_DEG, ELEVATION_LIMIT_DEG))
        return self

    def pan(self, dx: float, dy: float) -> Camera:
        """Move the target in the view plane by ``dx``, ``dy`` times the distance (screen right and up)."""
        right, up, _ = self.basis()
        self.target = self.target + self.distance * (dx * right + dy * up)
        return self

    def zoom(self, factor: float) -> Camera:
        """Divide the distance by ``factor`` (> 1 moves closer)."""
        if not factor > 0:
            raise ValueError(f"zoom factor must be > 0, got {factor}")
        self.distance = self.distance / factor
        return self


def framing_sample(points: np.ndarray, count: int = FRAMING_SAMPLE) -> np.ndarray:
    """At most about ``count`` of ``points`` to choose a framing from: a regular subsample plus the six points
    extreme along the axes (the bounding box stays exact, so a fingertip is not cut off). Framing a 1M-vertex
    mesh at 129 poses from every vertex took 92 s and 15 GB; from this, well under a second."""
    pts = np.asarray(points).reshape(-1, 3)
    if len(pts) <= count:
        return pts
    finite = np.all(np.isfinite(pts), axis=1)
    extremes = []
    if finite.any():
        kept = pts[finite]
        extremes = [kept[np.argmin(kept, axis=0)], kept[np.argmax(kept, axis=0)]]
    return np.concatenate([pts[::max(1, len(pts) // count)], *extremes])


def fit_camera(points: np.ndarray, *, aspect: float, azimuth_deg: float = FRAMING_AZIMUTH_DEG,
               elevation_deg: float = FRAMING_ELEVATION_DEG, fov_deg: float = 35.0,
               fill: float = FRAMING_FILL) -> Camera:
    """An orbit camera from a fixed direction whose view is filled by ``points``.

    The target is moved in the view plane until the points' projection is centred, then the distance is the
    smallest at which every point lies inside ``fill`` of the half-extent of the viewport (both directions), so
    the mesh spans ``fill`` of the viewport's width or height, whichever binds. (``Camera.framing`` fits the box's
    bounding sphere instead, which leaves a long thin mesh such as the arm small.)

    Parameters
    ----------
    points : (n, 3) float
        World-space positions to frame (n >= 1).
    aspect : float
        Viewport width / height.
    fill : float
        Fraction of the viewport's half-width / half-height the farthest point may reach, in (0, 1].
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cam = Camera(azimuth_deg, elevation_deg, 1.0, 0.5 * (lo + hi), fov_deg)
    right, up, back = cam.basis()
    tan_y = math.tan(math.radians(fov_deg) / 2.0) * fill
    tan_x = tan_y * max(float(aspect), 1e-3)
    size = max(float(np.linalg.norm(hi - lo)), 1e-6)

    def distance(target):
        rel = pts - target
        x, y, z = rel @ right, rel @ up, rel @ back
        return max(fit_distance(x, y, z, tan_x, tan_y), float(np.max(z)) + 1e-3 * size), x, y, z

    target = cam.target
    for _ in range(FRAMING_CENTRING_STEPS):  # centre the projection: shift by the midpoint of the image extent
        d, x, y, z = distance(target)
        u, v = x / (d - z), y / (d - z)
        target = target + d * (0.5 * (u.max() + u.min()) * right + 0.5 * (v.max() + v.min()) * up)
    cam.target = target
    cam.distance = distance(target)[0]
    return cam


def frame_points(points: np.ndarray, *, azimuth_deg: float = RENDER_AZIMUTH_DEG, elevation_deg: float = RENDER_ELEVATION_DEG,
                 aspect: float = 1.0, margin: float = TIGHT_FRAMING_MARGIN, target: np.ndarray | None = None) -> Camera:
    """A camera at the given angles that frames ``points`` tightly in a viewport of ``aspect`` (width / height).

    The target is the centre of the points' extent in the view plane (and in depth); the distance is the smallest
    at which every point projects inside the frame shrunk by ``margin``. Tighter than ``Camera.framing``, which fits
    the bounding sphere, so a tall head in a square panel fills it.

    Parameters
    ----------
    points : (P, 3) float
    target : (3,) float, optional: look at this point instead (``psd render --target``, a close-up of a joint);
        the distance still fits every point
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(points):
        return Camera(azimuth_deg, elevation_deg, 1.0, np.zeros(3) if target is None else np.asarray(target, float))
    probe = Camera(azimuth_deg, elevation_deg, 1.0, np.zeros(3))
    basis = np.stack(probe.basis())  # rows: right, up, back
    local = points @ basis.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre = 0.5 * (lo + hi) if target is None else basis @ np.asarray(target, dtype=np.float64)
    rel = local - centre
    tan_y = math.tan(math.radians(probe.fov_deg) / 2.0)
    tan_x = tan_y * max(aspect, 1e-6)
    extent = float(np.max(hi - lo)) or 1.0
    distance = fit_distance(margin * rel[:, 0], margin * rel[:, 1], rel[:, 2], tan_x, tan_y)
    distance = max(distance, float(rel[:, 2].max()) + 0.05 * extent, 1e-6)
    return Camera(azimuth_deg, elevation_deg, distance, centre @ basis, probe.fov_deg)
