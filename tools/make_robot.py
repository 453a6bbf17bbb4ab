"""Generate the bundled robot rig, ``assets/rigs/robot.glb``, from RobotExpressive, through the authoring functions.

Usage (from the repository root)::

    python tools/make_robot.py                  # writes assets/rigs/robot.glb (about 5 s)
    python tools/make_robot.py --output X.glb   # elsewhere
    python tools/make_robot.py --report         # ... and print each example's corrective and volume change

Input: ``assets/samples/RobotExpressive/RobotExpressive.glb`` (CC0: Tomas Laulhe / Quaternius; the expressions and
the conversion by Don McCurdy): 14 mesh nodes on two skins and 14 animations, all kept.

The rig is made the way a rigger makes one with ``psd`` (docs/authoring.md), through ``viewer.authoring`` only:

0. The hands' skin weights (summing to up to 1.76 in the source) are stored renormalised, as every loader uses
   them: no WEIGHTS_RENORMALISED warning each time the rig is opened.
1. ``axis_add``: six drivers, each its own pose space, named after its axes: ``knee_L`` / ``knee_R`` and
   ``elbow_L`` / ``elbow_R`` (twist axes about the joints' local +X, the hinge every animation bends them about;
   + flexes) and ``shoulder_L`` / ``shoulder_R`` (the two swing components of the upper-arm ball joints, the twist
   axis along the bone). The first axis makes the file a rig of every mesh node the scene draws.
2. For each example of the left side, the artist (:func:`sculpt`) sculpts the meshes the joint touches on the
   mesh as posed there (the vertices ``psd pose`` writes), and ``example_add`` takes the sculpt (a ``.npy``):
   inverse skinning into each mesh's rest frame, a morph target on each mesh the sculpt changed.
3. ``mirror`` makes every right-side example from its left one, in the right side's driver: the correctives
   through the vertex symmetry map, the poses through the plane.
4. ``tune_text(..., kernels=["linear"], write=True)`` (``psd tune --kernel linear --write``) gives the knees and
   elbows a linear kernel with a constant tail.

The right side's axes are added in step 1, not left to the mirror: RobotExpressive's rest pose is not symmetric
(the legs splay 10 and 16 degrees, the left arm hangs 9 degrees back and the right one 9 forwards), while the joints'
local frames and the meshes in them are mirror images; a rotation axis reflected through world space would land 6
degrees off the right knee's hinge and a swing's twist axis 18 degrees off the right upper arm. The mirror finds
those axes by name and adds the examples to them. See docs/bundled-rigs.md.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from viewer.authoring.axes import axis_add  # noqa: E402
from viewer.authoring.examples import example_add  # noqa: E402
from viewer.authoring.mirroring import mirror  # noqa: E402
from viewer.authoring.tune import tune_text  # noqa: E402
from viewer.core import skeleton  # noqa: E402
from viewer.io.atomic import write_bytes_atomic  # noqa: E402
from viewer.io.rigs import load_rig  # noqa: E402

SOURCE = ROOT / "assets" / "samples" / "RobotExpressive" / "RobotExpressive.glb"
OUTPUT = ROOT / "assets" / "rigs" / "robot.glb"
SIDES = ("L", "R")

# ------------------------------------------------------------------------------------------------ pose space
# Each joint: the skin joint (``joint``; the knee's mesh node shares its name), the node along its bone (``child``)
# and, for a hinge, the one on its parent side (``parent``: the hip, the shoulder), the axis range, and the meshes the
# artist sculpts with the stroke's reach on each (world units; the robot is 4.46 tall). The ranges cover every
# animation of the file: the knee -41..83 degrees from its rest bend (which is 41 degrees: -41 is a straight leg), the
# elbow -33..37 (rest bend 57 degrees), the upper arm's swing components -97..72.
JOINTS = {
    "knee": {"joint": "LowerLeg.{s}", "parent": "UpperLeg.{s}", "child": "LowerLeg.{s}_end", "min": -45.0,
             "max": 120.0, "meshes": {"Leg.{s}": 0.22, "LowerLeg.{s}": 0.35}},
    "elbow": {"joint": "LowerArm.{s}", "parent": "UpperArm.{s}", "child": "Palm2.{s}", "min": -45.0, "max": 100.0,
              "meshes": {"Hand.{s}": 0.40}},
    "shoulder": {"joint": "UpperArm.{s}", "parent": None, "child": "LowerArm.{s}", "min": -90.0, "max": 90.0,
                 "swing": True, "meshes": {"Torso": 0.35}},
}
HINGES = ("knee", "elbow")
HINGE_AXIS = (1.0, 0.0, 0.0)  # the knees' and elbows' local hinge (+ flexes), both sides (the animations' own)
# The swing's twist axis is the bone, local +Y (glTF's bone convention; the rig format's default, the direction to
# the joint's first child, is the arm's mesh node here). On the right -Y: the right upper arm's local X and Z are the
# left one's reflected with Z reversed, so with -Y (b1 = X, b2 = Z) the components mean the same on both sides,
# x a raise sideways and y a raise forwards.
TWIST_AXIS = {"L": (0.0, 1.0, 0.0), "R": (0.0, -1.0, 0.0)}
# The hinges' solver (psd tune --kernel linear --write): a linear kernel with a constant tail interpolates piecewise
# linearly along one axis and is constant beyond the examples, so a straightened leg (-41 degrees in the walk) gets
# no corrective and a knee past its last example keeps that one. The default Gaussian (sigma 0.35) gave -0.79 of
# knee_L_50 at -45 degrees, an inverted crease, and weights summing to 1.16 between the examples.
HINGE_KERNEL = "linear"
# The left examples; the mirror makes the right ones. Two bends of each hinge; the upper arm raised sideways (swing
# x), forwards (swing y) and backwards (the run swings it to -53).
EXAMPLES = [
    ("knee_L_50", {"knee_L": 50.0}),
    ("knee_L_100", {"knee_L": 100.0}),
    ("elbow_L_40", {"elbow_L": 40.0}),
    ("elbow_L_80", {"elbow_L": 80.0}),
    ("shoulder_L_side", {"shoulder_L.x": 80.0, "shoulder_L.y": 0.0}),
    ("shoulder_L_forward", {"shoulder_L.x": 0.0, "shoulder_L.y": 80.0}),
    ("shoulder_L_back", {"shoulder_L.x": 0.0, "shoulder_L.y": -60.0}),
]

# ------------------------------------------------------------------------------------------------ the artist
GAIN = 1.0  # the stroke's flow time at a 90-degree bend (the squeeze is e^-1 there, the bulge e^1)
FOLD_START, FOLD_WIDTH = -0.2, 0.6  # the fold side's gate, in stroke radii along the frame's b (towards the fold)
FLOW_STEPS = 24  # Runge-Kutta steps of the flow (96 change the sculpts by 6e-11 of the robot's size)
VOLUME_ITERATIONS = 8  # secant steps of keep_volume at most (4 give the same sculpts, to the bit)


def joint_of(name: str) -> str:
    """The joint (``knee``, ``elbow``, ``shoulder``) of an axis, driver or example name (``knee_L_50``)."""
    return name.split("_")[0]


def side_of(name: str) -> str:
    """``L`` or ``R`` of an axis, driver or example name (``knee_L_50``, ``shoulder_R.x``)."""
    return name.split("_")[1][0]


def skin_joint(scene, name: str) -> int:
    """The node index of the skin joint called ``name``."""
    found = sorted({j for skin in scene.skins for j in skin.joints if scene.nodes[j].name == name})
    if len(found) != 1:
        raise SystemExit(f"make_robot: {len(found)} skin joints are named {name!r} in {scene.source}")
    return found[0]


def node_named(scene, name: str) -> int:
    """The index of the one node called ``name`` (a skin joint where a mesh node shares the name)."""
    found = [i for i, n in enumerate(scene.nodes) if n.name == name]
    return found[0] if len(found) == 1 else skin_joint(scene, name)


def mesh_slice(rig, name: str) -> slice:
    """The vertex range of the deformed mesh node called ``name`` in the rig's vertices."""
    names = [rig.scene.nodes[n].name for n in rig.pose_space.meshes]
    return rig.parts.vertex_slices[names.index(name)]


def _bump(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``B(t) = (1 − t²)³`` on [0, 1] and 0 beyond (C², compact, 1 at 0), and ``B'(t)``."""
    t = np.clip(t, 0.0, 1.0)
    u = 1.0 - t * t
    return u ** 3, -6.0 * t * u * u


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def hinge_frame(parent_dir: np.ndarray, child_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stroke's frame ``(a, n, b)`` at a bent hinge (right-handed, orthonormal): ``a`` the axis of the bend
    (``parent × child``), ``b`` the inner bisector (between the two bones, where the joint folds), ``n = a × b``, the
    normal of the bisector plane. Both sides of the fold move (the thigh and the shin), and stay on either side of
    that plane whatever the bend."""
    p = parent_dir / np.linalg.norm(parent_dir)
    c = child_dir / np.linalg.norm(child_dir)
    a = np.cross(p, c)
    a /= np.linalg.norm(a)
    b = (p + c) / np.linalg.norm(p + c)
    return a, np.cross(a, b), b


def swing_frame(rest_dir: np.ndarray, posed_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stroke's frame ``(a, n, b)`` at a swung ball joint: ``a`` the swing's axis (``rest × posed``), ``b = a ×
    rest`` the way the bone set off (where the fold is), ``n = a × b`` (the rest bone, reversed). The sculpted mesh
    (the torso) is on the parent's side only, so the stroke stays put for a raise in one direction and grows with
    its angle."""
    r0 = rest_dir / np.linalg.norm(rest_dir)
    a = np.cross(r0, posed_dir / np.linalg.norm(posed_dir))
    a /= np.linalg.norm(a)
    b = np.cross(a, r0)
    b /= np.linalg.norm(b)
    return a, np.cross(a, b), b


def squeeze_velocity(points: np.ndarray, centre: np.ndarray, frame, radius: float) -> np.ndarray:
    """The artist's stroke as a velocity field, the curl of ``ψ m`` (``m = a × n``) for the stream function
    ``ψ = α β w``: it has no divergence, so the surface moved along it keeps every volume it encloses.

    ``α = (p − c)·a``, ``β = (p − c)·n``, ``γ = (p − c)·b`` in the stroke's frame (:func:`hinge_frame`,
    :func:`swing_frame`); ``w = B(|p − c| / radius) · S((γ / radius − FOLD_START) / FOLD_WIDTH)`` is 1 at the joint
    on its fold side, 0 beyond ``radius`` and behind the joint. Where ``w`` is constant the field is ``(α, −β, 0)``:
    both sides of the fold close in on the plane ``β = 0``, the crease between them, and the material they push goes
    out along the bend's axis, the bulge.

    Returns
    -------
    (V, 3) float64, world units per unit of flow time
    """
    a, n, b = frame
    q = np.asarray(points, np.float64) - centre
    alpha, beta, gamma = q @ a, q @ n, q @ b
    r = np.linalg.norm(q, axis=1)
    bump, d_bump = _bump(r / radius)
    gate = _smoothstep((gamma / radius - FOLD_START) / FOLD_WIDTH)
    with np.errstate(invalid="ignore", divide="ignore"):
        d_over_r = np.where(r > 0.0, d_bump / (radius * r), 0.0)  # B'(r / radius) / (radius r)
    w = bump * gate
    w_alpha = d_over_r * alpha * gate  # the gate depends on γ only, which neither α nor β moves
    w_beta = d_over_r * beta * gate
    return np.outer(alpha * w + alpha * beta * w_beta, a) - np.outer(beta * w + alpha * beta * w_alpha, n)


def bend_angle(rest_dir: np.ndarray, posed_dir: np.ndarray) -> float:
    """The angle (radians) between a bone's rest and posed directions."""
    cos = float(rest_dir @ posed_dir) / float(np.linalg.norm(rest_dir) * np.linalg.norm(posed_dir))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def bunch(points: np.ndarray, centre: np.ndarray, frame, angle: float, *, radius: float,
          gain: float = GAIN) -> np.ndarray:
    """The stand-in artist's stroke at a bent joint: the fold creases and its flesh bunches out along the bend's
    axis, keeping the volume; nothing at the rest pose, more the more the joint bends.

    The points flow along :func:`squeeze_velocity` (divergence-free) for the time ``gain · angle / 90°``, integrated
    with the classical Runge-Kutta method. Points beyond ``radius`` of the joint never move (the field is 0 there),
    nor do points behind it.

    Parameters
    ----------
    points : (V, 3) float, world positions at the pose
    centre : (3,) the joint's world position at the pose
    frame : the stroke's frame ``(a, n, b)`` (:func:`hinge_frame`, :func:`swing_frame`)
    angle : float, radians the bone turned from its rest direction (:func:`bend_angle`)
    radius : float, the stroke's reach (world units)
    gain : float, the flow time at a 90-degree bend

    Returns
    -------
    (V, 3) float64
    """
    p = np.asarray(points, np.float64)
    time = gain * angle / (0.5 * np.pi)
    out = p.copy()
    if time <= 0.0:
        return out
    c = np.asarray(centre, np.float64)
    reach = np.linalg.norm(p - c, axis=1) < radius
    x, h = p[reach], time / FLOW_STEPS
    for _ in range(FLOW_STEPS):
        k1 = squeeze_velocity(x, c, frame, radius)
        k2 = squeeze_velocity(x + 0.5 * h * k1, c, frame, radius)
        k3 = squeeze_velocity(x + 0.5 * h * k2, c, frame, radius)
        k4 = squeeze_velocity(x + h * k3, c, frame, radius)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[reach] = x
    return out


def signed_volume(points: np.ndarray, triangles: np.ndarray) -> float:
    """The volume a closed triangle mesh encloses (the divergence theorem: the signed tetrahedra of its triangles
    with the origin)."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def is_closed(points: np.ndarray, triangles: np.ndarray) -> bool:
    """Whether the triangles close a surface once their vertices are welded by position (UV seams split them):
    every edge in exactly two triangles."""
    _, weld = np.unique(points, axis=0, return_inverse=True)
    t = weld.reshape(-1)[triangles]
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, count = np.unique(edges, axis=0, return_counts=True)
    return bool(len(count)) and bool(np.all(count == 2))


def keep_volume(before: np.ndarray, after: np.ndarray, triangles: np.ndarray, centre: np.ndarray,
                axis: np.ndarray) -> np.ndarray:
    """``after`` with the enclosed volume of ``before``. The flow keeps volume exactly, but a coarse mesh's flat
    triangles between moved vertices and still ones do not follow it (the knee's thigh rod, two rings 0.6 apart,
    gains 2 % at 100 degrees); the bulge is made a little wider or narrower until the volume is kept: each moved
    vertex's distance from the bend plane (along ``axis``) scaled by ``1 + ε · (how far it moved) / (the most any
    moved)``, ε found by the secant method."""
    moved = np.linalg.norm(after - before, axis=1)
    if moved.max(initial=0.0) == 0.0:
        return after
    side = ((after - centre) @ axis * (moved / moved.max()))[:, None] * axis
    target = signed_volume(before - centre, triangles)

    def volume(eps: float) -> float:
        return signed_volume(after - centre + eps * side, triangles)

    e0, e1 = 0.0, 0.01
    v0, v1 = volume(e0), volume(e1)
    for _ in range(VOLUME_ITERATIONS):
        if v1 == v0 or v1 == target:
            break
        e0, e1 = e1, e1 + (target - v1) * (e1 - e0) / (v1 - v0)
        v0, v1 = v1, volume(e1)
    return after + e1 * side


def bone(rig, pose, part: str, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The joint's world position, the world direction along its bone and (a hinge) to its parent side, at ``pose``
    (the axes' values; ``{}`` the rest pose)."""
    spec = JOINTS[part]
    scene = rig.scene
    node_pose, _ = rig.node_pose(pose)
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene, node_pose))
    c = world[node_named(scene, spec["joint"].format(s=side))][:3, 3]
    child = world[node_named(scene, spec["child"].format(s=side))][:3, 3] - c
    if spec["parent"] is None:
        return c, child, None
    return c, child, world[node_named(scene, spec["parent"].format(s=side))][:3, 3] - c


def stroke(rig, pose, part: str, side: str) -> tuple[np.ndarray, tuple, float]:
    """The artist's stroke at a joint at ``pose``: its centre (the joint), frame and bend angle."""
    centre, posed_dir, parent_dir = bone(rig, pose, part, side)
    _, rest_dir, _ = bone(rig, {}, part, side)
    angle = bend_angle(rest_dir, posed_dir)
    if angle == 0.0:
        return centre, (), 0.0
    frame = swing_frame(rest_dir, posed_dir) if parent_dir is None else hinge_frame(parent_dir, posed_dir)
    return centre, frame, angle


def sculpt(rig, name: str, pose) -> np.ndarray:
    """The artist's sculpt for example ``name`` at ``pose``: the whole rig as psd shows it there (what
    ``psd pose --vertices`` writes), with each mesh the joint touches replaced by :func:`bunch` of its skinned shape
    (the artist sculpts the ideal shape, not on top of earlier examples' correctives) and, where the mesh is closed,
    :func:`keep_volume`.

    Returns
    -------
    (V, 3) float64 world positions, the rig's vertex order
    """
    part, side = joint_of(name), side_of(name)
    centre, frame, angle = stroke(rig, pose, part, side)
    out = rig.deform(pose, mode="psd").astype(np.float64)
    if angle == 0.0:
        return out
    ssd = rig.deform(pose, mode="ssd").astype(np.float64)
    triangles = rig.geometry.indices.reshape(-1, 3).astype(np.int64)
    for mesh, radius in JOINTS[part]["meshes"].items():
        piece = mesh_slice(rig, mesh.format(s=side))
        own = triangles[(triangles[:, 0] >= piece.start) & (triangles[:, 0] < piece.stop)] - piece.start
        moved = bunch(ssd[piece], centre, frame, angle, radius=radius)
        closed = is_closed(rig.geometry.positions[piece], own)
        out[piece] = keep_volume(ssd[piece], moved, own, centre, frame[0]) if closed else moved
    return out


# ------------------------------------------------------------------------------------------------ the rig
def normalise_weights(path: Path) -> list[str]:
    """Step 0: RobotExpressive's hands (meshes 12 and 13) store skin weights summing to up to 1.76; every loader
    renormalises them (psd with a WEIGHTS_RENORMALISED warning on each load, three.js's GLTFLoader silently), so the
    rig stores them renormalised: the same deformation, and no warning each time the bundled rig is opened."""
    from viewer.io.gltf_document import GltfDocument

    doc = GltfDocument(path)
    said = []
    for m, mesh in enumerate(doc.doc.get("meshes", [])):
        for k, prim in enumerate(mesh.get("primitives", [])):
            index = prim.get("attributes", {}).get("WEIGHTS_0")
            if index is None:
                continue
            weights = doc.read_floats(index)
            sums = weights.sum(axis=1, keepdims=True)
            off = (sums[:, 0] > 0) & (np.abs(sums[:, 0] - 1.0) > 1e-3)
            if not off.any():
                continue
            fixed = np.where(sums > 0, weights / np.where(sums > 0, sums, 1.0), weights).astype(np.float32)
            if not doc.overwrite_accessor(index, fixed):
                prim["attributes"]["WEIGHTS_0"] = doc.append_accessor(fixed)
            said.append(f"mesh {m} primitive {k}: {int(off.sum())} vertices' weights renormalised (worst sum "
                        f"{float(sums[off].max()):.4g})")
    if said:
        doc.save()
    return said


def add_axes(path: Path) -> list[str]:
    """Step 1: the six drivers, each named after its axes."""
    from viewer.io.gltf import load_scene

    scene = load_scene(str(path))
    said = []
    for part, spec in JOINTS.items():
        for side in SIDES:
            joint = skin_joint(scene, spec["joint"].format(s=side))
            name = f"{part}_{side}"
            if spec.get("swing"):
                said.append(axis_add(path, name, joint=joint, swing=True, twist_axis=TWIST_AXIS[side],
                                     minimum=spec["min"], maximum=spec["max"], driver=name))
            else:
                said.append(axis_add(path, name, joint=joint, rotation_axis=HINGE_AXIS, minimum=spec["min"],
                                     maximum=spec["max"], driver=name))
    return said


def check_rig(path: Path) -> None:
    """What the steps must have made: the six drivers, each example's mirror, the hinges' linear kernel (psd tune
    writes a setting only when it predicts left-out examples clearly better than zero)."""
    ps = load_rig(str(path)).pose_space
    drivers = [f"{part}_{side}" for part in JOINTS for side in SIDES]
    if sorted(d.name for d in ps.drivers) != sorted(drivers):
        raise SystemExit(f"make_robot: the drivers are {[d.name for d in ps.drivers]}, expected {drivers}")
    names = {e.name for e in ps.examples}
    missing = [n.replace("_L", "_R", 1) for n, _ in EXAMPLES if n.replace("_L", "_R", 1) not in names]
    if missing:
        raise SystemExit(f"make_robot: the mirror made no {', '.join(missing)}")
    for d in ps.drivers:
        if joint_of(d.name) in HINGES and d.solver.kernel != HINGE_KERNEL:
            raise SystemExit(f"make_robot: psd tune kept driver {d.name}'s {d.solver.kernel} kernel")


def build(out: Path = OUTPUT, *, source: Path = SOURCE, verbose: bool = True) -> list[str]:
    """Make the rig from ``source`` and write it to ``out`` (atomically). Returns what each edit said."""
    said: list[str] = []
    with tempfile.TemporaryDirectory(prefix="make_robot_") as folder:
        work = Path(folder) / "robot.glb"
        shutil.copyfile(source, work)
        said += normalise_weights(work)
        said += add_axes(work)
        for name, pose in EXAMPLES:
            path = Path(folder) / f"{name}.npy"
            np.save(path, sculpt(load_rig(str(work)), name, pose).astype(np.float32))
            said.append(example_add(work, name, pose, path))
        said.append(mirror(work, plane="x", warn=said.append))
        for part in HINGES:
            for side in SIDES:
                said.append(tune_text(work, kernels=[HINGE_KERNEL], write=True, driver=f"{part}_{side}")
                            .splitlines()[-1])
        check_rig(work)
        write_bytes_atomic(out, work.read_bytes())
    said = [line.replace(str(work), str(out)) for line in said]
    said.append(f"wrote {out}: {len(EXAMPLES)} examples and their mirrors in {len(JOINTS) * len(SIDES)} drivers, "
                f"{out.stat().st_size} bytes")
    if verbose:
        print("\n".join(said))
    return said


def report(path: Path = OUTPUT) -> str:
    """Each example's corrective (the most a vertex moves, and on which meshes) and each closed mesh's volume under
    SSD and PSD at its pose, relative to rest."""
    rig = load_rig(str(path))
    names = [rig.scene.nodes[n].name for n in rig.pose_space.meshes]
    triangles = rig.geometry.indices.reshape(-1, 3).astype(np.int64)
    rest = rig.deform({}, mode="ssd").astype(np.float64)
    lines = ["example            corrective (world units, max)   closed mesh: volume SSD / PSD vs rest"]
    for e in rig.pose_space.examples:
        pose = rig.example_pose(e.name)
        ssd, psd = (rig.deform(pose, mode=m).astype(np.float64) for m in ("ssd", "psd"))
        size = np.linalg.norm(psd - ssd, axis=1)
        cells, volumes = [], []
        for name, piece in zip(names, rig.parts.vertex_slices):
            if size[piece].max() == 0.0:
                continue
            cells.append(f"{name} {size[piece].max():.3f}")
            own = triangles[(triangles[:, 0] >= piece.start) & (triangles[:, 0] < piece.stop)] - piece.start
            if is_closed(rig.geometry.positions[piece], own):
                v0 = signed_volume(rest[piece], own)
                volumes.append(f"{name} {signed_volume(ssd[piece], own) / v0 - 1:+.3%} / "
                               f"{signed_volume(psd[piece], own) / v0 - 1:+.3%}")
        lines.append(f"{e.name:<18} {', '.join(cells):<32} {', '.join(volumes) or '-'}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=SOURCE, help="the RobotExpressive GLB (default %(default)s)")
    parser.add_argument("--output", type=Path, default=OUTPUT, help="where to write the rig (default %(default)s)")
    parser.add_argument("--report", action="store_true", help="print each example's corrective and volume change")
    args = parser.parse_args(argv)
    build(args.output, source=args.source)
    if args.report:
        print(report(args.output))
    return 0


if __name__ == "__main__":
    sys.exit(main())
