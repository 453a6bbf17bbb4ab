"""The "sculptor": the ideal deformed arm for any (elbow, twist), independent of skinning.

This is the oracle the bundled arm rig is built from and measured against. It shares **no code** with the
skinning path (``viewer.core.deform``) nor with the arm's skin weights: it is pure geometry on the rest shape,
written from its own constants below. ``tools/make_arm.py`` turns its output at a few example poses into
pose-space correctives; ``tests/test_arm_accuracy.py`` measures SSD and PSD against it at held-out poses.

The rest arm is a tube of radius ``r`` along +X, shoulder at x = 0, elbow at ``ELBOW_X``, wrist at ``WRIST_X``.

Bend (elbow angle θ, about +Z, the forearm swings toward +Y)
    A fixed elbow: each material cross-section x (after the twist) turns rigidly about the elbow joint's axis
    (through (ELBOW_X, 0, 0), along z) by ``φ(x) = θ · S((x − ELBOW_X + h) / 2h)``, ``S`` the C² smootherstep and
    ``h = bend_half_length(θ)`` growing with the angle. Before the zone the upper arm is untouched, beyond it the
    forearm is exactly the joint's rotation (the hand stays on the wrist joint); the joint itself stays inside the
    arm and the outer side wraps round it as a rounded elbow of the tube's radius. In the bend plane the map's area
    ratio is ``1 − φ'(x) · y``: the inner side (y > 0) shortens smoothly, the outer side stretches, and the
    section's volume is kept exactly (the ratio is linear in y and the section is centred on y = 0). ``h`` keeps
    ``φ' r`` ≤ 0.54, so the inner side never folds (no crease point, no pinch), and keeps the inner sides of
    upper arm and forearm apart up to 150° (they come within 3 mm: tissue against tissue).
    Bulge: across the bend plane the section widens where it is compressed and narrows where stretched,
    ``z' = z · (1 + BULGE · φ' y + BULGE · (φ' r)² / 4)``, a bounded, smooth profile (φ' is C¹ and vanishes at both
    ends of the zone); its second term cancels the volume the first one loses, so the volume of a disc section is
    still kept exactly in the continuum. The mesh (flat facets) changes volume by < 0.2 %.

Twist (wrist angle φ, about +X)
    Cross-sections of the forearm rotate rigidly about the forearm axis by ``φ · s(x)``, ``s`` a smoothstep
    from 0 at ``TWIST_START_X`` to 1 at ``WRIST_X``: radii are kept (no candy wrap). The twisted forearm is then
    carried by the bend (the twist acts first, in rest coordinates, so the two compose smoothly where the zones
    overlap in large bends).

Angles here are **degrees** at the public boundary (like the rig file), radians inside.
"""

from __future__ import annotations

import numpy as np

ELBOW_X = 0.3  # m, elbow joint on the tube axis
WRIST_X = 0.6  # m, wrist joint (end of the tube)
REST_RADIUS = 0.05  # m, the tube's radius (only the bulge's volume term uses it)
# Bend zone half length h(θ) = hypot(BEND_HALF_MIN, BEND_HALF_PER_RADIAN · θ): 0.085 m when nearly straight,
# 0.15 m at 90°, 0.226 m at 150°. At 150° the inner sides of upper arm and forearm would meet unless the zone
# reaches well past r·tan(75°) = 0.187 m from the joint (with this h they stay 2.7 mm apart); the inner side's
# in-plane length ratio bottoms out at 1 − 1.875 θ r / (2 h) (0.46 at 150°, 0.51 at 90°: never a fold).
BEND_HALF_MIN = 0.085  # m
BEND_HALF_PER_RADIAN = 0.080  # m per radian (1.6 tube radii)
# Bulge gain: the section's width across the bend plane scales by 1 + BULGE · (in-plane compression) + a
# second-order term that keeps the volume.
BULGE = 0.6
TWIST_START_X = 0.4  # m, where the forearm starts to twist
# Below this bend angle (radians) the arm is treated as straight (rotations by it are below float64 resolution).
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


def _twist(points: np.ndarray, twist: float) -> np.ndarray:
    angle = twist * twist_profile(points[:, 0])
    c, s = np.cos(angle), np.sin(angle)
    out = points.copy()
    out[:, 1] = c * points[:, 1] - s * points[:, 2]
    out[:, 2] = s * points[:, 1] + c * points[:, 2]
    return out


def bend_half_length(theta: float) -> float:
    """Half length (m) of the material the bend reshapes at a bend angle ``theta`` (radians).

    ``sqrt(BEND_HALF_MIN² + (BEND_HALF_PER_RADIAN · θ)²)``: about ``BEND_HALF_MIN`` for small bends, growing in
    proportion to the angle (times the radius, through ``BEND_HALF_PER_RADIAN``) for large ones, so that the inner
    side's compression stays bounded and the two halves of the arm do not meet.
    """
    return float(np.hypot(BEND_HALF_MIN, BEND_HALF_PER_RADIAN * abs(theta)))


def _smootherstep(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``S(t) = 6t⁵ − 15t⁴ + 10t³`` on [0, 1] (clamped) and its derivative ``30 t² (1 − t)²``."""
    t = np.clip(t, 0.0, 1.0)
    return t ** 3 * (t * (6.0 * t - 15.0) + 10.0), 30.0 * t * t * (1.0 - t) ** 2


def _bend(points: np.ndarray, theta: float) -> np.ndarray:
    out = points.copy()
    if abs(theta) < STRAIGHT_ANGLE:
        return out
    h = bend_half_length(theta)
    x = points[:, 0]
    zone = x > ELBOW_X - h  # the upper arm before the zone is untouched
    p = points[zone]
    s, ds = _smootherstep((p[:, 0] - (ELBOW_X - h)) / (2.0 * h))
    phi = theta * s  # rotation of the material section about the elbow joint's axis
    dphi = theta * ds / (2.0 * h)  # dφ/dx; in-plane area ratio is 1 − dφ/dx · y (< 1 on the inner side)
    c, sn = np.cos(phi), np.sin(phi)
    dx = p[:, 0] - ELBOW_X
    q = np.empty_like(p)
    q[:, 0] = ELBOW_X + c * dx - sn * p[:, 1]
    q[:, 1] = sn * dx + c * p[:, 1]
    # Bulge: the compressed inner side widens across the bend plane, the stretched outer side narrows; the second
    # term gives back, to second order, the volume the product of the two loses (mean of y² over a disc = r²/4).
    g = dphi * p[:, 1]
    q[:, 2] = p[:, 2] * (1.0 + BULGE * g + 0.25 * BULGE * (dphi * REST_RADIUS) ** 2)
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
