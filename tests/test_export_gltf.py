"""``psd export RIG -o OUT.glb|OUT.gltf``: the baked glTF, checked with its real clients.

three.js itself (in node: ``AnimationMixer`` playing the exported clip, its own morph application and
``SkinnedMesh.applyBoneTransform``) must show ``psd pose --animation CLIP --time T`` to within the tolerance at every
key and at 100 random times of each clip; the Khronos glTF-Validator must report no error (and nothing the source
file did not already have); ``psd info`` must show the same pose space as before the export.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gltf_validator import issue_set, validate_many
from three.harness import (
    BEND_CLIP,
    FOOT,
    add_bend_clip,
    add_helper,
    authored_figure,
    diagonal,
    largest_distance,
    psd,
    psd_pose,
    three_deform,
)

from viewer import paths
from viewer.commands.main import main
from viewer.io.gltf_document import GltfDocument
from viewer.io.rigs import load_rig

#: three.js evaluates the skinning in float64 from float32 attributes and keys; the psd side is float32 too: a few
#: float32 steps of the mesh's size apart where the bake itself is exact (at the keys).
FLOAT32_SLACK = 4e-6
TOLERANCE = 1e-4  # the default, as a fraction of the rest mesh's bounding-box diagonal


class Exports:
    """Each rig exported once, when a test first asks: ``exports[key]`` is (source, exported file)."""

    def __init__(self, folder: Path):
        self.folder, self.done = folder, {}

    def __getitem__(self, key: str) -> tuple[Path, Path]:
        if key not in self.done:
            if key.startswith("figure") or key == "helper":
                if "figure_rig" not in self.done:
                    self.done["figure_rig"] = add_bend_clip(authored_figure(self.folder / "figure"),
                                                            self.folder / "figure_bend.glb")
                source = self.done["figure_rig"]
                if key == "helper":
                    source = add_helper(source, self.folder / "figure_helper.glb")
            else:
                source = paths.bundled_rig(key)
            options = ("--animation", BEND_CLIP) if key == "figure_gltf" else ()
            target = self.folder / (f"{key}.gltf" if key.endswith("gltf") else f"{key}_baked.glb")
            psd("export", source, "-o", target, *options)
            self.done[key] = (Path(source), target)
        return self.done[key]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return Exports(tmp_path_factory.mktemp("export_gltf"))


#: The exports the quick tests look at, and the face (a 24k-vertex rig of three drivers: seconds to bake) for the
#: slow lane.
KEYS = ["arm", "figure", "figure_gltf", "helper", pytest.param("face", marks=pytest.mark.slow)]


def rest_diagonal(rig_path) -> float:
    return diagonal(load_rig(str(rig_path)).deform(mode="ssd" if load_rig(str(rig_path)).is_skinned else None))


@pytest.mark.parametrize("key", KEYS)
def test_the_validator_reports_no_error_and_nothing_new(exported, key):
    source, target = exported[key]
    before, report = validate_many([source, target])
    assert report["numErrors"] == 0, (target.name, report["errors"][:5])
    new = {code for code, _, _ in issue_set(report, "warnings")} - {code for code, _, _ in issue_set(before, "warnings")}
    assert not new, (target.name, new)


@pytest.mark.parametrize("key", KEYS)
def test_the_pose_space_is_kept(exported, key, capsys):
    """extras.psd byte for byte, and psd info's pose-space section line for line."""
    for source, target in [exported[key]]:
        assert GltfDocument(target).doc["extras"]["psd"] == GltfDocument(source).doc["extras"]["psd"]
        sections = []
        for f in (source, target):
            capsys.readouterr()
            assert main(["info", str(f)]) == 0
            text = capsys.readouterr().out
            sections.append(text[text.index("pose space"):text.index("warnings")])
        assert sections[0] == sections[1]
        assert "pose space: none" not in sections[1]


def baked_clip_errors(source, target, clip: str, folder: Path, *, times=None, count: int = 100, seed: int = 0):
    """three.js playing ``clip`` of ``target`` against psd pose at every key and ``count`` random times; returns
    (largest error / rest diagonal, keys). The truth is ``psd pose SOURCE --animation CLIP --time T`` (the same as
    of the exported file: psd plays a baked helper channel's original), and for the
    generated sweep ``psd pose SOURCE --pose ...`` at the sweep's axis values (an abstract axis has no channel a
    glTF animation could carry: psd shows it at its slider's value, the sweep's players at the baked weights)."""
    from viewer.core.bake import SWEEP_NAME, sweep

    rig = load_rig(str(target))
    original = load_rig(str(source))
    index = next(i for i, a in enumerate(rig.scene.animations) if a.name == clip)
    anim = rig.scene.animations[index]
    keys = np.unique(np.concatenate([c.times for c in anim.channels if c.path == "weights"]))
    if times is None:
        rng = np.random.default_rng(seed)
        times = np.concatenate([keys, rng.uniform(keys[0], keys[-1], count)])
    played, _ = three_deform({"rig": target, "meshes": list(rig.pose_space.meshes), "clip": clip,
                              "times": times.tolist()}, folder)
    worst = 0.0
    for k, t in enumerate(times):
        if clip == SWEEP_NAME:
            truth = original.deform(pose=sweep(original.pose_space).pose(float(t)))
        else:  # what psd pose --animation CLIP --time T writes
            truth = original.deform(animation=[a.name for a in original.scene.animations].index(clip), time=float(t))
        worst = max(worst, largest_distance(played[k], truth))
    return worst / rest_diagonal(source), keys


@pytest.mark.slow
@pytest.mark.parametrize("key,clip", [("arm", "psd_sweep"), ("face", "psd_sweep"), ("figure", BEND_CLIP),
                                      ("figure", "animation_0"), ("helper", BEND_CLIP), ("helper", "animation_0"),
                                      ("robot", "Walking")])
def test_threejs_plays_the_baked_clip_as_psd_does(exported, key, clip, tmp_path):
    source, target = exported[key]
    error, keys = baked_clip_errors(source, target, clip, tmp_path)
    assert error <= TOLERANCE + FLOAT32_SLACK, f"{key} {clip}: three.js is {error:.3g} of the bbox from psd pose"
    if clip == "animation_0":  # RiggedFigure's own clip holds one pose: its two keys are enough
        assert len(keys) == 2


@pytest.mark.slow
def test_threejs_at_the_keys_is_psd_to_float_precision(exported, tmp_path):
    source, target = exported["figure"]
    rig = load_rig(str(target))
    anim = next(a for a in rig.scene.animations if a.name == BEND_CLIP)
    keys = np.unique(np.concatenate([c.times for c in anim.channels if c.path == "weights"]))
    error, _ = baked_clip_errors(source, target, BEND_CLIP, tmp_path, times=keys)
    assert error <= FLOAT32_SLACK
    # and psd pose itself, through the command line, at one key (the bulk above runs what it runs: Rig.deform)
    index = [a.name for a in rig.scene.animations].index(BEND_CLIP)
    cli = psd_pose(target, tmp_path / "cli", "--animation", BEND_CLIP, "--time", f"{keys[3]:.9g}")
    assert largest_distance(cli, rig.deform(animation=index, time=float(f"{keys[3]:.9g}"))) == 0.0


def test_the_sweep_is_the_pose_it_names(exported, tmp_path):
    """The sweep baked into the arm turns the joints as --pose does: psd pose of the exported clip at a time equals
    psd pose of the source rig at the sweep's axis values there (read back from the exported rotation channels)."""
    from viewer.core.bake import sweep

    source, target = exported["arm"]
    s = sweep(load_rig(str(source)).pose_space)
    for t in (0.37, 1.5, 2.81):
        pose = [f"{name}={value:.12g}" for name, value in s.pose(t).items()]
        want = psd_pose(source, tmp_path / "a", *sum((["--pose", p] for p in pose), []))
        got = psd_pose(target, tmp_path / "b", "--animation", "psd_sweep", "--time", str(t))
        assert largest_distance(got, want) <= 1e-6 * diagonal(want)


@pytest.mark.slow
def test_a_smaller_tolerance_inserts_more_keys_and_holds(exported, tmp_path):
    source, _ = exported["figure"]
    figure = source
    counts = {}
    for tolerance in (1e-3, 1e-5):
        target = tmp_path / f"tol_{tolerance:g}.glb"
        psd("export", figure, "-o", target, "--animation", BEND_CLIP, "--tolerance", str(tolerance))
        error, keys = baked_clip_errors(source, target, BEND_CLIP, tmp_path / f"t{tolerance:g}", count=60)
        counts[tolerance] = len(keys)
        assert error <= tolerance + FLOAT32_SLACK
    assert counts[1e-5] > counts[1e-3] >= 5  # the clip's own five knee keys (and the hip's three) are always kept


def test_the_gltf_form_is_written_too(exported):
    _, target = exported["figure_gltf"]
    doc = json.loads(target.read_text())
    assert doc["buffers"][0]["uri"].startswith("data:")
    anim = next(a for a in doc["animations"] if a.get("name") == BEND_CLIP)
    baked = [c for c in anim["channels"] if c.get("extras", {}).get("psd_baked")]
    assert [c["target"]["path"] for c in baked] == ["weights"]
    others = next(a for a in doc["animations"] if a.get("name") != BEND_CLIP)
    assert not any(c.get("extras", {}).get("psd_baked") for c in others["channels"])  # only the clip asked for


def test_helper_joints_bake_as_joint_channels(exported):
    """The helper joint's rotation and translation at the keys (the clip's own, with its offsets) replace any
    channel of the clip that drove it; its other channels, and the other clips' joints, are the file's."""
    _, target = exported["helper"]
    names = [a.name for a in load_rig(str(target)).scene.animations]  # RiggedFigure's own clip has no name
    for clip in (BEND_CLIP, "animation_0"):
        anim = GltfDocument(target).doc["animations"][names.index(clip)]
        on_foot = sorted((c["target"]["path"], bool(c.get("extras", {}).get("psd_baked")))
                         for c in anim["channels"] if c["target"].get("node") == FOOT)
        own = {"animation_0": [("scale", False)], BEND_CLIP: []}[clip]  # RiggedFigure's clip keys every joint's TRS
        assert on_foot == sorted([("rotation", True), ("translation", True)] + own)


def test_psd_plays_an_exported_file_with_helper_joints_as_it_plays_the_rig(exported):
    """psd applies helper offsets itself, so on an exported file it plays the joint's own channel the baked
    channel's mark names (or the joint at rest), not the baked one: ``psd pose --animation`` of the export equals
    that of the source (the offsets counted once), at the keys and between them."""
    source, target = exported["helper"]
    a, b = load_rig(str(source)), load_rig(str(target))
    diag = rest_diagonal(source)
    names = [x.name for x in a.scene.animations]
    for clip in (BEND_CLIP, "animation_0"):
        index = names.index(clip)
        end = float(a.scene.animations[index].duration)
        for t in np.linspace(0.0, end, 7):
            got = b.deform(animation=[x.name for x in b.scene.animations].index(clip), time=float(t))
            want = a.deform(animation=index, time=float(t))
            assert largest_distance(got, want) <= 1e-6 * diag, (clip, t)


def baked_channels(path) -> dict:
    """(animation, node, path) → the values of every channel an export wrote."""
    doc = GltfDocument(path)
    out = {}
    for a, anim in enumerate(doc.doc.get("animations", [])):
        for c in anim["channels"]:
            if c.get("extras", {}).get("psd_baked"):
                sampler = anim["samplers"][c["sampler"]]
                out[(a, c["target"]["node"], c["target"]["path"])] = (doc.read_floats(sampler["input"]),
                                                                      doc.read_floats(sampler["output"]))
    return out


@pytest.mark.parametrize("key", ["figure", "helper"])
def test_exporting_again_changes_nothing(exported, key, tmp_path):
    """An exported file exported again has the same channels, key for key: its baked weights are replaced by the
    same (sampled at the float32 key times it stored: a few float32 steps apart), and its baked helper joints are
    undone first (psd offsets a helper on top of its own channel: baked twice, the offset would count twice)."""
    _, target = exported[key]
    again = tmp_path / "again.glb"
    psd("export", target, "-o", again)
    first, second = baked_channels(target), baked_channels(again)
    assert first.keys() == second.keys() and first
    for k in first:
        assert np.array_equal(first[k][0], second[k][0]), k
        assert np.allclose(first[k][1], second[k][1], rtol=0, atol=FLOAT32_SLACK), k


@pytest.mark.parametrize("rig,shape", [("arm", "twist_pos90"), pytest.param("face", "joy", marks=pytest.mark.slow)])
def test_the_files_own_blend_shapes_stay_animated(rig, shape, tmp_path):
    """A blend shape no example uses keeps the weights the file's own animation gives it, merged into the one
    weights channel with the correctives (three.js plays both)."""
    rig_file = tmp_path / f"{rig}.glb"
    doc = GltfDocument(paths.bundled_rig(rig))
    psd_json = doc.doc["extras"]["psd"]
    for examples in ([psd_json["examples"]] if "examples" in psd_json
                     else [d["examples"] for d in psd_json["drivers"]]):  # version 1, or version 2's drivers
        for e in [e for e in examples if e["name"] == shape]:
            joy = e["target"] if "target" in e else e["targets"][0]["target"]  # a target of the first mesh
            examples.remove(e)  # its morph target stays: a blend shape of the file's own now
    doc.save(rig_file)
    loaded = load_rig(str(rig_file))
    node = loaded.pose_space.meshes[0]
    doc = GltfDocument(rig_file)
    times = np.array([0.0, 1.0, 2.0], np.float32)
    weights = np.zeros((3, len(loaded.scene.meshes[loaded.scene.nodes[node].mesh].primitives[0].targets)), np.float32)
    weights[:, joy] = [0.0, 1.0, 0.25]
    source = doc.append_accessor(times.reshape(-1, 1), target=None, name="smile times")
    output = doc.append_accessor(weights.reshape(-1, 1), target=None, name="smile weights")
    still = np.tile(np.asarray(doc.doc["nodes"][node].get("translation", [0, 0, 0]), np.float32), (3, 1))
    axis_keys = doc.append_accessor(still, target=None, name="still")  # a channel that moves nothing
    doc.doc["animations"] = [{"name": "smile", "samplers": [
        {"input": source, "output": output, "interpolation": "LINEAR"},
        {"input": source, "output": axis_keys, "interpolation": "LINEAR"}],
        "channels": [{"sampler": 0, "target": {"node": node, "path": "weights"}},
                     {"sampler": 1, "target": {"node": node, "path": "translation"}}]}]
    doc.save(rig_file)
    target = tmp_path / f"{rig}_baked.glb"
    psd("export", rig_file, "-o", target)
    error, _ = baked_clip_errors(rig_file, target, "smile", tmp_path / "three", count=30)
    assert error <= TOLERANCE + FLOAT32_SLACK
    _, info = three_deform({"rig": target, "meshes": [node], "clip": "smile", "times": [1.0]}, tmp_path / "w")
    assert info["weights"][0][0][joy] == pytest.approx(1.0)
    assert validate_many([target])[0]["numErrors"] == 0


@pytest.mark.parametrize("argv,expected", [
    (["arm", "--animation", "Walk"], "the file has no animations; --animation sweep"),
    ([str(paths.assets_dir() / "samples" / "RobotExpressive" / "RobotExpressive.glb")], "no pose space (extras.psd)"),
    (["arm", "--tolerance", "0"], "--tolerance 0"),
])
def test_refusals_are_one_line(argv, expected, tmp_path, capsys):
    code = main(["export", *argv, "-o", str(tmp_path / "out.glb")])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out.glb").exists()


def test_weighted_psd_is_refused_naming_the_field(tmp_path, capsys):
    arm = tmp_path / "arm.glb"
    doc = GltfDocument(paths.bundled_rig("arm"))
    doc.doc["extras"]["psd"]["solver"]["weighted"] = True
    doc.save(arm)
    code = main(["export", str(arm), "-o", str(tmp_path / "out.glb")])
    err = capsys.readouterr().err
    assert code == 2 and "weighted PSD" in err and "/extras/psd/solver/weighted" in err, err


def test_none_exports_the_rig_at_rest(tmp_path):
    target = tmp_path / "arm_rest.glb"
    psd("export", "arm", "-o", target, "--animation", "none")
    assert not GltfDocument(target).doc.get("animations")
    assert validate_many([target])[0]["numErrors"] == 0


def test_the_sweep_is_added_to_a_file_with_animations(exported, tmp_path):
    """--animation sweep bakes the generated clip beside the file's own, which stay as they were."""
    source, _ = exported["figure"]
    target = tmp_path / "swept.glb"
    psd("export", source, "-o", target, "--animation", "sweep")
    before, after = GltfDocument(source).doc["animations"], GltfDocument(target).doc["animations"]
    assert after[:len(before)] == before and [a.get("name") for a in after[len(before):]] == ["psd_sweep"]
    sweep_channels = {(c["target"]["node"], c["target"]["path"]) for c in after[-1]["channels"]}
    knee = load_rig(str(source)).pose_space.axes[0].joint
    assert sweep_channels == {(knee, "rotation"), (load_rig(str(source)).mesh_node, "weights")}
