"""The live three.js runtime (``runtimes/three/psd.js``, ``PoseSpaceDeformer``) in node, against ``psd pose``.

three.js itself deforms: ``PoseSpaceDeformer.update()`` writes ``morphTargetInfluences``, then three.js's own
``Mesh.getVertexPosition`` (the morph targets) and ``SkinnedMesh.applyBoneTransform`` (the skinning) give each
vertex. At 20 random poses per rig the result must equal ``psd pose`` to 1e-5 of the bounding-box diagonal: half
the poses set through ``set(axis, value)`` (``--pose``), half by turning the joints directly as IK or physics would
(``--joint JOINT=RX,RY,RZ``), which ``update()`` must read back (the twist about the axis, docs/rig-format.md).
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from three.harness import (
    DEFORM,
    add_helper,
    authored_figure,
    diagonal,
    largest_distance,
    node_binary,
    psd_pose,
    three_deform,
)

from viewer import paths
from viewer.io.gltf_document import GltfDocument
from viewer.io.rigs import load_rig

#: What "equal" means here (the issue's bound): both sides skin float32 vertices, three.js in float64 and psd in
#: float32, and the cardinal weights come from two float64 inversions of the same small system.
BOUND = 1e-5
POSES = 20


@pytest.fixture(scope="module")
def figure(tmp_path_factory):
    return authored_figure(tmp_path_factory.mktemp("figure"))


def random_frames(rig, count: int, seed: int) -> list[dict]:
    """``count`` poses: even frames set every axis (uniform in its range) through ``set``; odd frames turn each
    joint of a joint axis directly (random ``--joint`` angles, up to 40 degrees about each local axis, on top of the
    joint's twist axis turned to a random value of its range), the abstract axes set, and ``update()`` reads the
    joint axes back."""
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(count):
        values = {a.name: float(rng.uniform(a.min, a.max)) for a in rig.pose_space.axes}
        frame = {"set": dict(values), "psd": [], "joints": {}}
        if k % 2:
            for joint in sorted({a.joint for a in rig.pose_space.axes if a.joint is not None}):
                on_joint = [a for a in rig.pose_space.axes if a.joint == joint]
                for a in on_joint:
                    frame["set"].pop(a.name)
                turn = Rotation.from_euler("xyz", rng.uniform(-40, 40, 3), degrees=True)
                for a in on_joint:
                    if a.kind == "twist":
                        turn = turn * Rotation.from_rotvec(np.radians(values[a.name]) * np.asarray(a.rotation_axis))
                x, y, z = turn.as_euler("xyz", degrees=True)  # --joint's angles: X first, then Y, then Z (extrinsic)
                node = rig.scene.nodes[joint]
                frame["psd"] += ["--joint", f"{node.name}={x:.12g},{y:.12g},{z:.12g}"]
                rest = Rotation.from_quat(node.rotation)
                frame["joints"][str(joint)] = list((rest * Rotation.from_euler("xyz", [x, y, z], degrees=True))
                                                   .as_quat())
        for name, value in frame["set"].items():
            frame["psd"] += ["--pose", f"{name}={value:.12g}"]
        frames.append(frame)
    return frames


def check_rig(rig_path, folder, seed: int) -> float:
    rig = load_rig(str(rig_path))
    frames = random_frames(rig, POSES, seed)
    played, info = three_deform({"rig": rig_path, "meshes": list(rig.pose_space.meshes), "live": True,
                                 "frames": [{"set": f["set"], "joints": f["joints"]} for f in frames]}, folder)
    assert [a["name"] for a in info["axes"]] == rig.pose_space.axis_names
    worst = 0.0
    for k, frame in enumerate(frames):
        want = psd_pose(rig_path, folder / f"pose{k}", *frame["psd"])
        worst = max(worst, largest_distance(played[k], want) / diagonal(want))
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("name", ["arm", "face"])
def test_bundled_rigs_live_in_threejs_as_in_psd(name, tmp_path):
    error = check_rig(paths.bundled_rig(name), tmp_path, seed=1)
    assert error <= BOUND, f"{name}: three.js is {error:.3g} of the bbox from psd pose"


@pytest.mark.slow
def test_the_authored_knee_lives_in_threejs_as_in_psd(figure, tmp_path):
    error = check_rig(figure, tmp_path, seed=2)
    assert error <= BOUND, f"figure: three.js is {error:.3g} of the bbox from psd pose"


@pytest.mark.slow
def test_a_helper_joint_lives_in_threejs_as_in_psd(figure, tmp_path):
    """Version 2 with a helper joint (the foot turns and lifts at knee_100): update() gives it its interpolated
    offsets on top of its own transform, as psd pose does."""
    error = check_rig(add_helper(figure, tmp_path / "helper.glb"), tmp_path, seed=3)
    assert error <= BOUND, f"helper: three.js is {error:.3g} of the bbox from psd pose"


def test_the_weights_are_the_cardinal_weights(tmp_path):
    """At each example the runtime's weights are one-hot (the Lagrange form: 1 on its own example, 0 on the others),
    as for psd's solve; at a pose between them they match psd's to float64 precision."""
    arm = load_rig(str(paths.bundled_rig("arm")))
    frames = [{"set": dict(arm.example_pose(e.name))} for e in arm.pose_space.examples]
    frames.append({"set": {"elbow": 33.0, "twist": -71.0}})
    _, info = three_deform({"rig": paths.bundled_rig("arm"), "meshes": [arm.mesh_node], "live": True,
                            "frames": frames}, tmp_path)
    for e, weights in zip(arm.pose_space.examples, info["weights"]):
        assert weights == pytest.approx({n: float(n == e.name) for n in weights}, abs=1e-9)
    assert info["weights"][-1] == pytest.approx(arm.example_activations({"elbow": 33.0, "twist": -71.0}), abs=1e-12)


def run_script(tmp_path, rig, body: str) -> subprocess.CompletedProcess:
    """A node script that loads ``rig`` with GLTFLoader and runs ``body`` (``gltf`` and ``PoseSpaceDeformer`` in
    scope)."""
    node = node_binary()
    three = DEFORM.parent.parent.parent / "runtimes" / "three"
    script = tmp_path / "probe.mjs"
    script.write_text(f"""
import {{ readFileSync }} from 'node:fs';
import {{ GLTFLoader }} from '{three}/node_modules/three/examples/jsm/loaders/GLTFLoader.js';
import {{ PoseSpaceDeformer }} from '{three}/psd.js';
const bytes = readFileSync({json.dumps(str(rig))});
const gltf = await new Promise((ok, no) => new GLTFLoader().parse(bytes.buffer.slice(bytes.byteOffset,
  bytes.byteOffset + bytes.byteLength), '', ok, no));
{body}
""")
    return subprocess.run([node, str(script)], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("edit,expected", [
    (lambda psd: psd.update(version=3), "rig format version 3; this runtime reads versions 1 and 2 (/extras/psd/version)"),
    (lambda psd: psd["solver"].update(weighted=True), "weighted PSD"),
    (lambda psd: psd["solver"].update(sigma="auto"), 'sigma "auto" is chosen by psd'),
    (lambda psd: psd["examples"][0].update(target=9), "expected a morph target 0..3 (/extras/psd/examples/0/target)"),
    (lambda psd: psd["axes"][0].update(joint=99), "/extras/psd/axes/0/joint"),
])
def test_what_the_runtime_cannot_play_is_a_clear_exception(edit, expected, tmp_path):
    rig = tmp_path / "arm.glb"
    doc = GltfDocument(paths.bundled_rig("arm"))
    edit(doc.doc["extras"]["psd"])
    data, _ = doc.to_bytes(rig)  # written as is: psd itself refuses some of these files
    rig.write_bytes(data)
    result = run_script(tmp_path, rig, """
try { new PoseSpaceDeformer(gltf); console.log('accepted'); }
catch (e) { console.log(e.name + ': ' + e.message); }
""")
    assert result.returncode == 0, result.stderr
    assert "PoseSpaceError: " in result.stdout and expected in result.stdout, result.stdout


def test_a_plain_gltf_is_refused(tmp_path):
    plain = tmp_path / "figure.glb"
    shutil.copyfile(paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb", plain)
    result = run_script(tmp_path, plain, """
try { new PoseSpaceDeformer(gltf); } catch (e) { console.log(e.message); }
""")
    assert "no pose space (extras.psd)" in result.stdout, (result.stdout, result.stderr)


def test_axes_list_names_and_ranges(tmp_path):
    result = run_script(tmp_path, paths.bundled_rig("arm"), """
const psd = new PoseSpaceDeformer(gltf);
psd.set('elbow', 90);
console.log(JSON.stringify(psd.axes));
""")
    axes = json.loads(result.stdout)
    assert [(a["name"], a["min"], a["max"], a["kind"]) for a in axes] == [("elbow", 0, 150, "twist"),
                                                                          ("twist", -90, 90, "twist")]
    assert axes[0]["value"] == pytest.approx(90.0, abs=1e-9) and axes[1]["value"] == pytest.approx(0.0, abs=1e-9)
