"""The glTF container layer: the file's bytes, the GLB chunks, the JSON document and the buffers it names.

Everything here is bounded before it is read: file sizes against :class:`Limits`, GLB chunk lengths against the
bytes present (``viewer.io.glb.unpack_glb``), buffer URIs resolved safely inside the asset's folder
(:func:`resolve_uri`). Scene assembly (meshes, nodes, skins, animations) is ``viewer.io.gltf``; accessors are
``viewer.io.gltf_accessors``.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import json
import mmap
import os
import urllib.parse

from viewer.errors import PsdError, PsdWarning, json_pointer
from viewer.io.glb import GLB_MAGIC, unpack_glb
from viewer.io.gltf_accessors import Json

UTF8_BOM = b"\xef\xbb\xbf"
DATA_URI_MIMES = ("application/octet-stream", "application/gltf-buffer")


@dataclasses.dataclass(frozen=True)
class Limits:
    """Caps that keep a hostile or broken file from exhausting memory or time. Defaults accept ~1 GiB assets.

    Attributes
    ----------
    max_file_bytes : largest .gltf/.glb file and largest external buffer file.
    max_buffer_bytes : total bytes of all buffers together.
    max_json_bytes : largest JSON document (the .gltf file or the GLB JSON chunk).
    max_json_depth : deepest nesting of JSON arrays/objects.
    max_accessor_elements : total components (count x components) of all decoded accessors together.
    max_unbacked_elements : total components of accessors without a bufferView (all zeros by the spec, maybe with
        sparse substitutions). No bytes in the file back them, so this cap (16 Mi components = 64 MiB of float32,
        5.6 M VEC3 vertices) is what stops a few bytes of JSON from allocating gigabytes.
    max_referenced_elements : total components over every *use* of an accessor (an accessor named by 200 morph
        targets counts 200 times: each use becomes its own array). 1 Gi components, 4 GiB of float32: a 1M-vertex x
        128-target rig with normal deltas fits; a 3.6 KB file whose one 5M-vertex accessor is named 200 times does
        not.
    max_nodes, max_meshes, max_accessors, max_animations : lengths of the top-level arrays.
    """

    max_file_bytes: int = 2 * 1024**3
    max_buffer_bytes: int = 2 * 1024**3
    max_json_bytes: int = 256 * 1024**2
    max_json_depth: int = 64
    max_accessor_elements: int = 512 * 1024**2
    max_referenced_elements: int = 1024**3
    max_unbacked_elements: int = 16 * 1024**2
    max_nodes: int = 1_000_000
    max_meshes: int = 1_000_000
    max_accessors: int = 1_000_000
    max_animations: int = 100_000


class ContainerReader:
    """Reads one file's container: :meth:`read_document`, then (after the document's root is checked)
    :meth:`read_buffers`. Findings go to ``warnings``; faults are :class:`PsdError` naming the file and the byte
    offset or JSON pointer."""

    def __init__(self, file: str, limits: Limits, warnings: list[PsdWarning], *, editable: bool = False) -> None:
        self.file = file
        self.limits = limits
        self.warnings = warnings
        self.editable = editable  # a large file is mapped copy-on-write (read_file_bytes)
        self.where = ""  # JSON pointer of the part being read, for wrapped unexpected exceptions
        self.js: Json | None = None

    def warn(self, code: str, message: str, pointer: str | None = None) -> None:
        self.warnings.append(PsdWarning(code, message, pointer))

    def error(self, message: str, *parts: object) -> PsdError:
        return PsdError(message, file=self.file, pointer=json_pointer(*parts) if parts else None)

    def read_document(self) -> tuple[dict, memoryview | None, bool]:
        """The parsed JSON, the GLB BIN chunk (or None) and whether the file is a GLB."""
        data = self._read_file()
        is_glb = data[:4] == GLB_MAGIC or self.file.lower().endswith(".glb")
        if data[:4] != GLB_MAGIC:
            kind = sniff_file_kind(data)
            if kind is not None:
                raise PsdError(f"this is {kind}, not a glTF file: expected a glTF 2.0 .glb or .gltf", file=self.file,
                               pointer="byte 0")
        if is_glb:
            json_bytes, bin_chunk = unpack_glb(data, file=self.file, warnings=self.warnings)
        else:
            json_bytes, bin_chunk = bytes(data), None  # (a mapped .gltf: its text)
        doc = self._parse_json(json_bytes)
        self.js = Json(doc, self.file)
        return doc, bin_chunk, is_glb

    def read_buffers(self, bin_chunk: memoryview | None, *, is_glb: bool) -> list:
        """Every buffer's bytes (None for one without data), checked against its byteLength."""
        return self._read_buffers(bin_chunk, is_glb=is_glb)

    def _read_file(self) -> bytes:
        try:
            st = os.stat(self.file)
        except OSError as exc:
            raise PsdError(f"cannot open: {exc.strerror or exc}", file=self.file) from None
        if os.path.isdir(self.file):
            raise PsdError("this is a folder, not a rig: expected a .glb or .gltf file", file=self.file)
        if not os.path.isfile(self.file):
            raise PsdError("not a regular file", file=self.file)
        if st.st_size > self.limits.max_file_bytes:
            raise PsdError(f"file is {st.st_size} bytes, over the limit of {self.limits.max_file_bytes}",
                           file=self.file)
        try:
            return read_file_bytes(self.file, self.limits.max_file_bytes, editable=self.editable)
        except OSError as exc:
            raise PsdError(f"cannot read: {exc.strerror or exc}", file=self.file) from None

    def _parse_json(self, raw: bytes) -> dict:
        if len(raw) > self.limits.max_json_bytes:
            raise PsdError(f"JSON is {len(raw)} bytes, over the limit of {self.limits.max_json_bytes}",
                           file=self.file)
        if raw.startswith(UTF8_BOM):
            raise PsdError("JSON starts with a UTF-8 byte order mark, which glTF forbids", file=self.file,
                           pointer="byte 0")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PsdError(f"JSON is not UTF-8 ({exc.reason} at byte {exc.start})", file=self.file,
                           pointer=f"byte {exc.start}") from None

        def no_constants(name: str) -> float:
            raise ValueError(f"{name} is not valid JSON")

        try:
            doc = json.loads(text, parse_constant=no_constants)
        except RecursionError:
            raise PsdError(f"JSON nesting too deep (limit {self.limits.max_json_depth})", file=self.file) from None
        except json.JSONDecodeError as exc:
            raise PsdError(f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", file=self.file,
                           pointer=f"byte {exc.pos}") from None
        except ValueError as exc:
            raise PsdError(f"invalid JSON: {exc}", file=self.file) from None
        if not isinstance(doc, dict):
            raise PsdError(f"the JSON root is a {type(doc).__name__}, expected an object", file=self.file,
                           pointer="/")
        self._check_depth(doc)
        return doc

    def _check_depth(self, doc: dict) -> None:
        stack = [(doc, 1)]
        while stack:
            obj, depth = stack.pop()
            if depth > self.limits.max_json_depth:
                raise PsdError(f"JSON nesting deeper than {self.limits.max_json_depth}", file=self.file)
            children = obj.values() if isinstance(obj, dict) else obj
            stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))

    def _read_buffers(self, bin_chunk: memoryview | None, *, is_glb: bool) -> list:
        js = self.js
        out: list = []
        total = 0
        for i, buf in enumerate(js.array("buffers")):
            p = ("buffers", i)
            self.where = json_pointer(*p)
            length = js.int(buf, "byteLength", *p, required=True, minimum=1)
            total += length
            if total > self.limits.max_buffer_bytes:
                raise self.error(f"buffers declare {total} bytes in all, over the limit of "
                                 f"{self.limits.max_buffer_bytes}", *p, "byteLength")
            uri = js.str(buf, "uri", *p)
            if uri is None:
                if i == 0 and is_glb:
                    if bin_chunk is None:
                        raise self.error("buffer 0 has no uri, so it is the GLB binary chunk, but the file has none",
                                         *p)
                    data = bin_chunk
                    where = "the GLB BIN chunk"
                else:
                    out.append(None)  # no data: only an error if an accessor reads it
                    continue
            elif uri.startswith("data:"):
                data = self._data_uri(uri, length, p)
                where = "its data: URI"
            else:
                data = self._external(uri, p)
                where = f"file {uri!r}"
            if len(data) < length:
                raise self.error(f"buffer {i} declares byteLength {length} but {where} holds {len(data)} bytes",
                                 *p, "byteLength")
            if uri is None and len(data) > length + 3:
                raise self.error(f"buffer 0 declares byteLength {length} but the GLB BIN chunk holds {len(data)} "
                                 "bytes (at most 3 bytes of padding allowed)", *p, "byteLength")
            out.append(data[:length])
        return out

    def _data_uri(self, uri: str, length: int, p: tuple) -> bytes:
        comma = uri.find(",")
        header = uri[5:comma] if comma >= 0 else ""
        parts = header.split(";")
        if comma < 0 or len(parts) != 2 or parts[1] != "base64":
            raise self.error("malformed data: URI, expected 'data:application/octet-stream;base64,...'", *p, "uri")
        if parts[0] not in DATA_URI_MIMES:
            raise self.error(f"data: URI has media type {parts[0]!r}, expected "
                             f"{' or '.join(DATA_URI_MIMES)}", *p, "uri")
        payload = uri[comma + 1:]
        if len(payload) * 3 // 4 > length + 3:
            raise self.error(f"data: URI holds about {len(payload) * 3 // 4} bytes but byteLength is {length}",
                             *p, "uri")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise self.error(f"data: URI is not valid base64 ({exc})", *p, "uri") from None

    def _external(self, uri: str, p: tuple) -> bytes:
        path = resolve_uri(uri, os.path.dirname(os.path.abspath(self.file)), file=self.file,
                           pointer=json_pointer(*p, "uri"))
        try:
            size = os.stat(path).st_size
            if size > self.limits.max_file_bytes:
                raise self.error(f"buffer file {uri!r} is {size} bytes, over the limit of "
                                 f"{self.limits.max_file_bytes}", *p, "uri")
            return read_file_bytes(path, self.limits.max_file_bytes, editable=self.editable)
        except OSError as exc:
            raise self.error(f"cannot read buffer file {uri!r}: {exc.strerror or exc}", *p, "uri") from None


#: Files from this size up are mapped rather than read (:func:`read_file_bytes`).
MAP_MIN_BYTES = 16 * 2**20


def read_file_bytes(path: str, max_bytes: int, *, editable: bool = False) -> bytes | memoryview:
    """The bytes of the file at ``path`` (at most ``max_bytes + 1`` of them: the caller compares the length).

    A file of :data:`MAP_MIN_BYTES` or more is mapped instead of read (a memoryview of the map): a 1.6 GB rig is then
    the page cache's copy, not a second one, and reading it costs no allocation. The arrays decoded from it are
    views of the map (read-only, as they were of the bytes) and keep it alive. By default the map is read-only, its
    pages mapped in one go where the system can (0.07 s for 1.6 GB here instead of a fault per 4 KiB page on first
    touch); ``editable`` maps it copy-on-write instead (``MeshGeometry.replace_target``, the viewer's live link:
    a page the process writes becomes its own, the file is never written through it; its pages are mapped as they
    are first read, populating a writable private map would copy them all).

    The editing commands and the live link replace a file by renaming a new one over it (``viewer.io.atomic``),
    which leaves a map of the old file whole; a program that truncated the file in place while it is mapped would
    make reading the lost pages fail (SIGBUS, docs/performance.md trap 8), as it does for any mapped file. Where
    mapping is refused (some file systems, special files), the file is read.
    """
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if MAP_MIN_BYTES <= size <= max_bytes:
            try:
                return memoryview(_map(fh.fileno(), editable))
            except (OSError, ValueError):
                pass
        return fh.read(max_bytes + 1)


def _map(fd: int, editable: bool) -> mmap.mmap:
    """The whole file mapped: copy-on-write when ``editable``, else read-only and populated where the system can."""
    if editable:
        return mmap.mmap(fd, 0, access=mmap.ACCESS_COPY)
    if hasattr(mmap, "MAP_POPULATE"):
        return mmap.mmap(fd, 0, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE, prot=mmap.PROT_READ)
    return mmap.mmap(fd, 0, access=mmap.ACCESS_READ)


#: Leading bytes of files people hand to a glTF reader by mistake, and what to say about them.
_SIGNATURES = (
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF87a", "a GIF image"),
    (b"GIF89a", "a GIF image"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive (unpack it; a .glb or .gltf inside is what psd reads)"),
    (b"\x93NUMPY", "a NumPy array (.npy, as psd pose writes)"),
    (b"Kaydara FBX Binary", "an FBX file (export glTF 2.0 from the DCC tool)"),
    (b"BLENDER", "a Blender file (File > Export > glTF 2.0 writes a .glb)"),
    (b"#usda", "a USD file"),
    (b"PXR-USDC", "a USD file"),
)


def sniff_file_kind(data: bytes) -> str | None:
    """What a file that is not glTF is, from its first bytes (None when it may be glTF JSON or is unknown)."""
    head = bytes(data[:64])
    for magic, kind in _SIGNATURES:
        if head.startswith(magic):
            return kind
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "a WebP image"
    text = head.lstrip()
    if text[:1] not in (b"{", b"") and (text.startswith((b"v ", b"vn ", b"o ", b"mtllib", b"g ")) or
                                       b"\nv " in bytes(data[:4096])):
        return "a Wavefront OBJ mesh (convert it to glTF 2.0)"
    return None


def resolve_uri(uri: str, base_dir: str, *, file: str, pointer: str) -> str:
    """The path of a relative buffer URI inside ``base_dir``, or PsdError.

    Accepted: relative paths (percent-encoded per RFC 3986) that stay inside ``base_dir`` after decoding and after
    resolving symbolic links. Refused: absolute paths, any scheme (``file:``, ``http:``, drive letters), ``..``
    segments (also percent-encoded), backslashes, NUL, queries and fragments. Nothing is shell-expanded.
    """

    def refuse(why: str) -> PsdError:
        return PsdError(f"buffer uri {uri!r} refused: {why}"[:400], file=file, pointer=pointer)

    if not uri:
        raise refuse("empty")
    if ":" in uri:
        raise refuse("URI schemes and drive letters are not allowed, only relative paths and data: URIs")
    if "?" in uri or "#" in uri:
        raise refuse("queries and fragments are not allowed")
    try:
        decoded = urllib.parse.unquote(uri, errors="strict")
    except UnicodeDecodeError:
        raise refuse("percent-encoding is not valid UTF-8") from None
    if "\\" in decoded or "\0" in decoded:
        raise refuse("backslashes and NUL are not allowed")
    if decoded.startswith("/") or os.path.isabs(decoded):
        raise refuse("absolute paths are not allowed")
    if any(seg == ".." for seg in decoded.split("/")):
        raise refuse("'..' segments are not allowed")
    base_real = os.path.realpath(base_dir)
    target = os.path.realpath(os.path.join(base_real, decoded))
    if os.path.commonpath([base_real, target]) != base_real:
        raise refuse(f"it resolves outside the asset's folder {base_real}")
    if not os.path.exists(target):
        raise PsdError(f"buffer file {uri!r} not found (looked for {target})", file=file, pointer=pointer)
    if not os.path.isfile(target):
        raise refuse("not a regular file")
    return target
