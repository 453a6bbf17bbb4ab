"""Mesh sequences for ``psd fit``: the readers (``viewer.io.sequences``) and the sequences the fit tests make from
the bundled assets (never from shared data): the arm swept through its pose space (skinning only, or with its
pose-space bulge), RiggedFigure's walk with a bulge that follows the knee and a belly jiggle, rigid pieces."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from viewer.errors import PsdError
from viewer.io.sculpts import write_obj
from viewer.io.sequences import natural_key, read_sequence

ASSETS = Path(__file__).resolve().parent.parent / "assets"
ARM = ASSETS / "rigs" / "arm.glb"
FIGURE = ASSETS / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
ROBOT = ASSETS / "samples" / "RobotExpressive" / "RobotExpressive.glb"
FACE = ASSETS / "rigs" / "face.glb"
FIGURE_KNEE = "leg_joint_L_2"
FIGURE_FPS = 24.0


# ------------------------------------------------------------------------------------------------ the sequences
@functools.lru_cache(maxsize=None)
def _rig(path: Path, whole_scene: bool = False):
    from viewer.io.rigs import load_rig

    return load_rig(path, whole_scene=whole_scene)


def arm_poses(frames: int) -> list[dict]:
    """A continuous sweep of the arm's elbow (0..150°) and twist (±40°)."""
    k = np.arange(frames)
    return [{"elbow": float(75 + 70 * np.sin(2 * np.pi * 1.3 * i / frames)),
             "twist": float(40 * np.sin(2 * np.pi * 0.7 * i / frames + 0.5))} for i in k]


def arm_sequence(frames: int = 40, *, mode: str = "psd") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bundled arm through :func:`arm_poses`: ``mode="ssd"`` is linear blend skinning of known bones (3 joints,
    smooth weights), ``"psd"`` adds its pose-space bulge at the elbow. Returns frames (F, V, 3), rest (V, 3),
    triangles (T, 3)."""
    rig = _rig(ARM)
    seq = np.stack([rig.deform(pose=p, mode=mode) for p in arm_poses(frames)]).astype(np.float64)
    return seq, np.asarray(rig.geometry.positions, np.float64), np.asarray(rig.geometry.indices, np.int64).reshape(-1, 3)


def figure_sequence(*, bulge: float = 0.0, jiggle: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RiggedFigure's walk sampled at 24 fps (31 frames, 370 vertices), plus non-rigid motion skinning cannot fit:
    a bulge along the normals around the left knee proportional to the knee's bend (``bulge`` metres per radian),
    and a belly jiggle at 3 Hz (``jiggle`` metres). Returns frames, the first frame as rest, triangles."""
    from viewer.core import skeleton, transforms

    rig = _rig(FIGURE)
    knee = next(i for i, n in enumerate(rig.scene.nodes) if n.name == FIGURE_KNEE)
    times = np.arange(31) / FIGURE_FPS
    out = []
    rest_pose = skeleton.NodePose.rest(rig.scene)
    base = rig.deform_with_normals(animation=0, time=0.0)[0].astype(np.float64)
    lo, hi = base.min(axis=0), base.max(axis=0)
    size = float(np.linalg.norm(hi - lo))
    for t in times:
        p, n = rig.deform_with_normals(animation=0, time=float(t))
        p, n = p.astype(np.float64), n.astype(np.float64)
        node_pose, _ = rig.node_pose(animation=0, time=float(t))
        world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
        relative = transforms.quat_multiply(transforms.quat_conjugate(rest_pose.rotation[knee]),
                                            node_pose.rotation[knee])
        angle = 2.0 * np.arccos(min(1.0, abs(float(relative[3]))))
        near = np.exp(-np.sum((p - world[knee, :3, 3]) ** 2, axis=1) / (0.06 * size) ** 2)
        belly = np.exp(-np.sum((p - 0.5 * (p.min(axis=0) + p.max(axis=0))) ** 2, axis=1) / (0.12 * size) ** 2)
        out.append(p + (bulge * angle * near)[:, None] * n
                   + (jiggle * np.sin(2 * np.pi * 3.0 * t) * belly)[:, None] * np.array([0.0, 0.0, 1.0]))
    frames = np.stack(out)
    return frames, frames[0].copy(), np.asarray(rig.geometry.indices, np.int64).reshape(-1, 3)


def rigid_pieces(pieces: int = 3, frames: int = 6, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
    """``pieces`` disconnected copies of the arm's rest mesh side by side, each moved by its own random rigid motion
    per frame: linear blend skinning with one bone per piece fits it exactly. Returns frames, rest, triangles and
    the piece of each vertex."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    rig = _rig(ARM)
    one = np.asarray(rig.geometry.positions, np.float64)[::4]
    tris_one = None  # the subsampled arm has no faces of its own: rebuild a strip over the kept vertices
    v = len(one)
    tris_one = np.stack([np.arange(v - 2), np.arange(1, v - 1), np.arange(2, v)], axis=1)
    rest = np.concatenate([one + [0.5 * i, 0.0, 0.0] for i in range(pieces)])
    tris = np.concatenate([tris_one + i * v for i in range(pieces)])
    label = np.repeat(np.arange(pieces), v)
    out = np.empty((frames, len(rest), 3))
    for f in range(frames):
        for i in range(pieces):
            r = Rotation.from_rotvec(rng.normal(scale=0.6, size=3)).as_matrix()
            t = rng.normal(scale=0.2, size=3)
            out[f, label == i] = rest[label == i] @ r.T + t
    return out, rest, tris, label


# ------------------------------------------------------------------------------------------------ the readers
def write_obj_frames(folder: Path, frames: np.ndarray, triangles: np.ndarray, names=None) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    names = names or [f"frame{f}.obj" for f in range(len(frames))]
    paths = []
    for name, frame in zip(names, frames):
        write_obj(folder / name, frame, triangles)
        paths.append(folder / name)
    return paths


def test_natural_order_puts_frame2_before_frame10(tmp_path):
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=12)
    names = [f"frame{f}.obj" for f in range(12)]
    write_obj_frames(tmp_path / "seq", frames, tris, names)
    seq = read_sequence(tmp_path / "seq")
    assert seq.labels[:3] == ("frame0.obj", "frame1.obj", "frame2.obj") and seq.labels[-1] == "frame11.obj"
    np.testing.assert_allclose(seq.frames, frames, atol=1e-8)
    np.testing.assert_array_equal(seq.triangles, tris)
    np.testing.assert_allclose(seq.rest, frames[0], atol=1e-8)  # no --rest: the first frame
    assert sorted(["frame10", "frame2", "frame1"], key=natural_key) == ["frame1", "frame2", "frame10"]


def test_glob_rest_and_polygons(tmp_path):
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    write_obj_frames(tmp_path, frames, tris, ["a_1.obj", "a_2.obj", "a_3.obj"])
    (tmp_path / "quad.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1/1 2/2/2 3/3/3 4/4/4\n")
    seq = read_sequence(str(tmp_path / "a_*.obj"))
    assert seq.frame_count == 3
    quads = [tmp_path / f"q{i}.obj" for i in range(2)]
    for q in quads:
        q.write_text((tmp_path / "quad.obj").read_text())
    with_rest = read_sequence(str(tmp_path / "q*.obj"), rest=tmp_path / "quad.obj")
    np.testing.assert_array_equal(with_rest.triangles, [[0, 1, 2], [0, 2, 3]])  # fan-triangulated, order kept
    assert with_rest.rest_source.endswith("quad.obj")


def test_a_folder_with_rest_obj_and_frames_is_read_as_that_sequence(tmp_path):
    """The layout of Dem Bones' and the deformation-transfer data (``rest.obj`` beside ``frames/``): the folder
    given alone means those frames and that rest; a ``rest.obj`` among a folder's frames is the rest, not a frame;
    ``--rest`` still wins."""
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=4)
    write_obj_frames(tmp_path / "seq" / "frames", frames, tris, [f"{f + 1:04d}.obj" for f in range(4)])
    moved_rest = rest + [0.0, 0.5, 0.0]
    write_obj(tmp_path / "seq" / "rest.obj", moved_rest, tris)
    seq = read_sequence(tmp_path / "seq")
    assert seq.frame_count == 4 and seq.labels[0] == "0001.obj"
    assert seq.rest_source == str(tmp_path / "seq" / "rest.obj")
    np.testing.assert_allclose(seq.rest, moved_rest, atol=1e-8)
    np.testing.assert_allclose(seq.frames, frames, atol=1e-8)

    write_obj_frames(tmp_path / "flat", frames, tris)
    write_obj(tmp_path / "flat" / "rest.obj", moved_rest, tris)
    flat = read_sequence(tmp_path / "flat")
    assert flat.frame_count == 4 and "rest.obj" not in flat.labels
    np.testing.assert_allclose(flat.rest, moved_rest, atol=1e-8)
    given = read_sequence(tmp_path / "flat", rest=tmp_path / "flat" / "frame2.obj")
    np.testing.assert_allclose(given.rest, frames[2], atol=1e-8)


def test_npz_and_npy(tmp_path):
    frames, rest, tris, _ = rigid_pieces(pieces=2, frames=4)
    np.savez(tmp_path / "s.npz", frames=frames, rest=rest, faces=tris)
    seq = read_sequence(tmp_path / "s.npz")
    np.testing.assert_array_equal(seq.rest, rest)
    np.testing.assert_array_equal(seq.triangles, tris)
    np.save(tmp_path / "s.npy", frames.astype(np.float32))
    seq = read_sequence(tmp_path / "s.npy")
    assert seq.triangles is None and seq.frames.shape == frames.shape


def test_gltf_animation_sampled_at_fps():
    seq = read_sequence(FIGURE, animation="0", fps=FIGURE_FPS)
    rig = _rig(FIGURE, True)
    duration = rig.scene.animations[0].duration
    assert seq.frame_count == int(np.floor(duration * FIGURE_FPS + 1e-4)) + 1
    np.testing.assert_allclose(seq.frames[5], rig.deform(animation=0, time=5 / FIGURE_FPS), atol=1e-6)


@pytest.mark.parametrize("case, expected", [
    ("empty", "has no .obj files"),
    ("count", "frame 2 has"),
    ("nan", "frame 1 (frame1.obj) has a coordinate that is not finite at vertex 3"),
    ("one", "has 1 frame: a fit needs at least 2 frames"),
    ("faces", "frame 1's faces differ"),
    ("glob", "matches no file"),
    ("rest", "the rest mesh has"),
    ("npz", "has no 'frames' array"),
    ("animation", "needs --animation"),
])
def test_refusals_are_one_line_naming_the_file(tmp_path, case, expected):
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    folder = tmp_path / "seq"
    kwargs = {}
    source = folder
    if case == "empty":
        folder.mkdir()
    else:
        paths = write_obj_frames(folder, frames, tris)
        if case == "count":
            write_obj(paths[2], frames[2][:-1], tris[:-1])
        elif case == "nan":
            bad = frames[1].copy()
            bad[3, 1] = np.nan
            write_obj(paths[1], bad, tris)
        elif case == "one":
            paths[1].unlink()
            paths[2].unlink()
        elif case == "faces":
            write_obj(paths[1], frames[1], tris[::-1])
        elif case == "glob":
            source = str(folder / "*.objx")
        elif case == "rest":
            write_obj(tmp_path / "rest.obj", rest[:10], np.zeros((0, 3), int))
            kwargs["rest"] = tmp_path / "rest.obj"
        elif case == "npz":
            np.savez(tmp_path / "bad.npz", poses=frames)
            source = tmp_path / "bad.npz"
        elif case == "animation":
            source = FIGURE
    with pytest.raises(PsdError) as info:
        read_sequence(source, **kwargs)
    text = str(info.value)
    assert expected in text and "\n" not in text and "(file " in text


def snake_sequence(frames: int = 400, rings: int = 100, around: int = 100, segments: int = 30
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A tube of ``rings × around`` vertices (10,000 by default) in ``segments`` rigid segments bending as a
    travelling wave (forward kinematics of a chain): the size of the issue's memory bound, made analytically."""
    from scipy.spatial.transform import Rotation

    z = np.linspace(0.0, 3.0, rings)
    a = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    zz, aa = np.meshgrid(z, a, indexing="ij")
    rest = np.stack([0.1 * np.cos(aa), 0.1 * np.sin(aa), zz], axis=-1).reshape(-1, 3)
    i = np.arange(rings - 1)[:, None] * around
    j = np.arange(around)[None, :]
    q00, q01 = (i + j).ravel(), (i + (j + 1) % around).ravel()
    tris = np.concatenate([np.stack([q00, q00 + around, q01 + around], 1), np.stack([q00, q01 + around, q01], 1)])
    segment = np.minimum((rest[:, 2] / 3.0 * segments).astype(int), segments - 1)
    length = 3.0 / segments
    angle = 0.15 * np.sin(2 * np.pi * (0.5 * np.arange(frames)[:, None] / 24 - np.arange(segments)[None, :] / 10))
    out = np.empty((frames, len(rest), 3))
    for f in range(frames):
        r, origin = np.eye(3), np.zeros(3)
        rots, trans = [], []
        for s in range(segments):
            rots.append(r)
            trans.append(origin - r @ np.array([0.0, 0.0, s * length]))
            origin = origin + r @ np.array([0.0, 0.0, length])
            r = r @ Rotation.from_rotvec([angle[f, s], 0.5 * angle[f, s], 0.0]).as_matrix()
        rots, trans = np.stack(rots), np.stack(trans)
        out[f] = np.einsum("vij,vj->vi", rots[segment], rest) + trans[segment]
    return out, rest, tris
