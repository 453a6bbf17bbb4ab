"""Loading a rig: a glTF file (``viewer.io.gltf``) plus its ``extras.psd`` pose space (``viewer.io.rig_format``)
into a :class:`viewer.core.rig.Rig`."""

from __future__ import annotations

from viewer.core.posespace import SolverSettings
from viewer.core.rig import Rig
from viewer.core.model import Scene
from viewer.errors import PsdError
from viewer.io.gltf import Limits, load_scene
from viewer.io.rig_format import default_mesh_node, field_pointer, parse_pose_space, pose_space_location


def load_rig(path, *, solver: SolverSettings | None = None, limits: Limits | None = None,
             whole_scene: bool = False, editable: bool = False) -> Rig:
    """Load a rig (or a plain glTF) from ``path``; ``whole_scene`` previews every mesh of a plain glTF; ``editable``
    lets its morph targets be replaced in memory (``Rig.replace_target``, the viewer's live link)."""
    return rig_from_scene(load_scene(path, limits=limits, editable=editable), solver=solver, whole_scene=whole_scene)


def rig_from_scene(scene: Scene, *, solver: SolverSettings | None = None, whole_scene: bool = False) -> Rig:
    """The rig of an already loaded scene: its ``extras.psd`` pose space, or (a plain glTF) its first skinned or
    morphed mesh node — or, with ``whole_scene``, all its mesh nodes. Raises PsdError when there is no mesh."""
    pose_space, warnings = parse_pose_space(scene)
    if pose_space is not None:
        mesh_node = pose_space.mesh_node
    else:
        mesh_node = default_mesh_node(scene)
        if mesh_node is None:
            raise PsdError("the file has no mesh to deform", file=scene.source, pointer="/nodes")
    where = pose_space_location(scene) or ()
    return Rig(scene, pose_space, mesh_node, solver=solver, warnings=list(scene.warnings) + warnings,
               whole_scene=whole_scene, locate_field=lambda field: field_pointer(field, where))
