"""Draw and read back a pose-space-deformed mesh on the GPU.

:class:`MeshRenderer` uploads a :class:`~viewer.core.frame.StaticInputs` once, takes a
:class:`~viewer.core.frame.FrameInputs` per pose and runs ``shaders/mesh.vert`` — rest → pose-space corrective
(rest space) → linear blend skinning → projection, the twin of ``viewer.core.deform.deform_cpu`` — either into
the bound framebuffer (:meth:`MeshRenderer.draw`) or through transform feedback (:meth:`MeshRenderer.read_positions`,
the very same vertex program, so what the tests read back is what is drawn).

Normals: the rest normal plus the blended ``normal_coefficients`` when the mesh has them, skinned with the blended
matrix's upper 3×3. ``normal_coefficients=None`` means "no normal delta": the corrective moves the surface but
keeps the rest normal (the rig derives per-example normal deltas at solve time where it can).

Data paths (limits checked before upload; layouts in ``viewer/gpu/textures.py`` and ``shaders/deform.glsl``):

- bone matrices: RGBA32F texture, 4 texels per matrix (one per column), ``FrameInputs.bone_texels`` as is;
- coefficients / normal coefficients ``(V, C, 3)``: vertex-major RGBA32F textures, wrapped and split;
- plain PSD, Shepard, blend shapes: activations ``(C,)`` as a vec4-packed uniform array;
- weighted PSD: per-vertex kernel in the shader from an axis-weight texture, the example centres and the pose
  as vec4-packed uniforms.

:class:`PassthroughRenderer` draws already-deformed geometry (e.g. CPU output) with the same fragment stage.
"""

from __future__ import annotations

import dataclasses
import math

import moderngl
import numpy as np

from viewer.core.camera import Camera
from viewer.core.frame import ACTIVATION_WEIGHTED, FrameInputs, StaticInputs
from viewer.core.kernels import KERNELS
from viewer.core.shading import LIGHTING_PRESETS
from viewer.errors import GLBackendError, PsdError
from viewer.gpu.context import GLLimits, check_errors, clear_errors, parking_framebuffer
from viewer.gpu.shaders import build_program
from viewer.gpu.textures import (
    MAX_SPLIT_TEXTURES,
    TEXTURE_BYTE_LIMIT,
    BoneTexture,
    VertexTextures,
    activation_groups,
    coefficient_blocks,
    pack_vec4,
)

LIGHTING_IDS = {name: i for i, name in enumerate(LIGHTING_PRESETS)}  # u_lighting in mesh.frag
MAX_SKIN_SETS = 4  # JOINTS_0..3 / WEIGHTS_0..3: 16 influences per vertex
UNIFORM_VECTOR_MARGIN = 32  # vec4 slots kept for the matrices and scalars besides the arrays
HEATMAP_SAMPLE = 4096  # vertices sampled on the CPU to choose an automatic heat-map scale
HEATMAP_PERCENTILE = 98.0  # automatic heat-map scale: this percentile of the moving vertices' |corrective|
HEATMAP_FLOOR = 1e-3  # automatic heat-map scale is at least this fraction of the rest bounding-box diagonal
DEFAULT_COLOR = (0.78, 0.76, 0.74, 1.0)  # sRGB clay

# Texture units: bones, then the coefficient textures, the normal-coefficient textures, the axis weights.
_BONE_UNIT = 0
_COEFF_UNIT = 1


@dataclasses.dataclass
class DrawStyle:
    """How :meth:`MeshRenderer.draw` shades.

    heatmap : colour by |pose-space corrective| (rest space) instead of the material colour.
    heatmap_scale : displacement that maps to the top of the ramp (rest-space units); None: automatic, the
        ``HEATMAP_PERCENTILE`` percentile of |corrective| over the moving vertices of a fixed vertex sample (CPU),
        at least ``HEATMAP_FLOOR`` × the rest bounding-box diagonal.
    wireframe : overlay triangle edges (single pass, geometry shader).
    lighting : ``"studio"`` (key + fill + rim), ``"headlight"`` or ``"normals"`` (normal as colour).
    background : sRGB clear colour, components in [0, 1].
    """

    heatmap: bool = False
    heatmap_scale: float | None = None
    wireframe: bool = False
    lighting: str = "studio"
    background: tuple[float, float, float] = (0.17, 0.18, 0.20)
    wire_color: tuple[float, float, float, float] = (0.06, 0.06, 0.07, 0.8)
    wire_width: float = 0.6  # pixels from the edge at half coverage

    def lighting_id(self) -> int:
        if self.lighting not in LIGHTING_IDS:
            raise PsdError(f"unknown lighting {self.lighting!r}, expected one of {', '.join(LIGHTING_IDS)}")
        return LIGHTING_IDS[self.lighting]


def light_directions(camera: Camera) -> dict[str, np.ndarray]:
    """World-space directions towards the key (upper left, in front), fill (right) and rim (behind) lights.

    They turn with the camera, so the model is always lit from the viewer's side.
    """
    right, up, back = camera.basis()

    def unit(v):
        return (v / np.linalg.norm(v)).astype(np.float32)

    return {
        "u_key_dir": unit(-0.65 * right + 0.6 * up + 0.45 * back),
        "u_fill_dir": unit(0.75 * right - 0.1 * up + 0.5 * back),
        "u_rim_dir": unit(0.25 * right + 0.45 * up - 0.85 * back),
    }


def _set(program: moderngl.Program, name: str, value) -> None:
    """Set a uniform if the compiler kept it (unused uniforms are optimised away)."""
    if name not in program:
        return
    member = program[name]
    if isinstance(value, (bytes, bytearray)):
        member.write(value)
    elif isinstance(value, np.ndarray):
        member.write(np.ascontiguousarray(value, dtype=np.float32).tobytes())
    else:
        member.value = value


def _matrix_bytes(m: np.ndarray) -> bytes:
    """A column-vector (4, 4) matrix as GLSL's column-major mat4."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T, dtype=np.float32).tobytes()


def _shade(ctx: moderngl.Context, program: moderngl.Program, vao: moderngl.VertexArray, camera: Camera,
           viewport: tuple[int, int, int, int], style: DrawStyle, heatmap_scale: float, clear: bool,
           has_triangles: bool = True) -> None:
    """The fragment-side uniforms and state shared by both renderers, then the draw (a mesh without triangles,
    e.g. a point primitive, still gets its viewport cleared)."""
    x, y, w, h = (int(v) for v in viewport)
    lighting = style.lighting_id()
    ctx.viewport = (x, y, w, h)
    if clear:
        ctx.scissor = (x, y, w, h)
        ctx.clear(*style.background, 1.0, depth=1.0)
        ctx.scissor = None
    if not has_triangles:
        return
    _set(program, "u_view_projection", _matrix_bytes(camera.view_projection(w / max(h, 1))))
    _set(program, "u_eye", camera.eye().astype(np.float32))
    _set(program, "u_lighting", lighting)
    _set(program, "u_heatmap", bool(style.heatmap))
    _set(program, "u_heatmap_scale", float(heatmap_scale))
    _set(program, "u_viewport_size", (float(w), float(h)))
    _set(program, "u_wire_color", tuple(float(c) for c in style.wire_color))
    _set(program, "u_wire_width", float(style.wire_width))
    for name, direction in light_directions(camera).items():
        _set(program, name, direction)
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.disable(moderngl.CULL_FACE)  # two-sided
    vao.render(moderngl.TRIANGLES)
    ctx.disable(moderngl.DEPTH_TEST)


def _rest_diagonal(positions: np.ndarray) -> float:
    if len(positions) == 0:
        return 1.0
    return float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0))) or 1.0


class MeshRenderer:
    """GPU deformation and drawing of one mesh.

    Parameters
    ----------
    ctx : moderngl.Context
        From ``viewer.gpu.context`` (headless or the window's).
    static : StaticInputs
        Uploaded once.
    byte_limit : int
        Largest coefficient texture in bytes (default :data:`~viewer.gpu.textures.TEXTURE_BYTE_LIMIT`; tests
        lower it to force a split).

    Raises
    ------
    GLBackendError
        When the mesh does not fit the context's limits (checked before upload), a shader fails, or GL reports an
        error after an upload.
    """

    def __init__(self, ctx: moderngl.Context, static: StaticInputs, *, byte_limit: int = TEXTURE_BYTE_LIMIT):
        self.ctx = ctx
        self.static = static
        self.limits = GLLimits.of(ctx)
        self.vertex_count = static.vertex_count
        self._byte_limit = byte_limit
        self._buffers: list[moderngl.Buffer] = []
        self._textures: list[VertexTextures] = []
        self._programs: dict[tuple, moderngl.Program] = {}
        self._vaos: dict[tuple, moderngl.VertexArray] = {}
        self._bones: BoneTexture | None = None
        self._feedback_buffer: moderngl.Buffer | None = None
        self._frame: FrameInputs | None = None
        self._frame_bytes: bytes = b""
        self._skinned = False
        self._version = 0
        self._readback: tuple[int, np.ndarray] | None = None
        self._heat_scale: tuple[int, float] | None = None
        self._diagonal = _rest_diagonal(np.asarray(static.rest_positions))
        self._defines = self._plan(static)  # every limit checked here, before anything is uploaded
        try:
            self._upload(static)
        except BaseException:
            self.release()
            raise

    # ---- planning and upload -----------------------------------------------------------------------------------
    def _plan(self, static: StaticInputs) -> dict[str, int]:
        from viewer.gpu.textures import plan_vertex_layout

        v = self.vertex_count
        coefficients = np.asarray(static.coefficients)
        if coefficients.ndim != 3 or coefficients.shape[0] != v or coefficients.shape[2] != 3:
            raise PsdError(f"coefficients have shape {coefficients.shape}, expected ({v}, C, 3)")
        c = coefficients.shape[1]
        self.coefficient_count = c
        groups = activation_groups(c)
        limits = self.limits
        d = {k: 0 for k in ("HAS_CORRECTIVE", "HAS_NORMAL_COEFFICIENTS", "COEFF_TEXTURES", "WEIGHTED", "KERNEL",
                            "EXAMPLE_COUNT", "AXIS_COUNT", "AXIS_WIDTH", "HAS_SKIN", "HAS_VERTEX_COLOR")}
        d.update(COEFF_STRIDE=1, COEFF_WIDTH=1, COEFF_VPT=1, ACTIVATION_GROUPS=groups, POLYNOMIAL=-1, AXIS_VEC4S=1,
                 CENTER_VEC4S=1, SKIN_SETS=1)
        units = 1
        uniform_vectors = UNIFORM_VECTOR_MARGIN
        if c:
            layout = plan_vertex_layout(v, 3 * groups, max_size=limits.max_texture_size, byte_limit=self._byte_limit,
                                        max_textures=MAX_SPLIT_TEXTURES, what="pose-space coefficients")
            self.coefficient_layout = layout
            d.update(HAS_CORRECTIVE=1, COEFF_TEXTURES=layout.texture_count, COEFF_STRIDE=layout.stride,
                     COEFF_WIDTH=layout.width, COEFF_VPT=layout.vertices_per_texture)
            units += layout.texture_count
            if static.normal_coefficients is not None:
                if np.shape(static.normal_coefficients) != coefficients.shape:
                    raise PsdError(f"normal_coefficients have shape {np.shape(static.normal_coefficients)}, "
                                   f"expected {coefficients.shape} like the coefficients")
                d["HAS_NORMAL_COEFFICIENTS"] = 1
                units += layout.texture_count
            if static.weighted is not None:
                wp = static.weighted
                n, a = np.shape(wp.centers)
                expected = n + (1 if wp.polynomial >= 0 else 0) + (a if wp.polynomial == 1 else 0)
                if expected != c:
                    raise PsdError(f"weighted PSD with {n} examples, {a} axes and polynomial {wp.polynomial} has "
                                   f"{expected} basis functions, but the coefficients have {c}")
                if np.shape(wp.axis_weights) != (v, a):
                    raise PsdError(f"axis_weights have shape {np.shape(wp.axis_weights)}, expected ({v}, {a})")
                if wp.kernel not in KERNELS:
                    raise PsdError(f"unknown kernel {wp.kernel!r}, expected one of {', '.join(KERNELS)}")
                av = activation_groups(a)
                axis_layout = plan_vertex_layout(v, av, max_size=limits.max_texture_size, byte_limit=self._byte_limit,
                                                 max_textures=1, what="weighted-PSD axis weights")
                d.update(WEIGHTED=1, KERNEL=KERNELS[wp.kernel].id, POLYNOMIAL=int(wp.polynomial), EXAMPLE_COUNT=n,
                         AXIS_COUNT=a, AXIS_VEC4S=av, CENTER_VEC4S=max(1, n * av), AXIS_WIDTH=axis_layout.width)
                units += 1
                uniform_vectors += av + n * av
            else:
                uniform_vectors += groups
        if uniform_vectors > limits.max_vertex_uniform_vectors:
            raise GLBackendError(
                f"the vertex shader needs {uniform_vectors} uniform vec4 slots for {c} basis functions, the context "
                f"allows {limits.max_vertex_uniform_vectors} (GL_MAX_VERTEX_UNIFORM_VECTORS)")
        if units > limits.max_vertex_texture_units:
            raise GLBackendError(f"the vertex shader needs {units} textures, the context allows "
                                 f"{limits.max_vertex_texture_units} (GL_MAX_VERTEX_TEXTURE_IMAGE_UNITS)")
        if static.joints is not None:
            k = np.shape(static.joints)[1]
            sets = max(1, math.ceil(k / 4))
            if sets > MAX_SKIN_SETS or np.shape(static.weights) != np.shape(static.joints):
                raise PsdError(f"skinning with joints {np.shape(static.joints)} and weights {np.shape(static.weights)}:"
                               f" expected equal shapes (V, K) with K <= {4 * MAX_SKIN_SETS}")
            d["SKIN_SETS"] = sets
            self._max_joint = int(np.max(static.joints)) if static.joints.size else -1
        if static.base_color is not None:
            d["HAS_VERTEX_COLOR"] = 1
        return d

    def _buffer(self, array: np.ndarray) -> moderngl.Buffer:
        buffer = self.ctx.buffer(np.ascontiguousarray(array).tobytes() or b"\0" * 4)
        self._buffers.append(buffer)
        return buffer

    def _upload(self, static: StaticInputs) -> None:
        ctx = self.ctx
        clear_errors(ctx)
        d = self._defines
        self._content = [(self._buffer(np.asarray(static.rest_positions, dtype=np.float32)), "3f", "a_position"),
                         (self._buffer(np.asarray(static.rest_normals, dtype=np.float32)), "3f", "a_normal")]
        if d["HAS_VERTEX_COLOR"]:
            self._content.append((self._buffer(np.asarray(static.base_color, dtype=np.float32)), "4f", "a_color"))
        self._skin_content = []
        if static.joints is not None:
            v, k = np.shape(static.joints)
            kp = 4 * d["SKIN_SETS"]
            joints = np.zeros((v, kp), dtype=np.uint32)
            weights = np.zeros((v, kp), dtype=np.float32)
            joints[:, :k] = static.joints
            weights[:, :k] = static.weights
            for s in range(d["SKIN_SETS"]):
                self._skin_content.append((self._buffer(joints[:, 4 * s:4 * s + 4]), "4u4", f"a_joints{s}"))
                self._skin_content.append((self._buffer(weights[:, 4 * s:4 * s + 4]), "4f", f"a_weights{s}"))
        indices = np.asarray(static.indices, dtype=np.uint32).reshape(-1)
        self._index_count = len(indices)
        self._index_buffer = self._buffer(indices)
        check_errors(ctx, "uploading the vertex buffers")
        self._samplers = {}
        unit = _COEFF_UNIT
        if d["HAS_CORRECTIVE"]:
            coeff = VertexTextures(ctx, coefficient_blocks(np.asarray(static.coefficients, dtype=np.float32)),
                                   limits=self.limits, byte_limit=self._byte_limit, what="pose-space coefficients")
            self._textures.append(coeff)
            self._coeff_textures = (coeff, unit)
            for i in range(len(coeff.textures)):
                self._samplers[f"u_coefficients{i}"] = unit + i
            unit += len(coeff.textures)
            if d["HAS_NORMAL_COEFFICIENTS"]:
                normal = VertexTextures(ctx, coefficient_blocks(np.asarray(static.normal_coefficients, dtype=np.float32)),
                                        limits=self.limits, byte_limit=self._byte_limit, what="normal coefficients")
                self._textures.append(normal)
                for i in range(len(normal.textures)):
                    self._samplers[f"u_normal_coefficients{i}"] = unit + i
                normal_unit = unit
                unit += len(normal.textures)
                self._normal_textures = (normal, normal_unit)
            if d["WEIGHTED"]:
                wp = static.weighted
                av = d["AXIS_VEC4S"]
                padded = np.zeros((self.vertex_count, 4 * av), dtype=np.float32)
                padded[:, : d["AXIS_COUNT"]] = wp.axis_weights
                axis = VertexTextures(ctx, padded, limits=self.limits, byte_limit=self._byte_limit, max_textures=1,
                                      what="weighted-PSD axis weights")
                self._textures.append(axis)
                self._samplers["u_axis_weights"] = unit
                self._axis_textures = (axis, unit)
                centers = np.zeros((max(1, d["EXAMPLE_COUNT"]), 4 * av), dtype=np.float32)
                centers[: d["EXAMPLE_COUNT"], : d["AXIS_COUNT"]] = wp.centers
                self._centers_bytes = centers.tobytes()
        self._samplers["u_bones"] = _BONE_UNIT

    # ---- programs ----------------------------------------------------------------------------------------------
    def _program(self, kind: str) -> tuple[moderngl.Program, moderngl.VertexArray]:
        """``kind``: "draw", "wire" or "feedback"; compiled on first use for the current skinning state."""
        key = (kind, self._skinned)
        if key not in self._programs:
            defines = dict(self._defines, HAS_SKIN=int(self._skinned), WIREFRAME=int(kind == "wire"))
            if kind == "feedback":
                program = build_program(self.ctx, "mesh.vert", defines=defines,
                                        varyings=("Vertex.world_position", "Vertex.world_normal"))
            else:
                program = build_program(self.ctx, "mesh.vert", "mesh.frag", defines=defines,
                                        geometry="wireframe.geom" if kind == "wire" else None)
            for name, unit in self._samplers.items():
                _set(program, name, unit)
            if self._defines["WEIGHTED"]:
                _set(program, "u_centers", self._centers_bytes)
                _set(program, "u_sigma", float(self.static.weighted.sigma))
            content = self._content + (self._skin_content if self._skinned else [])
            if kind == "feedback":
                vao = self.ctx.vertex_array(program, content, skip_errors=True)
            else:
                vao = self.ctx.vertex_array(program, content, self._index_buffer, index_element_size=4,
                                            skip_errors=True)
            self._programs[key] = program
            self._vaos[key] = vao
        return self._programs[key], self._vaos[key]

    def _bind(self, program: moderngl.Program) -> None:
        """Per-frame uniforms and textures for ``program``."""
        frame = self._frame
        if frame is None:
            raise PsdError("MeshRenderer.update(frame) must be called before draw or readback")
        d = self._defines
        if d["HAS_CORRECTIVE"]:
            _set(program, "u_pose" if d["WEIGHTED"] else "u_activations", self._frame_bytes)
        for attr in ("_coeff_textures", "_normal_textures", "_axis_textures"):
            if hasattr(self, attr):
                textures, unit = getattr(self, attr)
                textures.use(unit)
        if self._skinned:
            self._bones.use(_BONE_UNIT)
            _set(program, "u_bone_width", self._bones.width)
        else:
            _set(program, "u_model", _matrix_bytes(frame.model_matrix))
        _set(program, "u_base_color", DEFAULT_COLOR)

    # ---- per frame ---------------------------------------------------------------------------------------------
    def update(self, frame: FrameInputs) -> None:
        """Take a new pose: activations (or the WPSD pose) and bone matrices. Cheap: a few KB of uploads."""
        d = self._defines
        activations = np.asarray(frame.activations, dtype=np.float32).ravel()
        if d["HAS_CORRECTIVE"]:
            if d["WEIGHTED"]:
                if frame.activation_mode != ACTIVATION_WEIGHTED or len(activations) != d["AXIS_COUNT"]:
                    raise PsdError(f"weighted-PSD mesh needs activation_mode ACTIVATION_WEIGHTED and a pose of "
                                   f"{d['AXIS_COUNT']} axes, got mode {frame.activation_mode} with {len(activations)}")
                self._frame_bytes = pack_vec4(activations, d["AXIS_VEC4S"])
            else:
                if frame.activation_mode == ACTIVATION_WEIGHTED or len(activations) != self.coefficient_count:
                    raise PsdError(f"mesh with {self.coefficient_count} basis functions needs as many uniform "
                                   f"activations, got mode {frame.activation_mode} with {len(activations)}")
                self._frame_bytes = pack_vec4(activations, d["ACTIVATION_GROUPS"])
        self._skinned = self.static.joints is not None and frame.bone_texels is not None
        if self._skinned:
            texels = np.asarray(frame.bone_texels, dtype=np.float32).reshape(-1, 4)
            if self._max_joint >= len(texels) // 4:
                raise PsdError(f"vertices use joint {self._max_joint} but the frame has {len(texels) // 4} bone matrices")
            if self._bones is None or self._bones.texel_count != len(texels):
                if self._bones is not None:
                    self._bones.release()
                    self._bones = None
                self._bones = BoneTexture(self.ctx, len(texels), limits=self.limits)
            clear_errors(self.ctx)
            self._bones.write(texels)
            check_errors(self.ctx, f"uploading {len(texels) // 4} bone matrices")
        self._frame = frame
        self._version += 1

    def draw(self, camera: Camera, viewport: tuple[int, int, int, int], *, style: DrawStyle | None = None,
             clear: bool = True) -> None:
        """Draw into the currently bound framebuffer.

        Parameters
        ----------
        camera : Camera
        viewport : (x, y, w, h) pixels
        style : DrawStyle
        clear : bool
            Clear the viewport (scissored) to ``style.background`` and depth 1 first.

        Depth testing is enabled for the draw and disabled after it; culling is off (two-sided).
        """
        style = style or DrawStyle()
        program, vao = self._program("wire" if style.wireframe else "draw")
        self._bind(program)
        scale = style.heatmap_scale if style.heatmap_scale is not None else (
            self.auto_heatmap_scale() if style.heatmap else 1.0)
        _shade(self.ctx, program, vao, camera, viewport, style, scale, clear, self._index_count > 0)

    def auto_heatmap_scale(self) -> float:
        """The automatic heat-map scale of the current frame (see :class:`DrawStyle`)."""
        if self._heat_scale is not None and self._heat_scale[0] == self._version:
            return self._heat_scale[1]
        from viewer.core.deform import pose_space_displacement

        floor = HEATMAP_FLOOR * self._diagonal
        value = floor
        if self.coefficient_count and self._frame is not None:
            step = max(1, self.vertex_count // HEATMAP_SAMPLE)
            sample = np.arange(0, self.vertex_count, step)
            coefficients = np.asarray(self.static.coefficients)[sample]
            activations = np.asarray(self._frame.activations, dtype=np.float32)
            if self._defines["WEIGHTED"]:
                from viewer.core.wpsd import weighted_activations

                params = dataclasses.replace(self.static.weighted,
                                             axis_weights=np.asarray(self.static.weighted.axis_weights)[sample])
                activations = weighted_activations(params, activations)
            magnitude = np.linalg.norm(pose_space_displacement(coefficients, activations), axis=1)
            moving = magnitude[magnitude > floor]
            if len(moving):  # a percentile, so one spike does not turn the rest of the map blue
                value = float(np.percentile(moving, HEATMAP_PERCENTILE))
        self._heat_scale = (self._version, value)
        return value

    def _feedback(self) -> np.ndarray:
        if self._readback is not None and self._readback[0] == self._version:
            return self._readback[1]
        v = self.vertex_count
        if v == 0:
            return np.zeros((0, 6), dtype=np.float32)
        ctx = self.ctx
        program, vao = self._program("feedback")
        self._bind(program)
        clear_errors(ctx)  # before the buffer is made, so a refused allocation is reported below
        if self._feedback_buffer is None:
            self._feedback_buffer = ctx.buffer(reserve=v * 24)
        if ctx.fbo is None:
            parking_framebuffer(ctx).use()  # PERFORMANCE.md trap 1: no framebuffer bound, no feedback written
        vao.transform(self._feedback_buffer, mode=moderngl.POINTS, vertices=v)
        data = np.frombuffer(self._feedback_buffer.read(), dtype=np.float32).reshape(v, 6)
        check_errors(ctx, "transform feedback readback")
        self._readback = (self._version, data)
        return data

    def read_positions(self) -> np.ndarray:
        """Deformed world-space positions of the current frame, ``(V, 3) float32`` (transform feedback)."""
        return np.array(self._feedback()[:, :3])

    def read_normals(self) -> np.ndarray:
        """Deformed world-space unit normals of the current frame, ``(V, 3) float32``."""
        return np.array(self._feedback()[:, 3:])

    def release(self) -> None:
        """Free every GL object this renderer made. Safe to call twice."""
        for vao in self._vaos.values():
            vao.release()
        for program in self._programs.values():
            program.release()
        for textures in self._textures:
            textures.release()
        for buffer in self._buffers:
            buffer.release()
        for obj in (self._bones, self._feedback_buffer):
            if obj is not None:
                obj.release()
        self._vaos, self._programs, self._textures, self._buffers = {}, {}, [], []
        self._bones = self._feedback_buffer = None


class PassthroughRenderer:
    """Draw already-deformed geometry (world positions and normals) with the mesh fragment stage.

    Parameters
    ----------
    ctx : moderngl.Context
    indices : (T, 3) uint32
    base_color : (V, 4) float32 sRGB, optional
    """

    def __init__(self, ctx: moderngl.Context, indices: np.ndarray, *, base_color: np.ndarray | None = None):
        self.ctx = ctx
        self._indices = np.asarray(indices, dtype=np.uint32).reshape(-1)
        self._base_color = None if base_color is None else np.asarray(base_color, dtype=np.float32)
        self._programs: dict[bool, moderngl.Program] = {}
        self._vaos: dict[bool, moderngl.VertexArray] = {}
        self._buffers: list[moderngl.Buffer] = []
        clear_errors(ctx)
        self._index_buffer = ctx.buffer(self._indices.tobytes() or b"\0" * 4)
        check_errors(ctx, "uploading the index buffer")
        self._displacement_max = 0.0
        self._diagonal = 1.0

    def update(self, positions: np.ndarray, normals: np.ndarray, displacement: np.ndarray | None = None) -> None:
        """New geometry: ``(V, 3)`` world positions and normals, ``(V,)`` |corrective| for the heat map."""
        positions = np.asarray(positions, dtype=np.float32)
        displacement = (np.zeros(len(positions), np.float32) if displacement is None
                        else np.asarray(displacement, dtype=np.float32))
        for vao in self._vaos.values():
            vao.release()
        for buffer in self._buffers:
            buffer.release()
        self._vaos = {}
        clear_errors(self.ctx)
        self._buffers = [self.ctx.buffer(a.tobytes()) for a in
                         (positions, np.asarray(normals, dtype=np.float32), displacement)]
        if self._base_color is not None:
            self._buffers.append(self.ctx.buffer(self._base_color.tobytes()))
        check_errors(self.ctx, "uploading the deformed vertex buffers")
        self._displacement_max = float(displacement.max()) if len(displacement) else 0.0
        self._diagonal = _rest_diagonal(positions)

    def _program(self, wire: bool) -> tuple[moderngl.Program, moderngl.VertexArray]:
        if wire not in self._programs:
            defines = {"HAS_VERTEX_COLOR": int(self._base_color is not None), "WIREFRAME": int(wire)}
            self._programs[wire] = build_program(self.ctx, "passthrough.vert", "mesh.frag", defines=defines,
                                                 geometry="wireframe.geom" if wire else None)
        if wire not in self._vaos:
            content = [(self._buffers[0], "3f", "a_position"), (self._buffers[1], "3f", "a_normal"),
                       (self._buffers[2], "f", "a_displacement")]
            if self._base_color is not None:
                content.append((self._buffers[3], "4f", "a_color"))
            self._vaos[wire] = self.ctx.vertex_array(self._programs[wire], content, self._index_buffer,
                                                     index_element_size=4, skip_errors=True)
        return self._programs[wire], self._vaos[wire]

    def draw(self, camera: Camera, viewport: tuple[int, int, int, int], *, style: DrawStyle | None = None,
             clear: bool = True) -> None:
        """As :meth:`MeshRenderer.draw`."""
        if not self._buffers:
            raise PsdError("PassthroughRenderer.update(positions, normals) must be called before draw")
        style = style or DrawStyle()
        program, vao = self._program(style.wireframe)
        _set(program, "u_base_color", DEFAULT_COLOR)
        scale = style.heatmap_scale if style.heatmap_scale is not None else max(
            self._displacement_max, HEATMAP_FLOOR * self._diagonal)
        _shade(self.ctx, program, vao, camera, viewport, style, scale, clear, len(self._indices) > 0)

    def release(self) -> None:
        for obj in [*self._vaos.values(), *self._programs.values(), *self._buffers, self._index_buffer]:
            obj.release()
        self._vaos, self._programs, self._buffers = {}, {}, []
