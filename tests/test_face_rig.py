"""The bundled face rig: six emotion keys on the valence x arousal plane (tools/make_face.py).

Oracles: the ICT-FaceKit ARKit shapes the keys are built from (the repository copy under assets/samples), the node
scale of the source file, and plain shape interpolation (``mode="blend"``) of the rig's own morph targets.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from tool_modules import load_tool
from viewer.io.rigs import load_rig
from viewer.io.gltf import load_scene
from viewer.paths import bundled_rig

ROOT = Path(__file__).resolve().parent.parent
FACE = bundled_rig("face")
ICT = ROOT / "assets" / "samples" / "ICTFaceKit" / "ICTFaceModel_ARKit53.glb"


make_face = load_tool("make_face")

# World positions are ~0.2 m (cm data x node scale 0.01); float32 rounding of rest + RBF-blended deltas and of the
# scale is ~1e-8 m; 1e-6 m (1 µm) leaves room for the solve's float32 coefficients and is far below a visible change.
KEY_TOLERANCE_M = 1e-6
# Float32 sums of ARKit shapes (cm) recomputed in float64.
RECIPE_TOLERANCE_CM = 1e-5
# The solver is chosen to stay well-conditioned (measured 69.7 for the linear kernel with a constant tail).
MAX_CONDITION = 100.0
# Keys differ from each other by millimetres (RMS over all vertices, mostly static skull included: measured
# 2.1 mm for the closest pair); 1 mm catches two recipes collapsing into the same shape.
MIN_KEY_SEPARATION_M = 1e-3


@pytest.fixture(scope="module")
def rig():
    return load_rig(FACE)


def _world(rig, local_positions):
    m = rig.scene.nodes[rig.mesh_node]
    return (np.asarray(local_positions, np.float64) * m.scale).astype(np.float32)


def test_face_file_is_self_contained_and_well_formed(rig):
    data = FACE.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    assert all("uri" not in b for b in doc["buffers"])  # one embedded BIN chunk, nothing external
    assert "skins" not in doc
    scene = rig.scene
    assert not rig.warnings and not rig.is_skinned
    assert rig.vertex_count == 18069
    assert rig.geometry.target_names == make_face.EMOTIONS == ["anger", "disgust", "fear", "joy", "sadness",
                                                                  "surprise"]
    np.testing.assert_allclose(scene.nodes[rig.mesh_node].scale, [0.01, 0.01, 0.01])
    ps = rig.pose_space
    assert [(a.name, a.min, a.max, a.default, a.joint) for a in ps.axes] == [
        ("valence", -1.0, 1.0, 0.0, None), ("arousal", -1.0, 1.0, 0.0, None)]
    assert (rig.solver.kernel, rig.solver.polynomial) == (make_face.KERNEL, make_face.POLYNOMIAL) == ("linear", 0)


def test_neutral_at_origin(rig):
    rest = _world(rig, rig.geometry.positions)
    np.testing.assert_allclose(rig.deform({"valence": 0.0, "arousal": 0.0}, mode="psd"), rest, atol=KEY_TOLERANCE_M)
    np.testing.assert_allclose(rig.deform({}, mode="psd"), rest, atol=KEY_TOLERANCE_M)


@pytest.mark.parametrize("emotion", ["anger", "disgust", "fear", "joy", "sadness", "surprise"])
def test_every_key_is_reproduced_at_its_pose(rig, emotion):
    k = rig.geometry.target_names.index(emotion)
    v, a = make_face.CIRCUMPLEX[emotion]
    expected = _world(rig, rig.geometry.positions + rig.geometry.targets[k])
    psd = rig.deform({"valence": v, "arousal": a}, mode="psd")
    assert np.abs(psd - expected).max() < KEY_TOLERANCE_M
    one_hot = np.eye(len(make_face.EMOTIONS))[k]
    blend = rig.deform(mode="blend", weights=one_hot)  # shape interpolation with the key fully on
    assert np.abs(psd - blend).max() < KEY_TOLERANCE_M


def test_keys_are_distinct(rig):
    t = rig.geometry.targets.astype(np.float64) * 0.01
    for i in range(len(t)):
        for j in range(i + 1, len(t)):
            assert np.sqrt(np.mean(np.sum((t[i] - t[j]) ** 2, axis=1))) > MIN_KEY_SEPARATION_M


@pytest.mark.parametrize("pose", [{"valence": 0.2, "arousal": 0.1}, {"valence": -0.55, "arousal": 0.5},
                                  {"valence": 0.6, "arousal": 0.6}, {"valence": -0.3, "arousal": -0.4}])
def test_psd_between_keys_is_shape_interpolation_with_rbf_weights(rig, pose):
    """Away from the keys, PSD (no polynomial) is shape interpolation whose weights are the RBF cardinal functions."""
    act = rig.example_activations(pose)
    weights = [act[name] for name in rig.geometry.target_names]
    psd = rig.deform(pose, mode="psd")
    blend = rig.deform(mode="blend", weights=weights)
    assert np.abs(psd - blend).max() < KEY_TOLERANCE_M


def test_solver_is_well_conditioned(rig):
    d = rig.solved.diagnostics
    assert d.condition_number < MAX_CONDITION
    assert d.condition_number == pytest.approx(make_face.condition_number(), rel=1e-9)
    # anger and fear are the closest pair, as in Russell's circumplex
    centers = {n: c for n, c in zip(rig.solved.names, rig.solved.centers)}
    pairs = [(np.linalg.norm(centers[a] - centers[b]), {a, b}) for a in make_face.EMOTIONS for b in make_face.EMOTIONS
             if a < b]
    assert min(pairs, key=lambda p: p[0])[1] == {"anger", "fear"}


@pytest.mark.skipif(not ICT.exists(), reason=f"ICT source face not in the checkout ({ICT})")
def test_keys_follow_the_facs_recipes():
    src = load_scene(ICT)
    prim = src.meshes[0].primitives[0]
    names = src.meshes[0].target_names
    face = load_scene(FACE).meshes[0].primitives[0]
    np.testing.assert_array_equal(face.positions, prim.positions)
    np.testing.assert_array_equal(face.indices, prim.indices)
    for k, emotion in enumerate(make_face.EMOTIONS):
        expected = np.zeros_like(prim.positions, dtype=np.float64)
        for shape, w in make_face.arkit_weights(emotion).items():
            expected += w * prim.targets[names.index(shape)].position
        np.testing.assert_allclose(face.targets[k].position, expected, atol=RECIPE_TOLERANCE_CM)
    joy = make_face.arkit_weights("joy")
    assert {"cheekSquint_L", "cheekSquint_R", "mouthSmile_L", "mouthSmile_R"} <= set(joy)  # AU6 + AU12


# Halfway from the neutral to a key its cardinal weight must be at least this (a key that "snaps back to rest" between
# examples, the complaint riggers make of other tools, measured 0.05 for joy with a Gaussian of sigma 0.1; the linear kernel gives 0.30).
MIN_RAMP = 0.25
# The close anger/fear pair ramps together: halfway to anger their weights sum to at least this (measured 0.20;
# disgust and sadness nearby take the rest).
PAIR_MIN_RAMP = 0.15
# Cardinal weights anywhere on the pad stay in this range (no wild overshoot of the close anger/fear pair; measured
# [-0.15, 1.00]; a Gaussian of sigma 0.2 reaches -1.7).
WEIGHT_RANGE = (-0.5, 1.05)


def test_keys_ramp_from_the_neutral_and_do_not_overshoot(rig):
    for e in rig.pose_space.examples:
        if e.name in ("anger", "fear"):  # the close pair share the ramp: their sum is what ramps
            continue
        half = {k: v / 2 for k, v in e.pose.items()}
        assert rig.example_activations(half)[e.name] >= MIN_RAMP, e.name
    half = {k: v / 2 for k, v in rig.pose_space.examples[0].pose.items()}
    act = rig.example_activations(half)
    assert act["anger"] + act["fear"] >= PAIR_MIN_RAMP
    grid = np.linspace(-1, 1, 21)
    values = [v for a in grid for b in grid for v in rig.example_activations({"valence": a, "arousal": b}).values()]
    assert WEIGHT_RANGE[0] <= min(values) and max(values) <= WEIGHT_RANGE[1]
