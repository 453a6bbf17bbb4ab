"""``psd mirror``: each example on one side gets its mirror on the other — names through the side map, joint axes
through the plane, correctives through the vertex symmetry map."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from viewer.authoring.document import Warn, add_target, deformed_mesh, node_index, open_document, pose_space_json, pose_text
from viewer.authoring.examples import derived_normals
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

    def _world_axis(self, axis) -> np.ndarray:
        a = self.world[axis.joint][:3, :3] @ np.asarray(axis.rotation_axis, np.float64)
        return a / np.linalg.norm(a)

    def unsided_value(self, a_name: str, v: float) -> tuple[float | None, str]:
        """The value of an axis that mirrors onto itself (no side in its name): an abstract axis keeps it; a joint
        axis on a joint of the plane (a spine) keeps it when the reflected rotation axis is the same and negates it
        when it is opposite (a twist); otherwise there is no mirrored value (None, why)."""
        from viewer.core import symmetry

        src = self.ps.axis(a_name)
        if src.joint is None:
            return v, ""
        joint = self.scene.nodes[src.joint].name or ""
        if self.name(joint) != joint:
            return None, (f"axis {a_name!r} turns a sided joint ({joint}) but has no side in its name: rename it "
                          "(e.g. knee_L) so that its mirror axis can be named")
        a_world = self._world_axis(src)
        cos = float(a_world @ symmetry.reflect_axial(a_world, self.plane))
        if cos > 1 - 1e-6:
            return v, ""
        if cos < -1 + 1e-6:
            if src.min <= -v <= src.max:
                return -v, ""
            return None, (f"its mirror is {a_name}={-v:g} (the {self.plane} plane reverses the rotation of {joint}), "
                          f"outside the axis range [{src.min:g}, {src.max:g}]")
        return None, (f"axis {a_name!r} turns {joint} about an axis that the {self.plane} plane maps onto neither "
                      "itself nor its opposite")

    def pose(self, example) -> tuple[dict[str, float], str]:
        """The mirrored pose of ``example`` (axis names through the side map), or ``({}, why not)``."""
        out = {}
        for a, v in example.pose.items():
            mirrored_axis = self.name(a)
            value, why = (v, "") if mirrored_axis != a else self.unsided_value(a, v)
            if value is None:
                return {}, why
            out[mirrored_axis] = value
        return out, ""

    def example_name(self, name: str) -> str:
        """The mirror's name: through the side map, else with :data:`MIRRORED` added (or removed, mirroring back)."""
        new = self.name(name)
        if new != name:
            return new
        return name[:-len(MIRRORED)] if name.endswith(MIRRORED) and len(name) > len(MIRRORED) else name + MIRRORED

    def axis(self, a_name: str, example) -> dict:
        """The ``extras.psd`` axis ``a_name``: the mirror of the axis of ``example`` that maps onto it."""
        from viewer.core import symmetry

        src = self.ps.axis(next(k for k in example.pose if self.name(k) == a_name))
        axis = {"name": a_name, "min": src.min, "max": src.max, "default": src.default}
        if src.joint is not None:
            other = node_index(self.scene, self.name(self.scene.nodes[src.joint].name or ""))
            a_local = np.linalg.solve(self.world[other][:3, :3],
                                      symmetry.reflect_axial(self._world_axis(src), self.plane))
            axis.update(joint=other, rotation_axis=[float(x) for x in a_local / np.linalg.norm(a_local)])
        return axis


def mirror(path, *, plane: str = "x", maps: Sequence[tuple[str, str]] = (), out=None, warn: Warn | None = None) -> str:
    """``psd mirror``: for each example on one side, its mirror on the other (names through the map, joint axes
    through the plane, correctives through the vertex symmetry map)."""
    from viewer.core import symmetry
    from viewer.io.rigs import load_rig

    if plane not in symmetry.PLANES:
        raise PsdError(f"--plane {plane!r}: expected x, y or z")
    rig = load_rig(str(path))
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("this rig has no examples to mirror", file=str(path), pointer="/extras/psd/examples")
    say = warn or (lambda text: None)
    mapping, unmatched = symmetry.symmetry_map(rig.geometry.positions, plane)
    if unmatched:
        say(f"{unmatched} of {rig.vertex_count} vertices have no mirror vertex within "
            f"{symmetry.MATCH_TOLERANCE:g} of the bounding-box diagonal; their mirrored deltas are zero")
    m = _Plane(rig, plane, tuple(maps) + symmetry.DEFAULT_MAP)
    ps = rig.pose_space
    doc = open_document(path)
    psd = pose_space_json(doc, rig.scene, create=False)
    mesh_index = deformed_mesh(doc, psd)
    axis_names = [a.name for a in ps.axes]
    added, skipped, own = [], [], []
    taken = {x.name: ps.complete(dict(x.pose)) for x in ps.examples}  # example poses, to find existing mirrors
    for e in ps.examples:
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
        if new_name in rig.example_names or any(x.get("name") == new_name for x in psd["examples"]):
            skipped.append(new_name)
            continue
        if all(a in ps.axis_names for a in new_pose):
            full = ps.complete(new_pose)
            there = next((n for n, p in taken.items() if p == full), None)
            if there is not None:  # e.g. the mirror of twist=+90 on a centre joint is the twist=-90 example
                skipped.append(f"{new_name} (= {there}, at its pose)")
                continue
            taken[new_name] = full
        for a_name in new_pose:
            if a_name not in axis_names:
                psd["axes"].append(m.axis(a_name, e))
                axis_names.append(a_name)
        delta = symmetry.mirror_deltas(rig.geometry.targets[e.target], mapping, plane).astype(np.float32)
        target = add_target(doc, mesh_index, new_name, delta, derived_normals(rig, delta))
        psd["examples"].append({"name": new_name, "target": target, "pose": new_pose})
        added.append(new_name)
    own_note = f"; its own mirror (the pose maps onto itself): {', '.join(own)}" if own else ""
    if not added:
        return "nothing to mirror" + (f" (mirrors exist already: {', '.join(skipped)})" if skipped else "") + own_note

    def check(probe: Path) -> None:
        load_rig(str(probe)).solved

    written = doc.save(out, check=check)
    return f"wrote {written}: mirrored {', '.join(added)}" + (f"; kept existing {', '.join(skipped)}" if skipped
                                                              else "") + own_note
