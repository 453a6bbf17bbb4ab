"""Generate the bundled face rig, ``assets/rigs/face.glb``, from the ICT-FaceKit ARKit face.

Usage (from the repository root)::

    python tools/make_face.py                 # reads assets/samples/ICTFaceKit/ICTFaceModel_ARKit53.glb
    python tools/make_face.py --source X.glb  # or another copy of it

The face keeps the ICT mesh (18069 vertices, its normals and node scale 0.01; no skin) and replaces its 53 ARKit
morph targets by six key shapes, one per basic emotion, each a weighted sum of ARKit shapes chosen by the FACS
action units of Ekman & Friesen's prototypes (EMFACS). Each key sits on the valence x arousal circumplex; the
pose space has two abstract axes, ``valence`` (-1 sad .. +1 happy) and ``arousal`` (-1 relaxed .. +1 excited).
The written file is self-contained (it does not reference the source). See docs/bundled-rigs.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder  # noqa: E402

SOURCE = ROOT / "assets" / "samples" / "ICTFaceKit" / "ICTFaceModel_ARKit53.glb"
OUTPUT = ROOT / "assets" / "rigs" / "face.glb"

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
# complaint riggers make of other tools), and at sigma >= 0.2 the anger/fear pair overshoots (+1.2 / -1.2 halfway to anger). A linear kernel
# with a constant tail (polynomial 0) is exact at the keys, ramps from the neutral (joy 0.30 halfway), keeps every
# cardinal weight on [-1, 1]^2 within [-0.15, 1.0] and the augmented 8x8 system's condition number at 70
# (docs/bundled-rigs.md has the comparison). SIGMA is what the viewer starts from when a user picks the Gaussian.
KERNEL = "linear"
POLYNOMIAL = 0
SIGMA = 0.1


def arkit_weights(emotion: str) -> dict[str, float]:
    """ARKit blendshape weights of an emotion's key shape (an AU's intensity goes to each of its shapes)."""
    out: dict[str, float] = {}
    for au, w in RECIPES[emotion].items():
        for shape in AU_TO_ARKIT[au]:
            out[shape] = out.get(shape, 0.0) + w
    return out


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


def condition_number(kernel: str = KERNEL, sigma: float = SIGMA, polynomial: int = POLYNOMIAL) -> float:
    """2-norm condition number of the (augmented) system of the six keys plus the neutral (the implicit default)."""
    from viewer.core.rbf import system_matrix

    u = np.array([(0.0, 0.0)] + [CIRCUMPLEX[e] for e in EMOTIONS]) / 2.0
    return float(np.linalg.cond(system_matrix(u, kernel=kernel, sigma=sigma, smoothing=0.0, polynomial=polynomial)))


def build(source: Path | None = None, path: Path = OUTPUT, *, verbose: bool = True) -> None:
    source = source or SOURCE
    if not Path(source).is_file():
        raise SystemExit(f"{source}: the ICT-FaceKit ARKit GLB is missing (it ships in assets/samples/ICTFaceKit)")
    positions, normals, tris, targets, names, scale, color = load_source(source)
    keys = key_shapes(targets, names)
    b = GltfBuilder(generator="tools/make_face.py")
    pos = b.add_accessor(positions.astype(np.float32), target=ARRAY_BUFFER)
    attributes = {"POSITION": pos}
    if normals is not None:
        attributes["NORMAL"] = b.add_accessor(normals.astype(np.float32), target=ARRAY_BUFFER, bounds=False)
    idx = b.add_accessor(np.asarray(tris, np.uint32).reshape(-1), target=ELEMENT_ARRAY_BUFFER)
    morph = [{"POSITION": b.add_accessor(k, target=ARRAY_BUFFER)} for k in keys]
    b.json.update({
        "asset": {"version": "2.0", "generator": "tools/make_face.py",
                  "copyright": "ICT-FaceKit, Copyright (c) 2020 USC Institute for Creative Technologies, MIT License"},
        "scene": 0,
        "scenes": [{"name": "face", "nodes": [0]}],
        "nodes": [{"name": "face", "mesh": 0, "scale": [float(s) for s in scale]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [float(c) for c in color],
                                                                "metallicFactor": 0.0, "roughnessFactor": 0.6}}],
        "meshes": [{"name": "face", "weights": [0.0] * len(EMOTIONS), "extras": {"targetNames": EMOTIONS},
                    "primitives": [{"attributes": attributes, "indices": idx, "material": 0, "mode": 4,
                                    "targets": morph}]}],
        "extras": {"psd": {
            "version": 1,
            "generator": "tools/make_face.py",
            "description": "ICT-FaceKit face; six emotion keys on the valence x arousal circumplex "
                           "(FACS recipes over ARKit shapes). See docs/bundled-rigs.md.",
            "mesh_node": 0,
            "axes": AXES,
            "examples": [{"name": e, "target": k, "pose": {"valence": CIRCUMPLEX[e][0], "arousal": CIRCUMPLEX[e][1]}}
                         for k, e in enumerate(EMOTIONS)],
            "solver": {"method": "rbf", "kernel": KERNEL, "sigma": SIGMA, "smoothing": 0.0, "polynomial": POLYNOMIAL,
                       "weighted": False},
        }},
    })
    b.write(path)
    if verbose:
        print(f"wrote {path}: {len(positions)} vertices, {len(tris)} triangles, keys {', '.join(EMOTIONS)}; "
              f"{KERNEL} kernel, polynomial {POLYNOMIAL}, condition number {condition_number():.3g}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=None, help=f"the ICT ARKit GLB (default {SOURCE})")
    parser.add_argument("--output", type=Path, default=OUTPUT, help="where to write the rig (default %(default)s)")
    args = parser.parse_args(argv)
    build(args.source, args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
