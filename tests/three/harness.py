"""What the export and three.js tests share: three.js in node (``deform.mjs``), the rigs they export (the bundled
arm and face, and RiggedFigure with a knee authored by the README's workflow, with a knee-bend clip), and ``psd
pose`` through the command line.

A machine without ``node`` skips the calling test (with the reason); one with node but without three.js installed
fails it, saying to run ``scripts/setup.sh``, so that a missing install never passes for a working runtime.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[2]
RUNTIME = ROOT / "runtimes" / "three"
THREE = RUNTIME / "node_modules" / "three" / "package.json"
DEFORM = Path(__file__).resolve().parent / "deform.mjs"
FIGURE = ROOT / "assets" / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
#: RiggedFigure's left knee and hip (node indices), and the knee axis the README's workflow adds.
KNEE, HIP = 8, 7
KNEE_AXIS = (-1.0, 0.0, 0.0)
BEND_CLIP = "knee_bend"


def node_binary() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node (Node.js) is not installed on this machine, so three.js cannot run")
    if not THREE.exists():
        pytest.fail(f"three.js is not installed ({THREE.parent} is missing): run scripts/setup.sh (or: npm ci "
                    f"--prefix {RUNTIME.relative_to(ROOT)})", pytrace=False)
    return node


def three_deform(job: dict, folder: Path) -> tuple[np.ndarray, dict]:
    """Run ``deform.mjs`` on ``job`` (see its header): the vertices three.js computes, ``(F, V, 3) float64``, and
    what it printed (``axes``, ``weights`` per frame)."""
    node = node_binary()
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "three.f32"
    spec = folder / "job.json"
    spec.write_text(json.dumps({**job, "rig": str(job["rig"]), "out": str(out)}))
    result = subprocess.run([node, str(DEFORM), str(spec)], capture_output=True, text=True, timeout=600)
    if result.returncode != 0:
        pytest.fail(f"three.js failed (exit {result.returncode}): {result.stderr.strip()[-3000:]}", pytrace=False)
    info = json.loads(result.stdout.strip().splitlines()[-1])
    vertices = np.fromfile(out, np.float32).astype(np.float64).reshape(info["frames"], info["vertices"], 3)
    return vertices, info


def psd(*argv: str) -> None:
    """``psd ARGV...`` in this process; exit status 0 expected."""
    from viewer.commands.main import main

    code = main([str(a) for a in argv])
    assert code == 0, f"psd {' '.join(map(str, argv))} exited {code}"


def psd_pose(rig, folder: Path, *options: str) -> np.ndarray:
    """``psd pose RIG OPTIONS --vertices OUT.npy``: the deformed world positions, ``(V, 3) float64``."""
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "psd_pose.npy"
    psd("pose", rig, *options, "--vertices", out)
    return np.load(out).astype(np.float64)


def diagonal(points: np.ndarray) -> float:
    """The bounding-box diagonal of ``points`` ``(V, 3)``."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def largest_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between corresponding points."""
    return float(np.max(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1)))


def authored_figure(folder: Path) -> Path:
    """RiggedFigure with the knee of the README's workflow (tools/rigger_workflow.sh): the axis knee_L on the left
    knee, the posed mesh exported, sculpted by the stand-in artist, and added as the example knee_100."""
    from tool_modules import load_tool

    folder.mkdir(parents=True, exist_ok=True)
    rig = folder / "figure.glb"
    shutil.copyfile(FIGURE, rig)
    psd("axis", "add", rig, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "-1,0,0", "--min", "0",
        "--max", "120")
    psd("pose", rig, "--pose", "knee_L=100", "--obj", folder / "knee_100.obj")
    artist = load_tool("stand_in_artist")
    assert artist.main([str(folder / "knee_100.obj"), str(folder / "knee_100_sculpt.obj"), "--at", "0.08,0.33,0.08",
                        "--radius", "0.05", "--push", "0,-0.02,0.06"]) == 0
    psd("example", "add", rig, "knee_100", "--pose", "knee_L=100", "--sculpt", folder / "knee_100_sculpt.obj")
    return rig


def add_bend_clip(rig: Path, out: Path) -> Path:
    """``rig`` (the authored figure) with one more animation, ``knee_bend``: the knee bends and straightens about
    the knee axis (LINEAR rotation keys, 0 to 115 degrees and back) while the hip swings forward and back (a
    CUBICSPLINE rotation channel with zero tangents, ease-in-out). RiggedFigure's own clip holds one pose."""
    from viewer.io.gltf_document import GltfDocument

    doc = GltfDocument(rig)
    nodes = doc.doc["nodes"]

    def turned(node: int, axis, degrees) -> np.ndarray:
        rest = Rotation.from_quat(nodes[node].get("rotation", [0, 0, 0, 1]))
        return np.array([(rest * Rotation.from_rotvec(np.radians(d) * np.asarray(axis))).as_quat() for d in degrees])

    knee_times = np.array([0.0, 0.4, 0.8, 1.2, 1.6], np.float32)
    knee = turned(KNEE, KNEE_AXIS, [0, 50, 115, 70, 5])
    hip_times = np.array([0.0, 0.8, 1.6], np.float32)
    hip_values = turned(HIP, (1, 0, 0), [0, -35, 0])
    hip = np.zeros((3 * len(hip_values), 4))
    hip[1::3] = hip_values  # in-tangent, value, out-tangent per key; the tangents zero
    anim = {"name": BEND_CLIP, "channels": [], "samplers": []}
    for node, times, values, interpolation in ((KNEE, knee_times, knee, "LINEAR"),
                                               (HIP, hip_times, hip, "CUBICSPLINE")):
        source = doc.append_accessor(times.reshape(-1, 1), target=None, name="bend times")
        output = doc.append_accessor(values.astype(np.float32), target=None, name="bend rotations")
        anim["samplers"].append({"input": source, "output": output, "interpolation": interpolation})
        anim["channels"].append({"sampler": len(anim["samplers"]) - 1, "target": {"node": node, "path": "rotation"}})
    doc.doc.setdefault("animations", []).append(anim)
    doc.save(out)
    return out


#: The helper joint of :func:`add_helper`: RiggedFigure's left foot, which the knee-bend clip does not move.
FOOT = 10


def add_helper(rig: Path, out: Path) -> Path:
    """``rig`` (the authored figure) as version 2 of the rig format with a helper joint: at knee_100 the left foot
    turns 25 degrees about its local Z and moves 1 cm up its local Y (docs/rig-format.md: the offsets interpolate
    with the example's cardinal weight). Written as JSON, the contract, not through an authoring command."""
    from viewer.io.gltf_document import GltfDocument

    doc = GltfDocument(rig)
    v1 = doc.doc["extras"]["psd"]
    q = Rotation.from_rotvec(np.radians(25.0) * np.array([0.0, 0.0, 1.0])).as_quat()
    doc.doc["extras"]["psd"] = {"version": 2, "meshes": [{"node": v1["mesh_node"]}], "drivers": [{
        "name": "knee", "axes": v1["axes"], "solver": v1["solver"],
        "examples": [{"name": e["name"], "pose": e["pose"], "targets": [{"mesh": 0, "target": e["target"]}],
                      "helpers": [{"joint": FOOT, "joint_name": doc.doc["nodes"][FOOT]["name"],
                                   "rotation": [float(x) for x in q], "translation": [0.0, 0.01, 0.0]}]}
                     for e in v1["examples"]]}]}
    doc.save(out)
    return out
