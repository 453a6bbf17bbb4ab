"""A posable rig: a loaded scene, its deformed mesh, its pose space and the solved correctives.

``Rig`` turns a pose (axis values, an example, an animation time, morph weights) into the two arrays of
``viewer.core.frame``: :class:`StaticInputs` (the solve, uploaded once) and :class:`FrameInputs` (bone matrices and
activations, per pose). :meth:`Rig.deform` runs them through ``deform_cpu``; the GPU renderer runs the same inputs
through the vertex shader.

Modes
-----
``ssd``    skinning only (no shapes).
``blend``  plain shape interpolation: morph targets × weights (``--weights``, else the file's weights), then skinning.
``psd``    pose-space correctives interpolated over the pose space (rbf, weighted rbf or shepard), then skinning.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from viewer.core import animation as animation_sampling
from viewer.core import deform, geometry, rbf, scene_mesh, shepard, skeleton, transforms, wpsd
from viewer.core.frame import ACTIVATION_UNIFORM, ACTIVATION_WEIGHTED, FrameInputs, StaticInputs, WeightedParams
from viewer.core.model import Scene
from viewer.core.posespace import PoseSpace, SolverSettings
from viewer.errors import PsdError, PsdWarning

MODES = ("ssd", "blend", "psd")

#: An example closer than this to the default pose (normalised units) *is* the default pose, so the implicit
#: zero-displacement example is not added (it would duplicate it).
IMPLICIT_DEFAULT_TOLERANCE = 1e-9

IMPLICIT_DEFAULT_NAME = "(default pose)"


@dataclasses.dataclass
class MeshGeometry:
    """The deformed mesh node's primitives, concatenated in file order."""

    positions: np.ndarray  # (V, 3) float32 rest
    normals: np.ndarray  # (V, 3) float32 rest (derived when the file has none)
    indices: np.ndarray  # (T, 3) uint32
    joints: np.ndarray | None  # (V, K) uint16
    weights: np.ndarray | None  # (V, K) float32
    targets: np.ndarray  # (n_targets, V, 3) float32 POSITION deltas
    target_normals: np.ndarray  # (n_targets, V, 3) float32 NORMAL deltas (derived when absent)
    target_names: list[str]
    base_color: np.ndarray  # (V, 4) float32
    primitive_offsets: list[int]  # first vertex of each primitive


@dataclasses.dataclass
class Solve:
    """Result of solving the pose space once (or the trivial 'solve' of the other modes)."""

    coefficients: np.ndarray  # (V, C, 3) float32
    normal_coefficients: np.ndarray | None  # (V, C, 3) float32
    names: list[str]  # one per kernel basis function (examples, maybe the implicit default)
    centers: np.ndarray  # (N, A) float64 normalised example poses (after adding the implicit default)
    settings: SolverSettings  # with sigma resolved to a number
    rbf_solution: rbf.RbfSolution | None = None  # plain RBF (also used for the activation plot of weighted PSD)
    weighted: WeightedParams | None = None
    diagnostics: rbf.SolveDiagnostics | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)


def derived_normal_deltas(positions, indices, deltas) -> np.ndarray:
    """Normal deltas of each shape: normals of the displaced mesh minus the rest normals (same derivation both)."""
    base = geometry.vertex_normals(positions, indices)
    out = np.empty_like(deltas, dtype=np.float32)
    for k, d in enumerate(deltas):
        out[k] = geometry.vertex_normals(positions + d, indices) - base
    return out


def _vertex_major(per_shape: np.ndarray) -> np.ndarray:
    """``(K, V, 3)`` per-shape deltas as ``(V, K, 3) float32`` coefficients, vertex-major (CONVENTIONS.md)."""
    return np.ascontiguousarray(np.asarray(per_shape, np.float32).transpose(1, 0, 2))


def collect_geometry(scene: Scene, mesh_node: int) -> tuple[MeshGeometry, list[PsdWarning]]:
    """Concatenate the mesh node's primitives (file order) into one vertex set."""
    node = scene.nodes[mesh_node]
    mesh = scene.meshes[node.mesh]
    warnings: list[PsdWarning] = []
    skinned = node.skin is not None
    pos, nrm, idx, jnt, wgt, col = [], [], [], [], [], []
    n_targets = len(mesh.primitives[0].targets) if mesh.primitives else 0
    tpos = [[] for _ in range(n_targets)]
    tnrm = [[] for _ in range(n_targets)]
    has_target_normals = all(t.normal is not None for p in mesh.primitives for t in p.targets)
    offsets, offset = [], 0
    for p in mesh.primitives:
        v = len(p.positions)
        offsets.append(offset)
        pos.append(p.positions)
        nrm.append(p.normals if p.normals is not None else geometry.vertex_normals(p.positions, p.indices))
        idx.append(p.indices.astype(np.uint32) + np.uint32(offset))
        if skinned:
            if p.joints is None:
                warnings.append(PsdWarning("PRIMITIVE_NOT_SKINNED", f"a primitive of mesh {node.mesh} has no "
                                           f"JOINTS_0/WEIGHTS_0; its {v} vertices follow joint 0"))
                j = np.zeros((v, 4), np.uint16)
                w = np.zeros((v, 4), np.float32)
                w[:, 0] = 1
            else:
                j, w = p.joints, p.weights
            jnt.append(j)
            wgt.append(w)
        col.append(np.tile(np.asarray(p.base_color, np.float32), (v, 1)))
        for k, t in enumerate(p.targets):
            tpos[k].append(t.position)
            if has_target_normals:
                tnrm[k].append(t.normal)
        offset += v
    positions = np.concatenate(pos).astype(np.float32)
    normals = np.concatenate(nrm).astype(np.float32)
    indices = np.concatenate(idx) if idx else np.zeros((0, 3), np.uint32)
    if skinned:
        k_max = max(a.shape[1] for a in jnt)
        jnt = [np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in jnt]
        wgt = [np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in wgt]
    targets = (np.stack([np.concatenate(t) for t in tpos]).astype(np.float32) if n_targets
               else np.zeros((0, len(positions), 3), np.float32))
    if n_targets and has_target_normals:
        target_normals = np.stack([np.concatenate(t) for t in tnrm]).astype(np.float32)
    else:
        target_normals = derived_normal_deltas(positions, indices, targets)
    geom = MeshGeometry(
        positions=positions, normals=normals, indices=indices,
        joints=np.concatenate(jnt).astype(np.uint16) if skinned else None,
        weights=np.concatenate(wgt).astype(np.float32) if skinned else None,
        targets=targets, target_normals=target_normals, target_names=list(mesh.target_names),
        base_color=np.concatenate(col), primitive_offsets=offsets)
    return geom, warnings


class Rig:
    """A scene plus the mesh node it deforms and (for rigs) the pose space.

    Parameters
    ----------
    scene : Scene
    pose_space : PoseSpace or None
        None for a plain glTF (then the deformed node is its first skinned or morphed mesh node).
    mesh_node : int
    solver : SolverSettings, optional
        Overrides ``pose_space.solver``.
    warnings : list of PsdWarning
        Loader and rig-format warnings, kept for ``psd info``.
    whole_scene : bool
        For a plain glTF (no pose space): deform every mesh node of the scene as one mesh driven by a bone palette
        (``viewer.core.scene_mesh``), to preview the whole file. ``mesh_node`` stays the file's first deformable node.
    """

    def __init__(self, scene: Scene, pose_space: PoseSpace | None, mesh_node: int, *,
                 solver: SolverSettings | None = None, warnings: Sequence[PsdWarning] = (),
                 geometry_cache: tuple | None = None, whole_scene: bool = False):
        self.scene = scene
        self.pose_space = pose_space
        self.mesh_node = mesh_node
        self.solver = solver or (pose_space.solver if pose_space else SolverSettings())
        self.whole_scene = bool(whole_scene and pose_space is None)
        if geometry_cache is None:
            if self.whole_scene:
                geometry, palette, parts, geom_warnings = scene_mesh.collect_scene_geometry(scene)
                geometry_cache = (geometry, geom_warnings, palette, parts)
            else:
                geometry_cache = collect_geometry(scene, mesh_node)
        # (geometry, warnings[, palette, parts]): a caller may hand in its own geometry (tests, tools).
        self.geometry, geom_warnings, self.palette, self.parts = (tuple(geometry_cache) + (None, None))[:4]
        self._geometry_cache = (self.geometry, geom_warnings, self.palette, self.parts)
        # The file's warnings (loader, rig format) apart from the geometry's, so with_solver does not add the
        # geometry's warnings a second time.
        self._file_warnings = list(warnings)
        self.warnings: list[PsdWarning] = self._file_warnings + list(geom_warnings)
        node = scene.nodes[mesh_node]
        self.skin_index = node.skin
        self._rest_pose = skeleton.NodePose.rest(scene)
        self._solve: Solve | None = None

    # ----------------------------------------------------------------- description
    @property
    def source(self) -> str:
        return self.scene.source

    @property
    def is_skinned(self) -> bool:
        return self.skin_index is not None or self.palette is not None

    @property
    def default_mode(self) -> str:
        return "psd" if self.pose_space is not None else "blend"

    @property
    def vertex_count(self) -> int:
        return len(self.geometry.positions)

    @property
    def example_names(self) -> list[str]:
        return [e.name for e in self.pose_space.examples] if self.pose_space else []

    def with_solver(self, **overrides) -> "Rig":
        """The same rig with some solver settings replaced (``None`` leaves a setting as it is)."""
        settings = self.solver.replace(**overrides)
        return Rig(self.scene, self.pose_space, self.mesh_node, solver=settings, warnings=self._file_warnings,
                   geometry_cache=self._geometry_cache, whole_scene=self.whole_scene)

    def check_mode(self, mode: str | None) -> str:
        mode = mode or self.default_mode
        if mode not in MODES:
            raise PsdError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")
        if mode == "psd" and self.pose_space is None:
            raise PsdError("psd mode needs a pose space (extras.psd); this file has none — use --mode blend or ssd",
                           file=self.source, pointer="/extras/psd")
        return mode  # ssd on an unskinned mesh is its rest shape: allowed, nothing to warn

    # ----------------------------------------------------------------- solving
    @property
    def solved(self) -> Solve:
        """The pose-space solve (computed on first use, then cached)."""
        return self.solve()

    def solve(self, progress: Callable[[float], None] | None = None) -> Solve:
        """Solve the pose space once (PSD mode); later calls return the cached result.

        ``progress`` receives fractions in [0, 1] (weighted PSD solves per vertex and can take seconds). Safe to call
        from a worker thread; the rig is not changed until the solve has finished. Raises PsdError for a degenerate
        pose space.
        """
        if self._solve is None:
            try:
                self._solve = self._compute_solve(progress)
            except PsdError as e:
                if e.file is not None:
                    raise
                # The math names the field relative to extras.psd but not the file: say which file and where.
                field = e.pointer or rbf.EXAMPLES_FIELD
                raise PsdError(e.message, file=self.source, pointer="/extras/psd" + field) from None
        if progress is not None:
            progress(1.0)
        return self._solve

    def _compute_solve(self, progress: Callable[[float], None] | None) -> Solve:
        ps = self.pose_space
        if ps is None:
            raise PsdError("this file has no pose space (extras.psd)", file=self.source, pointer="/extras/psd")
        g = self.geometry
        settings = self.solver
        centers = ps.example_centers()
        names = [e.name for e in ps.examples]
        disp = np.stack([g.targets[e.target] for e in ps.examples]) if ps.examples else g.targets[:0]
        ndisp = np.stack([g.target_normals[e.target] for e in ps.examples]) if ps.examples else g.targets[:0]
        if not len(centers) or np.min(np.linalg.norm(centers, axis=1)) > IMPLICIT_DEFAULT_TOLERANCE:
            centers = np.vstack([np.zeros((1, len(ps.axes))), centers])
            names = [IMPLICIT_DEFAULT_NAME] + names
            zero = np.zeros((1,) + g.positions.shape, np.float32)
            disp = np.concatenate([zero, disp])
            ndisp = np.concatenate([zero, ndisp])
        v = len(g.positions)
        n = len(centers)

        if settings.method == "shepard":
            return Solve(_vertex_major(disp), _vertex_major(ndisp), names, centers, settings)

        # One factorisation for positions and normals together: 6V right-hand sides.
        values = np.concatenate([disp.reshape(n, -1), ndisp.reshape(n, -1)], axis=1).astype(np.float64)
        solution = rbf.solve_rbf(centers, values, kernel=settings.kernel, sigma=settings.sigma,
                                 smoothing=settings.smoothing, polynomial=settings.polynomial, names=names)
        resolved = settings.replace(sigma=float(solution.sigma))
        warnings = list(solution.diagnostics.warnings)
        both = solution.vertex_coefficients()  # (2V, N + P, 3): the V position rows, then the V normal rows
        coeffs, ncoeffs = both[:v], both[v:]
        if not settings.weighted:
            return Solve(coeffs, ncoeffs, names, centers, resolved, solution, None, solution.diagnostics, warnings)

        aw = self.axis_weights()
        both = np.concatenate([disp, ndisp], axis=2)  # (N, V, 6): one per-vertex solve for positions and normals
        wc = wpsd.solve_weighted(centers, both, aw, kernel=settings.kernel, sigma=resolved.sigma,
                                 smoothing=settings.smoothing, polynomial=settings.polynomial, names=names,
                                 report=warnings, progress=progress)
        params = WeightedParams(centers.astype(np.float32), aw, settings.kernel, float(resolved.sigma),
                                settings.polynomial)
        return Solve(np.ascontiguousarray(wc[:, :, :3]), np.ascontiguousarray(wc[:, :, 3:]), names, centers,
                     resolved, solution, params, solution.diagnostics, warnings)

    def axis_weights(self) -> np.ndarray:
        """Per-vertex weight of each axis for weighted PSD, ``(V, A) float32`` (docs/interpolation.md)."""
        ps = self.pose_space
        g = self.geometry
        if not self.is_skinned:
            return np.ones((len(g.positions), len(ps.axes)), np.float32)
        skin_joints = self.scene.skins[self.skin_index].joints
        indices = [None if a.joint is None else (skin_joints.index(a.joint) if a.joint in skin_joints else -1)
                   for a in ps.axes]
        aw = wpsd.axis_weights(g.joints, g.weights, [None if i in (None, -1) else i for i in indices])
        for a, i in enumerate(indices):
            if i == -1:
                aw[:, a] = 0.0
        return aw

    # ----------------------------------------------------------------- per-mode inputs
    @functools.lru_cache(maxsize=4)  # noqa: B019 — one rig, a handful of modes
    def static_inputs(self, mode: str | None = None) -> StaticInputs:
        """Upload-once data for ``mode`` (solving the pose space for ``psd``)."""
        mode = self.check_mode(mode)
        g = self.geometry
        v = len(g.positions)
        weighted = None
        if mode == "ssd":
            coeffs = np.zeros((v, 0, 3), np.float32)
            ncoeffs = None
        elif mode == "blend":
            coeffs, ncoeffs = _vertex_major(g.targets), _vertex_major(g.target_normals)
        else:
            s = self.solved
            coeffs, ncoeffs, weighted = s.coefficients, s.normal_coefficients, s.weighted
        return StaticInputs(rest_positions=g.positions, rest_normals=g.normals, indices=g.indices, joints=g.joints,
                            weights=g.weights, coefficients=coeffs, normal_coefficients=ncoeffs, weighted=weighted,
                            base_color=g.base_color)

    def node_pose(self, pose: Mapping[str, float] | None = None, *, animation: int | None = None,
                  time: float = 0.0) -> tuple[skeleton.NodePose, dict[str, float]]:
        """Local transforms of every node, and the complete axis values, for a pose.

        Joint axes rotate their joint by ``value`` degrees about ``rotation_axis`` after the rest rotation. With an
        animation, a joint axis the pose does not name is read back from the animated rotation (its twist about
        ``rotation_axis``); one the pose names replaces that twist.
        """
        pose = dict(pose or {})
        node_pose = (animation_sampling.sample_animation(self.scene, animation, time, base=self._rest_pose)
                     if animation is not None else self._rest_pose.copy())
        ps = self.pose_space
        values = ps.complete(pose) if ps else {}
        if ps is None:
            return node_pose, values
        for axis in ps.axes:
            if axis.joint is None:
                continue
            rest_q = self._rest_pose.rotation[axis.joint]
            current = node_pose.rotation[axis.joint]
            relative = transforms.quat_multiply(transforms.quat_conjugate(rest_q), current)
            swing, _twist = transforms.swing_twist(relative, np.asarray(axis.rotation_axis))
            if axis.name in pose or animation is None:
                angle = np.radians(values[axis.name])
            else:
                angle = transforms.twist_angle(relative, np.asarray(axis.rotation_axis))
                values[axis.name] = float(np.degrees(angle))
            twist = transforms.quat_from_axis_angle(np.asarray(axis.rotation_axis), angle)
            node_pose.rotation[axis.joint] = transforms.quat_multiply(rest_q, transforms.quat_multiply(swing, twist))
        return node_pose, values

    def morph_weights(self, node_pose: skeleton.NodePose | None = None) -> np.ndarray:
        """The file's morph weights for the mesh node (every mesh node, concatenated, for a whole scene): animated,
        else node weights, else mesh weights."""
        nodes = self.parts.nodes if self.parts is not None else [self.mesh_node]
        return np.concatenate([self._node_morph_weights(n, node_pose) for n in nodes] or [np.zeros(0)])

    def _node_morph_weights(self, index: int, node_pose: skeleton.NodePose | None) -> np.ndarray:
        node = self.scene.nodes[index]
        if node_pose is not None and node_pose.weights and index in node_pose.weights:
            return np.asarray(node_pose.weights[index], np.float64)
        if node.weights is not None:
            return np.asarray(node.weights, np.float64)
        return np.asarray(self.scene.meshes[node.mesh].weights, np.float64)

    def frame_inputs(self, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
                     weights: Sequence[float] | None = None, animation: int | None = None,
                     time: float = 0.0) -> FrameInputs:
        """Per-pose inputs: bone texels (or the model matrix) and activations."""
        mode = self.check_mode(mode)
        node_pose, values = self.node_pose(pose, animation=animation, time=time)
        world = skeleton.world_matrices(self.scene, skeleton.local_matrices(self.scene, node_pose), self._traversal)
        if self.palette is not None:
            texels = deform.bone_texture_data(self.palette.matrices(world))
            model = np.eye(4, dtype=np.float32)
        elif self.is_skinned:
            bones = skeleton.skin_joint_matrices(self.scene, self.skin_index, world)
            texels = deform.bone_texture_data(bones)
            model = np.eye(4, dtype=np.float32)
        else:
            texels = None
            model = world[self.mesh_node].astype(np.float32)
        mode_id = ACTIVATION_UNIFORM
        if mode == "ssd":
            act = np.zeros(0, np.float32)
        elif mode == "blend":
            act = self.blend_weights(weights, node_pose)
        else:
            u = self.pose_space.normalise(values)
            s = self.solved
            if s.weighted is not None:
                act, mode_id = u.astype(np.float32), ACTIVATION_WEIGHTED
            elif s.settings.method == "shepard":
                act = shepard.shepard_activations(s.centers, u, power=s.settings.power).astype(np.float32)
            else:
                act = rbf.rbf_activations(s.rbf_solution, u).astype(np.float32)
        return FrameInputs(activations=act, activation_mode=mode_id, bone_texels=texels, model_matrix=model)

    @functools.cached_property
    def _traversal(self) -> tuple[np.ndarray, np.ndarray]:
        """The scene's node order for :func:`skeleton.world_matrices`, found once instead of every frame."""
        return skeleton.traversal_order(self.scene)

    def blend_weights(self, weights: Sequence[float] | None, node_pose: skeleton.NodePose | None = None) -> np.ndarray:
        n = len(self.geometry.targets)
        if weights is None:
            return self.morph_weights(node_pose).astype(np.float32)
        w = np.asarray(list(weights), dtype=np.float64)
        if w.shape != (n,):
            raise PsdError(f"--weights has {len(w)} values, but the mesh has {n} morph targets",
                           file=self.source, pointer=f"/meshes/{self.scene.nodes[self.mesh_node].mesh}")
        if not np.all(np.isfinite(w)):
            raise PsdError("--weights must be finite numbers")
        return w.astype(np.float32)

    def deform(self, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
               weights: Sequence[float] | None = None, animation: int | None = None,
               time: float = 0.0) -> np.ndarray:
        """World-space deformed positions ``(V, 3) float32`` (primitives concatenated in file order)."""
        return self.deform_with_normals(pose, mode=mode, weights=weights, animation=animation, time=time)[0]

    def deform_with_normals(self, pose=None, *, mode=None, weights=None, animation=None, time=0.0):
        """Positions and normals, ``(V, 3) float32`` each, from ``deform_cpu``."""
        mode = self.check_mode(mode)
        frame = self.frame_inputs(pose, mode=mode, weights=weights, animation=animation, time=time)
        return deform.deform_cpu(self.static_inputs(mode), frame)

    # ----------------------------------------------------------------- understanding the interpolant
    def example_activations(self, pose: Mapping[str, float] | None = None) -> dict[str, float]:
        """How much each example's corrective contributes at ``pose`` (the cardinal weight of each example).

        For RBF this is ``ψ(x)ᵀ Ψ⁻¹`` (row of the cardinal basis: 1 at its own example, 0 at the others); for Shepard
        the normalised inverse-distance weights. Weighted PSD is plotted with its plain-RBF cardinal weights.
        """
        s = self.solved
        u = self.pose_space.normalise(pose)
        if s.settings.method == "shepard":
            a = shepard.shepard_activations(s.centers, u, power=s.settings.power)
        else:
            a = rbf.rbf_activations(self._cardinal, u) @ self._cardinal.coefficients
        return {name: float(x) for name, x in zip(s.names, a) if name != IMPLICIT_DEFAULT_NAME}

    @functools.cached_property
    def _cardinal(self) -> rbf.RbfSolution:
        s = self.solved
        return rbf.solve_rbf(s.centers, np.eye(len(s.centers)), kernel=s.settings.kernel, sigma=s.settings.sigma,
                             smoothing=s.settings.smoothing, polynomial=s.settings.polynomial, names=s.names)

    def example_pose(self, name: str) -> dict[str, float]:
        """The complete pose of a named example."""
        if self.pose_space is None:
            raise PsdError("this file has no pose space, so it has no examples", file=self.source)
        for e in self.pose_space.examples:
            if e.name == name:
                return self.pose_space.complete(e.pose)
        raise PsdError(f"unknown example {name!r}; the rig has {', '.join(self.example_names) or 'none'}",
                       file=self.source, pointer="/extras/psd/examples")


def load_rig(path, *, solver: SolverSettings | None = None, limits=None, whole_scene: bool = False) -> Rig:
    """Load a rig (or a plain glTF) from ``path``; ``whole_scene`` previews every mesh of a plain glTF."""
    from viewer.io.gltf import load_scene

    scene = load_scene(path, limits=limits) if limits is not None else load_scene(path)
    return rig_from_scene(scene, solver=solver, whole_scene=whole_scene)


def rig_from_scene(scene: Scene, *, solver: SolverSettings | None = None, whole_scene: bool = False) -> Rig:
    """The rig of an already loaded scene: its ``extras.psd`` pose space, or (a plain glTF) its first skinned or
    morphed mesh node — or, with ``whole_scene``, all its mesh nodes. Raises PsdError when there is no mesh."""
    from viewer.io.rig_format import default_mesh_node, parse_pose_space

    pose_space, warnings = parse_pose_space(scene)
    if pose_space is not None:
        mesh_node = pose_space.mesh_node
    else:
        mesh_node = default_mesh_node(scene)
        if mesh_node is None:
            raise PsdError("the file has no mesh to deform", file=scene.source, pointer="/nodes")
    return Rig(scene, pose_space, mesh_node, solver=solver, warnings=list(scene.warnings) + warnings,
               whole_scene=whole_scene)
