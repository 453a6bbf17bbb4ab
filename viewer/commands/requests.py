"""What a user asked to see, turned into the keyword arguments of ``Rig.deform`` / ``Rig.frame_inputs``, in one place:
``psd pose`` / ``psd render`` (the command line), ``psd check`` manifests and the ``psd_snapshot`` fixture.
Errors the rig raises keyed by a field (``PsdError.field``) are spelled here, as the caller's user writes them.

:func:`resolve` takes values already parsed (a pose dict, joint angles, an animation name or index, ...) and checks
them against the rig: an example's pose under the given axis values, axis names and finite values
(``PoseSpace.complete``), out-of-range values (a warning each, or clamped), joints by name or index, an axis value
and a joint rotation on the same joint (refused), the animation by name or index, a time without an animation
(refused) or outside the clip (a warning), the mode. A refusal is a :class:`RequestError` that says which request
key it is about, so a manifest can point at it; its message spells the keys as the caller's user writes them
(:data:`CLI` options or :data:`MANIFEST` keys).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from viewer.errors import PsdError

#: How each request key is spelled in messages.
CLI = {"pose": "--pose", "example": "--example", "joints": "--joint", "animation": "--animation", "time": "--time",
       "weights": "--weights", "mode": "--mode", "clamp": "--clamp"}
MANIFEST = {k: k for k in CLI if k != "clamp"}  # a manifest has no clamp: its poses are used as written


class RequestError(PsdError):
    """A request refused; ``key`` is the request key at fault (``pose``, ``joints``, ``time``, ...)."""

    def __init__(self, message: str, key: str, **where):
        super().__init__(message, **where)
        self.key = key

    def located(self, *, file=None, pointer=None) -> "RequestError":
        error = RequestError(self.message, self.key, file=self.file if self.file is not None else file,
                             pointer=self.pointer if self.pointer else pointer, field=self.field)
        error.__cause__ = self.__cause__
        return error


def animation_index(rig, name_or_index) -> int:
    """A glTF animation by name, or by index (as text or int)."""
    anims = rig.scene.animations
    for i, a in enumerate(anims):
        if a.name == name_or_index:
            return i
    try:
        i = int(name_or_index)
    except (TypeError, ValueError):
        i = -1
    if 0 <= i < len(anims):
        return i
    names = ", ".join(f"{k}:{a.name}" for k, a in enumerate(anims)) or "none"
    raise PsdError(f"unknown animation {name_or_index!r}; the file has {names}", file=rig.source,
                   pointer="/animations")


def resolve(rig, *, example: str | None = None, pose: Mapping[str, float] | None = None,
            joints: Mapping | None = None, animation=None, time: float | None = None, mode: str | None = None,
            weights: Sequence[float] | None = None, clamp: bool = False, warn: Callable[[str], None] | None = None,
            names: Mapping[str, str] = CLI) -> dict:
    """The keyword arguments ``pose``, ``mode``, ``weights``, ``animation``, ``time``, ``joints`` for ``Rig.deform``.

    ``pose`` values override the example's; ``warn`` receives the out-of-range and time warnings (None: silent).
    """

    def at(key: str, step):
        try:
            return step()
        except RequestError:
            raise
        except PsdError as e:  # core keys its errors by field; the caller's user reads the field as they spell it
            message = f"{names[key]}: {e.message}" if e.field and e.field[0] == key else e.message
            raise RequestError(message, key, file=e.file, pointer=e.pointer, field=e.field) from None

    given = dict(pose or {})
    full: dict[str, float] = {}
    if example is not None:
        full.update(at("example", lambda: rig.example_pose(example)))
    full.update(given)
    if full and rig.pose_space is None:
        raise RequestError(f"{names['pose']}/{names['example']} need a pose space (extras.psd); this file has none",
                           "example" if example is not None and not given else "pose", file=rig.source,
                           pointer="/extras/psd")
    if rig.pose_space is not None:
        at("pose", lambda: rig.pose_space.complete(full))  # names and values, with the axis list in the message
        outside = rig.pose_space.outside(full)
        if clamp:
            full = rig.pose_space.clamp(full)
        elif warn is not None:
            for axis, value in outside:
                warn(f"{axis.name} = {value:g} is outside its range [{axis.min:g}, {axis.max:g}]: extrapolated "
                     "(docs/interpolation.md)" + (f"; {names['clamp']} keeps poses in range" if "clamp" in names
                                                  else ""))
    if weights is not None:
        weights = [float(x) for x in weights]
        if not all(np.isfinite(weights)):
            raise RequestError(f"{names['weights']} {weights}: expected finite numbers", "weights")
        at("weights", lambda: rig.blend_weights(weights))  # one weight per morph target
    joints = dict(joints or {})
    for name, angles in joints.items():
        if len(tuple(angles)) != 3 or not all(np.isfinite([float(x) for x in angles])):
            raise RequestError(f"{names['joints']} {name}: expected three finite angles in degrees (RX,RY,RZ)",
                               "joints")
    overridden = at("joints", lambda: rig.joint_indices(joints))  # unknown names, with the list of joints
    if rig.pose_space is not None:
        for axis in rig.pose_space.axes:
            if axis.joint is not None and axis.joint in overridden and axis.name in given:
                raise RequestError(f"{names['pose']} {axis.name} and {names['joints']} set the same joint "
                                   f"({rig.scene.nodes[axis.joint].name or axis.joint}); give one of them", "joints")
    index = None if animation is None else at("animation", lambda: animation_index(rig, animation))
    t = 0.0 if time is None else float(time)
    if not np.isfinite(t):
        raise RequestError(f"{names['time']} {time} is not a finite number", "time")
    if time is not None and index is None:
        raise RequestError(f"{names['time']} {t:g} needs {names['animation']} NAME|INDEX (the rig is posed by its "
                           "axes otherwise)", "time")
    if index is not None and warn is not None:
        duration = float(rig.scene.animations[index].duration)
        if not 0.0 <= t <= duration:
            warn(f"{names['time']} {t:g} is outside animation {animation!r} ([0, {duration:g}] s): its first or "
                 "last key holds")
    return {"pose": full, "mode": at("mode", lambda: rig.check_mode(mode)), "weights": weights, "animation": index,
            "time": t, "joints": joints or None}
