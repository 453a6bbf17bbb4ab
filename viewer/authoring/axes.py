"""``psd axis add|remove``: pose-space axes, joint-driven or abstract; the first axis makes a plain glTF a rig."""

from __future__ import annotations

import math

import numpy as np

from viewer.authoring.document import node_index, open_document, pose_space_json, read_scene
from viewer.errors import PsdError


def axis_add(path, name: str, *, joint=None, rotation_axis=None, minimum: float, maximum: float,
             default: float | None = None, mesh=None, out=None) -> str:
    """``psd axis add``: a joint-driven axis (``joint``, ``rotation_axis`` in the joint's local frame) or an
    abstract one. A plain glTF becomes a rig (``mesh``, or its first skinned or morphed mesh node)."""
    scene = read_scene(path)
    doc = open_document(path)
    psd = pose_space_json(doc, scene, create=True, mesh=mesh)
    if any(isinstance(a, dict) and a.get("name") == name for a in psd["axes"]):
        raise PsdError(f"axis {name!r} exists already", file=str(path), pointer="/extras/psd/axes")
    if not (math.isfinite(minimum) and math.isfinite(maximum) and maximum > minimum):
        raise PsdError(f"--min {minimum:g} --max {maximum:g}: expected finite numbers with max > min")
    axis: dict = {"name": name, "min": float(minimum), "max": float(maximum)}
    if default is not None:
        if not minimum <= default <= maximum:
            raise PsdError(f"--default {default:g} is outside [{minimum:g}, {maximum:g}]")
        axis["default"] = float(default)
    if joint is not None:
        index = node_index(scene, joint)
        direction = np.asarray(rotation_axis if rotation_axis is not None else (0.0, 0.0, 1.0), np.float64)
        if direction.shape != (3,) or not np.isfinite(direction).all() or np.linalg.norm(direction) == 0:
            raise PsdError(f"--rotation-axis {rotation_axis!r}: expected X,Y,Z, not all zero")
        axis["joint"] = index
        axis["rotation_axis"] = [float(x) for x in direction / np.linalg.norm(direction)]
        taken = [a.get("name") for a in psd["axes"] if isinstance(a, dict) and a.get("joint") == index and
                 np.allclose(a.get("rotation_axis", [0, 0, 1]), axis["rotation_axis"])]
        if taken:
            raise PsdError(f"axis {taken[0]!r} already turns joint {index} about that axis")
    elif rotation_axis is not None:
        raise PsdError("--rotation-axis needs --joint (an abstract axis turns nothing)")
    psd["axes"].append(axis)
    written = doc.save(out)
    kind = f"joint {axis['joint']} ({scene.nodes[axis['joint']].name}) about {axis['rotation_axis']}" \
        if joint is not None else "abstract"
    return f"wrote {written}: axis {name!r} [{minimum:g}, {maximum:g}], {kind}"


def axis_remove(path, name: str, *, out=None) -> str:
    """``psd axis remove``: refused while an example's pose names the axis."""
    scene = read_scene(path)
    doc = open_document(path)
    psd = pose_space_json(doc, scene, create=False)
    names = [a.get("name") for a in psd["axes"] if isinstance(a, dict)]
    if name not in names:
        raise PsdError(f"no axis {name!r}; the rig has {', '.join(map(str, names)) or 'none'}", file=str(path),
                       pointer="/extras/psd/axes")
    users = [e.get("name") for e in psd["examples"] if isinstance(e, dict) and name in (e.get("pose") or {})]
    if users:
        raise PsdError(f"axis {name!r} is used by example(s) {', '.join(map(str, users))}: remove them first",
                       file=str(path), pointer="/extras/psd/examples")
    psd["axes"] = [a for a in psd["axes"] if not (isinstance(a, dict) and a.get("name") == name)]
    return f"wrote {doc.save(out)}: axis {name!r} removed"

