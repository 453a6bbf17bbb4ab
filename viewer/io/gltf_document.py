"""Lossless editing of a glTF file: its JSON as parsed (every field kept, unknown ones too) and its buffers as bytes.

The authoring edits (``viewer.authoring``) change a document only through this class: new data is appended
to buffer 0 in a new, aligned bufferView, in an accessor named ``psd: ...``; the file's own data is never rewritten.
Accessors of ours that an edit released (:meth:`GltfDocument.release`) and nothing names any more are dropped on
writing, with their views and bytes (:func:`_compact`). Writing keeps the file's form:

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
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np

from viewer.core.geometry import column_extent
from viewer.errors import PsdError
from viewer.io.atomic import (
    OutputError,
    check_output,
    check_outputs,
    folder_lock,
    missing_folders,
    remove_empty_folders,
    sibling_name,
    write_bytes_atomic,
)
from viewer.io.glb import ARRAY_BUFFER, COMPONENT_TYPES, FLOAT, TYPES_BY_COMPONENTS, glb_head, glb_padding
from viewer.io.gltf_accessors import storable_float32
from viewer.io.gltf_container import ContainerReader, Limits, resolve_uri

#: The name prefix of accessors this module made: only those are dropped again when an edit releases them, so the
#: file's own accessors keep their indices and its own bytes stay in front of buffer 0.
OWN_PREFIX = "psd: "
#: Extensions known not to name accessors or bufferViews (beyond what :func:`_accessor_slots` reads): with any
#: other extension in use, released data is kept (unreferenced) rather than risk renumbering what it names.
_COMPACT_SAFE = ("KHR_materials_", "KHR_texture_transform", "KHR_lights_punctual", "KHR_mesh_quantization",
                 "KHR_texture_basisu", "EXT_texture_webp", "EXT_texture_avif", "KHR_xmp", "KHR_animation_pointer",
                 "EXT_mesh_gpu_instancing")


class GltfDocument:
    """A glTF file held for editing. ``doc`` is the JSON (edit it directly for JSON-only changes)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        # The files a save may write over, as they were before reading (a change between is caught as a change).
        self._stamps: dict[Path, tuple | None] = {_real(self.path): _stamp(self.path)}
        reader = ContainerReader(str(self.path), Limits(), [])
        doc, bin_chunk, is_glb = reader.read_document()
        self.doc: dict = copy.deepcopy(doc)
        self.is_glb = bool(is_glb)
        self._embedded = [isinstance(b, dict) and str(b.get("uri", "")).startswith("data:")
                          for b in self.doc.get("buffers", [])]
        first = (self.doc.get("buffers") or [None])[0]
        if not self.is_glb and isinstance(first, dict) and isinstance(first.get("uri"), str) and not self._embedded[0]:
            side = _real(self.path.parent / first["uri"])  # rewritten in place by a save over the file
            self._stamps.setdefault(side, _stamp(side))
        buffers = reader.read_buffers(bin_chunk, is_glb=is_glb)
        self.buffers: list[bytearray | None] = [bytearray(b) if b is not None else None for b in buffers]
        self.released: set[int] = set()  # accessors an edit stopped using (dropped on writing if unreferenced)

    def release(self, accessor: int) -> None:
        """The edit no longer uses ``accessor`` (a removed target, a replaced animation output): when nothing
        else names it at writing time, it is dropped with its bufferView and bytes (:func:`_compact`)."""
        self.released.add(int(accessor))

    # ---------------------------------------------------------------------------------------------- data
    def append_accessor(self, array: np.ndarray, *, target: int | None = ARRAY_BUFFER, bounds: bool = True,
                        name: str | None = None) -> int:
        """Append ``array`` ``(count, n)`` (float32 or an integer type) to buffer 0 as a new accessor, named
        ``psd: <name>`` (what :func:`_compact` may drop again once released)."""
        a = np.ascontiguousarray(np.asarray(array))
        if a.dtype.kind == "f":
            a = storable_float32(a, f"accessor {OWN_PREFIX + name!r}" if name else "a new accessor", file=self.path)
        if a.dtype not in COMPONENT_TYPES:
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
        acc = {"bufferView": len(views) - 1, "componentType": COMPONENT_TYPES[a.dtype], "count": int(len(a)),
               "type": TYPES_BY_COMPONENTS[a.shape[1]]}
        if name is not None:
            acc["name"] = f"{OWN_PREFIX}{name}"
        if bounds and len(a):
            cast = float if a.dtype.kind == "f" else int
            lo, hi = column_extent(a)
            acc["min"], acc["max"] = [cast(x) for x in lo], [cast(x) for x in hi]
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
        label = acc.get("name") if isinstance(acc, dict) and isinstance(acc.get("name"), str) else None
        a = storable_float32(array, f"accessor {index}" + (f" ({label!r})" if label else ""), file=self.path)
        a = np.ascontiguousarray(a).reshape(len(array), -1)
        if not isinstance(acc, dict) or "sparse" in acc or acc.get("componentType") != FLOAT or \
                acc.get("count") != len(a) or acc.get("type") != TYPES_BY_COMPONENTS.get(a.shape[1]) or \
                "bufferView" not in acc:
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
        if ("min" in acc or "max" in acc) and len(a):
            lo, hi = column_extent(a)
            acc["min"], acc["max"] = [float(x) for x in lo], [float(x) for x in hi]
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
        data, side = self.to_pieces(out)
        if isinstance(data, list):
            joined = b"".join(data)
            _release(data)
            data = joined
        return data, side

    def to_pieces(self, out: Path) -> tuple[bytes | list, dict[Path, bytes]]:
        """As :meth:`to_bytes`, but a GLB is its pieces (header and JSON, the binary chunk as a view of buffer 0,
        the padding), for :func:`~viewer.io.atomic.write_bytes_atomic` to write one after the other: a 1.6 GB rig
        was copied twice in memory to be joined (8 s of fresh pages here). The view holds buffer 0 (it cannot grow)
        until it is released."""
        doc = copy.deepcopy(self.doc)
        side: dict[Path, bytes] = {}
        glb = out.suffix.lower() == ".glb"
        whole = self.buffers[0] if self.buffers and self.buffers[0] is not None else b""
        blob = memoryview(whole) if glb else bytes(whole)
        doc, blob = _compact(doc, blob, self.released)
        if glb:
            if doc.get("buffers"):
                first = doc["buffers"][0]
                first.pop("uri", None)
                first["byteLength"] = len(blob)
                for i, b in enumerate(doc["buffers"][1:], start=1):  # other buffers keep their (copied) files
                    if "uri" not in b and self.buffers[i] is not None:
                        raise PsdError("a GLB can hold only one buffer without a URI")
            if not doc.get("buffers"):
                blob = b""
            return [glb_head(doc, len(blob)), blob, glb_padding(len(blob))], side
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

    def save(self, out: str | os.PathLike | None = None, check: Callable[[Path], object] | None = None) -> Path:
        """Write the document as ``out`` (default: over the file it came from), after checking that the loader
        reads it back (or that ``check(probe path)`` accepts it: an edit that must also solve); side files first,
        the main file last (each atomically). The probe is written beside ``out``, after the files the document
        names were copied there, so it loads as the output will.

        Every path written (``out``, its ``.bin``, the probe) is checked first (``viewer.io.atomic.check_outputs``),
        so a refusal leaves nothing behind. A file written over that changed since this document read it (another
        edit, the viewer's live link) is refused, never overwritten: the check and the write hold a lock on its
        folder, so of two edits at the same time one lands and the other is refused with a message saying so."""
        try:
            if out is not None:
                check_outputs([out])  # the name as given: ``newdir/`` is a folder, not a file named newdir
            out = Path(out) if out is not None else self.path
            if out.suffix.lower() not in (".glb", ".gltf"):
                raise OutputError(f"cannot write {str(out)!r}", path=str(out), reason="expected a file name ending "
                                  "in .glb or .gltf (the file's form follows its extension)")
            probe = out.parent / sibling_name(out, f"check{out.suffix}")
            data, side = self.to_pieces(out)
            try:
                check_outputs([out, *side, probe])
            except OutputError:
                _release(data)
                raise
        except OutputError as e:
            raise PsdError(f"cannot write there ({e.reason}); nothing was written", file=e.path or str(out)) from None
        from viewer.io.gltf import load_scene

        copied: list[Path] = []
        made = missing_folders(out.parent)  # removed again if the edit is refused
        try:
            if out.parent.resolve() != self.path.parent.resolve():
                for uri in self.external_files():
                    source = resolve_uri(uri, str(self.path.parent), file=str(self.path), pointer="/images")
                    target = out.parent / uri
                    if not target.exists():
                        try:
                            target.parent.mkdir(parents=True, exist_ok=True)
                            shutil.copyfile(source, target)
                        except OSError as e:
                            raise PsdError(f"cannot copy {uri} beside the output ({e.strerror or e}); nothing was "
                                           "written", file=str(out)) from None
                        copied.append(target)
            # The probe is the file itself when it holds the file's bytes (no side .bin) and the file is a plain
            # one in this folder: once checked it is renamed over the file (with the file's mode) instead of the
            # bytes being written a second time (a 1.6 GB rig: 8 s and the memory of a second copy). The folder's
            # lock is held from the probe to the rename: two edits at once share the probe's name.
            target, st = check_output(out)
            becomes_file = not side and (st is None or stat.S_ISREG(st.st_mode)) \
                and _real(target.parent) == _real(probe.parent)
            try:
                with folder_lock(out.parent):
                    try:
                        write_bytes_atomic(probe, data if becomes_file else _probe_bytes(data, side, out))
                    except PsdError as e:  # an unwritable folder: say so, not that the edit would not load
                        raise PsdError(f"cannot write there ({e.message}); nothing was written",
                                       file=str(out)) from None
                    try:
                        if check is None:
                            load_scene(probe)
                        else:
                            check(probe)
                    except PsdError as e:
                        why = f"the edited file would not load ({e.message})" if check is None else e.message
                        raise PsdError(f"{why}; nothing was written", file=str(out), pointer=e.pointer,
                                       field=e.field) from None
                    written = {_real(p) for p in (out, *side)}
                    for source, stamp in self._stamps.items():
                        if source in written and _stamp(source) != stamp:
                            raise PsdError(f"{source.name} changed since this edit read it (another edit, or the "
                                           "viewer's live link, wrote it meanwhile): nothing was written, so that "
                                           "edit is kept; run this edit again on the new file", file=str(out))
                    for path, blob in side.items():
                        write_bytes_atomic(path, blob)
                    if becomes_file:
                        _rename_over(probe, target, st)
                    else:
                        write_bytes_atomic(out, data)
                    for source in self._stamps:
                        if source in written:
                            self._stamps[source] = _stamp(source)
            finally:
                probe.unlink(missing_ok=True)
                _release(data)  # buffer 0 may grow again (a later edit of this document)
        except PsdError:
            for c in copied:
                c.unlink(missing_ok=True)
            remove_empty_folders(made)
            raise
        return out


def _release(data) -> None:
    """Let go of the views of buffer 0 among :meth:`GltfDocument.to_pieces`' pieces."""
    for piece in data if isinstance(data, list) else ():
        if isinstance(piece, memoryview):
            piece.release()


def _rename_over(staged: Path, target: Path, st: os.stat_result | None) -> None:
    """``staged`` (written and synced beside ``target``) becomes ``target`` in one rename, with the mode of the file
    it replaces (a new file keeps the staged one's, which ``write_bytes_atomic`` gave a new file)."""
    try:
        if st is not None:
            os.chmod(staged, st.st_mode & 0o777)
        os.replace(staged, target)
    except OSError as e:
        raise PsdError(f"cannot write there ({e.strerror or e}); nothing was written", file=str(target)) from None


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _stamp(path: Path) -> tuple | None:
    """What tells a file's versions apart: its inode (an atomic write makes a new one), size and modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


def _accessor_slots(doc: dict):
    """Every place the document names an accessor, as ``(container, key)``: primitive attributes, indices and
    targets, skins' inverse bind matrices, animation sampler inputs and outputs, EXT_mesh_gpu_instancing."""
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []) if isinstance(mesh, dict) else []:
            if not isinstance(prim, dict):
                continue
            for table in [prim.get("attributes", {})] + list(prim.get("targets", [])):
                if isinstance(table, dict):
                    yield from ((table, k) for k in table)
            if "indices" in prim:
                yield prim, "indices"
    for skin in doc.get("skins", []):
        if isinstance(skin, dict) and "inverseBindMatrices" in skin:
            yield skin, "inverseBindMatrices"
    for anim in doc.get("animations", []):
        for sampler in anim.get("samplers", []) if isinstance(anim, dict) else []:
            for k in ("input", "output"):
                if isinstance(sampler, dict) and k in sampler:
                    yield sampler, k
    for node in doc.get("nodes", []):
        inst = ((node.get("extensions") or {}).get("EXT_mesh_gpu_instancing") or {}) if isinstance(node, dict) else {}
        attrs = inst.get("attributes") if isinstance(inst, dict) else None
        if isinstance(attrs, dict):
            yield from ((attrs, k) for k in attrs)


def _view_slots(doc: dict):
    """Every place the document names a bufferView: accessors (and their sparse parts) and images."""
    for acc in doc.get("accessors", []):
        if not isinstance(acc, dict):
            continue
        if "bufferView" in acc:
            yield acc, "bufferView"
        sparse = acc.get("sparse")
        if isinstance(sparse, dict):
            for part in ("indices", "values"):
                if isinstance(sparse.get(part), dict) and "bufferView" in sparse[part]:
                    yield sparse[part], "bufferView"
    for image in doc.get("images", []):
        if isinstance(image, dict) and "bufferView" in image:
            yield image, "bufferView"


def _compact(doc: dict, blob: bytes, released: set[int]) -> tuple[dict, bytes]:
    """Drop the released accessors that this module made (:data:`OWN_PREFIX`) and nothing names any more, the
    bufferViews only they used, and those views' bytes from buffer 0 (later views shift down; every range dropped
    starts and ends 4-aligned, so alignment holds); renumber what remains. The file's own accessors, views and
    bytes are never dropped (an animation output a first edit replaced stays, once, unreferenced), and with an
    extension that may name accessors or views nothing is dropped."""
    used_ext = [e for e in doc.get("extensionsUsed", []) if isinstance(e, str)]
    if not released or any(not e.startswith(_COMPACT_SAFE) for e in used_ext):
        return doc, blob
    accessors = doc.get("accessors", [])
    named = {c[k] for c, k in _accessor_slots(doc) if isinstance(c[k], int)}
    drop = sorted(a for a in released if 0 <= a < len(accessors) and a not in named and isinstance(accessors[a], dict)
                  and str(accessors[a].get("name", "")).startswith(OWN_PREFIX))
    if not drop:
        return doc, blob
    drop_set = set(drop)
    views = doc.get("bufferViews", [])
    view_users: dict[int, int] = {}
    for c, k in _view_slots(doc):
        if isinstance(c[k], int):
            view_users[c[k]] = view_users.get(c[k], 0) + 1
    dead_views = set()
    for a in drop:
        v = accessors[a].get("bufferView") if isinstance(accessors[a], dict) else None
        if isinstance(v, int) and view_users.get(v) == 1 and "sparse" not in accessors[a]:
            dead_views.add(v)
    # Bytes of dead views in buffer 0, each extended to the next 4-aligned offset (the padding before the next).
    cuts = []
    for v in sorted(dead_views):
        view = views[v]
        if view.get("buffer") != 0:
            continue
        start = int(view.get("byteOffset", 0))
        end = start + int(view.get("byteLength", 0))
        if start % 4:
            continue
        cuts.append((start, end + (-end % 4)))
    # A cut may not overlap bytes another view still uses.
    live = [(int(x.get("byteOffset", 0)), int(x.get("byteOffset", 0)) + int(x.get("byteLength", 0)))
            for i, x in enumerate(views) if i not in dead_views and x.get("buffer") == 0]
    cuts = [(a, b) for a, b in cuts if not any(s < b and a < e for s, e in live)]
    keep = bytearray()
    pos = 0
    for a, b in sorted(cuts):
        keep += blob[pos:a]
        pos = max(pos, b)
    keep += blob[pos:]

    def shifted(offset: int) -> int:
        return offset - sum(min(b, offset) - a for a, b in cuts if a < offset)

    for x in views:
        if x.get("buffer") == 0 and "byteOffset" in x:
            x["byteOffset"] = shifted(int(x["byteOffset"]))
    view_map, n = {}, 0
    for i in range(len(views)):
        if i not in dead_views:
            view_map[i] = n
            n += 1
    acc_map, n = {}, 0
    for i in range(len(accessors)):
        if i not in drop_set:
            acc_map[i] = n
            n += 1
    for c, k in list(_accessor_slots(doc)):
        if isinstance(c[k], int) and c[k] in acc_map:
            c[k] = acc_map[c[k]]
    doc["accessors"] = [x for i, x in enumerate(accessors) if i not in drop_set]
    for c, k in list(_view_slots(doc)):
        if isinstance(c[k], int) and c[k] in view_map:
            c[k] = view_map[c[k]]
    doc["bufferViews"] = [x for i, x in enumerate(views) if i not in dead_views]
    if doc.get("buffers"):
        doc["buffers"][0]["byteLength"] = len(keep)
    return doc, bytes(keep)


def _probe_bytes(data: bytes, side: dict[Path, bytes], out: Path) -> bytes:
    """The main file as written, with its side ``.bin`` inlined as a data URI so the probe needs no side file."""
    if not side:
        return data
    doc = json.loads(data)
    for b in doc.get("buffers", []):
        for path, blob in side.items():
            if b.get("uri") == path.name:
                b["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
    return json.dumps(doc).encode("utf-8")
