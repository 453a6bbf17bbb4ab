"""GPU textures for per-vertex data and bone matrices: upload and limit checks.

The layout (block per vertex, wrapped rows, split across textures) is planned by ``viewer.core.texels``, the CPU
twin of the shader's addressing (``shaders/texels.glsl``); this module only uploads it. Sizes are checked against
the context's limits *before* anything is uploaded; GL errors after an upload are checked with a cleared
``ctx.error``.
"""

from __future__ import annotations

import math

import moderngl
import numpy as np

from viewer.core.texels import (
    MAX_SPLIT_TEXTURES,
    TEXEL_BYTES,
    TEXEL_BYTES_HALF,
    TEXTURE_BYTE_LIMIT,
    BlockRows,
    plan_vertex_layout,
)
from viewer.errors import GLBackendError
from viewer.gpu.context import check_errors, clear_errors
from viewer.gpu.shader_plan import GLLimits
from viewer.gpu.shaders import COMPUTE_VERSION, build_compute


def _upload(ctx: moderngl.Context, block: np.ndarray, what: str) -> moderngl.Texture:
    h, w, _ = block.shape
    dtype = "f2" if block.dtype == np.float16 else "f4"
    clear_errors(ctx)
    texture = ctx.texture((w, h), 4, np.ascontiguousarray(block), dtype=dtype)  # no bytes() copy of a large set
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    try:
        check_errors(ctx, f"uploading {what} ({w}x{h} RGBA{16 if dtype == 'f2' else 32}F, {block.nbytes} bytes)")
    except GLBackendError:
        texture.release()
        raise
    return texture


#: Texels written per call when a texture is uploaded in bands of rows (4 MiB of RGBA32F): the band's rows are made
#: just before (``BlockRows``), so no second copy of the whole set is staged.
BAND_TEXELS = 1 << 18


def _upload_rows(ctx: moderngl.Context, data: BlockRows, layout, index: int, what: str) -> moderngl.Texture:
    """Texture ``index`` of ``layout``, written from ``data`` in bands of whole rows, each made from the rows of
    the vertices it holds, the last partial row zero-padded (``viewer.core.texels.pack_vertex_blocks`` without its
    copy of a large set)."""
    first, end = layout.texture_vertices(index)
    w, h = layout.texture_size(index)
    stride = layout.stride
    total = (end - first) * stride  # texels of this texture's blocks
    dtype = "f2" if data.dtype == np.float16 else "f4"
    clear_errors(ctx)
    texture = ctx.texture((w, h), 4, dtype=dtype)
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    try:
        _write_rows(texture, data, layout, index, 0, h)
        check_errors(ctx, f"uploading {what} ({w}x{h} RGBA{16 if dtype == 'f2' else 32}F, "
                          f"{total * data.dtype.itemsize * 4} bytes)")
    except BaseException:
        texture.release()
        raise
    return texture


def _write_rows(texture: moderngl.Texture, data: BlockRows, layout, index: int, row0: int, row1: int) -> None:
    """Rows ``row0 .. row1 - 1`` of texture ``index`` of ``layout`` written from ``data``, in bands of at most
    :data:`BAND_TEXELS` texels, each made from the rows of the vertices it holds (the last row zero-padded)."""
    first, end = layout.texture_vertices(index)
    w, _ = layout.texture_size(index)
    stride = layout.stride
    total = (end - first) * stride  # texels of this texture's blocks
    band = max(1, BAND_TEXELS // w)
    for r0 in range(row0, row1, band):
        r1 = min(row1, r0 + band)
        t0, t1 = r0 * w, min(r1 * w, total)
        a, b = first + t0 // stride, first + -(-t1 // stride)  # the vertices whose blocks the band holds
        texels = data.rows(a, b).reshape(-1, 4)[t0 - (a - first) * stride:t1 - (a - first) * stride]
        if len(texels) < (r1 - r0) * w:  # the last row, zero-padded
            padded = np.zeros(((r1 - r0) * w, 4), dtype=data.dtype)
            padded[:len(texels)] = texels
            texels = padded
        texture.write(np.ascontiguousarray(texels), viewport=(0, r0, w, r1 - r0))


def _patch_texture(texture: moderngl.Texture, x: np.ndarray, y: np.ndarray, values: np.ndarray) -> None:
    """Texels ``(x[i], y[i])`` of ``texture`` set to ``values[i]``, the rest kept: :data:`BAND_TEXELS` at a time,
    each band that holds one read back (through a framebuffer of the texture), patched and written again."""
    ctx = texture.ctx
    w, h = texture.size
    dtype = np.float16 if texture.dtype == "f2" else np.float32
    order = np.argsort(y, kind="stable")
    x, y, values = x[order], y[order], np.asarray(values, dtype=dtype)[order]
    band = max(1, BAND_TEXELS // w)
    scratch = np.empty((band, w, 4), dtype=dtype)
    fbo = ctx.framebuffer(color_attachments=[texture])  # (made and read without changing what is bound)
    try:
        for r0 in np.unique(y // band) * band:
            r1 = min(h, r0 + band)
            lo, hi = np.searchsorted(y, [r0, r1])
            rows = scratch[:r1 - r0]
            fbo.read_into(rows, viewport=(0, int(r0), w, int(r1 - r0)), components=4, dtype=texture.dtype)
            rows[y[lo:hi] - r0, x[lo:hi]] = values[lo:hi]
            texture.write(rows, viewport=(0, int(r0), w, int(r1 - r0)))
    finally:
        fbo.release()


#: Texels a compute dispatch of :class:`TexelWriter` stores: 16 MiB of them, the smallest storage block GL 4.3
#: allows (``GL_MAX_SHADER_STORAGE_BLOCK_SIZE``), in 8,192 work groups of 64 (at most 65,535 are allowed).
COMPUTE_CHUNK_TEXELS = 1 << 19


class TexelWriter:
    """Writes scattered texels of the per-vertex textures: the one or two texels of a replaced morph target in
    each changed vertex's block, which sit at no regular stride in the wrapped rows. Re-making the rows that hold
    them from the coefficients moved every target's values (a 205,000-vertex stroke on the 1M x 128 rig: 0.18-0.25
    s a set here). With GL 4.3 a compute shader stores each texel (``shaders/texel_write.comp``: 0.03-0.04 s);
    before it, the rows are read back a band at a time into one scratch band, patched there and written again
    (:func:`_patch_texture`: 0.11 s). One point drawn per texel cost more on llvmpipe (0.19 s). Both write the
    same bits (docs/performance.md).

    Parameters
    ----------
    ctx : moderngl.Context
    compute : None: the compute shader where the context has GL 4.3; False: the bands (tests compare the two)
    """

    def __init__(self, ctx: moderngl.Context, *, compute: bool | None = None):
        self.ctx = ctx
        self.compute = ctx.version_code >= COMPUTE_VERSION if compute is None else bool(compute)
        self._shaders: dict[str, moderngl.ComputeShader] = {}

    def write(self, texture: moderngl.Texture, x: np.ndarray, y: np.ndarray, values: np.ndarray) -> None:
        """Texel ``(x[i], y[i])`` of ``texture`` set to ``values[i]`` (``(n, 4)``), the rest kept."""
        if not len(x):
            return
        if not self.compute:
            _patch_texture(texture, x, y, values)
            return
        ctx = self.ctx
        shader = self.prepare(texture)
        texture.bind_to_image(0, read=False, write=True)
        for a in range(0, len(x), COMPUTE_CHUNK_TEXELS):
            b = min(len(x), a + COMPUTE_CHUNK_TEXELS)
            texels = np.zeros(b - a, dtype=[("where", "<i4", 4), ("value", "<f4", 4)])
            texels["where"][:, 0] = x[a:b]
            texels["where"][:, 1] = y[a:b]
            texels["value"] = values[a:b]
            buffer = ctx.buffer(texels)
            try:
                buffer.bind_to_storage_buffer(0)
                shader["u_count"] = b - a
                shader.run(group_x=-(-(b - a) // 64))
            finally:
                buffer.release()
        ctx.memory_barrier()  # the draws that sample the texture see the stores

    def prepare(self, texture: moderngl.Texture) -> moderngl.ComputeShader | None:
        """The compute shader for ``texture``'s format, compiled now if it is not yet (0.05-0.09 s on llvmpipe);
        None where the bands are used."""
        if not self.compute:
            return None
        fmt = "rgba16f" if texture.dtype == "f2" else "rgba32f"
        if fmt not in self._shaders:
            self._shaders[fmt] = build_compute(self.ctx, "texel_write.comp", defines={"TEXEL_FORMAT": fmt})
        return self._shaders[fmt]

    def release(self) -> None:
        for shader in self._shaders.values():
            shader.release()
        self._shaders = {}


class VertexTextures:
    """One per-vertex data set uploaded as one or more RGBA32F textures.

    Parameters
    ----------
    ctx : moderngl.Context
    data : (S, stride * 4) float32 or float16 (RGBA32F or RGBA16F textures), or ``viewer.core.texels.BlockRows``
        making them a range of rows at a time
    limits : GLLimits
    byte_limit : int
        Largest texture in bytes (tests lower it to force a split on a small mesh).
    what : str
        Named in errors.
    """

    def __init__(self, ctx: moderngl.Context, data: np.ndarray, *, limits: GLLimits,
                 byte_limit: int = TEXTURE_BYTE_LIMIT, max_textures: int = MAX_SPLIT_TEXTURES, what: str = "data"):
        if not isinstance(data, BlockRows):
            data = np.asarray(data)
            if data.dtype not in (np.float16, np.float32):
                data = data.astype(np.float32)
            if data.ndim != 2:
                raise ValueError(f"{what}: expected (V, 4 k) floats, got shape {data.shape}")
            data = BlockRows.of(data)
        if data.shape[1] % 4:
            raise ValueError(f"{what}: expected (V, 4 k) floats, got shape {data.shape}")
        self.layout = plan_vertex_layout(len(data), data.shape[1] // 4, max_size=limits.max_texture_size,
                                         byte_limit=byte_limit, max_textures=max_textures, what=what,
                                         texel_bytes=TEXEL_BYTES_HALF if data.dtype == np.float16 else TEXEL_BYTES)
        self.textures: list[moderngl.Texture] = []
        try:
            for i in range(self.layout.texture_count):
                self.textures.append(_upload_rows(ctx, data, self.layout, i, f"{what} texture {i}"))
        except BaseException:
            self.release()
            raise

    def rewrite(self, data: BlockRows, a: int, b: int) -> None:
        """Write rows ``a .. b - 1`` of the set again from ``data`` (its new values: the viewer's live link
        replaced a target of those vertices), as the texture rows that hold them, not the whole set."""
        layout = self.layout
        for i, texture in enumerate(self.textures):
            first, end = layout.texture_vertices(i)
            lo, hi = max(a, first), min(b, end)
            if lo >= hi:
                continue
            w, _ = layout.texture_size(i)
            _write_rows(texture, data, layout, i, (lo - first) * layout.stride // w,
                        -(-(hi - first) * layout.stride // w))

    def write_texels(self, writer: "TexelWriter", vertices: np.ndarray, texels: np.ndarray,
                     values: np.ndarray) -> None:
        """Texels ``texels`` of the blocks of ``vertices`` (rows of the set) set to ``values`` ``(n, len(texels),
        4)`` by ``writer``, every other texel kept: what one replaced morph target changes
        (``viewer.core.texels.target_texels``)."""
        vertices = np.asarray(vertices, dtype=np.int64)
        if not len(vertices):
            return
        chunk, x, y = self.layout.texel_location(vertices[:, None], np.asarray(texels)[None, :])
        values = np.asarray(values).reshape(-1, 4)
        chunk, x, y = chunk.ravel(), x.ravel(), y.ravel()
        for i, texture in enumerate(self.textures):
            where = np.flatnonzero(chunk == i)
            if len(where):
                writer.write(texture, x[where], y[where], values[where])

    def use(self, first_unit: int) -> None:
        for i, texture in enumerate(self.textures):
            texture.use(first_unit + i)

    def release(self) -> None:
        for texture in self.textures:
            texture.release()
        self.textures = []


class BoneTexture:
    """The per-frame bone matrices: ``(J * 4, 4)`` texels (``FrameInputs.bone_texels``) in one RGBA32F texture,
    one texel per matrix column, wrapped into rows of ``width`` when ``4 J`` exceeds the size limit."""

    def __init__(self, ctx: moderngl.Context, texel_count: int, *, limits: GLLimits):
        max_size = limits.max_texture_size
        if texel_count > max_size * max_size:
            raise GLBackendError(f"{texel_count // 4} bone matrices do not fit a {max_size}x{max_size} texture")
        self.texel_count = texel_count
        self.width = max(1, min(texel_count, max_size))
        self.height = max(1, math.ceil(texel_count / self.width))
        self._block = np.zeros((self.height * self.width, 4), dtype=np.float32)
        self.texture = _upload(ctx, self._block.reshape(self.height, self.width, 4), "bone matrices")

    def write(self, texels: np.ndarray) -> None:
        texels = np.asarray(texels, dtype=np.float32).reshape(-1, 4)
        self._block[: len(texels)] = texels
        self.texture.write(self._block.tobytes())

    def use(self, unit: int) -> None:
        self.texture.use(unit)

    def release(self) -> None:
        self.texture.release()
