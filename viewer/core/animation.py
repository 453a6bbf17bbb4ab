"""Sampling glTF animations into a :class:`~viewer.core.skeleton.NodePose`.

Interpolation follows the glTF 2.0 specification (Appendix C):

- ``STEP``: the value of the last key at or before ``t``.
- ``LINEAR``: lerp; rotations use shortest-path :func:`~viewer.core.transforms.slerp`.
- ``CUBICSPLINE``: cubic Hermite per interval ``[t_k, t_{k+1}]`` with ``Δ = t_{k+1} − t_k``, ``s = (t − t_k) / Δ``::

      p(s) = (2s³ − 3s² + 1) v_k + Δ (s³ − 2s² + s) b_k + (−2s³ + 3s²) v_{k+1} + Δ (s³ − s²) a_{k+1}

  where ``a`` are in-tangents and ``b`` out-tangents (stored per key as ``a, v, b``); rotations are normalised after.

``t`` is clamped per channel to its first and last key.
"""

from __future__ import annotations

import numpy as np

from viewer.core.model import Channel, Scene
from viewer.core.skeleton import NodePose
from viewer.core.transforms import quat_normalize, slerp
from viewer.errors import PsdError, json_pointer


def _check_index(scene: Scene, animation_index: int) -> None:
    if not 0 <= animation_index < len(scene.animations):
        expected = f"0..{len(scene.animations) - 1}" if scene.animations else "none (the file has no animations)"
        raise PsdError(f"animation {animation_index} does not exist, expected {expected}",
                       file=scene.source, pointer=json_pointer("animations", animation_index))


def animation_duration(scene: Scene, animation_index: int) -> float:
    """Seconds from 0 to the last key of any channel of the animation (0 for an animation without keys)."""
    _check_index(scene, animation_index)
    return float(scene.animations[animation_index].duration)


def sample_channel(channel: Channel, t: float) -> np.ndarray:
    """The value of one channel at time ``t`` (clamped to the channel's keys).

    Parameters
    ----------
    channel : Channel
    t : float, seconds

    Returns
    -------
    (C,) float64 — 3 for translation/scale, 4 (unit xyzw) for rotation, T for weights
    """
    times = np.asarray(channel.times, dtype=np.float64)
    values = np.asarray(channel.values, dtype=np.float64)
    cubic = channel.interpolation == "CUBICSPLINE"
    if cubic:
        tangent_in, values, tangent_out = values[0::3], values[1::3], values[2::3]
    k = len(times)
    rotation = channel.path == "rotation"
    if k == 1 or t <= times[0]:
        out = values[0].copy()
    elif t >= times[-1]:
        out = values[-1].copy()
    else:
        i = int(np.searchsorted(times, t, side="right")) - 1  # times[i] <= t < times[i + 1]
        i = min(max(i, 0), k - 2)
        dt = times[i + 1] - times[i]
        s = (t - times[i]) / dt
        if channel.interpolation == "STEP":
            out = values[i].copy()
        elif cubic:
            s2, s3 = s * s, s * s * s
            out = ((2 * s3 - 3 * s2 + 1) * values[i] + dt * (s3 - 2 * s2 + s) * tangent_out[i]
                   + (-2 * s3 + 3 * s2) * values[i + 1] + dt * (s3 - s2) * tangent_in[i + 1])
        elif rotation:
            out = slerp(values[i], values[i + 1], s)
        else:
            out = (1.0 - s) * values[i] + s * values[i + 1]
    return quat_normalize(out) if rotation else out


def sample_animation(scene: Scene, animation_index: int, t: float, base: NodePose | None = None) -> NodePose:
    """Sample every channel of an animation at time ``t``.

    Parameters
    ----------
    scene : Scene
    animation_index : int
    t : float, seconds (clamped per channel to its first and last key)
    base : NodePose, optional
        The pose of the nodes the animation does not drive; the rest pose when omitted. Not modified.

    Returns
    -------
    NodePose — a new pose; ``weights`` holds the sampled morph weights of nodes with a weights channel.
    """
    _check_index(scene, animation_index)
    t = float(t)
    if not np.isfinite(t):
        raise PsdError(f"animation time is {t}, expected a finite number of seconds", file=scene.source,
                       pointer=json_pointer("animations", animation_index))
    pose = base.copy() if base is not None else NodePose.rest(scene)
    for channel in scene.animations[animation_index].channels:
        value = sample_channel(channel, t)
        if channel.path == "translation":
            pose.translation[channel.node] = value
        elif channel.path == "rotation":
            pose.rotation[channel.node] = value
        elif channel.path == "scale":
            pose.scale[channel.node] = value
        elif channel.path == "weights":
            pose.weights[channel.node] = value
    return pose
