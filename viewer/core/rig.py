"""A posable rig: a loaded scene, its deformed mesh, its pose space and the solved correctives.

``Rig`` is a thin per-instance cache over module functions: the mesh arrays (``viewer.core.mesh_geometry``), the
solve (``viewer.core.solve``), posing (``viewer.core.posing``) and forward kinematics (``viewer.core.skeleton``).
It turns a pose (axis values, an example, an animation time, morph weights) into the two arrays of
``viewer.core.frame``: :class:`StaticInputs` (the solve, uploaded once) and :class:`FrameInputs` (bone matrices and
activations, per pose). :meth:`Rig.deform` runs them through ``deform_cpu``; the GPU renderer runs the same inputs
through the vertex shader. Cached arrays are read-only; a rig with other solver settings is a new ``Rig``
(:meth:`with_solver`) sharing the geometry.

Deformation kinds (the ``mode`` arguments; the user-facing modes of ``viewer.core.modes`` map onto them)
-----------------------------------------------------------------------------------------------------
``ssd``    skinning only (no shapes).
``blend``  plain shape interpolation: morph targets × weights (``--weights``, else the file's weights), then skinning.
``psd``    pose-space correctives interpolated over the pose space (rbf, weighted rbf or shepard), then skinning.

Loading a rig from a file is ``viewer.io.rigs.load_rig``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from viewer.core import deform, modes, posing, rbf, scene_mesh, skeleton, storage
from viewer.core.frame import ACTIVATION_UNIFORM, ACTIVATION_WEIGHTED, FrameInputs, StaticInputs
from viewer.core.geometry import bbox_diagonal, value_range
from viewer.core.mesh_geometry import MeshGeometry, collect_geometry
from viewer.core.model import Scene
from viewer.core.posespace import PoseSpace, SolverSettings
from viewer.core.skinning import bone_texture_data
from viewer.core.solve import IMPLICIT_DEFAULT_NAME, RigSolve, Solve, pose_axis_weights, solve_rig
from viewer.core.storage import StorageReport, StorageSettings
from viewer.errors import PsdError, PsdWarning

__all__ = ["IMPLICIT_DEFAULT_NAME", "Rig", "Solve"]


def storage_normals(geometry: MeshGeometry) -> np.ndarray:
    """The targets' normal deltas as ``(V, T, 3)`` rows (derived on first use; a view, whatever the layout)."""
    return geometry.normal_deltas().transpose(1, 0, 2)

#: A corrective longer than this many bounding-box diagonals of the rest mesh is reported (Rig.check_result):
#: sculpted correctives are a fraction of one.
ABSURD_DISPLACEMENT = 10.0
#: A deformed mesh spanning more than this many times its rest size is reported too (rigid skinning does not stretch).
ABSURD_SPREAD = 100.0
#: Relative widening of the corrective's bound (Rig._corrective_bound): float32 sums of up to thousands of terms and
#: float16 storage (2^-11) stay far inside it.
BOUND_MARGIN = 1e-2


class Rig:
    """A scene plus the mesh node it deforms and (for rigs) the pose space.

    Parameters
    ----------
    scene : Scene
    pose_space : PoseSpace or None
        None for a plain glTF (then the deformed node is its first skinned or morphed mesh node).
    mesh_node : int
    solver : SolverSettings, optional
        Overrides every driver's solver (``pose_space.drivers[d].solver``).
    solvers : sequence of SolverSettings, optional
        One per driver, overriding theirs (what :meth:`with_solver` passes on).
    warnings : list of PsdWarning
        Loader and rig-format warnings, kept for ``psd info``.
    geometry : (MeshGeometry, warnings), optional
        The mesh arrays when the caller has them already (tests, tools, :meth:`with_solver`).
    whole_scene : bool
        For a plain glTF (no pose space): deform every mesh node of the scene as one mesh driven by a bone palette
        (``viewer.core.scene_mesh``), to preview the whole file. ``mesh_node`` stays the file's first deformable node.
    locate_field : callable, optional
        Turns the ``field`` of a solver error (``("solver", "sigma")``) into a JSON pointer of the file
        (``viewer.io.rig_format.field_pointer``); the math knows no files.
    storage : StorageSettings, optional
        How the per-vertex corrective rows are stored (``viewer.core.storage``): sparse by default, float or half.
    """

    def __init__(self, scene: Scene, pose_space: PoseSpace | None, mesh_node: int, *,
                 solver: SolverSettings | None = None, warnings: Sequence[PsdWarning] = (),
                 geometry: tuple[MeshGeometry, Sequence[PsdWarning]] | None = None, whole_scene: bool = False,
                 locate_field: Callable[[tuple], str] | None = None, storage: StorageSettings | None = None,
                 solvers: Sequence[SolverSettings] | None = None):
        self.scene = scene
        self.pose_space = pose_space
        self.mesh_node = mesh_node
        drivers = pose_space.drivers if pose_space is not None else ()
        if solvers is not None:
            self.solvers = tuple(solvers)
        elif solver is not None:
            self.solvers = tuple(solver for _ in drivers) or (solver,)
        else:
            self.solvers = tuple(d.solver for d in drivers) or (SolverSettings(),)
        self.storage = (storage or StorageSettings()).validate()
        self.whole_scene = bool(whole_scene and pose_space is None)
        self.locate_field = locate_field
        if geometry is None:
            if self.whole_scene:
                geometry = scene_mesh.collect_scene_geometry(scene)
            elif pose_space is not None and len(pose_space.meshes) > 1:  # a corrective may span several meshes
                geometry = scene_mesh.collect_scene_geometry(scene, nodes=pose_space.meshes)
            else:
                geometry = collect_geometry(scene, mesh_node)
        self.geometry: MeshGeometry = geometry[0]
        self._geometry_warnings = list(geometry[1])
        # The file's warnings (loader, rig format) apart from the geometry's, so with_solver does not add the
        # geometry's warnings a second time.
        self._file_warnings = list(warnings)
        self.warnings: list[PsdWarning] = self._file_warnings + self._geometry_warnings
        self._world_scale: float | None = None
        self.skin_index = scene.nodes[mesh_node].skin
        self._rest_pose = skeleton.NodePose.rest(scene)
        self._solve: RigSolve | None = None
        self._static: dict[tuple, StaticInputs] = {}  # per (kind, normals) (per instance: no shared cache)
        self._rows: dict[tuple, tuple] = {}  # stored rows of the target deltas, per (normals,)
        self._reports: dict[tuple, StorageReport] = {}
        self._variants: dict[tuple, Rig] = {}

    # ----------------------------------------------------------------- description
    @property
    def source(self) -> str:
        return self.scene.source

    @property
    def palette(self):
        return self.geometry.palette

    @property
    def parts(self):
        return self.geometry.parts

    @property
    def is_skinned(self) -> bool:
        return self.skin_index is not None or self.palette is not None

    @property
    def default_mode(self) -> str:
        """``psd`` for a rig; for a plain glTF ``blend`` when it has morph targets, else ``ssd``."""
        if self.pose_space is not None:
            return "psd"
        return "blend" if len(self.geometry.targets) else "ssd"

    @property
    def vertex_count(self) -> int:
        return self.geometry.vertex_count

    @property
    def example_names(self) -> list[str]:
        return [e.name for e in self.pose_space.examples] if self.pose_space else []

    @property
    def solver(self) -> SolverSettings:
        """The first driver's solver settings (a rig of one driver: its only ones); every driver's: :attr:`solvers`."""
        return self.solvers[0]

    def with_solver(self, *, driver: str | None = None, **overrides) -> "Rig":
        """The same rig with some solver settings replaced (``None`` leaves a setting as it is) on every driver, or
        on the one named ``driver``; validated: a bad value raises :class:`PsdError` keyed by its field
        (``("solver", "sigma")``), as ``with_storage`` does."""
        if driver is not None:
            names = [d.name for d in self.pose_space.drivers] if self.pose_space is not None else []
            self.pose_space.driver(driver) if self.pose_space is not None else None
            return self._copy(solvers=[s.replace(**overrides).validate() if n == driver else s
                                       for n, s in zip(names, self.solvers)])
        return self._copy(solvers=[s.replace(**overrides).validate() for s in self.solvers])

    def with_solvers(self, solvers: Sequence[SolverSettings]) -> "Rig":
        """The same rig with each driver's settings replaced (one per driver, or one for every driver), validated."""
        solvers = list(solvers)
        if len(solvers) == 1 and len(self.solvers) > 1:
            solvers = solvers * len(self.solvers)
        if len(solvers) != len(self.solvers):
            raise PsdError(f"{len(solvers)} solver settings for {len(self.solvers)} drivers; expected one per driver")
        return self._copy(solvers=[s.validate() for s in solvers])

    def with_storage(self, **overrides) -> "Rig":
        """The same rig with some storage settings replaced (``None`` leaves a setting as it is)."""
        import dataclasses

        settings = dataclasses.replace(self.storage, **{k: v for k, v in overrides.items() if v is not None})
        return self._copy(storage=settings.validate())

    def _copy(self, *, solvers=None, storage: StorageSettings | None = None) -> "Rig":
        return Rig(self.scene, self.pose_space, self.mesh_node, solvers=solvers or self.solvers,
                   warnings=self._file_warnings, geometry=(self.geometry, self._geometry_warnings),
                   whole_scene=self.whole_scene, locate_field=self.locate_field, storage=storage or self.storage)

    def for_mode(self, mode: str | None) -> tuple["Rig", str]:
        """The rig that shows user-facing ``mode`` (a key of ``viewer.core.modes.MODES``) and its deformation kind.

        ``wpsd`` and ``shepard`` are ``psd`` with their solver settings; the variant is made once per rig.
        """
        mode = self.check_mode(mode)
        m = modes.MODES[mode]
        if not m.overrides or all(getattr(s, k) == v for s in self.solvers for k, v in m.overrides):
            return self, m.kind
        if m.overrides not in self._variants:
            self._variants[m.overrides] = self.with_solver(**dict(m.overrides))
        return self._variants[m.overrides], m.kind

    # ----------------------------------------------------------------- modes: the one policy
    def available_modes(self) -> list[str]:
        """The modes worth offering for this file, in menu order (the viewer's mode menu): SSD where there is a skin,
        the pose-space modes where there are examples (weighted PSD where joints weigh the axes), blend where the
        morph targets are blend shapes proper (a face) rather than a skinned rig's rest-space correctives.

        :meth:`check_mode` allows more: any mode whose deformation this file has (blend on a skinned rig, SSD on
        an unskinned mesh, its rest shape); only a pose-space mode without a pose space is refused."""
        out = []
        if self.is_skinned:
            out.append("ssd")
        if self.pose_space is not None and self.pose_space.examples:
            out += ["psd", "wpsd", "shepard"] if self.is_skinned else ["psd", "shepard"]
        if len(self.geometry.targets) and (not self.is_skinned or self.pose_space is None):
            out.append("blend")
        return out or ["blend"]

    def check_mode(self, mode: str | None) -> str:
        """``mode`` (or the default), checked against what this file supports; a key of ``modes.MODES``. A refusal
        is keyed by the field ``("mode",)``; its caller names the option or key."""
        mode = mode or self.default_mode
        if mode not in modes.MODES:
            raise PsdError(f"unknown mode {mode!r}; expected one of {', '.join(modes.MODES)}", field=("mode",))
        if modes.MODES[mode].kind == "psd" and self.pose_space is None:
            raise PsdError(f"{mode} mode needs a pose space (extras.psd); this file has none (modes "
                           f"{' and '.join(m for m in modes.MODES if modes.MODES[m].kind != 'psd')} work without one)",
                           file=self.source, pointer="/extras/psd", field=("mode",))
        return mode  # ssd on an unskinned mesh is its rest shape: allowed, nothing to warn

    # ----------------------------------------------------------------- solving
    @property
    def solved(self) -> RigSolve:
        """The pose-space solve (computed on first use, then cached)."""
        return self.solve()

    def solve(self, progress: Callable[[float], None] | None = None) -> RigSolve:
        """Solve every driver of the pose space once (PSD mode); later calls return the cached result.

        ``progress`` receives fractions in [0, 1] (weighted PSD solves per vertex and can take seconds). Safe to call
        from a worker thread; the rig is not changed until the solve has finished. Raises PsdError for a degenerate
        pose space, naming the file and (with ``locate_field``) the field's JSON pointer.
        """
        if self._solve is None:
            if self.pose_space is None:
                raise PsdError("this file has no pose space (extras.psd)", file=self.source, pointer="/extras/psd")
            try:
                aw = rows_of = None
                if any(s.weighted and s.method == "rbf" for s in self.solvers):
                    aw = self.axis_weights()
                    rows_of = self._driver_rows
                self._solve = solve_rig(self.pose_space, self.geometry, self.solvers, axis_weights=aw,
                                        rows_of=rows_of, progress=progress)
            except PsdError as e:
                if e.file is not None:
                    raise
                pointer = self.locate_field(e.field or rbf.EXAMPLES_FIELD) if self.locate_field else None
                raise e.located(file=self.source, pointer=pointer) from None
        if progress is not None:
            progress(1.0)
        return self._solve

    def _driver_rows(self, driver: int) -> np.ndarray | None:
        """The vertices weighted PSD solves for ``driver``: every vertex any morph target moves (a rig of one driver,
        as before drivers), else those its own examples' targets move."""
        rows = self._target_rows(normals=True)[0]
        if len(self.pose_space.drivers) == 1:
            return rows
        targets = sorted({t for e in self.pose_space.drivers[driver].examples for t in e.targets})
        g = self.geometry
        if not targets:
            return np.zeros(0, np.int64)
        moving = storage.moving_rows(g.targets[targets].transpose(1, 0, 2),
                                     storage_normals(g)[:, targets] if g.target_count else None, limit=0.0)
        return moving if rows is None else np.intersect1d(moving, rows)

    def axis_weights(self) -> np.ndarray:
        """Per-vertex weight of each axis for weighted PSD, ``(V, A) float32`` (``solve.pose_axis_weights``)."""
        skin_joints = self.scene.skins[self.skin_index].joints if self.skin_index is not None else None
        return pose_axis_weights(self.pose_space, self.geometry, skin_joints if self.is_skinned else None)

    # ----------------------------------------------------------------- per-mode inputs
    def static_inputs(self, mode: str | None = None, *, normals: bool = True) -> StaticInputs:
        """Upload-once data for ``mode`` (solving the pose space for the psd modes); cached per rig.

        Plain PSD, Shepard and shape interpolation share one set of rows, the morph targets' deltas (the Lagrange
        form: only the activations differ); weighted PSD has its own per-vertex coefficients. ``normals=False``
        leaves the normal deltas out (``psd pose`` needs positions only, and derived normal deltas are computed
        only when something renders).
        """
        rig, kind = self.for_mode(mode)
        if rig is not self:
            return rig.static_inputs(kind, normals=normals)
        if kind == "psd" and self.solved.weighted is None:
            kind = "blend"  # the same rows: the targets' deltas
        key = (kind, bool(normals))
        if key not in self._static:
            self._static[key] = self._make_static(kind, bool(normals))
        return self._static[key]

    def _target_rows(self, *, normals: bool) -> tuple[np.ndarray | None, float]:
        """The vertices whose target rows are stored (None: all, dense) and the largest delta a threshold dropped."""
        key = (normals,)
        if key not in self._rows:
            g = self.geometry
            limit = self.storage.threshold * (g.rest_diagonal() or 1.0)
            arrays = [g.targets.transpose(1, 0, 2)] + ([storage_normals(g)] if normals and g.target_count else [])
            rows = storage.moving_rows(*arrays, limit=limit)
            dropped = 0.0
            if limit > 0:
                everything = storage.moving_rows(*arrays, limit=0.0)
                gone = np.setdiff1d(everything, rows)
                if len(gone):
                    dropped = float(np.abs(g.targets[:, gone]).max())
            self._rows[key] = (None if len(rows) == g.vertex_count else rows, dropped)
        return self._rows[key]

    def _make_static(self, kind: str, normals: bool) -> StaticInputs:
        g = self.geometry
        weighted = None
        slots = None
        precision = self.storage.precision
        if kind == "ssd":
            coeffs = np.zeros((g.vertex_count, 0, 3), np.float32)
            ncoeffs = None
        elif kind == "blend":
            rows, dropped = self._target_rows(normals=normals)
            source = g.targets.transpose(1, 0, 2)  # (V, T, 3), target-major in memory: a view
            if precision == "half":
                storage.check_half_range(source, "morph target deltas")
            coeffs = storage.pack_rows(source, rows, precision)
            ncoeffs = storage.pack_rows(storage_normals(g), rows, precision) if normals else None
            slots = None if rows is None else storage.slots_of(rows, g.vertex_count)
            self._reports[(kind, normals)] = StorageReport(
                g.vertex_count, len(coeffs), g.target_count, g.vertex_count * g.target_count * 12 * (2 if normals else 1),
                coeffs.nbytes + (ncoeffs.nbytes if ncoeffs is not None else 0), dropped,
                storage.half_error(coeffs, source, rows) if precision == "half" else 0.0)
        else:
            s = self.solved
            rows = s.rows
            coeffs = storage.pack_rows(s.weighted_coefficients, None, precision)
            ncoeffs = storage.pack_rows(s.weighted_normal_coefficients, None, precision) if normals else None
            weighted = s.weighted
            slots = storage.slots_of(rows, g.vertex_count)
            c = coeffs.shape[1]
            self._reports[(kind, normals)] = StorageReport(
                g.vertex_count, len(coeffs), c, g.vertex_count * c * 12 * (2 if normals else 1),
                coeffs.nbytes + (ncoeffs.nbytes if ncoeffs is not None else 0), 0.0,
                storage.half_error(coeffs, s.weighted_coefficients, None) if precision == "half" else 0.0)
        for a in (coeffs, ncoeffs):
            if a is not None and a.flags.writeable:
                a.flags.writeable = False
        return StaticInputs(rest_positions=g.positions, rest_normals=g.normals, indices=g.indices, joints=g.joints,
                            weights=g.weights, coefficients=coeffs, normal_coefficients=ncoeffs, weighted=weighted,
                            base_color=g.base_color, slots=slots, uv=g.uv, texture_ids=g.texture_ids,
                            textures=g.textures or None)

    def storage_report(self, mode: str | None = None, *, normals: bool = True) -> StorageReport | None:
        """What storing ``mode``'s rows cost (``psd info``); None for skinning only."""
        static = self.static_inputs(mode, normals=normals)
        if static.coefficients.shape[1] == 0:
            return None
        rig, kind = self.for_mode(mode)
        if kind == "psd" and rig.solved.weighted is None:
            kind = "blend"
        return rig._reports.get((kind, normals))

    def node_pose(self, pose: Mapping[str, float] | None = None, *, animation: int | None = None,
                  time: float = 0.0, joints: Mapping | None = None,
                  helpers: bool = True) -> tuple[skeleton.NodePose, dict[str, float]]:
        """Local transforms of every node, and the complete axis values, for a pose (``posing.pose_nodes``);
        ``joints`` maps joint names (or node indices) to (rx, ry, rz) degrees. With ``helpers`` (what the pose-space
        modes show), helper joints take the offsets their examples interpolate to (``posing.helper_offsets``)."""
        node_pose, values = posing.pose_nodes(self.scene, self.pose_space, self._rest_pose, pose, animation=animation,
                                              time=time, joints=self.joint_indices(joints))
        if helpers and self.has_helpers:
            u = self.pose_space.normalise(values)
            weights = np.concatenate(self.solved.cardinal_weights(u))
            examples = [self._basis_example.get(name) for name in self.solved.names]
            posing.apply_helpers(node_pose, posing.helper_offsets(
                [e for e in examples if e is not None], [w for e, w in zip(examples, weights) if e is not None]))
        return node_pose, values

    @functools.cached_property
    def has_helpers(self) -> bool:
        """Whether an example carries helper-joint offsets."""
        return self.pose_space is not None and any(e.helpers for e in self.pose_space.examples)

    @functools.cached_property
    def _basis_example(self) -> dict:
        return {e.name: e for e in self.pose_space.examples} if self.pose_space is not None else {}

    def joint_indices(self, joints: Mapping | None) -> dict[int, tuple[float, float, float]]:
        """``{"knee": (0, 60, 0)}`` → ``{node index: angles}``; unknown names are a PsdError listing the joints."""
        out: dict[int, tuple[float, float, float]] = {}
        for key, angles in (joints or {}).items():
            index = key if isinstance(key, (int, np.integer)) else self.joint_index(str(key))
            values = tuple(float(a) for a in angles)
            if len(values) != 3 or not all(np.isfinite(values)):
                raise PsdError(f"joint {key!r}: {list(angles)!r} is not three finite angles RX,RY,RZ in degrees")
            out[int(index)] = values  # type: ignore[assignment]
        return out

    def joint_index(self, name: str) -> int:
        """The node index of the joint (or any node) called ``name``, or given as its index (``"57"``) where no node
        has that name."""
        skins = [self.scene.skins[self.skin_index]] if self.skin_index is not None else self.scene.skins
        joints = sorted({j for skin in skins for j in skin.joints})
        for j in joints:
            if self.scene.nodes[j].name == name:
                return j
        for i, node in enumerate(self.scene.nodes):
            if node.name == name:
                return i
        if name.strip().isdigit() and int(name) < len(self.scene.nodes):
            return int(name)
        listed = ", ".join(self.scene.nodes[j].name or f"node {j}" for j in joints[:40]) or "none"
        raise PsdError(f"no joint named {name!r}; the joints are {listed}" + (" ..." if len(joints) > 40 else ""),
                       file=self.source)

    def morph_weights(self, node_pose: skeleton.NodePose | None = None) -> np.ndarray:
        """The file's morph weights for the mesh node (every mesh node, concatenated, for a whole scene): animated,
        else node weights, else mesh weights."""
        nodes = self.parts.nodes if self.parts is not None else [self.mesh_node]
        return np.concatenate([posing.node_morph_weights(self.scene, n, node_pose) for n in nodes] or [np.zeros(0)])

    def frame_inputs(self, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
                     weights: Sequence[float] | None = None, animation: int | None = None,
                     time: float = 0.0, joints: Mapping | None = None) -> FrameInputs:
        """Per-pose inputs: bone texels (or the model matrix) and activations."""
        rig, kind = self.for_mode(mode)
        if rig is not self:
            return rig.frame_inputs(pose, mode=kind, weights=weights, animation=animation, time=time, joints=joints)
        node_pose, values = self.node_pose(pose, animation=animation, time=time, joints=joints,
                                           helpers=kind == "psd")
        world = skeleton.world_matrices(self.scene, skeleton.local_matrices(self.scene, node_pose), self._traversal)
        if self.palette is not None:
            texels = bone_texture_data(self.palette.matrices(world))
            model = np.eye(4, dtype=np.float32)
        elif self.is_skinned:
            texels = bone_texture_data(skeleton.skin_joint_matrices(self.scene, self.skin_index, world))
            model = np.eye(4, dtype=np.float32)
        else:
            texels = None
            model = world[self.mesh_node].astype(np.float32)
        mode_id = ACTIVATION_UNIFORM
        if kind == "ssd":
            act = np.zeros(0, np.float32)
        elif kind == "blend":
            act = self.blend_weights(weights, node_pose)
        else:
            u = self.pose_space.normalise(values)
            s = self.solved
            if s.weighted is not None:
                act, mode_id = u.astype(np.float32), ACTIVATION_WEIGHTED
            else:  # the Lagrange form: each example's cardinal weight on its morph targets, every driver's added
                act = s.target_activations(u, self.geometry.target_count)
                free = self.free_targets
                if len(free):  # the file's own shapes (no example's): at their weights, correctives on top
                    act[free] = self.blend_weights(weights, node_pose)[free]
        return FrameInputs(activations=act, activation_mode=mode_id, bone_texels=texels, model_matrix=model)

    @functools.cached_property
    def free_targets(self) -> np.ndarray:
        """Morph targets no example uses (a character's own blend shapes): psd mode shows them at the file's (or
        the animation's, or ``--weights``) morph weights, as blend mode does, under the correctives."""
        used = {t for e in self.pose_space.examples for t in e.targets} if self.pose_space is not None else set()
        return np.array([t for t in range(self.geometry.target_count) if t not in used], np.int64)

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
            raise PsdError(f"{len(w)} weights, but the mesh has {n} morph targets: expected one weight per target",
                           file=self.source, pointer=f"/meshes/{self.scene.nodes[self.mesh_node].mesh}",
                           field=("weights",))
        if not np.all(np.isfinite(w)):
            raise PsdError("the morph weights must be finite numbers", field=("weights",))
        return w.astype(np.float32)

    def deform(self, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
               weights: Sequence[float] | None = None, animation: int | None = None,
               time: float = 0.0, joints: Mapping | None = None) -> np.ndarray:
        """World-space deformed positions ``(V, 3) float32`` (primitives concatenated in file order)."""
        rig, kind = self.for_mode(mode)
        frame = rig.frame_inputs(pose, mode=kind, weights=weights, animation=animation, time=time, joints=joints)
        return deform.deform_cpu(rig.static_inputs(kind, normals=False), frame, normals=False)[0]

    def deform_with_normals(self, pose=None, *, mode=None, weights=None, animation=None, time=0.0, joints=None,
                            normals=True):
        """Positions and normals, ``(V, 3) float32`` each, from ``deform_cpu`` (``normals=False``: the rest normals
        are skinned without their deltas, which are then never derived)."""
        rig, kind = self.for_mode(mode)
        frame = rig.frame_inputs(pose, mode=kind, weights=weights, animation=animation, time=time, joints=joints)
        return deform.deform_cpu(rig.static_inputs(kind, normals=normals), frame)

    def corrective(self, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
                   weights: Sequence[float] | None = None, animation: int | None = None,
                   time: float = 0.0, joints: Mapping | None = None) -> np.ndarray:
        """The rest-space corrective (or blend-shape displacement) of every vertex at a pose, before skinning:
        ``(V, 3) float32``, zero where a vertex has no row."""
        rig, kind = self.for_mode(mode)
        static = rig.static_inputs(kind, normals=False)
        out = np.zeros((self.vertex_count, 3), np.float32)
        if static.coefficients.shape[1] and len(static.coefficients):
            frame = rig.frame_inputs(pose, mode=kind, weights=weights, animation=animation, time=time, joints=joints)
            vertices, delta, _ = deform.corrective_displacement(static, frame)
            out[vertices] = delta
        return out

    def world_scale(self) -> float:
        """World units per mesh unit at the rest pose (the deformed mesh's size over the rest mesh's): what turns a
        rest-space corrective length into the world's (the face's node scale 0.01 makes 4 mm read 0.4 m otherwise).
        """
        if self._world_scale is None:
            rest = self.geometry.rest_diagonal()
            world = bbox_diagonal(self.deform(mode="ssd" if self.is_skinned else None)) if rest > 0 else 0.0
            self._world_scale = float(world / rest) if rest > 0 and world > 0 and np.isfinite(world) else 1.0
        return self._world_scale

    def result_warnings(self, positions: np.ndarray, **request) -> list[str]:
        """The one report of a deformed result, for every caller (``psd pose``, ``render``, ``check``, the viewer):
        the solve's warnings (``solve: ...``, for a pose-space mode), then what :meth:`check_result` finds (it
        raises when a vertex is not finite). ``request``: :meth:`deform`'s keywords."""
        mode_rig, kind = self.for_mode(request.get("mode"))
        solve = [f"solve: {text}" for text in mode_rig.solved.warnings] if kind == "psd" else []
        return solve + self.check_result(positions, **request)

    def check_result(self, positions: np.ndarray, pose: Mapping[str, float] | None = None, *,
                     mode: str | None = None, weights: Sequence[float] | None = None, animation: int | None = None,
                     time: float = 0.0, joints: Mapping | None = None) -> list[str]:
        """What a deformed result owes its user before it is written: finite, and not absurd.

        Raises :class:`PsdError` when ``positions`` holds non-finite values (saying which inputs could cause it).
        Returns warnings: the corrective (or blend-shape displacement) moves vertices more than
        :data:`ABSURD_DISPLACEMENT` bounding-box diagonals of the rest mesh (a pose far outside the examples,
        extrapolated; morph weights far above 1), or the result spans more than :data:`ABSURD_SPREAD` times the
        rest mesh (a skeleton that disagrees with its bind pose).
        """
        p = np.asarray(positions)
        lo, hi = value_range(p)  # finite exactly when both are: one pass, no temporary
        if not (np.isfinite(lo) and np.isfinite(hi)):
            bad = ~np.isfinite(p).all(axis=1)
            raise PsdError(f"the deformed mesh has {int(bad.sum())} of {len(p)} vertices that are not finite at this "
                           "pose: a pose value far outside its axis range (extrapolated; clamped poses stay in "
                           "range), or a transform or morph weight too large", file=self.source, field=("pose",))
        diagonal = self.geometry.rest_diagonal()
        if diagonal <= 0:
            return []
        out = []
        spread = bbox_diagonal(p)
        world = diagonal
        if spread > ABSURD_SPREAD * diagonal and (self.geometry.joints is None or self.palette is not None):
            # a mesh placed by node transforms (no skin, or the whole-scene palette): its rest size is in the world,
            # the node transforms applied and no morph target (the default mode would count the deltas as the rest:
            # a delta of 1000 on a 1.4-unit mesh then spread it over 500 units with no warning)
            world = max(diagonal, bbox_diagonal(self.deform(mode="ssd")))
        mode = self.check_mode(mode)
        request = {"pose": pose, "mode": mode, "weights": weights, "animation": animation, "time": time,
                   "joints": joints}
        if mode != "ssd" and self._corrective_bound(**request) > ABSURD_DISPLACEMENT * diagonal:
            d = self.corrective(**request).astype(np.float64)  # squares of a huge float32 delta overflow
            reach = float(np.sqrt(np.max(np.einsum("vi,vi->v", d, d), initial=0.0)))
            if reach > ABSURD_DISPLACEMENT * diagonal:
                size = f"{reach / diagonal:.3g}x the mesh's size (bounding-box diagonal {diagonal:.3g})"
                if modes.MODES[mode].kind == "psd":
                    out.append(f"at this pose the correctives move vertices up to {reach:.3g} scene units, {size}: "
                               "the pose is far outside the examples and extrapolated")
                else:
                    out.append(f"the morph targets at these weights move vertices up to {reach:.3g} scene units, "
                               f"{size}: a target far larger than the mesh, or weights far above 1")
        if spread > ABSURD_SPREAD * world and not out:  # (a displacement said already is the cause)
            cause = ("a joint or node transform far from its bind pose (node transforms against the inverse bind "
                     "matrices), or a scale animation") if self.is_skinned else "a node transform or scale animation"
            out.append(f"the deformed mesh spans {spread:.3g} scene units, {spread / world:.3g}x its rest size: "
                       f"{cause}")
        return out

    def _corrective_bound(self, pose=None, *, mode=None, weights=None, animation=None, time=0.0, joints=None
                          ) -> float:
        """An upper bound of the length of the corrective (:meth:`corrective`) at a request, found from its
        activations alone where the rows are the morph targets (``√3 · Σ_k |a_k| · largest_k``,
        ``MeshGeometry.largest_target_deltas``, widened by :data:`BOUND_MARGIN` for rounding and half storage);
        infinite where they are not (weighted PSD's per-vertex coefficients). A result well inside
        :data:`ABSURD_DISPLACEMENT` is then known without a second pass over 1.5 GB of deltas."""
        rig, kind = self.for_mode(mode)
        static = rig.static_inputs(kind, normals=False)
        if static.weighted is not None or static.coefficients.shape[1] != self.geometry.target_count:
            return np.inf
        frame = rig.frame_inputs(pose, mode=kind, weights=weights, animation=animation, time=time, joints=joints)
        largest = self.geometry.largest_target_deltas()
        with np.errstate(all="ignore"):
            bound = float(np.abs(np.asarray(frame.activations, np.float64)) @ largest) * np.sqrt(3.0)
        return bound * (1.0 + BOUND_MARGIN) if np.isfinite(bound) else np.inf

    # ----------------------------------------------------------------- understanding the interpolant
    def example_activations(self, pose: Mapping[str, float] | None = None) -> dict[str, float]:
        """How much each example's corrective contributes at ``pose`` (its driver's cardinal weight of it).

        For RBF this is ``ψ(x)ᵀ Ψ⁻¹`` (row of the cardinal basis: 1 at its own example, 0 at its driver's others); for
        Shepard the normalised inverse-distance weights. Weighted PSD is plotted with its plain-RBF cardinal weights.
        """
        s = self.solved
        weights = np.concatenate(s.cardinal_weights(self.pose_space.normalise(pose)))
        return {name: float(x) for name, x in zip(s.names, weights) if name != IMPLICIT_DEFAULT_NAME}

    def example_pose(self, name: str) -> dict[str, float]:
        """The complete pose of a named example."""
        if self.pose_space is None:
            raise PsdError("this file has no pose space, so it has no examples", file=self.source)
        for e in self.pose_space.examples:
            if e.name == name:
                return self.pose_space.complete(e.pose)
        raise PsdError(f"unknown example {name!r}; the rig has {', '.join(self.example_names) or 'none'}",
                       file=self.source, pointer="/extras/psd/examples")
