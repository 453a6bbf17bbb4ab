"""Lossless editing of a glTF file: its JSON as parsed (every field kept, unknown ones too) and its buffers as bytes.

The authoring commands (``viewer/authoring.py``) change a document only through this class: new data is appended
to buffer 0 in a new, aligned bufferView; nothing else is rewritten. Writing keeps the file's form:

- ``.glb``: JSON chunk + BIN chunk (buffer 0);
- ``.gltf`` with an embedded buffer 0 (``data:`` URI): re-encoded as a ``data:`` URI;
- ``.gltf`` with an external ``.bin``: that file is rewritten (in place), or, when writing elsewhere, a ``.bin``
  named after the output is written beside it, and the other files the document names (images, more buffers)
  are copied beside the output so that it loads where it lands.

Every write is atomic (``viewer.io.atomic``); the file is read back through the loader before it replaces anything
the user has, so a document this module cannot make valid is never written.
"""

from __future__ import annotations

import base64
import copy
import json
import os
import shutil
import struct
from pathlib import Path

import numpy as np

from viewer.errors import PsdError
from viewer.io.atomic import write_bytes_atomic
from viewer.io.gltf_container import ContainerReader, Limits, resolve_uri

_COMPONENT = {np.dtype(np.int8): 5120, np.dtype(np.uint8): 5121, np.dtype(np.int16): 5122,
              np.dtype(np.uint16): 5123, np.dtype(np.uint32): 5125, np.dtype(np.float32): 5126}
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
ARRAY_BUFFER = 34962


class GltfDocument:
    """A glTF file held for editing. ``doc`` is the JSON (edit it directly for JSON-only changes)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        reader = ContainerReader(str(self.path), Limits(), [])
        doc, bin_chunk, is_glb = reader.read_document()
        self.doc: dict = copy.deepcopy(doc)
        self.is_glb = bool(is_glb)
        buffers = reader.read_buffers(bin_chunk, is_glb=is_glb)
        self.buffers: list[bytearray | None] = [bytearray(b) if b is not None else None for b in buffers]
        self._embedded = [isinstance(b, dict) and str(b.get("uri", "")).startswith("data:")
                          for b in self.doc.get("buffers", [])]

    # ---------------------------------------------------------------------------------------------- data
    def append_accessor(self, array: np.ndarray, *, target: int | None = ARRAY_BUFFER, bounds: bool = True) -> int:
        """Append ``array`` ``(count, n)`` (float32 or an integer type) to buffer 0 as a new accessor."""
        a = np.ascontiguousarray(np.asarray(array))
        if a.dtype == np.float64:
            a = a.astype(np.float32)
        if a.dtype not in _COMPONENT:
            raise PsdError(f"cannot store {a.dtype} data in glTF")
        a = a.reshape(len(a), -1)
        buffers = self.doc.setdefault("buffers", [])
        if not buffers:
            buffers.append({"byteLength": 0})
            self.buffers.append(bytearray())
            self._embedded.append(False)
        if self.buffers[0] is None:
            self.buffers[0] = bytearray()
        blob = self.buffers[0]
        while len(blob) % 4:
            blob.append(0)
        view = {"buffer": 0, "byteOffset": len(blob), "byteLength": int(a.nbytes)}
        if target is not None:
            view["target"] = target
        blob += a.tobytes()
        views = self.doc.setdefault("bufferViews", [])
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": _COMPONENT[a.dtype], "count": int(len(a)),
               "type": _TYPE[a.shape[1]]}
        if bounds and len(a):
            cast = float if a.dtype.kind == "f" else int
            acc["min"] = [cast(x) for x in a.min(axis=0)]
            acc["max"] = [cast(x) for x in a.max(axis=0)]
        accessors = self.doc.setdefault("accessors", [])
        accessors.append(acc)
        buffers[0]["byteLength"] = len(blob)
        return len(accessors) - 1

    def overwrite_accessor(self, index: int, array: np.ndarray) -> bool:
        """Write ``array`` over accessor ``index``'s bytes in place when that is safe: a float32 accessor of the same
        shape, tightly packed in buffer 0, alone in its bufferView, not sparse (what :meth:`append_accessor`
        makes). Returns False (nothing changed) otherwise; the caller then appends. Keeps a file that is edited
        again and again (the viewer's live link) from growing."""
        accessors = self.doc.get("accessors", [])
        acc = accessors[index] if 0 <= index < len(accessors) else None
        a = np.ascontiguousarray(np.asarray(array, np.float32)).reshape(len(array), -1)
        if not isinstance(acc, dict) or "sparse" in acc or acc.get("componentType") != 5126 or \
                acc.get("count") != len(a) or acc.get("type") != _TYPE.get(a.shape[1]) or "bufferView" not in acc:
            return False
        view_index = acc["bufferView"]
        if sum(1 for x in accessors if isinstance(x, dict) and x.get("bufferView") == view_index) != 1:
            return False
        view = self.doc["bufferViews"][view_index]
        if view.get("buffer") != 0 or view.get("byteStride") not in (None, 4 * a.shape[1]) or \
                self.buffers[0] is None or view.get("byteLength", 0) - acc.get("byteOffset", 0) < a.nbytes:
            return False
        start = int(view.get("byteOffset", 0)) + int(acc.get("byteOffset", 0))
        self.buffers[0][start:start + a.nbytes] = a.tobytes()
        if "min" in acc or "max" in acc:
            acc["min"] = [float(x) for x in a.min(axis=0)] if len(a) else acc.get("min")
            acc["max"] = [float(x) for x in a.max(axis=0)] if len(a) else acc.get("max")
        return True

    def read_floats(self, accessor: int) -> np.ndarray:
        """Accessor ``accessor`` decoded as float64 ``(count, n)`` (through the loader's accessor reader)."""
        from viewer.io.gltf_accessors import AccessorReader, Json

        js = Json(self.doc, str(self.path))
        reader = AccessorReader(js, [bytes(b) if b is not None else None for b in self.buffers],
                                max_elements=Limits().max_accessor_elements)
        reader.validate_all()
        return reader.floats(accessor)

    # ---------------------------------------------------------------------------------------------- writing
    def to_bytes(self, out: Path) -> tuple[bytes, dict[Path, bytes]]:
        """The bytes of the main file written as ``out``, and the side files (``.bin``) to write with it."""
        doc = copy.deepcopy(self.doc)
        side: dict[Path, bytes] = {}
        blob = bytes(self.buffers[0]) if self.buffers and self.buffers[0] is not None else b""
        if out.suffix.lower() == ".glb":
            if doc.get("buffers"):
                first = doc["buffers"][0]
                first.pop("uri", None)
                first["byteLength"] = len(blob)
                for i, b in enumerate(doc["buffers"][1:], start=1):  # other buffers keep their (copied) files
                    if "uri" not in b and self.buffers[i] is not None:
                        raise PsdError("a GLB can hold only one buffer without a URI")
            padded = blob + b"\0" * (-len(blob) % 4)
            text = json.dumps(doc, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")
            text += b" " * (-len(text) % 4)
            body = struct.pack("<I4s", len(text), b"JSON") + text
            if doc.get("buffers") and "uri" not in doc["buffers"][0]:
                body += struct.pack("<I4s", len(padded), b"BIN\0") + padded
            return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body, side
        if doc.get("buffers"):
            first = doc["buffers"][0]
            first["byteLength"] = len(blob)
            external = not self.is_glb and not self._embedded[0] and "uri" in first
            if external:  # the .bin keeps its name in place; written elsewhere, it is named after the output
                name = first["uri"] if out.resolve() == self.path.resolve() else f"{out.stem}.bin"
                first["uri"] = name
                side[out.parent / name] = blob
            else:
                first["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        return json.dumps(doc, indent=2, allow_nan=False, ensure_ascii=False).encode("utf-8"), side

    def external_files(self) -> list[str]:
        """The relative URIs (buffers after the first, images) the document names besides buffer 0."""
        out = []
        for i, b in enumerate(self.doc.get("buffers", [])):
            uri = b.get("uri", "") if isinstance(b, dict) else ""
            if i > 0 and uri and not uri.startswith("data:"):
                out.append(uri)
        for im in self.doc.get("images", []):
            uri = im.get("uri", "") if isinstance(im, dict) else ""
            if uri and not uri.startswith("data:"):
                out.append(uri)
        return out

    def save(self, out: str | os.PathLike | None = None) -> Path:
        """Write the document as ``out`` (default: over the file it came from), after checking that the loader
        reads it back; side files first, the main file last (each atomically)."""
        out = Path(out) if out is not None else self.path
        data, side = self.to_bytes(out)
        probe = out.parent / f".{out.name}.check{out.suffix}"
        from viewer.io.gltf import load_scene

        copied: list[Path] = []
        try:
            if out.parent.resolve() != self.path.parent.resolve():
                for uri in self.external_files():
                    source = resolve_uri(uri, str(self.path.parent), file=str(self.path), pointer="/images")
                    target = out.parent / uri
                    if not target.exists():
                        target.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(source, target)
                        copied.append(target)
            write_bytes_atomic(probe, _probe_bytes(data, side, out))
            try:
                load_scene(probe)
            finally:
                probe.unlink(missing_ok=True)
        except PsdError as e:
            for c in copied:
                c.unlink(missing_ok=True)
            raise PsdError(f"the edited file would not load ({e.message}); nothing was written", file=str(out),
                           pointer=e.pointer) from None
        for path, blob in side.items():
            write_bytes_atomic(path, blob)
        write_bytes_atomic(out, data)
        return out


def _probe_bytes(data: bytes, side: dict[Path, bytes], out: Path, base: Path | None = None) -> bytes:
    """The main file as written, with its side ``.bin`` inlined as a data URI so the probe needs no side file.

    With ``base`` (the folder the document was read from), the other files it names (buffers after the first,
    images) are inlined from there too, so that a probe written where they are not (``-o`` into another folder,
    before :meth:`GltfDocument.save` copies them) still loads."""
    if not side and base is None:
        return data
    glb = data[:4] == b"glTF"
    if glb:
        n = struct.unpack_from("<I", data, 12)[0]
        doc, rest = json.loads(data[20:20 + n]), data[20 + n:]
    else:
        doc, rest = json.loads(data), b""
    for b in doc.get("buffers", []):
        for path, blob in side.items():
            if b.get("uri") == path.name:
                b["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
    if base is not None:
        for kind in ("buffers", "images"):
            for i, item in enumerate(doc.get(kind, [])):
                uri = item.get("uri") if isinstance(item, dict) else None
                if not isinstance(uri, str) or not uri or uri.startswith("data:"):
                    continue
                blob = Path(resolve_uri(uri, str(base), file=str(out), pointer=f"/{kind}/{i}/uri")).read_bytes()
                mime = "application/octet-stream"
                if kind == "images":
                    mime = "image/png" if blob[:4] == b"\x89PNG" else \
                        "image/jpeg" if blob[:3] == b"\xff\xd8\xff" else item.get("mimeType")
                    if mime not in ("image/png", "image/jpeg"):
                        continue  # left as it is: the loader says what it makes of it
                item["uri"] = f"data:{mime};base64," + base64.b64encode(blob).decode("ascii")
    if not glb:
        return json.dumps(doc).encode("utf-8")
    text = json.dumps(doc).encode("utf-8")
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body
