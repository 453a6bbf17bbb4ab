"""GL fault paths: shader errors name the file and the corrected line, includes fail by name, limits are checked
before anything is uploaded, the context error names the backend and the fix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import random_frame, random_static

from viewer.errors import GLBackendError, PsdError
from viewer.core import texels
from viewer.gpu import textures
from viewer.gpu.context import create_headless_context
from viewer.gpu.shader_plan import GLLimits
from viewer.gpu.renderer import MeshRenderer
from viewer.gpu.shaders import COMPUTE_VERSION, build_compute, build_program, load_source

pytestmark = pytest.mark.gl

GOOD_FRAGMENT = "#version 330\nout vec4 c;\nvoid main() { c = vec4(1.0); }\n"


def write(folder, name, text):
    (folder / name).write_text(text)


def test_compile_error_in_an_included_file_names_that_file_and_line(gl, tmp_path):
    write(tmp_path, "helpers.glsl", "// helper\nfloat helper(float x) {\n    return x * undefined_thing;\n}\n")
    write(tmp_path, "main.vert", "#version 330\n// comment\n#include \"helpers.glsl\"\nvoid main() {\n"
                                 "    gl_Position = vec4(helper(1.0));\n}\n")
    write(tmp_path, "main.frag", GOOD_FRAGMENT)
    with pytest.raises(GLBackendError) as info:
        build_program(gl, "main.vert", "main.frag", root=tmp_path, defines={"EXTRA": 1})
    message = str(info.value)
    assert "helpers.glsl line 3" in message and "undefined_thing" in message
    assert info.value.file.endswith("helpers.glsl") and info.value.pointer == "line 3"


def test_compile_error_after_an_include_keeps_the_stage_file_line(gl, tmp_path):
    write(tmp_path, "helpers.glsl", "float helper(float x) { return x; }\n\n\n")
    write(tmp_path, "main.vert", "#version 330\n#include \"helpers.glsl\"\n\nvoid main() {\n    gl_Position = vec4(1.0);\n"
                                 "    oops;\n}\n")
    with pytest.raises(GLBackendError, match=r"could not compile vertex shader main\.vert: main\.vert line 6"):
        build_program(gl, "main.vert", None, root=tmp_path)


def test_fragment_compile_error_is_attributed_to_the_fragment_file(gl, tmp_path):
    write(tmp_path, "ok.vert", "#version 330\nvoid main() { gl_Position = vec4(0.0); }\n")
    write(tmp_path, "bad.frag", "#version 330\nout vec4 c;\nvoid main() {\n  c = vec3(1.0);\n}\n")
    with pytest.raises(GLBackendError, match=r"fragment shader bad\.frag: bad\.frag line 4"):
        build_program(gl, "ok.vert", "bad.frag", root=tmp_path)


def test_compute_compile_error_names_the_file_and_line(gl, tmp_path):
    if gl.version_code < COMPUTE_VERSION:
        pytest.skip("no compute shaders")
    write(tmp_path, "bad.comp", "#version 430\nlayout(local_size_x = 1) in;\n\nvoid main() {\n    nothing_here();\n}\n")
    with pytest.raises(GLBackendError, match=r"could not compile compute shader bad\.comp: bad\.comp line 5") as info:
        build_compute(gl, "bad.comp", root=tmp_path, defines={"EXTRA": 1})
    assert info.value.file.endswith("bad.comp") and info.value.pointer == "line 5"


def test_link_error_names_the_program_files(gl, tmp_path):
    write(tmp_path, "a.vert", "#version 330\nout vec3 x;\nvoid main() { x = vec3(1.0); gl_Position = vec4(0.0); }\n")
    write(tmp_path, "b.frag", "#version 330\nin vec4 x;\nout vec4 c;\nvoid main() { c = x; }\n")
    with pytest.raises(GLBackendError, match=r"could not link shader program a\.vert \+ b\.frag"):
        build_program(gl, "a.vert", "b.frag", root=tmp_path)


def test_missing_include_and_include_cycle(tmp_path):
    write(tmp_path, "a.vert", "#version 330\n\n#include \"nowhere.glsl\"\n")
    with pytest.raises(GLBackendError, match=r'#include "nowhere.glsl" not found') as info:
        load_source("a.vert", root=tmp_path)
    assert info.value.pointer == "line 3"
    write(tmp_path, "b.vert", "#version 330\n#include \"x.glsl\"\n")
    write(tmp_path, "x.glsl", "#include \"y.glsl\"\n")
    write(tmp_path, "y.glsl", "#include \"x.glsl\"\n")
    with pytest.raises(GLBackendError, match=r"include cycle: b.vert -> x.glsl -> y.glsl -> x.glsl"):
        load_source("b.vert", root=tmp_path)


def test_a_file_included_twice_is_expanded_once(tmp_path):
    write(tmp_path, "m.vert", "#version 330\n#include \"u.glsl\"\n#include \"u.glsl\"\n")
    write(tmp_path, "u.glsl", "float once;\n")
    assert load_source("m.vert", root=tmp_path).text.count("float once;") == 1


def test_over_the_limit_fails_before_any_upload(gl, monkeypatch):
    """A coefficient set needing more textures than the shader declares raises GLBackendError naming the sizes,
    and no texture was created (the check precedes the upload)."""
    uploads = []
    for name in ("_upload", "_upload_rows"):  # every way a texture is created
        monkeypatch.setattr(textures, name, lambda *a, **k: uploads.append(a) or pytest.fail("uploaded"))
    rng = np.random.default_rng(0)
    static = random_static(rng, 2000, 8)
    with pytest.raises(GLBackendError, match=r"needs 5 textures of at most 40000 bytes, but the shader takes 4"):
        MeshRenderer(gl, static, byte_limit=40_000)
    with pytest.raises(GLBackendError, match=r"one vertex needs 6 texels \(96 bytes\)"):
        MeshRenderer(gl, static, byte_limit=64)
    assert uploads == []


def test_too_many_basis_functions_for_the_uniform_array(gl):
    limits = GLLimits.of(gl)
    rng = np.random.default_rng(1)
    basis = 4 * limits.max_vertex_uniform_vectors
    static = random_static(rng, 4, basis, scale=0.0)
    with pytest.raises(GLBackendError, match="GL_MAX_VERTEX_UNIFORM_VECTORS"):
        MeshRenderer(gl, static)


def test_the_most_basis_functions_the_plan_allows_compile_and_match_the_cpu(gl):
    """The plan counts the activations' groups and the list of active groups: at its limit the program still links
    (the count is not an underestimate) and one more group is refused."""
    from viewer.core.deform import deform_cpu
    from viewer.gpu.shader_plan import UNIFORM_VECTOR_MARGIN

    limits = GLLimits.of(gl)
    room = limits.max_vertex_uniform_vectors - UNIFORM_VECTOR_MARGIN - 1  # the count: one int
    groups = max(g for g in range(1, room + 1) if g + -(-g // 4) <= room)
    rng = np.random.default_rng(2)
    static = random_static(rng, 8, 4 * groups, scale=0.01)
    frame = random_frame(rng, static)
    frame.activations[:-8] = 0.0  # the last two groups act
    renderer = MeshRenderer(gl, static)
    try:
        renderer.update(frame)
        np.testing.assert_allclose(renderer.read_positions(), deform_cpu(static, frame)[0], rtol=0, atol=1e-5)
    finally:
        renderer.release()
    with pytest.raises(GLBackendError, match="GL_MAX_VERTEX_UNIFORM_VECTORS"):
        MeshRenderer(gl, random_static(rng, 8, 4 * (groups + 4), scale=0.0))


def test_bone_texture_wraps_and_refuses_beyond_the_limit(gl):
    limits = GLLimits.of(gl)
    big = limits.max_texture_size * limits.max_texture_size + 4
    with pytest.raises(GLBackendError, match="bone matrices do not fit"):
        textures.BoneTexture(gl, big, limits=limits)


def test_layout_addresses_every_texel_once():
    layout = texels.plan_vertex_layout(1000, 7, max_size=64, byte_limit=7 * 16 * 300, max_textures=4)
    assert layout.texture_count == 4 and layout.width == 64
    v, i = np.meshgrid(np.arange(1000), np.arange(7), indexing="ij")
    chunk, x, y = layout.texel_location(v, i)
    assert x.max() < 64 and all(y[chunk == c].max() < layout.texture_size(c)[1] for c in range(4))
    assert len({(int(c), int(a), int(b)) for c, a, b in zip(chunk.ravel(), x.ravel(), y.ravel())}) == 7000
    data = np.arange(1000 * 28, dtype=np.float32).reshape(1000, 28)
    blocks = texels.pack_vertex_blocks(data, layout)
    np.testing.assert_array_equal(blocks[2][y[v == 650], x[v == 650]].ravel(), data[650])


def test_unknown_backend_names_it_and_the_fix():
    with pytest.raises(GLBackendError) as info:
        create_headless_context(backend="no-such-backend")
    message = str(info.value)
    assert "tried backend no-such-backend" in message and "apt-get install libegl1 libgl1-mesa-dri" in message
    assert "--backend" not in message  # the GL layer knows no commands: the CLI adds each command's own advice


def test_frame_of_the_wrong_size_is_refused(gl):
    rng = np.random.default_rng(2)
    static = random_static(rng, 10, 3)
    renderer = MeshRenderer(gl, static)
    try:
        frame = random_frame(rng, static)
        frame.activations = frame.activations[:2]
        with pytest.raises(PsdError, match="3 basis functions needs as many uniform activations"):
            renderer.update(frame)
        frame = random_frame(rng, static, joints=2)
        with pytest.raises(PsdError, match="bone matrices"):
            renderer.update(frame)
    finally:
        renderer.release()


def test_gl_error_after_an_upload_names_what_and_the_fix(gl):
    """A real GL error: a texture one texel wider than GL_MAX_TEXTURE_SIZE, uploaded past the planner. ctx.error is
    read (and drained) right after the upload, and the message names the upload, the renderer and the fix."""
    width = GLLimits.of(gl).max_texture_size + 1
    with pytest.raises(GLBackendError) as info:
        textures._upload(gl, np.zeros((1, width, 4), np.float32), "test data")
    message = str(info.value)
    assert f"GL_INVALID_VALUE after uploading test data ({width}x1 RGBA32F" in message
    assert "renderer" in message and "smaller sizes" in message
    assert gl.error == "GL_NO_ERROR", "the sticky error was drained"


def test_no_egl_names_the_backend_and_the_fix(monkeypatch):
    """What glcontext raises when libEGL is missing, through create_headless_context."""
    import moderngl

    def missing(*args, **kwargs):
        raise OSError("libEGL.so.1: cannot open shared object file: No such file or directory")

    monkeypatch.setattr(moderngl, "create_context", missing)
    with pytest.raises(GLBackendError) as info:
        create_headless_context()
    message = str(info.value)
    assert "through EGL (tried backend egl): libEGL.so.1: cannot open shared object file" in message
    assert "apt-get install libegl1" in message


@pytest.mark.slow
def test_no_display_for_the_window_context_names_the_fix():
    """A fresh process with no display and no current context: the window path explains itself in one error."""
    import os
    import subprocess
    import sys

    code = ("from viewer.gpu.context import wrap_current_context\n"
            "from viewer.errors import GLBackendError\n"
            "try:\n    wrap_current_context()\nexcept GLBackendError as e:\n    print(e)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env,
                            cwd=str(Path(__file__).resolve().parent.parent))
    line = result.stdout.strip()
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    assert "backend: glfw window" in line and "no display is set" in line and "psd render" in line, line
