"""docs/reliability.md rows for the glTF reader not covered elsewhere: huge declared sizes refused before anything is
allocated (data: URIs, zero-filled accessors), non-finite numbers in every kind of float data, and the CLI's
one-line exit-2 contract on the invalid corpus.

Oracles: the glTF 2.0 spec (an accessor without a bufferView is all zeros; byteLength is the buffer's size) and
the glTF-Validator corpus copied into tests/data/invalid.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

import numpy as np
import pytest

from viewer.commands.main import main
from viewer.errors import PsdError
from viewer.io.gltf import Limits, load_scene
from viewer.io.gltf_builder import GltfBuilder

CORPUS = Path(__file__).parent / "data" / "invalid"


def write_gltf(tmp_path, doc: dict, name: str = "t.gltf") -> str:
    path = tmp_path / name
    path.write_text(json.dumps({"asset": {"version": "2.0"}, **doc}))
    return os.fspath(path)


@pytest.mark.parametrize("byte_length, needle", [
    (10**15, "over the limit"),
    (2**62, "over the limit"),
    (10**9, "holds 3 bytes"),
])
def test_data_uri_with_a_huge_byte_length_is_refused_before_decoding(tmp_path, byte_length, needle):
    doc = {"buffers": [{"byteLength": byte_length, "uri": "data:application/octet-stream;base64,AAAA"}]}
    with pytest.raises(PsdError, match=needle) as e:
        load_scene(write_gltf(tmp_path, doc))
    assert "/buffers/0" in str(e.value)


def test_data_uri_payload_larger_than_its_byte_length_is_refused_before_decoding(tmp_path):
    payload = base64.b64encode(b"\0" * 4096).decode()
    doc = {"buffers": [{"byteLength": 4, "uri": "data:application/octet-stream;base64," + payload}]}
    with pytest.raises(PsdError, match="byteLength is 4") as e:
        load_scene(write_gltf(tmp_path, doc))
    assert "/buffers/0/uri" in str(e.value)


def _zero_accessor_doc(count: int) -> dict:
    return {"accessors": [{"componentType": 5126, "count": count, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 0}]}], "nodes": [{"mesh": 0}]}


@pytest.mark.parametrize("count", [50_000_000, 2**62])
def test_zero_filled_accessor_with_a_huge_count_is_refused_before_allocating(tmp_path, count):
    """No byte of the file backs an accessor without a bufferView: a few bytes of JSON must not allocate GiB."""
    with pytest.raises(PsdError, match="over the limit|without data may declare at most") as e:
        load_scene(write_gltf(tmp_path, _zero_accessor_doc(count)))
    assert "/accessors/0/count" in str(e.value)


def test_zero_filled_accessor_cap_is_configurable_and_small_ones_load(tmp_path):
    path = write_gltf(tmp_path, _zero_accessor_doc(4))
    scene = load_scene(path)
    np.testing.assert_array_equal(scene.meshes[0].primitives[0].positions, np.zeros((4, 3)))
    with pytest.raises(PsdError, match="at most 6 components"):
        load_scene(path, limits=Limits(max_unbacked_elements=6))


def _triangle_with(kind: str) -> GltfBuilder:
    """A skinned, morphed, animated triangle with one NaN in the float data named by ``kind``."""
    b = GltfBuilder()
    arrays = {
        "POSITION": np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32),
        "NORMAL": np.tile(np.array([0, 0, 1], np.float32), (3, 1)),
        "WEIGHTS_0": np.tile(np.array([1, 0, 0, 0], np.float32), (3, 1)),
        "target": np.zeros((3, 3), np.float32),
        "ibm": np.eye(4, dtype=np.float32)[None],
        "times": np.array([0.0, 1.0], np.float32),
        "rotations": np.array([[0, 0, 0, 1], [0, 0, 0, 1]], np.float32),
        "morph_weights": np.array([0.0, 1.0], np.float32),
    }
    bad = arrays[kind].copy()
    bad.reshape(-1)[-1] = np.nan
    arrays[kind] = bad
    attrs = {name: b.add_accessor(arrays[name], bounds=False) for name in ("POSITION", "NORMAL", "WEIGHTS_0")}
    attrs["JOINTS_0"] = b.add_accessor(np.zeros((3, 4), np.uint8))
    target = b.add_accessor(arrays["target"], bounds=False)
    ibm = b.add_accessor(arrays["ibm"].reshape(1, 16))
    b.json["accessors"][ibm]["type"] = "MAT4"
    times = b.add_accessor(arrays["times"], bounds=kind != "times")
    rot = b.add_accessor(arrays["rotations"])
    mw = b.add_accessor(arrays["morph_weights"])
    b.json["meshes"] = [{"primitives": [{"attributes": attrs, "targets": [{"POSITION": target}]}]}]
    b.json["nodes"] = [{"mesh": 0, "skin": 0}, {"name": "joint"}]
    b.json["skins"] = [{"joints": [1], "inverseBindMatrices": ibm}]
    b.json["animations"] = [{"samplers": [{"input": times, "output": rot}, {"input": times, "output": mw}],
                             "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}},
                                          {"sampler": 1, "target": {"node": 0, "path": "weights"}}]}]
    b.json["scenes"] = [{"nodes": [0, 1]}]
    return b


@pytest.mark.parametrize("kind, used_by", [
    ("POSITION", "/meshes/0/primitives/0/attributes/POSITION"),
    ("NORMAL", "/meshes/0/primitives/0/attributes/NORMAL"),
    ("WEIGHTS_0", "/meshes/0/primitives/0/attributes/WEIGHTS_0"),
    ("target", "/meshes/0/primitives/0/targets/0/POSITION"),
    ("ibm", "/skins/0/inverseBindMatrices"),
    ("times", "/animations/0/samplers/0/input"),
    ("rotations", "/animations/0/samplers/0/output"),
    ("morph_weights", "/animations/0/samplers/1/output"),
])
def test_non_finite_float_data_is_refused_naming_accessor_element_and_use(tmp_path, kind, used_by):
    path = tmp_path / f"{kind}.glb"
    _triangle_with(kind).write(path)
    with pytest.raises(PsdError, match=r"accessor \d+ element \d+ .*expected finite numbers") as e:
        load_scene(path)
    assert used_by in str(e.value) and str(path) in str(e.value)


def test_twin_without_nan_loads(tmp_path):
    """The files above differ from a loadable one only by the NaN (so the tests fail for the right reason)."""
    b = _triangle_with("POSITION")
    pos = b.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    b.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = b.add_accessor(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32))
    assert pos != b.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    b.write(tmp_path / "ok.glb")
    scene = load_scene(tmp_path / "ok.glb")
    assert len(scene.animations[0].channels) == 2


CORPUS_FILES = sorted(p for p in CORPUS.rglob("*") if p.suffix in (".gltf", ".glb"))


@pytest.mark.parametrize("path", CORPUS_FILES, ids=lambda p: str(p.relative_to(CORPUS)))
def test_cli_on_the_corpus_is_clean(path, tmp_path, capsys):
    """psd info and psd pose: status 0, or status 2 with one line naming the file; never a traceback."""
    for argv in (["info", str(path)], ["pose", str(path), "--vertices", str(tmp_path / "v.npy")]):
        status = main(argv)
        captured = capsys.readouterr()
        assert status in (0, 2), (argv, status)
        if status == 2:
            assert captured.err.count("\n") == 1 and str(path) in captured.err, captured.err
        else:  # success: only our worded warnings (the file's findings), each once
            lines = captured.err.splitlines()
            assert all(ln.startswith("psd: warning: ") for ln in lines), captured.err
            assert len(lines) == len(set(lines)), captured.err


def test_skin_joints_without_a_common_root_load_with_a_named_warning(tmp_path):
    b = GltfBuilder()
    pos = b.add_accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32))
    jnt = b.add_accessor(np.array([[0, 1, 0, 0]] * 3, np.uint8))
    wgt = b.add_accessor(np.array([[0.5, 0.5, 0, 0]] * 3, np.float32))
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": jnt, "WEIGHTS_0": wgt}}]}]
    b.json["nodes"] = [{"mesh": 0, "skin": 0}, {"name": "a", "translation": [0, 2, 0]}, {"name": "b"}]
    b.json["skins"] = [{"joints": [1, 2]}]
    b.write(tmp_path / "roots.glb")
    scene = load_scene(tmp_path / "roots.glb")
    found = [w for w in scene.warnings if w.code == "SKIN_NO_COMMON_ROOT"]
    assert len(found) == 1 and found[0].pointer == "/skins/0/joints" and "2 separate hierarchies" in found[0].message
    from viewer.io.rigs import load_rig

    # Identity IBMs: each vertex moves by half of joint a's translation.
    np.testing.assert_allclose(load_rig(tmp_path / "roots.glb").deform(mode="ssd"),
                               [[0, 1, 0], [1, 1, 0], [0, 2, 0]], atol=1e-6)
