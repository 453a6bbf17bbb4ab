"""Parse and validate the rig format: the root object's ``extras.psd`` of a glTF file (docs/rig-format.md).

Every fault is a :class:`~viewer.errors.PsdError` naming the file and the JSON pointer; unknown fields are
warnings (``RIG_UNKNOWN_FIELD``), so files written by newer tools keep loading.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from viewer.core.model import Scene
from viewer.core.posespace import Axis, Example, PoseSpace, SolverSettings
from viewer.errors import PsdError, PsdWarning, json_pointer
from viewer.io.typed_json import TypedJson

FORMAT_VERSION = 1
_AXIS_FIELDS = {"name", "min", "max", "default", "joint", "rotation_axis", "label", "description"}
_EXAMPLE_FIELDS = {"name", "target", "pose", "description"}
_SOLVER_FIELDS = {"method", "kernel", "sigma", "smoothing", "polynomial", "weighted", "power"}
_TOP_FIELDS = {"version", "mesh_node", "axes", "examples", "solver", "generator", "description"}
_WHERE = ("extras", "psd")  # the pose space's place in the file: every pointer starts here


def field_pointer(field: tuple) -> str:
    """The JSON pointer of a pose-space field: ``field_pointer(("solver", "sigma")) == "/extras/psd/solver/sigma"``."""
    return json_pointer(*_WHERE, *(field or ()))


class _Reader(TypedJson):
    """Typed reads of ``extras.psd`` (pointers under ``/extras/psd``), worded ``expected a number, got a string``;
    unknown fields are warnings (``RIG_UNKNOWN_FIELD``)."""

    UNKNOWN_FIELD_WARNING = "RIG_UNKNOWN_FIELD"

    def __init__(self, scene: Scene):
        super().__init__(None, scene.source, prefix=_WHERE)

    def as_object(self, value: object, *parts: object, what: str = "a JSON object") -> Mapping:
        return super().as_object(value, *parts, what=what)


def default_mesh_node(scene: Scene) -> int | None:
    """The first skinned or morphed mesh node, else the first mesh node, else None."""
    nodes = scene.mesh_nodes()
    for i in nodes:
        n = scene.nodes[i]
        mesh = scene.meshes[n.mesh]
        if n.skin is not None or any(p.targets for p in mesh.primitives):
            return i
    return nodes[0] if nodes else None


def parse_pose_space(scene: Scene) -> tuple[PoseSpace | None, list[PsdWarning]]:
    """Read ``scene.extras["psd"]``.

    Returns
    -------
    pose_space : PoseSpace or None (a plain glTF without ``extras.psd``)
    warnings : list of PsdWarning
    """
    raw = scene.extras.get("psd") if isinstance(scene.extras, Mapping) else None
    if raw is None:
        return None, []
    r = _Reader(scene)
    raw = r.as_object(raw)
    r.unknown(raw, _TOP_FIELDS)

    version = r.as_integer(raw.get("version", FORMAT_VERSION), "version")
    if version < 1:
        raise r.fail(f"version {version} is not a rig-format version; expected {FORMAT_VERSION}", "version")
    if version > FORMAT_VERSION:
        r.warn("RIG_NEWER_VERSION", f"rig format version {version} is newer than {FORMAT_VERSION}; reading the "
               "version-1 fields", "version")

    if "mesh_node" in raw:
        mesh_node = r.as_integer(raw["mesh_node"], "mesh_node")
        if not 0 <= mesh_node < len(scene.nodes):
            raise r.fail(f"node {mesh_node} does not exist; expected 0..{len(scene.nodes) - 1}", "mesh_node")
        if scene.nodes[mesh_node].mesh is None:
            raise r.fail(f"node {mesh_node} has no mesh; expected the node of the deformed mesh", "mesh_node")
    else:
        found = default_mesh_node(scene)
        if found is None:
            raise r.fail("the file has no mesh node to deform", "mesh_node")
        mesh_node = found
    node = scene.nodes[mesh_node]
    mesh = scene.meshes[node.mesh]
    target_count = len(mesh.primitives[0].targets) if mesh.primitives else 0
    skin_joints = scene.skins[node.skin].joints if node.skin is not None else []

    axes_raw = r.as_array(raw.get("axes", []), "axes", what="an array of axes")
    axes: list[Axis] = []
    for i, a in enumerate(axes_raw):
        a = r.as_object(a, "axes", i)
        r.unknown(a, _AXIS_FIELDS, "axes", i)
        name = r.as_string(a.get("name"), "axes", i, "name", nonempty=True)
        if any(x.name == name for x in axes):
            raise r.fail(f"axis name {name!r} is used twice; expected unique names", "axes", i, "name")
        lo = r.as_number(a.get("min", -1.0), "axes", i, "min")
        hi = r.as_number(a.get("max", 1.0), "axes", i, "max")
        if not hi > lo:
            raise r.fail(f"axis {name!r} has max {hi:g} <= min {lo:g}; expected max > min", "axes", i, "max")
        default = r.as_number(a.get("default", 0.0 if lo <= 0.0 <= hi else lo), "axes", i, "default")
        if not lo <= default <= hi:
            raise r.fail(f"axis {name!r} default {default:g} is outside [{lo:g}, {hi:g}]", "axes", i, "default")
        joint = None
        rotation_axis = (0.0, 0.0, 1.0)
        if a.get("joint") is not None:
            joint = r.as_integer(a["joint"], "axes", i, "joint")
            if not 0 <= joint < len(scene.nodes):
                raise r.fail(f"joint node {joint} does not exist; expected 0..{len(scene.nodes) - 1}",
                             "axes", i, "joint")
            if skin_joints and joint not in skin_joints:
                r.warn("RIG_AXIS_JOINT_NOT_IN_SKIN", f"axis {name!r} drives node {joint}, which is not a joint of the "
                       "mesh's skin; weighted PSD gives it weight 0 on every vertex", "axes", i, "joint")
            vec = r.as_numbers(a.get("rotation_axis", [0, 0, 1]), "axes", i, "rotation_axis", length=3)
            # Scaled by its largest component first, so that [0, 0, 1e300] does not overflow to a zero direction.
            scale = float(np.abs(vec).max())
            direction = vec / scale if scale > 0 else vec
            length = scale * float(np.linalg.norm(direction))
            if length < 1e-12:
                raise r.fail("rotation_axis is the zero vector; expected a direction", "axes", i, "rotation_axis")
            if abs(length - 1.0) > 1e-6:
                r.warn("RIG_AXIS_NORMALISED", f"rotation_axis of {name!r} had length {length:g}; normalised",
                       "axes", i, "rotation_axis")
            rotation_axis = tuple(float(x) for x in direction / np.linalg.norm(direction))
        elif "rotation_axis" in a:
            r.warn("RIG_UNUSED_FIELD", f"axis {name!r} has a rotation_axis but no joint; ignored",
                   "axes", i, "rotation_axis")
        axes.append(Axis(name, lo, hi, default, joint, rotation_axis))

    examples_raw = r.as_array(raw.get("examples", []), "examples", what="an array of examples")
    examples: list[Example] = []
    names = {a.name for a in axes}
    for i, e in enumerate(examples_raw):
        e = r.as_object(e, "examples", i)
        r.unknown(e, _EXAMPLE_FIELDS, "examples", i)
        name = r.as_string(e.get("name", f"example_{i}"), "examples", i, "name", nonempty=True)
        if any(x.name == name for x in examples):
            raise r.fail(f"example name {name!r} is used twice; expected unique names", "examples", i, "name")
        target = r.as_integer(e.get("target"), "examples", i, "target")
        if not 0 <= target < target_count:
            raise r.fail(f"example {name!r} uses morph target {target}, but mesh {node.mesh} has "
                         f"{target_count} targets (expected 0..{target_count - 1})", "examples", i, "target")
        pose_raw = r.as_object(e.get("pose", {}), "examples", i, "pose")
        pose = {}
        for axis_name, value in pose_raw.items():
            if axis_name not in names:
                raise r.fail(f"example {name!r} names axis {axis_name!r}, which is not one of "
                             f"{', '.join(sorted(names)) or 'no axes'}", "examples", i, "pose", axis_name)
            pose[axis_name] = r.as_number(value, "examples", i, "pose", axis_name)
            ax = next(a for a in axes if a.name == axis_name)
            if not ax.min <= pose[axis_name] <= ax.max:
                r.warn("RIG_EXAMPLE_OUTSIDE_RANGE", f"example {name!r} sets {axis_name} = {pose[axis_name]:g}, "
                       f"outside the axis range [{ax.min:g}, {ax.max:g}]", "examples", i, "pose", axis_name)
        examples.append(Example(name, target, pose))

    if not examples:
        r.warn("RIG_NO_EXAMPLES", "the pose space has no examples, so psd mode adds no correctives (it shows the "
               "skinned mesh with its own blend shapes at their weights)",
               "examples")
    solver = parse_solver(r, raw.get("solver", {}))
    return PoseSpace(mesh_node, tuple(axes), tuple(examples), solver), r.warnings


def parse_solver(r: _Reader, raw) -> SolverSettings:
    """``extras.psd.solver``: JSON types here, values by :meth:`SolverSettings.validate` (the one validator)."""
    raw = r.as_object(raw, "solver")
    r.unknown(raw, _SOLVER_FIELDS, "solver")
    s = SolverSettings()
    method = raw.get("method", s.method)
    kernel = raw.get("kernel", s.kernel)
    for name, value in (("method", method), ("kernel", kernel)):
        r.as_string(value, "solver", name)
    sigma = raw.get("sigma", s.sigma)
    if sigma != "auto":
        sigma = r.as_number(sigma, "solver", "sigma")
    smoothing = r.as_number(raw.get("smoothing", s.smoothing), "solver", "smoothing")
    polynomial = r.as_integer(raw.get("polynomial", s.polynomial), "solver", "polynomial")
    weighted = r.as_bool(raw.get("weighted", s.weighted), "solver", "weighted")
    power = r.as_number(raw.get("power", s.power), "solver", "power")
    settings = SolverSettings(method, kernel, sigma, smoothing, polynomial, weighted, power)
    try:
        return settings.validate()
    except PsdError as e:
        raise e.located(file=r.file, pointer=field_pointer(e.field)) from None
