"""The scene model: what a loaded glTF file is, as plain numpy data.

The loader (``viewer.io.gltf``) is the only producer; everything else reads it. All arrays are validated at
load time (finite, in range, consistent counts), so the math never re-checks them per frame.

Conventions (CONVENTIONS.md): matrices are ``(4, 4)`` for column vectors, quaternions ``[x, y, z, w]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field

import numpy as np

from viewer.errors import PsdWarning


@dataclasses.dataclass
class Node:
    """A glTF node.

    ``matrix`` is set when the file gave one (then TRS are its decomposition and are used for animation only if
    the file animates it, which the spec forbids); otherwise the local matrix is ``T @ R @ S``.
    """

    name: str
    parent: int = -1
    children: list[int] = field(default_factory=list)
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) float64
    rotation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))  # (4,) xyzw float64
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))  # (3,) float64
    matrix: np.ndarray | None = None  # (4, 4) float64, column vectors
    mesh: int | None = None
    skin: int | None = None
    weights: np.ndarray | None = None  # (T,) float64 morph weights overriding mesh.weights


@dataclasses.dataclass
class MorphTarget:
    """Deltas of one morph target on one primitive, in the rest frame. ``normal`` may be None. ``largest``: the
    largest magnitude of a component of ``position`` where the loader knows it (its range check found it), None
    otherwise; it bounds what the target moves a vertex without another pass over the deltas."""

    position: np.ndarray  # (V, 3) float32
    normal: np.ndarray | None = None  # (V, 3) float32
    largest: float | None = None


@dataclasses.dataclass
class Primitive:
    """One triangle primitive. Other modes are triangulated by the loader (strips, fans) or kept as points/lines
    with ``indices`` describing triangles only (empty for point/line primitives)."""

    positions: np.ndarray  # (V, 3) float32
    normals: np.ndarray | None  # (V, 3) float32, unit; None when the file has none (derive them)
    indices: np.ndarray  # (T, 3) uint32 triangles into this primitive's vertices
    joints: np.ndarray | None = None  # (V, K) uint16 indices into skin.joints, K = 4 per JOINTS_n set
    weights: np.ndarray | None = None  # (V, K) float32, rows sum to 1 (renormalised at load with a warning)
    targets: list[MorphTarget] = field(default_factory=list)
    material: int | None = None
    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    colors: np.ndarray | None = None  # (V, 4) float32 COLOR_0 (linear, alpha 1 for VEC3), multiplies base_color
    texcoords: np.ndarray | None = None  # (V, 2) float32, the set the base-colour texture reads (its texCoord)
    texture: int | None = None  # index into Scene.textures of the base-colour texture, None when untextured


@dataclasses.dataclass
class Texture:
    """A decoded base-colour texture with its sampler (glTF ``textures[i]`` → ``images`` + ``samplers``)."""

    image: np.ndarray  # (H, W, 4) uint8 RGBA, sRGB-encoded colour, top row first (as glTF's UV origin)
    wrap_s: int = 10497  # REPEAT (33071 CLAMP_TO_EDGE, 33648 MIRRORED_REPEAT)
    wrap_t: int = 10497
    mag_filter: int = 9729  # LINEAR (9728 NEAREST)
    min_filter: int = 9987  # LINEAR_MIPMAP_LINEAR
    name: str = ""


@dataclasses.dataclass
class Mesh:
    name: str
    primitives: list[Primitive]
    weights: np.ndarray  # (T,) float64 default morph weights (zeros when absent)
    target_names: list[str]  # (T,) from mesh.extras.targetNames, else "target_<i>"


@dataclasses.dataclass
class Skin:
    name: str
    joints: list[int]  # node indices
    inverse_bind_matrices: np.ndarray  # (J, 4, 4) float64, identity when absent
    skeleton: int | None = None


@dataclasses.dataclass
class Channel:
    """One animation channel, already joined with its sampler."""

    node: int
    path: str  # "translation" | "rotation" | "scale" | "weights"
    interpolation: str  # "STEP" | "LINEAR" | "CUBICSPLINE"
    times: np.ndarray  # (K,) float64, strictly increasing
    values: np.ndarray  # (K, C) float64 or (3K, C) for CUBICSPLINE (in-tangent, value, out-tangent per key);
    #                     C = 3 (T, S), 4 (R), T (weights)


@dataclasses.dataclass
class Animation:
    name: str
    channels: list[Channel]

    @property
    def duration(self) -> float:
        return max((float(c.times[-1]) for c in self.channels if len(c.times)), default=0.0)


@dataclasses.dataclass
class Scene:
    """A loaded glTF file.

    ``roots`` are the nodes of the default scene (or every parentless node when the file has no scene).
    ``extras`` is the root object's ``extras`` (the rig format lives in ``extras["psd"]``); ``scene_extras`` the
    default scene's (where the rig format is read when the root has none: Blender's exporter drops the root's).
    ``warnings`` lists what the loader fixed or ignored.
    """

    source: str
    nodes: list[Node]
    meshes: list[Mesh]
    skins: list[Skin]
    animations: list[Animation]
    roots: list[int]
    extras: dict = field(default_factory=dict)
    warnings: list[PsdWarning] = field(default_factory=list)
    textures: list[Texture] = field(default_factory=list)  # the base-colour textures primitives use
    scene_extras: dict = field(default_factory=dict)  # the default scene's ``extras`` (Blender keeps these)
    scene_index: int = 0  # the default scene's index (where scene_extras are)

    def mesh_nodes(self) -> list[int]:
        """Indices of nodes carrying a mesh, in file order."""
        return [i for i, n in enumerate(self.nodes) if n.mesh is not None]
