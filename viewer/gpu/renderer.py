"""Draw and read back a pose-space-deformed mesh on the GPU.

:class:`MeshRenderer` uploads a :class:`~viewer.core.frame.StaticInputs` once, following its
:class:`~viewer.gpu.shader_plan.ShaderPlan` (made, and checked against the context's limits, before anything is
uploaded), takes a :class:`~viewer.core.frame.FrameInputs` per pose and runs ``shaders/mesh.vert`` — rest →
pose-space corrective (rest space) → linear blend skinning → projection, the twin of
``viewer.core.deform.deform_cpu`` — either into the bound framebuffer (:meth:`MeshRenderer.draw`) or through
transform feedback (:meth:`MeshRenderer.read_positions`, the very same vertex program, so what the tests read back
is what is drawn). The renderer owns GL objects only: planning is ``viewer.gpu.shader_plan``, layouts are
``viewer.core.texels``, the heat-map statistic is ``viewer.core.shading.heatmap_scale``.

Normals: the rest normal plus the blended ``normal_coefficients`` when the mesh has them, skinned with the blended
matrix's upper 3×3. ``normal_coefficients=None`` means "no normal delta": the corrective moves the surface but
keeps the rest normal.

Data paths (layouts in ``viewer/core/texels.py`` and ``shaders/texels.glsl``):

- bone matrices: RGBA32F texture, 4 texels per matrix (one per column), ``FrameInputs.bone_texels`` as is;
- coefficients / normal coefficients ``(V, C, 3)``: vertex-major RGBA32F textures, wrapped and split;
- plain PSD, Shepard, blend shapes: activations ``(C,)`` as a vec4-packed uniform array;
- weighted PSD: per-vertex kernel in the shader from an axis-weight texture, the example centres and the pose
  as vec4-packed uniforms.

:class:`PassthroughRenderer` draws already-deformed geometry (e.g. CPU output) with the same fragment stage.
"""

from __future__ import annotations

import dataclasses

import moderngl
import numpy as np

from viewer.core.camera import Camera
from viewer.core.corrective import pose_offsets
from viewer.core.deform import corrective_displacement
from viewer.core.frame import ACTIVATION_WEIGHTED, FrameInputs, StaticInputs
from viewer.core.geometry import bbox_diagonal
from viewer.core.shading import LIGHTING_PRESETS, heatmap_sample, heatmap_scale
from viewer.core.skinning import normal_matrix
from viewer.core.texels import (
    TEXTURE_BYTE_LIMIT,
    active_groups,
    block_texels,
    coefficient_rows,
    pack_ivec4,
    pack_vec4,
    target_texels,
)
from viewer.errors import PsdError
from viewer.gpu.context import check_errors, clear_errors, parking_framebuffer
from viewer.gpu.shader_plan import BONE_UNIT, GLLimits, plan_shader
from viewer.gpu.shaders import build_program
from viewer.gpu.textures import BoneTexture, TexelWriter, VertexTextures

LIGHTING_IDS = {name: i for i, name in enumerate(LIGHTING_PRESETS)}  # u_lighting in mesh.frag
DEFAULT_COLOR = (0.78, 0.76, 0.74, 1.0)  # sRGB clay


@dataclasses.dataclass
class DrawStyle:
    """How :meth:`MeshRenderer.draw` shades.

    heatmap : colour by |pose-space corrective| (rest space) instead of the material colour.
    heatmap_scale : displacement that maps to the top of the ramp (rest-space units); None: automatic
        (``viewer.core.shading.heatmap_scale`` over a fixed vertex sample, on the CPU).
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


def texture_order(triangles: np.ndarray, texture_ids: np.ndarray | None) -> tuple[np.ndarray, list[tuple]]:
    """Triangles grouped by their base-colour texture (each group in :func:`vertex_cache_order`), and the draw
    ranges ``(first index, index count, texture id or -1)``: one draw call per texture."""
    tri = np.asarray(triangles).reshape(-1, 3)
    if texture_ids is None or not len(tri):
        return vertex_cache_order(tri), [(0, 3 * len(tri), -1)]
    of_triangle = np.asarray(texture_ids)[tri[:, 0]]
    order = np.lexsort((tri.min(axis=1), of_triangle))
    tri, of_triangle = tri[order], of_triangle[order]
    starts = np.flatnonzero(np.r_[True, of_triangle[1:] != of_triangle[:-1]])
    ends = np.r_[starts[1:], len(tri)]
    return tri, [(3 * int(a), 3 * int(b - a), int(of_triangle[a])) for a, b in zip(starts, ends)]


#: glTF sampler enums → moderngl (MIRRORED_REPEAT, which moderngl's repeat flags cannot say, repeats).
_MIPMAP_FILTERS = {9984: moderngl.NEAREST_MIPMAP_NEAREST, 9985: moderngl.LINEAR_MIPMAP_NEAREST,
                   9986: moderngl.NEAREST_MIPMAP_LINEAR, 9987: moderngl.LINEAR_MIPMAP_LINEAR,
                   9728: moderngl.NEAREST, 9729: moderngl.LINEAR}


def upload_base_textures(ctx: moderngl.Context, textures) -> list[moderngl.Texture]:
    """Each ``viewer.core.model.Texture`` as an RGBA8 texture with its sampler's wrap and filters (mipmaps when the
    minification filter uses them). Rows go up top first: glTF's uv (0, 0) is the image's first row."""
    out = []
    clear_errors(ctx)
    for t in textures or []:
        image = np.ascontiguousarray(t.image, dtype=np.uint8)
        tex = ctx.texture((image.shape[1], image.shape[0]), 4, image.tobytes())
        tex.repeat_x = t.wrap_s != 33071
        tex.repeat_y = t.wrap_t != 33071
        minf = _MIPMAP_FILTERS.get(t.min_filter, moderngl.LINEAR_MIPMAP_LINEAR)
        tex.filter = (minf, moderngl.NEAREST if t.mag_filter == 9728 else moderngl.LINEAR)
        if t.min_filter in (9984, 9985, 9986, 9987):
            tex.build_mipmaps()
        out.append(tex)
    check_errors(ctx, f"uploading {len(out)} base-colour texture(s)")
    return out


def _draw_ranges(ctx, program, vao, ranges, textures, unit: int) -> None:
    """One draw per range, its texture bound (``u_textured`` says whether it has one)."""
    if len(ranges) == 1 and ranges[0][2] < 0:
        _set(program, "u_textured", False)
        vao.render(moderngl.TRIANGLES)
        return
    _set(program, "u_base_texture", unit)
    for first, count, texture in ranges:
        textured = 0 <= texture < len(textures)
        if textured:
            textures[texture].use(unit)
        _set(program, "u_textured", textured)
        vao.render(moderngl.TRIANGLES, vertices=count, first=first)


def vertex_cache_order(triangles: np.ndarray) -> np.ndarray:
    """The triangles reordered for the post-transform vertex cache: sorted by their smallest vertex index, so that
    triangles sharing vertices are drawn near each other and a shared vertex is shaded fewer times (the face's
    vertex stage on llvmpipe: 7.5 to 4.8 ms; a real GPU's cache profits the same way). Each triangle keeps its
    winding; only the order changes, which depth testing makes invisible except where surfaces coincide."""
    tri = np.asarray(triangles).reshape(-1, 3)
    if len(tri) < 2:
        return tri
    return tri[np.argsort(tri.min(axis=1), kind="stable")]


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
           has_triangles: bool = True, ranges=None, textures=(), texture_unit: int = 0) -> None:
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
    _draw_ranges(ctx, program, vao, ranges or [(0, 0, -1)], textures, texture_unit)
    ctx.disable(moderngl.DEPTH_TEST)


class MeshRenderer:
    """GPU deformation and drawing of one mesh.

    Parameters
    ----------
    ctx : moderngl.Context
        From ``viewer.gpu.context`` (headless or the window's).
    static : StaticInputs
        Uploaded once.
    byte_limit : int
        Largest coefficient texture in bytes (default :data:`~viewer.core.texels.TEXTURE_BYTE_LIMIT`; tests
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
        self.plan = plan_shader(static, self.limits, byte_limit=byte_limit)  # every limit checked, nothing uploaded
        self.coefficient_count = self.plan.coefficient_count
        coefficients = self.plan.texture_set("u_coefficients")
        self.coefficient_layout = coefficients.layout if coefficients is not None else None
        self._byte_limit = byte_limit
        self._buffers: list[moderngl.Buffer] = []
        self._textures: list[tuple[VertexTextures, int]] = []  # (textures, first unit), bound every frame
        self._texture_names: list[str] = []  # the sampler of each
        self._programs: dict[tuple, moderngl.Program] = {}
        self._vaos: dict[tuple, moderngl.VertexArray] = {}
        self._bones: BoneTexture | None = None
        self._feedback_buffer: moderngl.Buffer | None = None
        self._frame: FrameInputs | None = None
        self._frame_bytes: bytes = b""
        self._active: tuple[bytes, int] = (b"", 0)  # u_active_groups, u_active_count (plain activations)
        self._skinned = False
        self._version = 0
        self._readback: tuple[int, np.ndarray] | None = None
        self._heat_scale: tuple[int, float] | None = None
        self._diagonal = bbox_diagonal(static.rest_positions) or 1.0
        self._offsets_bytes = b""  # u_offsets of the frame (weighted PSD)
        self._base_textures: list[moderngl.Texture] = []
        self._ranges: list[tuple] = []
        self._texture_unit = max(self.plan.samplers.values(), default=BONE_UNIT) + 1
        self._texel_writer: TexelWriter | None = None  # made at the first live-link upload
        try:
            self._upload(static)
        except BaseException:
            self.release()
            raise

    # ---- upload ------------------------------------------------------------------------------------------------
    def _buffer(self, array: np.ndarray) -> moderngl.Buffer:
        buffer = self.ctx.buffer(np.ascontiguousarray(array).tobytes() or b"\0" * 4)
        self._buffers.append(buffer)
        return buffer

    def _upload(self, static: StaticInputs) -> None:
        ctx = self.ctx
        clear_errors(ctx)
        plan = self.plan
        d = plan.defines
        self._content = [(self._buffer(np.asarray(static.rest_positions, dtype=np.float32)), "3f", "a_position"),
                         (self._buffer(np.asarray(static.rest_normals, dtype=np.float32)), "3f", "a_normal")]
        if d["HAS_VERTEX_COLOR"]:
            self._content.append((self._buffer(np.asarray(static.base_color, dtype=np.float32)), "4f", "a_color"))
        if d["SPARSE"]:
            self._content.append((self._buffer(np.asarray(static.slots, dtype=np.int32)), "i", "a_slot"))
        self._skin_content = []
        if static.joints is not None:
            v, k = np.shape(static.joints)
            kp = 4 * plan.skin_sets
            joints = np.zeros((v, kp), dtype=np.uint32)
            weights = np.zeros((v, kp), dtype=np.float32)
            joints[:, :k] = static.joints
            weights[:, :k] = static.weights
            for s in range(plan.skin_sets):
                self._skin_content.append((self._buffer(joints[:, 4 * s:4 * s + 4]), "4u4", f"a_joints{s}"))
                self._skin_content.append((self._buffer(weights[:, 4 * s:4 * s + 4]), "4f", f"a_weights{s}"))
        if d["HAS_TEXTURE"]:
            self._content.append((self._buffer(np.asarray(static.uv, dtype=np.float32)), "2f", "a_uv"))
            self._base_textures = upload_base_textures(ctx, static.textures)
        triangles, self._ranges = texture_order(np.asarray(static.indices, dtype=np.uint32),
                                                static.texture_ids if d["HAS_TEXTURE"] else None)
        indices = triangles.reshape(-1)
        self._index_count = len(indices)
        self._index_buffer = self._buffer(indices)
        check_errors(ctx, "uploading the vertex buffers")
        what = {"u_coefficients": "pose-space coefficients", "u_normal_coefficients": "normal coefficients",
                "u_axis_weights": "weighted-PSD axis weights"}
        for tset in plan.texture_sets:
            textures = VertexTextures(ctx, self._texture_data(tset.name), limits=self.limits,
                                      byte_limit=self._byte_limit, max_textures=tset.layout.texture_count,
                                      what=what[tset.name])
            self._textures.append((textures, tset.first_unit))
            self._texture_names.append(tset.name)
        if plan.weighted:
            sigmas = np.zeros(4 * d["SIGMA_VEC4S"], np.float32)
            sigmas[:d["EXAMPLE_COUNT"]] = static.weighted.sigmas()
            self._sigmas_bytes = sigmas.tobytes()

    def _texture_data(self, name: str):
        """The rows of texture set ``name``, made band by band as they are written (``texels.BlockRows``)."""
        static = self.static
        if name == "u_coefficients":
            return coefficient_rows(static.coefficients)
        if name == "u_normal_coefficients":
            return coefficient_rows(static.normal_coefficients)
        return self._axis_weight_blocks()

    def rewrite_vertices(self, a: int, b: int) -> None:
        """Upload the per-vertex data of vertices ``a .. b - 1`` again (the rows that hold them, not every texture):
        the viewer's live link replaced a morph target there in place (``MeshGeometry.replace_target``), and the
        coefficients this renderer was made from are views of it."""
        clear_errors(self.ctx)
        if self.static.slots is not None:  # stored rows: those of the vertices in the range that have one
            slots = np.asarray(self.static.slots)[a:b]
            slots = slots[slots >= 0]
            if not len(slots):
                return
            a, b = int(slots.min()), int(slots.max()) + 1
        for (textures, _unit), name in zip(self._textures, self._texture_names):
            if name != "u_axis_weights":
                textures.rewrite(self._texture_data(name), a, b)
        self._version += 1  # (the heat-map scale and the readback are found again)
        check_errors(self.ctx, f"uploading vertices {a}..{b} again")

    def rewrite_target(self, replaced) -> None:
        """Upload what one replaced morph target changed (``MeshGeometry.replace_target``'s
        :class:`~viewer.core.mesh_geometry.TargetReplacement`): the texels holding that target, of the vertices
        whose position deltas changed and of those whose normal deltas were derived again (one ring further), and
        no other target's. Where this renderer's rows are not the morph targets themselves, one per coefficient
        and vertex (weighted PSD's, or stored rows of some vertices only), the rows of the whole changed range
        are made and written again (:meth:`rewrite_vertices`)."""
        static = self.static
        k = replaced.target
        if static.slots is not None or static.weighted is not None or k >= static.coefficients.shape[1]:
            if replaced.range[1] > replaced.range[0]:
                self.rewrite_vertices(*replaced.range)
            return
        clear_errors(self.ctx)
        texels = target_texels(k)
        for (textures, _unit), name in zip(self._textures, self._texture_names):
            if name == "u_coefficients":
                source, vertices = static.coefficients, replaced.moved
            elif name == "u_normal_coefficients":
                source, vertices = static.normal_coefficients, replaced.normals
            else:
                continue
            textures.write_texels(self._writer(), vertices, texels, block_texels(source, vertices, texels))
        self._version += 1  # (the heat-map scale and the readback are found again)
        check_errors(self.ctx, f"uploading target {k} of {replaced.vertex_count} vertices again")

    def _writer(self) -> TexelWriter:
        if self._texel_writer is None:
            self._texel_writer = TexelWriter(self.ctx)
        return self._texel_writer

    def prepare_rewrites(self) -> None:
        """Make what :meth:`rewrite_target` needs ahead of the first replaced target (the texel writer, its compute
        shader compiled for these textures): the viewport calls it while a live link is made, so that the first
        save does not wait for a compile. Cheap once done."""
        for textures, _unit in self._textures:
            for texture in textures.textures:
                self._writer().prepare(texture)

    def _axis_weight_blocks(self) -> np.ndarray:
        d = self.plan.defines
        padded = np.zeros((self.plan.row_count, 4 * d["AXIS_VEC4S"]), dtype=np.float32)
        padded[:, : d["AXIS_COUNT"]] = self.static.weighted.axis_weights
        return padded

    # ---- programs ----------------------------------------------------------------------------------------------
    def _program(self, kind: str) -> tuple[moderngl.Program, moderngl.VertexArray]:
        """``kind``: "draw", "wire" or "feedback"; compiled on first use for the current skinning state."""
        key = (kind, self._skinned)
        if key not in self._programs:
            defines = dict(self.plan.defines, HAS_SKIN=int(self._skinned), WIREFRAME=int(kind == "wire"))
            if kind == "feedback":
                program = build_program(self.ctx, "mesh.vert", defines=defines,
                                        varyings=("Vertex.world_position", "Vertex.world_normal"))
            else:
                program = build_program(self.ctx, "mesh.vert", "mesh.frag", defines=defines,
                                        geometry="wireframe.geom" if kind == "wire" else None)
            for name, unit in self.plan.samplers.items():
                _set(program, name, unit)
            if self.plan.weighted:
                _set(program, "u_sigmas", self._sigmas_bytes)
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
        d = self.plan.defines
        if d["HAS_CORRECTIVE"]:
            _set(program, "u_pose" if d["WEIGHTED"] else "u_activations", self._frame_bytes)
            if d["WEIGHTED"]:
                _set(program, "u_offsets", self._offsets_bytes)
            else:
                _set(program, "u_active_groups", self._active[0])
                _set(program, "u_active_count", self._active[1])
        for textures, unit in self._textures:
            textures.use(unit)
        if self._skinned:
            self._bones.use(BONE_UNIT)
            _set(program, "u_bone_width", self._bones.width)
        else:
            _set(program, "u_model", _matrix_bytes(frame.model_matrix))
            _set(program, "u_normal_matrix", np.ascontiguousarray(normal_matrix(frame.model_matrix).T).tobytes())
        _set(program, "u_base_color", DEFAULT_COLOR)

    # ---- per frame ---------------------------------------------------------------------------------------------
    def update(self, frame: FrameInputs) -> None:
        """Take a new pose: activations (or the WPSD pose) and bone matrices. Cheap: a few KB of uploads."""
        d = self.plan.defines
        activations = np.asarray(frame.activations, dtype=np.float32).ravel()
        if d["HAS_CORRECTIVE"]:
            if d["WEIGHTED"]:
                if frame.activation_mode != ACTIVATION_WEIGHTED or len(activations) != d["AXIS_COUNT"]:
                    raise PsdError(f"weighted-PSD mesh needs activation_mode ACTIVATION_WEIGHTED and a pose of "
                                   f"{d['AXIS_COUNT']} axes, got mode {frame.activation_mode} with {len(activations)}")
                self._frame_bytes = pack_vec4(activations, d["AXIS_VEC4S"])
                n, av = d["EXAMPLE_COUNT"], d["AXIS_VEC4S"]
                offsets = np.zeros((max(1, n), 4 * av), np.float32)  # example k's AXIS_VEC4S vec4s, zero-padded
                offsets[:n, :d["AXIS_COUNT"]] = pose_offsets(self.static.weighted, activations)
                self._offsets_bytes = offsets.tobytes()
            else:
                if frame.activation_mode == ACTIVATION_WEIGHTED or len(activations) != self.coefficient_count:
                    raise PsdError(f"mesh with {self.coefficient_count} basis functions needs as many uniform "
                                   f"activations, got mode {frame.activation_mode} with {len(activations)}")
                self._frame_bytes = pack_vec4(activations, d["ACTIVATION_GROUPS"])
                active = active_groups(activations)
                self._active = (pack_ivec4(active, d["ACTIVE_VEC4S"]), len(active))
        self._skinned = self.static.joints is not None and frame.bone_texels is not None
        if self._skinned:
            texels = np.asarray(frame.bone_texels, dtype=np.float32).reshape(-1, 4)
            if self.plan.max_joint >= len(texels) // 4:
                raise PsdError(f"vertices use joint {self.plan.max_joint} but the frame has {len(texels) // 4} "
                               "bone matrices")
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
        _shade(self.ctx, program, vao, camera, viewport, style, scale, clear, self._index_count > 0,
               self._ranges, self._base_textures, self._texture_unit)

    def auto_heatmap_scale(self) -> float:
        """The automatic heat-map scale of the current frame (``viewer.core.shading.heatmap_scale``)."""
        if self._heat_scale is not None and self._heat_scale[0] == self._version:
            return self._heat_scale[1]
        magnitude = np.zeros(0)
        if self.coefficient_count and self.plan.row_count and self._frame is not None:
            static = dataclasses.replace(self.static, normal_coefficients=None)
            _, delta, _ = corrective_displacement(static, self._frame, heatmap_sample(self.vertex_count))
            magnitude = np.linalg.norm(delta, axis=1)
        value = heatmap_scale(magnitude, self._diagonal)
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
            parking_framebuffer(ctx).use()  # docs/performance.md trap 1: no framebuffer bound, no feedback written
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
        for textures, _unit in self._textures:
            textures.release()
        for buffer in self._buffers:
            buffer.release()
        for obj in (self._bones, self._feedback_buffer, self._texel_writer, *self._base_textures):
            if obj is not None:
                obj.release()
        self._vaos, self._programs, self._textures, self._buffers, self._base_textures = {}, {}, [], [], []
        self._bones = self._feedback_buffer = self._texel_writer = None


class PassthroughRenderer:
    """Draw already-deformed geometry (world positions and normals) with the mesh fragment stage.

    Parameters
    ----------
    ctx : moderngl.Context
    indices : (T, 3) uint32
    base_color : (V, 4) float32 sRGB, optional
    """

    def __init__(self, ctx: moderngl.Context, indices: np.ndarray, *, base_color: np.ndarray | None = None,
                 uv: np.ndarray | None = None, texture_ids: np.ndarray | None = None, textures=None):
        self.ctx = ctx
        self._textured = uv is not None and texture_ids is not None and bool(textures)
        triangles, self._ranges = texture_order(np.asarray(indices, dtype=np.uint32),
                                                texture_ids if self._textured else None)
        self._indices = triangles.reshape(-1)
        self._base_color = None if base_color is None else np.asarray(base_color, dtype=np.float32)
        self._uv = np.asarray(uv, dtype=np.float32) if self._textured else None
        self._base_textures = upload_base_textures(ctx, textures) if self._textured else []
        self._programs: dict[bool, moderngl.Program] = {}
        self._vaos: dict[bool, moderngl.VertexArray] = {}
        self._buffers: list[moderngl.Buffer] = []
        clear_errors(ctx)
        self._index_buffer = ctx.buffer(self._indices.tobytes() or b"\0" * 4)
        check_errors(ctx, "uploading the index buffer")
        self._heat_scale = 0.0
        self._diagonal = 1.0

    def update(self, positions: np.ndarray, normals: np.ndarray, displacement: np.ndarray | None = None) -> None:
        """New geometry: ``(V, 3)`` world positions and normals, ``(V,)`` |corrective| for the heat map."""
        positions = np.asarray(positions, dtype=np.float32)
        displacement = (np.zeros(len(positions), np.float32) if displacement is None
                        else np.asarray(displacement, dtype=np.float32))
        for vao in self._vaos.values():
            vao.release()
        for buffer in self._buffers:
            if buffer is not None:
                buffer.release()
        self._vaos = {}
        clear_errors(self.ctx)
        self._buffers = [self.ctx.buffer(a.tobytes()) for a in
                         (positions, np.asarray(normals, dtype=np.float32), displacement)]
        self._buffers.append(self.ctx.buffer(self._base_color.tobytes()) if self._base_color is not None else None)
        self._buffers.append(self.ctx.buffer(self._uv.tobytes()) if self._uv is not None else None)
        check_errors(self.ctx, "uploading the deformed vertex buffers")
        self._diagonal = bbox_diagonal(positions) or 1.0
        self._heat_scale = heatmap_scale(displacement[heatmap_sample(len(displacement))], self._diagonal)

    def _program(self, wire: bool) -> tuple[moderngl.Program, moderngl.VertexArray]:
        if wire not in self._programs:
            defines = {"HAS_VERTEX_COLOR": int(self._base_color is not None), "WIREFRAME": int(wire),
                       "HAS_TEXTURE": int(self._textured)}
            self._programs[wire] = build_program(self.ctx, "passthrough.vert", "mesh.frag", defines=defines,
                                                 geometry="wireframe.geom" if wire else None)
        if wire not in self._vaos:
            content = [(self._buffers[0], "3f", "a_position"), (self._buffers[1], "3f", "a_normal"),
                       (self._buffers[2], "f", "a_displacement")]
            if self._base_color is not None:
                content.append((self._buffers[3], "4f", "a_color"))
            if self._uv is not None:
                content.append((self._buffers[4], "2f", "a_uv"))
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
        scale = style.heatmap_scale if style.heatmap_scale is not None else self._heat_scale
        _shade(self.ctx, program, vao, camera, viewport, style, scale, clear, len(self._indices) > 0,
               self._ranges, self._base_textures, 0)

    def release(self) -> None:
        for obj in [*self._vaos.values(), *self._programs.values(), *self._buffers, self._index_buffer,
                    *self._base_textures]:
            if obj is not None:
                obj.release()
        self._base_textures = []
        self._vaos, self._programs, self._buffers = {}, {}, []
