"""The bundled face rig (tools/make_face.py): six emotion keys on the valence x arousal plane, eyeballs on two eye
joints with a gaze driver each, teeth, gums and tongue that follow the jaw.

Oracles: the ICT-FaceKit data the rig is built from (the repository copies under assets/samples/ICTFaceKit: the ARKit
face and its shapes, the parts file's eyeballs, teeth, gums and tongue with their jawOpen displacement), the node
transforms of the file, docs/rig-format.md's swing rule (rotation vector x b1 + y b2; b1 = X, b2 = Y for twist axis Z)
through scipy's Rotation, geometric sphere fits by scipy's least_squares, and plain shape interpolation
(``mode="blend"``) of the rig's own morph targets.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from tool_modules import load_tool
from viewer.io.gltf import load_scene
from viewer.io.rigs import load_rig
from viewer.paths import bundled_rig

ROOT = Path(__file__).resolve().parent.parent
FACE = bundled_rig("face")
ICT = ROOT / "assets" / "samples" / "ICTFaceKit" / "ICTFaceModel_ARKit53.glb"
PARTS = ROOT / "assets" / "samples" / "ICTFaceKit" / "ICTFaceModel_parts.glb"

make_face = load_tool("make_face")

SIDES = ("L", "R")
MESHES = ["face", "teeth", "gums_tongue", "eyeball_L", "eyeball_R"]
GAZE = [f"{stem}_{side}" for side in SIDES for stem in ("eyeLookIn", "eyeLookOut", "eyeLookUp", "eyeLookDown")]
CM = 0.01  # the face node's scale: the data are centimetres

# World positions are ~0.2 m (cm data x node scale 0.01); float32 rounding of rest + RBF-blended deltas and of the
# scale is ~1e-8 m; 1e-6 m (1 µm) leaves room for the solve's float32 coefficients and is far below a visible change.
KEY_TOLERANCE_M = 1e-6
# Float32 sums of ARKit shapes (cm) recomputed in float64.
RECIPE_TOLERANCE_CM = 1e-5
# The same float32 coordinates of the same OBJ vertex, in two files: equal (measured 0); the nearest other vertex of
# the face is 0.05 cm from an eyeball vertex.
SAME_VERTEX_CM = 1e-5
# The emotion solver is chosen to stay well-conditioned (measured 69.7 for the linear kernel with a constant tail).
MAX_CONDITION = 100.0
# Keys differ from each other by millimetres (RMS over all face vertices, mostly static skull included: measured
# 2.1 mm for the closest pair); 1 mm catches two recipes collapsing into the same shape.
MIN_KEY_SEPARATION_M = 1e-3
# The eye joint against a geometric least-squares sphere of the eyeball's white beyond the cornea: the generator's
# algebraic fit of the same vertices differs by 2 µm; 10 µm is 0.6 % of the eyeball's 1.54 cm radius.
EYE_CENTRE_TOLERANCE_M = 1e-5
CORNEA_DEG = 40.0  # the cornea bulges off the eyeball's sphere within this angle of the eye's axis (measured ~35)
# A turned eyeball is its rest vertices rotated about the joint: float32 positions of ~0.1 m, rotated in float32.
ROTATION_TOLERANCE_M = 1e-7
# The gaze examples sit where the ARKit shapes turn the upper lid: an unconstrained 3-D best rotation (scipy's
# align_vectors) of the lid margin about the eye's centre agrees with the example's angle to 0.35 degrees (measured).
LID_ANGLE_TOLERANCE_DEG = 0.5
LID_CONTACT_CM = 0.08  # the lid margin: face vertices this close to the eyeball's sphere (it rests on the eye)


@pytest.fixture(scope="module")
def rig():
    return load_rig(FACE)


@pytest.fixture(scope="module")
def doc():
    data = FACE.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


@pytest.fixture(scope="module")
def source():
    """The ARKit face: positions, normals, triangles, {name: shape} (cm)."""
    s = load_scene(ICT)
    p = s.meshes[0].primitives[0]
    return p.positions, p.normals, p.indices, {n: t.position for n, t in zip(s.meshes[0].target_names, p.targets)}


@pytest.fixture(scope="module")
def parts():
    """The parts file: {mesh name: (positions cm, jawOpen cm or None)}."""
    s = load_scene(PARTS)
    out = {}
    for m in s.meshes:
        p = m.primitives[0]
        out[m.name] = (p.positions, p.targets[m.target_names.index("jawOpen")].position if p.targets else None)
    return out


@pytest.fixture(scope="module")
def kept(source, parts):
    """The source rows the rig's face keeps: every vertex that is not one of the parts' eyeball vertices."""
    eyes = np.concatenate([parts[f"{k}_{s}"][0] for s in SIDES for k in ("sclera", "iris")])
    distance, _ = cKDTree(eyes).query(source[0])
    return distance > SAME_VERTEX_CM


def part(rig, name):
    """The vertex slice of mesh ``name`` in the rig's concatenated vertices."""
    node = next(n for n in rig.parts.nodes if rig.scene.nodes[n].name == name)
    return rig.parts.vertex_slices[rig.parts.nodes.index(node)]


def joint_translation(doc, side):
    """The eye joint's translation (cm, in the face node's frame), read from the file's JSON."""
    return np.array(next(n for n in doc["nodes"] if n["name"] == f"eye_{side}")["translation"], np.float64)


def world(doc, name, local):
    """World positions of mesh ``name``'s local positions, from the file's node transforms: the face and its children
    are scaled by the face node's 0.01, the eyeballs also translated by their joint (no rotations at rest)."""
    local = np.asarray(local, np.float64)
    if name.startswith("eyeball_"):
        local = local + joint_translation(doc, name[-1])
    scale = np.array(next(n for n in doc["nodes"] if n["name"] == "face")["scale"])
    return local * scale


def example(rig, name):
    return next(e for e in rig.pose_space.examples if e.name == name)


def targets_on(rig, name):
    """Blend weights with the example's morph targets (on every mesh it moves) fully on."""
    w = np.zeros(rig.geometry.target_count)
    w[list(example(rig, name).targets)] = 1.0
    return w


# ------------------------------------------------------------------------------------------------ the file
def test_face_file_is_self_contained_and_well_formed(rig, doc):
    assert all("uri" not in b for b in doc["buffers"])  # one embedded BIN chunk, nothing external
    assert "skins" not in doc
    assert not rig.warnings
    psd = doc["extras"]["psd"]
    assert psd["version"] == 2
    assert [m["name"] for m in psd["meshes"]] == MESHES
    assert [doc["nodes"][m["node"]]["name"] for m in psd["meshes"]] == MESHES
    face = next(n for n in rig.scene.nodes if n.name == "face")
    np.testing.assert_allclose(face.scale, [0.01, 0.01, 0.01])
    ps = rig.pose_space
    assert [d.name for d in ps.drivers] == ["emotion", "gaze_L", "gaze_R"]
    emotion = ps.drivers[0]
    assert [(a.name, a.min, a.max, a.default, a.joint) for a in emotion.axes] == [
        ("valence", -1.0, 1.0, 0.0, None), ("arousal", -1.0, 1.0, 0.0, None)]
    assert [e.name for e in emotion.examples] == make_face.EMOTIONS == ["anger", "disgust", "fear", "joy", "sadness",
                                                                         "surprise"]
    for d, side in zip(ps.drivers[1:], SIDES):
        eye = next(i for i, n in enumerate(rig.scene.nodes) if n.name == f"eye_{side}")
        assert [(a.name, a.joint, a.swing, tuple(a.twist_axis)) for a in d.axes] == [
            (f"gaze_{side}.x", eye, "x", (0.0, 0.0, 1.0)), (f"gaze_{side}.y", eye, "y", (0.0, 0.0, 1.0))]
        assert [e.name for e in d.examples] == [g for g in GAZE if g.endswith(side)]
        eyeball = next(i for i, n in enumerate(rig.scene.nodes) if n.name == f"eyeball_{side}")
        assert rig.scene.nodes[eyeball].parent == eye
    for d in ps.drivers:
        assert (d.solver.kernel, d.solver.polynomial) == ("linear", 0)
    names = [rig.scene.meshes[m].name for m in range(len(rig.scene.meshes))]
    assert rig.scene.meshes[names.index("face")].target_names == make_face.EMOTIONS + GAZE
    jaw = ["fear", "surprise"]  # the recipes with AU26
    assert rig.scene.meshes[names.index("teeth")].target_names == jaw
    assert rig.scene.meshes[names.index("gums_tongue")].target_names == jaw


def test_the_face_is_the_source_face_without_its_eyeballs(rig, source, kept):
    positions, normals, tris, _ = source
    g = rig.geometry
    face = part(rig, "face")
    np.testing.assert_array_equal(g.positions[face], positions[kept])
    np.testing.assert_array_equal(g.normals[face], normals[kept])
    assert (~kept).sum() == 3440  # two eyeballs of 1570 OBJ vertices, 1720 each in the source (split at UV seams)
    remap = np.cumsum(kept) - 1
    whole = kept[tris].all(axis=1)
    assert not (kept[tris].any(axis=1) & ~whole).any()  # the eyeballs share no triangle with the face
    np.testing.assert_array_equal(g.indices[:len(tris[whole])], remap[tris[whole]])  # the face's triangles come first


def test_materials_colour_each_part(rig):
    """Base colours through materials: skin, the white of the eye, iris, pupil, teeth, gums; plausibly ordered."""
    g = rig.geometry
    colors = {}
    for m in rig.scene.meshes:
        for p in m.primitives:
            colors.setdefault(m.name, []).append(tuple(p.base_color[:3]))
    sclera, iris, pupil = colors["eyeball_L"]
    assert colors["eyeball_R"] == [sclera, iris, pupil]
    assert min(sclera) > 0.8 and max(pupil) < 0.1  # white and black
    assert iris[0] > iris[1] > iris[2] and 0.1 < np.mean(iris) < 0.5  # a brown iris between them
    teeth, gums = colors["teeth"][0], colors["gums_tongue"][0]
    assert min(teeth) > 0.75 and gums[0] > 1.5 * gums[1]  # off-white teeth, red gums
    assert len({colors["face"][0], sclera, iris, pupil, teeth, gums}) == 6
    eyeball = part(rig, "eyeball_L")
    assert len(np.unique(g.base_color[eyeball], axis=0)) == 3  # the loader reads each primitive's material


# Triangles wound against their vertices' normals: the source's own (measured 0.07 % of the teeth and the gums, 0.01 %
# of the face: slivers); an inside-out part would be near 100 %.
MAX_AGAINST_NORMALS = 0.005


def test_nothing_is_inside_out(rig):
    """Every part is wound counter-clockwise seen from outside (glTF's front faces) and its normals agree: the
    face, teeth and gums enclose a positive volume, every eyeball triangle faces away from the eye's centre."""
    for mesh in rig.scene.meshes:
        for p in mesh.primitives:
            q = p.positions.astype(np.float64)
            a, b, c = (q[p.indices[:, k]] for k in range(3))
            winding = np.cross(b - a, c - a)
            against = np.einsum("ij,ij->i", winding, p.normals[p.indices].sum(axis=1)) <= 0
            assert against.mean() < MAX_AGAINST_NORMALS, mesh.name
            if mesh.name.startswith("eyeball_"):  # vertices relative to the eye's centre
                assert (np.einsum("ij,ij->i", winding, (a + b + c) / 3) > 0).all(), mesh.name
            else:
                assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0, mesh.name


# ------------------------------------------------------------------------------------------------ emotions
def test_neutral_at_origin(rig, doc, parts):
    g = rig.geometry
    for name in MESHES:
        s = part(rig, name)
        expected = world(doc, name, g.positions[s]).astype(np.float32)
        np.testing.assert_allclose(rig.deform({"valence": 0.0, "arousal": 0.0}, mode="psd")[s], expected,
                                   atol=KEY_TOLERANCE_M)
        np.testing.assert_allclose(rig.deform({}, mode="psd")[s], expected, atol=KEY_TOLERANCE_M)
    for name in ("teeth", "gums_tongue"):  # the parts file's vertices, as they are
        np.testing.assert_array_equal(g.positions[part(rig, name)], parts[name][0])


@pytest.mark.parametrize("emotion", ["anger", "disgust", "fear", "joy", "sadness", "surprise"])
def test_every_key_is_reproduced_at_its_pose(rig, doc, emotion):
    g = rig.geometry
    face = part(rig, "face")
    k = g.target_names.index(f"face/{emotion}")
    v, a = make_face.CIRCUMPLEX[emotion]
    psd = rig.deform({"valence": v, "arousal": a}, mode="psd")
    expected = world(doc, "face", g.positions[face] + g.targets[k][face])
    assert np.abs(psd[face] - expected).max() < KEY_TOLERANCE_M
    blend = rig.deform(mode="blend", weights=targets_on(rig, emotion))  # shape interpolation, the key fully on
    assert np.abs(psd - blend).max() < KEY_TOLERANCE_M


def test_keys_are_distinct(rig):
    g = rig.geometry
    face = part(rig, "face")
    t = np.stack([g.targets[g.target_names.index(f"face/{e}")][face] for e in make_face.EMOTIONS]) * CM
    for i in range(len(t)):
        for j in range(i + 1, len(t)):
            assert np.sqrt(np.mean(np.sum((t[i] - t[j]) ** 2, axis=1))) > MIN_KEY_SEPARATION_M


@pytest.mark.parametrize("pose", [{"valence": 0.2, "arousal": 0.1}, {"valence": -0.55, "arousal": 0.5},
                                  {"valence": 0.6, "arousal": 0.6}, {"valence": -0.3, "arousal": -0.4}])
def test_psd_between_keys_is_shape_interpolation_with_rbf_weights(rig, pose):
    """Away from the keys, PSD (no polynomial) is shape interpolation whose weights are the RBF cardinal functions:
    each example's weight on every morph target it owns, on the face and on the teeth and gums alike."""
    act = rig.example_activations(pose)
    weights = sum(act[e] * targets_on(rig, e) for e in act)
    psd = rig.deform(pose, mode="psd")
    blend = rig.deform(mode="blend", weights=weights)
    assert np.abs(psd - blend).max() < KEY_TOLERANCE_M


def test_solver_is_well_conditioned(rig):
    solved = rig.solved
    emotion = solved.drivers[solved.driver_names.index("emotion")]
    assert emotion.diagnostics.condition_number < MAX_CONDITION
    assert emotion.diagnostics.condition_number == pytest.approx(make_face.condition_number(), rel=1e-9)
    # anger and fear are the closest pair, as in Russell's circumplex
    centers = {n: c for n, c in zip(emotion.names, emotion.centers)}
    pairs = [(np.linalg.norm(centers[a] - centers[b]), {a, b}) for a in make_face.EMOTIONS for b in make_face.EMOTIONS
             if a < b]
    assert min(pairs, key=lambda p: p[0])[1] == {"anger", "fear"}


def test_keys_follow_the_facs_recipes(rig, source, kept):
    _, _, _, shapes = source
    g = rig.geometry
    face = part(rig, "face")
    for emotion in make_face.EMOTIONS:
        expected = np.zeros((kept.sum(), 3))
        for shape, w in make_face.arkit_weights(emotion).items():
            expected += w * shapes[shape][kept].astype(np.float64)
        np.testing.assert_allclose(g.targets[g.target_names.index(f"face/{emotion}")][face], expected,
                                   atol=RECIPE_TOLERANCE_CM)
    joy = make_face.arkit_weights("joy")
    assert {"cheekSquint_L", "cheekSquint_R", "mouthSmile_L", "mouthSmile_R"} <= set(joy)  # AU6 + AU12


@pytest.mark.parametrize("emotion, jaw", [("surprise", 0.5), ("fear", 0.3), ("joy", 0.0), ("anger", 0.0)])
def test_teeth_gums_and_tongue_follow_jaw_open(rig, doc, parts, emotion, jaw):
    """At a key, the teeth, gums and tongue are the parts file's rest plus the key's AU26 weight times the jawOpen
    displacement of ICT-FaceKit's jawOpen.obj: the same weight the key gives the face's jawOpen shape."""
    assert make_face.RECIPES[emotion].get("AU26 jaw drop", 0.0) == jaw
    assert make_face.arkit_weights(emotion).get("jawOpen", 0.0) == jaw
    posed = rig.deform(rig.example_pose(emotion), mode="psd")
    for name in ("teeth", "gums_tongue"):
        rest, jaw_open = parts[name]
        expected = world(doc, name, rest.astype(np.float64) + jaw * jaw_open.astype(np.float64))
        assert np.abs(posed[part(rig, name)] - expected).max() < KEY_TOLERANCE_M
    teeth = posed[part(rig, "teeth")]
    moved = np.linalg.norm(teeth - world(doc, "teeth", parts["teeth"][0]), axis=1)
    lower = np.linalg.norm(parts["teeth"][1], axis=1) > 0  # the source moves the lower teeth only
    assert lower.sum() == 2204  # ICT-FaceKit README: teeth #16..#31, vertices [19247, 21450]
    assert moved[~lower].max() < KEY_TOLERANCE_M
    if jaw:
        assert moved[lower].min() > 0.1 * jaw * CM  # every lower tooth drops (the incisors by ~4 cm x jaw)


# Halfway from the neutral to a key its cardinal weight must be at least this (a key that "snaps back to rest" between
# examples, the complaint riggers make of other tools, measured 0.05 for joy with a Gaussian of sigma 0.1; the linear
# kernel gives 0.30).
MIN_RAMP = 0.25
# The close anger/fear pair ramps together: halfway to anger their weights sum to at least this (measured 0.20;
# disgust and sadness nearby take the rest).
PAIR_MIN_RAMP = 0.15
# Cardinal weights anywhere on the pad stay in this range (no wild overshoot of the close anger/fear pair; measured
# [-0.15, 1.00]; a Gaussian of sigma 0.2 reaches -1.7).
WEIGHT_RANGE = (-0.5, 1.05)


def test_keys_ramp_from_the_neutral_and_do_not_overshoot(rig):
    emotion = rig.pose_space.drivers[0]
    for e in emotion.examples:
        if e.name in ("anger", "fear"):  # the close pair share the ramp: their sum is what ramps
            continue
        half = {k: v / 2 for k, v in e.pose.items()}
        assert rig.example_activations(half)[e.name] >= MIN_RAMP, e.name
    half = {k: v / 2 for k, v in example(rig, "anger").pose.items()}
    act = rig.example_activations(half)
    assert act["anger"] + act["fear"] >= PAIR_MIN_RAMP
    grid = np.linspace(-1, 1, 21)
    values = [act[e] for a in grid for b in grid
              for act in [rig.example_activations({"valence": a, "arousal": b})] for e in make_face.EMOTIONS]
    assert WEIGHT_RANGE[0] <= min(values) and max(values) <= WEIGHT_RANGE[1]


# ------------------------------------------------------------------------------------------------ eyes and gaze
def eye_sphere(points: np.ndarray, inner: np.ndarray) -> tuple[np.ndarray, float]:
    """Geometric least-squares sphere (scipy) of the outer eye shell's vertices beyond the cornea: more than
    CORNEA_DEG from the eye's axis, the line from the centre through the inner eyeball's centroid (iterated)."""
    p = np.asarray(points, np.float64)
    centre, radius = p.mean(axis=0), 1.0
    for _ in range(10):
        axis = inner.mean(axis=0) - centre
        d = p - centre
        off = np.degrees(np.arccos(d @ axis / np.linalg.norm(d, axis=1) / np.linalg.norm(axis))) >= CORNEA_DEG
        fit = least_squares(lambda x: np.linalg.norm(p[off] - x[:3], axis=1) - x[3], np.r_[centre, radius])
        centre, radius = fit.x[:3], fit.x[3]
    return centre, float(radius)


@pytest.mark.parametrize("side", SIDES)
def test_eyeballs_are_the_source_eyeballs_centred_on_their_joints(rig, doc, parts, side):
    sclera, iris = parts[f"sclera_{side}"][0], parts[f"iris_{side}"][0]
    centre, _ = eye_sphere(sclera, iris.astype(np.float64))
    joint = world(doc, "face", joint_translation(doc, side)[None])[0]  # the joint's world position
    assert np.linalg.norm(joint - centre * CM) < EYE_CENTRE_TOLERANCE_M
    # every vertex of the rig's eyeball, in the world at rest, is a vertex of the source's sclera or iris there
    rest = rig.deform({}, mode="psd")[part(rig, f"eyeball_{side}")]
    distance, _ = cKDTree(np.concatenate([sclera, iris]).astype(np.float64) * CM).query(rest)
    assert distance.max() < ROTATION_TOLERANCE_M
    assert len(rest) < len(sclera) + len(iris)  # trimmed: the cornea and the inner layer are gone


GAZE_POSES = [{"x": -7.0, "y": 0.0}, {"x": 11.9, "y": 0.0}, {"x": 0.0, "y": 25.0}, {"x": -15.0, "y": -20.0},
              {"x": 30.0, "y": 30.0}]


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("gaze", GAZE_POSES, ids=lambda g: f"x{g['x']:g}_y{g['y']:g}")
def test_gaze_turns_the_eyeball_about_its_joint(rig, doc, side, gaze):
    """docs/rig-format.md: the swing of twist axis t = +Z has b1 = X (the first of X, Y, Z least aligned with t) and
    b2 = t x b1 = Y; the joint's local rotation is the rotation vector x b1 + y b2 (degrees), the eyeball its child."""
    g = rig.geometry
    eyeball = part(rig, f"eyeball_{side}")
    other = part(rig, f"eyeball_{'R' if side == 'L' else 'L'}")
    posed = rig.deform({f"gaze_{side}.x": gaze["x"], f"gaze_{side}.y": gaze["y"]}, mode="psd")
    turn = Rotation.from_rotvec(np.radians([gaze["x"], gaze["y"], 0.0]))
    expected = world(doc, "face", turn.apply(g.positions[eyeball].astype(np.float64)) + joint_translation(doc, side))
    assert np.abs(posed[eyeball] - expected).max() < ROTATION_TOLERANCE_M
    np.testing.assert_array_equal(posed[other], rig.deform({}, mode="psd")[other])
    # which way: +x looks down, +y towards +X (the eye's axis, through the iris, follows)
    iris = rig.scene.meshes[rig.scene.nodes[rig.parts.nodes[MESHES.index(f"eyeball_{side}")]].mesh].primitives[1]
    before = iris.positions.astype(np.float64).mean(axis=0)
    after = turn.apply(before)
    assert np.sign(after[1] - before[1]) == -np.sign(gaze["x"]) or gaze["x"] == 0
    assert np.sign(after[0] - before[0]) == np.sign(gaze["y"]) or gaze["y"] == 0


@pytest.mark.parametrize("name", GAZE)
def test_each_gaze_example_reproduces_its_arkit_shape_on_the_lids(rig, doc, source, kept, name):
    """At its pose, each gaze example's corrective is that eye's ARKit eyeLook shape of the source, on the face, and
    nothing else moves but the eyeball it turns."""
    _, _, _, shapes = source
    g = rig.geometry
    face = part(rig, "face")
    pose = rig.example_pose(name)
    posed = rig.deform(pose, mode="psd")
    expected = world(doc, "face", g.positions[face].astype(np.float64) + shapes[name][kept].astype(np.float64))
    assert np.abs(posed[face] - expected).max() < KEY_TOLERANCE_M
    rest = rig.deform({}, mode="psd")
    for other in ("teeth", "gums_tongue", f"eyeball_{'R' if name.endswith('L') else 'L'}"):
        np.testing.assert_array_equal(posed[part(rig, other)], rest[part(rig, other)])
    assert np.abs(posed[part(rig, f"eyeball_{name[-1]}")] - rest[part(rig, f"eyeball_{name[-1]}")]).max() > 1e-4


@pytest.mark.parametrize("name", GAZE)
def test_gaze_examples_sit_where_the_shapes_turn_the_upper_lid(rig, doc, source, kept, parts, name):
    """The example's angle is how far the ARKit shape turns the upper lid's margin (the face vertices resting on the
    eyeball above its centre) about the eye's centre: scipy's best 3-D rotation of the margin agrees."""
    positions, _, _, shapes = source
    side = name[-1]
    centre, radius = eye_sphere(parts[f"sclera_{side}"][0], parts[f"iris_{side}"][0].astype(np.float64))
    d = positions[kept].astype(np.float64) - centre
    lid = (np.abs(np.linalg.norm(d, axis=1) - radius) < LID_CONTACT_CM) & (d[:, 1] > 0) & (d[:, 2] > 0)
    assert lid.sum() > 30
    turn, _ = Rotation.align_vectors(d[lid] + shapes[name][kept][lid], d[lid])
    rotvec = np.degrees(turn.as_rotvec())
    (axis, angle), = rig.pose_space.drivers[1 + SIDES.index(side)].examples[GAZE.index(name) % 4].pose.items()
    assert axis == f"gaze_{side}.{'y' if 'In' in name or 'Out' in name else 'x'}"
    assert abs(rotvec["xy".index(axis[-1])] - angle) < LID_ANGLE_TOLERANCE_DEG
    # and the direction its name says: in is toward the nose (x = 0), out away from it, up is -x, down +x
    toward_nose = -np.sign(centre[0])
    expected = {"In": toward_nose, "Out": -toward_nose, "Up": -1.0, "Down": 1.0}
    assert np.sign(angle) == next(v for k, v in expected.items() if f"Look{k}" in name)


def test_a_gaze_axis_moves_nothing_of_the_emotion_driver_and_vice_versa(rig):
    """Each driver's corrective is a function of its own axes (docs/rig-format.md), exactly: bit for bit."""
    emotion = rig.example_pose("surprise")
    emotion = {k: v for k, v in emotion.items() if k in ("valence", "arousal")}
    gaze = {"gaze_L.x": -12.0, "gaze_L.y": 17.0, "gaze_R.x": 8.0, "gaze_R.y": -4.0}
    both = {**emotion, **gaze}
    a_both, a_emotion, a_gaze = (rig.example_activations(p) for p in (both, emotion, gaze))
    for e in make_face.EMOTIONS:
        assert a_both[e] == a_emotion[e]
    for e in GAZE:
        assert a_both[e] == a_gaze[e]
    p_both, p_emotion, p_gaze = (rig.deform(p, mode="psd") for p in (both, emotion, gaze))
    for name in ("teeth", "gums_tongue"):  # only the emotion driver moves them
        np.testing.assert_array_equal(p_both[part(rig, name)], p_emotion[part(rig, name)])
    for side in SIDES:  # only the gaze drivers turn the eyeballs
        np.testing.assert_array_equal(p_both[part(rig, f"eyeball_{side}")], p_gaze[part(rig, f"eyeball_{side}")])
    g = rig.geometry
    face = part(rig, "face")
    gaze_moves = np.zeros(face.stop - face.start, bool)
    for name in GAZE:
        gaze_moves |= (g.targets[g.target_names.index(f"face/{name}")][face] != 0).any(axis=1)
    assert 0 < gaze_moves.sum() < len(gaze_moves)  # the eyeLook shapes leave a third of the face exactly still
    np.testing.assert_array_equal(p_both[face][~gaze_moves], p_emotion[face][~gaze_moves])


# The gaze drivers' cardinal weights over their sliders (measured [-0.22, 1.00]: the linear kernel ramps and levels off
# beyond the examples instead of extrapolating the lids).
GAZE_WEIGHT_RANGE = (-0.3, 1.05)


@pytest.mark.parametrize("side", SIDES)
def test_gaze_weights_stay_tame_over_the_sliders(rig, side):
    d = rig.pose_space.drivers[1 + SIDES.index(side)]
    ax, ay = d.axes
    values = [v for x in np.linspace(ax.min, ax.max, 11) for y in np.linspace(ay.min, ay.max, 13)
              for k, v in rig.example_activations({ax.name: x, ay.name: y}).items() if k.endswith(side)]
    assert GAZE_WEIGHT_RANGE[0] <= min(values) and max(values) <= GAZE_WEIGHT_RANGE[1]
    for e in d.examples:  # halfway to an example its weight has ramped up
        (axis, angle), = e.pose.items()
        assert rig.example_activations({axis: angle / 2})[e.name] >= MIN_RAMP, e.name


def test_the_committed_face_is_what_the_generator_writes(tmp_path):
    """A stale asset fails: tools/make_face.py, run from the repository's own sources, writes the committed bytes."""
    out = tmp_path / "face.glb"
    make_face.build(path=out, verbose=False)
    assert out.read_bytes() == FACE.read_bytes(), "assets/rigs/face.glb is stale: run python tools/make_face.py"
