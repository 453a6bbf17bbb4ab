"""A seeded, bounded fuzz pass over valid sample files: every mutation must load or raise PsdError, nothing else.

Mutations (docs/reliability.md): truncation, byte flips, and edits of counts, indices and offsets in the JSON.
300 mutations in all with a fixed seed, so a failure reproduces; the seed and mutation are in the failure message.
"""

from __future__ import annotations

import json
import shutil
import struct

import numpy as np
import pytest

from viewer.errors import InternalError, PsdError
from viewer.io.gltf import Limits, load_scene
from viewer.paths import assets_dir

SEED = 20240611
PER_KIND = 25  # per source file and mutation kind: 4 sources x 3 kinds x 25 = 300 mutations
SOURCES = [
    ("SimpleSkin", "glTF-Embedded", "SimpleSkin.gltf"),
    ("SimpleMorph", "glTF", "SimpleMorph.gltf"),
    ("RiggedSimple", "glTF-Binary", "RiggedSimple.glb"),
    ("AnimatedMorphCube", "glTF-Binary", "AnimatedMorphCube.glb"),
]
# Keep hostile sizes small so a mutation that passes the checks cannot take long to decode.
FUZZ_LIMITS = Limits(max_accessor_elements=4_000_000)
INT_KEYS = ("count", "byteOffset", "byteLength", "byteStride", "bufferView", "buffer", "componentType", "indices",
            "POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0", "mesh", "skin", "input", "output", "sampler", "node",
            "inverseBindMatrices", "mode", "scene", "skeleton")


def split_glb(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    return doc, data[20 + n:]


def join_glb(doc: dict, rest: bytes) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def int_slots(obj, path=()):
    """Every (container, key) whose value is an int under a key we mutate, plus index-list entries."""
    out = []
    stack = [(obj, path)]
    while stack:
        o, p = stack.pop()
        items = o.items() if isinstance(o, dict) else enumerate(o)
        for k, v in items:
            if isinstance(v, (dict, list)):
                stack.append((v, p + (k,)))
            elif isinstance(v, int) and not isinstance(v, bool) and (k in INT_KEYS or isinstance(o, list)):
                out.append((o, k))
    return out


def mutate_json(doc: dict, rng: np.random.Generator) -> str:
    slots = int_slots(doc)
    container, key = slots[rng.integers(len(slots))]
    old = container[key]
    choices = [-1, 0, 1, old + 1, old - 1, old * 2, old + 3, 2**31, 2**32 + 1, 2**62, 10**9, 5121, 5126, 3.5, "x",
               None]
    new = choices[rng.integers(len(choices))]
    container[key] = new
    return f"{key}: {old!r} -> {new!r}"


def mutations(data: bytes, is_glb: bool, rng: np.random.Generator):
    for _ in range(PER_KIND):
        cut = int(rng.integers(0, len(data)))
        yield f"truncate at {cut}", data[:cut]
    for _ in range(PER_KIND):
        b = bytearray(data)
        where = rng.integers(0, len(b), size=int(rng.integers(1, 9)))
        for w in where:
            b[w] ^= 1 << int(rng.integers(8))
        yield f"flip bytes {sorted(int(w) for w in where)}", bytes(b)
    for _ in range(PER_KIND):
        if is_glb:
            doc, rest = split_glb(data)
            what = mutate_json(doc, rng)
            yield what, join_glb(doc, rest)
        else:
            doc = json.loads(data)
            what = mutate_json(doc, rng)
            yield what, json.dumps(doc).encode()


@pytest.mark.parametrize("source", SOURCES, ids=[s[0] for s in SOURCES])
def test_mutations_load_or_raise_psd_error(tmp_path, source):
    folder = assets_dir() / "samples" / source[0] / source[1]
    work = tmp_path / "asset"
    shutil.copytree(folder, work)  # external .bin files travel with the .gltf
    data = (work / source[2]).read_bytes()
    rng = np.random.default_rng([SEED, SOURCES.index(source)])
    target = work / ("fuzz" + (".glb" if source[2].endswith(".glb") else ".gltf"))
    outcomes = {"loaded": 0, "refused": 0}
    for what, blob in mutations(data, source[2].endswith(".glb"), rng):
        target.write_bytes(blob)
        try:
            load_scene(target, limits=FUZZ_LIMITS)
            outcomes["loaded"] += 1
        except InternalError as exc:  # the loader's catch-all: a bug of ours, however politely worded
            pytest.fail(f"{source[0]} mutation '{what}' reached the loader's catch-all: {exc}")
        except PsdError as exc:
            assert str(exc) and "(file " in str(exc), what  # one line that names the file
            outcomes["refused"] += 1
        except BaseException as exc:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{source[0]} mutation '{what}' raised {type(exc).__name__}: {exc}")
    assert sum(outcomes.values()) == 3 * PER_KIND
    assert outcomes["refused"] > 0  # the mutations do hit the checks
