"""Build and write a GLB from numpy arrays. Used by the rig generators in ``tools/`` and by tests that write rigs.

The caller fills ``builder.json`` (nodes, meshes, skins, scenes, extras); the builder owns buffers, bufferViews and
accessors, so every accessor it writes is aligned, bounded and has ``min``/``max`` where glTF requires them.
"""

from __future__ import annotations

import os

import numpy as np

from viewer.core.geometry import column_extent
from viewer.io.atomic import write_bytes_atomic
from viewer.io.glb import ARRAY_BUFFER, COMPONENT_TYPES, ELEMENT_ARRAY_BUFFER, TYPES_BY_COMPONENTS, pack_glb
from viewer.io.gltf_accessors import storable_float32

__all__ = ["ARRAY_BUFFER", "ELEMENT_ARRAY_BUFFER", "GltfBuilder"]


class GltfBuilder:
    """Accumulates binary data and glTF JSON, then writes one ``.glb`` atomically."""

    def __init__(self, generator: str = "psd-viewer") -> None:
        self.json: dict = {"asset": {"version": "2.0", "generator": generator}, "buffers": [], "bufferViews": [],
                           "accessors": []}
        self._blob = bytearray()

    def add_accessor(self, array: np.ndarray, *, target: int | None = None, normalized: bool = False,
                     bounds: bool | None = None, matrix: bool = False, name: str | None = None) -> int:
        """Append ``array`` and return its accessor index.

        Parameters
        ----------
        array : (count,) or (count, n) of int8/uint8/int16/uint16/uint32/float32; with ``matrix=True``,
            (count, 4, 4) matrices for column vectors (stored column-major as glTF requires).
        target : ARRAY_BUFFER or ELEMENT_ARRAY_BUFFER, optional
        bounds : write ``min``/``max``; defaults to True for float VEC3 (POSITION needs them).
        name : what the data is (``"POSITION of mesh 0"``), for the error when a float is beyond float32's range.

        Raises
        ------
        PsdError
            A finite float beyond float32's range (it would be written as infinity), naming the accessor, the
            element and the value. NaN and infinity given as such are written: tests of the loader make bad files.
        """
        a = np.asarray(array)
        if matrix or a.dtype.kind == "f":  # every number checked: beyond float32 it would be written as infinity
            a = storable_float32(a, f"accessor {len(self.json['accessors'])}" + (f" ({name!r})" if name else ""),
                                 keep_nonfinite=True)  # NaN given as NaN: the loader's tests write them on purpose
        if matrix:
            a = np.ascontiguousarray(a.transpose(0, 2, 1)).reshape(len(a), 16)
        if a.dtype not in COMPONENT_TYPES:
            raise TypeError(f"unsupported accessor dtype {a.dtype}")
        a = np.ascontiguousarray(a.reshape(len(a), -1))
        n = a.shape[1]
        view = self._add_view(a.tobytes(), target=target)
        acc = {"bufferView": view, "componentType": COMPONENT_TYPES[a.dtype], "count": int(len(a)),
               "type": TYPES_BY_COMPONENTS[n]}
        if normalized:
            acc["normalized"] = True
        if bounds is None:
            bounds = a.dtype == np.float32 and n == 3
        if bounds and len(a):
            cast = float if a.dtype.kind == "f" else int
            lo, hi = column_extent(a)
            acc["min"], acc["max"] = [cast(x) for x in lo], [cast(x) for x in hi]
        self.json["accessors"].append(acc)
        return len(self.json["accessors"]) - 1

    def add_sparse_accessor(self, array: np.ndarray, *, name: str | None = None) -> int:
        """Append a float32 ``(count, n)`` array mostly of zero rows (a morph target that moves a region) as a sparse
        accessor when that is smaller — no bufferView, the nonzero rows' indices and values only — else as
        :meth:`add_accessor` does. ``min``/``max`` are over every row, zeros included, as glTF requires.

        Sparse storage costs 4 bytes of index per stored row (2 below 65536 rows) beside its values, so it is used
        while fewer than that fraction of rows move; a target touching 5 % of a mesh takes about 7 % of the bytes.
        """
        a = storable_float32(np.asarray(array), f"accessor {len(self.json['accessors'])}" +
                             (f" ({name!r})" if name else ""), keep_nonfinite=True)
        a = np.ascontiguousarray(a.reshape(len(a), -1))
        rows = np.flatnonzero(np.any(a != 0, axis=1))
        index_type = np.uint16 if len(a) <= np.iinfo(np.uint16).max else np.uint32
        row_bytes = a.shape[1] * 4
        if len(rows) * (row_bytes + np.dtype(index_type).itemsize) >= len(a) * row_bytes:
            return self.add_accessor(a, target=ARRAY_BUFFER, name=name)
        acc = {"componentType": COMPONENT_TYPES[np.dtype(np.float32)], "count": int(len(a)),
               "type": TYPES_BY_COMPONENTS[a.shape[1]]}
        if len(rows):
            acc["sparse"] = {"count": int(len(rows)),
                             "indices": {"bufferView": self._add_view(rows.astype(index_type).tobytes(), target=None),
                                         "componentType": COMPONENT_TYPES[np.dtype(index_type)]},
                             "values": {"bufferView": self._add_view(a[rows].tobytes(), target=None)}}
        if len(a):
            lo, hi = column_extent(a)
            acc["min"], acc["max"] = [float(x) for x in lo], [float(x) for x in hi]
        self.json["accessors"].append(acc)
        return len(self.json["accessors"]) - 1

    def _add_view(self, data: bytes, *, target: int | None) -> int:
        while len(self._blob) % 4:
            self._blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self._blob), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self._blob += data
        self.json["bufferViews"].append(view)
        return len(self.json["bufferViews"]) - 1

    def to_glb(self) -> bytes:
        """Serialise (``viewer.io.glb.pack_glb``): 12-byte header, JSON chunk (space-padded), BIN chunk (zero-padded;
        buffer 0's byteLength counts the padding)."""
        doc = dict(self.json)
        blob = bytes(self._blob) + b"\0" * (-len(self._blob) % 4)
        doc["buffers"] = [{"byteLength": len(blob)}] if blob else []
        if not blob:
            doc.pop("bufferViews", None)
        return pack_glb(doc, blob)

    def write(self, path: str | os.PathLike) -> None:
        """Write the GLB atomically (temporary file + rename)."""
        write_bytes_atomic(path, self.to_glb())
