"""Mesh sequences in: OBJ folders or globs, ``.npz`` / ``.npy`` arrays, and glTF animations sampled at a rate.

One vertex order is the contract, as for sculpts (``viewer.io.sculpts``): frame ``f`` of a sequence is ``(V, 3)``
in the rest mesh's order, never welded or reordered. Every fault is one line naming the file and the frame:

- an OBJ folder (or a quoted glob such as ``"frames/*.obj"``) is read in natural order (``frame2`` before
  ``frame10``); every frame must have the first frame's vertex count and faces. A ``rest.obj`` in the folder is
  the rest mesh, not a frame; a folder laid out as ``rest.obj`` beside a ``frames/`` folder of OBJs (Dem Bones'
  and the deformation-transfer data's layout) is read as those frames with that rest;
- an ``.npz`` holds ``frames`` ``(F, V, 3)`` and optionally ``rest`` ``(V, 3)`` and ``faces`` ``(T, 3)``; an ``.npy``
  is ``(F, V, 3)``;
- a glTF/GLB with an animation is posed by the runtime (``viewer.io.rigs.load_rig``: skinning, morph weights, PSD)
  at ``k / fps`` seconds for every k within the clip, every mesh node of a plain file together.

Polygons are fan-triangulated (the faces serve the smoothness term and the written mesh; vertex order is kept).
The rest mesh is ``--rest`` (an OBJ), else the ``.npz``'s ``rest``, else the first frame.
"""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import re
from pathlib import Path

import numpy as np

from viewer.errors import PsdError

#: A sequence needs at least this many frames: one frame has nothing to decompose (any single bone fits it).
MIN_FRAMES = 2
GLTF_FORMATS = (".glb", ".gltf")
#: The sampled times of a glTF clip: k / fps for k while k ≤ duration · fps + TIME_SLACK (frames): a last key stored
#: as float32 seconds may fall a hair short of its whole frame.
TIME_SLACK = 1e-4


@dataclasses.dataclass(frozen=True)
class MeshSequence:
    """A mesh sequence and its rest mesh.

    Attributes
    ----------
    frames : (F, V, 3) float64
    rest : (V, 3) float64
    triangles : (T, 3) int64, or None when the source has no faces
    labels : F str, where each frame came from (a file name, ``time 0.5 s``, ``frame 3``)
    source : the sequence as given (folder, glob, file)
    rest_source : where the rest mesh came from
    times : (F,) float64 seconds of each frame for a sampled glTF clip, None otherwise
    """

    frames: np.ndarray
    rest: np.ndarray
    triangles: np.ndarray | None
    labels: tuple[str, ...]
    source: str
    rest_source: str
    times: np.ndarray | None = None

    @property
    def frame_count(self) -> int:
        return int(len(self.frames))

    @property
    def vertex_count(self) -> int:
        return int(self.frames.shape[1])


def natural_key(name: str) -> list:
    """Sort key putting ``frame2`` before ``frame10`` (digit runs compare as numbers)."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


# ----------------------------------------------------------------------------------------------------- OBJ
@dataclasses.dataclass(frozen=True)
class ObjMesh:
    """An OBJ's ``v`` positions ``(V, 3) float64`` in file order and its faces fan-triangulated ``(T, 3) int64``
    (zero-based; ``None`` without ``f`` lines); ``face_text`` the raw face lines, to compare frames cheaply."""

    positions: np.ndarray
    triangles: np.ndarray | None
    face_text: str


def read_obj(path: str | os.PathLike, *, faces: bool = True) -> ObjMesh:
    """Read an OBJ's vertex positions and (``faces``) its faces, refusing what is not a mesh with a one-line error
    naming the file and the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise PsdError(f"cannot read the OBJ: {e.strerror or e}", file=str(path)) from None
    lines = text.splitlines()
    vertex_lines = [i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))]
    if not vertex_lines:
        raise PsdError("the OBJ has no 'v' lines (vertex positions)", file=str(path))
    positions = _parse_vertices(lines, vertex_lines, path)
    face_lines = [line for line in lines if line.startswith(("f ", "f\t"))]
    face_text = "\n".join(face_lines)
    triangles = _parse_faces(face_lines, lines, len(positions), path) if faces and face_lines else None
    return ObjMesh(positions, triangles, face_text)


def _parse_vertices(lines: list[str], at: list[int], path: Path) -> np.ndarray:
    tokens = [lines[i].split() for i in at]
    if all(len(t) == 4 for t in tokens):  # the common case: one numpy conversion
        try:
            return np.array([t[1:] for t in tokens], dtype=np.float64)
        except ValueError:
            pass
    out = np.empty((len(at), 3))
    for row, (i, t) in enumerate(zip(at, tokens)):
        try:
            out[row] = [float(t[1]), float(t[2]), float(t[3])]
        except (IndexError, ValueError):
            raise PsdError(f"line {i + 1} is not 'v X Y Z': {lines[i].strip()[:60]!r}", file=str(path)) from None
    return out


def _parse_faces(face_lines: list[str], lines: list[str], vertex_count: int, path: Path) -> np.ndarray:
    tris = []
    for line in face_lines:
        corners = line.split()[1:]
        try:
            idx = [int(c.split("/")[0]) for c in corners]
        except ValueError:
            raise PsdError(f"face line {line.strip()[:60]!r} is not 'f V1 V2 V3 ...'", file=str(path)) from None
        idx = [i - 1 if i > 0 else vertex_count + i for i in idx]  # 1-based; negative counts from the end
        if len(idx) < 3:
            raise PsdError(f"face line {line.strip()[:60]!r} has fewer than 3 corners", file=str(path))
        if min(idx) < 0 or max(idx) >= vertex_count:
            raise PsdError(f"face line {line.strip()[:60]!r} names a vertex outside 1..{vertex_count}",
                           file=str(path))
        tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


#: The rest mesh's name inside a sequence folder.
REST_NAME = "rest.obj"


def sequence_folder(source: str) -> tuple[str, str | None]:
    """A folder holding ``rest.obj`` and a ``frames/`` folder (and no frame OBJs of its own) means those frames;
    the folder's ``rest.obj`` (else None) is the rest mesh. Anything else is returned as given."""
    path = Path(source)
    if not path.is_dir():
        return source, None
    rest = path / REST_NAME
    own = [p for p in path.iterdir() if p.suffix.lower() == ".obj" and p.is_file() and p.name.lower() != REST_NAME]
    if not own and (path / "frames").is_dir():
        return str(path / "frames"), str(rest) if rest.is_file() else None
    return source, str(rest) if rest.is_file() else None


def obj_files(source: str) -> list[Path]:
    """The OBJ frames of a folder (without its ``rest.obj``) or a glob, in natural order; none is an error naming
    the source."""
    path = Path(source)
    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() == ".obj" and p.is_file()
                 and p.name.lower() != REST_NAME]
        if not files:
            raise PsdError("the folder has no .obj files: expected one OBJ per frame", file=source)
    elif glob.has_magic(source):
        files = [Path(p) for p in glob.glob(source) if Path(p).is_file()]
        if not files:
            raise PsdError("the pattern matches no file: expected one OBJ per frame", file=source)
        wrong = [p for p in files if p.suffix.lower() != ".obj"]
        if wrong:
            raise PsdError(f"the pattern matches {wrong[0].name}, which is not an .obj", file=source)
    else:
        raise PsdError("no such folder or file", file=source)
    return sorted(files, key=lambda p: natural_key(str(p)))


def _read_obj_frames(source: str) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]:
    files = obj_files(source)
    first = read_obj(files[0])
    v = len(first.positions)
    frames = np.empty((len(files), v, 3))
    frames[0] = first.positions
    for f, path in enumerate(files[1:], start=1):
        mesh = read_obj(path, faces=False)
        if len(mesh.positions) != v:
            raise PsdError(f"frame {f} has {len(mesh.positions)} vertices but frame 0 ({files[0].name}) has {v}: "
                           "every frame needs the same vertices in the same order", file=str(path))
        if mesh.face_text != first.face_text:
            raise PsdError(f"frame {f}'s faces differ from frame 0's ({files[0].name}): every frame needs the same "
                           "mesh (the same faces, the same vertex order)", file=str(path))
        frames[f] = mesh.positions
    return frames, first.triangles, tuple(p.name for p in files)


# ----------------------------------------------------------------------------------------------------- arrays
def _array(value, name: str, shape: str, path: str, ndim: int) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim != ndim or a.shape[-1] != 3 or a.dtype.kind not in "fiu":
        raise PsdError(f"{name} has shape {a.shape} ({a.dtype}), expected {shape} numbers", file=path)
    return a


def _read_arrays(path: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    try:
        loaded = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise PsdError(f"not a readable numpy file ({e})", file=path) from None
    if path.lower().endswith(".npy"):
        return _array(loaded, "the array", "(F, V, 3)", path, 3).astype(np.float64), None, None
    with loaded:
        if "frames" not in loaded.files:
            raise PsdError(f"the .npz has no 'frames' array (it has {', '.join(loaded.files) or 'none'}): expected "
                           "frames (F, V, 3), optionally rest (V, 3) and faces (T, 3)", file=path)
        frames = _array(loaded["frames"], "frames", "(F, V, 3)", path, 3).astype(np.float64)
        rest = _array(loaded["rest"], "rest", "(V, 3)", path, 2).astype(np.float64) if "rest" in loaded.files \
            else None
        faces = None
        if "faces" in loaded.files:
            faces = np.asarray(loaded["faces"])
            if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
                raise PsdError(f"faces has shape {faces.shape} ({faces.dtype}), expected (T, 3) integers", file=path)
            faces = faces.astype(np.int64)
            if len(faces) and (faces.min() < 0 or faces.max() >= frames.shape[1]):
                raise PsdError(f"faces name vertices outside 0..{frames.shape[1] - 1}", file=path)
    if rest is not None and len(rest) != frames.shape[1]:
        raise PsdError(f"rest has {len(rest)} vertices but the frames have {frames.shape[1]}", file=path)
    return frames, rest, faces


# ----------------------------------------------------------------------------------------------------- glTF
def animation_index(scene, name_or_index: str | int, source: str) -> int:
    """A glTF animation by name, or by index (as text or int)."""
    anims = scene.animations
    for i, a in enumerate(anims):
        if a.name == str(name_or_index):
            return i
    try:
        index = int(name_or_index)
    except (TypeError, ValueError):
        index = None
    if index is not None and 0 <= index < len(anims):
        return index
    names = ", ".join(f"{i}: {a.name}" if a.name else str(i) for i, a in enumerate(anims)) or "none"
    raise PsdError(f"unknown animation {name_or_index!r}; the file has {names}", file=source, pointer="/animations")


def sample_times(duration: float, fps: float) -> np.ndarray:
    """The times ``k / fps`` of every frame within a clip of ``duration`` seconds, ``(F,) float64`` (the last key
    counts when it is within :data:`TIME_SLACK` frames of a whole frame: float32 key times)."""
    count = int(math.floor(float(duration) * fps + TIME_SLACK)) + 1
    return np.arange(count) / fps


def animation_frames(rig, animation: int, fps: float, *, mode: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of a clip posed by the runtime at ``fps``: ``(F, V, 3) float32`` world positions and the times
    ``(F,)``. What ``psd fit`` reads from a glTF, and what ``psd pose --animation --fps`` writes."""
    times = sample_times(rig.scene.animations[animation].duration, fps)
    frames = np.stack([rig.deform(animation=animation, time=float(t), mode=mode) for t in times])
    return frames, times


def _sample_gltf(source: str, animation: str | int | None, fps: float):
    from viewer.io.rigs import load_rig

    rig = load_rig(source, whole_scene=True)
    if animation is None:
        names = ", ".join(a.name or str(i) for i, a in enumerate(rig.scene.animations)) or "none"
        raise PsdError(f"a glTF sequence needs --animation NAME|INDEX (the file's animations: {names})", file=source)
    frames, times = animation_frames(rig, animation_index(rig.scene, animation, source), fps)
    triangles = np.asarray(rig.geometry.indices, np.int64).reshape(-1, 3)
    return (frames.astype(np.float64), (triangles if len(triangles) else None), tuple(f"time {t:g} s" for t in times),
            times)


# ----------------------------------------------------------------------------------------------------- all
def read_sequence(source: str | os.PathLike, *, rest: str | os.PathLike | None = None,
                  animation: str | int | None = None, fps: float = 24.0) -> MeshSequence:
    """Read a mesh sequence (see the module docstring).

    Parameters
    ----------
    source : a folder of OBJs, a glob, an ``.npz`` / ``.npy``, or a glTF/GLB (with ``animation``)
    rest : an OBJ with the frames' vertex order, optional
    animation : the glTF clip, by name or index
    fps : the sampling rate of a glTF clip, frames per second

    Raises
    ------
    PsdError
        One line naming the file and the frame: missing or unreadable files, an empty folder, differing vertex
        counts or faces, non-finite coordinates, fewer than :data:`MIN_FRAMES` frames.
    """
    source = os.fspath(source)
    if not (math.isfinite(fps) and fps > 0):
        raise PsdError(f"--fps {fps:g}: expected a number of frames per second > 0")
    ext = Path(source).suffix.lower()
    times = None
    if ext in (".npz", ".npy"):
        if not Path(source).is_file():
            raise PsdError("sequence file not found", file=source)
        frames, array_rest, triangles = _read_arrays(source)
        labels = tuple(f"frame {f}" for f in range(len(frames)))
    elif ext in GLTF_FORMATS and not glob.has_magic(source):
        if not Path(source).is_file():
            raise PsdError("sequence file not found", file=source)
        frames, triangles, labels, times = _sample_gltf(source, animation, fps)
        array_rest = None
    else:
        source, folder_rest = sequence_folder(source)
        frames, triangles, labels = _read_obj_frames(source)
        array_rest = None
        if rest is None:
            rest = folder_rest
    if animation is not None and times is None:
        raise PsdError("--animation applies to a glTF/GLB sequence only", file=source)
    if len(frames) < MIN_FRAMES:
        raise PsdError(f"the sequence has {len(frames)} frame: a fit needs at least {MIN_FRAMES} frames "
                       "(one frame is fitted by any single bone)", file=source)
    v = frames.shape[1]
    if v == 0:
        raise PsdError("the frames have no vertices", file=source)
    _check_finite(frames, labels, source)
    rest_source = "frame 0"
    if rest is not None:
        rest_mesh = read_obj(rest)
        if len(rest_mesh.positions) != v:
            raise PsdError(f"the rest mesh has {len(rest_mesh.positions)} vertices but the frames have {v}: the rest "
                           "mesh needs the frames' vertices in the same order", file=os.fspath(rest))
        rest_points = rest_mesh.positions
        if triangles is None:
            triangles = rest_mesh.triangles
        rest_source = os.fspath(rest)
    elif array_rest is not None:
        rest_points, rest_source = array_rest, "rest"
    else:
        rest_points = frames[0].copy()
    bad = np.flatnonzero(~np.isfinite(rest_points).all(axis=1))
    if len(bad):
        raise PsdError(f"vertex {int(bad[0])} of the rest mesh is not finite", file=rest_source)
    if float(np.ptp(rest_points, axis=0).max()) == 0.0:
        raise PsdError("every vertex of the rest mesh is at the same point: nothing to fit", file=rest_source)
    return MeshSequence(frames, np.asarray(rest_points, np.float64), triangles, labels, source, rest_source, times)


def _check_finite(frames: np.ndarray, labels: tuple[str, ...], source: str) -> None:
    finite = np.isfinite(frames).all(axis=2)  # (F, V)
    bad_frames = np.flatnonzero(~finite.all(axis=1))
    if len(bad_frames):
        f = int(bad_frames[0])
        vertex = int(np.flatnonzero(~finite[f])[0])
        more = f" ({len(bad_frames)} frames are not)" if len(bad_frames) > 1 else ""
        raise PsdError(f"frame {f} ({labels[f]}) has a coordinate that is not finite at vertex {vertex}{more}",
                       file=source)
