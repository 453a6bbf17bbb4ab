"""The authoring math against references written here, not by the code under test, through the ``psd`` command.

- ``psd pose --joint`` against linear blend skinning computed from the glTF JSON and binary chunk with numpy and
  scipy's ``Rotation`` (node TRS, skin = Σ w_j · World_j · IBM_j, the skinned mesh node's own transform ignored);
- ``psd mirror`` on a mesh built exactly symmetric about x (vertex map known by construction): the mirrored
  corrective, the mirrored sculpt reproduced at the mirrored pose, mirroring twice is the identity, unmatched
  vertices reported; and on RiggedFigure, whose seams duplicate vertices;
- ``psd tune`` against brute-force leave-one-out (scipy's ``RBFInterpolator`` refitted without each example);
- ``psd axis remove`` refused while an example uses the axis.
"""

from __future__ import annotations

import re
import shutil
import struct

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator
from scipy.spatial.transform import Rotation

from cli_fuzz import split_glb
from rig_factory import flat_pose_space
from viewer import paths
from viewer.commands.main import main
from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
FACE = paths.bundled_rig("face")
FLIP_X = np.array([-1.0, 1.0, 1.0])


# ------------------------------------------------------------------------------------------------ the command
def run(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def run_err(capsys, *argv) -> tuple[str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out, err


def refused(capsys, *argv) -> str:
    """The one ``psd: error:`` line of a refused command."""
    code = main([str(a) for a in argv])
    _, err = capsys.readouterr()
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("psd: error: "), err
    return lines[0]


# ------------------------------------------------------------------------------------------------ glTF by hand
COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_glb(path) -> tuple[dict, bytes]:
    doc, rest = split_glb(open(path, "rb").read())
    length, kind = struct.unpack_from("<I4s", rest, 0)
    assert kind == b"BIN\0" and len(doc["buffers"]) == 1
    return doc, rest[8:8 + length]


def accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    """An accessor as ``(count, width) float64`` (glTF 2.0 §3.6: byteStride, offsets, normalized integers; §3.6.3
    sparse accessors: zeros, or the bufferView's values, with the sparse values at the sparse indices)."""
    acc = doc["accessors"][index]
    dtype = np.dtype(COMPONENTS[acc["componentType"]]).newbyteorder("<")
    width = WIDTHS[acc["type"]]
    if "bufferView" in acc:
        view = doc["bufferViews"][acc["bufferView"]]
        stride = view.get("byteStride") or dtype.itemsize * width
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        raw = np.ndarray((acc["count"], width), dtype, buffer=blob, offset=start, strides=(stride, dtype.itemsize))
        out = raw.astype(np.float64)
    else:
        out = np.zeros((acc["count"], width))
    if "sparse" in acc:
        sp = acc["sparse"]
        iv, vv = doc["bufferViews"][sp["indices"]["bufferView"]], doc["bufferViews"][sp["values"]["bufferView"]]
        idtype = np.dtype(COMPONENTS[sp["indices"]["componentType"]]).newbyteorder("<")
        indices = np.frombuffer(blob, idtype, sp["count"], iv.get("byteOffset", 0) + sp["indices"].get("byteOffset", 0))
        values = np.frombuffer(blob, dtype, sp["count"] * width, vv.get("byteOffset", 0) +
                               sp["values"].get("byteOffset", 0)).reshape(-1, width)
        out[indices.astype(np.int64)] = values
    if acc.get("normalized"):
        out /= np.iinfo(dtype).max
    return out


def local_matrix(node: dict, rotation: Rotation | None = None) -> np.ndarray:
    if "matrix" in node:
        assert rotation is None
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    r = rotation if rotation is not None else Rotation.from_quat(node.get("rotation", [0, 0, 0, 1]))
    m[:3, :3] = r.as_matrix() * np.asarray(node.get("scale", [1, 1, 1]), np.float64)[None, :]  # T · R · S
    m[:3, 3] = node.get("translation", [0, 0, 0])
    return m


def world_matrices(doc: dict, rotations: dict[int, Rotation]) -> list[np.ndarray]:
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    cache: dict[int, np.ndarray] = {}

    def world(i: int) -> np.ndarray:
        if i not in cache:
            m = local_matrix(nodes[i], rotations.get(i))
            cache[i] = m if i not in parent else world(parent[i]) @ m
        return cache[i]

    return [world(i) for i in range(len(nodes))]


def euler_rotation(rest_quat, degrees, order: str = "ZYX") -> Rotation:
    """``--joint RX,RY,RZ``: q_rest · q_z(RZ) · q_y(RY) · q_x(RX), i.e. scipy's intrinsic 'ZYX' with the angles
    reversed (the same as extrinsic 'xyz'). ``order='XYZ'`` is the other reading, for contrast."""
    rx, ry, rz = degrees
    angles = [rz, ry, rx] if order == "ZYX" else [rx, ry, rz]
    return Rotation.from_quat(rest_quat) * Rotation.from_euler(order, angles, degrees=True)


def reference_lbs(path, joint_degrees: dict[str, tuple], *, order: str = "ZYX", apply_mesh_node: bool = False):
    """Positions of the skinned mesh with the named joints set by ``--joint`` semantics."""
    doc, blob = read_glb(path)
    names = {n.get("name"): i for i, n in enumerate(doc["nodes"])}
    rotations = {names[k]: euler_rotation(doc["nodes"][names[k]].get("rotation", [0, 0, 0, 1]), v, order)
                 for k, v in joint_degrees.items()}
    world = world_matrices(doc, rotations)
    mesh_node = next(i for i, n in enumerate(doc["nodes"]) if "mesh" in n and "skin" in n)
    skin = doc["skins"][doc["nodes"][mesh_node]["skin"]]
    ibm = accessor(doc, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    skin_matrices = np.stack([world[j] @ ibm[k] for k, j in enumerate(skin["joints"])])
    out = []
    for prim in doc["meshes"][doc["nodes"][mesh_node]["mesh"]]["primitives"]:
        a = prim["attributes"]
        p = accessor(doc, blob, a["POSITION"])
        joints = accessor(doc, blob, a["JOINTS_0"]).astype(np.int64)
        weights = accessor(doc, blob, a["WEIGHTS_0"])
        blended = np.einsum("vk,vkij->vij", weights, skin_matrices[joints])
        q = np.einsum("vij,vj->vi", blended, np.concatenate([p, np.ones((len(p), 1))], axis=1))
        if apply_mesh_node:  # what the glTF spec says NOT to do for a skinned mesh
            q = q @ world[mesh_node].T
        out.append(q[:, :3])
    return np.concatenate(out)


def example_target(path, example: str) -> np.ndarray:
    doc, blob = read_glb(path)
    mesh = doc["meshes"][doc["nodes"][flat_pose_space(doc)["mesh_node"]]["mesh"]]
    k = next(e["target"] for e in flat_pose_space(doc)["examples"] if e["name"] == example)
    return np.concatenate([accessor(doc, blob, p["targets"][k]["POSITION"]) for p in mesh["primitives"]])


def diagonal(points) -> float:
    return float(np.linalg.norm(np.ptp(np.asarray(points, np.float64), axis=0)))


def posed(capsys, tmp_path, rig, *options, name="posed.npy") -> np.ndarray:
    out = tmp_path / name
    run(capsys, "pose", rig, *options, "--vertices", out)
    return np.load(out).astype(np.float64)


# ------------------------------------------------------------------------------------------------ 1. --joint
def test_joint_convention_is_q_rest_qz_qy_qx():
    from viewer.core.posing import joint_rotation

    rx, ry, rz = 30.0, -20.0, 45.0
    ref = Rotation.from_euler("ZYX", [rz, ry, rx], degrees=True)
    assert np.allclose(ref.as_matrix(), Rotation.from_euler("xyz", [rx, ry, rz], degrees=True).as_matrix())
    composed = (Rotation.from_rotvec([0, 0, np.radians(rz)]) * Rotation.from_rotvec([0, np.radians(ry), 0])
                * Rotation.from_rotvec([np.radians(rx), 0, 0]))
    assert np.allclose(ref.as_matrix(), composed.as_matrix())
    rest = Rotation.from_euler("xyz", [10, 70, -35], degrees=True)
    got = Rotation.from_quat(joint_rotation(rest.as_quat(), (rx, ry, rz)))
    assert np.allclose(got.as_matrix(), (rest * ref).as_matrix(), atol=1e-12)
    # X applied first: a vector on the local x axis is only turned by RY and RZ
    assert np.allclose(ref.apply([1, 0, 0]), Rotation.from_euler("ZY", [rz, ry], degrees=True).apply([1, 0, 0]))


@pytest.mark.parametrize("joints", [
    {},
    {"leg_joint_L_2": (30.0, -20.0, 45.0)},
    {"leg_joint_L_1": (-15.0, 10.0, 25.0), "leg_joint_L_2": (30.0, -20.0, 45.0), "arm_joint_R_2": (-10.0, 25.0, 60.0)},
], ids=["rest", "one", "three"])
def test_pose_joint_equals_reference_skinning(tmp_path, capsys, joints):
    options = [x for k, v in joints.items() for x in ("--joint", f"{k}={','.join(f'{a:g}' for a in v)}")]
    got = posed(capsys, tmp_path, FIGURE, *options)
    ref = reference_lbs(FIGURE, joints)
    tol = 1e-5 * diagonal(ref)
    assert got.shape == ref.shape == (370, 3)
    assert np.abs(got - ref).max() <= tol
    if joints:  # the reference tells the conventions apart: the other Euler order, or the mesh node's transform
        assert np.abs(reference_lbs(FIGURE, joints, order="XYZ") - got).max() > 100 * tol
    assert np.abs(reference_lbs(FIGURE, joints, apply_mesh_node=True) - got).max() > 100 * tol


def test_psd_joints_prints_the_same_euler_convention(capsys):
    out = run(capsys, "joints", FIGURE)
    assert "X applied first: q = qz qy qx" in out
    doc, _ = read_glb(FIGURE)
    for i, node in enumerate(doc["nodes"]):
        m = re.search(rf"\[{i}\] {re.escape(node['name'])} .*= XYZ \(([^)]*)\) deg", out)
        assert m, node["name"]
        x, y, z = (float(s) for s in m.group(1).split(","))
        rest = Rotation.from_matrix(local_matrix(node)[:3, :3])  # Z_UP has a matrix (unit scale)
        # printed to 4 significant digits
        err = (euler_rotation([0, 0, 0, 1], (x, y, z)).inv() * rest).magnitude()
        assert np.degrees(err) < 0.1, (node["name"], err)


def test_joint_and_pose_on_the_same_joint(tmp_path, capsys):
    rig = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig)
    run(capsys, "axis", "add", rig, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "0,0,1",
        "--min", "0", "--max", "120")
    line = refused(capsys, "pose", rig, "--pose", "knee_L=30", "--joint", "leg_joint_L_2=10,0,0",
                   "--vertices", tmp_path / "no.npy")
    assert "knee_L" in line and "leg_joint_L_2" in line
    assert not (tmp_path / "no.npy").exists()
    # the axis is a rotation about the joint's local z after its rest rotation: --joint 0,0,30 by another name;
    # --joint on another joint in the same command is fine
    got = posed(capsys, tmp_path, rig, "--pose", "knee_L=30", "--joint", "arm_joint_R_2=-10,25,60")
    ref = reference_lbs(FIGURE, {"leg_joint_L_2": (0.0, 0.0, 30.0), "arm_joint_R_2": (-10.0, 25.0, 60.0)})
    assert np.abs(got - ref).max() <= 1e-5 * diagonal(ref)
    # --joint alone on the axis's joint: the axis is read back from it, the joint turns as given
    got = posed(capsys, tmp_path, rig, "--joint", "leg_joint_L_2=30,-20,45")
    ref = reference_lbs(FIGURE, {"leg_joint_L_2": (30.0, -20.0, 45.0)})
    assert np.abs(got - ref).max() <= 1e-5 * diagonal(ref)


# ------------------------------------------------------------------------------------------------ 2. mirror
PELVIS_HALF = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
PELVIS_X = np.concatenate([-PELVIS_HALF[::-1], [np.float32(0)], PELVIS_HALF])  # exactly symmetric
PELVIS_Y = np.array([0.05, 0.15], np.float32)
N_ALONG, N_AROUND = 11, 8


def write_legs_rig(path, *, perturb: int | None = None) -> dict:
    """A plain skinned glTF exactly symmetric about x: a pelvis strip (skinned to ``pelvis``) and two legs (tubes
    along −y, skinned to ``hip_joint_L/R`` and ``knee_joint_L/R``). The four leg joints have unrelated random rest
    rotations (the right ones are not the mirrors of the left), their world positions mirror. Returns the vertex
    blocks and the mirror map known by construction. ``perturb``: move that left-leg vertex 0.01 along x."""
    nx, ny = len(PELVIS_X), len(PELVIS_Y)
    px, py = np.meshgrid(PELVIS_X, PELVIS_Y, indexing="ij")
    pelvis = np.stack([px, py, np.zeros_like(px)], axis=-1).reshape(-1, 3).astype(np.float32)
    t = np.linspace(0.0, 1.0, N_ALONG)
    a = np.linspace(0.0, 2 * np.pi, N_AROUND, endpoint=False)
    tt, aa = np.meshgrid(t, a, indexing="ij")
    left = np.stack([0.3 + 0.08 * np.cos(aa), -tt, 0.08 * np.sin(aa)], axis=-1).reshape(-1, 3).astype(np.float32)
    right = left * np.array([-1, 1, 1], np.float32)
    P, L = len(pelvis), len(left)
    positions = np.concatenate([pelvis, left, right])
    if perturb is not None:
        positions[P + perturb, 0] += np.float32(0.01)

    tris = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            p0, p1, p2, p3 = i * ny + j, (i + 1) * ny + j, i * ny + j + 1, (i + 1) * ny + j + 1
            tris += [(p0, p1, p2), (p2, p1, p3)]
    for base, flip in ((P, False), (P + L, True)):
        for i in range(N_ALONG - 1):
            for j in range(N_AROUND):
                p0, p1 = base + i * N_AROUND + j, base + i * N_AROUND + (j + 1) % N_AROUND
                p2, p3 = p0 + N_AROUND, p1 + N_AROUND
                for tri in ((p0, p2, p1), (p1, p2, p3)):
                    tris.append(tri[::-1] if flip else tri)
    indices = np.asarray(tris, np.uint32).reshape(-1)

    t_leg = -left[:, 1].astype(np.float64)
    w_knee = np.clip((t_leg - 0.35) / 0.3, 0.0, 1.0)
    w_leg = np.stack([1.0 - w_knee, w_knee, np.zeros_like(w_knee), np.zeros_like(w_knee)], axis=-1)
    weights = np.concatenate([np.tile([1.0, 0, 0, 0], (P, 1)), w_leg, w_leg]).astype(np.float32)
    joints = np.concatenate([np.zeros((P, 4)), np.tile([1, 2, 0, 0], (L, 1)),
                             np.tile([3, 4, 0, 0], (L, 1))]).astype(np.uint16)

    # world rest transforms of the skin joints [pelvis, hip_L, knee_L, hip_R, knee_R]
    spin = Rotation.random(4, random_state=11)
    rots = [Rotation.identity()] + [spin[k] for k in range(4)]
    where = [(0, 0.1, 0), (0.3, 0, 0), (0.3, -0.5, 0), (-0.3, 0, 0), (-0.3, -0.5, 0)]
    world = []
    for r, p in zip(rots, where):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r.as_matrix(), p
        world.append(m)
    parents = [None, 0, 1, 0, 3]
    names = ["pelvis", "hip_joint_L", "knee_joint_L", "hip_joint_R", "knee_joint_R"]
    children = {0: [2, 4], 1: [3], 3: [5]}  # node index = skin index + 1
    nodes = [{"name": "body", "mesh": 0, "skin": 0}]
    for k, name in enumerate(names):
        local = world[k] if parents[k] is None else np.linalg.inv(world[parents[k]]) @ world[k]
        node = {"name": name, "translation": [float(x) for x in local[:3, 3]],
                "rotation": [float(x) for x in Rotation.from_matrix(local[:3, :3]).as_quat()]}
        if k in children:
            node["children"] = children[k]
        nodes.append(node)
    nodes.append({"name": "rig", "children": [0, 1]})

    b = GltfBuilder(generator="psd-viewer tests (symmetric legs)")
    pos = b.add_accessor(positions, target=ARRAY_BUFFER)
    idx = b.add_accessor(indices, target=ELEMENT_ARRAY_BUFFER)
    jnt = b.add_accessor(joints, target=ARRAY_BUFFER)
    wgt = b.add_accessor(weights, target=ARRAY_BUFFER)
    ibm = b.add_accessor(np.stack([np.linalg.inv(m) for m in world]), matrix=True)
    b.json["nodes"] = nodes
    b.json["skins"] = [{"joints": [1, 2, 3, 4, 5], "inverseBindMatrices": ibm, "skeleton": 1}]
    b.json["meshes"] = [{"name": "legs", "primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": jnt,
                                                                        "WEIGHTS_0": wgt}, "indices": idx}]}]
    b.json["scenes"] = [{"nodes": [6]}]
    b.json["scene"] = 0
    b.write(path)

    mirror = np.empty(P + 2 * L, np.int64)
    grid = np.arange(P).reshape(nx, ny)
    mirror[:P] = grid[::-1].reshape(-1)  # (ix, iy) <-> (nx - 1 - ix, iy)
    mirror[P:P + L] = np.arange(P + L, P + 2 * L)
    mirror[P + L:] = np.arange(P, P + L)
    return {"positions": positions.astype(np.float64), "mirror": mirror, "pelvis": P, "leg": L}


def left_bump(info) -> np.ndarray:
    """A sculpted bulge around the left knee, with a component along x (that the mirror must negate)."""
    p = info["positions"]
    out = np.zeros_like(p)
    sl = slice(info["pelvis"], info["pelvis"] + info["leg"])
    out[sl] = 0.03 * np.exp(-((p[sl, 1] + 0.5) / 0.15) ** 2)[:, None] * np.array([0.6, 0.3, 1.0])
    return out


KNEE_AXIS = ("--joint", "knee_joint_L", "--rotation-axis", "1,0.5,0.25", "--min", "0", "--max", "120")


def make_left_examples(tmp_path, capsys, rig, info, angles=(45, 90)) -> dict[int, np.ndarray]:
    run(capsys, "axis", "add", rig, "knee_L", *KNEE_AXIS)
    sculpts = {}
    for angle in angles:
        sculpt = posed(capsys, tmp_path, rig, "--pose", f"knee_L={angle}") + (angle / 90) * left_bump(info)
        np.save(tmp_path / f"sculpt_{angle}.npy", sculpt)
        run(capsys, "example", "add", rig, f"knee_L_{angle}", "--pose", f"knee_L={angle}",
            "--sculpt", tmp_path / f"sculpt_{angle}.npy")
        sculpts[angle] = sculpt
    return sculpts


def test_mirror_on_an_exactly_symmetric_rig(tmp_path, capsys):
    from viewer.core import symmetry

    rig = tmp_path / "legs.glb"
    info = write_legs_rig(rig)
    mirror = info["mirror"]
    assert np.array_equal(info["positions"][mirror], info["positions"] * FLIP_X)  # the construction
    assert np.array_equal(mirror[mirror], np.arange(len(mirror)))
    sculpts = make_left_examples(tmp_path, capsys, rig, info)
    left_targets = {a: example_target(rig, f"knee_L_{a}") for a in sculpts}

    out, err = run_err(capsys, "mirror", rig)
    assert "mirrored knee_R_45, knee_R_90" in out and "warning" not in err
    doc, _ = read_glb(rig)
    psd = flat_pose_space(doc)
    axes = {a["name"]: a for a in psd["axes"]}
    assert axes["knee_R"]["joint"] == 5 and (axes["knee_R"]["min"], axes["knee_R"]["max"]) == (0, 120)
    assert {e["name"]: e["pose"] for e in psd["examples"]} == {
        "knee_L_45": {"knee_L": 45}, "knee_L_90": {"knee_L": 90}, "knee_R_45": {"knee_R": 45},
        "knee_R_90": {"knee_R": 90}}

    # the code's vertex map is the one known by construction, an involution
    code_map, unmatched = symmetry.symmetry_map(info["positions"].astype(np.float32), "x")
    assert unmatched == 0 and np.array_equal(code_map, mirror)
    diag = diagonal(info["positions"])
    worst = {}
    for angle, sculpt in sculpts.items():
        # (a) the mirrored corrective is the left one moved through the map, x negated
        right = example_target(rig, f"knee_R_{angle}")
        assert np.abs(left_targets[angle]).max() > 0.01
        assert np.abs(right - left_targets[angle][mirror] * FLIP_X).max() <= 1e-7
        # the joint axis mirrors: skinning alone at the right pose is the left pose reflected
        ssd_left = posed(capsys, tmp_path, rig, "--pose", f"knee_L={angle}", "--mode", "ssd")
        ssd_right = posed(capsys, tmp_path, rig, "--pose", f"knee_R={angle}", "--mode", "ssd")
        assert np.abs(ssd_left - ssd_right).max() > 0.1 * diag  # the knees really bend
        assert np.abs(ssd_right[mirror] - ssd_left * FLIP_X).max() <= 1e-5 * diag
        # (b) PSD at the mirrored pose reproduces the mirrored sculpt
        got = posed(capsys, tmp_path, rig, "--pose", f"knee_R={angle}")
        worst[angle] = np.abs(got[mirror] - sculpt * FLIP_X).max() / diag
        assert worst[angle] <= 1e-5, worst
        assert np.abs(posed(capsys, tmp_path, rig, "--pose", f"knee_L={angle}") - sculpt).max() <= 1e-5 * diag

    # (c) mirroring again adds nothing and leaves the file as it is
    before = rig.read_bytes()
    out = run(capsys, "mirror", rig)
    assert out.startswith("nothing to mirror") and "mirrors exist already" in out
    assert "knee_R_45" in out and "knee_L_90" in out
    assert rig.read_bytes() == before
    # the math twice is the identity
    for angle in sculpts:
        twice = symmetry.mirror_deltas(symmetry.mirror_deltas(left_targets[angle], code_map, "x"), code_map, "x")
        assert np.array_equal(twice, left_targets[angle])
    # and through the file: the left example removed, mirroring the right one back gives it again
    run(capsys, "example", "remove", rig, "knee_L_90")
    out = run(capsys, "mirror", rig)
    assert "mirrored knee_L_90" in out
    assert np.abs(example_target(rig, "knee_L_90") - left_targets[90]).max() == 0.0
    assert [a["name"] for a in flat_pose_space(read_glb(rig)[0])["axes"]] == ["knee_L", "knee_R"]


def test_mirror_reports_unmatched_vertices(tmp_path, capsys):
    rig = tmp_path / "legs.glb"
    info = write_legs_rig(rig, perturb=43)  # ring 5 of the left leg: at the knee
    moved = info["pelvis"] + 43
    partner = info["mirror"][moved]
    run(capsys, "axis", "add", rig, "knee_L", *KNEE_AXIS)
    np.save(tmp_path / "sculpt.npy", info["positions"] + left_bump(info))
    run(capsys, "example", "add", rig, "knee_L_90", "--pose", "knee_L=90", "--sculpt", tmp_path / "sculpt.npy",
        "--space", "rest")
    out, err = run_err(capsys, "mirror", rig)
    v = len(info["positions"])
    assert (f"psd: warning: 2 of {v} vertices have no mirror vertex within 0.0001 of the bounding-box diagonal; "
            "they read the deltas at their mirror position on the other side's surface") in err
    assert "mirrored knee_R_90" in out
    left = example_target(rig, "knee_L_90")
    right = example_target(rig, "knee_R_90")
    assert np.abs(left[moved]).max() > 1e-3
    # the partner of the moved vertex reads the left surface near it: the bump there (smooth along y, constant
    # around the ring) is the moved vertex's own delta, interpolated
    assert np.abs(right[partner] - left[moved] * FLIP_X).max() <= 0.02 * np.abs(left[moved]).max()
    assert np.abs(right[moved]).max() == 0.0  # it reads the right leg, which has no delta
    ok = np.setdiff1d(np.arange(v), [moved, partner])
    assert np.abs(right[info["mirror"][ok]] - left[ok] * FLIP_X).max() <= 1e-7


def test_a_vertex_with_no_mirror_vertex_reads_the_mirror_surface_exactly_for_a_linear_field():
    """A flat mesh, its right half re-sampled (jittered in the plane, another triangulation): barycentric reading
    of a linear delta field at a point of the surface is exact, so each right vertex gets the mirror of the field at
    its mirror position; a vertex lifted off the plane by more than the surface tolerance gets nothing."""
    from scipy.spatial import Delaunay

    from viewer.core import symmetry

    rng = np.random.default_rng(4)
    left = np.stack(np.meshgrid(np.linspace(-1.0, -0.05, 12), np.linspace(0.0, 1.0, 12)), -1).reshape(-1, 2)
    right = rng.uniform([0.1, 0.05], [0.9, 0.95], (60, 2))  # inside the reflected left square
    flat = np.concatenate([left, right])
    points = np.c_[flat, np.zeros(len(flat))]
    points[-1, 2] = 0.2  # lifted: ~14% of the diagonal off the plane
    tris = Delaunay(left).simplices  # the left half's own triangulation
    a, b = np.array([[0.3, -0.2, 0.1], [0.05, 0.4, -0.3], [0.2, 0.1, 0.5]]), np.array([0.01, -0.02, 0.03])
    field = np.zeros_like(points)
    field[:len(left)] = points[:len(left)] @ a.T + b
    diagonal = symmetry.bbox_diagonal(points)
    found = symmetry.mirror_weights(points[len(left):], points[:len(left)], tris, "x",
                                    symmetry.MATCH_TOLERANCE * diagonal, symmetry.SURFACE_TOLERANCE * diagonal)
    assert (found.exact, found.surface, found.unmatched) == (0, 59, 1)
    weights = found.matrix.toarray()
    assert np.allclose(weights[:-1].sum(axis=1), 1.0) and (weights >= -1e-12).all() and not weights[-1].any()
    got = symmetry.reflect(found.matrix @ field[:len(left)], "x")
    expected = symmetry.reflect(symmetry.reflect(points[len(left):], "x") @ a.T + b, "x")
    assert np.abs(got[:-1] - expected[:-1]).max() <= 1e-12
    # a vertex-exact mirror stays a single weight of one
    exact = symmetry.mirror_weights(symmetry.reflect(points[:5], "x"), points[:len(left)], tris, "x", 1e-9, 1e-2)
    assert exact.exact == 5 and np.array_equal(exact.matrix.toarray()[:, :5], np.eye(5))


def test_mirrored_deltas_through_rest_frames_are_reflected_in_the_space_the_frames_map_to():
    """Meshes stored in frames that are not mirror images: vertex ``i`` gets ``F_i⁻¹ reflect(F_m d_m)``: the world
    displacement of its mirror, reflected, carried back into its own frame (a collapsed frame reads zero)."""
    from viewer.core import symmetry

    rng = np.random.default_rng(7)
    frames = Rotation.random(6, random_state=3).as_matrix() * rng.uniform(0.01, 100.0, (6, 1, 1))
    frames[5] = 0.0
    deltas = rng.normal(size=(6, 3))
    mapping = np.array([3, 4, -1, 0, 1, 2])
    out = symmetry.mirror_deltas(deltas, mapping, "x", frames=frames)
    for i, m in enumerate(mapping):
        want = np.zeros(3) if m < 0 or i == 5 else symmetry.reflect(frames[m] @ deltas[m], "x")
        assert np.allclose(frames[i] @ out[i], want, rtol=1e-12, atol=1e-12) and (i != 5 or not out[i].any())


def test_mirror_maps_each_mesh_onto_its_mirror_named_mesh_only():
    """RobotExpressive stores every part near its own origin: Shoulder.L and Shoulder.R are the same shape in the
    same stored place, each symmetric by itself. The map takes each mesh to its partner by name (Shoulder.L onto
    Shoulder.R), an unsided one (Torso) onto itself, never across meshes; a delta on Shoulder.L mirrors onto
    Shoulder.R whole, none of it back onto Shoulder.L."""
    from viewer.authoring.mirroring import VertexMirror
    from viewer.core import symmetry
    from viewer.io.rigs import load_rig

    rig = load_rig(paths.bundled_rig("robot"))
    vm = VertexMirror(rig, "x", symmetry.mirror_name)
    names = [rig.scene.nodes[n].name for n in rig.pose_space.meshes]
    owner = np.zeros(rig.vertex_count, np.int64)
    for k, piece in enumerate(vm.pieces):
        owner[piece] = k
    coo = vm.matrix.tocoo()
    for row, col in zip(coo.row, coo.col):
        assert names[owner[col]] == symmetry.mirror_name(names[owner[row]]), (names[owner[row]], names[owner[col]])
    left, right = vm.pieces[names.index("Shoulder.L")], vm.pieces[names.index("Shoulder.R")]
    delta = np.zeros((rig.vertex_count, 3))
    delta[left] = rig.geometry.positions[left] * 0.1 + [0.001, 0.002, 0.0]
    mirrored = vm.deltas(delta)
    assert not mirrored[left].any() and np.abs(mirrored).max() > 0
    moved = np.flatnonzero(np.abs(mirrored).max(axis=1) > 0)
    assert moved.min() >= right.start and moved.max() < right.stop


def test_mirror_on_a_mesh_with_seam_duplicates(tmp_path, capsys):
    """RiggedFigure is symmetric about x (in its mesh space) but its seams duplicate vertices (370 vertices, 130
    positions): every copy of a right vertex must get the mirrored delta, not only the one the map picked."""
    from viewer.core import symmetry

    rig = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig)
    run(capsys, "axis", "add", rig, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "0,0,1",
        "--min", "0", "--max", "120")
    pose = posed(capsys, tmp_path, rig, "--pose", "knee_L=90")
    doc, blob = read_glb(FIGURE)
    rest = accessor(doc, blob, doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    sculpt = pose.copy()
    sculpt[:, 2] += 0.02 * np.exp(-((pose[:, 1] - 0.25) / 0.1) ** 2) * (rest[:, 0] > 0)
    np.save(tmp_path / "sculpt.npy", sculpt)
    run(capsys, "example", "add", rig, "knee_L_90", "--pose", "knee_L=90", "--sculpt", tmp_path / "sculpt.npy")
    out, err = run_err(capsys, "mirror", rig)
    assert "mirrored knee_R_90" in out and "no mirror vertex" not in err
    axes = {a["name"]: a for a in flat_pose_space(read_glb(rig)[0])["axes"]}
    assert doc["nodes"][axes["knee_R"]["joint"]]["name"] == "leg_joint_R_2"

    # the reference map: every vertex at exactly the reflected position
    keys = [tuple(p) for p in rest]
    at: dict[tuple, list[int]] = {}
    for v, k in enumerate(keys):
        at.setdefault(k, []).append(v)
    assert len(at) == 130
    mirrors = [at[tuple(p * FLIP_X)] for p in rest]  # KeyError: not symmetric
    left, right = example_target(rig, "knee_L_90"), example_target(rig, "knee_R_90")
    assert np.abs(left).max() > 0.01
    for v, copies in enumerate(mirrors):
        # a sculpt moves copies together (inverse skinning in float32: to ~1e-7)
        assert np.abs(left[copies] - left[copies[0]]).max() <= 1e-6
        assert np.abs(right[v] - left[copies[0]] * FLIP_X).max() <= 1e-6, v
    # the map twice lands on the same position (maybe another copy); the deltas twice are the original
    code_map, unmatched = symmetry.symmetry_map(rest, "x")
    assert unmatched == 0 and np.array_equal(rest[code_map[code_map]], rest)
    assert not np.array_equal(code_map[code_map], np.arange(len(rest)))  # copies: not an involution of indices
    twice = symmetry.mirror_deltas(symmetry.mirror_deltas(left, code_map, "x"), code_map, "x")
    assert np.abs(twice - left).max() <= 1e-6


# ------------------------------------------------------------------------------------------------ 3. tune
SCIPY_KERNEL = {"gaussian": "gaussian", "linear": "linear", "thin_plate": "thin_plate_spline",
                "multiquadric": "multiquadric", "inverse_multiquadric": "inverse_multiquadric", "cubic": "cubic"}


def scipy_rbf(centers, values, kernel: str, sigma: float | None, smoothing: float, degree: int) -> RBFInterpolator:
    """Our kernel, σ, λ and polynomial as scipy's RBFInterpolator (same interpolant). Ours: ψ + s·λ·I with s the
    kernel's definiteness sign. gaussian exp(−r²/2σ²) = scipy's with ε = 1/(σ√2); linear r = −(scipy's −r),
    s = −1, so scipy's λ is ours; thin plate and cubic are scipy's; multiquadric √(r²+σ²) = −σ·(scipy's
    −√(1+(εr)²)) with ε = 1/σ, s = −1: scipy's λ is λ/σ; inverse multiquadric = scipy's / σ: scipy's λ is σλ."""
    eps, lam = 1.0, smoothing
    if kernel == "gaussian":
        eps = 1.0 / (sigma * np.sqrt(2.0))
    elif kernel == "multiquadric":
        eps, lam = 1.0 / sigma, smoothing / sigma
    elif kernel == "inverse_multiquadric":
        eps, lam = 1.0 / sigma, smoothing * sigma
    return RBFInterpolator(centers, values, kernel=SCIPY_KERNEL[kernel], epsilon=eps, smoothing=lam, degree=degree)


def brute_force_loo(centers, values, kernel, sigma, smoothing, degree) -> np.ndarray:
    """Σ over the columns of the squared error of predicting each example from the others, ``(N,)``."""
    out = np.empty(len(centers))
    for k in range(len(centers)):
        keep = np.arange(len(centers)) != k
        fit = scipy_rbf(centers[keep], values[keep], kernel, sigma, smoothing, degree)
        out[k] = float(np.sum((values[k] - fit(centers[k:k + 1])[0]) ** 2))
    return out


def face_examples():
    """The face rig's emotion examples (the driver of ``valence``) as the solve should see them, from the JSON:
    u = (value − default)/(max − min) over that driver's axes, the default pose first as a zero example (no example
    sits there), deltas flattened over every coordinate of every deformed mesh (an example's targets concatenated in
    the order of ``meshes``, zero where it has none)."""
    doc, blob = read_glb(FACE)
    psd = flat_pose_space(doc)
    driver = psd["driver_of"].get("valence", "pose")
    axes = [a for a in psd["axes"] if psd["driver_of"].get(a["name"], "pose") == driver]
    raw = doc["extras"]["psd"]
    mesh_nodes = [m["node"] for m in raw["meshes"]] if "meshes" in raw else [psd["mesh_node"]]
    meshes = [doc["meshes"][doc["nodes"][n]["mesh"]] for n in mesh_nodes]
    sizes = [sum(doc["accessors"][p["attributes"]["POSITION"]]["count"] for p in mesh["primitives"]) * 3
             for mesh in meshes]
    names, centers, values = [], [], []
    for e in psd["examples"]:
        if psd["driver_of"].get(e["name"], "pose") != driver:
            continue
        names.append(e["name"])
        centers.append([(e["pose"].get(a["name"], a.get("default", 0.0)) - a.get("default", 0.0))
                        / (a["max"] - a["min"]) for a in axes])
        parts = [np.zeros(n) for n in sizes]
        for m, t in e["targets"]:
            parts[m] = np.concatenate([accessor(doc, blob, p["targets"][t]["POSITION"])
                                       for p in meshes[m]["primitives"]]).reshape(-1)
        values.append(np.concatenate(parts))
    assert np.min(np.linalg.norm(centers, axis=1)) > 1e-3
    names = ["(default pose)"] + names
    centers = np.vstack([np.zeros((1, len(axes))), centers])
    values = np.vstack([np.zeros((1, len(values[0]))), values])
    return names, centers, values, driver


def parse_tune(text: str):
    """``{(kernel, sigma label, smoothing): value}``, the best line's fields, and the per-example list."""
    from viewer.core.tuning import SMOOTHINGS

    table, kernel = {}, None
    for line in text.splitlines():
        m = re.match(r"^(\w+) \(polynomial (-?\d)\):$", line)
        if m:
            kernel = m.group(1)
            continue
        m = re.match(r"^  (\S+)\s+((?:\s*(?:refused|-|[\d.e+-]+)){4})(?:\s+\(.*\))?$", line)
        if kernel and m and m.group(1) != "sigma":
            cells = m.group(2).split()
            for s, c in zip(SMOOTHINGS, cells):
                table[(kernel, m.group(1), s)] = float(c) if c not in ("refused", "-") else None
    best = re.search(r"^lowest: kernel (\w+), sigma (\S+), smoothing (\S+), polynomial (-?\d): LOO RMS (\S+) "
                     r"\(condition", text, re.M)
    tail = text.split("worst first:\n", 1)[1]
    per_example = [(m.group(1), float(m.group(2))) for m in re.finditer(r"^  (.+): (\S+)$", tail, re.M)]
    return table, best, per_example


@pytest.fixture(scope="module")
def face():
    from viewer.core.solve import basis_examples, example_gram
    from viewer.core.tuning import tune
    from viewer.io.rigs import load_rig

    names, centers, values, driver = face_examples()
    rig = load_rig(str(FACE))
    space = rig.pose_space.driver_space([d.name for d in rig.pose_space.drivers].index(driver))
    code_centers, code_names, targets = basis_examples(space)
    assert code_names == names and np.allclose(code_centers, centers, atol=1e-12)
    gram, m = example_gram(rig.geometry, targets)
    assert m == values.shape[1]
    lo, hi = space.box()
    box = (np.minimum(lo, centers.min(axis=0)), np.maximum(hi, centers.max(axis=0)))
    return {"names": names, "centers": centers, "values": values, "driver": ["--driver", driver],
            "result": tune(code_centers, code_names, gram, m, box=box),
            "linear": tune(code_centers, code_names, gram, m, kernels=["linear"], box=box)}


def pick(rows, kernel, sigma_index, smoothing):
    cells = [r for r in rows if r.kernel == kernel and r.smoothing == smoothing]
    sigmas = sorted({r.sigma for r in cells}, key=lambda s: -1 if s is None else s)
    return next(r for r in cells if r.sigma == sigmas[sigma_index])


SETTINGS = [("gaussian", 12, 0.0), ("gaussian", 18, 1e-4), ("linear", 0, 0.0), ("linear", 0, 1e-2),
            ("thin_plate", 0, 0.0), ("multiquadric", 14, 1e-2), ("inverse_multiquadric", 10, 1e-6)]


def test_tune_rows_equal_brute_force_leave_one_out(face, capsys):
    n, m = face["values"].shape
    text = run(capsys, "tune", FACE, *face["driver"])
    table, best, _ = parse_tune(text)
    assert f"of {n} examples (with the default pose)" in text
    for kernel, sigma_index, smoothing in SETTINGS:
        row = pick(face["result"].rows, kernel, sigma_index, smoothing)
        assert row.refused is None
        brute = np.sqrt(brute_force_loo(face["centers"], face["values"], kernel, row.sigma, smoothing,
                                        row.polynomial).sum() / (n * m))
        assert row.loo_rms == pytest.approx(brute, rel=1e-5), (kernel, row.sigma, smoothing)
        label = "-" if row.sigma is None else f"{row.sigma:.4g}"
        assert table[(kernel, label, smoothing)] == pytest.approx(brute, rel=1e-3)
    # the best setting: the smallest error in the table, and its error by brute force
    b = face["result"].best
    accepted = [r.loo_rms for r in face["result"].rows if r.refused is None]
    assert b.loo_rms == min(accepted)
    assert best.group(1) == b.kernel and float(best.group(5)) == pytest.approx(b.loo_rms, rel=1e-3)
    brute = np.sqrt(brute_force_loo(face["centers"], face["values"], b.kernel, b.sigma, b.smoothing,
                                    b.polynomial).sum() / (n * m))
    assert b.loo_rms == pytest.approx(brute, rel=1e-5)


def test_tune_per_example_errors_worst_first(face, capsys):
    n, m = face["values"].shape
    text = run(capsys, "tune", FACE, "--kernel", "linear", *face["driver"])
    table, best, per_example = parse_tune(text)
    assert {k[0] for k in table} == {"linear"}
    b = face["linear"].best
    assert (best.group(1), float(best.group(3)), int(best.group(4))) == ("linear", b.smoothing, b.polynomial)
    brute = np.sqrt(brute_force_loo(face["centers"], face["values"], "linear", None, b.smoothing, b.polynomial) / m)
    order = [face["names"][k] for k in np.argsort(-brute)]
    assert [name for name, _ in per_example] == order
    assert [name for name, _ in face["linear"].per_example] == order
    for name, value in per_example:
        assert value == pytest.approx(brute[face["names"].index(name)], rel=1e-3), name
    for name, value in face["linear"].per_example:
        assert value == pytest.approx(brute[face["names"].index(name)], rel=1e-5), name
    # and at the best setting over every kernel
    b = face["result"].best
    brute = np.sqrt(brute_force_loo(face["centers"], face["values"], b.kernel, b.sigma, b.smoothing,
                                    b.polynomial) / m)
    assert [name for name, _ in face["result"].per_example] == [face["names"][k] for k in np.argsort(-brute)]
    assert np.allclose([v for _, v in face["result"].per_example], np.sort(brute)[::-1], rtol=1e-5)


def test_tune_write_keeps_the_setting_when_no_setting_beats_predicting_zero(face, tmp_path, capsys):
    """On the face no setting predicts a left-out expression better than zero (the deltas' own RMS): tune says so
    and --write leaves the file alone."""
    rig = tmp_path / "face.glb"
    shutil.copy(FACE, rig)
    n, m = face["values"].shape
    zero = float(np.sqrt((face["values"] ** 2).sum() / (n * m)))
    assert face["result"].zero_rms == pytest.approx(zero, rel=1e-6)  # float32 deltas, float64 Gram
    assert face["result"].best.loo_rms >= 0.95 * zero and not face["result"].informative
    text = run(capsys, "tune", rig, "--write", *face["driver"])
    assert "nothing written" in text and "better than zero" in text
    assert rig.read_bytes() == FACE.read_bytes()


def test_tune_write_stores_the_best_setting_only(tmp_path, capsys):
    """A rig whose correctives grow smoothly with the bend: the others predict a left-out example well, and
    --write stores the best setting and nothing else."""
    from rig_factory import chain_mesh, write_chain_rig

    rig = tmp_path / "chain.glb"
    positions = chain_mesh()[0]
    shape = 0.05 * np.sin(3 * positions[:, :1] + np.array([0.0, 1.0, 2.0]))
    angles = (20, 40, 60, 80, 100, 120)
    write_chain_rig(rig, examples=[(f"bend_{a}", {"bend": float(a)}) for a in angles],
                    targets=np.array([(a / 120) ** 2 * shape for a in angles], np.float32))
    before, before_bin = read_glb(rig)
    text = run(capsys, "tune", rig, "--write")
    assert "extras.psd.solver" in text.splitlines()[-1]
    _, lowest, _ = parse_tune(text)
    best = re.search(r"^best: kernel (\w+), sigma (\S+), smoothing (\S+), polynomial (-?\d)$", text, re.M)
    assert best and best.group(1) == lowest.group(1)
    zero = float(re.search(r"predicting zero \(no interpolation\): LOO RMS (\S+)", text).group(1))
    assert float(lowest.group(5)) < 0.5 * zero
    after, after_bin = read_glb(rig)
    solver = flat_pose_space(after)["solver"]
    assert solver["kernel"] == best.group(1) and solver["smoothing"] == pytest.approx(float(best.group(3)))
    assert solver["polynomial"] == int(best.group(4)) and solver["method"] == "rbf"
    assert solver["weighted"] == flat_pose_space(before)["solver"]["weighted"]
    if best.group(2) != "-":
        assert solver["sigma"] == pytest.approx(float(best.group(2)), rel=1e-3)
    del after["extras"]["psd"]["solver"], before["extras"]["psd"]["solver"]
    assert after["scenes"][0].pop("extras")["psd"]["version"] == 2  # the scene's copy (Blender keeps it)
    assert after == before and after_bin == before_bin
    # the written file solves with it and reports the same lowest setting
    _, again, _ = parse_tune(run(capsys, "tune", rig))
    assert again.group(1) == best.group(1)


# ------------------------------------------------------------------------------------------------ 4. axis remove
def test_axis_remove_refused_while_an_example_uses_it(tmp_path, capsys):
    rig = tmp_path / "legs.glb"
    info = write_legs_rig(rig)
    make_left_examples(tmp_path, capsys, rig, info, angles=(90,))
    run(capsys, "axis", "add", rig, "spare", "--min", "-1", "--max", "1")
    before = rig.read_bytes()
    line = refused(capsys, "axis", "remove", rig, "knee_L")
    assert "knee_L" in line and "knee_L_90" in line
    assert rig.read_bytes() == before
    run(capsys, "axis", "remove", rig, "spare")  # an unused axis goes at once
    run(capsys, "example", "remove", rig, "knee_L_90")
    run(capsys, "axis", "remove", rig, "knee_L")
    doc, _ = read_glb(rig)
    assert flat_pose_space(doc)["axes"] == [] and flat_pose_space(doc)["examples"] == []
    assert "targets" not in doc["meshes"][0]["primitives"][0]
    # the bundled face: every example uses valence, the message names them
    line = refused(capsys, "axis", "remove", FACE, "valence")
    for name in ("anger", "disgust", "fear", "joy", "sadness", "surprise"):
        assert name in line
