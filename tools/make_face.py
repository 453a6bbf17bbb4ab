"""Generate the bundled face rig, ``assets/rigs/face.glb``, from the ICT-FaceKit face and its parts.

Usage (from the repository root)::

    python tools/make_face.py                         # writes assets/rigs/face.glb
    python tools/make_face.py --source X.glb          # another copy of the ARKit face
    python tools/make_face.py --extract-parts FOLDER  # (once) rewrite the parts file from ICT-FaceKit's FaceXModel/

Inputs, both under ``assets/samples/ICTFaceKit/`` (MIT, ICT-FaceKit):

- ``ICTFaceModel_ARKit53.glb``: the face (head, mouth socket, eye sockets and the eyeballs) with the 53 ARKit shapes;
- ``ICTFaceModel_parts.glb``: the gums and tongue, the teeth and the two eyeballs (sclera and iris meshes) of
  ICT-FaceKit's ``generic_neutral_mesh.obj`` (the vertex ranges of its README, polygons triangulated), with the
  ``jawOpen.obj`` displacement of the gums-and-tongue and teeth meshes as a morph target. ``--extract-parts`` writes
  it from the FaceXModel folder.

The rig: the face mesh (the ARKit face without its eyeballs, which become nodes of their own), node scale 0.01 (the
data are centimetres), no skin. Three drivers:

- ``emotion``: valence x arousal (abstract axes), six keys, one per basic emotion, each a weighted sum of ARKit shapes
  chosen by the FACS action units of Ekman & Friesen's prototypes (EMFACS). The keys that drop the jaw (AU26: fear,
  surprise) also move the teeth and the gums and tongue by the same jawOpen weight: one morph target on each of the
  three meshes.
- ``gaze_L`` / ``gaze_R``: a swing of each eye joint (placed at the eyeball's fitted centre; the eyeball meshes are
  its children), with the ARKit ``eyeLookIn/Out/Up/Down`` shapes of that eye as the eyelid correctives, at the gaze
  angles by which those shapes turn the upper lid.

The written file is self-contained (it does not reference its sources). See docs/bundled-rigs.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from viewer.core.geometry import column_extent, vertex_normals  # noqa: E402
from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder  # noqa: E402

SAMPLES = ROOT / "assets" / "samples" / "ICTFaceKit"
SOURCE = SAMPLES / "ICTFaceModel_ARKit53.glb"
PARTS = SAMPLES / "ICTFaceModel_parts.glb"
OUTPUT = ROOT / "assets" / "rigs" / "face.glb"
COPYRIGHT = "ICT-FaceKit, Copyright (c) 2020 USC Institute for Creative Technologies, MIT License"

# ------------------------------------------------------------------------------------------------ emotions
# FACS action unit -> ARKit blendshapes (both sides where the AU is bilateral).
AU_TO_ARKIT = {
    "AU1 inner brow raiser": ["browInnerUp_L", "browInnerUp_R"],
    "AU2 outer brow raiser": ["browOuterUp_L", "browOuterUp_R"],
    "AU4 brow lowerer": ["browDown_L", "browDown_R"],
    "AU5 upper lid raiser": ["eyeWide_L", "eyeWide_R"],
    "AU6 cheek raiser": ["cheekSquint_L", "cheekSquint_R"],
    "AU7 lid tightener": ["eyeSquint_L", "eyeSquint_R"],
    "AU9 nose wrinkler": ["noseSneer_L", "noseSneer_R"],
    "AU10 upper lip raiser": ["mouthUpperUp_L", "mouthUpperUp_R"],
    "AU12 lip corner puller": ["mouthSmile_L", "mouthSmile_R"],
    "AU15 lip corner depressor": ["mouthFrown_L", "mouthFrown_R"],
    "AU16 lower lip depressor": ["mouthLowerDown_L", "mouthLowerDown_R"],
    "AU17 chin raiser": ["mouthShrugLower"],
    "AU20 lip stretcher": ["mouthStretch_L", "mouthStretch_R"],
    "AU23 lip tightener": ["mouthPress_L", "mouthPress_R"],
    "AU26 jaw drop": ["jawOpen"],
}
JAW_AU = "AU26 jaw drop"  # the AU whose shape (jawOpen) also moves the teeth, gums and tongue

# Each emotion: the action units of its prototype with an intensity in [0, 1] (the ARKit weight of its shapes).
# Prototypes after Ekman & Friesen (EMFACS; Ekman, Friesen & Hager 2002): joy 6+12, sadness 1+4+15(+17),
# surprise 1+2+5+26, fear 1+2+4+5+7+20+26, anger 4+5+7+10+17+23 (two EMFACS anger variants together),
# disgust 9+10+15+16. Intensities were set by eye on renders of the ICT face.
RECIPES = {
    "anger": {"AU4 brow lowerer": 1.0, "AU5 upper lid raiser": 0.35, "AU7 lid tightener": 0.6,
              "AU23 lip tightener": 0.8, "AU10 upper lip raiser": 0.3, "AU17 chin raiser": 0.3},
    "disgust": {"AU9 nose wrinkler": 0.9, "AU10 upper lip raiser": 0.6, "AU15 lip corner depressor": 0.5,
                "AU16 lower lip depressor": 0.3, "AU4 brow lowerer": 0.3},
    "fear": {"AU1 inner brow raiser": 0.9, "AU2 outer brow raiser": 0.5, "AU4 brow lowerer": 0.4,
             "AU5 upper lid raiser": 0.8, "AU7 lid tightener": 0.2, "AU20 lip stretcher": 0.7, "AU26 jaw drop": 0.3},
    "joy": {"AU6 cheek raiser": 0.8, "AU12 lip corner puller": 1.0, "AU7 lid tightener": 0.2},
    "sadness": {"AU1 inner brow raiser": 0.9, "AU4 brow lowerer": 0.4, "AU15 lip corner depressor": 0.8,
                "AU17 chin raiser": 0.4},
    "surprise": {"AU1 inner brow raiser": 0.8, "AU2 outer brow raiser": 0.9, "AU5 upper lid raiser": 0.7,
                 "AU26 jaw drop": 0.5},
}

# (valence, arousal) of each emotion: the pleasure and arousal columns of Russell & Mehrabian's (1977) PAD ratings,
# as tabulated in the affective-computing literature (e.g. Gebhard 2005, ALMA). They place the six emotions in the
# same circular order as Russell's (1980) circumplex: joy and surprise upper right, anger, fear and disgust upper
# left (anger and fear nearly coincide, at 99.8 and 116.8 degrees in Russell 1980), sadness lower left.
CIRCUMPLEX = {
    "anger": (-0.51, 0.59),
    "disgust": (-0.60, 0.35),
    "fear": (-0.64, 0.60),
    "joy": (0.81, 0.51),
    "sadness": (-0.63, -0.27),
    "surprise": (0.40, 0.67),
}
EMOTIONS = list(RECIPES)

AXES = [
    {"name": "valence", "min": -1.0, "max": 1.0, "default": 0.0, "label": "valence (sad - happy)"},
    {"name": "arousal", "min": -1.0, "max": 1.0, "default": 0.0, "label": "arousal (relaxed - excited)"},
]
# The solver. The closest keys, anger and fear, are 0.065 apart in u (u = value / 2) while the others are 0.3-0.7
# apart, so no single Gaussian width suits them: at sigma 0.1 (condition 11) keys far from the neutral fade back to
# neutral between them (halfway from neutral to joy, joy's weight is 0.05: the "weights snap back to rest"
# complaint riggers make of other tools), and at sigma >= 0.2 the anger/fear pair overshoots (+1.2 / -1.2 halfway
# to anger). A linear kernel with a constant tail (polynomial 0) is exact at the keys, ramps from the neutral (joy
# 0.30 halfway), keeps every cardinal weight on [-1, 1]^2 within [-0.15, 1.0] and the augmented 8x8 system's
# condition number at 70 (docs/bundled-rigs.md has the comparison). SIGMA is what the viewer starts from when a
# user picks the Gaussian.
KERNEL = "linear"
POLYNOMIAL = 0
SIGMA = 0.1

# ------------------------------------------------------------------------------------------------ the parts
# ICT-FaceKit README, "Face Model Topology" and "Eyeball Details": [first, last + 1) of each part's vertices and
# polygons in generic_neutral_mesh.obj (the README writes inclusive ranges).
OBJ_VERTEX_COUNT = 26719
OBJ_PARTS = {  # name: (vertex range, polygon range, morph targets taken from the expression OBJs)
    "gums_tongue": ((14062, 17039), (14034, 17006), ["jawOpen"]),
    "teeth": ((17039, 21451), (17006, 21496), ["jawOpen"]),
    "sclera_L": ((21451, 22221), (21496, 22296), []),
    "iris_L": ((22221, 23021), (22296, 23094), []),
    "sclera_R": ((23021, 23791), (23094, 23894), []),
    "iris_R": ((23791, 24591), (23894, 24692), []),
}
SIDES = ("L", "R")

# ------------------------------------------------------------------------------------------------ the eyes
# ICT's eye is two shells, in the style of Unreal's digital humans: the "sclera" mesh is the outer, transparent one
# (a sphere with the cornea bulging in front of it), the "iris" mesh the inner eyeball (a globe with the iris as a
# dish at the front and a conical pupil in it). Drawn opaque, the outer shell's cornea would hide the iris, so:
# - the centre is the least-squares sphere of the outer shell's vertices more than CORNEA_FIT_DEG from the eye's axis
#   (the cornea is not on that sphere: the shell reaches 1.76 cm in front, 1.54 elsewhere; fitting the whole shell
#   puts the centre 0.9 mm too far forward), iterated to a fixed point with the axis;
# - the eye's axis runs from that centre through the centroid of the inner eyeball's vertices (the dish pulls it
#   forward): 9.3 degrees outward of straight ahead, as the optical axis of a real eye diverges from the line of sight;
# - the outer shell keeps its triangles beyond CORNEA_CUT_DEG from the axis (the white of the eye); the inner
#   eyeball is itself two layers joined at the pupil, an opening of the outer layer into the inner one. Its triangles
#   in front of the centre and closer than PUPIL_RADIUS_CM to the axis are that join: without them the mesh is two
#   pieces. The outer one's triangles within LIMBUS_DEG of the axis are the iris, the rest of it white (it shows in
#   the ring between the shell's cut and the iris); a flat polygon closes its hole (the pupil, :func:`pupil_disc`); the
#   inner piece, hidden now, goes.
CORNEA_FIT_DEG = 40.0
CORNEA_CUT_DEG = 32.0
LIMBUS_DEG = 26.0
PUPIL_RADIUS_CM = 0.25  # 0.36 of the iris dish's 0.69 cm (a pupil in room light); at 0.2 the layers stay joined
SPHERE_FIT_ITERATIONS = 20

# The gaze. Each eye joint has one swing (docs/rig-format.md): twist axis +Z, the head's forward direction and the
# line of sight at rest (the joints have no rest rotation). Its components are x = s . X (degrees about the head's X
# axis: positive looks down) and y = s . Y (about Y: positive looks toward +X, the face's left; out for the left eye,
# in for the right one).
TWIST_AXIS = [0.0, 0.0, 1.0]
# The sliders, degrees: x from 20 up to 30 down, y 30 either way. Beyond 20 degrees up the iris goes under the upper
# lid (the eyeLookUp shapes raise it by 7 only); looking down and sideways the lids' shapes still fit at the ends.
GAZE_RANGE_DEG = {"x": (-20.0, 30.0), "y": (-30.0, 30.0)}
# Each eyeLook shape is an example at the angle by which it turns the upper lid's margin about the eye's centre (the
# lid rests on the eyeball and, in people, follows the eye: lid-eye coordination). The margin is the face vertices
# within LID_CONTACT_CM of the eyeball's sphere, above its centre and in front of it; the angle is the least-squares
# rotation about the head's X axis (up/down) or Y axis (in/out) through the centre of those vertices' displacement,
# rounded to GAZE_ROUNDING_DEG.
LID_CONTACT_CM = 0.08
GAZE_ROUNDING_DEG = 0.1
GAZE_SHAPES = {  # ARKit shape stem: (swing component, the sign of the angle for the left eye)
    "eyeLookIn": ("y", -1.0), "eyeLookOut": ("y", 1.0), "eyeLookUp": ("x", -1.0), "eyeLookDown": ("x", 1.0),
}
# The gaze drivers' solver: the emotion driver's, for the same reason (ramps from the neutral, exact at the
# examples, no overshoot: cardinal weights within [-0.22, 1.0] over the sliders, condition number 41); beyond its
# example an eyeLook shape stays near weight 1 (0.93 at 20 degrees up, 0.97 at 30 down, 0.78 at 30 sideways) while the
# eye turns on, so the lids go no further than the ARKit shape does.
GAZE_KERNEL = "linear"
GAZE_POLYNOMIAL = 0

# ------------------------------------------------------------------------------------------------ materials
# Base colours (sRGB-encoded, as the viewer reads baseColorFactor), set by eye on renders.
COLORS = {
    "sclera": (0.92, 0.90, 0.86),
    "iris": (0.36, 0.22, 0.12),
    "pupil": (0.03, 0.03, 0.03),
    "teeth": (0.93, 0.90, 0.82),
    "gums_tongue": (0.66, 0.28, 0.30),
}
ROUGHNESS = {"skin": 0.6, "sclera": 0.3, "iris": 0.4, "pupil": 0.2, "teeth": 0.35, "gums_tongue": 0.45}
# A face vertex is one of the ARKit face's eyeball vertices when it lies this close to a vertex of the parts'
# eyeballs (both are float32 copies of the same OBJ coordinates: measured 0; the nearest other face vertex is 0.05 cm
# from an eyeball).
SAME_VERTEX_CM = 1e-4


def arkit_weights(emotion: str) -> dict[str, float]:
    """ARKit blendshape weights of an emotion's key shape (an AU's intensity goes to each of its shapes)."""
    out: dict[str, float] = {}
    for au, w in RECIPES[emotion].items():
        for shape in AU_TO_ARKIT[au]:
            out[shape] = out.get(shape, 0.0) + w
    return out


def jaw_weight(emotion: str) -> float:
    """The jawOpen weight of an emotion's key (0 when its recipe does not drop the jaw)."""
    return float(RECIPES[emotion].get(JAW_AU, 0.0))


def key_shapes(targets: np.ndarray, names: list[str]) -> np.ndarray:
    """Key shapes as linear combinations of the ARKit targets.

    Parameters
    ----------
    targets : (53, V, 3) float32 ARKit POSITION deltas
    names : the 53 target names

    Returns
    -------
    (6, V, 3) float32 in :data:`EMOTIONS` order
    """
    index = {n: i for i, n in enumerate(names)}
    out = np.zeros((len(EMOTIONS),) + targets.shape[1:], np.float64)
    for k, emotion in enumerate(EMOTIONS):
        for shape, w in arkit_weights(emotion).items():
            out[k] += w * targets[index[shape]].astype(np.float64)
    return out.astype(np.float32)


def gaze_names(side: str) -> list[str]:
    """The ARKit shapes (and example names) of one eye's gaze, in :data:`GAZE_SHAPES` order."""
    return [f"{stem}_{side}" for stem in GAZE_SHAPES]


def gaze_axis_names(side: str) -> tuple[str, str]:
    """The names of one eye's two swing components: ``("gaze_L.x", "gaze_L.y")``."""
    return f"gaze_{side}.x", f"gaze_{side}.y"


def condition_number(kernel: str = KERNEL, sigma: float = SIGMA, polynomial: int = POLYNOMIAL) -> float:
    """2-norm condition number of the (augmented) system of the six keys plus the neutral (the implicit default)."""
    from viewer.core.rbf import system_matrix

    u = np.array([(0.0, 0.0)] + [CIRCUMPLEX[e] for e in EMOTIONS]) / 2.0
    return float(np.linalg.cond(system_matrix(u, kernel=kernel, sigma=sigma, smoothing=0.0, polynomial=polynomial)))


# ------------------------------------------------------------------------------------------------ reading
def load_source(path: Path):
    """The ICT face: positions, normals, triangles, targets, target names, node scale, base colour."""
    from viewer.io.gltf import load_scene

    scene = load_scene(path)
    node = scene.nodes[scene.mesh_nodes()[0]]
    mesh = scene.meshes[node.mesh]
    if len(mesh.primitives) != 1:
        raise SystemExit(f"{path}: expected one primitive, found {len(mesh.primitives)}")
    p = mesh.primitives[0]
    targets = np.stack([t.position for t in p.targets])
    return p.positions, p.normals, p.indices, targets, list(mesh.target_names), node.scale, p.base_color


def load_parts(path: Path = PARTS) -> dict[str, dict]:
    """The parts file: ``{name: {"positions": (V, 3) float32 cm, "indices": (T, 3) int64, "jawOpen": (V, 3) float32
    or absent}}`` for every part of :data:`OBJ_PARTS`."""
    from viewer.io.gltf import load_scene

    if not Path(path).is_file():
        raise SystemExit(f"{path}: the ICT-FaceKit parts file is missing (it ships in assets/samples/ICTFaceKit; "
                         f"python tools/make_face.py --extract-parts FOLDER rewrites it from ICT-FaceKit's FaceXModel)")
    scene = load_scene(path)
    meshes = {m.name: m for m in scene.meshes}
    out = {}
    for name, (_, _, target_names) in OBJ_PARTS.items():
        if name not in meshes:
            raise SystemExit(f"{path}: no mesh named {name!r} (found {', '.join(meshes) or 'none'})")
        mesh = meshes[name]
        p = mesh.primitives[0]
        part = {"positions": p.positions, "indices": p.indices.astype(np.int64)}
        for t in target_names:
            part[t] = p.targets[mesh.target_names.index(t)].position
        out[name] = part
    return out


# ------------------------------------------------------------------------------------------------ geometry
def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through ``points`` (the algebraic fit ``|p|² = 2 c·p + (r² − |c|²)``).

    Parameters
    ----------
    points : (N, 3) float

    Returns
    -------
    centre : (3,) float64
    radius : float
    """
    p = np.asarray(points, np.float64)
    a = np.c_[2.0 * p, np.ones(len(p))]
    x = np.linalg.lstsq(a, np.einsum("ij,ij->i", p, p), rcond=None)[0]
    centre = x[:3]
    return centre, float(np.sqrt(x[3] + centre @ centre))


def eye_frame(sclera: np.ndarray, iris: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """The eyeball's centre, radius and axis (see :data:`CORNEA_FIT_DEG`).

    Parameters
    ----------
    sclera : (N, 3) float, the outer shell's vertices
    iris : (M, 3) float, the inner eyeball's vertices

    Returns
    -------
    centre : (3,) float64
    radius : float
    axis : (3,) float64 unit, from the centre through the inner eyeball's centroid
    """
    centre, radius = fit_sphere(sclera)
    for _ in range(SPHERE_FIT_ITERATIONS):
        axis = iris.mean(axis=0) - centre
        axis /= np.linalg.norm(axis)
        off_cornea = angle_from(sclera, centre, axis) >= CORNEA_FIT_DEG
        centre, radius = fit_sphere(sclera[off_cornea])
    axis = iris.mean(axis=0) - centre
    return centre, radius, axis / np.linalg.norm(axis)


def angle_from(points: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Degrees between ``axis`` and each ``point − centre``: ``(N,) float64``."""
    d = np.asarray(points, np.float64) - centre
    return np.degrees(np.arccos(np.clip(d @ axis / np.linalg.norm(d, axis=1), -1.0, 1.0)))


def distance_from_axis(points: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distance of each point from the line ``centre + t axis``: ``(N,) float64``."""
    d = np.asarray(points, np.float64) - centre
    return np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)


def submesh(positions: np.ndarray, normals: np.ndarray, indices: np.ndarray, keep: np.ndarray):
    """The triangles ``keep`` selects and only the vertices they use: ``(positions, normals, indices)``."""
    tri = indices[keep]
    used = np.unique(tri)
    remap = np.full(len(positions), -1, np.int64)
    remap[used] = np.arange(len(used))
    return positions[used], normals[used], remap[tri]


def eyeball(sclera: dict, iris: dict) -> dict:
    """One eye: its centre (cm, face frame), radius, axis, and its primitives with positions relative to the centre.

    Returns
    -------
    dict with ``centre`` (3,) float64, ``radius``, ``axis`` (3,), ``primitives``: a list of
    ``(material, positions (V, 3) float32, normals (V, 3) float32, indices (T, 3))`` for sclera, iris and pupil
    """
    s_pos = np.asarray(sclera["positions"], np.float64)
    i_pos = np.asarray(iris["positions"], np.float64)
    centre, radius, axis = eye_frame(s_pos, i_pos)
    s_nrm = vertex_normals(s_pos, sclera["indices"])  # on the closed shells, before anything is cut away
    i_nrm = vertex_normals(i_pos, iris["indices"])
    s_tri, i_tri = sclera["indices"], iris["indices"]
    white = submesh(s_pos, s_nrm, s_tri, angle_from(s_pos[s_tri].mean(axis=1), centre, axis) >= CORNEA_CUT_DEG)
    centroids = i_pos[i_tri].mean(axis=1)
    pupil = ((centroids - centre) @ axis > 0) & (distance_from_axis(centroids, centre, axis) < PUPIL_RADIUS_CM)
    label = triangle_components(i_tri, ~pupil)
    layers = [k for k in np.unique(label) if k >= 0]
    if len(layers) != 2:
        raise SystemExit(f"the iris mesh without its pupil is {len(layers)} pieces: expected two layers (the ICT eye)")
    depth = [np.linalg.norm(centroids[label == k] - centre, axis=1).mean() for k in layers]
    outer = label == layers[int(np.argmax(depth))]  # the inner layer goes: the capped outer layer hides it
    dish = outer & (angle_from(centroids, centre, axis) < LIMBUS_DEG)
    globe = submesh(i_pos, i_nrm, i_tri, outer & ~dish)
    pieces = {
        "sclera": (np.concatenate([white[0], globe[0]]), np.concatenate([white[1], globe[1]]),
                   np.concatenate([white[2], globe[2] + len(white[0])])),
        "iris": submesh(i_pos, i_nrm, i_tri, dish),
        "pupil": pupil_disc(i_pos, i_tri[outer], axis),
    }
    primitives = [(name, (p - centre).astype(np.float32), n.astype(np.float32), t) for name, (p, n, t) in
                  pieces.items()]
    return {"centre": centre, "radius": radius, "axis": axis, "primitives": primitives}


def pupil_disc(positions: np.ndarray, indices: np.ndarray, axis: np.ndarray):
    """The pupil: the hole the pupil's triangles leave in the outer layer (its one boundary loop) closed by a flat
    polygon, ear-clipped in the plane across ``axis`` (the loop is jagged, so a fan from its centre would fold), facing
    out, every normal ``axis``. Flat and facing the viewer, it stays dark where the tube it replaces caught the
    viewer's rim light. Returns ``(positions, normals, indices)``: the loop's vertices and the polygon's triangles."""
    tri = np.asarray(indices, np.int64)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    _, inverse, counts = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True, return_counts=True)
    rim = edges[counts[inverse.ravel()] == 1]
    following = dict(zip(rim[:, 0].tolist(), rim[:, 1].tolist()))
    loop = [int(rim[0, 0])]
    while following.get(loop[-1]) is not None and following[loop[-1]] != loop[0] and len(loop) <= len(rim):
        loop.append(following[loop[-1]])
    if len(following) != len(rim) or len(loop) != len(rim):
        raise SystemExit(f"the outer layer without its pupil has {len(rim)} boundary edges, not one loop: expected "
                         "one hole (the ICT eye)")
    axis = np.asarray(axis, np.float64)
    u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    flat = np.c_[positions[loop] @ u, positions[loop] @ v]
    x, y = flat[:, 0], flat[:, 1]
    if (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() < 0:  # counter-clockwise about the axis: facing out
        loop, flat = loop[::-1], flat[::-1]
    points = np.asarray(positions[loop], np.float64)
    return points, np.tile(axis, (len(points), 1)), np.asarray(ear_clip(flat), np.int64)


def ear_clip(polygon: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles of a simple counter-clockwise polygon ``(N, 2)`` by ear clipping, each counter-clockwise."""
    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    left = list(range(len(polygon)))
    out = []
    while len(left) > 3:
        for k in range(len(left)):
            a, b, c = left[k - 1], left[k], left[(k + 1) % len(left)]
            pa, pb, pc = polygon[a], polygon[b], polygon[c]
            if cross(pa, pb, pc) <= 0:
                continue  # a reflex (or flat) corner is no ear
            if any(cross(pa, pb, polygon[q]) >= 0 and cross(pb, pc, polygon[q]) >= 0 and cross(pc, pa, polygon[q]) >= 0
                   for q in left if q not in (a, b, c)):
                continue  # another corner inside: no ear
            out.append((a, b, c))
            del left[k]
            break
        else:
            raise SystemExit("the pupil's rim is not a simple polygon across the eye's axis")
    out.append(tuple(left))
    return out


def triangle_components(indices: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``(T,) int``: the connected piece (sharing vertices) of each kept triangle, −1 for the others."""
    import scipy.sparse
    from scipy.sparse.csgraph import connected_components

    tri = np.asarray(indices, np.int64)[keep]
    n = int(indices.max()) + 1
    graph = scipy.sparse.coo_matrix((np.ones(2 * len(tri)), (np.r_[tri[:, 0], tri[:, 1]], np.r_[tri[:, 1], tri[:, 2]])),
                                    shape=(n, n))
    _, vertex_label = connected_components(graph, directed=False)
    out = np.full(len(indices), -1, np.int64)
    out[keep] = vertex_label[tri[:, 0]]
    return out


def eyeball_vertices(positions: np.ndarray, parts: dict) -> np.ndarray:
    """``(V,) bool``: the face vertices that are eyeball vertices of the parts (see :data:`SAME_VERTEX_CM`)."""
    from scipy.spatial import cKDTree

    eyes = np.concatenate([parts[f"{kind}_{side}"]["positions"] for side in SIDES for kind in ("sclera", "iris")])
    distance, _ = cKDTree(eyes).query(positions, distance_upper_bound=10 * SAME_VERTEX_CM)
    return distance <= SAME_VERTEX_CM


def without_eyeballs(positions, tris, targets, parts):
    """The ARKit face minus its eyeballs (every triangle whose corners are all eyeball vertices, and those vertices).

    Returns
    -------
    keep : (V,) bool, the face vertices kept (in the source's order)
    indices : (T', 3) int64 into the kept vertices
    """
    eye = eyeball_vertices(positions, parts)
    tris = np.asarray(tris, np.int64)
    corners = eye[tris]
    if (corners.any(axis=1) & ~corners.all(axis=1)).any():
        raise SystemExit("a face triangle joins an eyeball vertex to the rest of the face: expected separate meshes")
    moved = np.abs(targets[:, eye]).max(initial=0.0)
    if moved > 0:
        raise SystemExit(f"an ARKit shape moves the face's eyeball vertices (by up to {moved:g} cm): expected none")
    keep = ~eye
    remap = np.cumsum(keep) - 1
    return keep, remap[tris[~corners.all(axis=1)]]


def rotation_about(q0: np.ndarray, q1: np.ndarray, axis) -> float:
    """Degrees of the least-squares rotation about ``axis`` (through the origin) taking points ``q0`` to ``q1``.

    Parameters
    ----------
    q0, q1 : (N, 3) float, the points before and after
    axis : (3,) float, unit

    Returns
    -------
    float, right-handed about ``axis``
    """
    a = np.asarray(axis, np.float64)
    p0 = q0 - np.outer(q0 @ a, a)
    p1 = q1 - np.outer(q1 @ a, a)
    return float(np.degrees(np.arctan2((np.cross(p0, p1) @ a).sum(), np.einsum("ij,ij->", p0, p1))))


def upper_lid(positions: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """``(V,) bool``: the upper lid's margin, the face vertices resting on the eyeball above and in front of its
    centre (see :data:`LID_CONTACT_CM`)."""
    d = np.asarray(positions, np.float64) - centre
    on_ball = np.abs(np.linalg.norm(d, axis=1) - radius) < LID_CONTACT_CM
    return on_ball & (d[:, 1] > 0) & (d[:, 2] > 0)


def lid_turn(positions: np.ndarray, shape: np.ndarray, centre: np.ndarray, radius: float, component: str) -> float:
    """Degrees by which ``shape`` turns the upper lid's margin about the eye's centre, about the swing component's
    axis (``x``: the head's X, ``y``: its Y), unrounded."""
    lid = upper_lid(positions, centre, radius)
    q0 = np.asarray(positions, np.float64)[lid] - centre
    q1 = q0 + np.asarray(shape, np.float64)[lid]
    return rotation_about(q0, q1, [1.0, 0.0, 0.0] if component == "x" else [0.0, 1.0, 0.0])


def gaze_examples(positions, shapes: dict[str, np.ndarray], eyes: dict[str, dict]) -> dict[str, dict[str, float]]:
    """Each eyeLook shape's example pose: ``{"eyeLookIn_L": {"gaze_L.y": -6.3}, ...}`` (see :data:`GAZE_SHAPES`).

    Raises SystemExit when a shape turns the lid the other way than its name says.
    """
    out = {}
    for side in SIDES:
        mirror = 1.0 if side == "L" else -1.0  # the right eye sits at -X: in and out swap sides of y
        for stem, (component, sign) in GAZE_SHAPES.items():
            name = f"{stem}_{side}"
            angle = lid_turn(positions, shapes[name], eyes[side]["centre"], eyes[side]["radius"], component)
            expected = sign * (mirror if component == "y" else 1.0)
            if np.sign(angle) != expected:
                raise SystemExit(f"{name} turns the upper lid by {angle:+.2f} degrees about {component}: "
                                 f"expected the sign {expected:+.0f}")
            rounded = round(angle / GAZE_ROUNDING_DEG) * GAZE_ROUNDING_DEG
            out[name] = {gaze_axis_names(side)["xy".index(component)]: round(rounded, 6)}
    return out


# ------------------------------------------------------------------------------------------------ writing
def _position_accessor(b: GltfBuilder, deltas: np.ndarray) -> int:
    """A morph target's POSITION accessor: sparse (only the vertices it moves) when that is smaller than dense."""
    deltas = np.ascontiguousarray(deltas, np.float32)
    rows = np.flatnonzero((deltas != 0).any(axis=1))
    index_type = np.uint16 if len(deltas) <= np.iinfo(np.uint16).max else np.uint32
    if len(rows) * (np.dtype(index_type).itemsize + 12) >= deltas.nbytes or not len(rows):
        return b.add_accessor(deltas, target=ARRAY_BUFFER)
    first = len(b.json["accessors"])
    b.add_accessor(rows.astype(index_type), bounds=False)
    b.add_accessor(deltas[rows], bounds=False)
    index_acc, value_acc = b.json["accessors"][first:]
    del b.json["accessors"][first:]
    lo, hi = column_extent(deltas)
    b.json["accessors"].append({
        "componentType": 5126, "count": int(len(deltas)), "type": "VEC3",
        "min": [float(x) for x in lo], "max": [float(x) for x in hi],
        "sparse": {"count": int(len(rows)),
                   "indices": {"bufferView": index_acc["bufferView"], "componentType": index_acc["componentType"]},
                   "values": {"bufferView": value_acc["bufferView"]}}})
    return len(b.json["accessors"]) - 1


def _primitive(b: GltfBuilder, positions, normals, indices, material: int, targets=()) -> dict:
    """A triangle primitive's JSON (its accessors appended to ``b``)."""
    index_type = np.uint16 if len(positions) <= np.iinfo(np.uint16).max else np.uint32
    out = {"attributes": {"POSITION": b.add_accessor(np.asarray(positions, np.float32), target=ARRAY_BUFFER),
                          "NORMAL": b.add_accessor(np.asarray(normals, np.float32), target=ARRAY_BUFFER,
                                                   bounds=False)},
           "indices": b.add_accessor(np.asarray(indices).astype(index_type).reshape(-1), target=ELEMENT_ARRAY_BUFFER),
           "material": material, "mode": 4}
    if len(targets):
        out["targets"] = [{"POSITION": _position_accessor(b, t)} for t in targets]
    return out


def _material(name: str, color) -> dict:
    return {"name": name, "pbrMetallicRoughness": {"baseColorFactor": [float(c) for c in color[:3]] + [1.0],
                                                   "metallicFactor": 0.0, "roughnessFactor": ROUGHNESS[name]}}


def build(source: Path | None = None, path: Path = OUTPUT, *, parts_path: Path | None = None,
          verbose: bool = True) -> dict:
    """Write the face rig to ``path``; return a summary (eye centres and radii in cm, gaze example poses, counts)."""
    source = source or SOURCE
    if not Path(source).is_file():
        raise SystemExit(f"{source}: the ICT-FaceKit ARKit GLB is missing (it ships in assets/samples/ICTFaceKit)")
    positions, normals, tris, targets, names, scale, color = load_source(source)
    parts = load_parts(parts_path or PARTS)
    keep, face_tris = without_eyeballs(positions, tris, targets, parts)
    positions, normals, targets = positions[keep], normals[keep], targets[:, keep]
    index = {n: i for i, n in enumerate(names)}
    keys = key_shapes(targets, names)
    gaze = {n: targets[index[n]] for side in SIDES for n in gaze_names(side)}
    eyes = {side: eyeball(parts[f"sclera_{side}"], parts[f"iris_{side}"]) for side in SIDES}
    poses = gaze_examples(positions, gaze, eyes)

    b = GltfBuilder(generator="tools/make_face.py")
    materials = [_material("skin", color)] + [_material(m, COLORS[m]) for m in COLORS]
    material = {m["name"]: k for k, m in enumerate(materials)}
    face_targets = list(EMOTIONS) + [n for side in SIDES for n in gaze_names(side)]
    face = _primitive(b, positions, normals, face_tris, material["skin"],
                      targets=list(keys) + [gaze[n] for n in face_targets[len(EMOTIONS):]])
    jaw_keys = [e for e in EMOTIONS if jaw_weight(e)]
    meshes = [{"name": "face", "weights": [0.0] * len(face_targets), "extras": {"targetNames": face_targets},
               "primitives": [face]}]
    for name in ("teeth", "gums_tongue"):
        p = parts[name]
        jaw = np.asarray(p["jawOpen"], np.float64)
        prim = _primitive(b, p["positions"], vertex_normals(p["positions"], p["indices"]), p["indices"],
                          material[name], targets=[(jaw_weight(e) * jaw).astype(np.float32) for e in jaw_keys])
        meshes.append({"name": name, "weights": [0.0] * len(jaw_keys), "extras": {"targetNames": jaw_keys},
                       "primitives": [prim]})
    for side in SIDES:
        meshes.append({"name": f"eyeball_{side}", "primitives": [
            _primitive(b, p, n, t, material[m]) for m, p, n, t in eyes[side]["primitives"]]})
    mesh_of = {m["name"]: k for k, m in enumerate(meshes)}

    # nodes: 0 face (scale 0.01: everything below is in the face's centimetres); its children the teeth, the gums and
    # tongue, and the two eye joints, each the parent of its eyeball.
    nodes = [{"name": "face", "mesh": mesh_of["face"], "scale": [float(s) for s in scale], "children": []},
             {"name": "teeth", "mesh": mesh_of["teeth"]},
             {"name": "gums_tongue", "mesh": mesh_of["gums_tongue"]}]
    nodes[0]["children"] += [1, 2]
    joint = {}
    for side in SIDES:
        joint[side] = len(nodes)
        nodes.append({"name": f"eye_{side}", "translation": [float(c) for c in eyes[side]["centre"]],
                      "children": [len(nodes) + 1]})
        nodes.append({"name": f"eyeball_{side}", "mesh": mesh_of[f"eyeball_{side}"]})
        nodes[0]["children"].append(joint[side])
    mesh_nodes = [i for i, n in enumerate(nodes) if "mesh" in n]
    mesh_slot = {nodes[i]["name"]: k for k, i in enumerate(mesh_nodes)}

    def targets_of(example: str) -> list[dict]:
        out = [{"mesh": mesh_slot["face"], "target": face_targets.index(example)}]
        if example in jaw_keys:
            out += [{"mesh": mesh_slot[m], "target": jaw_keys.index(example)} for m in ("teeth", "gums_tongue")]
        return out

    drivers = [{
        "name": "emotion",
        "axes": AXES,
        "examples": [{"name": e, "pose": {"valence": CIRCUMPLEX[e][0], "arousal": CIRCUMPLEX[e][1]},
                      "targets": targets_of(e)} for e in EMOTIONS],
        "solver": {"method": "rbf", "kernel": KERNEL, "sigma": SIGMA, "smoothing": 0.0, "polynomial": POLYNOMIAL,
                   "weighted": False},
    }]
    for side in SIDES:
        x, y = gaze_axis_names(side)
        common = {"default": 0.0, "joint": joint[side], "joint_name": f"eye_{side}", "twist_axis": TWIST_AXIS}
        lo_x, hi_x = GAZE_RANGE_DEG["x"]
        lo_y, hi_y = GAZE_RANGE_DEG["y"]
        drivers.append({
            "name": f"gaze_{side}",
            "axes": [dict(name=x, min=lo_x, max=hi_x, swing="x", label=f"eye {side}: up (-) / down (+), deg",
                          **common),
                     dict(name=y, min=lo_y, max=hi_y, swing="y",
                          label=f"eye {side}: {'in' if side == 'R' else 'out'} (+, toward the face's left), deg",
                          **common)],
            "examples": [{"name": n, "pose": poses[n], "targets": targets_of(n)} for n in gaze_names(side)],
            "solver": {"method": "rbf", "kernel": GAZE_KERNEL, "sigma": SIGMA, "smoothing": 0.0,
                       "polynomial": GAZE_POLYNOMIAL, "weighted": False},
        })
    b.json.update({
        "asset": {"version": "2.0", "generator": "tools/make_face.py", "copyright": COPYRIGHT},
        "scene": 0,
        "scenes": [{"name": "face", "nodes": [0]}],
        "nodes": nodes,
        "materials": materials,
        "meshes": meshes,
        "extras": {"psd": {
            "version": 2,
            "generator": "tools/make_face.py",
            "description": "ICT-FaceKit face with eyeballs, teeth, gums and tongue; six emotion keys on the "
                           "valence x arousal circumplex (FACS recipes over ARKit shapes), a gaze driver per eye "
                           "(the ARKit eyeLook shapes). See docs/bundled-rigs.md.",
            "meshes": [{"node": i, "name": nodes[i]["name"]} for i in mesh_nodes],
            "drivers": drivers,
        }},
    })
    b.write(path)
    summary = {"face_vertices": int(len(positions)), "face_triangles": int(len(face_tris)),
               "eyes": {s: {"centre": eyes[s]["centre"].tolist(), "radius": eyes[s]["radius"],
                            "axis": eyes[s]["axis"].tolist()} for s in SIDES},
               "gaze": poses, "bytes": Path(path).stat().st_size}
    if verbose:
        print(f"wrote {path} ({summary['bytes'] / 2**20:.2f} MiB): face {len(positions)} vertices, "
              f"{len(face_tris)} triangles; keys {', '.join(EMOTIONS)}; {KERNEL} kernel, polynomial {POLYNOMIAL}, "
              f"condition number {condition_number():.3g}")
        for s in SIDES:
            e = eyes[s]
            print(f"  eye {s}: centre {np.round(e['centre'], 4).tolist()} cm, radius {e['radius']:.4f} cm, axis "
                  f"{np.round(e['axis'], 4).tolist()}; gaze examples "
                  + ", ".join(f"{n} {next(iter(poses[n].values())):+.1f}" for n in gaze_names(s)))
    return summary


# ------------------------------------------------------------------------------------------------ the parts file
def read_obj(path: Path) -> tuple[np.ndarray, list[list[int]]]:
    """An OBJ's vertex positions ``(N, 3) float64`` and polygons (0-based vertex indices), in file order."""
    vertices, polygons = [], []
    with open(path, encoding="ascii") as fh:
        for line in fh:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                polygons.append([int(c.split("/")[0]) - 1 for c in line.split()[1:]])
    return np.asarray(vertices, np.float64), polygons


def extract_parts(folder: Path, out: Path = PARTS) -> None:
    """Write the parts file from ICT-FaceKit's ``FaceXModel`` folder (``generic_neutral_mesh.obj``, ``jawOpen.obj``).

    Each part of :data:`OBJ_PARTS` becomes a mesh of its own (its vertices in OBJ order, positions in cm as float32,
    its polygons fanned into triangles), with the expression OBJs' displacement ``expression − neutral`` (float64,
    stored float32) as morph targets. Nodes: one per part under a root of scale 0.01, as the ARKit face.
    """
    folder = Path(folder)
    neutral, polygons = read_obj(folder / "generic_neutral_mesh.obj")
    if len(neutral) != OBJ_VERTEX_COUNT:
        raise SystemExit(f"{folder / 'generic_neutral_mesh.obj'}: {len(neutral)} vertices, expected "
                         f"{OBJ_VERTEX_COUNT} (the ICT-FaceKit topology)")
    expressions = {}
    for name in sorted({t for _, _, ts in OBJ_PARTS.values() for t in ts}):
        v, p = read_obj(folder / f"{name}.obj")
        if len(v) != len(neutral) or p != polygons:
            raise SystemExit(f"{folder / (name + '.obj')}: expected the neutral mesh's topology")
        expressions[name] = v - neutral
    b = GltfBuilder(generator="tools/make_face.py --extract-parts")
    meshes, nodes = [], []
    for name, ((v0, v1), (f0, f1), target_names) in OBJ_PARTS.items():
        tris = []
        for poly in polygons[f0:f1]:
            if min(poly) < v0 or max(poly) >= v1:
                raise SystemExit(f"polygon of {name} uses a vertex outside [{v0}, {v1}): the README's ranges differ")
            tris += [[poly[0], poly[k], poly[k + 1]] for k in range(1, len(poly) - 1)]
        tris = np.asarray(tris, np.int64) - v0
        prim = {"attributes": {"POSITION": b.add_accessor(neutral[v0:v1].astype(np.float32), target=ARRAY_BUFFER)},
                "indices": b.add_accessor(tris.astype(np.uint16).reshape(-1), target=ELEMENT_ARRAY_BUFFER),
                "mode": 4}
        if target_names:
            prim["targets"] = [{"POSITION": _position_accessor(b, expressions[t][v0:v1].astype(np.float32))}
                               for t in target_names]
        mesh = {"name": name, "primitives": [prim],
                "extras": {"obj_vertices": [v0, v1], "obj_polygons": [f0, f1]}}
        if target_names:
            mesh["weights"] = [0.0] * len(target_names)
            mesh["extras"]["targetNames"] = target_names
        meshes.append(mesh)
        nodes.append({"name": name, "mesh": len(meshes) - 1})
    nodes.append({"name": "ICTFaceModel_parts", "scale": [0.01] * 3, "children": list(range(len(meshes)))})
    b.json.update({
        "asset": {"version": "2.0", "generator": "tools/make_face.py --extract-parts", "copyright": COPYRIGHT},
        "scene": 0, "scenes": [{"nodes": [len(nodes) - 1]}], "nodes": nodes, "meshes": meshes,
        "extras": {"source": "ICT-FaceKit FaceXModel/generic_neutral_mesh.obj (vertex and polygon ranges of its "
                             "README) and jawOpen.obj; see assets/samples/ICTFaceKit/README.md"},
    })
    b.write(out)
    print(f"wrote {out} ({Path(out).stat().st_size / 2**10:.0f} KiB): {', '.join(OBJ_PARTS)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=None, help=f"the ICT ARKit GLB (default {SOURCE})")
    parser.add_argument("--parts", type=Path, default=None, help=f"the ICT parts GLB (default {PARTS})")
    parser.add_argument("--output", type=Path, default=OUTPUT, help="where to write the rig (default %(default)s)")
    parser.add_argument("--extract-parts", type=Path, metavar="FOLDER", default=None,
                        help="rewrite the parts file from ICT-FaceKit's FaceXModel folder, then stop")
    args = parser.parse_args(argv)
    if args.extract_parts is not None:
        extract_parts(args.extract_parts, args.parts or PARTS)
        return 0
    build(args.source, args.output, parts_path=args.parts)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
