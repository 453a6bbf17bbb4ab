"""``psd mirror``: each example on one side gets its mirror on the other — names through the side map, joint axes
through the plane (twist axes as rotation axes, swing axes as their two components), correctives through the vertex
symmetry map (across meshes too: a left sleeve onto a right one), helper joints' offsets through the plane — in the
mirror of its driver (``knee_L``'s driver gives ``knee_R``'s)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from viewer.authoring.document import RigEdit, Warn, add_target, node_index, pose_text
from viewer.authoring.examples import mesh_pieces, derived_normals
from viewer.errors import PsdError

MIRRORED = "_mirrored"  # the suffix of a mirrored example whose name says no side


class _Plane:
    """A rig and its mirror plane: what mirroring needs to know about each axis and example."""

    def __init__(self, rig, plane: str, pairs: Sequence[tuple[str, str]]):
        from viewer.core import skeleton

        self.rig, self.plane, self.pairs = rig, plane, tuple(pairs)
        self.ps = rig.pose_space
        self.scene = rig.scene
        self.world = skeleton.world_matrices(self.scene, skeleton.local_matrices(self.scene))

    def name(self, text: str) -> str:
        from viewer.core import symmetry

        return symmetry.mirror_name(text, self.pairs)

    def _world(self, joint: int, local) -> np.ndarray:
        return self.world[joint][:3, :3] @ np.asarray(local, np.float64)

    def _local(self, joint: int, world) -> np.ndarray:
        return np.linalg.solve(self.world[joint][:3, :3], np.asarray(world, np.float64))

    def _axial(self, v) -> np.ndarray:
        from viewer.core import symmetry

        return symmetry.reflect_axial(np.asarray(v, np.float64), self.plane)

    def _unit(self, v) -> np.ndarray:
        return np.asarray(v, np.float64) / np.linalg.norm(v)

    def mirror_joint(self, joint: int) -> int:
        return node_index(self.scene, self.name(self.scene.nodes[joint].name or ""))

    def unsided_value(self, a_name: str, v: float) -> tuple[float | None, str]:
        """The value of a twist or abstract axis that mirrors onto itself (no side in its name): an abstract axis
        keeps it; a joint axis on a joint of the plane (a spine) keeps it when the reflected rotation axis is the
        same and negates it when it is opposite (a twist); otherwise there is no mirrored value (None, why)."""
        src = self.ps.axis(a_name)
        if src.joint is None:
            return v, ""
        joint = self.scene.nodes[src.joint].name or ""
        if self.name(joint) != joint:
            return None, (f"axis {a_name!r} turns a sided joint ({joint}) but has no side in its name: rename it "
                          "(e.g. knee_L) so that its mirror axis can be named")
        if src.kind == "swing":
            return None, f"swing axis {a_name!r} of a joint on the plane ({joint}) has no mirrored value"
        a_world = self._unit(self._world(src.joint, src.rotation_axis))
        cos = float(a_world @ self._axial(a_world))
        if cos > 1 - 1e-6:
            return v, ""
        if cos < -1 + 1e-6:
            if src.min <= -v <= src.max:
                return -v, ""
            return None, (f"its mirror is {a_name}={-v:g} (the {self.plane} plane reverses the rotation of {joint}), "
                          f"outside the axis range [{src.min:g}, {src.max:g}]")
        return None, (f"axis {a_name!r} turns {joint} about an axis that the {self.plane} plane maps onto neither "
                      "itself nor its opposite")

    def mirrored_twist_axis(self, src) -> np.ndarray:
        """The target joint's local twist axis of swing axis ``src`` (the bone direction through the plane)."""
        return self._unit(self._local(self.mirror_joint(src.joint), self._axial(self._world(src.joint,
                                                                                             src.twist_axis))))

    def swing_values(self, joint: int, values: dict[str, float]) -> tuple[int, dict[str, float]]:
        """The mirrored joint and its swing components (``{"x": ., "y": .}``, degrees) of a swing ``values``."""
        from viewer.core.posing import swing_basis

        src = next(a for a in self.ps.axes if a.joint == joint and a.kind == "swing")
        _t, b1, b2 = swing_basis(src.twist_axis)
        s_world = self._world(joint, values.get("x", 0.0) * b1 + values.get("y", 0.0) * b2)
        target = self.mirror_joint(joint)
        s_target = self._local(target, self._axial(s_world))
        existing = [a.twist_axis for a in self.ps.axes if a.joint == target and a.kind == "swing"]  # its basis
        _t2, c1, c2 = swing_basis(existing[0] if existing else self.mirrored_twist_axis(src))
        return target, {"x": float(s_target @ c1), "y": float(s_target @ c2)}

    def pose(self, example) -> tuple[dict[str, float], str]:
        """The mirrored pose of ``example`` (axis names through the side map), or ``({}, why not)``."""
        out: dict[str, float] = {}
        swings: dict[int, dict[str, float]] = {}
        names: dict[tuple[int, str], str] = {}
        for a, v in example.pose.items():
            axis = self.ps.axis(a)
            if axis.kind == "swing":
                swings.setdefault(axis.joint, {})[axis.swing] = v
                names[(axis.joint, axis.swing)] = a
                continue
            mirrored_axis = self.name(a)
            value, why = (v, "") if mirrored_axis != a else self.unsided_value(a, v)
            if value is None:
                return {}, why
            out[mirrored_axis] = value
        for joint, values in swings.items():
            if self.name(self.scene.nodes[joint].name or "") == (self.scene.nodes[joint].name or ""):
                return {}, f"the swing of {self.scene.nodes[joint].name} (a joint on the plane) is not mirrored"
            _target, mirrored = self.swing_values(joint, values)
            for component in ("x", "y"):
                src_name = names.get((joint, component)) or next(
                    a.name for a in self.ps.axes if a.joint == joint and a.swing == component)
                out[self.name(src_name)] = mirrored[component]
        return out, ""

    def example_name(self, name: str) -> str:
        """The mirror's name: through the side map, else with :data:`MIRRORED` added (or removed, mirroring back)."""
        new = self.name(name)
        if new != name:
            return new
        return name[:-len(MIRRORED)] if name.endswith(MIRRORED) and len(name) > len(MIRRORED) else name + MIRRORED

    def axis(self, a_name: str, example) -> dict:
        """The ``extras.psd`` axis ``a_name``: the mirror of the axis of ``example`` (or of its joint) that maps onto
        it."""
        src = next((self.ps.axis(k) for k in example.pose if self.name(k) == a_name), None)
        if src is None:  # the other component of a swing the example names one of
            src = next(a for a in self.ps.axes if self.name(a.name) == a_name)
        axis = {"name": a_name, "min": src.min, "max": src.max, "default": src.default}
        if src.joint is not None:
            other = self.mirror_joint(src.joint)
            axis["joint"] = other
            if src.kind == "swing":
                lo, hi = src.min, src.max
                axis.update(min=min(lo, -hi), max=max(hi, -lo), swing=src.swing,
                            twist_axis=[float(x) for x in self.mirrored_twist_axis(src)])
            else:
                a_local = self._local(other, self._axial(self._world(src.joint, src.rotation_axis)))
                axis["rotation_axis"] = [float(x) for x in self._unit(a_local)]
        return axis

    def helpers(self, example) -> list[dict]:
        """The example's helper-joint offsets through the plane, on the mirrored helper joints."""
        from viewer.core import transforms

        out = []
        for h in example.helpers:
            target = self.mirror_joint(h.joint)
            m = np.diag([-1.0 if i == "xyz".index(self.plane) else 1.0 for i in range(3)])
            r_src, r_tgt = self.world[h.joint][:3, :3], self.world[target][:3, :3]
            rot = transforms.quat_to_matrix(np.asarray(h.rotation, np.float64))[:3, :3]
            mirrored = r_tgt.T @ (m @ (r_src @ rot @ r_src.T) @ m) @ r_tgt
            q = transforms.matrix_to_quat(np.pad(mirrored, ((0, 1), (0, 1))) + np.diag([0, 0, 0, 1.0]))
            parent_src = self._parent_rotation(h.joint)
            parent_tgt = self._parent_rotation(target)
            t = parent_tgt.T @ (m @ (parent_src @ np.asarray(h.translation, np.float64)))
            entry = {"joint": target, "rotation": [float(x) for x in q], "translation": [float(x) for x in t]}
            if self.scene.nodes[target].name:
                entry["joint_name"] = self.scene.nodes[target].name
            out.append(entry)
        return out

    def _parent_rotation(self, joint: int) -> np.ndarray:
        parents = [i for i, n in enumerate(self.scene.nodes) if joint in n.children]
        return self.world[parents[0]][:3, :3] if parents else np.eye(3)


def mirror(path, *, plane: str = "x", maps: Sequence[tuple[str, str]] = (), out=None, warn: Warn | None = None) -> str:
    """``psd mirror``: for each example on one side, its mirror on the other (names through the map, joint axes
    through the plane, correctives through the vertex symmetry map), in the mirror of its driver."""
    from viewer.core import symmetry

    if plane not in symmetry.PLANES:
        raise PsdError(f"--plane {plane!r}: expected x, y or z")
    edit = RigEdit(path, out=out)
    rig, json = edit.rig, edit.json
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("this rig has no examples to mirror", file=str(path), pointer="/extras/psd")
    say = warn or (lambda text: None)
    mapping, unmatched = symmetry.symmetry_map(rig.geometry.positions, plane)
    if unmatched:
        say(f"{unmatched} of {rig.vertex_count} vertices have no mirror vertex within "
            f"{symmetry.MATCH_TOLERANCE:g} of the bounding-box diagonal; their mirrored deltas are zero")
    m = _Plane(rig, plane, tuple(maps) + symmetry.DEFAULT_MAP)
    ps = rig.pose_space
    pieces = mesh_pieces(rig)
    added, skipped, own = [], [], []
    taken = {x.name: ps.complete(dict(x.pose)) for x in ps.examples}  # example poses, to find existing mirrors
    for d_index, driver in enumerate(ps.drivers):
        for e in driver.examples:
            new_pose, why = m.pose(e)
            if why:
                say(f"example {e.name!r} not mirrored: {why}")
                continue
            if new_pose == dict(e.pose):
                if m.name(e.name) == e.name:
                    own.append(e.name)  # its pose maps onto itself (an abstract expression, a spine bend)
                else:
                    say(f"example {e.name!r}: its mirror {m.name(e.name)!r} would sit at the same pose "
                        f"({pose_text(new_pose)}): none of its axes has a mirrored name (e.g. smile_L / smile_R); not "
                        "mirrored")
                continue
            new_name = m.example_name(e.name)
            if new_name in json.example_names():
                skipped.append(new_name)
                continue
            if all(a in ps.axis_names for a in new_pose):
                full = ps.complete(new_pose)
                there = next((n for n, p in taken.items() if p == full), None)
                if there is not None:  # e.g. the mirror of twist=+90 on a centre joint is the twist=-90 example
                    skipped.append(f"{new_name} (= {there}, at its pose)")
                    continue
                taken[new_name] = full
            target_driver = _mirror_driver(json, m, driver.name, d_index, new_pose, e)
            for a_name in new_pose:
                if a_name not in json.axis_names():
                    entry = m.axis(a_name, e)
                    if json.version == 2:
                        json.name_joint(entry)
                    target_driver["axes"].append(entry)
            delta = symmetry.mirror_deltas(rig.geometry.targets[list(e.targets)].sum(axis=0), mapping,
                                           plane).astype(np.float32)
            normals = derived_normals(rig, delta)
            moved = [k for k, piece in enumerate(pieces) if np.any(delta[piece] != 0)] or [0]
            targets = [(k, add_target(edit.doc, json.mesh_of(k), new_name, delta[pieces[k]], normals[pieces[k]]))
                       for k in moved]
            example = {"name": new_name, "pose": new_pose}
            if e.helpers:
                json.upgrade()
                example["helpers"] = m.helpers(e)
            json.set_targets(example, targets)
            (json.driver(target_driver.get("name")) or target_driver)["examples"].append(example)
            added.append(new_name)
    own_note = f"; its own mirror (the pose maps onto itself): {', '.join(own)}" if own else ""
    if not added:
        return "nothing to mirror" + (f" (mirrors exist already: {', '.join(skipped)})" if skipped else "") + own_note
    written = edit.save()
    return f"wrote {written}: mirrored {', '.join(added)}" + (f"; kept existing {', '.join(skipped)}" if skipped
                                                              else "") + own_note


def _mirror_driver(json, m: _Plane, name: str, index: int, new_pose: dict, example) -> dict:
    """The driver the mirror of ``example`` (of driver ``name``) goes in: the driver of its axes when they exist,
    else the mirror of its driver (made when new: ``knee_L``'s driver gives ``knee_R``'s), else its own."""
    existing = [json.axis(a)[0] for a in new_pose if a in json.axis_names()]
    if existing:
        return existing[0]
    if json.version == 1:
        source_name = json._v1_driver_name()
        mirrored = m.name(source_name)
        if mirrored == source_name:
            return json.drivers()[0]  # a centre driver: the mirror lives beside its original
        json.upgrade()
    else:
        source_name = json.drivers()[index].get("name")
        mirrored = m.name(source_name)
        if mirrored == source_name:
            return json.drivers()[index]
    return json.driver(mirrored) or json.new_driver(mirrored, dict(json.drivers()[index].get("solver") or {}))
