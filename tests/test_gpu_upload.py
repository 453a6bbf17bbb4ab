"""Per-vertex textures uploaded in bands of rows (``viewer.gpu.textures``, ``viewer.core.texels.BlockRows``) hold
exactly what the whole-array layout puts there: for vertex-major and target-major (the file's layout)
coefficients, target counts that need padding, half precision, bands of one row and bands that split a vertex's
block, and sets split over several textures.

Oracle: ``texels.pack_vertex_blocks`` of ``texels.coefficient_blocks`` (the layout the shader's addressing is
tested against), read back from the textures.
"""

from __future__ import annotations

import numpy as np
import pytest

from viewer.core import texels
from viewer.gpu import textures
from viewer.gpu.context import release_framebuffer
from viewer.gpu.shader_plan import GLLimits


def _read(texture, dtype) -> np.ndarray:
    w, h = texture.size
    return np.frombuffer(texture.read(), dtype=dtype).reshape(h, w, 4)


@pytest.mark.gl
@pytest.mark.parametrize("targets, layout_kind, dtype, band", [
    (8, "target-major", np.float32, 1), (7, "target-major", np.float32, 5), (5, "vertex-major", np.float32, 3),
    (6, "vertex-major", np.float16, 2), (128, "target-major", np.float32, 1 << 18)])
def test_banded_upload_holds_the_whole_arrays_layout(gl, monkeypatch, targets, layout_kind, dtype, band):
    rng = np.random.default_rng(targets)
    v = 1000
    per_target = rng.normal(size=(targets, v, 3)).astype(np.float32)
    coefficients = per_target.transpose(1, 0, 2) if layout_kind == "target-major" else \
        np.ascontiguousarray(per_target.transpose(1, 0, 2))
    coefficients = coefficients.astype(dtype) if dtype == np.float16 else coefficients
    monkeypatch.setattr(textures, "BAND_TEXELS", band)
    whole = texels.coefficient_blocks(coefficients)
    stride = whole.shape[1] // 4
    limits = GLLimits.of(gl)
    byte_limit = stride * (8 if dtype == np.float16 else 16) * 400  # three textures of at most 400 vertices
    uploaded = textures.VertexTextures(gl, texels.coefficient_rows(coefficients), limits=limits,
                                       byte_limit=byte_limit, what="test coefficients")
    try:
        layout = uploaded.layout
        assert layout.texture_count == 3
        expected = texels.pack_vertex_blocks(whole, layout)
        for texture, block in zip(uploaded.textures, expected, strict=True):
            np.testing.assert_array_equal(_read(texture, block.dtype), block)
    finally:
        uploaded.release()


def test_coefficient_rows_are_the_rows_of_coefficient_blocks():
    rng = np.random.default_rng(0)
    per_target = rng.normal(size=(7, 50, 3)).astype(np.float32)
    for coefficients in (per_target.transpose(1, 0, 2), np.ascontiguousarray(per_target.transpose(1, 0, 2)),
                         per_target[:, ::2].transpose(1, 0, 2)):
        rows = texels.coefficient_rows(coefficients)
        whole = texels.coefficient_blocks(coefficients)
        assert rows.shape == whole.shape
        np.testing.assert_array_equal(np.concatenate([rows.rows(a, min(a + 6, len(rows)))
                                                      for a in range(0, len(rows), 6)]), whole)


@pytest.mark.gl
@pytest.mark.parametrize("a, b", [(0, 1), (399, 401), (123, 877), (999, 1000)])
def test_rewriting_a_range_of_vertices_writes_their_new_values_and_keeps_the_rest(gl, monkeypatch, a, b):
    rng = np.random.default_rng(a)
    per_target = rng.normal(size=(7, 1000, 3)).astype(np.float32)
    coefficients = per_target.transpose(1, 0, 2)  # target-major rows: views of per_target
    monkeypatch.setattr(textures, "BAND_TEXELS", 3)
    stride = texels.coefficient_blocks(coefficients).shape[1] // 4
    uploaded = textures.VertexTextures(gl, texels.coefficient_rows(coefficients), limits=GLLimits.of(gl),
                                       byte_limit=stride * 16 * 400, what="test coefficients")
    try:
        per_target[3, a:b] += 1.0  # a target replaced in place over those vertices
        uploaded.rewrite(texels.coefficient_rows(coefficients), a, b)
        expected = texels.pack_vertex_blocks(texels.coefficient_blocks(coefficients), uploaded.layout)
        for texture, block in zip(uploaded.textures, expected, strict=True):
            np.testing.assert_array_equal(_read(texture, np.float32), block)
    finally:
        uploaded.release()


def test_target_texels_are_the_texels_holding_that_targets_three_floats():
    for count in (1, 5, 8, 130):
        for k in range(count):
            one = np.zeros((1, count, 3), np.float32)
            one[0, k] = 1.0  # only target k: the texels of its block that are not zero hold it
            held = np.flatnonzero(texels.coefficient_blocks(one).reshape(-1, 4).any(axis=1))
            assert texels.target_texels(k).tolist() == held.tolist()


@pytest.mark.parametrize("count, dtype", [(7, np.float32), (8, np.float32), (5, np.float16), (128, np.float32)])
def test_block_texels_are_those_texels_of_coefficient_blocks(count, dtype):
    rng = np.random.default_rng(count)
    coefficients = rng.normal(size=(count, 60, 3)).astype(dtype).transpose(1, 0, 2)  # target-major rows
    whole = texels.coefficient_blocks(coefficients).reshape(60, -1, 4)
    rows = np.array([0, 3, 4, 59])
    for k in (0, count // 2, count - 1):
        t = texels.target_texels(k)
        got = texels.block_texels(coefficients, rows, t)
        assert got.dtype == whole.dtype
        np.testing.assert_array_equal(got, whole[rows][:, t])


@pytest.mark.gl
@pytest.mark.parametrize("compute", [True, False], ids=["compute shader", "patched bands"])
@pytest.mark.parametrize("count, dtype, split", [(7, np.float32, False), (128, np.float32, True),
                                                 (6, np.float16, True)])
def test_writing_one_targets_texels_equals_uploading_the_new_set_and_keeps_what_is_bound(gl, monkeypatch, count,
                                                                                        dtype, split, compute):
    """The live link's upload of a replaced target (``VertexTextures.write_texels``, either way a
    ``TexelWriter`` writes) leaves the textures holding exactly what a whole upload of the new coefficients holds,
    over split textures and in half precision, and the framebuffer that was bound stays bound."""
    if compute and gl.version_code < 430:
        pytest.skip(f"GL {gl.version_code} has no compute shaders")
    monkeypatch.setattr(textures, "COMPUTE_CHUNK_TEXELS", 257)  # several dispatches a texture, the last one short
    rng = np.random.default_rng(count)
    per_target = rng.normal(size=(count, 3000, 3)).astype(dtype)
    coefficients = per_target.transpose(1, 0, 2)
    stride = texels.coefficient_blocks(coefficients).shape[1] // 4
    limit = stride * (16 if dtype == np.float32 else 8) * (1100 if split else 4000)
    uploaded = textures.VertexTextures(gl, texels.coefficient_rows(coefficients), limits=GLLimits.of(gl),
                                       byte_limit=limit, what="test coefficients")
    bound = gl.simple_framebuffer((4, 4))
    try:
        assert uploaded.layout.texture_count == (3 if split else 1)
        k = count // 2
        vertices = np.unique(rng.integers(0, 3000, 700))  # scattered, in every texture
        per_target[k, vertices] = rng.normal(size=(len(vertices), 3)).astype(dtype)
        bound.use()
        t = texels.target_texels(k)
        writer = textures.TexelWriter(gl, compute=compute)
        uploaded.write_texels(writer, vertices, t, texels.block_texels(coefficients, vertices, t))
        writer.release()
        gl.clear(0.25, 0.5, 0.75, 1.0)  # still the framebuffer bound before
        assert np.frombuffer(bound.read(components=4), np.uint8)[:3].tolist() == [64, 128, 191]
        expected = texels.pack_vertex_blocks(texels.coefficient_blocks(coefficients), uploaded.layout)
        for texture, block in zip(uploaded.textures, expected, strict=True):
            np.testing.assert_array_equal(_read(texture, dtype).view(np.uint8), block.view(np.uint8))
        assert gl.error == "GL_NO_ERROR"
    finally:
        release_framebuffer(gl, bound, None)  # (a bound framebuffer released leaves a dead name bound)
        uploaded.release()
