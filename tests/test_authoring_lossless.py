"""Authoring edits (``psd axis add``, ``psd example add|remove``) are lossless and valid glTF, driven through the
command line as users do.

Losslessness: every top-level array but accessors/bufferViews keeps its length; every field but ``extras.psd``, the
edited mesh's ``targets`` / ``weights`` / ``extras.targetNames`` and the outputs of weight animations that had to
grow is identical; old accessors, bufferViews and buffer bytes are a prefix of the new ones; images are the same
bytes, the texture still renders and the animations still play. Validity: the Khronos glTF-Validator
(``tests/gltf_validator.py``) finds no error an edit added (none at all where the original has none). File form:
a ``.gltf`` with an external ``.bin`` stays so, an embedded one stays embedded, ``-o`` leaves the input untouched.

No sample is both textured and animated: MorphPrimitivesTest carries the texture (two primitives, a morph target,
mesh weights), AnimatedMorphCube (a morph-weight animation) and RobotExpressive (skinned, 14 clips animating
the morphed head's weights, three primitives) the animations.
"""

from __future__ import annotations

import base64
import copy
import json
import shutil
import struct
from pathlib import Path

import numpy as np
from rig_factory import flat_pose_space
import pytest

from gltf_validator import issue_set, validate_many
from viewer import paths
from viewer.commands.main import main
from viewer.core.animation import animation_duration, sample_animation
from viewer.io.gltf import load_scene
from viewer.io.rigs import load_rig
from viewer.errors import PsdError

SAMPLES = paths.assets_dir() / "samples"
TEXTURED = SAMPLES / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"
MORPH_ANIMATED = SAMPLES / "AnimatedMorphCube" / "glTF-Binary" / "AnimatedMorphCube.glb"
ROBOT = SAMPLES / "RobotExpressive" / "RobotExpressive.glb"
RIGGED_SIMPLE = SAMPLES / "RiggedSimple" / "glTF" / "RiggedSimple.gltf"  # one external .bin
SIMPLE_SKIN = SAMPLES / "SimpleSkin" / "glTF" / "SimpleSkin.gltf"  # four external .bin files
SIMPLE_SKIN_EMBEDDED = SAMPLES / "SimpleSkin" / "glTF-Embedded" / "SimpleSkin.gltf"  # data: URIs
FIGURE = SAMPLES / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
# A joint of each skinned sample for a joint-driven axis (the others get an abstract axis only).
JOINTS = {"RiggedSimple.gltf": "Bone.001", "SimpleSkin.gltf": "node_2", "RiggedFigure.glb": "leg_joint_L_2"}


# ------------------------------------------------------------------------------------------------ helpers
def run(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def copy_sample(sample: Path, folder: Path) -> Path:
    """The sample copied into ``folder`` (a .gltf with the files beside it)."""
    folder.mkdir(parents=True, exist_ok=True)
    if sample.suffix == ".gltf":
        for f in sample.parent.iterdir():
            shutil.copy(f, folder / f.name)
    else:
        shutil.copy(sample, folder / sample.name)
    return folder / sample.name


def read_gltf(path: Path) -> tuple[dict, list[bytes]]:
    """The JSON and every buffer's bytes (GLB BIN chunk, data: URI or external file), independently of viewer."""
    data = path.read_bytes()
    chunk = None
    if data[:4] == b"glTF":
        n = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20:20 + n])
        if len(data) > 20 + n:
            m, kind = struct.unpack_from("<I4s", data, 20 + n)
            assert kind == b"BIN\0"
            chunk = data[28 + n:28 + n + m]
    else:
        doc = json.loads(data)
    buffers = []
    for b in doc.get("buffers", []):
        uri = b.get("uri")
        if uri is None:
            blob = chunk
        elif uri.startswith("data:"):
            blob = base64.b64decode(uri.split(",", 1)[1])
        else:
            blob = (path.parent / uri).read_bytes()
        buffers.append(blob[:b["byteLength"]])
    return doc, buffers


def view_bytes(doc: dict, buffers: list[bytes], view: int) -> bytes:
    v = doc["bufferViews"][view]
    start = v.get("byteOffset", 0)
    return buffers[v["buffer"]][start:start + v["byteLength"]]


def sculpt_at(capsys, rig: Path, folder: Path, name: str, poses: list[str], centre: int = 0,
              amplitude: float = 0.05) -> Path:
    """A sculpt made on ``psd pose --vertices`` at ``poses``: a smooth bump around vertex ``centre``."""
    posed_path = folder / f"{name}_posed.npy"
    run(capsys, "pose", rig, *[x for p in poses for x in ("--pose", p)], "--vertices", posed_path)
    posed = np.load(posed_path).astype(np.float64)
    size = float(np.linalg.norm(np.ptp(posed, axis=0)))
    c = posed[centre % len(posed)]
    falloff = np.exp(-np.sum((posed - c) ** 2, axis=1) / (0.3 * size) ** 2)
    sculpt = posed + amplitude * size * falloff[:, None] * np.array([0.3, 1.0, -0.2])
    out = folder / f"{name}.npy"
    np.save(out, sculpt.astype(np.float32))
    return out


def psd_mesh(doc: dict) -> int:
    return doc["nodes"][flat_pose_space(doc)["mesh_node"]]["mesh"]


def target_count(doc: dict, mesh: int) -> list[int]:
    return [len(p.get("targets", [])) for p in doc["meshes"][mesh]["primitives"]]


def weight_samplers(doc: dict, mesh: int) -> set[tuple[int, int]]:
    """(animation, sampler) of the channels animating the weights of a node showing ``mesh``."""
    users = {i for i, n in enumerate(doc.get("nodes", [])) if n.get("mesh") == mesh}
    return {(a, ch["sampler"]) for a, anim in enumerate(doc.get("animations", [])) for ch in anim["channels"]
            if ch["target"].get("path") == "weights" and ch["target"].get("node") in users}


def assert_same_pose_space(scene_copy: dict, root: dict) -> None:
    """The scene's copy is the root's pose space: the same object for version 2; for a version-1 root, its
    version-2 form (the same axes, examples, targets, mesh and solver, with node names beside the indices)."""
    if root.get("version", 1) == 2 or "drivers" in root:
        assert scene_copy == root, "the scene's copy of extras.psd differs"
        return
    assert scene_copy["version"] == 2, "the scene's copy of a version-1 pose space is version 2"
    a, b = flat_pose_space({"extras": {"psd": scene_copy}}), flat_pose_space({"extras": {"psd": root}})
    assert a["mesh_node"] == b["mesh_node"] and a["solver"] == b["solver"]
    assert [{k: v for k, v in x.items() if k != "joint_name"} for x in a["axes"]] == b["axes"]
    assert [(e["name"], e["pose"], e["targets"]) for e in a["examples"]] == \
        [(e["name"], e["pose"], e["targets"]) for e in b["examples"]]


def assert_lossless(before: dict, after: dict, mesh: int, added: int, *, buffer_uri_may_change: bool = False):
    """``after`` is ``before`` with ``added`` morph targets on mesh ``mesh`` (and extras.psd): nothing else moved."""
    for key in set(before) | set(after):
        if isinstance(before.get(key), list) and key not in ("accessors", "bufferViews"):
            assert len(after.get(key, [])) == len(before[key]), f"top-level {key} changed length"
    simple = set(before) | set(after)
    simple -= {"accessors", "bufferViews", "buffers", "extras", "meshes", "animations", "scenes"}
    for key in simple:
        assert after.get(key) == before.get(key), f"top-level {key} changed"
    # the scenes: as they were, but for the copy of the pose space in the default scene's extras (Blender keeps
    # scene extras and drops the root's; docs/rig-format.md), version 2 whatever the root's
    scenes = copy.deepcopy(after.get("scenes"))
    for scene in scenes or []:
        if isinstance(scene.get("extras"), dict) and "psd" in scene["extras"]:
            assert_same_pose_space(scene["extras"]["psd"], after["extras"]["psd"])
            del scene["extras"]["psd"]
            if not scene["extras"] and "extras" not in (before["scenes"][0] if before.get("scenes") else {}):
                del scene["extras"]
    assert scenes == before.get("scenes"), "top-level scenes changed"
    # old accessors and views are kept as they were, in place; the new ones are appended
    for key in ("accessors", "bufferViews"):
        old = before.get(key, [])
        assert after[key][:len(old)] == old, f"an existing entry of {key} changed"
    for i, (b, a) in enumerate(zip(before.get("buffers", []), after["buffers"])):
        b, a = dict(b), dict(a)
        if i == 0:
            assert a.pop("byteLength") >= b.pop("byteLength")
            if buffer_uri_may_change:
                a.pop("uri", None), b.pop("uri", None)
        assert a == b, f"buffer {i} changed"
    extras = dict(after.get("extras", {}))
    assert "psd" in extras
    extras.pop("psd")
    assert extras == before.get("extras", {}), "root extras other than extras.psd changed"

    # the meshes: only the edited one changed, only in its targets, weights and targetNames
    for m, (b, a) in enumerate(zip(before["meshes"], after["meshes"])):
        if m != mesh:
            assert a == b, f"mesh {m} (not edited) changed"
    b, a = copy.deepcopy(before["meshes"][mesh]), copy.deepcopy(after["meshes"][mesh])
    t0 = len(b["primitives"][0].get("targets", []))
    assert target_count(after, mesh) == [t0 + added] * len(a["primitives"]), "primitives differ in target count"
    positions = [p["attributes"]["POSITION"] for p in a["primitives"]]
    for pb, pa, pos in zip(b["primitives"], a["primitives"], positions):
        old_targets, new_targets = pb.pop("targets", []), pa.pop("targets", [])
        assert new_targets[:t0] == old_targets
        for t in new_targets[t0:]:
            acc = after["accessors"][t["POSITION"]]
            assert t["POSITION"] >= len(before["accessors"])
            assert acc["componentType"] == 5126 and acc["type"] == "VEC3"
            assert acc["count"] == after["accessors"][pos]["count"]
            assert len(acc["min"]) == 3 and len(acc["max"]) == 3, "a POSITION target accessor needs min and max"
            assert set(t) <= {"POSITION", "NORMAL", "TANGENT"}
        assert pa == pb, "a primitive changed beyond its targets"
    if "weights" in b:
        assert a.pop("weights") == b.pop("weights") + [0.0] * added, "mesh.weights did not grow with zeros"
    else:
        assert "weights" not in a
    names = a.get("extras", {}).pop("targetNames")
    assert len(names) == t0 + added
    old_names = b.get("extras", {}).pop("targetNames", None)
    if old_names is not None:
        assert names[:t0] == old_names
    assert (a.get("extras") or {}) == (b.get("extras") or {})
    a.pop("extras", None), b.pop("extras", None)
    assert a == b, "the edited mesh changed beyond targets / weights / targetNames"

    # animations: only the outputs of the weight channels of that mesh were rewritten (grown)
    grown = weight_samplers(before, mesh)
    for k, (b, a) in enumerate(zip(before.get("animations", []), after.get("animations", []))):
        assert a["channels"] == b["channels"]
        assert {x: y for x, y in a.items() if x != "samplers"} == {x: y for x, y in b.items() if x != "samplers"}
        for s, (sb, sa) in enumerate(zip(b["samplers"], a["samplers"])):
            if (k, s) in grown and added:
                sa, sb = dict(sa), dict(sb)
                out_a, out_b = sa.pop("output"), sb.pop("output")
                assert out_a >= len(before["accessors"]), "a weight animation that had to grow did not"
                n_before = before["accessors"][out_b]["count"]
                assert after["accessors"][out_a]["count"] * t0 == n_before * (t0 + added)
            assert sa == sb, f"animation {k} sampler {s} changed"


def assert_prefix(old: bytes, new: bytes):
    assert len(new) >= len(old) and new[:len(old)] == old, "the original buffer bytes are not kept in front"


def one_mesh(rig: Path) -> list[str]:
    """``--mesh`` of the first skinned or morphed mesh node of a file with several: one deformed mesh, whose edit the
    checks here follow (a rig of several meshes is tests/test_drivers.py's)."""
    from viewer.io.rig_format import default_mesh_node

    scene = load_scene(str(rig))
    return ["--mesh", str(default_mesh_node(scene))] if len(scene.mesh_nodes()) > 1 else []


def add_axis_and_example(capsys, rig: Path, folder: Path, *, out: Path | None = None) -> Path:
    """``psd axis add RIG smile --min 0 --max 1`` then ``psd example add ... smile_full --pose smile=1``."""
    o = ["-o", out] if out is not None else []
    run(capsys, "axis", "add", rig, "smile", "--min", "0", "--max", "1", *one_mesh(rig), *o)
    edited = out if out is not None else rig
    sculpt = sculpt_at(capsys, edited, folder, "smile_full", ["smile=1"])
    run(capsys, "example", "add", edited, "smile_full", "--pose", "smile=1", "--sculpt", sculpt)
    return edited


# ------------------------------------------------------------------------------------------------ texture
def test_an_edit_keeps_the_textured_sample_byte_for_byte(tmp_path, capsys):
    """MorphPrimitivesTest (embedded JPEG, two primitives, a morph target at weight 0.5): an abstract axis and an
    example change nothing but what they must; the image bytes and every old buffer byte stay."""
    rig = copy_sample(TEXTURED, tmp_path)
    before, before_bufs = read_gltf(rig)
    add_axis_and_example(capsys, rig, tmp_path)
    after, after_bufs = read_gltf(rig)
    mesh = psd_mesh(after)
    assert_lossless(before, after, mesh, added=1)
    assert after["meshes"][mesh]["weights"] == [0.5, 0.0]
    assert after["meshes"][mesh]["extras"]["targetNames"][-1] == "smile_full"
    assert_prefix(before_bufs[0], after_bufs[0])
    assert len(before["images"]) == 1
    for i, image in enumerate(before["images"]):
        assert after["images"][i] == image
        assert view_bytes(after, after_bufs, image["bufferView"]) == view_bytes(before, before_bufs,
                                                                                 image["bufferView"])
    assert after["extras"]["psd"]["examples"] == [{"name": "smile_full", "target": 1, "pose": {"smile": 1.0}}]
    # the example reproduces its sculpt; the default pose is the original mesh
    rig_after = load_rig(str(rig))
    sculpt = np.load(tmp_path / "smile_full.npy")
    size = float(np.linalg.norm(np.ptp(sculpt, axis=0)))
    assert np.abs(rig_after.deform({"smile": 1.0}, mode="psd") - sculpt).max() <= 1e-5 * size
    # at the default pose: the file as it was (its own target at its weight 0.5; psd mode keeps it)
    np.testing.assert_allclose(rig_after.deform(None, mode="psd"), load_rig(str(TEXTURED)).deform(None),
                               atol=1e-6 * size)
    assert rig_after.geometry.uv is not None and len(rig_after.geometry.textures) == 1


@pytest.mark.gl
def test_the_texture_still_renders_after_an_edit(tmp_path, capsys, gl):
    """``psd render`` of the edited file, in blend mode and in psd mode at the default pose (the file's own
    target at its weight under the correctives): the same picture as the original, the red/green checker of the
    texture there, not a flat colour."""
    from viewer.io.images import load_png

    rig = copy_sample(TEXTURED, tmp_path / "edit")
    add_axis_and_example(capsys, rig, tmp_path)
    frames = {}
    for name, path, mode in [("original", TEXTURED, "blend"), ("edited", rig, "blend"), ("psd", rig, "psd")]:
        out = tmp_path / f"{name}.png"
        run(capsys, "render", path, "--out", out, "--size", "256x256", "--mode", mode)
        frames[name] = load_png(out)[..., :3].astype(int)
    for name in ("edited", "psd"):
        diff = np.abs(frames[name] - frames["original"]).max(axis=2)
        assert (diff > 8).mean() < 0.002, f"{name}: {(diff > 8).mean():.2%} of the pixels changed (max {diff.max()})"
    for name in ("edited", "psd"):
        img = frames[name]
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        red = ((r > g + 60) & (r > b + 60)).mean()
        green = ((g > r + 60) & (g > b + 60)).mean()
        dark_red = ((r > 40) & (r < 0.6 * img.max()) & (r > g + 20)).mean()
        assert red > 0.02 and green > 0.005 and dark_red > 0.005, (name, red, green, dark_red)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200, f"{name}: too few colours for a texture"


# ------------------------------------------------------------------------------------------------ animation
def sampled(scene, animation: int, t: float):
    pose = sample_animation(scene, animation, t)
    return pose.translation, pose.rotation, pose.scale, pose.weights


@pytest.mark.parametrize("sample", [MORPH_ANIMATED, ROBOT], ids=lambda p: p.stem)
def test_the_animations_still_play_after_an_edit(tmp_path, capsys, sample):
    """Every clip sampled at a few times: node transforms identical, weights identical with one more, zero, column
    for the new target; the deformed mesh (blend, the file's animated weights) is the same too."""
    rig = copy_sample(sample, tmp_path)
    before, before_bufs = read_gltf(rig)
    add_axis_and_example(capsys, rig, tmp_path)
    after, after_bufs = read_gltf(rig)
    mesh = psd_mesh(after)
    assert_lossless(before, after, mesh, added=1)
    assert_prefix(before_bufs[0], after_bufs[0])
    t0 = len(before["meshes"][mesh]["primitives"][0].get("targets", []))
    assert weight_samplers(before, mesh), "the sample should animate the edited mesh's weights"

    old, new = load_scene(str(sample)), load_scene(str(rig))
    old_rig, new_rig = load_rig(str(sample)), load_rig(str(rig))
    assert len(new.animations) == len(old.animations) > 0
    node = flat_pose_space(after)["mesh_node"]
    for a, anim in enumerate(old.animations):
        assert new.animations[a].name == anim.name
        for ca, cb in zip(anim.channels, new.animations[a].channels):
            assert (ca.node, ca.path, ca.interpolation) == (cb.node, cb.path, cb.interpolation)
            np.testing.assert_array_equal(ca.times, cb.times)
            if ca.path == "weights" and ca.node == node:
                assert cb.values.shape == (len(ca.values), t0 + 1)
                np.testing.assert_array_equal(cb.values[:, :t0], ca.values)
                assert not cb.values[:, t0:].any()
            else:
                np.testing.assert_array_equal(cb.values, ca.values)
        duration = animation_duration(old, a)
        times = [0.0, 0.37 * duration, 0.5 * duration + 1e-3, duration] if a < 3 else [0.61 * duration]
        for t in times:
            ta, ra, sa, wa = sampled(old, a, t)
            tb, rb, sb, wb = sampled(new, a, t)
            np.testing.assert_array_equal(ta, tb)
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(sa, sb)
            assert set(wa) == set(wb)
            for n, w in wa.items():
                if n == node:
                    np.testing.assert_array_equal(wb[n][:t0], w)
                    assert wb[n][t0:].tolist() == [0.0]
                else:
                    np.testing.assert_array_equal(wb[n], w)
            if a < 3:
                np.testing.assert_allclose(new_rig.deform(None, mode="blend", animation=a, time=t),
                                           old_rig.deform(None, mode="blend", animation=a, time=t), atol=1e-6)


# ------------------------------------------------------------------------------------------------ removal
@pytest.mark.parametrize("sample", [TEXTURED, MORPH_ANIMATED], ids=lambda p: p.stem)
def test_example_remove_renumbers_and_returns_to_the_original(tmp_path, capsys, sample):
    """Two examples; removing the first drops the second's target index by one with the same deltas (on every
    primitive, weights, targetNames and weight animations); removing the second gives the original targets back."""
    rig = copy_sample(sample, tmp_path)
    before, _ = read_gltf(rig)
    run(capsys, "axis", "add", rig, "smile", "--min", "0", "--max", "1")
    first = sculpt_at(capsys, rig, tmp_path, "first", ["smile=1"], centre=0)
    run(capsys, "example", "add", rig, "first", "--pose", "smile=1", "--sculpt", first)
    second = sculpt_at(capsys, rig, tmp_path, "second", ["smile=0.5"], centre=-1, amplitude=-0.03)
    run(capsys, "example", "add", rig, "second", "--pose", "smile=0.5", "--sculpt", second)
    two, _ = read_gltf(rig)
    mesh = psd_mesh(two)
    t0 = len(before["meshes"][mesh]["primitives"][0].get("targets", []))
    assert_lossless(before, two, mesh, added=2)
    assert [(e["name"], e["target"]) for e in flat_pose_space(two)["examples"]] == [("first", t0), ("second", t0 + 1)]
    rig_two = load_rig(str(rig))
    deltas_second = np.array(rig_two.geometry.targets[t0 + 1])
    assert np.abs(deltas_second).max() > 0
    second_accessors = [p["targets"][t0 + 1] for p in two["meshes"][mesh]["primitives"]]

    run(capsys, "example", "remove", rig, "first")
    one, _ = read_gltf(rig)
    assert_lossless(before, one, mesh, added=1)
    assert [(e["name"], e["target"]) for e in flat_pose_space(one)["examples"]] == [("second", t0)]
    # the first's accessors and bytes were dropped (renumbering the later ones); the second's are the same data
    strip = lambda acc: {k: v for k, v in acc.items() if k != "bufferView"}  # noqa: E731
    assert [{k: strip(one["accessors"][i]) for k, i in p["targets"][t0].items()}
            for p in one["meshes"][mesh]["primitives"]] == [{k: strip(two["accessors"][i]) for k, i in t.items()}
                                                            for t in second_accessors]
    assert one["meshes"][mesh]["extras"]["targetNames"][t0:] == ["second"]
    rig_one = load_rig(str(rig))
    np.testing.assert_array_equal(rig_one.geometry.targets[t0], deltas_second)
    np.testing.assert_array_equal(rig_one.geometry.targets[:t0], load_rig(str(sample)).geometry.targets)
    size = float(np.linalg.norm(np.ptp(np.load(second), axis=0)))
    np.testing.assert_allclose(rig_one.deform({"smile": 0.5}, mode="psd"), np.load(second), atol=1e-5 * size)
    old_scene, scene_one = load_scene(str(sample)), load_scene(str(rig))
    for a, anim in enumerate(old_scene.animations):
        for ca, cb in zip(anim.channels, scene_one.animations[a].channels):
            if ca.path == "weights":
                np.testing.assert_array_equal(cb.values, np.concatenate([ca.values, np.zeros((len(ca.values), 1))],
                                                                        axis=1))

    run(capsys, "example", "remove", rig, "second")
    none, _ = read_gltf(rig)
    assert flat_pose_space(none)["examples"] == []
    assert target_count(none, mesh) == target_count(before, mesh)
    for pb, pa in zip(before["meshes"][mesh]["primitives"], none["meshes"][mesh]["primitives"]):
        assert pa == pb
    assert none["meshes"][mesh].get("weights") == before["meshes"][mesh].get("weights")
    # Nothing the edits made is left behind: only the file's own weight outputs, replaced by the first edit,
    # stay (once) unreferenced.
    replaced = len(weight_samplers(before, mesh))
    assert len(before["accessors"]) <= len(none["accessors"]) <= len(before["accessors"]) + replaced
    assert none["buffers"][0]["byteLength"] <= before["buffers"][0]["byteLength"] + 3 + sum(  # 3: alignment
        before["accessors"][before["animations"][a]["samplers"][s_]["output"]]["count"] * 4 + 4
        for a, s_ in weight_samplers(before, mesh))
    scene_none = load_scene(str(rig))
    for a, anim in enumerate(old_scene.animations):
        for ca, cb in zip(anim.channels, scene_none.animations[a].channels):
            np.testing.assert_array_equal(cb.values, ca.values)


# ------------------------------------------------------------------------------------------------ validity
def edit_chain(capsys, rig: Path, folder: Path, joint: str | None) -> list[Path]:
    """Each stage written with ``-o`` to its own file (the input compared byte for byte after every stage):
    axis (+ joint axis), one example, a second example (at the joint axis where there is one), the first removed."""
    ext = rig.suffix
    stages = [folder / f"stage{k}{ext}" for k in range(1, 5)]
    snapshot = {p: p.read_bytes() for p in rig.parent.iterdir() if p.is_file()}

    def untouched():
        for p, data in snapshot.items():
            assert p.read_bytes() == data, f"-o modified {p.name}"

    run(capsys, "axis", "add", rig, "smile", "--min", "0", "--max", "1", *one_mesh(rig), "-o", stages[0])
    untouched()
    pose2 = ["smile=0.5"]
    if joint is not None:
        run(capsys, "axis", "add", stages[0], "bend", "--joint", joint, "--rotation-axis", "0,0,1", "--min", "-90",
            "--max", "90")
        pose2 = ["bend=40"]
    sculpt1 = sculpt_at(capsys, stages[0], folder, "s1", ["smile=1"])
    run(capsys, "example", "add", stages[0], "first", "--pose", "smile=1", "--sculpt", sculpt1, "-o", stages[1])
    sculpt2 = sculpt_at(capsys, stages[1], folder, "s2", pose2, centre=-1)
    run(capsys, "example", "add", stages[1], "second", *[x for p in pose2 for x in ("--pose", p)], "--sculpt",
        sculpt2, "-o", stages[2])
    run(capsys, "example", "remove", stages[2], "first", "-o", stages[3])
    untouched()
    return stages


VALIDATED = [TEXTURED, MORPH_ANIMATED, ROBOT, RIGGED_SIMPLE, SIMPLE_SKIN, SIMPLE_SKIN_EMBEDDED, FIGURE]


@pytest.mark.parametrize("sample", VALIDATED, ids=lambda p: f"{p.parent.name}-{p.name}")
def test_the_validator_finds_no_error_an_edit_added(tmp_path, capsys, sample):
    """The Khronos validator on the original and on each stage of an edit: no new error and no new warning; an
    original without errors (all but RobotExpressive, whose skin weights are not normalised) stays without."""
    rig = copy_sample(sample, tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    stages = edit_chain(capsys, rig, out, JOINTS.get(sample.name))
    original, *edited = validate_many([rig, *stages])
    for stage, report in zip(stages, edited):
        new_errors = issue_set(report) - issue_set(original)
        assert not new_errors, f"{stage.name}: the edit added validator errors {sorted(new_errors)[:5]}"
        assert report["numErrors"] <= original["numErrors"]
        if original["numErrors"] == 0:
            assert report["numErrors"] == 0, report["errors"][:5]
        new_warnings = issue_set(report, "warnings") - issue_set(original, "warnings")
        assert not new_warnings, f"{stage.name}: the edit added validator warnings {sorted(new_warnings)}"
    if sample == ROBOT:  # pinned: its errors are the file's own (non-normalised WEIGHTS_0 of the hands)
        assert original["numErrors"] > 0
        assert {c for c, _, _ in issue_set(original)} == {"ACCESSOR_WEIGHTS_NON_NORMALIZED"}
    else:
        assert original["numErrors"] == 0, original["errors"][:5]
    # the last stage is the original plus exactly the second example
    before, _ = read_gltf(rig)
    last, _ = read_gltf(stages[3])
    assert_lossless(before, last, psd_mesh(last), added=1, buffer_uri_may_change=True)


# ------------------------------------------------------------------------------------------------ file forms
@pytest.mark.parametrize("sample", [RIGGED_SIMPLE, SIMPLE_SKIN], ids=lambda p: p.stem)
def test_a_gltf_with_external_bin_stays_so(tmp_path, capsys, sample):
    """In place: still a JSON .gltf, buffer 0 still the same external .bin with the old bytes in front, the other
    .bin files untouched, no data: URI. With -o elsewhere: OUT.gltf + OUT.bin and copies of the other buffers; the
    input folder unchanged. Both load, reproduce the sculpt and validate."""
    rig = copy_sample(sample, tmp_path / "in")
    before, before_bufs = read_gltf(rig)
    side = {p.name: p.read_bytes() for p in rig.parent.iterdir() if p.suffix == ".bin"}
    add_axis_and_example(capsys, rig, tmp_path)
    assert rig.read_bytes()[:1] == b"{"
    after, after_bufs = read_gltf(rig)
    assert_lossless(before, after, psd_mesh(after), added=1)
    assert [b["uri"] for b in after["buffers"]] == [b["uri"] for b in before["buffers"]]
    assert not any(b["uri"].startswith("data:") for b in after["buffers"])
    first = after["buffers"][0]["uri"]
    assert (rig.parent / first).stat().st_size == after["buffers"][0]["byteLength"] > len(before_bufs[0])
    assert_prefix(side[first], (rig.parent / first).read_bytes())
    for b in before["buffers"][1:]:
        assert (rig.parent / b["uri"]).read_bytes() == side[b["uri"]]
    assert sorted(p.name for p in rig.parent.iterdir()) == sorted([rig.name, *side]), "stray files were written"
    sculpt = np.load(tmp_path / "smile_full.npy")
    size = float(np.linalg.norm(np.ptp(sculpt, axis=0)))
    assert np.abs(load_rig(str(rig)).deform({"smile": 1.0}, mode="psd") - sculpt).max() <= 1e-5 * size

    # -o into another folder: the input folder is left exactly as it is
    snapshot = {p.name: p.read_bytes() for p in rig.parent.iterdir()}
    out = tmp_path / "elsewhere" / "edited.gltf"
    out.parent.mkdir()
    sculpt2 = sculpt_at(capsys, rig, tmp_path, "half", ["smile=0.5"], centre=-1)
    run(capsys, "example", "add", rig, "half", "--pose", "smile=0.5", "--sculpt", sculpt2, "-o", out)
    assert {p.name: p.read_bytes() for p in rig.parent.iterdir()} == snapshot
    moved, moved_bufs = read_gltf(out)
    assert out.read_bytes()[:1] == b"{"
    assert moved["buffers"][0]["uri"] == "edited.bin"
    assert [b["uri"] for b in moved["buffers"][1:]] == [b["uri"] for b in before["buffers"][1:]]
    assert sorted(p.name for p in out.parent.iterdir()) == sorted(["edited.gltf", "edited.bin",
                                                                   *[b["uri"] for b in before["buffers"][1:]]])
    assert_prefix(after_bufs[0], moved_bufs[0])
    for b in before["buffers"][1:]:
        assert (out.parent / b["uri"]).read_bytes() == side[b["uri"]]
    assert_lossless(before, moved, psd_mesh(moved), added=2, buffer_uri_may_change=True)
    assert np.abs(load_rig(str(out)).deform({"smile": 0.5}, mode="psd") - np.load(sculpt2)).max() <= 1e-5 * size
    original, edited, elsewhere = validate_many([sample, rig, out])
    assert original["numErrors"] == edited["numErrors"] == elsewhere["numErrors"] == 0, (edited["errors"],
                                                                                         elsewhere["errors"])


def test_an_embedded_gltf_stays_embedded(tmp_path, capsys):
    """SimpleSkin glTF-Embedded: every buffer stays a data: URI (the old bytes in front), nothing is written beside
    it, in place or with -o (which leaves the input untouched); it loads and validates."""
    rig = copy_sample(SIMPLE_SKIN_EMBEDDED, tmp_path / "in")
    before, before_bufs = read_gltf(rig)
    assert all(b["uri"].startswith("data:") for b in before["buffers"])
    add_axis_and_example(capsys, rig, tmp_path)
    after, after_bufs = read_gltf(rig)
    assert rig.read_bytes()[:1] == b"{"
    assert all(b["uri"].startswith("data:") for b in after["buffers"])
    assert [p.name for p in rig.parent.iterdir()] == [rig.name]
    assert_lossless(before, after, psd_mesh(after), added=1, buffer_uri_may_change=True)
    assert_prefix(before_bufs[0], after_bufs[0])
    assert after_bufs[1:] == before_bufs[1:]

    snapshot = rig.read_bytes()
    out = tmp_path / "elsewhere" / "edited.gltf"
    out.parent.mkdir()
    run(capsys, "example", "remove", rig, "smile_full", "-o", out)
    assert rig.read_bytes() == snapshot
    assert [p.name for p in out.parent.iterdir()] == ["edited.gltf"]
    moved, _ = read_gltf(out)
    assert all(b["uri"].startswith("data:") for b in moved["buffers"])
    assert target_count(moved, psd_mesh(moved)) == [0]
    load_rig(str(out))
    reports = validate_many([SIMPLE_SKIN_EMBEDDED, rig, out])
    assert [r["numErrors"] for r in reports] == [0, 0, 0], [r["errors"] for r in reports]


def test_a_gltf_with_an_external_image_edits_into_another_folder(tmp_path, capsys):
    """MorphPrimitivesTest as .gltf + .bin + .jpg: ``psd example add -o`` into another folder writes OUT.gltf,
    OUT.bin and a copy of the image, leaves the input alone, and the texture loads from the copy. (The check
    before writing loads a probe in the output folder, where the image is not yet: it must not need it there.)"""
    doc, buffers = read_gltf(TEXTURED)
    folder = tmp_path / "in"
    folder.mkdir()
    image = doc["images"][0]
    (folder / "uv_texture.jpg").write_bytes(view_bytes(doc, buffers, image["bufferView"]))
    doc["images"][0] = {"name": image["name"], "uri": "uv_texture.jpg"}  # its old bufferView stays, unused
    doc["buffers"][0]["uri"] = "mpt.bin"
    (folder / "mpt.bin").write_bytes(buffers[0])
    rig = folder / "mpt.gltf"
    rig.write_text(json.dumps(doc))
    run(capsys, "axis", "add", rig, "smile", "--min", "0", "--max", "1")
    snapshot = {p.name: p.read_bytes() for p in folder.iterdir()}
    sculpt = sculpt_at(capsys, rig, tmp_path, "smile_full", ["smile=1"])
    out = tmp_path / "elsewhere" / "edited.gltf"
    out.parent.mkdir()
    run(capsys, "example", "add", rig, "smile_full", "--pose", "smile=1", "--sculpt", sculpt, "-o", out)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == snapshot
    assert sorted(p.name for p in out.parent.iterdir()) == ["edited.bin", "edited.gltf", "uv_texture.jpg"]
    assert (out.parent / "uv_texture.jpg").read_bytes() == snapshot["uv_texture.jpg"]
    moved, _ = read_gltf(out)
    assert moved["images"] == doc["images"]
    edited, original = load_rig(str(out)), load_rig(str(TEXTURED))
    assert len(edited.geometry.textures) == 1
    np.testing.assert_array_equal(edited.geometry.textures[0].image, original.geometry.textures[0].image)
    report = validate_many([out])[0]
    assert report["numErrors"] == 0, report["errors"]


@pytest.mark.parametrize("sample", [FIGURE, SIMPLE_SKIN_EMBEDDED, RIGGED_SIMPLE], ids=lambda p: p.name)
def test_an_edit_replaces_the_file_once_keeping_its_mode_and_links(tmp_path, capsys, sample):
    """A file with no side ``.bin`` is written once: its checked probe is renamed over it (with the file's mode,
    through a symbolic link beside it to the link's target); a ``.gltf`` with a side ``.bin`` writes both as
    before. Either way the edit lands, nothing but the outputs is left in the folder, and the edit reads back."""
    rig = copy_sample(sample, tmp_path)
    rig.chmod(0o640)
    link = tmp_path / f"link{rig.suffix}"
    link.symlink_to(rig.name)
    before = sorted(p.name for p in tmp_path.iterdir())
    run(capsys, "axis", "add", str(link), "bend", "--joint", JOINTS.get(rig.name, "node_2"), "--rotation-axis",
        "1,0,0", "--min", "-90", "--max", "90")
    assert link.is_symlink() and link.resolve() == rig.resolve()
    assert rig.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no probe, no temporary
    assert [a.name for a in load_rig(str(rig)).pose_space.axes] == ["bend"]


def test_an_edit_to_a_new_file_gets_a_new_files_mode(tmp_path, capsys):
    import os

    rig = copy_sample(FIGURE, tmp_path)
    out = tmp_path / "made" / "new.glb"
    run(capsys, "axis", "add", str(rig), "bend", "--joint", JOINTS[rig.name], "--rotation-axis", "1,0,0",
        "--min", "-90", "--max", "90", "-o", str(out))
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask
    assert sorted(p.name for p in out.parent.iterdir()) == ["new.glb"]


def test_a_document_saved_as_pieces_can_grow_again(tmp_path):
    """The streamed save lends buffer 0 to the writer as a view; once saved (or refused) the document can be edited
    again and its bytes are what ``to_bytes`` joins."""
    from viewer.io.gltf_document import GltfDocument

    rig = copy_sample(FIGURE, tmp_path)
    doc = GltfDocument(rig)
    from viewer.io.atomic import sibling_name

    blocked = tmp_path / "blocked.glb"
    (tmp_path / sibling_name(blocked, "check.glb")).mkdir()  # its probe's name is taken: refused after the pieces
    with pytest.raises(PsdError, match="nothing was written"):
        doc.save(blocked)
    assert not blocked.exists()
    doc.append_accessor(np.zeros((3, 3), np.float32), name="first")
    doc.save(tmp_path / "a.glb")
    doc.append_accessor(np.ones((3, 3), np.float32), name="second")
    doc.save(tmp_path / "b.glb")
    assert (tmp_path / "b.glb").read_bytes() == doc.to_bytes(tmp_path / "b.glb")[0]
    doc_b, _ = read_gltf(tmp_path / "b.glb")
    names = [a.get("name") for a in doc_b["accessors"]]
    assert "psd: first" in names and "psd: second" in names
    load_scene(str(tmp_path / "b.glb"))  # and it loads
