"""Bounded reading of glTF buffers, bufferViews and accessors.

Every offset and length is checked in Python integers against the bytes really present *before* numpy sees the
buffer, so a hostile file cannot make the reader slice past the end, allocate a huge array or read garbage.
``min``/``max`` are never trusted. The only exception raised is :class:`viewer.errors.PsdError`.

Structural checks (references, ranges, alignment, stride) run for every bufferView and accessor when the reader is
built (:meth:`AccessorReader.validate_all`); data checks (finite numbers, sparse indices) run when an accessor is
decoded, which happens only for accessors the scene uses. The component and accessor-type tables are
``viewer.io.glb``'s; the typed JSON reads are ``viewer.io.typed_json``'s, worded for glTF (:class:`Json`).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from viewer.core.geometry import row_ranges, value_range
from viewer.errors import PsdError
from viewer.io.glb import (
    ARRAY_BUFFER,
    BYTE,
    COMPONENT_DTYPES,
    COMPONENT_NAMES,
    ELEMENT_ARRAY_BUFFER,
    FLOAT,
    INDEX_COMPONENTS,
    SHORT,
    TYPE_COMPONENTS,
    TYPE_SHAPES,
    UNSIGNED_BYTE,
    UNSIGNED_INT,
    UNSIGNED_SHORT,
    column_stride,
    element_size,
)
from viewer.io.typed_json import TypedJson, is_integer, is_number, singular

MIN_STRIDE, MAX_STRIDE = 4, 252  # glTF 2.0, bufferView.byteStride


class Json(TypedJson):
    """Typed access to the parsed glTF JSON, raising :class:`PsdError` with the file and pointer.

    The reads take the container and the key (``js.int(accessor, "count", "accessors", 3)``: the pointer is the
    parts, then the key) and word their errors after the key: ``'count' must be an integer, got 1.5``,
    ``'count' is -1, expected >= 0``. Integral floats (``1.0``) are integers, as the glTF-Validator accepts them.
    """

    def __init__(self, doc: dict, file: str | os.PathLike) -> None:
        super().__init__(doc, file)

    def error(self, message: str, *parts: object) -> PsdError:
        """The error for the field at ``parts`` (``"/"``: the root)."""
        return self.fail(message, *parts)

    # The wording: after the key, with what arrived as Python writes it (an array or object by its type's name),
    # cut to 200 characters (300 for a string outside its choices) so that a huge value cannot flood the message.
    def expected(self, what: str, value: object, *parts: object, got: str | None = None) -> PsdError:
        if got is None:
            got = type(value).__name__ if what in ("an object", "an array") else repr(value)
        return self.fail(f"'{parts[-1]}' must be {what}, got {got}"[:200], *parts)

    def refused(self, value: object, rule: str, *parts: object, what: str) -> PsdError:
        message = f"'{parts[-1]}' is {value!r}, expected {rule}"
        return self.fail(message[:300] if isinstance(value, str) else message, *parts)

    def dangling(self, value: int, target: str, *parts: object) -> PsdError:
        return self.fail(f"'{parts[-1]}' refers to {singular(target)} {value}, which does not exist "
                         f"(valid: {self.valid_indices(target)})", *parts)

    # The reads.
    def array(self, name: str) -> list:
        """The top-level array ``name`` (empty when absent), every entry an object."""
        value = self.as_array(self.doc.get(name, []), name)
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"'{name}' entries must be objects, got {type(item).__name__}", name, i)
        return value

    def obj(self, container: dict, key: str, *parts: object, required: bool = False) -> dict | None:
        value = container.get(key)
        if value is None:
            if required:
                raise self.error(f"'{key}' is required", *parts, key)
            return None
        return self.as_object(value, *parts, key)

    def int(self, container: dict, key: str, *parts: object, default: int | None = None, required: bool = False,
            minimum: int | None = 0, maximum: int | None = None) -> int | None:
        if key not in container:
            return self._absent(key, parts, default, required)
        return self.as_integer(container[key], *parts, key, minimum=minimum, maximum=maximum)

    def index(self, container: dict, key: str, target: str, *parts: object, required: bool = False) -> int | None:
        """A reference into the top-level array ``target``; checked against its length."""
        if key not in container:
            return self._absent(key, parts, None, required)
        return self.as_index(container[key], target, *parts, key)

    def bool(self, container: dict, key: str, *parts: object, default: bool = False) -> bool:
        return self.as_bool(container.get(key, default), *parts, key)

    def str(self, container: dict, key: str, *parts: object, default: str | None = None,
            choices: tuple[str, ...] | None = None, required: bool = False) -> str | None:
        if key not in container:
            return self._absent(key, parts, default, required)
        return self.as_string(container[key], *parts, key, choices=choices)

    def numbers(self, container: dict, key: str, *parts: object, length: int | None = None) -> np.ndarray | None:
        """A list of finite JSON numbers as float64, or None when absent. Errors name the key (not the element)."""
        if key not in container:
            return None
        value = container[key]
        if not (isinstance(value, list) and all(is_number(x) for x in value)):
            raise self.error(f"'{key}' must be an array of numbers", *parts, key)
        if length is not None and len(value) != length:
            raise self.error(f"'{key}' has {len(value)} numbers, expected {length}", *parts, key)
        try:
            arr = np.array(value, dtype=np.float64)
        except OverflowError:
            raise self.error(f"'{key}' holds a number too large for float64", *parts, key) from None
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            raise self.error(f"'{key}' element {int(bad[0])} is {arr[bad[0]]}, expected a finite number", *parts, key)
        return arr

    def index_list(self, container: dict, key: str, target: str, *parts: object) -> list[int]:
        value = container.get(key, [])
        if not isinstance(value, list):
            raise self.error(f"'{key}' must be an array of indices", *parts, key)
        n = self.count(target)
        out = []
        for i, v in enumerate(value):
            if not is_integer(v):
                raise self.error(f"'{key}' entries must be integers, got {v!r}"[:200], *parts, key, i)
            if not 0 <= int(v) < n:
                raise self.error(f"'{key}' entry {i} refers to {target} {int(v)}, which does not exist "
                                 f"(valid: 0..{n - 1})" if n else f"'{key}' entry {i} refers to {target} {int(v)}, "
                                 f"but the file has no {target}", *parts, key, i)
            out.append(int(v))
        return out

    def _absent(self, key: str, parts: tuple, default, required: bool):
        """A key the container lacks: its default, or the error naming the container (``'count' is required``)."""
        if required:
            raise self.error(f"'{key}' is required", *parts)
        return default


@dataclasses.dataclass(frozen=True)
class _View:
    buffer: int
    offset: int  # absolute offset in the buffer
    length: int
    stride: int | None


@dataclasses.dataclass(frozen=True)
class _Accessor:
    view: int | None
    offset: int  # accessor.byteOffset (relative to the view)
    component: int
    type: str
    count: int
    normalized: bool
    sparse: dict | None


class AccessorReader:
    """Decodes accessors of one glTF document.

    Parameters
    ----------
    js : Json
        The parsed document.
    buffers : list of bytes-like or None
        The bytes of each buffer, already cut to its ``byteLength``; None for a buffer without data (no ``uri``
        outside a GLB): reading from it is an error, declaring it is not.
    max_elements : int
        Cap on the total number of components decoded (all accessors together).
    max_unbacked_elements : int, optional
        Cap on the total components declared by accessors without a bufferView (zeros that no byte of the file
        backs); checked when the accessors are validated, before anything is allocated. Default: ``max_elements``.
    """

    def __init__(self, js: Json, buffers: list, *, max_elements: int, max_unbacked_elements: int | None = None,
                 max_referenced_elements: int | None = None) -> None:
        self.js = js
        self.buffers = buffers
        self.max_elements = max_elements
        self.max_unbacked_elements = max_elements if max_unbacked_elements is None else max_unbacked_elements
        self.max_referenced_elements = 2 * max_elements if max_referenced_elements is None else \
            max_referenced_elements
        self.referenced_elements = 0
        self.unbacked_elements = 0
        self.decoded_elements = 0
        self.views: list[_View] = []
        self.accessors: list[_Accessor] = []
        self._cache: dict[int, np.ndarray] = {}
        self._ranges: dict[int, tuple[float, float]] = {}  # (lo, hi) of decoded FLOAT accessors

    # ---------------------------------------------------------------- structure
    def validate_all(self) -> None:
        """Check every bufferView and accessor for references, ranges, alignment and stride (no data read)."""
        js = self.js
        buffer_lengths = [b.get("byteLength", 0) for b in js.array("buffers")]
        for i, bv in enumerate(js.array("bufferViews")):
            p = ("bufferViews", i)
            b = js.index(bv, "buffer", "buffers", *p, required=True)
            off = js.int(bv, "byteOffset", *p, default=0)
            length = js.int(bv, "byteLength", *p, required=True, minimum=1)
            stride = js.int(bv, "byteStride", *p, default=None, minimum=MIN_STRIDE, maximum=MAX_STRIDE)
            if stride is not None and stride % 4:
                raise js.error(f"bufferView {i} byteStride is {stride}, expected a multiple of 4", *p, "byteStride")
            target = js.int(bv, "target", *p, default=None)
            if target is not None and target not in (ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER):
                raise js.error(f"bufferView {i} target is {target}, expected 34962 or 34963", *p, "target")
            if target == ELEMENT_ARRAY_BUFFER and stride is not None:
                raise js.error(f"bufferView {i} holds indices (target 34963) but defines byteStride {stride}; "
                               "index data must be tightly packed", *p, "byteStride")
            if off + length > buffer_lengths[b]:
                raise js.error(f"bufferView {i} spans bytes {off}..{off + length} of buffer {b}, which has "
                               f"{buffer_lengths[b]}", *p, "byteLength")
            self.views.append(_View(b, off, length, stride))
        for i, acc in enumerate(js.array("accessors")):
            self.accessors.append(self._validate_accessor(i, acc))

    def _validate_accessor(self, i: int, acc: dict) -> _Accessor:
        js = self.js
        p = ("accessors", i)
        comp = js.int(acc, "componentType", *p, required=True)
        if comp not in COMPONENT_DTYPES:
            raise js.error(f"accessor {i} componentType is {comp}, expected one of "
                           f"{', '.join(map(str, COMPONENT_DTYPES))}", *p, "componentType")
        typ = js.str(acc, "type", *p, required=True, choices=tuple(TYPE_SHAPES))
        count = js.int(acc, "count", *p, required=True, minimum=1)
        normalized = js.bool(acc, "normalized", *p)
        if normalized and comp in (FLOAT, UNSIGNED_INT):
            raise js.error(f"accessor {i} is normalized but its componentType is {COMPONENT_NAMES[comp]}; "
                           "only 8- and 16-bit integers can be normalized", *p, "normalized")
        ncomp = TYPE_COMPONENTS[typ]
        if count * ncomp > self.max_elements:
            raise js.error(f"accessor {i} declares {count} x {ncomp} components, over the limit of "
                           f"{self.max_elements}", *p, "count")
        view = js.index(acc, "bufferView", "bufferViews", *p)
        offset = js.int(acc, "byteOffset", *p, default=0)
        if view is None and "byteOffset" in acc:
            raise js.error(f"accessor {i} has a byteOffset but no bufferView", *p, "byteOffset")
        if view is not None:
            self._check_range(i, p, view, offset, comp, typ, count)
        else:
            self.unbacked_elements += count * ncomp
            if self.unbacked_elements > self.max_unbacked_elements:
                raise js.error(f"accessor {i} has no bufferView (all zeros) and declares {count} x {ncomp} "
                               f"components; accessors without data may declare at most "
                               f"{self.max_unbacked_elements} components in all", *p, "count")
        sparse = js.obj(acc, "sparse", *p)
        if sparse is not None:
            self._validate_sparse(i, p, sparse, comp, typ, count)
        return _Accessor(view, offset, comp, typ, count, normalized, sparse)

    def _check_range(self, i: int, p: tuple, view: int, offset: int, comp: int, typ: str, count: int,
                     *, what: str = "accessor", packed: bool = False) -> None:
        js = self.js
        bv = self.views[view]
        csize = COMPONENT_DTYPES[comp].itemsize
        elem = element_size(comp, typ)
        if offset % csize:
            raise js.error(f"{what} {i} byteOffset {offset} is not a multiple of its component size {csize}",
                           *p, "byteOffset")
        if (bv.offset + offset) % csize:
            raise js.error(f"{what} {i} starts at byte {bv.offset + offset} of buffer {bv.buffer}, not a multiple "
                           f"of its component size {csize}", *p)
        stride = bv.stride
        if stride is not None and packed:
            raise js.error(f"{what} {i} uses bufferView {view}, which defines byteStride {stride}; "
                           "sparse data must be tightly packed", *p, "bufferView")
        if stride is not None:
            if stride < elem:
                raise js.error(f"{what} {i} elements are {elem} bytes but bufferView {view} byteStride is {stride}",
                               *p, "bufferView")
            if stride % csize:
                raise js.error(f"bufferView {view} byteStride {stride} is not a multiple of the component size "
                               f"{csize} of {what} {i}", *p, "bufferView")
        step = stride if stride is not None else elem
        end = offset + step * (count - 1) + elem
        if end > bv.length:
            raise js.error(f"{what} {i} reads bytes {offset}..{end} of bufferView {view}, which has {bv.length}", *p)

    def _validate_sparse(self, i: int, p: tuple, sparse: dict, comp: int, typ: str, count: int) -> None:
        js = self.js
        sp = (*p, "sparse")
        scount = js.int(sparse, "count", *sp, required=True, minimum=1)
        if scount > count:
            raise js.error(f"accessor {i} sparse count {scount} exceeds the accessor count {count}", *sp, "count")
        ind = js.obj(sparse, "indices", *sp, required=True)
        val = js.obj(sparse, "values", *sp, required=True)
        ip, vp = (*sp, "indices"), (*sp, "values")
        iview = js.index(ind, "bufferView", "bufferViews", *ip, required=True)
        icomp = js.int(ind, "componentType", *ip, required=True)
        if icomp not in INDEX_COMPONENTS:
            raise js.error(f"accessor {i} sparse indices componentType is {icomp}, expected 5121, 5123 or 5125",
                           *ip, "componentType")
        self._check_range(i, ip, iview, js.int(ind, "byteOffset", *ip, default=0), icomp, "SCALAR", scount,
                          what="sparse indices of accessor", packed=True)
        vview = js.index(val, "bufferView", "bufferViews", *vp, required=True)
        self._check_range(i, vp, vview, js.int(val, "byteOffset", *vp, default=0), comp, typ, scount,
                          what="sparse values of accessor", packed=True)

    # ---------------------------------------------------------------- data
    def count(self, i: int) -> int:
        return self.accessors[i].count

    def describe(self, i: int) -> tuple[str, int, bool]:
        """``(type, componentType, normalized)`` of accessor ``i``."""
        a = self.accessors[i]
        return a.type, a.component, a.normalized

    def has_data(self, i: int) -> bool:
        """False for an accessor with neither bufferView nor sparse (all zeros by the spec)."""
        a = self.accessors[i]
        return a.view is not None or a.sparse is not None

    def raw(self, i: int, used_by: str = "") -> np.ndarray:
        """Accessor ``i`` in its component dtype, shape ``(count, ncomp)`` (matrices column-major flattened).

        Raises PsdError for non-finite floats and bad sparse indices. The result is cached and read-only.
        """
        a = self.accessors[i]
        ncomp = TYPE_COMPONENTS[a.type]
        # Every use counts, cached or not: the scene keeps (and later stacks) one array per reference, so a small
        # file naming one large accessor from hundreds of morph targets is refused before anything is allocated.
        self.referenced_elements += a.count * ncomp
        if self.referenced_elements > self.max_referenced_elements:
            raise self.js.error(f"accessor {i} ({a.count} x {ncomp} components) is used again, bringing the data the "
                                f"file's references decode to {self.referenced_elements} components, over the limit "
                                f"of {self.max_referenced_elements}{_used(used_by)}", "accessors", i)
        if i in self._cache:
            return self._cache[i]
        self.decoded_elements += a.count * ncomp
        if self.decoded_elements > self.max_elements:
            raise self.js.error(f"decoding accessor {i} brings the total to {self.decoded_elements} components, "
                                f"over the limit of {self.max_elements}{_used(used_by)}", "accessors", i)
        dtype = COMPONENT_DTYPES[a.component]
        if a.view is None:
            out = np.zeros((a.count, ncomp), dtype=dtype)
        else:
            # A read-only view of the file's bytes (no copy of large vertex data); a copy only where sparse
            # substitutions write into it.
            out = self._strided(i, a.view, a.offset, a.component, a.type, a.count, used_by)
            if a.sparse is not None:
                out = out.copy()
        if a.sparse is not None:
            self._apply_sparse(i, a, out, used_by)
        if a.component == FLOAT:
            # One pass over the data answers "all finite?" and keeps the range the loader's magnitude checks read
            # (made already, with others, by measure_ranges).
            lo, hi = self._ranges[i] if i in self._ranges else value_range(out)
            if not (np.isfinite(lo) and np.isfinite(hi)):
                bad = np.flatnonzero(~np.isfinite(out).all(axis=1))
                e = int(bad[0])
                raise self.js.error(f"accessor {i} element {e} is {out[e].tolist()}, expected finite numbers "
                                    f"({len(bad)} elements are not finite){_used(used_by)}", "accessors", i)
            self._ranges[i] = (lo, hi)
        if out.flags.writeable:
            out.flags.writeable = False
        self._cache[i] = out
        return out

    def measure_ranges(self, indices) -> None:
        """The ``(lo, hi)`` that :meth:`raw` checks, found for several accessors together before they are decoded:
        FLOAT accessors of one count and type, tightly packed, without sparse substitution, laid out one after
        another at a regular step in one buffer (a writer's morph targets) are read in one blocked pass
        (``geometry.row_ranges``) instead of one pass each. Anything else is left to :meth:`raw`'s own pass; this
        only makes the same check faster (:meth:`raw` still refuses what is not finite, and counts what it
        decodes). Indices that are not accessors of that kind are ignored (the caller's reads refuse them)."""
        todo = []
        for i in indices:
            if not is_integer(i) or not 0 <= i < len(self.accessors) or i in self._ranges or i in self._cache:
                continue
            if i not in todo:
                todo.append(int(i))
        if len(todo) < 2:
            return
        first = self.accessors[todo[0]]
        ncomp = TYPE_COMPONENTS[first.type]
        size = element_size(FLOAT, first.type)
        starts = []
        for i in todo:
            a = self.accessors[i]
            if (a.view is None or a.sparse is not None or a.component != FLOAT or a.type != first.type
                    or a.count != first.count or a.count == 0 or TYPE_SHAPES[a.type][0] != 1):
                return
            bv = self.views[a.view]
            if bv.stride not in (None, size) or bv.buffer != self.views[first.view].buffer:
                return
            starts.append(bv.offset + a.offset)
        step = starts[1] - starts[0]
        data = self.buffers[self.views[first.view].buffer]
        if (data is None or step <= 0 or step % 4 or starts[0] % 4
                or any(b - a != step for a, b in zip(starts, starts[1:]))):
            return
        n = first.count * ncomp  # each run's bytes were checked to lie inside its view and buffer
        base = np.ndarray((n,), dtype=np.float32, buffer=data, offset=starts[0])
        rows = np.lib.stride_tricks.as_strided(base, shape=(len(todo), n), strides=(step, 4), writeable=False)
        lo, hi = row_ranges(rows)
        for i, low, high in zip(todo, lo.tolist(), hi.tolist()):
            self._ranges[i] = (low, high)

    def value_range(self, i: int) -> tuple[float, float] | None:
        """``(lo, hi)`` over every component of FLOAT accessor ``i`` once decoded or measured (found by its
        finiteness check or :meth:`measure_ranges`, so a magnitude check needs no second pass over the data); None
        for other accessors or before either."""
        return self._ranges.get(i)

    def floats(self, i: int, used_by: str = "") -> np.ndarray:
        """Accessor ``i`` as float64 ``(count, ncomp)``, normalized integers mapped by the glTF formulas."""
        a = self.accessors[i]
        raw = self.raw(i, used_by)
        if not a.normalized or a.component == FLOAT:
            return raw.astype(np.float64)
        return dequantize(raw, a.component)

    def floats32(self, i: int, used_by: str = "") -> np.ndarray:
        """Accessor ``i`` as float32 ``(count, ncomp)``: a FLOAT accessor is returned as decoded (read-only, no
        float64 round trip: vertex data of large meshes stays one copy), others through :meth:`floats`."""
        a = self.accessors[i]
        if a.component == FLOAT:
            return self.raw(i, used_by)
        return self.floats(i, used_by).astype(np.float32)

    def release(self, i: int) -> None:
        """Forget the decoded copy of accessor ``i`` (its caller keeps the array): bounded memory for large files."""
        self._cache.pop(i, None)

    def _buffer(self, i: int, view: int, used_by: str) -> memoryview:
        bv = self.views[view]
        data = self.buffers[bv.buffer]
        if data is None:
            raise self.js.error(f"accessor {i} reads buffer {bv.buffer}, which has no data (no uri and not the "
                                f"GLB binary chunk){_used(used_by)}", "buffers", bv.buffer)
        return memoryview(data)

    def _strided(self, i: int, view: int, offset: int, comp: int, typ: str, count: int, used_by: str) -> np.ndarray:
        """A zero-copy view of already bounds-checked data (see :meth:`_check_range`)."""
        bv = self.views[view]
        data = self._buffer(i, view, used_by)
        dtype = COMPONENT_DTYPES[comp]
        cols, rows = TYPE_SHAPES[typ]
        csize = dtype.itemsize
        col_stride = column_stride(comp, typ)
        stride = bv.stride if bv.stride is not None else element_size(comp, typ)
        start = bv.offset + offset
        end = start + stride * (count - 1) + element_size(comp, typ)
        if end > len(data):  # the buffer's bytes were checked against byteLength; this guards the invariant
            raise self.js.error(f"accessor {i} reads bytes {start}..{end} of buffer {bv.buffer}, which has "
                                f"{len(data)}{_used(used_by)}", "accessors", i)
        arr = np.ndarray((count, cols, rows), dtype=dtype, buffer=data, offset=start,
                         strides=(stride, col_stride, csize))
        return arr.reshape(count, cols * rows) if cols == 1 else arr.reshape(count, cols * rows).copy()

    def _apply_sparse(self, i: int, a: _Accessor, out: np.ndarray, used_by: str) -> None:
        js = self.js
        sp = a.sparse
        scount = int(sp["count"])
        ind, val = sp["indices"], sp["values"]
        idx = self._strided(i, int(ind["bufferView"]), int(ind.get("byteOffset", 0)), int(ind["componentType"]),
                            "SCALAR", scount, used_by)[:, 0].astype(np.int64)
        if np.any(idx >= a.count):
            k = int(np.flatnonzero(idx >= a.count)[0])
            raise js.error(f"accessor {i} sparse index {k} is {int(idx[k])}, expected < count {a.count}"
                           f"{_used(used_by)}", "accessors", i, "sparse", "indices")
        if scount > 1 and np.any(np.diff(idx) <= 0):
            k = int(np.flatnonzero(np.diff(idx) <= 0)[0]) + 1
            raise js.error(f"accessor {i} sparse index {k} is {int(idx[k])} after {int(idx[k - 1])}, expected "
                           f"strictly increasing indices{_used(used_by)}", "accessors", i, "sparse", "indices")
        values = self._strided(i, int(val["bufferView"]), int(val.get("byteOffset", 0)), a.component, a.type,
                               scount, used_by)
        out[idx] = values


def _all_finite(a: np.ndarray) -> bool:
    """True when every element is finite: one float64 sum (float32 values cannot overflow it; any NaN or
    infinity makes it non-finite), instead of a boolean array per element."""
    with np.errstate(all="ignore"):
        return bool(np.isfinite(np.add.reduce(a, axis=None, dtype=np.float64)))


def dequantize(raw: np.ndarray, component: int) -> np.ndarray:
    """Normalized integers to float64 by the glTF 2.0 formulas (section 3.11).

    ``BYTE: max(c / 127, -1)``, ``UNSIGNED_BYTE: c / 255``, ``SHORT: max(c / 32767, -1)``,
    ``UNSIGNED_SHORT: c / 65535``.
    """
    x = raw.astype(np.float64)
    if component == BYTE:
        return np.maximum(x / 127.0, -1.0)
    if component == UNSIGNED_BYTE:
        return x / 255.0
    if component == SHORT:
        return np.maximum(x / 32767.0, -1.0)
    if component == UNSIGNED_SHORT:
        return x / 65535.0
    raise ValueError(f"componentType {component} cannot be normalized")


def _used(used_by: str) -> str:
    return f", used by {used_by}" if used_by else ""


#: The largest magnitude a float32 accessor holds (``np.finfo(np.float32).max``, about 3.4e38).
FLOAT32_MAX = float(np.finfo(np.float32).max)


def storable_float32(array: np.ndarray, what: str, *, file: str | os.PathLike | None = None,
                     keep_nonfinite: bool = False) -> np.ndarray:
    """``array`` as float32 for a glTF accessor, or a PsdError naming ``what`` is written (``accessor 'psd: example
    smile POSITION'``), the element (row) and its value when one is not finite or beyond float32's range: a
    float64 of 1e39 became infinity, and the file could not be written (``ValueError: out of range float``).
    ``keep_nonfinite``: NaN and infinity given as such are kept (a test writing a bad file on purpose); a finite
    value that the cast would turn into infinity is still refused."""
    a = np.asarray(array)
    with np.errstate(all="ignore"):
        cast = a.astype(np.float32)
    if _all_finite(cast):
        return cast
    flat = cast.reshape(len(cast), -1) if cast.ndim > 1 else cast.reshape(-1, 1)
    given = a.reshape(flat.shape)
    broken = ~np.isfinite(flat)
    if keep_nonfinite:
        broken &= np.isfinite(given)
        if not broken.any():
            return cast
    row = int(np.flatnonzero(broken.any(axis=1))[0])
    bad = float(given[row][broken[row]][0])
    reason = "is not a number" if bad != bad else (f"is beyond float32's range (±{FLOAT32_MAX:.3g})"
                                                   if np.isfinite(bad) else "is not finite")
    raise PsdError(f"cannot store {what}: element {row} holds {bad:.6g}, which {reason}; a glTF accessor holds "
                   "32-bit floats", file=file)
