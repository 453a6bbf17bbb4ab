"""``psd axis add|remove`` and ``psd driver list|rename|remove``: pose-space axes (twist, swing or abstract) in
drivers; the first axis makes a plain glTF a rig.

Where a new axis goes (docs/authoring.md): ``driver`` when given (made when new); else the driver that already has
an axis on the same joint; else, for an abstract axis, the driver of the other abstract axes; else a new driver
named after the joint (``abstract`` for an abstract axis). The first axis of a rig goes in its one driver, and the
file stays version 1 of the rig format until it needs more (a second driver, a swing axis).
"""

from __future__ import annotations

import math

import numpy as np

from viewer.authoring.document import PoseSpaceJson, RigEdit, node_index
from viewer.errors import PsdError

ABSTRACT_DRIVER = "abstract"


def _finite_direction(value, option: str, default=(0.0, 0.0, 1.0)) -> list[float]:
    """A unit direction from ``value`` (three numbers), scaled first so that 1e200 components do not overflow and
    1e-320 ones do not vanish; refused when not three finite numbers or all zero."""
    direction = np.asarray(value if value is not None else default, np.float64)
    if direction.shape != (3,) or not np.isfinite(direction).all():
        raise PsdError(f"{option} {value!r}: expected X,Y,Z (three finite numbers)")
    scale = float(np.abs(direction).max())
    if scale == 0.0:
        raise PsdError(f"{option} {value!r}: expected a direction, not all zero")
    direction = direction / scale
    return [float(x) for x in direction / np.linalg.norm(direction)]


def _driver_for(json: PoseSpaceJson, scene, *, joint: int | None, driver: str | None) -> dict:
    """The driver a new axis on ``joint`` (None: abstract) goes in (:mod:`viewer.authoring.axes`' rule)."""
    drivers = json.drivers()
    if driver is not None:
        found = json.driver(driver)
        if found is not None:
            return found
        if not json.axis_names() and len(drivers) == 1:  # a fresh pose space's one driver (either version)
            json.upgrade()
            json.drivers()[0]["name"] = driver
            return json.drivers()[0]
        return json.new_driver(driver)
    if not json.axis_names():
        return drivers[0]  # the first axis of the rig: its one driver
    for d in drivers:
        axes = [a for a in d["axes"] if isinstance(a, dict)]
        if joint is not None and any(a.get("joint") == joint for a in axes):
            return d
        if joint is None and axes and all(a.get("joint") is None for a in axes):
            return d
    name = (scene.nodes[joint].name or f"joint_{joint}") if joint is not None else ABSTRACT_DRIVER
    taken = {d.get("name") for d in json.drivers()}
    base, k = name, 2
    while name in taken:
        name, k = f"{base}_{k}", k + 1
    json.upgrade()
    return json.new_driver(name)


def axis_add(path, name: str, *, joint=None, rotation_axis=None, minimum: float, maximum: float,
             default: float | None = None, mesh=None, out=None, driver: str | None = None, swing: bool = False,
             twist_axis=None) -> str:
    """``psd axis add``: a twist axis (``joint``, ``rotation_axis`` in the joint's local frame), a swing axis
    (``joint`` and ``swing``: two axes ``NAME.x`` and ``NAME.y``, the swing about ``twist_axis``, default the local
    direction to the joint's first child) or an abstract one (no ``joint``). A plain glTF becomes a rig (``mesh``,
    or its first skinned or morphed mesh node)."""
    name = str(name).strip()
    if not name:
        raise PsdError("the axis needs a name (an empty NAME was given)")
    if not (math.isfinite(minimum) and math.isfinite(maximum) and maximum > minimum
            and math.isfinite(maximum - minimum)):
        raise PsdError(f"--min {minimum:g} --max {maximum:g}: expected finite numbers with max > min")
    if default is not None and not (math.isfinite(default) and minimum <= default <= maximum):
        raise PsdError(f"--default {default:g} is outside [{minimum:g}, {maximum:g}]")
    if joint is None and (rotation_axis is not None or swing or twist_axis is not None):
        raise PsdError("--rotation-axis, --swing and --twist-axis need --joint (an abstract axis turns nothing)")
    if swing and rotation_axis is not None:
        raise PsdError("--rotation-axis is for a twist axis; a swing axis takes --twist-axis")
    if not swing and twist_axis is not None:
        raise PsdError("--twist-axis needs --swing (a twist axis turns about --rotation-axis)")
    edit = RigEdit(path, out=out, create=True, mesh=mesh)
    scene, json = edit.scene, edit.json
    if swing:
        json.upgrade()  # a swing axis is version 2
    names = [f"{name}.x", f"{name}.y"] if swing else [name]
    for n in names:
        if n in json.axis_names():
            raise PsdError(f"axis {n!r} exists already", file=str(path), pointer="/extras/psd")
    axis: dict = {"min": float(minimum), "max": float(maximum)}
    if default is not None:
        axis["default"] = float(default)
    index = None
    if joint is not None:
        index = node_index(scene, joint)
        axis["joint"] = index
        if swing:
            from viewer.io.rig_format import first_child_direction

            axis["twist_axis"] = _finite_direction(twist_axis if twist_axis is not None
                                                   else first_child_direction(scene, index), "--twist-axis")
            for _, a in [json.axis(n) for n in json.axis_names()]:
                if a.get("joint") == index and a.get("swing") is not None:
                    raise PsdError(f"axis {a.get('name')!r} is a swing axis of joint {index} already")
        else:
            axis["rotation_axis"] = _finite_direction(rotation_axis, "--rotation-axis")
            for _, a in [json.axis(n) for n in json.axis_names()]:
                if a.get("joint") == index and a.get("swing") is None and np.allclose(
                        _finite_direction(a.get("rotation_axis", [0, 0, 1]), "rotation_axis"), axis["rotation_axis"]):
                    raise PsdError(f"axis {a.get('name')!r} already turns joint {index} about that axis")
    target_driver = _driver_for(json, scene, joint=index, driver=driver)
    if index is not None:
        for d in json.drivers():
            if d is not target_driver and any(isinstance(a, dict) and a.get("joint") == index for a in d["axes"]):
                raise PsdError(f"joint {index} ({scene.nodes[index].name}) drives axes of driver {d.get('name')!r}; "
                               f"a joint drives the axes of one driver (leave --driver out, or use "
                               f"--driver {d.get('name')})")
    fresh = not [a for a in target_driver["axes"] if isinstance(a, dict)]
    for n, component in zip(names, ("x", "y") if swing else (None,)):
        entry = {"name": n, **axis}
        if component is not None:
            entry["swing"] = component
        if json.version == 2:
            json.name_joint(entry)
        target_driver["axes"].append(entry)
    if fresh and driver is None and json.version == 2 and target_driver.get("name") == "pose" and index is not None \
            and len(json.drivers()) == 1:
        target_driver["name"] = scene.nodes[index].name or f"joint_{index}"  # named as version 1's would be
    written = edit.save()
    if joint is None:
        kind = "abstract"
    elif swing:
        kind = f"swing of joint {index} ({scene.nodes[index].name}) about twist axis {axis['twist_axis']}"
    else:
        kind = f"joint {index} ({scene.nodes[index].name}) about {axis['rotation_axis']}"
    where = f", driver {target_driver.get('name')!r}" if json.version == 2 else ""
    return f"wrote {written}: axis {' and '.join(map(repr, names))} [{minimum:g}, {maximum:g}], {kind}{where}"


def axis_remove(path, name: str, *, out=None) -> str:
    """``psd axis remove``: refused while an example's pose names the axis; a swing axis goes with its other
    component (``NAME.x`` and ``NAME.y``; either name, or ``NAME``, removes both)."""
    edit = RigEdit(path, out=out)
    json = edit.json
    if name not in json.axis_names() and f"{name}.x" in json.axis_names():
        name = f"{name}.x"
    driver, axis = json.axis(name)
    names = [name]
    if axis.get("swing") is not None:
        names = [a.get("name") for a in driver["axes"] if isinstance(a, dict) and a.get("joint") == axis.get("joint")
                 and a.get("swing") is not None]
    users = [e.get("name") for e in driver["examples"] if isinstance(e, dict) and
             any(n in (e.get("pose") or {}) for n in names)]
    if users:
        raise PsdError(f"axis {name!r} is used by example(s) {', '.join(map(str, users))}: remove them first",
                       file=str(path), pointer="/extras/psd")
    driver["axes"] = [a for a in driver["axes"] if not (isinstance(a, dict) and a.get("name") in names)]
    return f"wrote {edit.save()}: axis {' and '.join(map(repr, names))} removed"


# ------------------------------------------------------------------------------------------------ drivers
def driver_list(path) -> str:
    """``psd driver list``: each driver with its axes, examples and solver."""
    from viewer import paths
    from viewer.io.rigs import load_rig

    rig = load_rig(paths.resolve_rig(str(path)))
    if rig.pose_space is None:
        raise PsdError("this file has no pose space (extras.psd)", file=rig.source, pointer="/extras/psd")
    lines = []
    for d, s in zip(rig.pose_space.drivers, rig.solvers):
        lines.append(f"driver {d.name}: {len(d.axes)} axes ({', '.join(a.name for a in d.axes) or 'none'}), "
                     f"{len(d.examples)} examples ({', '.join(e.name for e in d.examples) or 'none'}); "
                     f"solver {s.describe()}")
    return "\n".join(lines)


def driver_rename(path, name: str, new_name: str, *, out=None) -> str:
    """``psd driver rename``."""
    new_name = str(new_name).strip()
    if not new_name:
        raise PsdError("the driver needs a name (an empty NEW was given)")
    edit = RigEdit(path, out=out)
    json = edit.json
    json.existing_driver(name)
    if json.driver(new_name) is not None:
        raise PsdError(f"driver {new_name!r} exists already", file=str(path), pointer="/extras/psd")
    json.upgrade()
    json.driver(name)["name"] = new_name
    return f"wrote {edit.save()}: driver {name!r} is {new_name!r}"


def driver_remove(path, name: str, *, out=None) -> str:
    """``psd driver remove``: refused while examples use it (remove them first, as for an axis)."""
    edit = RigEdit(path, out=out)
    json = edit.json
    driver = json.existing_driver(name)
    users = [e.get("name") for e in driver["examples"] if isinstance(e, dict)]
    if users:
        raise PsdError(f"driver {name!r} has example(s) {', '.join(map(str, users))}: remove them first",
                       file=str(path), pointer="/extras/psd")
    if len(json.drivers()) == 1:
        raise PsdError(f"driver {name!r} is the rig's only one: remove its axes instead (psd axis remove)",
                       file=str(path), pointer="/extras/psd")
    json.upgrade()
    json.psd["drivers"] = [d for d in json.drivers() if d.get("name") != name]
    return f"wrote {edit.save()}: driver {name!r} removed with its axes"
