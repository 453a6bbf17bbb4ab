"""The one GLB codec: glTF's binary tables and the GLB container (glTF 2.0, sections 3.6 and 4.4).

The tables name binary data the same way for every reader and writer: the component types (numpy dtype ↔
``componentType``, with the names messages use), the accessor types (``SCALAR`` .. ``MAT4`` ↔ components, with the
column padding of small matrices), the bufferView targets. The container is packed by :func:`pack_glb` (or, for a
file too large to hold, streamed: :func:`glb_head`, the binary data, :func:`glb_padding`) and unpacked by
:func:`unpack_glb`, which bounds every chunk by the bytes present and names the byte offset of each fault.

Readers: ``viewer.io.gltf_container`` (files), ``viewer.io.gltf_accessors`` (accessor data). Writers:
``viewer.io.gltf_builder`` (new files), ``viewer.io.gltf_document`` (lossless edits), ``viewer.io.synthetic``
(streamed rigs of any size).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping

import numpy as np

from viewer.errors import PsdError, PsdWarning

# ---------------------------------------------------------------------------------------------- the tables
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
#: componentType -> little-endian numpy dtype (glTF binary data is little-endian).
COMPONENT_DTYPES: dict[int, np.dtype] = {
    BYTE: np.dtype("<i1"),
    UNSIGNED_BYTE: np.dtype("<u1"),
    SHORT: np.dtype("<i2"),
    UNSIGNED_SHORT: np.dtype("<u2"),
    UNSIGNED_INT: np.dtype("<u4"),
    FLOAT: np.dtype("<f4"),
}
#: componentType -> its name in the glTF specification, for messages.
COMPONENT_NAMES: dict[int, str] = {BYTE: "BYTE", UNSIGNED_BYTE: "UNSIGNED_BYTE", SHORT: "SHORT",
                                   UNSIGNED_SHORT: "UNSIGNED_SHORT", UNSIGNED_INT: "UNSIGNED_INT", FLOAT: "FLOAT"}
#: numpy dtype -> componentType, for writers (the dtypes numpy arrays of this machine's byte order compare equal to).
COMPONENT_TYPES: dict[np.dtype, int] = {dtype: code for code, dtype in COMPONENT_DTYPES.items()}
#: The componentTypes an index accessor (``primitive.indices``, sparse indices) may have.
INDEX_COMPONENTS = (UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT)

#: accessor type -> (columns, rows); a non-matrix type is one column.
TYPE_SHAPES: dict[str, tuple[int, int]] = {
    "SCALAR": (1, 1), "VEC2": (1, 2), "VEC3": (1, 3), "VEC4": (1, 4),
    "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4),
}
#: accessor type -> components per element.
TYPE_COMPONENTS: dict[str, int] = {name: cols * rows for name, (cols, rows) in TYPE_SHAPES.items()}
#: components per element -> the accessor type writers give ``(count, n)`` data. Four components are a VEC4, never a
#: MAT2 (no writer here stores 2 x 2 matrices).
TYPES_BY_COMPONENTS: dict[int, str] = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 9: "MAT3", 16: "MAT4"}

#: bufferView.target: vertex attributes, and indices.
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963


def column_stride(component: int, type_: str) -> int:
    """Bytes between matrix columns: every column starts on a 4-byte boundary (so MAT2 of bytes and MAT3 of bytes or
    shorts are padded); the element size for a non-matrix type."""
    cols, rows = TYPE_SHAPES[type_]
    size = COMPONENT_DTYPES[component].itemsize * rows
    return size if cols == 1 else -(-size // 4) * 4


def element_size(component: int, type_: str) -> int:
    """Bytes of one element, including the column padding of small matrices."""
    cols, _ = TYPE_SHAPES[type_]
    return column_stride(component, type_) * cols


# ---------------------------------------------------------------------------------------------- the container
GLB_MAGIC = b"glTF"
GLB_VERSION = 2
HEADER_BYTES = 12  # magic, version, length
CHUNK_HEADER_BYTES = 8  # chunkLength, chunkType
CHUNK_JSON = 0x4E4F534A  # b"JSON" read as a little-endian uint32
CHUNK_BIN = 0x004E4942  # b"BIN\0"


def encode_json(document: Mapping) -> bytes:
    """The JSON chunk's text: compact, UTF-8 (not ASCII-escaped), no NaN or infinity (JSON has none)."""
    return json.dumps(document, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")


def glb_head(document: Mapping | bytes, binary_length: int) -> bytes:
    """The bytes of a GLB before its binary data: the 12-byte header, the JSON chunk (padded with spaces to 4 bytes)
    and, when ``binary_length`` > 0, the BIN chunk's header.

    Parameters
    ----------
    document : the glTF JSON, as a dict (encoded by :func:`encode_json`) or as its UTF-8 bytes.
    binary_length : bytes of binary data that will follow (unpadded); the BIN chunk declares it rounded up to 4, the
        writer appends :func:`glb_padding` after the data.
    """
    text = encode_json(document) if isinstance(document, Mapping) else bytes(document)
    text += b" " * (-len(text) % 4)
    padded = binary_length + len(glb_padding(binary_length))
    total = HEADER_BYTES + CHUNK_HEADER_BYTES + len(text) + (CHUNK_HEADER_BYTES + padded if binary_length else 0)
    head = struct.pack("<4sII", GLB_MAGIC, GLB_VERSION, total) + struct.pack("<II", len(text), CHUNK_JSON) + text
    if binary_length:
        head += struct.pack("<II", padded, CHUNK_BIN)
    return head


def glb_padding(binary_length: int) -> bytes:
    """The zeros that end a BIN chunk of ``binary_length`` data bytes on a 4-byte boundary."""
    return b"\0" * (-binary_length % 4)


def pack_glb(document: Mapping | bytes, binary: bytes | bytearray | memoryview = b"") -> bytes:
    """A whole GLB: header, JSON chunk (space-padded), BIN chunk (zero-padded; omitted when ``binary`` is empty).
    ``document`` as in :func:`glb_head`; its ``buffers[0].byteLength`` is the caller's to set."""
    return glb_head(document, len(binary)) + bytes(binary) + glb_padding(len(binary))


def unpack_glb(data: bytes, *, file: str, warnings: list[PsdWarning] | None = None) -> tuple[bytes, memoryview | None]:
    """The JSON chunk's bytes and the BIN chunk (a view into ``data``, None when absent) of a GLB.

    Every length is checked against the bytes present before it is used; a fault is a :class:`PsdError` naming
    ``file`` and the byte offset (``"byte 20"``). Bytes after the declared length (``GLB_TRAILING_BYTES``) and chunks
    of unknown type (``GLB_UNKNOWN_CHUNK``) are warnings, appended to ``warnings``.
    """

    def err(msg: str, offset: int) -> PsdError:
        return PsdError(msg, file=file, pointer=f"byte {offset}")

    def warn(code: str, msg: str, offset: int) -> None:
        if warnings is not None:
            warnings.append(PsdWarning(code, msg, f"byte {offset}"))

    if len(data) < HEADER_BYTES:
        raise err(f"GLB header needs {HEADER_BYTES} bytes, the file has {len(data)}", len(data))
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise err(f"GLB magic is {magic!r}, expected {GLB_MAGIC!r}", 0)
    if version != GLB_VERSION:
        raise err(f"GLB version is {version}, expected {GLB_VERSION}", 4)
    if length > len(data):
        raise err(f"GLB header declares {length} bytes, the file has {len(data)}", 8)
    if length < len(data):
        warn("GLB_TRAILING_BYTES", f"{len(data) - length} bytes after the declared GLB length ignored", length)
    view = memoryview(data)[:length]
    offset, json_chunk, bin_chunk = HEADER_BYTES, None, None
    while offset < length:
        if offset + CHUNK_HEADER_BYTES > length:
            raise err(f"chunk header at byte {offset} needs {CHUNK_HEADER_BYTES} bytes, {length - offset} remain",
                      offset)
        chunk_len, chunk_type = struct.unpack_from("<II", view, offset)
        start = offset + CHUNK_HEADER_BYTES
        if start + chunk_len > length:
            raise err(f"chunk at byte {offset} declares {chunk_len} bytes, {length - start} remain", start)
        if json_chunk is None:
            if chunk_type != CHUNK_JSON:
                raise err(f"first GLB chunk has type 0x{chunk_type:08x}, expected JSON (0x{CHUNK_JSON:08x})", offset)
            if chunk_len == 0:
                raise err("GLB JSON chunk is empty", offset)
            json_chunk = bytes(view[start:start + chunk_len])
        elif chunk_type == CHUNK_BIN:
            if bin_chunk is not None:
                raise err("second BIN chunk; a GLB has at most one", offset)
            bin_chunk = view[start:start + chunk_len]
        elif chunk_type == CHUNK_JSON:
            raise err("second JSON chunk; a GLB has exactly one", offset)
        else:
            warn("GLB_UNKNOWN_CHUNK", f"chunk type 0x{chunk_type:08x} ignored", offset)
        offset = start + chunk_len
    if json_chunk is None:
        raise err("GLB has no JSON chunk", HEADER_BYTES)
    return json_chunk, bin_chunk
