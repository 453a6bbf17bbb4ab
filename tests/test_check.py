"""``psd check``: a manifest over two sample models and a bundled rig, through the command line.

No references → 1; ``--update`` → 0 with images of exactly the manifest's size; unchanged → 0, twice, byte for byte;
a moved vertex group → 1 for that case alone, with the three images and one JUnit failure; bad manifests → 2 with
one line naming the file, the case and the key; ``--jobs 2`` equals ``--jobs 1``; ``--case`` selects.
"""

from __future__ import annotations

import shutil
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cli_fuzz import join_glb, split_glb
from viewer import paths
from viewer.commands.main import main
from viewer.io.images import load_png

pytestmark = pytest.mark.gl

SAMPLES = paths.assets_dir() / "samples"
MANIFEST = """
[defaults]
size = "96x72"
references = "refs"

[[case]]
name = "figure_walk"
rig = "RiggedFigure.glb"
animation = 0
time = 0.5

[[case]]
name = "figure_pose"
rig = "RiggedFigure.glb"
joints = { arm_joint_L_1 = [0, 0, 40] }
vertices = true

[[case]]
name = "morph_textured"
rig = "MorphPrimitivesTest.glb"
size = "80x80"

[[case]]
name = "arm_bent"
rig = "arm"
pose = { elbow = 120 }
compare = "ssd"
"""


@pytest.fixture
def project(tmp_path, gl):
    shutil.copy(SAMPLES / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb", tmp_path)
    shutil.copy(SAMPLES / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb", tmp_path)
    (tmp_path / "psd.toml").write_text(MANIFEST)
    return tmp_path


def check(capsys, project, *argv):
    code = main(["check", str(project / "psd.toml"), *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def move_vertices(path: Path, count: int = 40, offset: float = 0.05) -> None:
    """Move a group of the first mesh's vertices in place (the BIN chunk), as a broken re-export would."""
    doc, rest = split_glb(path.read_bytes())
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    bv = doc["bufferViews"][acc["bufferView"]]
    stride = bv.get("byteStride", 12)
    b = bytearray(rest)
    for v in range(count):
        at = 8 + bv.get("byteOffset", 0) + acc.get("byteOffset", 0) + v * stride + 4  # y of vertex v
        struct.pack_into("<f", b, at, struct.unpack_from("<f", b, at)[0] + offset)
    acc.pop("min", None), acc.pop("max", None)
    path.write_bytes(join_glb(doc, bytes(b)))


def test_the_regression_workflow(project, capsys, tmp_path):
    code, out, _ = check(capsys, project)
    assert code == 1 and "run with --update" in out and out.count("missing") >= 4

    code, out, _ = check(capsys, project, "--update")
    assert code == 0 and "updated 4 reference(s)" in out
    refs = project / "refs"
    for name, size in (("figure_walk", (96, 72)), ("figure_pose", (96, 72)), ("morph_textured", (80, 80)),
                       ("arm_bent", (96, 72))):
        assert load_png(refs / f"{name}.png").shape[:2] == size[::-1], name
    assert (refs / "figure_pose.npy").is_file()
    first = {p.name: p.read_bytes() for p in refs.iterdir()}

    for _ in range(2):  # unchanged: 0, and deterministic to the byte
        code, out, _ = check(capsys, project)
        assert code == 0 and "all 4 case(s) match" in out
    check(capsys, project, "--update")
    assert {p.name: p.read_bytes() for p in refs.iterdir()} == first

    move_vertices(project / "MorphPrimitivesTest.glb")
    failures, report = tmp_path / "failures", tmp_path / "junit.xml"
    code, out, _ = check(capsys, project, "--out", failures, "--junit", report)
    assert code == 1
    rows = {line.split()[0]: line.split()[1] for line in out.splitlines()[1:5]}
    assert rows == {"figure_walk": "pass", "figure_pose": "pass", "morph_textured": "fail", "arm_bent": "pass"}
    assert sorted(p.name for p in failures.iterdir()) == ["morph_textured.actual.png", "morph_textured.diff.png",
                                                          "morph_textured.expected.png"]
    suite = ET.parse(report).getroot().find("testsuite")
    assert suite.get("tests") == "4" and suite.get("failures") == "1"
    failed = [t for t in suite.iter("testcase") if t.find("failure") is not None]
    assert [t.get("name") for t in failed] == ["morph_textured"]
    assert "fraction=" in failed[0].find("failure").text and "worst=" in failed[0].find("failure").text

    code, out, _ = check(capsys, project, "--case", "arm_bent", "--case", "figure_walk")
    assert code == 0 and "all 2 case(s) match" in out


def test_a_vertex_regression_a_picture_would_miss(project, capsys):
    check(capsys, project, "--update")
    ref = np.load(project / "refs" / "figure_pose.npy")
    np.save(project / "refs" / "figure_pose.npy", ref + np.float32(1e-3) * (ref.max() - ref.min()))
    code, out, _ = check(capsys, project, "--case", "figure_pose")
    assert code == 1 and "vertices moved by" in out


def test_jobs_give_the_same_images(project, capsys):
    check(capsys, project, "--update")
    one = {p.name: p.read_bytes() for p in (project / "refs").iterdir()}
    assert check(capsys, project, "--update", "--jobs", "2")[0] == 0
    assert {p.name: p.read_bytes() for p in (project / "refs").iterdir()} == one


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace('rig = "arm"', 'rig = "arm"\ncolour = "red"'), "/case/3/colour"),
    (lambda t: t.replace('rig = "arm"', 'rig = "no_such.glb"'), "rig 'no_such.glb' not found"),
    (lambda t: t.replace('size = "80x80"', 'size = "80"'), "/case/2/size"),
    (lambda t: t.replace("time = 0.5", "time = -1"), "/case/0/time"),
    (lambda t: t.replace("[defaults]", "[defaults]\nshading = 1"), "/defaults/shading"),
    (lambda t: t.replace('name = "arm_bent"', 'name = "figure_walk"'), "used twice"),
    (lambda t: t.replace("pose = { elbow = 120 }", "pose = { knee = 120 }"), "case 'arm_bent': unknown pose axis"),
    (lambda t: t + "\n[[case]\n", "not valid TOML"),
    # the same request rules as psd pose (viewer.commands.requests): an axis value and a joint rotation on one joint
    (lambda t: t.replace("pose = { elbow = 120 }", "pose = { elbow = 120 }\njoints = { elbow = [0, 0, 10] }"),
     "/case/3/joints"),
    (lambda t: t.replace("joints = { arm_joint_L_1", "joints = { no_joint"), "/case/1/joints"),
])
def test_a_bad_manifest_is_one_line_naming_the_case_and_the_key(project, capsys, edit, needle):
    path = project / "psd.toml"
    path.write_text(edit(path.read_text()))
    code, out, err = check(capsys, project)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and needle in lines[0] and str(path) in lines[0], err
    assert not (project / "refs").exists()
