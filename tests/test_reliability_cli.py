"""Issue 10's classes, each through the command line as a user meets it: never a traceback, never silent garbage.

Every test here failed on the code before the fix (commit 0ce1d98 or the issue's report): a traceback, an exit 0
with NaN or far-away vertices, a raw numpy warning, or an option read the wrong way. docs/reliability.md has the
table of classes and the behaviour owed.
"""

from __future__ import annotations

import json
import os
import resource
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cli_fuzz import join_glb, split_glb
from rig_factory import write_chain_rig
from viewer import paths
from viewer.commands.main import main
from viewer.errors import GLBackendError

ROOT = Path(__file__).resolve().parent.parent


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error(code, err) -> str:
    """The contract for bad input: status 2 and exactly one line, ours."""
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("psd: error: "), err
    return lines[0]


def ours_only(err) -> list[str]:
    """Every stderr line is ours (no numpy RuntimeWarning, no traceback); returns the warnings."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert all(ln.startswith(("psd: warning: ", "psd: error: ")) for ln in lines), err
    return [ln for ln in lines if ln.startswith("psd: warning: ")]


def edited(tmp_path, name, edit, source="arm") -> Path:
    doc, rest = split_glb(paths.bundled_rig(source).read_bytes())
    edit(doc)
    out = tmp_path / name
    out.write_bytes(join_glb(doc, rest))
    return out


# ------------------------------------------------------------------------------ tracebacks that are now one line
@pytest.mark.parametrize("where", ["option", "file"])
def test_a_tiny_sigma_is_refused_by_the_validator(tmp_path, capsys, where):
    """σ = 1e-300 underflowed σ², filled the matrix with NaN and raised 'SVD did not converge'."""
    if where == "option":
        code, _, err = run(capsys, "pose", "arm", "--sigma", "1e-300", "--vertices", tmp_path / "v.npy")
        assert "(option --sigma)" in one_error(code, err)
    else:
        rig = edited(tmp_path, "tiny.glb", lambda d: d["extras"]["psd"]["solver"].update(sigma=1e-300))
        code, _, err = run(capsys, "pose", rig, "--vertices", tmp_path / "v.npy")
        assert "/extras/psd/solver/sigma" in one_error(code, err)
    assert "sigma 1e-300 is outside" in err and not (tmp_path / "v.npy").exists()


def test_an_example_pose_of_1e308_is_refused_in_weighted_psd(tmp_path, capsys):
    """Weighted PSD's per-vertex eigen-decomposition raised on it."""
    def far(doc):
        doc["extras"]["psd"]["examples"][0]["pose"]["elbow"] = 1e308
    rig = edited(tmp_path, "far.glb", far)
    code, _, err = run(capsys, "pose", rig, "--mode", "wpsd", "--vertices", tmp_path / "v.npy")
    line = one_error(code, err)
    assert "/extras/psd/examples/0/pose" in line and "axis ranges from the default pose" in line


def test_shepard_with_no_axes_poses_the_rest_shape(tmp_path, capsys):
    """`extras.psd = {}` with --method shepard raised a zero-size reduction."""
    rig = edited(tmp_path, "empty.glb", lambda d: d["extras"].update(psd={}))
    code, _, err = run(capsys, "pose", rig, "--method", "shepard", "--vertices", tmp_path / "v.npy")
    assert code == 0, err
    assert np.isfinite(np.load(tmp_path / "v.npy")).all()


@pytest.mark.parametrize("target, expected", [
    ("{tmp}", "it is a directory"),
    ("", "an empty path"),
    ("{tmp}/file.txt/v.npy", "a parent of it is a file"),
])
def test_every_output_failure_names_the_path_and_the_reason(tmp_path, capsys, target, expected):
    (tmp_path / "file.txt").write_text("x")
    code, _, err = run(capsys, "pose", "arm", "--vertices", target.format(tmp=tmp_path))
    assert expected in one_error(code, err)


@pytest.mark.gl
def test_a_contact_sheet_too_large_is_refused_before_anything_is_drawn(tmp_path, capsys, monkeypatch):
    """A 200-example rig at 1000x1000 panels failed inside moderngl; the panel count was unbounded."""
    from viewer.commands import pictures

    examples = [(f"bend_{k}", {"bend": 0.6 * (k + 1)}) for k in range(200)]
    rig = tmp_path / "many.glb"
    write_chain_rig(rig, examples=examples, solver={"method": "shepard"})
    drawn = []
    monkeypatch.setattr(pictures, "RenderSession", lambda *a, **k: drawn.append(1))
    code, _, err = run(capsys, "render", rig, "--sheet", "--size", "1000x1000", "--out", tmp_path / "s.png")
    line = one_error(code, err)
    assert "over the limit" in line and "expected --size of at most" in line and not drawn


@pytest.mark.gl
def test_a_framebuffer_the_driver_refuses_is_a_gl_error_naming_the_size(gl, monkeypatch):
    import moderngl

    from viewer.gpu.offscreen import Offscreen

    def refuse(*args, **kwargs):
        raise moderngl.Error("out of memory")

    monkeypatch.setattr(type(gl), "renderbuffer", refuse)
    with pytest.raises(GLBackendError, match="could not allocate a 4000x3000 offscreen framebuffer"):
        Offscreen(gl, (4000, 3000), samples=0)


# ------------------------------------------------------------------------------ silent garbage, now refused or worded
def _set_float(rest: bytes, doc: dict, accessor: int, element: int, value: float) -> bytes:
    a = doc["accessors"][accessor]
    bv = doc["bufferViews"][a["bufferView"]]
    at = 8 + bv.get("byteOffset", 0) + a.get("byteOffset", 0) + 12 * element  # past the BIN chunk header
    b = bytearray(rest)
    struct.pack_into("<f", b, at, value)
    a.pop("min", None), a.pop("max", None)
    return bytes(b)


def test_a_morph_delta_of_1e38_is_refused_at_load(tmp_path, capsys):
    """It overflowed the float32 blend to NaN and psd render wrote a blank frame."""
    doc, rest = split_glb(paths.bundled_rig("arm").read_bytes())
    acc = doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]
    path = tmp_path / "delta.glb"
    path.write_bytes(join_glb(doc, _set_float(rest, doc, acc, 5, 1e38)))
    code, _, err = run(capsys, "render", path, "--out", tmp_path / "r.png")
    line = one_error(code, err)
    assert "/meshes/0/primitives/0/targets/0/POSITION" in line and "(element 5)" in line
    assert not (tmp_path / "r.png").exists()


def test_a_node_translation_of_minus_1e308_is_refused_at_load(tmp_path, capsys):
    """Every vertex became NaN."""
    def far(doc):
        node = next(i for i, n in enumerate(doc["nodes"]) if "translation" in n)
        doc["nodes"][node]["translation"][0] = -1e308
    path = edited(tmp_path, "node.glb", far)
    code, _, err = run(capsys, "pose", path, "--vertices", tmp_path / "v.npy")
    assert "/translation" in one_error(code, err) and "beyond 1e+09" in err


def test_a_needle_scale_is_reported(tmp_path, capsys):
    """Fuzz case 2530 of seed 20261216: one axis of a node scale 1e5x the others poses faithfully (the file asks
    for it) but silently; it is reported now."""
    def needle(doc):
        node = next(i for i, n in enumerate(doc["nodes"]) if "mesh" in n)
        doc["nodes"][node]["scale"] = [1.0, 1e5, 1.0]
    path = edited(tmp_path, "needle.glb", needle)
    code, _, err = run(capsys, "pose", path, "--vertices", tmp_path / "v.npy")
    assert code == 0
    assert any("NODE_SCALE_ANISOTROPIC" in w and "/scale" in w and "1e+05x" in w for w in ours_only(err)), err


def test_a_non_finite_result_is_refused_before_it_is_written(tmp_path, capsys):
    """The face at valence = 1e300: cardinal weights overflow float32. Exit 0 with NaN vertices before."""
    out = tmp_path / "v.npy"
    code, _, err = run(capsys, "pose", "face", "--pose", "valence=1e300", "--vertices", out)
    assert code == 2 and "not finite" in err and not out.exists()
    assert err.strip().splitlines()[-1].startswith("psd: error:")
    ours_only(err)


def test_a_pose_outside_its_range_warns_once_and_clamp_keeps_it_in(tmp_path, capsys):
    """elbow = 500 on a 0..150 axis was accepted without a word."""
    out = tmp_path / "v.npy"
    code, _, err = run(capsys, "pose", "arm", "--pose", "elbow=500", "--vertices", out)
    assert code == 0
    warnings = ours_only(err)
    assert len(warnings) == 1 and "elbow = 500 is outside its range [0, 150]" in warnings[0] and "--clamp" in err
    code, _, err = run(capsys, "pose", "arm", "--pose", "elbow=500", "--clamp", "--vertices", out)
    assert code == 0 and err == ""
    clamped = np.load(out)
    run(capsys, "pose", "arm", "--pose", "elbow=150", "--vertices", out)
    np.testing.assert_array_equal(clamped, np.load(out))


def test_a_far_pose_that_stays_finite_says_how_far_the_correctives_go(tmp_path, capsys):
    code, _, err = run(capsys, "pose", "face", "--pose", "valence=1e40", "--vertices", tmp_path / "v.npy")
    assert code == 0
    warnings = ours_only(err)
    assert any("the correctives move vertices up to" in w and "x the mesh's size" in w for w in warnings)


def _close_pair(tmp_path, distance):
    path = tmp_path / f"pair_{distance:g}.glb"
    write_chain_rig(path, examples=[("bend_60", {"bend": 60.0}), ("bend_60b", {"bend": 60.0 + 120 * distance}),
                                    ("twist_90", {"twist": 90.0}), ("tense", {"tension": 1.0})])
    return path


def test_a_meaningless_solve_is_refused_with_the_pair_and_the_advice(tmp_path, capsys):
    """Two examples 1e-5 apart (above the 1e-6 refusal) put vertices 1.6 km away, silently."""
    code, _, err = run(capsys, "pose", _close_pair(tmp_path, 1e-5), "--pose", "bend=30",
                       "--vertices", tmp_path / "v.npy")
    line = one_error(code, err)
    assert "'bend_60' and 'bend_60b'" in line and "smoothing" in line and "meaningless" in line
    assert "/extras/psd/solver/smoothing" in line
    code, _, err = run(capsys, "pose", _close_pair(tmp_path, 1e-5), "--smoothing", "1e-3",
                       "--vertices", tmp_path / "v.npy")
    assert code == 0, err


@pytest.mark.gl
@pytest.mark.parametrize("command", ["pose", "render"])
def test_every_command_that_solves_prints_the_solver_warnings(tmp_path, capsys, command):
    """Only psd info printed them; psd pose and psd render went through silently."""
    rig = _close_pair(tmp_path, 1e-3)
    out = tmp_path / ("v.npy" if command == "pose" else "r.png")
    code, _, err = run(capsys, command, rig, "--vertices" if command == "pose" else "--out", out,
                       *(["--size", "64x64"] if command == "render" else []))
    assert code == 0, err
    warnings = ours_only(err)
    assert len([w for w in warnings if "amplifies the sculpted deltas" in w]) == 1  # once, not per panel


@pytest.mark.slow
def test_no_raw_numpy_warning_reaches_stderr(tmp_path):
    """A subprocess, as a user runs it: the cases that printed numpy RuntimeWarnings before the error line."""
    env = dict(os.environ, PYTHONWARNINGS="default")
    for argv in (["pose", "face", "--pose", "valence=1e300", "--vertices", str(tmp_path / "v.npy")],
                 ["pose", "arm", "--sigma", "1e-300", "--vertices", str(tmp_path / "v.npy")]):
        done = subprocess.run([sys.executable, "-m", "viewer", *argv], capture_output=True, text=True, env=env,
                              timeout=120, cwd=ROOT)
        assert done.returncode == 2 and "RuntimeWarning" not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr


# ------------------------------------------------------------------------------ files and resources
@pytest.mark.slow
def test_one_accessor_named_by_200_targets_is_refused_before_allocating(tmp_path):
    """A 3.6 KB glTF reached 7.7 GB before failing: the unbacked-element cap counted accessors, not uses."""
    n = 4_999_998
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "accessors": [{"componentType": 5126, "count": n, "type": "VEC3", "min": [0, 0, 0], "max": [0, 0, 0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 0}] * 200}]}]}
    path = tmp_path / "amplify.gltf"
    path.write_text(json.dumps(doc))
    assert path.stat().st_size < 4000

    def limit():  # 3 GiB of address space: the refusal must come long before
        resource.setrlimit(resource.RLIMIT_AS, (3 * 1024**3, 3 * 1024**3))

    done = subprocess.run([sys.executable, "-m", "viewer", "info", str(path)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, preexec_fn=limit)
    assert done.returncode == 2, done.stderr
    assert "is used again" in done.stderr and "/accessors/0" in done.stderr and "targets/" in done.stderr


@pytest.mark.slow
def test_view_without_a_display_writes_the_screenshot_it_was_asked_for(tmp_path):
    """`psd view --frames N --screenshot OUT` exited 0 without writing OUT."""
    out = tmp_path / "shot.png"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["XDG_CONFIG_HOME"] = str(tmp_path / "config")
    done = subprocess.run([sys.executable, "-m", "viewer", "view", "arm", "--frames", "2", "--screenshot", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr
    assert out.is_file() and f"contact sheet to {out}" in done.stdout


@pytest.mark.gl
def test_the_output_extension_names_the_format(tmp_path, capsys):
    """`--out x.jpg` wrote PNG bytes into a .jpg."""
    code, _, err = run(capsys, "render", "arm", "--size", "64x64", "--out", tmp_path / "x.jpg")
    assert code == 0, err
    with Image.open(tmp_path / "x.jpg") as im:
        assert im.format == "JPEG" and im.size[0] == 64
    code, _, err = run(capsys, "render", "arm", "--size", "64x64", "--out", tmp_path / "x.webp")
    assert code == 0 and Image.open(tmp_path / "x.webp").format == "WEBP"
    code, _, err = run(capsys, "render", "arm", "--out", tmp_path / "x.exr")
    assert ".png, .jpg" in one_error(code, err) and not (tmp_path / "x.exr").exists()
    assert int((tmp_path / "x.jpg").stat().st_size) > 0
    with Image.open(tmp_path / "x.jpg") as im:
        assert im.size == (64, 64), "--size is the written image's size"


# ------------------------------------------------------------------------------ command-line habits
def test_a_folder_named_like_a_bundled_rig_does_not_shadow_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "arm").mkdir()
    code, out, err = run(capsys, "info", "arm")
    assert code == 0 and "pose space" in out, err
    code, _, err = run(capsys, "info", tmp_path / "arm")
    assert "this is a folder, not a rig" in one_error(code, err)


@pytest.mark.gl
def test_a_negative_camera_azimuth_needs_no_equals_sign(tmp_path, capsys):
    code, _, err = run(capsys, "render", "arm", "--size", "64x64", "--camera", "-90,0,3", "--out", tmp_path / "a.png")
    assert code == 0, err
    run(capsys, "render", "arm", "--size", "64x64", "--camera=-90,0,3", "--out", tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_usage_hints_name_the_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["render", "arm"])
    assert info.value.code == 2
    assert "(see psd render --help)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["no-such-command"])
    err = capsys.readouterr().err
    assert "(see psd --help)" in err and "psd psd" not in err


@pytest.mark.parametrize("command, advice", [("pose", "psd pose --backend cpu deforms without OpenGL"),
                                             ("render", "psd render needs OpenGL")])
def test_gl_failures_give_each_command_its_own_advice(tmp_path, capsys, monkeypatch, command, advice):
    import moderngl

    def no_egl(*args, **kwargs):
        raise OSError("libEGL.so.1: cannot open shared object file: No such file or directory")

    monkeypatch.setattr(moderngl, "create_context", no_egl)
    argv = (["pose", "arm", "--backend", "gpu", "--vertices", tmp_path / "v.npy"] if command == "pose" else
            ["render", "arm", "--out", tmp_path / "r.png"])
    code, _, err = run(capsys, *argv)
    line = one_error(code, err)
    assert advice in line
    if command == "render":
        assert "run with --backend cpu" not in line  # psd render has no such option


def test_time_needs_an_animation_and_outside_the_clip_is_said(tmp_path, capsys):
    code, _, err = run(capsys, "pose", "arm", "--time", "100", "--vertices", tmp_path / "v.npy")
    assert "--time 100 needs --animation" in one_error(code, err)
    rig = tmp_path / "anim.glb"
    quats = np.array([[0, 0, 0, 1], [0, 0, np.sin(0.4), np.cos(0.4)]], float)
    write_chain_rig(rig, rotation_animation=(2, np.array([0.0, 1.0]), quats))
    code, _, err = run(capsys, "pose", rig, "--animation", "0", "--time", "5", "--vertices", tmp_path / "v.npy")
    assert code == 0
    assert any("--time 5 is outside animation '0' ([0, 1] s)" in w for w in ours_only(err))


def test_an_axis_given_twice_is_refused(tmp_path, capsys):
    code, _, err = run(capsys, "pose", "arm", "--pose", "elbow=10", "--pose", "elbow=20",
                       "--vertices", tmp_path / "v.npy")
    assert "--pose elbow is given twice (10 and 20)" in one_error(code, err)


@pytest.mark.parametrize("name, data, kind", [
    ("picture.png", b"\x89PNG\r\n\x1a\n" + bytes(64), "a PNG image"),
    ("photo.glb", b"\xff\xd8\xff\xe0" + bytes(64), "a JPEG image"),
    ("mesh.gltf", b"# exported\nv 0 0 0\nv 1 0 0\nf 1 2 1\n", "a Wavefront OBJ mesh"),
    ("v.gltf", b"\x93NUMPY" + bytes(64), "a NumPy array"),
])
def test_common_files_that_are_not_gltf_are_recognised(tmp_path, capsys, name, data, kind):
    """A PNG given as a rig reported 'JSON is not UTF-8'."""
    path = tmp_path / name
    path.write_bytes(data)
    code, _, err = run(capsys, "info", path)
    line = one_error(code, err)
    assert f"this is {kind}" in line and "not a glTF file" in line


def test_a_plain_gltf_opens_in_the_mode_its_pictures_are_captioned_with():
    """The viewer said 'SSD (skinning only)' where psd render's caption said 'blend' for the same file."""
    from viewer.app.state import ViewerState
    from viewer.core.modes import MODES
    from viewer.commands.pictures import pose_label
    from viewer.io.rigs import load_rig

    for model in ("AnimatedMorphCube", "RiggedSimple", "MorphPrimitivesTest"):
        path = next((paths.assets_dir() / "samples" / model / "glTF-Binary").glob("*.glb"))
        rig = load_rig(str(path), whole_scene=True)
        state = ViewerState(rig, str(path))
        try:
            assert state.mode == rig.default_mode, model
            assert pose_label(rig, None, rig.default_mode).startswith(MODES[state.mode].caption)
        finally:
            state.close()


# ------------------------------------------------------------------ edits of a rig psd refuses (the long fuzz run)
def _far_example(doc):
    psd = doc["extras"]["psd"]
    examples = psd["examples"] if "examples" in psd else psd["drivers"][0]["examples"]
    examples[0]["pose"]["elbow"] = 1e300


def _near_duplicate(doc):
    psd = doc["extras"]["psd"]
    examples = psd["examples"] if "examples" in psd else psd["drivers"][0]["examples"]
    twin = json.loads(json.dumps(next(e for e in examples if e["name"] == "twist_pos90")))
    twin["name"] = "twist_pos90_again"
    twin["pose"]["twist"] += 1e-4
    examples.append(twin)


@pytest.mark.parametrize("broken", [_far_example, _near_duplicate], ids=["far pose", "near-duplicate example"])
def test_an_edit_that_cannot_mend_a_refused_rig_refuses_it_with_its_error(tmp_path, capsys, broken):
    """mirror copies examples and tune --write may store nothing: on a rig psd info refuses they exited 0 and left
    it refused. Now they refuse with psd info's own message and pointer, and leave the file as it was; an edit that
    mends it (removing the offending example) is allowed, and its result loads."""
    rig = edited(tmp_path, "n.glb", broken)
    info = one_error(*run(capsys, "info", rig)[:3:2])
    before = rig.read_bytes()
    reason = info.removeprefix("psd: error: ").split(" (file ")[0]
    for argv in (("mirror", rig, "--plane", "y"), ("tune", rig, "--write")):
        code, _out, err = run(capsys, *argv)
        line = one_error(code, err)
        assert reason in line and (str(rig) in line or rig.name in line), (argv, line)
        assert rig.read_bytes() == before
    offending = "elbow_70" if broken is _far_example else "twist_pos90_again"
    code, _out, err = run(capsys, "example", "remove", rig, offending)
    assert code == 0, err
    assert run(capsys, "info", rig)[0] == 0


def test_an_edit_finds_a_mesh_node_by_name_where_its_index_is_stale(tmp_path, capsys):
    """The face (version 2) with meshes[0].node = 3.5e38: psd info finds the node by the name beside it, and so does
    example add (it raised IndexError)."""
    def stale(doc):
        for psd in (doc["extras"]["psd"], doc["scenes"][0].get("extras", {}).get("psd")):
            if psd is not None:
                psd["meshes"][0]["node"] = 3.5e38

    rig = edited(tmp_path, "f.glb", stale, source="face")
    code, _out, err = run(capsys, "info", rig)
    assert code == 0, err
    sculpt = tmp_path / "s.npy"
    assert run(capsys, "pose", rig, "--pose", "valence=0.09", "--pose", "arousal=-0.5", "--vertices", sculpt)[0] == 0
    np.save(sculpt, np.load(sculpt) * 1.01)
    code, out, err = run(capsys, "example", "add", rig, "e", "--pose", "valence=0.09", "--pose", "arousal=-0.5",
                         "--sculpt", sculpt)
    assert code == 0 and "wrote" in out, err
    doc, _ = split_glb(rig.read_bytes())
    assert isinstance(doc["extras"]["psd"]["meshes"][0]["node"], int)
    assert run(capsys, "info", rig)[0] == 0
