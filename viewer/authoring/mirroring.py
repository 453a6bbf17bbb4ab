"""``psd mirror``: each example on one side gets its mirror on the other — names through the side map, joint axes
through the plane (twist axes as rotation axes, swing axes as their two components), correctives through the vertex
symmetry map (across meshes too: a left sleeve onto a right one), helper joints' offsets through the plane — in the
mirror of its driver (``knee_L``'s driver gives ``knee_R``'s)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from viewer.authoring.document import RigEdit, Warn, add_target, node_index, pose_text
from viewer.authoring.examples import derived_normals, mesh_names, mesh_pieces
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


class VertexMirror:
    """The vertex symmetry map of a rig's deformed meshes: each mesh onto its mirror-named partner (``Arm.L`` onto
    ``Arm.R``) or, with no side in its name, onto itself — never across unrelated meshes, whose stored frames may
    overlap (RobotExpressive keeps every part near its own origin).

    A vertex reads the delta of the vertex at its mirror position; where none lies within
    :data:`~viewer.core.symmetry.MATCH_TOLERANCE` (a mesh that is not vertex-exact symmetric), the deltas
    interpolated at the closest point of the partner's surface within
    :data:`~viewer.core.symmetry.SURFACE_TOLERANCE` of the diagonal; else zero, and the notes say how many.

    A mesh pair is matched in its stored (pre-skinning) frames first: a rig whose sided meshes are stored as mirror
    images maps there even where its rest pose is not symmetric. Where the rest-skinned positions match more (meshes
    stored in frames that are not mirror images, rigid parts placed by their nodes), the pair is matched at rest in
    world space and its deltas go through each vertex's rest frame (:func:`viewer.core.symmetry.mirror_deltas`
    with ``frames``). A one-mesh rig whose stored frame is symmetric maps as before.
    """

    def __init__(self, rig, plane: str, mirror_name):
        import scipy.sparse

        self.plane, self._rig = plane, rig
        self.pieces = mesh_pieces(rig)
        self.names = mesh_names(rig) if len(self.pieces) > 1 else [""]
        self._frames = self._rest = None
        positions = np.asarray(rig.geometry.positions, np.float64)
        triangles = np.asarray(rig.geometry.indices, np.int64).reshape(-1, 3)
        rows, self.world_pieces, self.matches = [], [], []
        for k, piece in enumerate(self.pieces):
            partner = self.names.index(mirror_name(self.names[k])) if mirror_name(self.names[k]) in self.names else k
            other = self.pieces[partner]
            own = triangles[(triangles >= other.start).all(1) & (triangles < other.stop).all(1)] - other.start
            found = self._match(positions, piece, other, own)
            if found.unmatched or found.surface:
                if len(self.pieces) > 1 or self._frame_is_not_identity():
                    world = self._match(self._rest_positions(), piece, other, own)
                    if (world.exact, world.exact + world.surface) > (found.exact, found.exact + found.surface):
                        found = world
                        self.world_pieces.append(k)
            block = found.matrix.tocoo()
            rows.append((block.row + piece.start, block.col + other.start, block.data))
            self.matches.append(found)
        r, c, v = (np.concatenate(x) for x in zip(*rows))
        self.matrix = scipy.sparse.csr_matrix((v, (r, c)), shape=(len(positions), len(positions)))

    def _match(self, points: np.ndarray, piece: slice, other: slice, triangles: np.ndarray):
        from viewer.core import symmetry

        diagonal = symmetry.bbox_diagonal(np.concatenate([points[piece], points[other]])) or 1.0
        found = symmetry.mirror_weights(points[piece], points[other], triangles, self.plane,
                                        symmetry.MATCH_TOLERANCE * diagonal, symmetry.SURFACE_TOLERANCE * diagonal)
        found.farthest /= diagonal  # reported as a fraction of the diagonal
        return found

    def _skin(self) -> np.ndarray:
        """Each vertex's rest skinning matrix ``(V, 4, 4)`` (the rig at its rest pose, correctives off)."""
        from viewer.core import skinning

        if self._frames is None:
            rig = self._rig
            frame = rig.frame_inputs()
            if frame.bone_texels is None:
                self._frames = np.broadcast_to(np.asarray(frame.model_matrix, np.float64),
                                               (rig.vertex_count, 4, 4))
            else:
                static = rig.static_inputs(normals=False)
                self._frames = skinning.blend_skin_matrix(static.joints, static.weights,
                                                          frame.bone_texels).astype(np.float64)
        return self._frames

    def _rest_positions(self) -> np.ndarray:
        if self._rest is None:
            m = self._skin()
            p = np.asarray(self._rig.geometry.positions, np.float64)
            self._rest = np.einsum("vij,vj->vi", m[:, :3, :3], p) + m[:, :3, 3]
        return self._rest

    def _frame_is_not_identity(self) -> bool:
        return not np.allclose(self._skin(), np.eye(4), atol=1e-6)

    def deltas(self, deltas: np.ndarray) -> np.ndarray:
        """The mirror of ``deltas`` ``(V, 3)``: each vertex reads its mirror's delta through the plane (in the frame
        its pair was matched in); zero where it has no mirror."""
        from viewer.core import symmetry

        out = symmetry.mirror_deltas(deltas, self.matrix, self.plane)
        if self.world_pieces:
            through = symmetry.mirror_deltas(deltas, self.matrix, self.plane, frames=self._skin()[:, :3, :3])
            for k in self.world_pieces:
                out[self.pieces[k]] = through[self.pieces[k]]
        return out

    def notes(self) -> list[str]:
        """What the map could not match exactly: vertices read off the mirror side's surface, and vertices with no
        mirror (their mirrored deltas are zero)."""
        from viewer.core import symmetry

        out = []
        exact = f"within {symmetry.MATCH_TOLERANCE:g} of the bounding-box diagonal"
        for name, found, piece in zip(self.names, self.matches, self.pieces):
            total = piece.stop - piece.start
            where = f"{name}: " if name else ""
            if found.surface:
                out.append(f"{where}{found.surface} of {total} vertices have no mirror vertex {exact}; they read the "
                           f"deltas at their mirror position on the other side's surface (at most "
                           f"{100 * found.farthest:.2g}% of the diagonal from it)")
            if found.unmatched:
                out.append(f"{where}{found.unmatched} of {total} vertices have no mirror within "
                           f"{symmetry.SURFACE_TOLERANCE:g} of the bounding-box diagonal; their mirrored deltas are "
                           "zero")
        return out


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
    edit.require_solvable("mend it first (psd info shows the same): mirroring copies its examples as they are")
    say = warn or (lambda text: None)
    m = _Plane(rig, plane, tuple(maps) + symmetry.DEFAULT_MAP)
    vertices = VertexMirror(rig, plane, m.name)
    for line in vertices.notes():
        say(line)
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
            delta = vertices.deltas(rig.geometry.targets[list(e.targets)].sum(axis=0)).astype(np.float32)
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
