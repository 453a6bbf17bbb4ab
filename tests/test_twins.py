"""The CPU↔GPU twin contract, made literal: every GLSL function has a numpy twin of the same name in the module its
file names, taking the GLSL arguments first in the same order; every comment that names a twin is true; and the
pure functions agree numerically, run through transform feedback against their numpy twins.

Read from the sources themselves (docs/style.md: prose drifts, a test does not).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from pathlib import Path

import moderngl
import numpy as np
import pytest

from viewer.gpu.context import parking_framebuffer
from viewer.gpu.shaders import build_program
from viewer.paths import shaders_dir

REPO = Path(__file__).resolve().parent.parent
SHADER_FILES = sorted(p for p in shaders_dir().iterdir() if p.suffix in (".glsl", ".vert", ".frag", ".geom", ".comp"))
GLSL_TYPES = r"(?:void|float|int|uint|bool|vec[234]|ivec[234]|uvec[234]|mat[234])"
FUNCTION = re.compile(rf"^{GLSL_TYPES}\s+(\w+)\s*\(([^)]*)\)\s*\{{", re.MULTILINE)
TWIN_MODULE = re.compile(r"CPU twin module: (viewer(?:\.\w+)+)")
MAIN_TWIN = re.compile(r"CPU twin of main\(\): (viewer(?:\.\w+)+|none)")
CPU_TWIN = re.compile(r"CPU twins?: ((?:viewer\.[\w.]+(?:[, /]+)?)+)")
GLSL_TWIN = re.compile(r"GLSL twin: ``(\w+)``(?: (?:in|of) (?:``)?(?:shaders/)?([\w.]+\.(?:glsl|vert|frag|geom)))?")


def glsl_functions(text: str) -> dict[str, list[tuple[str, str]]]:
    """name -> [(qualifier-and-type, parameter name)] for every function defined at the top level of a file."""
    out = {}
    for match in FUNCTION.finditer(text):
        params = []
        for raw in filter(None, (p.strip() for p in match.group(2).split(","))):
            words = raw.replace("[", " [").split()
            name = next(w for w in reversed(words) if not w.startswith("["))
            params.append((" ".join(w for w in words if w != name), name))
        out[match.group(1)] = params
    return out


def all_glsl_functions() -> dict[str, set[str]]:
    """file name -> names of its functions."""
    return {p.name: set(glsl_functions(p.read_text())) for p in SHADER_FILES}


def resolve(dotted: str):
    """``viewer.core.skinning.bone_matrix`` -> the object (module, then attributes)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def _singular(name: str) -> str:
    return name[:-1] if name.endswith("s") else name


@pytest.mark.parametrize("path", SHADER_FILES, ids=[p.name for p in SHADER_FILES])
def test_every_glsl_function_has_its_numpy_twin(path):
    text = path.read_text()
    functions = glsl_functions(text)
    module_match = TWIN_MODULE.search(text)
    helpers = {name: params for name, params in functions.items() if name != "main"}
    if helpers:
        assert module_match, f"{path.name} defines {sorted(helpers)} but names no 'CPU twin module:'"
        module = importlib.import_module(module_match.group(1))
        for name, params in helpers.items():
            twin = getattr(module, name, None)
            assert callable(twin), f"{path.name}: {name} has no twin {module.__name__}.{name}"
            inputs = [p for q, p in params if not q.startswith("out ")]
            signature = list(inspect.signature(twin).parameters)
            assert [_singular(s) for s in signature[:len(inputs)]] == [_singular(s) for s in inputs], (
                f"{module.__name__}.{name}{tuple(signature)} does not start with the GLSL arguments {tuple(inputs)}")
            doc = inspect.getdoc(twin) or ""
            assert f"GLSL twin: ``{name}``" in doc, f"{module.__name__}.{name}'s docstring does not name its GLSL twin"
    if "main" in functions:
        match = MAIN_TWIN.search(text)
        assert match, f"{path.name} has a main() but no 'CPU twin of main():' line"
        if match.group(1) != "none":
            assert callable(resolve(match.group(1)))


def test_cpu_twin_comments_in_glsl_name_real_functions():
    for path in SHADER_FILES:
        for match in CPU_TWIN.finditer(path.read_text()):
            for dotted in re.findall(r"viewer\.[\w.]+", match.group(1)):
                dotted = dotted.rstrip(".")
                try:
                    resolve(dotted)
                except (ImportError, AttributeError):
                    pytest.fail(f"{path.name} names CPU twin {dotted}, which does not exist")


def _python_sources():
    return sorted((REPO / "viewer").rglob("*.py"))


def test_glsl_twin_docstrings_name_real_glsl_functions():
    functions = all_glsl_functions()
    every = set().union(*functions.values())
    for path in _python_sources():
        for match in GLSL_TWIN.finditer(path.read_text()):
            name, file = match.groups()
            where = functions.get(file, set()) if file else every
            assert name in where or (name == "main" and file), (
                f"{path.relative_to(REPO)} names GLSL twin {name!r}{' in ' + file if file else ''}, which does not "
                "exist")


def test_uniforms_named_in_python_exist_in_the_shaders():
    """A comment or docstring that names ``u_something`` refers to a uniform some shader declares."""
    declared = set()
    for path in SHADER_FILES:
        declared |= set(re.findall(r"uniform\s+\w+\s+(u_\w+)", path.read_text()))
    for path in _python_sources():
        tree = ast.parse(path.read_text())
        texts = [ast.get_docstring(n) or "" for n in ast.walk(tree)
                 if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef))]
        texts += [line.split("#", 1)[1] for line in path.read_text().splitlines() if "#" in line]
        for text in texts:
            for name in re.findall(r"\bu_[a-z][a-z0-9_]*[a-z0-9]\b", text):
                assert name in declared or any(d.startswith(name) for d in declared), (
                    f"{path.relative_to(REPO)} mentions uniform {name}, which no shader declares")


# ---- numbers: GLSL against numpy through transform feedback -------------------------------------------------------
HARNESS = """#version 330
#define HAS_CORRECTIVE 0
#define HAS_SKIN 0
#define WEIGHTED 0
#include "{include}"
{inputs}
{outputs}
void main() {{
{body}
    gl_Position = vec4(0.0);
}}
"""


def run_glsl(gl, tmp_path, include: str, inputs: dict[str, tuple[str, np.ndarray]], outputs: dict[str, str],
             body: str) -> dict[str, np.ndarray]:
    """Evaluate ``body`` per vertex over ``inputs`` (name -> (GLSL type, (n, k) float32)) and read ``outputs``."""
    source = HARNESS.format(
        include=shaders_dir() / include,
        inputs="\n".join(f"in {t} {n};" for n, (t, _) in inputs.items()),
        outputs="\n".join(f"out {t} {n};" for n, t in outputs.items()), body=body)
    (tmp_path / "harness.vert").write_text(source)
    program = build_program(gl, "harness.vert", varyings=list(outputs), root=tmp_path)
    n = len(next(iter(inputs.values()))[1])
    buffers = [gl.buffer(np.ascontiguousarray(a, np.float32).tobytes()) for _, a in inputs.values()]
    fmt = {"float": "f", "vec2": "2f", "vec3": "3f", "vec4": "4f"}
    sizes = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}
    width = sum(sizes[t] for t in outputs.values())
    out = gl.buffer(reserve=n * width * 4)
    vao = gl.vertex_array(program, [(b, fmt[t], name) for b, (name, (t, _)) in zip(buffers, inputs.items())])
    parking_framebuffer(gl).use()
    vao.transform(out, mode=moderngl.POINTS, vertices=n)
    data = np.frombuffer(out.read(), np.float32).reshape(n, width)
    for obj in (vao, out, *buffers, program):
        obj.release()
    result, column = {}, 0
    for name, t in outputs.items():
        result[name] = data[:, column:column + sizes[t]]
        column += sizes[t]
    return result


#: float32 arithmetic on both sides, a few operations: a few ulps.
TWIN_ATOL = 2e-6


@pytest.mark.gl
def test_heat_ramp_tone_map_and_gamma_match_their_twins(gl, tmp_path):
    from viewer.core import shading

    t = np.concatenate([[-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5], np.linspace(0, 1, 41)]).astype(np.float32)
    c = np.random.default_rng(1).uniform(0, 3, (len(t), 3)).astype(np.float32)
    got = run_glsl(gl, tmp_path, "shading.glsl", {"a_t": ("float", t[:, None]), "a_c": ("vec3", c)},
                   {"o_ramp": "vec3", "o_tone": "vec3", "o_srgb": "vec3"},
                   "    o_ramp = heat_ramp(a_t);\n    o_tone = tone_map(a_c);\n    o_srgb = linear_to_srgb(a_c);")
    np.testing.assert_allclose(got["o_ramp"], shading.heat_ramp(t), atol=TWIN_ATOL)
    np.testing.assert_allclose(got["o_tone"], shading.tone_map(c), rtol=1e-6, atol=TWIN_ATOL)
    np.testing.assert_allclose(got["o_srgb"], shading.linear_to_srgb(c), atol=1e-5)


@pytest.mark.gl
def test_wire_coverage_matches_its_twin(gl, tmp_path):
    from viewer.core.shading import wire_coverage

    e = np.random.default_rng(2).uniform(0, 2.5, (200, 3)).astype(np.float32)
    got = run_glsl(gl, tmp_path, "shading.glsl", {"a_e": ("vec3", e)}, {"o_cov": "float"},
                   "    o_cov = wire_coverage(a_e, 0.6);")
    np.testing.assert_allclose(got["o_cov"][:, 0], wire_coverage(e, 0.6), atol=1e-5)


@pytest.mark.gl
def test_blend_group_and_safe_normalize_match_their_twins(gl, tmp_path):
    from viewer.core.corrective import blend_group
    from viewer.core.skinning import safe_normalize

    rng = np.random.default_rng(3)
    a, t0, t1, t2 = (rng.normal(size=(100, 4)).astype(np.float32) for _ in range(4))
    v = rng.normal(size=(100, 3)).astype(np.float32)
    v[:3] = 0.0
    got = run_glsl(gl, tmp_path, "corrective.glsl",
                   {"a_a": ("vec4", a), "a_t0": ("vec4", t0), "a_t1": ("vec4", t1), "a_t2": ("vec4", t2)},
                   {"o_blend": "vec3"}, "    o_blend = blend_group(a_a, a_t0, a_t1, a_t2);")
    np.testing.assert_allclose(got["o_blend"], blend_group(a, t0, t1, t2), atol=1e-5)
    got = run_glsl(gl, tmp_path, "skinning.glsl", {"a_v": ("vec3", v)}, {"o_n": "vec3"},
                   "    o_n = safe_normalize(a_v);")
    np.testing.assert_allclose(got["o_n"], safe_normalize(v), atol=TWIN_ATOL)


@pytest.mark.gl
def test_to_window_matches_its_twin(gl, tmp_path):
    from viewer.core.wireframe import to_window

    clip = np.random.default_rng(4).uniform(-2, 2, (100, 4)).astype(np.float32)
    clip[:, 3] = np.abs(clip[:, 3]) + 0.5
    # to_window lives in the geometry stage; the harness copies it (one line) to run it in a vertex stage.
    line = next(ln for ln in (shaders_dir() / "wireframe.geom").read_text().splitlines()
                if ln.startswith("vec2 to_window"))
    (tmp_path / "to_window.glsl").write_text("uniform vec2 u_viewport_size;\n" + line + "\n")
    source = HARNESS.format(include=tmp_path / "to_window.glsl", inputs="in vec4 a_clip;", outputs="out vec2 o_w;",
                            body="    o_w = to_window(a_clip);")
    (tmp_path / "harness.vert").write_text(source)
    program = build_program(gl, "harness.vert", varyings=["o_w"], root=tmp_path)
    program["u_viewport_size"].value = (640.0, 480.0)
    buffer = gl.buffer(clip.tobytes())
    out = gl.buffer(reserve=len(clip) * 8)
    vao = gl.vertex_array(program, [(buffer, "4f", "a_clip")])
    parking_framebuffer(gl).use()
    vao.transform(out, mode=moderngl.POINTS, vertices=len(clip))
    got = np.frombuffer(out.read(), np.float32).reshape(-1, 2)
    for obj in (vao, out, buffer, program):
        obj.release()
    np.testing.assert_allclose(got, to_window(clip, (640.0, 480.0)), rtol=1e-5, atol=1e-3)
