"""The shader plan: which variant of ``shaders/mesh.vert`` a mesh needs, with what layouts, within what limits.

:func:`plan_shader` reads only the static inputs and the context's limits (:class:`GLLimits`, plain numbers), so it
is tested without GL and every limit is checked before anything is uploaded. The renderer
(``viewer.gpu.renderer``) owns the GL objects and follows the plan. Variants follow the data, as in pygfx: skinning
when the mesh has joints, normal deltas when it has them, the weighted-PSD kernel when the solve is weighted.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from viewer.core.frame import StaticInputs
from viewer.core.kernels import lookup
from viewer.core.texels import (
    MAX_SPLIT_TEXTURES,
    TEXEL_BYTES,
    TEXEL_BYTES_HALF,
    TEXTURE_BYTE_LIMIT,
    VertexTextureLayout,
    activation_groups,
    plan_vertex_layout,
)
from viewer.errors import GLBackendError, PsdError

MAX_SKIN_SETS = 4  # JOINTS_0..3 / WEIGHTS_0..3: 16 influences per vertex
UNIFORM_VECTOR_MARGIN = 32  # vec4 slots kept for the matrices and scalars besides the arrays
BONE_UNIT = 0  # texture units: bones, then the coefficient textures, the normal-coefficient textures, the axis weights


@dataclasses.dataclass(frozen=True)
class GLLimits:
    """The limits of one context that decide texture layouts and uniform array sizes."""

    max_texture_size: int  # GL_MAX_TEXTURE_SIZE: width and height of a 2-D texture (16384 on llvmpipe)
    max_vertex_texture_units: int  # GL_MAX_VERTEX_TEXTURE_IMAGE_UNITS
    max_vertex_uniform_vectors: int  # GL_MAX_VERTEX_UNIFORM_VECTORS (vec4 slots)
    max_samples: int  # GL_MAX_SAMPLES (MSAA)
    renderer: str

    @classmethod
    def of(cls, ctx) -> "GLLimits":
        """Read the limits of a moderngl context (its ``info`` dictionary)."""
        info = ctx.info
        vectors = info.get("GL_MAX_VERTEX_UNIFORM_VECTORS") or info.get("GL_MAX_VERTEX_UNIFORM_COMPONENTS", 1024) // 4
        return cls(
            max_texture_size=int(info["GL_MAX_TEXTURE_SIZE"]),
            max_vertex_texture_units=int(info.get("GL_MAX_VERTEX_TEXTURE_IMAGE_UNITS", 16)),
            max_vertex_uniform_vectors=int(vectors),
            max_samples=int(info.get("GL_MAX_SAMPLES", 0)),
            renderer=str(info.get("GL_RENDERER", "unknown")),
        )


@dataclasses.dataclass(frozen=True)
class TextureSet:
    """One per-vertex data set: its sampler name prefix, layout and first texture unit."""

    name: str  # "u_coefficients", "u_normal_coefficients", "u_axis_weights"
    layout: VertexTextureLayout
    first_unit: int
    dtype: str = "f4"  # moderngl texture dtype: "f4" (RGBA32F) or "f2" (RGBA16F)

    def samplers(self) -> dict[str, int]:
        if self.name == "u_axis_weights":
            return {self.name: self.first_unit}
        return {f"{self.name}{i}": self.first_unit + i for i in range(self.layout.texture_count)}


@dataclasses.dataclass(frozen=True)
class ShaderPlan:
    """Defines, layouts and texture units of one mesh's vertex program.

    ``defines`` holds every compile-time constant of ``mesh.vert`` except ``HAS_SKIN`` and ``WIREFRAME``, which the
    renderer adds per draw (a frame without bone matrices draws the rest pose unskinned).
    """

    defines: dict[str, int]
    vertex_count: int
    row_count: int  # rows of corrective data (the vertex count when dense)
    coefficient_count: int
    texture_sets: tuple[TextureSet, ...]
    skin_sets: int
    max_joint: int
    uniform_vectors: int
    texture_units: int

    @property
    def samplers(self) -> dict[str, int]:
        out = {"u_bones": BONE_UNIT}
        for t in self.texture_sets:
            out.update(t.samplers())
        return out

    def texture_set(self, name: str) -> TextureSet | None:
        return next((t for t in self.texture_sets if t.name == name), None)

    @property
    def weighted(self) -> bool:
        return bool(self.defines["WEIGHTED"])


def plan_shader(static: StaticInputs, limits: GLLimits, *, byte_limit: int = TEXTURE_BYTE_LIMIT) -> ShaderPlan:
    """The plan for ``static`` on a context with ``limits``.

    Raises
    ------
    PsdError
        For inconsistent inputs (shapes that do not match).
    GLBackendError
        When the mesh does not fit the limits: too many uniform vectors, texture units or textures.
    """
    v = static.vertex_count
    coefficients = static.coefficients
    rows = v if static.slots is None else len(coefficients)
    if static.slots is not None and np.shape(static.slots) != (v,):
        raise PsdError(f"slots have shape {np.shape(static.slots)}, expected ({v},): one row index per vertex")
    if coefficients.ndim != 3 or coefficients.shape[0] != rows or coefficients.shape[2] != 3:
        raise PsdError(f"coefficients have shape {coefficients.shape}, expected ({rows}, C, 3)")
    if coefficients.dtype not in (np.float32, np.float16):
        raise PsdError(f"coefficients are {coefficients.dtype}, expected float32 or float16")
    half = coefficients.dtype == np.float16
    dtype, texel_bytes = ("f2", TEXEL_BYTES_HALF) if half else ("f4", TEXEL_BYTES)
    c = coefficients.shape[1]
    groups = activation_groups(c)
    d = {k: 0 for k in ("HAS_CORRECTIVE", "HAS_NORMAL_COEFFICIENTS", "COEFF_TEXTURES", "WEIGHTED", "KERNEL",
                        "EXAMPLE_COUNT", "AXIS_COUNT", "AXIS_WIDTH", "HAS_VERTEX_COLOR", "SPARSE", "HAS_TEXTURE")}
    d.update(COEFF_STRIDE=1, COEFF_WIDTH=1, COEFF_VPT=1, ACTIVATION_GROUPS=groups,
             ACTIVE_VEC4S=activation_groups(groups), POLYNOMIAL=-1, AXIS_VEC4S=1,
             CENTER_VEC4S=1, SIGMA_VEC4S=1, SKIN_SETS=1)
    sets: list[TextureSet] = []
    unit = BONE_UNIT + 1
    uniform_vectors = UNIFORM_VECTOR_MARGIN
    if c and rows:
        layout = plan_vertex_layout(rows, 3 * groups, max_size=limits.max_texture_size, byte_limit=byte_limit,
                                    max_textures=MAX_SPLIT_TEXTURES, what="pose-space coefficients",
                                    texel_bytes=texel_bytes)
        d.update(HAS_CORRECTIVE=1, COEFF_TEXTURES=layout.texture_count, COEFF_STRIDE=layout.stride,
                 COEFF_WIDTH=layout.width, COEFF_VPT=layout.vertices_per_texture,
                 SPARSE=int(static.slots is not None))
        sets.append(TextureSet("u_coefficients", layout, unit, dtype))
        unit += layout.texture_count
        if static.normal_coefficients is not None:
            if np.shape(static.normal_coefficients) != coefficients.shape:
                raise PsdError(f"normal_coefficients have shape {np.shape(static.normal_coefficients)}, "
                               f"expected {coefficients.shape} like the coefficients")
            d["HAS_NORMAL_COEFFICIENTS"] = 1
            sets.append(TextureSet("u_normal_coefficients", layout, unit, dtype))
            unit += layout.texture_count
        if static.weighted is not None:
            wp = static.weighted
            n, a = np.shape(wp.centers)
            expected = n + (1 if wp.polynomial >= 0 else 0) + (a if wp.polynomial == 1 else 0)
            if expected != c:
                raise PsdError(f"weighted PSD with {n} examples, {a} axes and polynomial {wp.polynomial} has "
                               f"{expected} basis functions, but the coefficients have {c}")
            if np.shape(wp.axis_weights) != (rows, a):
                raise PsdError(f"axis_weights have shape {np.shape(wp.axis_weights)}, expected ({rows}, {a})")
            av = activation_groups(a)
            axis_layout = plan_vertex_layout(rows, av, max_size=limits.max_texture_size, byte_limit=byte_limit,
                                             max_textures=1, what="weighted-PSD axis weights")
            sigma_vec4s = max(1, activation_groups(n))
            d.update(WEIGHTED=1, KERNEL=lookup(wp.kernel).id, POLYNOMIAL=int(wp.polynomial), EXAMPLE_COUNT=n,
                     AXIS_COUNT=a, AXIS_VEC4S=av, CENTER_VEC4S=max(1, n * av), SIGMA_VEC4S=sigma_vec4s,
                     AXIS_WIDTH=axis_layout.width)
            sets.append(TextureSet("u_axis_weights", axis_layout, unit))
            unit += 1
            uniform_vectors += av + n * av + sigma_vec4s  # pose, offsets, sigmas
        else:
            uniform_vectors += groups + d["ACTIVE_VEC4S"] + 1  # activations, the active groups' list and count
    if uniform_vectors > limits.max_vertex_uniform_vectors:
        raise GLBackendError(
            f"the vertex shader needs {uniform_vectors} uniform vec4 slots for {c} basis functions, the context "
            f"allows {limits.max_vertex_uniform_vectors} (GL_MAX_VERTEX_UNIFORM_VECTORS)")
    if unit > limits.max_vertex_texture_units:
        raise GLBackendError(f"the vertex shader needs {unit} textures, the context allows "
                             f"{limits.max_vertex_texture_units} (GL_MAX_VERTEX_TEXTURE_IMAGE_UNITS)")
    skin_sets, max_joint = 1, -1
    if static.joints is not None:
        k = np.shape(static.joints)[1]
        skin_sets = max(1, math.ceil(k / 4))
        if skin_sets > MAX_SKIN_SETS or np.shape(static.weights) != np.shape(static.joints):
            raise PsdError(f"skinning with joints {np.shape(static.joints)} and weights {np.shape(static.weights)}:"
                           f" expected equal shapes (V, K) with K <= {4 * MAX_SKIN_SETS}")
        d["SKIN_SETS"] = skin_sets
        max_joint = int(np.max(static.joints)) if np.size(static.joints) else -1
    if static.base_color is not None:
        d["HAS_VERTEX_COLOR"] = 1
    if static.uv is not None and static.textures and static.texture_ids is not None:
        if np.shape(static.uv) != (v, 2) or np.shape(static.texture_ids) != (v,):
            raise PsdError(f"uv {np.shape(static.uv)} and texture ids {np.shape(static.texture_ids)}: expected "
                           f"({v}, 2) and ({v},)")
        d["HAS_TEXTURE"] = 1
    return ShaderPlan(defines=d, vertex_count=v, row_count=rows, coefficient_count=c, texture_sets=tuple(sets), skin_sets=skin_sets,
                      max_joint=max_joint, uniform_vectors=uniform_vectors, texture_units=unit)
