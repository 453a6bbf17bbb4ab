"""The "sculptor": the ideal deformed arm for any (elbow, twist), independent of skinning.

This is the oracle the bundled arm rig is built from and measured against. It shares **no code** with the
skinning path (``viewer.core.deform``) nor with the arm's skin weights: it is pure geometry on the rest shape,
written from its own constants below. ``tools/make_arm.py`` turns its output at a few example poses into
pose-space correctives; ``tests/test_arm_accuracy.py`` measures SSD and PSD against it at held-out poses.

The rest arm is a tube of radius ``r`` along +X, shoulder at x = 0, elbow at ``ELBOW_X``, wrist at ``WRIST_X``.

Bend (elbow angle θ, about +Z, the forearm swings toward +Y)
    The material between ``ELBOW_X ± BEND_MATERIAL_HALF`` is the bend zone. Its centreline is mapped, by arc
    length, onto a path made of the upper arm's axis, a circular fillet of radius ``R = FILLET_HALF / tan(θ/2)``
    tangent to the upper-arm axis and to the forearm bone's axis at ``FILLET_HALF`` from the elbow, and the
    forearm bone's axis. The path ends where the skeleton's forearm begins, so beyond the zone the forearm is
    exactly the elbow joint's rigid rotation about (ELBOW_X, 0, 0): the hand stays on the wrist joint.
    The fillet is shorter than the material it carries, so the centreline is compressed smoothly
    (stretch ``λ(t) = 1 − k · 6u(1 − u)``, ``λ = 1`` at both ends of the zone, mean = path length / zone length).
    Cross-sections stay perpendicular to the path and are scaled radially by ``1/√λ``, so each slab keeps its
    volume: the inner side compresses, the outer side stretches, the section bulges where the centreline
    shortens (a muscle bulge). The signed volume of the closed mesh is preserved exactly in the continuum
    (``∫ λ · λ⁻¹ · (1 − κ y) dA = A`` because the section is centred on the path), up to mesh discretisation.

Twist (wrist angle φ, about +X)
    Cross-sections of the forearm rotate rigidly about the forearm axis by ``φ · s(x)``, ``s`` a smoothstep
    from 0 at ``TWIST_START_X`` to 1 at ``WRIST_X``: radii are kept (no candy wrap). The twisted forearm is then
    carried by the bend (the twist zone lies beyond the bend zone).

Angles here are **degrees** at the public boundary (like the rig file), radians inside.
"""

from __future__ import annotations

import numpy as np

ELBOW_X = 0.3  # m, elbow joint on the tube axis
WRIST_X = 0.6  # m, wrist joint (end of the tube)
BEND_MATERIAL_HALF = 0.1  # m, half length of the material that the bend reshapes
FILLET_HALF = 0.06  # m, distance from the elbow to the fillet's tangent points
TWIST_START_X = 0.4  # m, where the forearm starts to twist
# Below this bend angle (radians) the fillet radius exceeds ~1e8 FILLET_HALF: treat the arm as straight.
STRAIGHT_ANGLE = 1e-9


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def twist_profile(x: np.ndarray) -> np.ndarray:
    """Fraction of the wrist twist a cross-section at rest coordinate ``x`` receives.

    Parameters
    ----------
    x : (V,) float

    Returns
    -------
    (V,) float64 in [0, 1]
    """
    return _smoothstep((np.asarray(x, dtype=np.float64) - TWIST_START_X) / (WRIST_X - TWIST_START_X))


def _rotate_z(points: np.ndarray, angle: float, centre_x: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    dx = points[:, 0] - centre_x
    out[:, 0] = centre_x + c * dx - s * points[:, 1]
    out[:, 1] = s * dx + c * points[:, 1]
    return out


def _twist(points: np.ndarray, twist: float) -> np.ndarray:
    angle = twist * twist_profile(points[:, 0])
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 1] = c * points[:, 1] - s * points[:, 2]
    out[:, 2] = s * points[:, 1] + c * points[:, 2]
    return out


def _bend(points: np.ndarray, theta: float) -> np.ndarray:
    x0 = ELBOW_X - BEND_MATERIAL_HALF
    x1 = ELBOW_X + BEND_MATERIAL_HALF
    out = points.copy()
    if abs(theta) < STRAIGHT_ANGLE:
        return out
    beyond = points[:, 0] >= x1
    out[beyond] = _rotate_z(points[beyond], theta, ELBOW_X)
    zone = (points[:, 0] > x0) & ~beyond
    if not zone.any():
        return out
    p = points[zone]
    a, m = FILLET_HALF, BEND_MATERIAL_HALF
    radius = a / np.tan(0.5 * theta)  # signed: negative for a bend toward −Y
    fillet_len = abs(radius * theta)
    straight = m - a  # length of each straight piece of the path inside the zone
    path_len = 2.0 * straight + fillet_len
    k = 1.0 - path_len / (2.0 * m)  # mean compression of the centreline
    t = p[:, 0] - x0  # material arc length from the zone start
    u = t / (2.0 * m)
    stretch = 1.0 - k * 6.0 * u * (1.0 - u)  # dσ/dt, integrates to path_len over the zone
    sigma = t - k * 2.0 * m * (3.0 * u * u - 2.0 * u ** 3)  # deformed arc length
    scale = 1.0 / np.sqrt(stretch)

    cx = np.empty_like(sigma)
    cy = np.empty_like(sigma)
    psi = np.empty_like(sigma)  # tangent angle of the path
    first = sigma <= straight
    cx[first] = x0 + sigma[first]
    cy[first] = 0.0
    psi[first] = 0.0
    arc = (~first) & (sigma <= straight + fillet_len)
    ang = np.sign(theta) * (sigma[arc] - straight) / abs(radius)
    cx[arc] = x0 + straight + radius * np.sin(ang)
    cy[arc] = 2.0 * radius * np.sin(0.5 * ang) ** 2
    psi[arc] = ang
    last = ~(first | arc)
    along = sigma[last] - straight - fillet_len  # distance past the fillet's far tangent point
    ct, st = np.cos(theta), np.sin(theta)
    cx[last] = ELBOW_X + (a + along) * ct
    cy[last] = (a + along) * st
    psi[last] = theta

    y = p[:, 1] * scale
    z = p[:, 2] * scale
    q = np.empty_like(p)
    q[:, 0] = cx - np.sin(psi) * y
    q[:, 1] = cy + np.cos(psi) * y
    q[:, 2] = z
    out[zone] = q
    return out


def sculpt(rest: np.ndarray, elbow: float, twist: float) -> np.ndarray:
    """The ideal arm at an elbow angle and a wrist twist.

    Parameters
    ----------
    rest : (V, 3) float
        Rest positions of the arm (tube along +X, axis y = z = 0), metres.
    elbow : float
        Elbow flexion in degrees, rotation about +Z (0 = straight).
    twist : float
        Wrist twist in degrees, rotation about +X.

    Returns
    -------
    (V, 3) float64 world positions (the shoulder is the world origin, as in the rig).
    """
    p = np.asarray(rest, dtype=np.float64)
    p = _twist(p, np.radians(twist))
    return _bend(p, np.radians(elbow))
