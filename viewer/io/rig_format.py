"""Parse and validate the rig format: the root object's ``extras.psd`` of a glTF file (docs/rig-format.md), or the
default scene's ``extras.psd`` when the root has none (Blender's exporter keeps only scene extras).

Version 1 is one driver on one mesh node; version 2 has drivers, several meshes, swing axes, helper joints, and
node names beside node indices (a node is found again by its name when a tool renumbered the nodes, with a
warning). Every fault is a :class:`~viewer.errors.PsdError` naming the file and the JSON pointer; unknown fields
are warnings (``RIG_UNKNOWN_FIELD``), so files written by newer tools keep loading.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from viewer.core.model import Scene
from viewer.core.posespace import (
    SOLVER_FIELDS,
    SWING_COMPONENTS,
    Axis,
    Driver,
    Example,
    Helper,
    PoseSpace,
    SolverSettings,
)
from viewer.errors import PsdError, PsdWarning, json_pointer
from viewer.io.typed_json import TypedJson

FORMAT_VERSION = 2
_AXIS_FIELDS = {"name", "min", "max", "default", "joint", "rotation_axis", "label", "description"}
_AXIS_FIELDS_V2 = _AXIS_FIELDS | {"joint_name", "swing", "twist_axis"}
_EXAMPLE_FIELDS = {"name", "target", "pose", "description"}
_EXAMPLE_FIELDS_V2 = {"name", "targets", "pose", "helpers", "description"}
_SOLVER_FIELDS = set(SOLVER_FIELDS)
_TOP_FIELDS = {"version", "mesh_node", "axes", "examples", "solver", "generator", "description"}
_TOP_FIELDS_V2 = {"version", "meshes", "drivers", "generator", "description"}
_DRIVER_FIELDS = {"name", "axes", "examples", "solver", "description"}
_WHERE = ("extras", "psd")  # the pose space's usual place in the file: every pointer starts here


def field_pointer(field: tuple, where: tuple = _WHERE) -> str:
    """The JSON pointer of a pose-space field: ``field_pointer(("solver", "sigma")) == "/extras/psd/solver/sigma"``
    (``where``: the pose space's place, :func:`pose_space_location`)."""
    return json_pointer(*where, *(field or ()))


def pose_space_location(scene: Scene) -> tuple | None:
    """Where the file keeps its pose space: ``("extras", "psd")`` (the root object), else the default scene's
    ``("scenes", s, "extras", "psd")``; None for a plain glTF."""
    if isinstance(scene.extras, Mapping) and scene.extras.get("psd") is not None:
        return _WHERE
    if isinstance(scene.scene_extras, Mapping) and scene.scene_extras.get("psd") is not None:
        return ("scenes", scene.scene_index, "extras", "psd")
    return None


class _Reader(TypedJson):
    """Typed reads of ``extras.psd`` (pointers under ``/extras/psd``), worded ``expected a number, got a string``;
    unknown fields are warnings (``RIG_UNKNOWN_FIELD``)."""

    UNKNOWN_FIELD_WARNING = "RIG_UNKNOWN_FIELD"

    def __init__(self, scene: Scene, where: tuple = _WHERE):
        super().__init__(None, scene.source, prefix=where)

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
    """Read the file's pose space (``extras.psd``, or the default scene's).

    Returns
    -------
    pose_space : PoseSpace or None (a plain glTF without ``extras.psd``)
    warnings : list of PsdWarning
    """
    where = pose_space_location(scene)
    if where is None:
        return None, []
    raw = (scene.extras if where == _WHERE else scene.scene_extras)["psd"]
    r = _Reader(scene, where)
    raw = r.as_object(raw)
    if where != _WHERE:
        r.warn("RIG_IN_SCENE_EXTRAS", "the pose space is read from the scene's extras (the root object has none, as "
               "after an export from Blender)")
    version = r.as_integer(raw.get("version", 1), "version")
    if version < 1:
        raise r.fail(f"version {version} is not a rig-format version; expected 1 or {FORMAT_VERSION}", "version")
    if version > FORMAT_VERSION:
        r.warn("RIG_NEWER_VERSION", f"rig format version {version} is newer than {FORMAT_VERSION}; reading the "
               f"version-{FORMAT_VERSION} fields", "version")
    v1_layout = not ("drivers" in raw or "meshes" in raw) and any(k in raw for k in ("axes", "examples", "mesh_node"))
    if version == 1 or v1_layout:  # a newer version in version 1's layout is read as version 1, with its warning
        return _parse_v1(r, raw, scene), r.warnings
    return _parse_v2(r, raw, scene, version), r.warnings


def _parse_v1(r: _Reader, raw: Mapping, scene: Scene) -> PoseSpace:
    """Version 1: one pose space (one driver) on one mesh node; pointers as version 1 has them."""
    r.unknown(raw, _TOP_FIELDS)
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
    skin_joints = scene.skins[node.skin].joints if node.skin is not None else []
    axes = _parse_axes(r, raw.get("axes", []), (), scene, skin_joints, known=_AXIS_FIELDS, taken=[])
    target_count = _target_count(scene, mesh_node)
    examples_raw = r.as_array(raw.get("examples", []), "examples", what="an array of examples")
    examples: list[Example] = []
    for i, e in enumerate(examples_raw):
        e = r.as_object(e, "examples", i)
        r.unknown(e, _EXAMPLE_FIELDS, "examples", i)
        name = _example_name(r, e, i, examples, ("examples", i))
        target = r.as_integer(e.get("target"), "examples", i, "target")
        if not 0 <= target < target_count:
            raise r.fail(f"example {name!r} uses morph target {target}, but mesh {node.mesh} has "
                         f"{target_count} targets (expected 0..{target_count - 1})", "examples", i, "target")
        examples.append(Example(name, target, _parse_pose(r, e, name, axes, ("examples", i))))
    if not examples:
        _no_examples(r, ("examples",))
    solver = parse_solver(r, raw.get("solver", {}))
    return PoseSpace(mesh_node, tuple(axes), tuple(examples), solver)


def _parse_v2(r: _Reader, raw: Mapping, scene: Scene, version: int) -> PoseSpace:
    """Version 2: drivers on one or more meshes (docs/rig-format.md)."""
    r.unknown(raw, _TOP_FIELDS_V2)
    meshes = _parse_meshes(r, raw, scene)
    skin_joints = sorted({j for m in meshes if scene.nodes[m].skin is not None
                          for j in scene.skins[scene.nodes[m].skin].joints})
    counts = [_target_count(scene, m) for m in meshes]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int) if len(meshes) > 1 else np.zeros(2, int)
    drivers_raw = r.as_array(raw.get("drivers", []), "drivers", what="an array of drivers")
    drivers: list[Driver] = []
    axes_taken: list[Axis] = []
    examples_taken: list[Example] = []
    joint_driver: dict[int, str] = {}
    for d, dr in enumerate(drivers_raw):
        dr = r.as_object(dr, "drivers", d)
        r.unknown(dr, _DRIVER_FIELDS, "drivers", d)
        dname = r.as_string(dr.get("name", f"driver_{d}"), "drivers", d, "name", nonempty=True)
        if any(x.name == dname for x in drivers):
            raise r.fail(f"driver name {dname!r} is used twice; expected unique names", "drivers", d, "name")
        axes = _parse_axes(r, dr.get("axes", []), ("drivers", d), scene, skin_joints, known=_AXIS_FIELDS_V2,
                           taken=axes_taken)
        for i, a in enumerate(axes):
            if a.joint is not None and joint_driver.setdefault(a.joint, dname) != dname:
                raise r.fail(f"axis {a.name!r} of driver {dname!r} turns node {a.joint}, which driver "
                             f"{joint_driver[a.joint]!r} turns already; expected a joint to drive axes of one "
                             "driver", "drivers", d, "axes", i, "joint")
        axes_taken += axes
        examples_raw = r.as_array(dr.get("examples", []), "drivers", d, "examples", what="an array of examples")
        examples: list[Example] = []
        for k, e in enumerate(examples_raw):
            parts = ("drivers", d, "examples", k)
            e = r.as_object(e, *parts)
            r.unknown(e, _EXAMPLE_FIELDS_V2, *parts)
            name = _example_name(r, e, k, examples_taken + examples, parts)
            targets = _parse_targets(r, e.get("targets"), name, meshes, counts, offsets, scene, parts)
            pose = _parse_pose(r, e, name, axes, parts, others=axes_taken, driver=dname)
            helpers = _parse_helpers(r, e.get("helpers", []), scene, parts)
            examples.append(Example(name, targets[0], pose, targets=targets, helpers=helpers))
        if not examples:
            _no_examples(r, ("drivers", d, "examples"), dname)
        examples_taken += examples
        solver = parse_solver(r, dr.get("solver", {}), ("drivers", d))
        drivers.append(Driver(dname, tuple(axes), tuple(examples), solver))
    if not drivers:
        r.warn("RIG_NO_EXAMPLES", "the pose space has no drivers, so psd mode adds no correctives (it shows the "
               "skinned mesh with its own blend shapes at their weights)", "drivers")
    return PoseSpace.from_drivers(meshes, drivers, version=version)


def _target_count(scene: Scene, node: int) -> int:
    mesh = scene.meshes[scene.nodes[node].mesh]
    return len(mesh.primitives[0].targets) if mesh.primitives else 0


def _no_examples(r: _Reader, parts: tuple, driver: str | None = None) -> None:
    what = "the pose space has" if driver is None else f"driver {driver!r} has"
    r.warn("RIG_NO_EXAMPLES", f"{what} no examples, so psd mode adds no correctives there (it shows the skinned "
           "mesh with its own blend shapes at their weights)", *parts)


def _node_by_name(r: _Reader, scene: Scene, index, name, parts: tuple, *, index_key: str, name_key: str,
                  what: str, mesh: bool = False) -> int:
    """A node from its index and (version 2) its name: the index when the node there has that name (or no name is
    given), else the one node of that name (with a warning: a tool renumbered the nodes)."""
    fits = None
    if index is not None:
        i = r.as_integer(index, *parts, index_key)
        if 0 <= i < len(scene.nodes) and (not mesh or scene.nodes[i].mesh is not None):
            fits = i
        elif name is None:
            if not 0 <= i < len(scene.nodes):
                raise r.fail(f"{what} node {i} does not exist; expected 0..{len(scene.nodes) - 1}", *parts, index_key)
            raise r.fail(f"node {i} has no mesh; expected the node of a deformed mesh", *parts, index_key)
    if name is None:
        if fits is None:
            raise r.fail(f"expected a {what} node index", *parts, index_key)
        return fits
    name = r.as_string(name, *parts, name_key, nonempty=True)
    if fits is not None and scene.nodes[fits].name == name:
        return fits
    matches = [i for i, n in enumerate(scene.nodes) if n.name == name and (not mesh or n.mesh is not None)]
    if len(matches) != 1:
        found = "no node" if not matches else f"{len(matches)} nodes ({', '.join(map(str, matches))})"
        there = f"node {index} is named {scene.nodes[fits].name!r} and " if fits is not None else ""
        raise r.fail(f"{what} {name!r}: {there}{found} of that name; expected the node the pose space was made on",
                     *parts, name_key)
    r.warn("RIG_NODE_REFOUND", f"{what} {name!r} is node {matches[0]} now (the file said {index}): the nodes were "
           "renumbered, found again by name", *parts, index_key)
    return matches[0]


def _parse_meshes(r: _Reader, raw: Mapping, scene: Scene) -> list[int]:
    if "meshes" not in raw:
        found = default_mesh_node(scene)
        if found is None:
            raise r.fail("the file has no mesh node to deform", "meshes")
        return [found]
    entries = r.as_array(raw["meshes"], "meshes", what="an array of {node, name}")
    if not entries:
        raise r.fail("expected at least one deformed mesh node", "meshes")
    meshes: list[int] = []
    for m, entry in enumerate(entries):
        entry = r.as_object(entry, "meshes", m)
        r.unknown(entry, {"node", "name"}, "meshes", m)
        node = _node_by_name(r, scene, entry.get("node"), entry.get("name"), ("meshes", m), index_key="node",
                             name_key="name", what="mesh node", mesh=True)
        if node in meshes:
            raise r.fail(f"node {node} is listed twice; expected each mesh node once", "meshes", m)
        meshes.append(node)
    return meshes


def _parse_axes(r: _Reader, raw, parts: tuple, scene: Scene, skin_joints, *, known, taken: list[Axis]) -> list[Axis]:
    axes_raw = r.as_array(raw, *parts, "axes", what="an array of axes")
    axes: list[Axis] = []
    for i, a in enumerate(axes_raw):
        p = (*parts, "axes", i)
        a = r.as_object(a, *p)
        r.unknown(a, known, *p)
        name = r.as_string(a.get("name"), *p, "name", nonempty=True)
        if any(x.name == name for x in taken + axes):
            raise r.fail(f"axis name {name!r} is used twice; expected unique names", *p, "name")
        lo = r.as_number(a.get("min", -1.0), *p, "min")
        hi = r.as_number(a.get("max", 1.0), *p, "max")
        if not hi > lo or not np.isfinite(hi - lo):
            raise r.fail(f"axis {name!r} has max {hi:g} <= min {lo:g}; expected max > min", *p, "max")
        default = r.as_number(a.get("default", 0.0 if lo <= 0.0 <= hi else lo), *p, "default")
        if not lo <= default <= hi:
            raise r.fail(f"axis {name!r} default {default:g} is outside [{lo:g}, {hi:g}]", *p, "default")
        joint = None
        rotation_axis = (0.0, 0.0, 1.0)
        twist_axis = (0.0, 1.0, 0.0)
        swing = None
        if a.get("joint") is not None or a.get("joint_name") is not None:
            joint = _node_by_name(r, scene, a.get("joint"), a.get("joint_name"), p, index_key="joint",
                                  name_key="joint_name", what="joint")
            if skin_joints and joint not in skin_joints:
                r.warn("RIG_AXIS_JOINT_NOT_IN_SKIN", f"axis {name!r} drives node {joint}, which is not a joint of the "
                       "mesh's skin; weighted PSD gives it weight 0 on every vertex", *p, "joint")
            if a.get("swing") is not None:
                swing = r.as_string(a["swing"], *p, "swing", choices=SWING_COMPONENTS)
                if a.get("twist_axis") is None and first_child_direction(scene, joint, fallback=None) is None:
                    r.warn("RIG_TWIST_AXIS_ASSUMED", f"swing axis {name!r} gives no twist_axis and joint {joint} has "
                           "no child away from it to point along: +Y assumed (give twist_axis: an eye's is its "
                           "forward direction)", *p, "twist_axis")
                twist_axis = _direction(r, a.get("twist_axis"), name, (*p, "twist_axis"),
                                        default=first_child_direction(scene, joint))
                if "rotation_axis" in a:
                    r.warn("RIG_UNUSED_FIELD", f"swing axis {name!r} has a rotation_axis; ignored (its twist axis "
                           "is twist_axis)", *p, "rotation_axis")
            else:
                rotation_axis = _direction(r, a.get("rotation_axis", [0, 0, 1]), name, (*p, "rotation_axis"))
        else:
            for key in ("rotation_axis", "swing", "twist_axis"):
                if key in a:
                    r.warn("RIG_UNUSED_FIELD", f"axis {name!r} has a {key} but no joint; ignored", *p, key)
        axes.append(Axis(name, lo, hi, default, joint, rotation_axis, swing, twist_axis))
    _check_swings(r, axes, parts)
    return axes


def _check_swings(r: _Reader, axes: list[Axis], parts: tuple) -> None:
    """Both components of a swing joint, once each, with one twist axis."""
    by_joint: dict[int, list[tuple[int, Axis]]] = {}
    for i, a in enumerate(axes):
        if a.kind == "swing":
            by_joint.setdefault(a.joint, []).append((i, a))
    for joint, items in by_joint.items():
        components = sorted(a.swing for _, a in items)
        i, a = items[-1]
        if components != sorted(SWING_COMPONENTS):
            raise r.fail(f"swing axes of node {joint} are components {', '.join(components)}; expected one \"x\" "
                         "and one \"y\" in the same driver", *parts, "axes", i, "swing")
        if not np.allclose(items[0][1].twist_axis, a.twist_axis, atol=1e-9):
            raise r.fail(f"the swing axes of node {joint} have different twist axes; expected one", *parts, "axes", i,
                         "twist_axis")


def first_child_direction(scene: Scene, joint: int, fallback=(0.0, 1.0, 0.0)):
    """The local direction from ``joint`` to its first child away from it (a bone's length), else ``fallback``."""
    for child in scene.nodes[joint].children:
        t = np.asarray(scene.nodes[child].translation, np.float64)
        n = float(np.linalg.norm(t))
        if np.isfinite(n) and n > 1e-9:
            return tuple(float(x) for x in t / n)
    return fallback


def _direction(r: _Reader, value, name: str, parts: tuple, default=(0.0, 0.0, 1.0)) -> tuple[float, float, float]:
    """A unit direction (normalised with a warning; the zero vector refused)."""
    if value is None:
        return tuple(float(x) for x in default)
    vec = r.as_numbers(value, *parts, length=3)
    # Scaled by its largest component first, so that [0, 0, 1e300] does not overflow to a zero direction.
    scale = float(np.abs(vec).max())
    direction = vec / scale if scale > 0 else vec
    length = scale * float(np.linalg.norm(direction))
    if not length > 1e-12 or not np.isfinite(length):
        raise r.fail(f"{parts[-1]} is the zero vector; expected a direction", *parts)
    if abs(length - 1.0) > 1e-6:
        r.warn("RIG_AXIS_NORMALISED", f"{parts[-1]} of {name!r} had length {length:g}; normalised", *parts)
    return tuple(float(x) for x in direction / np.linalg.norm(direction))


def _example_name(r: _Reader, e: Mapping, i: int, taken, parts: tuple) -> str:
    name = r.as_string(e.get("name", f"example_{i}"), *parts, "name", nonempty=True)
    if any(x.name == name for x in taken):
        raise r.fail(f"example name {name!r} is used twice; expected unique names", *parts, "name")
    return name


def _parse_pose(r: _Reader, e: Mapping, name: str, axes: list[Axis], parts: tuple, *, others=(),
                driver: str | None = None) -> dict[str, float]:
    pose_raw = r.as_object(e.get("pose", {}), *parts, "pose")
    names = {a.name for a in axes}
    pose = {}
    for axis_name, value in pose_raw.items():
        if axis_name not in names:
            elsewhere = any(a.name == axis_name for a in others)
            raise r.fail(f"example {name!r} names axis {axis_name!r}, " + (
                f"which is an axis of another driver; expected axes of driver {driver!r} only "
                f"({', '.join(sorted(names)) or 'none'})" if elsewhere else
                f"which is not one of {', '.join(sorted(names)) or 'no axes'}"), *parts, "pose", axis_name)
        pose[axis_name] = r.as_number(value, *parts, "pose", axis_name)
        ax = next(a for a in axes if a.name == axis_name)
        if not ax.min <= pose[axis_name] <= ax.max:
            r.warn("RIG_EXAMPLE_OUTSIDE_RANGE", f"example {name!r} sets {axis_name} = {pose[axis_name]:g}, "
                   f"outside the axis range [{ax.min:g}, {ax.max:g}]", *parts, "pose", axis_name)
    return pose


def _parse_targets(r: _Reader, raw, name: str, meshes, counts, offsets, scene: Scene, parts: tuple) -> tuple[int, ...]:
    """An example's ``targets`` ({mesh, target} each) as indices into the rig's concatenated targets."""
    entries = r.as_array(raw, *parts, "targets", what="an array of {mesh, target}")
    if not entries:
        raise r.fail(f"example {name!r} has no targets; expected at least one {{mesh, target}}", *parts, "targets")
    out: list[int] = []
    seen: set[int] = set()
    for j, entry in enumerate(entries):
        p = (*parts, "targets", j)
        entry = r.as_object(entry, *p)
        r.unknown(entry, {"mesh", "target"}, *p)
        m = r.as_integer(entry.get("mesh", 0), *p, "mesh")
        if not 0 <= m < len(meshes):
            raise r.fail(f"example {name!r} names mesh {m}, but the pose space deforms {len(meshes)} mesh(es) "
                         f"(expected 0..{len(meshes) - 1})", *p, "mesh")
        if m in seen:
            raise r.fail(f"example {name!r} names mesh {m} twice; expected one target per mesh", *p, "mesh")
        seen.add(m)
        t = r.as_integer(entry.get("target"), *p, "target")
        if not 0 <= t < counts[m]:
            raise r.fail(f"example {name!r} uses morph target {t} of mesh {scene.nodes[meshes[m]].mesh}, which has "
                         f"{counts[m]} targets (expected 0..{counts[m] - 1})", *p, "target")
        out.append(int(offsets[m] + t))
    return tuple(out)


def _parse_helpers(r: _Reader, raw, scene: Scene, parts: tuple) -> tuple[Helper, ...]:
    entries = r.as_array(raw, *parts, "helpers", what="an array of helper-joint offsets")
    helpers: list[Helper] = []
    for j, entry in enumerate(entries):
        p = (*parts, "helpers", j)
        entry = r.as_object(entry, *p)
        r.unknown(entry, {"joint", "joint_name", "rotation", "translation"}, *p)
        joint = _node_by_name(r, scene, entry.get("joint"), entry.get("joint_name"), p, index_key="joint",
                              name_key="joint_name", what="helper joint")
        if any(h.joint == joint for h in helpers):
            raise r.fail(f"helper joint {joint} is given twice; expected each helper once", *p, "joint")
        q = r.as_numbers(entry.get("rotation", [0, 0, 0, 1]), *p, "rotation", length=4)
        n = float(np.linalg.norm(q / (np.abs(q).max() or 1.0))) * float(np.abs(q).max())
        if not n > 1e-12 or not np.isfinite(n):
            raise r.fail("rotation is the zero quaternion; expected a unit quaternion [x, y, z, w]", *p, "rotation")
        if abs(n - 1.0) > 1e-6:
            r.warn("RIG_AXIS_NORMALISED", f"helper rotation had length {n:g}; normalised", *p, "rotation")
        t = r.as_numbers(entry.get("translation", [0, 0, 0]), *p, "translation", length=3)
        helpers.append(Helper(joint, tuple(float(x) for x in q / n), tuple(float(x) for x in t)))
    return tuple(helpers)


def parse_solver(r: _Reader, raw, parts: tuple = ()) -> SolverSettings:
    """``extras.psd.solver`` (version 2: a driver's, under ``parts``): JSON types here, values by
    :meth:`SolverSettings.validate` (the one validator)."""
    raw = r.as_object(raw, *parts, "solver")
    r.unknown(raw, _SOLVER_FIELDS, *parts, "solver")
    s = SolverSettings()
    method = raw.get("method", s.method)
    kernel = raw.get("kernel", s.kernel)
    for name, value in (("method", method), ("kernel", kernel)):
        r.as_string(value, *parts, "solver", name)
    sigma = raw.get("sigma", s.sigma)
    if sigma != "auto":
        sigma = r.as_number(sigma, *parts, "solver", "sigma")
    smoothing = r.as_number(raw.get("smoothing", s.smoothing), *parts, "solver", "smoothing")
    polynomial = r.as_integer(raw.get("polynomial", s.polynomial), *parts, "solver", "polynomial")
    weighted = r.as_bool(raw.get("weighted", s.weighted), *parts, "solver", "weighted")
    power = r.as_number(raw.get("power", s.power), *parts, "solver", "power")
    settings = SolverSettings(method, kernel, sigma, smoothing, polynomial, weighted, power)
    try:
        return settings.validate()
    except PsdError as e:
        raise e.located(file=r.file, pointer=field_pointer((*parts, *(e.field or ())), r.prefix)) from None
