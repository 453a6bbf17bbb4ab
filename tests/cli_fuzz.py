"""A seeded fuzz and fault harness that drives the ``psd`` command's own ``main`` in-process, one case per forked
child with a time and memory limit, and classifies every outcome.

    python tests/cli_fuzz.py --cases 10000 --seed 7 --start 0 &     # the long run on two cores
    python tests/cli_fuzz.py --cases 10000 --seed 7 --start 10000   # (docs/reliability.md)
    PSD_FUZZ_CASES=20000 pytest tests/test_cli_fuzz.py              # the same through the test

Each case takes a source (the bundled rigs, the sample models), applies one mutation, and runs a command on it.
Mutations (:data:`KINDS`):

- **structure**: an integer of the JSON (count, offset, index, ...) replaced by an edge value, a key deleted, a
  value of the wrong type;
- **psd**: a field of ``extras.psd`` (axis ranges, example poses, solver settings, targets) replaced by an edge
  value: tiny and huge numbers, negatives, strings, duplicates;
- **bytes**: the container truncated or bytes flipped;
- **values**: float32s of the binary chunk overwritten with extreme values (±3e38, 1e30, denormals, ±1e9);
- **options**: extreme ``--pose`` values, ``--sigma``, ``--kernel``, ``--mode``, ``--smoothing``;
- **float32**: numbers of the JSON (node TRS, ``extras.psd``) and of the binary chunk set beyond float32 (1e39,
  3.4028235e38, -1e39), and sculpts holding them;
- **edit**: an editing command (``axis add|remove``, ``example add|remove``, ``tune``, ``mirror``, ``driver``) on a
  source, mutated or not, with absurd arguments (empty and huge names, ``--rotation-axis 1e200,1e200,0``, ranges of
  ±1e308, NaN) and sculpts that are wrong (a coordinate of 1e39, NaN, rows missing, an ``.npy`` header claiming
  10^12 rows, a folder, a FIFO), in place or to an ``-o`` path;
- **paths**: the outputs of ``pose``, ``render``, ``view`` and the edits set to odd paths: a trailing separator, a
  name of 300 bytes, an existing folder, a FIFO, ``/dev/null``, a parent that is a file, the empty string, one file
  for two outputs;
- **manifest**: a ``psd check`` manifest with odd values (``references = ""``, sizes, names, rigs) and odd
  ``--junit`` / ``--out`` paths, with and without ``--update``;
- **clip**: ``render --animation --fps`` with odd rates and keyframe times.

Outcomes (:data:`CLASSES`): ``ok`` (exit 0, every output value finite; exit 1 for ``psd check``: a difference),
``refused`` (exit 2 and one ``psd: error:`` line); the failures are ``traceback`` (an exception left ``main``),
``internal`` (the loader's catch-all for our bugs), ``nonfinite`` (exit 0 with NaN or infinity written), ``absurd``
(exit 0, no warning, and the vertices spread over more than :data:`ABSURD_SPREAD` times both the unmutated result
and the mutated file's own rest mesh), ``stray`` (stderr lines that are not ours: a raw numpy warning),
``multiline`` (an error of more than one line), ``timeout``, ``memory`` (the child died, ran out of its address
space, or said "out of memory"), ``unloadable`` (an edit exited 0 but ``psd info`` refuses what it wrote),
``leftover`` (a refused command left a file behind, or any command left a temporary or a probe), ``changed`` (a
refused command, or an edit with ``-o``, changed its input file) and ``silent_loss`` (exit 0 with a node rotation
that is not a unit quaternion: a value lost in normalisation).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import os
import pickle
import resource
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

FAILURES = ("traceback", "internal", "nonfinite", "absurd", "stray", "multiline", "timeout", "memory", "unloadable",
            "leftover", "changed", "silent_loss")
#: The mutation kinds, as drawn (a kind listed twice is drawn twice as often).
KINDS = ("structure", "psd", "bytes", "values", "options", "float32", "edit", "edit", "paths", "manifest", "clip")
CLASSES = ("ok", "refused") + FAILURES
CASE_SECONDS = 60
CASE_MEMORY_BYTES = 6 * 1024**3
#: exit 0 with vertices spread this much wider than the unmutated file's, and no warning, is "silent absurd".
ABSURD_SPREAD = 1000.0

EDGE_NUMBERS = [0, -1, 1, 1e-300, 1e-30, 1e-7, 1e7, 1e30, 1e38, 1e308, -1e308, 3.5, 2**31, 2**53, -0.0]
EDGE_VALUES = EDGE_NUMBERS + ["x", None, [], {}, True]
EXTREME_FLOATS = [3e38, -3e38, 1e30, -1e30, 1e9, -1e9, 1e-40, 6e4, -6e4]
FLOAT32_EDGES = [1e39, -1e39, 3.4028235e38, -3.4028235e38, 3.5e38, 1e300, 1e-46]
#: Odd output paths: a trailing separator, a name of 300 bytes, a folder, a FIFO, a device, a parent that is a
#: file, none at all, a missing folder (made), a name without an extension. ``{ext}`` is the output's extension.
ODD_OUTPUTS = ["newdir/", "a" * 300 + "{ext}", "b" * 250 + "{ext}", "folder", "pipe", "/dev/null", "a_file/out{ext}",
               "", "deep/er/out{ext}", "noext", "out{ext}/", "./.", "out\0x{ext}", "out{ext}"]
INT_KEYS = ("count", "byteOffset", "byteLength", "byteStride", "bufferView", "buffer", "componentType", "indices",
            "POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0", "mesh", "skin", "input", "output", "sampler", "node",
            "inverseBindMatrices", "mode", "scene", "skeleton", "target", "mesh_node", "joint")


# ------------------------------------------------------------------------------------------------ sources
def sources() -> list[Path]:
    """The files cases start from: the bundled rigs and one file of each sample model (GLB preferred)."""
    from viewer.paths import assets_dir, bundled_rig

    out = [bundled_rig("arm"), bundled_rig("face")]
    for model in sorted((assets_dir() / "samples").iterdir()):
        for variant in ("glTF-Binary", "glTF-Embedded", "glTF", "."):
            found = sorted((model / variant).glob("*.gl[bt]*")) if (model / variant).is_dir() else []
            if found:
                out.append(found[0])
                break
    return out


def split_glb(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n]), data[20 + n:]


def join_glb(doc: dict, rest: bytes) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# ------------------------------------------------------------------------------------------------ mutations
def _slots(obj, want=lambda k, v: True):
    """Every (container, key) under ``obj`` whose value satisfies ``want(key, value)``."""
    out, stack = [], [obj]
    while stack:
        o = stack.pop()
        for k, v in (o.items() if isinstance(o, dict) else enumerate(o)):
            if isinstance(v, (dict, list)):
                stack.append(v)
            if want(k, v):
                out.append((o, k))
    return out


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def mutate_structure(doc: dict, rng) -> str:
    kind = int(rng.integers(3))
    if kind == 0:
        slots = _slots(doc, lambda k, v: isinstance(v, int) and not isinstance(v, bool) and
                       (k in INT_KEYS or isinstance(k, int)))
        if slots:
            o, k = _pick(rng, slots)
            old, o[k] = o[k], _pick(rng, [-1, 0, 1, o[k] + 1, o[k] * 2, 2**31, 2**62, 5121, 5126, 3.5, "x", None])
            return f"structure {k}: {old!r} -> {o[k]!r}"
    if kind == 1:
        slots = _slots(doc, lambda k, v: isinstance(k, str))
        if slots:
            o, k = _pick(rng, slots)
            del o[k]
            return f"structure delete {k!r}"
    slots = _slots(doc, lambda k, v: True)
    o, k = _pick(rng, slots)
    old, o[k] = o[k], _pick(rng, EDGE_VALUES)
    return f"structure {k}: {str(old)[:40]} -> {o[k]!r}"


def mutate_psd(doc: dict, rng) -> str:
    psd = doc.get("extras", {}).get("psd")
    if not isinstance(psd, dict):
        return mutate_structure(doc, rng)
    slots = _slots(psd, lambda k, v: isinstance(v, (int, float, str, bool)) or v is None)
    kind = int(rng.integers(4))
    if kind == 0 and isinstance(psd.get("examples"), list) and psd["examples"]:
        examples = psd["examples"]
        e = json.loads(json.dumps(_pick(rng, examples)))
        e["name"] = f"{e.get('name', 'x')}_near"
        pose = e.get("pose") if isinstance(e.get("pose"), dict) else {}
        for axis in pose:
            if isinstance(pose[axis], (int, float)):
                pose[axis] = pose[axis] + _pick(rng, [0.0, 1e-9, 1e-6, 1e-4, 1e-2])
        examples.append(e)
        return f"psd duplicate example {e['name']!r}"
    if kind == 1 and isinstance(psd.get("solver"), dict):
        key = _pick(rng, ["sigma", "smoothing", "polynomial", "kernel", "method", "weighted", "power"])
        psd["solver"][key] = _pick(rng, EDGE_VALUES + ["auto", "gaussian", "cubic", "shepard", 2, -1])
        return f"psd solver {key} -> {psd['solver'][key]!r}"
    if not slots:
        return mutate_structure(doc, rng)
    o, k = _pick(rng, slots)
    old, o[k] = o[k], _pick(rng, EDGE_VALUES)
    return f"psd {k}: {old!r} -> {o[k]!r}"


def mutate_bytes(data: bytes, rng) -> tuple[str, bytes]:
    if rng.random() < 0.4:
        cut = int(rng.integers(0, len(data)))
        return f"bytes truncate at {cut}", data[:cut]
    b = bytearray(data)
    where = rng.integers(0, min(len(b), 4096) if rng.random() < 0.7 else len(b), size=int(rng.integers(1, 9)))
    for w in where:
        b[w] ^= 1 << int(rng.integers(8))
    return f"bytes flip {sorted(int(w) for w in where)}", bytes(b)


def mutate_values(data: bytes, rng) -> tuple[str, bytes]:
    """Overwrite aligned float32s of the BIN chunk (GLB only) with extreme values."""
    doc, rest = split_glb(data)
    if len(rest) < 16:
        return mutate_bytes(data, rng)
    b = bytearray(rest)
    n = int(rng.integers(1, 64))
    value = float(_pick(rng, EXTREME_FLOATS))
    start = 8 + 4 * int(rng.integers(0, (len(b) - 8) // 4))
    for k in range(n):
        at = start + 4 * k * int(rng.integers(1, 4))
        if at + 4 <= len(b):
            struct.pack_into("<f", b, at, value)
    return f"values {n} floats from byte {start} -> {value:g}", join_glb(doc, bytes(b))


def options(rng, doc) -> list[str]:
    """Extra command-line options, sometimes extreme."""
    out: list[str] = []
    psd = doc.get("extras", {}).get("psd") if isinstance(doc, dict) else None
    axes = [a.get("name") for a in psd.get("axes", []) if isinstance(a, dict)] if isinstance(psd, dict) and \
        isinstance(psd.get("axes"), list) else []
    if axes and rng.random() < 0.6:
        axis = _pick(rng, axes)
        out += ["--pose", f"{axis}={_pick(rng, [0, 30, -1, 2, 500, -1e5, 1e10, 1e40, 1e300, 0.5])}"]
    if rng.random() < 0.2:
        out += ["--sigma", str(_pick(rng, [1e-300, 1e-7, 1e-3, 0.5, 10, 1e7, 1e300, "auto", -1, 0]))]
    if rng.random() < 0.15:
        out += ["--kernel", _pick(rng, ["gaussian", "linear", "cubic", "thin_plate", "multiquadric",
                                        "inverse_multiquadric"])]
    if rng.random() < 0.15:
        out += ["--mode", _pick(rng, ["ssd", "psd", "wpsd", "shepard", "blend"])]
    if rng.random() < 0.1:
        out += ["--smoothing", str(_pick(rng, [0, 1e-12, 1e-3, 1, 1e30]))]
    return out


def mutate_float32(doc: dict, rng) -> str:
    """A number of the JSON that goes into a float32 (node TRS, ``extras.psd``) set beyond float32's range."""
    slots = _slots(doc.get("nodes", []), lambda k, v: isinstance(v, (int, float)) and not isinstance(v, bool) and
                   isinstance(k, int))
    psd = doc.get("extras", {}).get("psd") if isinstance(doc.get("extras"), dict) else None
    if isinstance(psd, (dict, list)) and rng.random() < 0.5:
        slots = _slots(psd, lambda k, v: isinstance(v, (int, float)) and not isinstance(v, bool)) or slots
    if not slots:
        return mutate_structure(doc, rng)
    o, k = _pick(rng, slots)
    old, o[k] = o[k], float(_pick(rng, FLOAT32_EDGES))
    return f"float32 {k}: {old!r} -> {o[k]!r}"


def set_key_time(doc: dict, rest: bytes, time_value: float) -> tuple[str, bytes]:
    """The last keyframe time of animation 0's first sampler set to ``time_value`` (a GLB's BIN chunk)."""
    sampler = doc["animations"][0]["samplers"][0]
    accessor = doc["accessors"][sampler["input"]]
    view = doc["bufferViews"][accessor["bufferView"]]
    at = 8 + view.get("byteOffset", 0) + accessor.get("byteOffset", 0) + 4 * (accessor["count"] - 1)
    blob = bytearray(rest)
    struct.pack_into("<f", blob, at, time_value)
    accessor["max"] = [time_value]
    return f"clip key time -> {time_value:g}", bytes(blob)


# ------------------------------------------------------------------------------------------------ what a case runs
_FACTS: dict[str, dict] = {}


def rig_facts(src: Path) -> dict:
    """What the editing mutators need of an (unmutated) source: axes, examples, drivers, joints, animations and the
    rest positions a sculpt of it starts from. Cached per source in the parent."""
    key = str(src)
    if key not in _FACTS:
        import warnings

        from viewer.io.rigs import load_rig

        facts = {"axes": [], "examples": [], "drivers": [], "joints": [], "animations": 0, "rest": None}
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                rig = load_rig(key)
                facts["rest"] = np.asarray(rig.geometry.positions, np.float64)
                facts["animations"] = len(rig.scene.animations)
                facts["joints"] = sorted({j for skin in rig.scene.skins for j in skin.joints})
                if rig.pose_space is not None:
                    facts["axes"] = [(a.name, float(a.min), float(a.max)) for a in rig.pose_space.axes]
                    facts["examples"] = list(rig.example_names)
                    drivers = getattr(rig.pose_space, "drivers", ()) or ()
                    facts["drivers"] = [d.name for d in drivers]
                    facts["driver_axes"] = [[(a.name, float(a.min), float(a.max)) for a in d.axes] for d in drivers]
        except Exception:  # noqa: BLE001 - a source psd refuses: no facts, the cases still run
            pass
        _FACTS[key] = facts
    return _FACTS[key]


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def _obj(points: np.ndarray, extra: str = "") -> bytes:
    lines = "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in points)
    return (lines + extra).encode()


def _choose(rng, chaos: float, sane, odd: list):
    """``sane``, or with probability ``chaos`` one of ``odd`` (an edit with one odd argument reaches further than
    one with five)."""
    return _pick(rng, odd) if rng.random() < chaos else sane


def sculpt_file(rng, facts: dict, chaos: float) -> tuple[str, str, bytes | None]:
    """A ``--sculpt`` argument: ``(what, file name, bytes)``; bytes None for a special file made by the case (a
    folder, a FIFO) or a missing one."""
    rest = facts["rest"] if facts["rest"] is not None else np.zeros((8, 3))
    bump = rest + 0.01 * np.sin(np.arange(len(rest)))[:, None] * np.ptp(rest, axis=0, keepdims=True)
    kind = _choose(rng, max(chaos, 0.5), _pick(rng, ["obj", "npy"]),
                   ["huge", "huge", "far", "nan", "fewer", "more", "header", "pickle", "shape", "empty", "garbage",
                    "objhuge", "folder", "fifo", "missing", "rig", "float32max", "scaled"])
    if kind == "obj":
        return kind, "s.obj", _obj(bump)
    if kind == "npy":
        return kind, "s.npy", _npy(bump)
    if kind == "scaled":  # every vertex far away but within 1e9: the inverted skinning may overflow float32
        return kind, "s.npy", _npy(bump * _pick(rng, [1e6, 1e8, -1e8]))
    if kind in ("huge", "far", "nan", "float32max"):
        bad = bump.copy()
        value = {"huge": _pick(rng, [1e39, -1e39, 1e300]), "far": _pick(rng, [1e30, 1e10, 2e9]), "nan": np.nan,
                 "float32max": 3.4028235e38}[kind]
        bad[int(rng.integers(len(bad))), int(rng.integers(3))] = value
        return f"{kind} {value:g}", "s.npy", _npy(bad)
    if kind == "fewer":
        return kind, "s.npy", _npy(bump[: max(0, len(bump) - 1 - int(rng.integers(5)))])
    if kind == "more":
        return kind, "s.obj", _obj(np.concatenate([bump, bump[:3]]))
    if kind == "header":
        buffer = io.BytesIO()
        np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False,
                                                      "shape": (_pick(rng, [10**12, 2**62, len(rest)]), 3)})
        return kind, "s.npy", buffer.getvalue()
    if kind == "pickle":
        return kind, "s.npy", _npy(np.array([{"a": 1}] * 3, dtype=object))
    if kind == "shape":
        return kind, "s.npy", _npy(bump[:, :2])
    if kind == "empty":
        return kind, _pick(rng, ["s.obj", "s.npy", "s.glb"]), b""
    if kind == "garbage":
        return kind, "s.obj", _obj(bump[:2], "v 1 x 2\n")
    if kind == "objhuge":
        return kind, "s.obj", _obj(bump[:-1], "v 1e39 0 0\n")
    if kind == "folder":
        return kind, "folder.obj", None
    if kind == "fifo":
        return kind, "pipe.npy", None
    if kind == "missing":
        return kind, "missing.obj", None
    return kind, "{rig}", None


def _axis_pose(rng, facts: dict, chaos: float) -> list[str]:
    """``--pose`` options for an example: axes of one driver (an example belongs to one), or of all with chaos."""
    out = []
    axes = facts["axes"]
    if facts.get("driver_axes") and rng.random() >= chaos:
        axes = _pick(rng, facts["driver_axes"])
    for name, lo, hi in axes:
        if rng.random() < 0.6:
            value = _choose(rng, chaos, lo + (hi - lo) * float(rng.random()),
                            [hi, lo, 0.0, 1e39, 1e9, -1e308, "nan", "inf", 1e-320])
            out += ["--pose", f"{name}={value}"]
    if rng.random() < chaos * 0.3:
        out += ["--pose", _pick(rng, ["nosuch=1", "=3", "x", "elbow=1=2"])]
    return out


def _edit_output(rng, ext: str, chaos: float) -> list[str]:
    if rng.random() < 0.5:
        return []  # in place
    return ["-o", _choose(rng, chaos, _pick(rng, [f"out{ext}", "out.gltf", "out.glb", f"sub/out{ext}"]),
                          ODD_OUTPUTS).format(ext=ext)]


def edit_argv(rng, facts: dict, ext: str) -> tuple[list[str], dict, str, bool]:
    """An editing command line on ``{rig}``: ``(argv, files to make, what, whether it writes)``."""
    chaos = _pick(rng, [0.0, 0.15, 0.15, 0.5, 1.0])  # how odd each argument is
    files: dict[str, bytes] = {}
    names = [a[0] for a in facts["axes"]]
    joints = [str(j) for j in facts["joints"][:8]]
    joint = _choose(rng, chaos, _pick(rng, joints) if joints and rng.random() < 0.7 else None,
                    [None, "0", "1", "-1", "999", "nosuch"])
    action = _pick(rng, ["axis add", "axis add", "axis add", "axis remove", "example add", "example add",
                         "example add", "example remove", "tune", "mirror", "driver"])
    if action == "axis add":
        name = _choose(rng, chaos, _pick(rng, ["t", "t2", "knee"]), ["", " ", "x" * 300, "ü", "a/b", "t\n"] + names[:2])
        argv = ["axis", "add", "{rig}", name]
        if joint is not None:
            argv += ["--joint", joint]
        if rng.random() < 0.6 and (joint is not None or rng.random() < chaos):
            argv += ["--rotation-axis", _choose(rng, chaos, _pick(rng, ["0,0,1", "1,0,0", "0,-1,0", "1,1,0"]),
                                                ["1e200,1e200,0", "1e-320,0,0", "0,0,0", "nan,0,0", "inf,0,0", "1,2",
                                                 "1,2,3,4", "x,y,z", "1e39,0,0", "-1e308,1e308,0", "1e-300,0,0"])]
        if rng.random() < 0.1:
            argv += ["--swing"] + (["--twist-axis", _choose(rng, chaos, "0,1,0", ["0,0,0", "1e300,0,0"])]
                                   if rng.random() < 0.5 else [])
        lo, hi = _choose(rng, chaos, _pick(rng, [(0, 1), (0, 150), (-90, 90), (-1, 1)]),
                         [(1, 0), (0, 0), (-1e308, 1e308), (1e39, 1e40), ("nan", 1), (0, "inf"), (-1e-300, 1e-300),
                          (0, 1e-12)])
        argv += ["--min", str(lo), "--max", str(hi)]
        if rng.random() < 0.3:
            argv += ["--default", str(_choose(rng, chaos, 0, [0.5, 500, "nan", -1e308]))]
        if rng.random() < 0.1:
            argv += ["--mesh", _choose(rng, chaos, "0", ["999", "x", "-1"])]
        if rng.random() < 0.15 and facts["drivers"]:
            argv += ["--driver", _choose(rng, chaos, _pick(rng, facts["drivers"]), ["new", "", "x" * 300])]
        writes = True
    elif action == "axis remove":
        argv = ["axis", "remove", "{rig}", _choose(rng, chaos, _pick(rng, names) if names else "t", ["nosuch", ""])]
        writes = True
    elif action == "example add":
        what, file, data = sculpt_file(rng, facts, chaos)
        if data is not None:
            files[file] = data
        name = _choose(rng, chaos, _pick(rng, ["e", "e2"]), ["", "x" * 300] + facts["examples"][:2])
        argv = ["example", "add", "{rig}", name, *_axis_pose(rng, facts, chaos), "--sculpt", file]
        if rng.random() < 0.3:
            argv += ["--space", _pick(rng, ["rest", "posed"])]
        if rng.random() < 0.1 and joint is not None:
            argv += ["--helper", _choose(rng, chaos, f"{joint}=10,0,0", ["nosuch=1,2,3", f"{joint}=1e39,0,0", "0=x"])]
        action = f"example add ({what})"
        writes = True
    elif action == "example remove":
        argv = ["example", "remove", "{rig}", _choose(rng, chaos, _pick(rng, facts["examples"]) if facts["examples"]
                                                       else "e", ["nosuch", ""])]
        writes = True
    elif action == "tune":
        argv = ["tune", "{rig}"] + (["--kernel", _pick(rng, ["gaussian", "cubic", "linear"])]
                                    if rng.random() < 0.7 else [])
        writes = rng.random() < 0.6
        argv += ["--write"] if writes else []
    elif action == "mirror":
        argv = ["mirror", "{rig}", "--plane", _pick(rng, ["x", "y", "z"])]
        if rng.random() < 0.2:
            argv += ["--map", _choose(rng, chaos, "_L=_R", ["=", "a=a", "x" * 300 + "=y"])]
        writes = True
    else:
        sub = _pick(rng, ["list", "rename", "remove"])
        argv = ["driver", sub, "{rig}"]
        if sub != "list":
            argv += [_choose(rng, chaos, _pick(rng, facts["drivers"]) if facts["drivers"] else "d", ["nosuch", ""])]
        if sub == "rename":
            argv += [_choose(rng, chaos, "renamed", ["", "x" * 300] + facts["drivers"][:1])]
        writes = sub != "list"
    if writes or action == "tune":
        argv += _edit_output(rng, ext, chaos)
    return argv, files, f"{action} (chaos {chaos:g})", writes


def path_argv(rng, ext: str) -> tuple[list[str], str]:
    """A command with odd output paths: ``(argv, what)``."""
    odd = lambda e: _pick(rng, ODD_OUTPUTS).format(ext=e)  # noqa: E731
    command = _pick(rng, ["pose", "pose", "render", "edit", "view"])
    if command == "pose":
        argv = ["pose", "{rig}"]
        first = odd(".npy") if rng.random() < 0.8 else "v.npy"
        argv += ["--vertices", first] if rng.random() < 0.7 else []
        if rng.random() < 0.5 or len(argv) == 2:
            argv += ["--obj", first if rng.random() < 0.2 and len(argv) > 2 else odd(".obj")]
        return argv, "paths pose"
    if command == "render":
        return ["render", "{rig}", "--size", "32x32", "--out", odd(".png")], "paths render"
    if command == "view":
        return ["view", "{rig}", "--screenshot", odd(".png")], "paths view"
    return ["axis", "add", "{rig}", "t", "--min", "0", "--max", "1", "-o", odd(ext)], "paths edit"


def _toml(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, float) and not np.isfinite(value):
        return "nan" if value != value else ("inf" if value > 0 else "-inf")
    return repr(value)


def manifest_argv(rng, facts: dict) -> tuple[list[str], dict, str]:
    """A ``psd check`` run of a manifest with odd values: ``(argv, files to make, what)``."""
    defaults = {"size": "48x32", "references": "refs"}
    case = {"name": "c0", "rig": "{rigname}"}
    what = []
    if facts["axes"] and rng.random() < 0.6:
        name, lo, hi = facts["axes"][0]
        case["pose"] = {name: _pick(rng, [lo, hi, 1e39, -1e308, 0.5 * (lo + hi)])}
    if rng.random() < 0.3:
        case["vertices"] = True
    for _ in range(int(rng.integers(1, 3))):
        key = _pick(rng, ["references", "references", "name", "size", "rig", "camera", "threshold", "mode",
                          "target", "time"])
        value = {"references": ["", " ", "a_file", "folder", "x" * 300, "/", "sub/refs", ".", "pipe", "refs/"],
                 "name": ["", "x" * 300, "a b", ".", "c0", "ü"], "size": ["0x0", "99999x99999", "x", 5, "48x32"],
                 "rig": ["missing.glb", "", "arm", "folder", "{rigname}"], "camera": ["30,10,2", "nan,0,1", "0,0,0"],
                 "threshold": [-1, 1e39, 3], "mode": ["ssd", "psd", "x"], "target": [[0, 0, 0], [1e39, 0, 0]],
                 "time": [0.5, -1, 1e39]}[key]
        v = _pick(rng, value)
        (defaults if key in ("references", "size") and rng.random() < 0.5 else case)[key] = v
        what.append(f"{key}={str(v)[:20]!r}")
    cases = [case] + ([dict(case)] if rng.random() < 0.1 else [])
    text = "[defaults]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in defaults.items())
    text += "".join("\n[[case]]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in c.items()) for c in cases)
    argv = ["check", "m.toml"]
    if rng.random() < 0.6:
        argv.append("--update")
    if rng.random() < 0.4:
        argv += ["--junit", _pick(rng, ["j.xml", "DIR/", "folder", "a_file/j.xml", "x" * 300 + ".xml", "",
                                        "refs/j.xml"])]
    if rng.random() < 0.3:
        argv += ["--out", _pick(rng, ["fails", "a_file", "folder", "x" * 300, "", "refs"])]
    return argv, {"m.toml": text.encode()}, "manifest " + " ".join(what)


def clip_argv(rng) -> list[str]:
    fps = _pick(rng, ["1", "24", "1000", "1e-3", "1e6", "0", "-1", "nan"])
    out = _pick(rng, ["frames/f_%03d.png", "frames/f_%03d.png", "clip.gif", "clip.apng", "f.png", "f_%d_%d.png"])
    return ["render", "{rig}", "--animation", "0", "--fps", fps, "--max-frames", _pick(rng, ["40", "40", "1", "0",
            "200"]), "--size", _pick(rng, ["32x32", "16x8192", "32x32"]), "--out", out]


def make_case(seed: int, index: int, srcs: list[Path]) -> dict:
    """The case ``index`` of a run: source, mutation, command line (deterministic in ``seed``)."""
    rng = np.random.default_rng([seed, index])
    kind = _pick(rng, KINDS)
    if kind == "clip":
        animated = [s for s in srcs if rig_facts(s)["animations"] and s.suffix == ".glb"]
        src = animated[int(rng.integers(len(animated)))]
    elif kind in ("edit", "manifest"):  # the rigs more often: their edits reach the pose space
        src = srcs[int(rng.integers(len(srcs)))] if rng.random() < 0.5 else srcs[int(rng.integers(2))]
    else:
        src = srcs[int(rng.integers(len(srcs)))]
    data = src.read_bytes()
    is_glb = data[:4] == b"glTF"
    ext = ".glb" if is_glb else ".gltf"
    doc: dict = {}
    case = {"index": index, "source": str(src), "glb": is_glb, "files": {}, "writes": False}
    if kind == "bytes" or (kind == "values" and not is_glb):
        what, blob = mutate_bytes(data, rng)
    elif kind == "values":
        what, blob = mutate_values(data, rng)
        doc = split_glb(data)[0]
    elif kind == "float32" and is_glb and rng.random() < 0.3:
        doc, rest = split_glb(data)
        b = bytearray(rest)
        value = float(_pick(rng, FLOAT32_EDGES))
        at = 8 + 4 * int(rng.integers(0, (len(b) - 8) // 4))
        with np.errstate(all="ignore"):  # beyond float32 it is stored as infinity: the loader's finite check
            b[at:at + 4] = np.array([value]).astype("<f4").tobytes()
        what, blob = f"float32 bytes at {at} -> {value:g}", join_glb(doc, bytes(b))
    else:
        doc, rest = split_glb(data) if is_glb else (json.loads(data), b"")
        if kind == "structure":
            what = mutate_structure(doc, rng)
        elif kind == "psd":
            what = mutate_psd(doc, rng)
        elif kind == "float32":
            what = mutate_float32(doc, rng)
        elif kind in ("edit", "manifest", "paths") and rng.random() < 0.35:
            what = _pick(rng, [mutate_psd, mutate_structure, mutate_float32])(doc, rng)
        elif kind == "clip" and rng.random() < 0.5:
            what, rest = set_key_time(doc, rest, float(_pick(rng, [1e30, 1e9, 1e8, 3600.0, 20.0])))
        else:
            what = "no mutation" if kind != "options" else "options only"
        blob = join_glb(doc, rest) if is_glb else json.dumps(doc).encode()
    case.update(mutation=f"{kind}: {what}", blob=blob, options=[])
    if kind == "edit":
        argv, files, action, writes = edit_argv(rng, rig_facts(src), ext)
        case.update(command=argv[0], argv=argv, files=files, writes=writes)
        case["mutation"] += f"; {action}"
    elif kind == "paths":
        argv, action = path_argv(rng, ext)
        case.update(command=argv[0], argv=argv, writes=argv[0] == "axis")
        case["mutation"] += f"; {action}"
    elif kind == "manifest":
        argv, files, action = manifest_argv(rng, rig_facts(src))
        case.update(command="check", argv=argv, files=files)
        case["mutation"] += f"; {action}"
    elif kind == "clip":
        case.update(command="render", argv=clip_argv(rng))
    else:
        command = _pick(rng, ["info", "pose", "pose", "render"]) if kind != "options" else \
            _pick(rng, ["pose", "render"])
        extra = options(rng, doc) if command != "info" and (kind == "options" or rng.random() < 0.3) else []
        case.update(command=command, options=extra)
    return case


# ------------------------------------------------------------------------------------------------ running
def _argv(case: dict, path: Path, out: Path) -> list[str]:
    if "argv" in case:  # the edit, paths, manifest and clip kinds: run in the case's folder, names relative to it
        return [a.replace("{rig}", path.name) for a in case["argv"]]
    if case["command"] == "info":
        return ["info", str(path)]
    if case["command"] == "pose":
        return ["pose", str(path), "--vertices", str(out / "v.npy"), *case["options"]]
    return ["render", str(path), "--out", str(out / "r.png"), "--size", "64x64", *case["options"]]


#: Made in every case's folder before it runs: odd outputs and sculpts name them (a folder, a file, a FIFO).
SPECIALS = ("folder", "folder.obj", "a_file", "pipe", "pipe.npy")


def _make_specials(work: Path) -> None:
    for name in SPECIALS:
        if name.startswith("folder"):
            (work / name).mkdir()
        elif name.startswith("pipe"):
            os.mkfifo(work / name)
        else:
            (work / name).write_text("a file, not a folder")


def _listing(work: Path) -> dict[str, tuple]:
    out = {}
    for root, dirs, files in os.walk(work):
        for name in dirs + files:
            p = Path(root) / name
            st = os.lstat(p)
            out[str(p.relative_to(work))] = (st.st_mode >> 12, st.st_size if not os.path.isdir(p) else 0)
    return out


def _written(case: dict, argv: list[str], path: Path) -> Path | None:
    """The file an edit that exited 0 wrote: its ``-o``, or the rig in place (None: a device, a FIFO)."""
    out = argv[argv.index("-o") + 1] if "-o" in argv else str(path)
    target = path.parent / out
    try:
        return target if target.is_file() else None
    except (OSError, ValueError):  # a name no file can have: the edit wrote nothing there (tune found nothing)
        return None


def _post_checks(case: dict, argv: list[str], path: Path, work: Path, before: dict, code: int) -> dict:
    """In the child, after ``main``: what was left behind, changed, or written unloadable."""
    from viewer.commands.main import main

    found: dict = {}
    after = _listing(work)
    new = sorted(k for k in after if k not in before)
    temporaries = [k for k in after if Path(k).name.startswith(".") and
                   (Path(k).name.endswith(".tmp") or ".check." in Path(k).name)]
    if code == 2 and new:
        found["leftover"] = new[:5]
    elif temporaries:
        found["leftover"] = temporaries[:5]
    changed = not path.is_file() or path.read_bytes() != case["blob"]
    in_place = case.get("writes") and code == 0 and "-o" not in argv
    if changed and not in_place:
        found["changed"] = True
    if case.get("writes") and code == 0:
        written = _written(case, argv, path)
        if written is not None:
            err, out = io.StringIO(), io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                info = main(["info", str(written)])
            if info != 0:
                same = written == path and not changed
                found["unloadable"] = (f"psd info {written.name}" + (" (unchanged: the edit accepted a file psd "
                                       "refuses)" if same else "") + f": {err.getvalue().strip()[-500:]}")
    if code == 0 and case["command"] in ("info", "pose", "render"):
        lost = _rotation_lost(path)
        if lost:
            found["silent_loss"] = lost
    return found


def _rotation_lost(path: Path) -> str | None:
    """A node rotation that loaded as something other than a unit quaternion (lost in normalisation)."""
    try:
        import warnings

        from viewer.io.gltf import load_scene

        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            scene = load_scene(str(path))
    except Exception:  # noqa: BLE001 - refused or broken: not this check's business
        return None
    for i, node in enumerate(scene.nodes):
        n = float(np.linalg.norm(np.asarray(node.rotation, np.float64)))
        if not abs(n - 1.0) < 1e-3:
            return f"node {i} rotation {list(map(float, node.rotation))} has length {n:g}"
    return None


def run_in_child(case: dict, folder: Path) -> dict:
    """Write the case's file, run ``main`` on it in a forked child with the limits, return its raw outcome."""
    suffix = ".glb" if case["glb"] else ".gltf"
    src = Path(case["source"])
    work = folder / f"case{case['index']}"
    work.mkdir()
    for sibling in src.parent.iterdir():  # external buffers and images travel with a .gltf
        if sibling.is_file() and sibling.suffix in (".bin", ".png", ".jpg", ".jpeg"):
            shutil.copy(sibling, work / sibling.name)
    path = work / ("fuzz" + suffix)
    path.write_bytes(case["blob"])
    _make_specials(work)
    for name, data in case.get("files", {}).items():
        (work / name).write_bytes(data.replace(b"{rigname}", path.name.encode()))
    argv = _argv(case, path, work)
    before = _listing(work)
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: limits, then main, then the outcome through the pipe
        os.close(read_fd)
        code = 1
        payload: dict = {}
        try:
            resource.setrlimit(resource.RLIMIT_AS, (CASE_MEMORY_BYTES, CASE_MEMORY_BYTES))
            os.chdir(work)
            os.environ.pop("DISPLAY", None)  # psd view draws its fallback picture
            os.environ.pop("WAYLAND_DISPLAY", None)
            import viewer.io.atomic
            from viewer.commands.main import main

            viewer.io.atomic.FIFO_WAIT_SECONDS = 0.2  # a FIFO nobody reads: refused soon
            err, out = io.StringIO(), io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                try:
                    code = main(argv)
                except SystemExit as e:
                    code = e.code if isinstance(e.code, int) else 2
                except MemoryError:
                    payload["memory"] = True
                except BaseException:  # noqa: BLE001 - what the harness looks for
                    payload["traceback"] = traceback.format_exc()[-2000:]
            payload.update(code=code, stderr=err.getvalue()[-4000:], stdout=out.getvalue()[-2000:])
            if "traceback" not in payload and "memory" not in payload:
                payload.update(_post_checks(case, argv, path, work, before, code))
            if code == 0 and case["command"] == "pose" and "argv" not in case:
                payload["rest_spread"] = _rest_spread(path)
        except BaseException:  # noqa: BLE001
            payload = {"code": 1, "traceback": traceback.format_exc()[-2000:], "stderr": ""}
        with os.fdopen(write_fd, "wb") as fh:
            fh.write(pickle.dumps(payload))
        os._exit(0)
    os.close(write_fd)
    deadline = time.monotonic() + CASE_SECONDS
    chunks = []
    os.set_blocking(read_fd, False)
    status = None
    while True:
        try:
            chunk = os.read(read_fd, 1 << 16)
            if chunk:
                chunks.append(chunk)
            elif status is not None:
                break
        except BlockingIOError:
            pass
        if status is None:
            done, status_code = os.waitpid(pid, os.WNOHANG)
            if done:
                status = status_code
                continue
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(read_fd)
            return {"timeout": True}
        time.sleep(0.002)
    os.close(read_fd)
    if not chunks:
        return {"memory": True, "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None}
    result = pickle.loads(b"".join(chunks))
    result["outputs"] = {p.name: p for p in work.iterdir() if p.name in ("v.npy", "r.png") and "argv" not in case}
    return result


def _rest_spread(path: Path) -> float | None:
    """The bounding-box diagonal of the mutated file's own rest mesh (what it asks for, before any deformation)."""
    try:
        import warnings

        from viewer.io.rigs import load_rig

        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            p = load_rig(str(path)).geometry.positions
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    except Exception:  # noqa: BLE001
        return None


def classify(case: dict, result: dict, reference_spread: dict) -> str:
    if result.get("timeout"):
        return "timeout"
    if result.get("memory"):
        return "memory"
    if result.get("traceback"):
        return "traceback"
    lines = [ln for ln in result.get("stderr", "").splitlines() if ln.strip()]
    if any("internal error" in ln for ln in lines):
        return "internal"
    if any(ln.startswith("psd: error: out of memory") for ln in lines):
        return "memory"  # main's MemoryError exit: an allocation nothing bounded
    if any(not ln.startswith(("psd: warning:", "psd: error:", "psd view:")) for ln in lines):
        return "stray"
    for found in ("unloadable", "leftover", "changed", "silent_loss"):
        if result.get(found):
            return found
    code = result.get("code")
    if code == 2:
        errors = [ln for ln in lines if ln.startswith("psd: error:")]
        return "refused" if len(errors) == 1 and lines[-1] == errors[0] else "multiline"
    if code == 1 and case["command"] == "check":
        return "ok"  # a difference, or a missing reference
    if code != 0:
        return "traceback"
    vertices = result.get("outputs", {}).get("v.npy")
    if vertices is not None:
        v = np.load(vertices)
        if not np.isfinite(v).all():
            return "nonfinite"
        spread = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
        # absurd: far wider than the unmutated file's result *and* than the mutated file's own rest mesh (a file
        # whose vertices are 1e5 apart deforms to a result that size, faithfully)
        ref = max(reference_spread.get(case["source"]) or 0.0, result.get("rest_spread") or 0.0)
        warned = any(ln.startswith("psd: warning:") for ln in lines)
        if ref and spread > ABSURD_SPREAD * ref and not warned:
            return "absurd"
    return "ok"


def reference_spreads(srcs: list[Path]) -> dict:
    """The bounding-box diagonal of each unmutated source's default ``psd pose`` result."""
    from viewer.io.rigs import load_rig

    out = {}
    for src in srcs:
        try:
            v = load_rig(str(src)).deform()
            out[str(src)] = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
        except Exception:  # noqa: BLE001 - a sample without a deformable node: no reference
            pass
    return out


def run(cases: int, seed: int, *, start: int = 0, echo=None) -> tuple[collections.Counter, list[dict]]:
    """Run cases ``start .. start + cases - 1`` of ``seed``; returns the counts by class and the failing cases
    (mutation, class, detail). Two runs with disjoint ranges use two cores."""
    # Every module a command imports lazily, imported once here and inherited by every forked child: the cases
    # then run the code as it was when the campaign started (and start faster).
    import viewer.commands.main
    import viewer.commands.pictures
    import viewer.commands.render
    import viewer.gpu.readback
    import viewer.gpu.session
    import viewer.io.rigs

    viewer.commands.main.build_parser()  # imports every command module

    assert viewer.commands.render and viewer.commands.pictures and viewer.gpu.readback and viewer.gpu.session \
        and viewer.io.rigs

    srcs = sources()
    spreads = reference_spreads(srcs)
    counts: collections.Counter = collections.Counter()
    kinds: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)  # outcomes by mutation kind
    failures: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="psd-fuzz-") as tmp:
        folder = Path(tmp)
        for index in range(start, start + cases):
            case = make_case(seed, index, srcs)
            result = run_in_child(case, folder)
            outcome = classify(case, result, spreads)
            counts[outcome] += 1
            kinds[case["mutation"].split(":")[0]][outcome] += 1
            if outcome in FAILURES:
                detail = result.get("traceback") or result.get(outcome) or result.get("stderr") or ""
                failures.append({"index": index, "class": outcome, "source": Path(case["source"]).name,
                                 "mutation": case["mutation"], "command": case["command"],
                                 "options": case.get("argv", case["options"]), "detail": str(detail)[-600:]})
            shutil.rmtree(folder / f"case{index}", ignore_errors=True)
            if echo and (index + 1) % 500 == 0:
                echo(f"{index + 1} cases: {dict(counts)}")
    run.kinds = {k: dict(v) for k, v in kinds.items()}  # the table by kind, for the report
    return counts, failures


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=int(os.environ.get("PSD_FUZZ_CASES", 300)))
    p.add_argument("--seed", type=int, default=int(os.environ.get("PSD_FUZZ_SEED", 20261215)))
    p.add_argument("--start", type=int, default=0, help="first case index (split a long run over processes)")
    p.add_argument("--report", metavar="OUT.json")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    counts, failures = run(a.cases, a.seed, start=a.start, echo=lambda s: print(s, flush=True))
    print(f"{a.cases} cases, seed {a.seed}, {time.perf_counter() - t0:.0f} s")
    for name in CLASSES:
        print(f"  {name:10s} {counts.get(name, 0)}")
    for f in failures[:50]:
        print(f"FAIL {f['class']} #{f['index']} {f['source']} {f['mutation']} {f['command']} {f['options']}\n"
              f"     {f['detail'].strip().splitlines()[-1] if f['detail'].strip() else ''}")
    for kind, outcomes in sorted(getattr(run, "kinds", {}).items()):
        print(f"  {kind:10s} " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
    if a.report:
        Path(a.report).write_text(json.dumps({"counts": dict(counts), "kinds": getattr(run, "kinds", {}),
                                              "seed": a.seed, "start": a.start, "failures": failures}, indent=1))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
