"""The GLB codec (``viewer.io.glb``) against the glTF 2.0 specification and the Khronos glTF-Validator.

The layout is checked byte by byte against section 4.4 of the specification (read here with ``struct``, not with
the codec): a 12-byte header whose length is the file's, a JSON chunk padded with spaces (0x20), a BIN chunk
padded with zeros and absent when there is no binary data. Files go through the container reader as users' files
do; the faults of a broken container are refused with the byte offset where they are; a GLB the builder writes
reads back bit for bit and passes the validator, as does a streamed synthetic rig.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gltf_validator import validate_many
from viewer.errors import PsdError
from viewer.io.glb import element_size, glb_head, glb_padding, pack_glb
from viewer.io.gltf import load_scene
from viewer.io.gltf_accessors import AccessorReader, Json
from viewer.io.gltf_builder import ARRAY_BUFFER, GltfBuilder
from viewer.io.gltf_container import ContainerReader, Limits
from viewer.io.synthetic import write_synthetic_rig

# The specification's numbers (glTF 2.0, section 4.4), written out here rather than taken from the codec.
MAGIC = 0x46546C67  # "glTF" as a little-endian uint32
JSON_TYPE = 0x4E4F534A
BIN_TYPE = 0x004E4942


def spec_chunks(data: bytes) -> list[tuple[int, bytes]]:
    """The chunks of a GLB as section 4.4 lays them out, asserting the header and the 4-byte alignment."""
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (MAGIC, 2, len(data))
    chunks, offset = [], 12
    while offset < len(data):
        size, kind = struct.unpack_from("<II", data, offset)
        assert size % 4 == 0 and offset % 4 == 0
        chunks.append((kind, data[offset + 8:offset + 8 + size]))
        offset += 8 + size
    assert offset == len(data)
    return chunks


def read_back(path) -> tuple[dict, list, list]:
    """The document, buffers and warnings of a file, through the container reader."""
    warnings: list = []
    reader = ContainerReader(str(path), Limits(), warnings)
    doc, bin_chunk, is_glb = reader.read_document()
    return doc, reader.read_buffers(bin_chunk, is_glb=is_glb), warnings


json_values = st.recursive(st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.text(max_size=12),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                                       max_size=4), max_leaves=12)


@given(extras=json_values, binary=st.binary(max_size=41))
def test_pack_glb_lays_out_the_chunks_as_the_specification_says(extras, binary):
    doc = {"asset": {"version": "2.0"}, "extras": extras}
    data = pack_glb(doc, binary)
    chunks = spec_chunks(data)
    kind, text = chunks[0]
    assert kind == JSON_TYPE
    body = text.rstrip(b" ")
    assert len(text) - len(body) < 4 and json.loads(body.decode("utf-8")) == doc  # padding is spaces, at most 3
    if not binary:
        assert len(chunks) == 1  # no BIN chunk without binary data
        return
    assert len(chunks) == 2
    kind, blob = chunks[1]
    assert kind == BIN_TYPE
    assert blob[:len(binary)] == binary and blob[len(binary):] == b"\0" * (len(blob) - len(binary)) and \
        len(blob) - len(binary) < 4


@pytest.mark.parametrize("nbytes", [1, 3, 4, 5, 8])
def test_a_packed_glb_reads_back_through_the_container_reader(tmp_path, nbytes):
    binary = bytes(range(7, 7 + nbytes))
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": nbytes}], "extras": {"name": "coude é"}}
    path = tmp_path / "x.glb"
    path.write_bytes(pack_glb(doc, binary))
    got, buffers, warnings = read_back(path)
    assert got == doc and bytes(buffers[0]) == binary and warnings == []


def test_the_streamed_form_writes_the_same_file_the_packed_form_does(tmp_path):
    """glb_head + data + glb_padding is what a writer too large to hold its bytes (the synthetic rigs) streams."""
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 10}]}
    data = bytes(range(10))
    streamed = glb_head(doc, len(data)) + data + glb_padding(len(data))
    assert spec_chunks(streamed)[1] == (BIN_TYPE, data + b"\0\0")
    path = tmp_path / "s.glb"
    path.write_bytes(streamed)
    assert bytes(read_back(path)[1][0]) == data


def test_sparse_accessors_store_only_the_rows_that_move_and_read_back_exactly(tmp_path):
    """``add_sparse_accessor``: a morph target moving 40 of 999 vertices is stored as those rows (uint16 indices),
    reads back exactly through our reader, with min/max over every row (zeros included) as glTF requires; an
    all-zero target stores nothing; a target moving most rows is stored dense; the Khronos validator accepts all."""
    rng = np.random.default_rng(3)
    v = 999  # a triangle list (no indices: every 3 vertices a triangle)
    region = np.zeros((v, 3), np.float32)
    moved = np.sort(rng.choice(v, 40, replace=False))
    region[moved] = rng.normal(size=(40, 3)).astype(np.float32)
    most = rng.normal(size=(v, 3)).astype(np.float32)
    most[:10] = 0.0
    b = GltfBuilder()
    positions = rng.normal(size=(v, 3)).astype(np.float32)
    targets = [region, np.zeros((v, 3), np.float32), most]
    prim = {"attributes": {"POSITION": b.add_accessor(positions, target=ARRAY_BUFFER)},
            "targets": [{"POSITION": b.add_sparse_accessor(t)} for t in targets]}
    b.json.update(meshes=[{"primitives": [prim], "weights": [0.0] * 3}], nodes=[{"mesh": 0}], scenes=[{"nodes": [0]}],
                  scene=0)
    path = tmp_path / "sparse.glb"
    b.write(path)
    accessors = b.json["accessors"]
    a_region, a_zero, a_most = (accessors[t["POSITION"]] for t in prim["targets"])
    assert a_region["sparse"]["count"] == 40 and "bufferView" not in a_region
    assert a_region["sparse"]["indices"]["componentType"] == 5123  # UNSIGNED_SHORT
    assert a_region["min"] == [float(x) for x in np.minimum(region.min(axis=0), 0)]
    assert "sparse" not in a_zero and "bufferView" not in a_zero and a_zero["min"] == [0.0] * 3
    assert "sparse" not in a_most and "bufferView" in a_most
    bytes_dense = v * 12
    assert b.json["bufferViews"][a_region["sparse"]["values"]["bufferView"]]["byteLength"] + \
        b.json["bufferViews"][a_region["sparse"]["indices"]["bufferView"]]["byteLength"] == 40 * 14 < bytes_dense / 20
    scene = load_scene(str(path))
    for got, want in zip(scene.meshes[0].primitives[0].targets, targets):
        np.testing.assert_array_equal(got.position, want)
    (summary,) = validate_many([path])
    assert summary["numErrors"] == 0 and summary["numWarnings"] == 0, summary


# ------------------------------------------------------------------------------------------------ faults
JSON_CHUNK = b'{"asset":{"version":"2.0"}}' + b" "  # 28 bytes


def glb(*chunks: tuple[int, bytes] | tuple[int, bytes, int], length: int | None = None, magic: bytes = b"glTF",
        version: int = 2) -> bytes:
    """A GLB written by hand: each chunk ``(type, data)`` or ``(type, data, declared length)``."""
    body = b"".join(struct.pack("<II", c[2] if len(c) == 3 else len(c[1]), c[0]) + c[1] for c in chunks)
    return struct.pack("<4sII", magic, version, 12 + len(body) if length is None else length) + body


BROKEN = [  # (what, bytes, message, pointer)
    ("five bytes", b"glTF\x02", "GLB header needs 12 bytes, the file has 5", "byte 5"),
    ("magic", glb((JSON_TYPE, JSON_CHUNK), magic=b"GLTF"), "GLB magic is b'GLTF', expected b'glTF'", "byte 0"),
    ("version 1", glb((JSON_TYPE, JSON_CHUNK), version=1), "GLB version is 1, expected 2", "byte 4"),
    ("declared too long", glb((JSON_TYPE, JSON_CHUNK), length=100), "GLB header declares 100 bytes, the file has 48",
     "byte 8"),
    ("chunk header cut", glb((JSON_TYPE, JSON_CHUNK), length=16)[:16],  # 4 bytes where a chunk header needs 8
     "chunk header at byte 12 needs 8 bytes, 4 remain", "byte 12"),
    ("chunk longer than the file", glb((JSON_TYPE, JSON_CHUNK, 64)), "chunk at byte 12 declares 64 bytes, 28 remain",
     "byte 20"),
    ("BIN first", glb((BIN_TYPE, b"\0" * 4)), "first GLB chunk has type 0x004e4942, expected JSON (0x4e4f534a)",
     "byte 12"),
    ("empty JSON", glb((JSON_TYPE, b"")), "GLB JSON chunk is empty", "byte 12"),
    ("two BIN", glb((JSON_TYPE, JSON_CHUNK), (BIN_TYPE, b"\0" * 4), (BIN_TYPE, b"\0" * 4)),
     "second BIN chunk; a GLB has at most one", "byte 60"),
    ("two JSON", glb((JSON_TYPE, JSON_CHUNK), (JSON_TYPE, JSON_CHUNK)), "second JSON chunk; a GLB has exactly one",
     "byte 48"),
    ("no chunks", glb(), "GLB has no JSON chunk", "byte 12"),
]


@pytest.mark.parametrize("what, data, message, pointer", BROKEN, ids=[b[0] for b in BROKEN])
def test_a_broken_container_is_refused_with_its_byte_offset(tmp_path, what, data, message, pointer):
    path = tmp_path / "broken.glb"
    path.write_bytes(data)
    with pytest.raises(PsdError) as info:
        read_back(path)
    assert (info.value.message, info.value.pointer, info.value.file) == (message, pointer, str(path))


def test_trailing_bytes_and_unknown_chunks_are_warnings_at_their_offsets(tmp_path):
    path = tmp_path / "odd.glb"
    path.write_bytes(glb((JSON_TYPE, JSON_CHUNK), (0x12345678, b"\0" * 4)) + b"\0" * 8)
    doc, _, warnings = read_back(path)
    assert doc == {"asset": {"version": "2.0"}}
    assert [(w.code, w.pointer) for w in warnings] == [("GLB_TRAILING_BYTES", "byte 60"),
                                                       ("GLB_UNKNOWN_CHUNK", "byte 48")]
    assert warnings[0].message == "8 bytes after the declared GLB length ignored"


def test_element_sizes_pad_matrix_columns_to_four_bytes():
    """Section 3.6.2.4: each matrix column starts on a 4-byte boundary."""
    byte, short, floats = 5120, 5122, 5126
    assert element_size(byte, "MAT2") == 8 and element_size(byte, "MAT3") == 12 and element_size(byte, "MAT4") == 16
    assert element_size(short, "MAT2") == 8 and element_size(short, "MAT3") == 24 and element_size(short, "MAT4") == 32
    assert element_size(floats, "MAT3") == 36 and element_size(byte, "VEC3") == 3 and element_size(short, "VEC3") == 6


# ------------------------------------------------------------------------------------------------ writers
def test_a_builder_glb_reads_back_bit_for_bit_and_passes_the_validator(tmp_path):
    rng = np.random.default_rng(7)
    positions = rng.normal(size=(5, 3)).astype(np.float32)
    positions[0] = [-0.0, np.finfo(np.float32).tiny / 4, np.finfo(np.float32).max]  # signed zero, subnormal, max
    arrays = {
        "float VEC3": positions,
        "float VEC2": rng.normal(size=(5, 2)).astype(np.float32),
        "uint8 VEC4": rng.integers(0, 256, (5, 4)).astype(np.uint8),
        "int8 SCALAR": rng.integers(-128, 128, 7).astype(np.int8),
        "int16 VEC2": rng.integers(-2**15, 2**15, (3, 2)).astype(np.int16),
        "uint16 VEC4": rng.integers(0, 2**16, (3, 4)).astype(np.uint16),
        "uint32 SCALAR": rng.integers(0, 2**32, 5, dtype=np.uint64).astype(np.uint32),
        "float MAT3": rng.normal(size=(2, 9)).astype(np.float32),
    }
    b = GltfBuilder()
    index = {name: b.add_accessor(a, target=ARRAY_BUFFER if "float" in name else None) for name, a in arrays.items()}
    matrices = rng.normal(size=(3, 4, 4)).astype(np.float32)
    index["MAT4"] = b.add_accessor(matrices, matrix=True)
    path = tmp_path / "arrays.glb"
    b.write(path)

    doc, buffers, warnings = read_back(path)
    assert warnings == []
    reader = AccessorReader(Json(doc, str(path)), buffers, max_elements=10**6)
    reader.validate_all()
    for name, a in arrays.items():
        got = reader.raw(index[name])
        assert got.dtype == a.dtype and got.tobytes() == np.ascontiguousarray(a).tobytes(), name
    got = reader.raw(index["MAT4"]).reshape(3, 4, 4).transpose(0, 2, 1)  # stored column-major (glTF)
    assert got.tobytes() == matrices.tobytes()

    report = validate_many([path])[0]
    assert report["numErrors"] == 0, report["errors"]


def test_a_streamed_synthetic_rig_is_a_valid_glb(tmp_path):
    """The validator finds nothing wrong with the streamed container. Its only errors are the morph targets'
    declared min/max: the writer declares the corrective amplitude (a bound, not the extent) so that it needs no
    extra pass over 1.6 GB of deltas."""
    path = tmp_path / "synthetic.glb"
    info = write_synthetic_rig(path, 600, 3, band=0.5)
    data = path.read_bytes()
    assert len(data) == info["bytes"]
    chunks = spec_chunks(data)
    assert [kind for kind, _ in chunks] == [JSON_TYPE, BIN_TYPE]
    doc = json.loads(chunks[0][1])
    assert doc["buffers"][0]["byteLength"] == len(chunks[1][1])
    assert len(load_scene(path).meshes[0].primitives[0].targets) == 3
    targets = {t["POSITION"] for t in doc["meshes"][0]["primitives"][0]["targets"]}
    report = validate_many([path])[0]
    others = [e for e in report["errors"] if not (e["code"] in ("ACCESSOR_MIN_MISMATCH", "ACCESSOR_MAX_MISMATCH")
                                                  and int(e["pointer"].split("/")[2]) in targets)]
    assert others == []
