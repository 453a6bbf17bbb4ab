"""Base-colour textures and vertex colours: loaded from glTF (images in a bufferView, a data: URI, a file), sampled
with glTF's uv origin, lit as the CPU twin says (``viewer.core.shading.shade`` with ``texel``), GPU-deformed frames
equal CPU-deformed ones drawn with the same textures, and a broken image is a warning, not a failure."""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest
from PIL import Image

from viewer import paths
from viewer.core import shading
from viewer.core.camera import Camera
from viewer.gpu.offscreen import render_image, render_positions_image
from viewer.gpu.renderer import DrawStyle, light_directions
from viewer.io.gltf import load_scene
from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from viewer.io.rigs import load_rig

SIZE = (65, 65)
MORPH_PRIMITIVES = paths.assets_dir() / "samples" / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"


def png_bytes(pixels: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.asarray(pixels, np.uint8), "RGBA").save(buffer, format="PNG")
    return buffer.getvalue()


def textured_quad(path, pixels, *, where="bufferView", uv=None, colors=None, factor=(1.0, 1.0, 1.0, 1.0),
                  sampler=None):
    """A 4 x 4 quad facing +z with a base-colour texture (``where``: bufferView, data, file)."""
    b = GltfBuilder()
    p = np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], np.float32)
    n = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32) if uv is None else np.asarray(uv, np.float32)
    attrs = {"POSITION": b.add_accessor(p, target=ARRAY_BUFFER), "NORMAL": b.add_accessor(n, target=ARRAY_BUFFER),
             "TEXCOORD_0": b.add_accessor(uv, target=ARRAY_BUFFER)}
    if colors is not None:
        attrs["COLOR_0"] = b.add_accessor(np.asarray(colors, np.float32), target=ARRAY_BUFFER)
    idx = b.add_accessor(np.array([0, 1, 2, 0, 2, 3], np.uint32), target=ELEMENT_ARRAY_BUFFER)
    data = png_bytes(pixels)
    if where == "bufferView":
        image = {"bufferView": b._add_view(data, target=None), "mimeType": "image/png"}
    elif where == "data":
        image = {"uri": "data:image/png;base64," + base64.b64encode(data).decode()}
    else:
        (path.parent / "albedo.png").write_bytes(data)
        image = {"uri": where}
    b.json["images"] = [image]
    b.json["samplers"] = [sampler or {"magFilter": 9728, "minFilter": 9728}]
    b.json["textures"] = [{"sampler": 0, "source": 0}]
    b.json["materials"] = [{"pbrMetallicRoughness": {"baseColorFactor": list(factor),
                                                     "baseColorTexture": {"index": 0}}}]
    b.json["meshes"] = [{"primitives": [{"attributes": attrs, "indices": idx, "material": 0}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.json["scenes"] = [{"nodes": [0]}]
    b.json["scene"] = 0
    b.write(path)
    return path


def centre_pixel(gl, path) -> np.ndarray:
    rig = load_rig(str(path), whole_scene=True)
    camera = Camera(0.0, 0.0, 3.0, (0.0, 0.0, 0.0))
    image = render_image(gl, rig.static_inputs("ssd"), rig.frame_inputs(None, mode="ssd"), camera, SIZE,
                         style=DrawStyle(), samples=0)
    return image[SIZE[1] // 2, SIZE[0] // 2, :3].astype(int)


def expected_pixel(base_srgb, texel_srgb) -> np.ndarray:
    camera = Camera(0.0, 0.0, 3.0, (0.0, 0.0, 0.0))
    dirs = light_directions(camera)
    v = camera.eye() / np.linalg.norm(camera.eye())
    out = shading.shade(np.array([0.0, 0.0, 1.0]), v, base_srgb, key_dir=dirs["u_key_dir"],
                        fill_dir=dirs["u_fill_dir"], rim_dir=dirs["u_rim_dir"], texel=texel_srgb)
    return np.round(out * 255)


@pytest.mark.parametrize("where", ["bufferView", "data", "albedo.png"])
def test_a_texel_is_lit_as_the_cpu_twin_says(gl, tmp_path, where):
    colour = np.array([200, 120, 40, 255], np.uint8)
    path = textured_quad(tmp_path / "quad.glb", np.tile(colour, (4, 4, 1)), where=where)
    scene = load_scene(path)
    assert len(scene.textures) == 1 and scene.textures[0].image.shape == (4, 4, 4) and not scene.warnings
    np.testing.assert_allclose(centre_pixel(gl, path), expected_pixel((1.0, 1.0, 1.0), colour[:3] / 255), atol=1)


def test_uv_origin_is_the_first_row_of_the_image(gl, tmp_path):
    """glTF: uv (0, 0) is the image's top-left; the quad's centre samples the uv given to all four corners."""
    pixels = np.zeros((2, 2, 4), np.uint8)
    pixels[0] = (230, 20, 20, 255)  # first (top) row red
    pixels[1] = (20, 20, 230, 255)  # bottom row blue
    top = textured_quad(tmp_path / "top.glb", pixels, uv=np.tile([0.5, 0.25], (4, 1)))
    bottom = textured_quad(tmp_path / "bottom.glb", pixels, uv=np.tile([0.5, 0.75], (4, 1)))
    red, blue = centre_pixel(gl, top), centre_pixel(gl, bottom)
    assert red[0] > 150 > red[2] and blue[2] > 150 > blue[0]


def test_factor_and_vertex_colours_multiply_the_texture(gl, tmp_path):
    colour = np.array([255, 255, 255, 255], np.uint8)
    factor = (0.5, 1.0, 0.25, 1.0)
    green = np.tile([0.2, 1.0, 0.6, 1.0], (4, 1))  # linear COLOR_0
    path = textured_quad(tmp_path / "tinted.glb", np.tile(colour, (2, 2, 1)), factor=factor, colors=green)
    base = np.array(factor[:3]) * shading.linear_to_srgb(np.array([0.2, 1.0, 0.6]))
    np.testing.assert_allclose(centre_pixel(gl, path), expected_pixel(base, (1.0, 1.0, 1.0)), atol=1)


def test_a_missing_or_broken_image_is_a_warning_and_the_colour_alone(gl, tmp_path):
    path = textured_quad(tmp_path / "missing.glb", np.zeros((2, 2, 4), np.uint8), where="gone.png")
    (tmp_path / "albedo.png").unlink(missing_ok=True)
    scene = load_scene(path)
    assert [w.code for w in scene.warnings] == ["TEXTURE_IGNORED"] and "gone.png" in str(scene.warnings[0])
    assert not scene.textures and scene.meshes[0].primitives[0].texture is None
    np.testing.assert_allclose(centre_pixel(gl, path), expected_pixel((1.0, 1.0, 1.0), None), atol=1)


def test_a_textured_sample_gpu_frame_equals_its_cpu_deformed_frame(gl):
    from test_gpu_images import compare_images

    rig = load_rig(str(MORPH_PRIMITIVES), whole_scene=True)
    static = rig.static_inputs("blend")
    assert static.textures and static.uv is not None
    frame = rig.frame_inputs(None, mode="blend", weights=[0.7])
    positions, normals = rig.deform_with_normals(None, mode="blend", weights=[0.7])
    camera = Camera.framing(positions.min(axis=0), positions.max(axis=0), azimuth_deg=0.0, elevation_deg=55.0)
    gpu = render_image(gl, static, frame, camera, (160, 120))
    cpu = render_positions_image(gl, positions, normals, static.indices, camera, (160, 120),
                                 base_color=static.base_color, uv=static.uv, texture_ids=static.texture_ids,
                                 textures=static.textures)
    dark = (gpu[..., :3].astype(int).sum(axis=2) < 200) & (gpu[..., :3].astype(int).sum(axis=2) > 30)
    assert dark.mean() > 0.05, "the checkerboard's dark squares show"
    compare_images(gpu, cpu, "morph_primitives_gpu_vs_cpu")
