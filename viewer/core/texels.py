"""Per-vertex data in textures: the layout, and the CPU twins of ``shaders/texels.glsl``.

Layout of per-vertex data (coefficients, normal coefficients, weighted-PSD axis weights), planned here, uploaded by
``viewer.gpu.textures`` and read by the shader with the same addressing:

- Every vertex owns a block of ``stride`` RGBA32F texels holding its floats contiguously, zero-padded
  (vertex-major: all coefficients of one vertex together, docs/performance.md; RGBA beat RGB by ~8 %).
- Coefficients ``(V, C, 3)``: ``C`` is padded to ``G * 4`` with zero coefficients, so a vertex's ``12 G``
  floats are ``stride = 3 G`` texels and 4 coefficients (12 floats = 3 texels) are blended with one vec4 of
  activations.
- Blocks are laid end to end in texel order and the texel stream wraps into rows of ``width`` texels
  (``width`` ≤ ``GL_MAX_TEXTURE_SIZE``, docs/performance.md trap 3): texel ``t`` is at ``(t % width, t // width)``.
- When the stream would exceed ``byte_limit`` (default :data:`TEXTURE_BYTE_LIMIT`, trap 2) or ``max_size`` rows,
  it is split at vertex boundaries into several textures of ``vertices_per_texture`` vertices each: vertex ``v``
  lives in texture ``v // vertices_per_texture`` at local block ``v % vertices_per_texture``.

Pure numpy: the plan is made and checked against the context's limits before anything is uploaded.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from viewer.core.mesh_geometry import vertex_major
from viewer.errors import GLBackendError

# Largest single texture we create. llvmpipe refused textures above ~1.5 GiB without raising (docs/performance.md
# trap 2); 1 GiB stays clear of that and of drivers that cap single allocations near 2 GiB.
TEXTURE_BYTE_LIMIT = 1 << 30
# Samplers per per-vertex data set that shaders/texels.glsl declares (u_coefficients0..3).
MAX_SPLIT_TEXTURES = 4
TEXEL_BYTES = 16  # RGBA32F
TEXEL_BYTES_HALF = 8  # RGBA16F


def wrap_texel(texel, width: int):
    """Texel index → ``(x, y)`` in a texture of rows ``width`` wide.  GLSL twin: ``wrap_texel`` in texels.glsl.

    Parameters
    ----------
    texel : int or (...) int array
    width : int

    Returns
    -------
    (x, y) ints or int arrays
    """
    texel = np.asarray(texel)
    return texel % width, texel // width


def coefficient_texel(chunk, texel, textures: Sequence[np.ndarray], width: int) -> np.ndarray:
    """Texel ``texel`` of coefficient texture ``chunk``.  GLSL twin: ``coefficient_texel`` in texels.glsl.

    Parameters
    ----------
    chunk, texel : int or (...) int arrays (broadcast)
    textures : the ``(height, width, 4) float32`` textures of :func:`pack_vertex_blocks`
    width : int, the row width of the layout (``COEFF_WIDTH``)

    Returns
    -------
    (..., 4) float32
    """
    chunk, texel = np.broadcast_arrays(np.asarray(chunk), np.asarray(texel))
    x, y = wrap_texel(texel, width)
    out = np.empty(chunk.shape + (4,), np.float32)
    for c in np.unique(chunk):
        where = chunk == c
        out[where] = textures[int(c)][y[where], x[where]]
    return out


def normal_coefficient_texel(chunk, texel, textures: Sequence[np.ndarray], width: int) -> np.ndarray:
    """The same addressing in the normal-coefficient textures.  GLSL twin: ``normal_coefficient_texel``."""
    return coefficient_texel(chunk, texel, textures, width)


def load_axis_weights(slot, texture: np.ndarray, width: int, vec4s: int) -> np.ndarray:
    """A row's axis weights, ``vec4s`` texels.  GLSL twin: ``load_axis_weights`` in texels.glsl.

    Parameters
    ----------
    slot : int or (...) int array, rows
    texture : (height, width, 4) float32, the axis-weight texture
    width : int (``AXIS_WIDTH``)
    vec4s : int (``AXIS_VEC4S``)

    Returns
    -------
    (..., vec4s, 4) float32
    """
    t = np.asarray(slot)[..., None] * vec4s + np.arange(vec4s)
    x, y = wrap_texel(t, width)
    return texture[y, x]


@dataclasses.dataclass(frozen=True)
class VertexTextureLayout:
    """Where each vertex's block lives (see the module docstring)."""

    vertex_count: int
    stride: int  # texels per vertex
    width: int  # texels per row, shared by every texture of the set
    vertices_per_texture: int
    texture_count: int

    def texture_vertices(self, index: int) -> tuple[int, int]:
        """``[first, end)`` vertex range held by texture ``index``."""
        first = index * self.vertices_per_texture
        return first, min(first + self.vertices_per_texture, self.vertex_count)

    def texture_size(self, index: int) -> tuple[int, int]:
        """``(width, height)`` of texture ``index``."""
        first, end = self.texture_vertices(index)
        return self.width, max(1, math.ceil((end - first) * self.stride / self.width))

    def texel_location(self, vertex, texel):
        """``(texture, x, y)`` of texel ``texel`` of ``vertex``'s block (the shader's addressing)."""
        vertex = np.asarray(vertex)
        chunk = vertex // self.vertices_per_texture
        x, y = wrap_texel((vertex - chunk * self.vertices_per_texture) * self.stride + np.asarray(texel), self.width)
        return chunk, x, y


def plan_vertex_layout(vertex_count: int, stride: int, *, max_size: int, byte_limit: int = TEXTURE_BYTE_LIMIT,
                       max_textures: int = MAX_SPLIT_TEXTURES, what: str = "per-vertex data",
                       texel_bytes: int = TEXEL_BYTES) -> VertexTextureLayout:
    """Choose the row width and the split of ``vertex_count`` blocks of ``stride`` texels.

    Raises
    ------
    GLBackendError
        When one vertex's block does not fit a texture, or more than ``max_textures`` textures would be needed.
    """
    if vertex_count < 0 or stride < 1 or max_size < 1:
        raise ValueError(f"bad layout request: {vertex_count} vertices, stride {stride}, max size {max_size}")
    fit_bytes = byte_limit // (stride * texel_bytes)
    fit_rows = (max_size * max_size) // stride
    vertices_per_texture = min(fit_bytes, fit_rows)
    if vertices_per_texture < 1:
        raise GLBackendError(
            f"{what}: one vertex needs {stride} texels ({stride * texel_bytes} bytes), more than one texture "
            f"may hold (limit {byte_limit} bytes, {max_size}x{max_size} texels)"
        )
    vertices_per_texture = min(vertices_per_texture, max(vertex_count, 1))
    texture_count = max(1, math.ceil(vertex_count / vertices_per_texture))
    if texture_count > max_textures:
        total = vertex_count * stride * texel_bytes
        raise GLBackendError(
            f"{what}: {vertex_count} vertices x {stride} texels = {total} bytes needs {texture_count} textures of at "
            f"most {byte_limit} bytes, but the shader takes {max_textures}; reduce the mesh or the example count"
        )
    width = min(max_size, vertices_per_texture * stride)
    return VertexTextureLayout(vertex_count, stride, width, vertices_per_texture, texture_count)


def pack_vertex_blocks(data: np.ndarray, layout: VertexTextureLayout) -> list[np.ndarray]:
    """Arrange ``(V, stride * 4)`` floats into the textures of ``layout``.

    Returns
    -------
    list of (height, width, 4) arrays, one per texture, in the data's dtype (float32 or float16)
    """
    dtype = np.float16 if np.asarray(data).dtype == np.float16 else np.float32
    data = np.ascontiguousarray(data, dtype=dtype).reshape(layout.vertex_count, layout.stride * 4)
    out = []
    for i in range(layout.texture_count):
        first, end = layout.texture_vertices(i)
        w, h = layout.texture_size(i)
        texels = data[first:end].reshape(-1, 4)
        if len(texels) == h * w:  # the rows fill the texture exactly: a view, no copy
            out.append(texels.reshape(h, w, 4))
            continue
        block = np.zeros((h * w, 4), dtype=dtype)
        block[: len(texels)] = texels
        out.append(block.reshape(h, w, 4))
    return out


def coefficient_blocks(coefficients: np.ndarray) -> np.ndarray:
    """``(S, C, 3)`` coefficients → ``(S, 12 G)`` floats with ``G = ceil(C / 4)`` (zero coefficients appended), in
    their dtype (float32 or float16)."""
    v, c, _ = coefficients.shape
    groups = activation_groups(c)
    dtype = np.float16 if coefficients.dtype == np.float16 else np.float32
    if coefficients.dtype == np.float32 and not coefficients.flags.c_contiguous:
        coefficients = vertex_major(coefficients.transpose(1, 0, 2))  # target-major rows: one fast transpose
    if c == 4 * groups and coefficients.dtype == dtype and coefficients.flags.c_contiguous:
        return coefficients.reshape(v, groups * 12)  # no padding needed: a view, no copy of a large set
    out = np.zeros((v, groups * 4, 3), dtype=dtype)
    out[:, :c] = coefficients
    return out.reshape(v, groups * 12)


def target_texels(k: int) -> np.ndarray:
    """The texels of a vertex's block (:func:`coefficient_blocks`) that hold coefficient ``k``: its three floats are
    floats ``3k .. 3k + 2`` of the block (a vec4 group of four coefficients is 12 floats), in one texel or two."""
    return np.arange(3 * k // 4, (3 * k + 2) // 4 + 1)


def block_texels(coefficients: np.ndarray, rows: np.ndarray, texels: np.ndarray) -> np.ndarray:
    """Texels ``texels`` of the blocks of ``rows``, ``coefficient_blocks(coefficients[rows]).reshape(n, -1, 4)[:,
    texels]``, gathered without making the blocks (every coefficient of those rows).

    Returns
    -------
    (len(rows), len(texels), 4) in the coefficients' dtype (float32 or float16)
    """
    coefficients = np.asarray(coefficients)
    rows = np.asarray(rows, dtype=np.int64)
    floats = (4 * np.asarray(texels, dtype=np.int64)[:, None] + np.arange(4)).ravel()
    k, axis = floats // 3, floats % 3
    real = k < coefficients.shape[1]  # the rest is the last group's zero padding
    dtype = np.float16 if coefficients.dtype == np.float16 else np.float32
    out = np.zeros((len(rows), len(floats)), dtype=dtype)
    out[:, real] = coefficients[rows[:, None], k[real], axis[real]]
    return out.reshape(len(rows), -1, 4)


class BlockRows:
    """Per-vertex blocks made a range of rows at a time: the ``(S, floats)`` array :func:`coefficient_blocks` would
    make whole, for an upload that writes the textures in bands instead of staging a second copy of a large set
    (1.5 GB, and 4.6 s of fresh pages, for 1M vertices x 128 targets).

    Parameters
    ----------
    make : callable(a, b) -> (b - a, floats) array, rows ``a .. b - 1``
    count, floats : the whole array's shape
    dtype : float32 or float16
    """

    def __init__(self, make, count: int, floats: int, dtype):
        self._make = make
        self.shape = (int(count), int(floats))
        self.dtype = np.dtype(dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def rows(self, a: int, b: int) -> np.ndarray:
        return self._make(a, b)

    @classmethod
    def of(cls, array: np.ndarray) -> "BlockRows":
        """An array's rows as they are."""
        array = np.asarray(array)
        return cls(lambda a, b: array[a:b], len(array), array.shape[1], array.dtype)


def coefficient_rows(coefficients: np.ndarray) -> BlockRows:
    """:func:`coefficient_blocks` of ``(S, C, 3)`` coefficients as :class:`BlockRows`, each range made by the fast
    transpose when the rows are a view of target-major deltas (the file's layout), with the same values."""
    v, c, _ = coefficients.shape
    groups = activation_groups(c)
    dtype = np.float16 if coefficients.dtype == np.float16 else np.float32
    shapes = coefficients.transpose(1, 0, 2)  # (C, S, 3)
    items = np.dtype((np.void, 12))
    fast = (coefficients.dtype == np.float32 and not coefficients.flags.c_contiguous and c
            and shapes.strides[1:] == (12, 4))

    def make(a: int, b: int) -> np.ndarray:
        if not fast:
            return coefficient_blocks(coefficients[a:b])
        # 12-byte vertices moved as one item each (mesh_geometry.vertex_major's transpose), on a range of rows
        block = np.ascontiguousarray(shapes[:, a:b].view(items).reshape(c, b - a).T).view(np.float32)
        if c == 4 * groups:
            return block.reshape(b - a, 12 * groups)
        out = np.zeros((b - a, 12 * groups), np.float32)
        out[:, :3 * c] = block.reshape(b - a, 3 * c)
        return out

    return BlockRows(make, v, 12 * groups, dtype)


def activation_groups(count: int) -> int:
    """Number of vec4s that hold ``count`` activations."""
    return max(1, math.ceil(count / 4))


def active_groups(activations: np.ndarray) -> np.ndarray:
    """The vec4 groups of ``activations`` with a nonzero value, ascending, ``(n,) int32``: the only groups the
    shader's corrective loop reads (``u_active_groups``, ``u_active_count``), as :func:`viewer.core.corrective.
    pose_space_displacement` reads only the nonzero activations."""
    a = np.asarray(activations, dtype=np.float32).ravel()
    padded = np.zeros(4 * activation_groups(len(a)), np.float32)
    padded[:len(a)] = a
    return np.flatnonzero((padded.reshape(-1, 4) != 0).any(axis=1)).astype(np.int32)


def pack_ivec4(values: np.ndarray, groups: int) -> bytes:
    """Zero-pad a 1-D integer array to ``4 * groups`` and return its bytes for a ``uniform ivec4 x[groups]``."""
    return pack_vec4(values, groups, dtype=np.int32)


def pack_vec4(values: np.ndarray, groups: int | None = None, *, dtype=np.float32) -> bytes:
    """Zero-pad a 1-D float array to ``4 * groups`` and return its bytes for a ``uniform vec4 x[groups]`` (or, with
    ``dtype`` int32, an ``ivec4`` array: :func:`pack_ivec4`)."""
    values = np.asarray(values, dtype=dtype).ravel()
    groups = activation_groups(len(values)) if groups is None else groups
    out = np.zeros(groups * 4, dtype=dtype)
    out[: len(values)] = values
    return out.tobytes()
