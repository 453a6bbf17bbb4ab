"""How the per-vertex corrective data are stored: sparse (only the vertices something moves) and float or half.

Most correctives move a band of vertices. By default only the rows of vertices that some shape moves are stored
(exactly-zero rows are dropped), with a per-vertex slot index (−1 for none) that the shader (``a_slot``) and the
CPU twin read; ``threshold`` (a fraction of the rest bounding-box diagonal) also drops rows whose largest delta is
at most that, an approximation the user asks for. ``half`` stores the deltas as float16 (RGBA16F textures); the
error it introduces is reported, relative to the largest displacement.

Pure numpy; :func:`pack_rows` is chunked so that a 1M-vertex × 128-shape set needs no second full-size temporary.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from viewer.errors import PsdError

PRECISIONS = ("float", "half")
#: Half storage must keep its error at or below this fraction of the largest displacement (float16 keeps 11 bits:
#: 2^-11 ≈ 4.9e-4 of a value's magnitude).
HALF_ERROR_LIMIT = 1e-3
HALF_MAX = 65504.0  # the largest finite float16
ROW_CHUNK = 65536  # vertices scanned or packed per step


@dataclasses.dataclass(frozen=True)
class StorageSettings:
    """``precision``: "float" (float32) or "half" (float16); ``threshold``: rows whose largest |delta| is at most this
    fraction of the bounding-box diagonal are dropped (0: only exactly-zero rows)."""

    precision: str = "float"
    threshold: float = 0.0

    def validate(self) -> "StorageSettings":
        if self.precision not in PRECISIONS:
            raise PsdError(f"storage {self.precision!r}, expected one of {', '.join(PRECISIONS)}",
                           field=("storage", "precision"))
        t = self.threshold
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not (np.isfinite(t) and 0 <= t < 1):
            raise PsdError(f"threshold {t!r}, expected a number >= 0 and < 1 (a fraction of the bounding-box "
                           "diagonal)", field=("storage", "threshold"))
        return self


@dataclasses.dataclass(frozen=True)
class StorageReport:
    """What storing a set of per-vertex rows cost, and what it changed."""

    vertex_count: int
    stored_rows: int  # S: vertices with a row
    columns: int  # shapes (or basis functions) per row
    dense_bytes: int  # float32, every vertex
    stored_bytes: int  # as stored (sparse rows, float or half)
    dropped_max: float  # largest |delta| of a dropped row (0 unless threshold > 0)
    half_error: float  # largest |stored − float32| / largest |delta| (0 for float)

    def describe(self) -> str:
        parts = [f"{self.stored_rows} of {self.vertex_count} vertices stored ({_mib(self.stored_bytes)}; dense "
                 f"float32 would be {_mib(self.dense_bytes)})"]
        if self.dropped_max > 0:
            parts.append(f"rows dropped by the threshold moved at most {self.dropped_max:.3g}")
        if self.half_error > 0:
            parts.append(f"half precision error {self.half_error:.2e} of the largest displacement")
        return "; ".join(parts)


def _mib(n: int) -> str:
    return f"{n / 2**20:.2f} MiB"


def moving_rows(*arrays: np.ndarray, limit: float = 0.0) -> np.ndarray:
    """Vertices where any of the ``(V, C, 3)`` arrays has a component of magnitude above ``limit``: ``(S,) int64``,
    ascending. Scanned in chunks of :data:`ROW_CHUNK` vertices."""
    v = len(arrays[0])
    keep = np.zeros(v, dtype=bool)
    for a in arrays:
        if a is None or a.size == 0:
            continue
        shapes = a.transpose(1, 0, 2) if a.ndim == 3 else None
        if shapes is not None and shapes[0].flags.c_contiguous and not a.flags.c_contiguous:
            # Target-major rows (the file's layout): one contiguous pass per shape, stopping once every vertex
            # is known to move (a dense set is decided by its first shape).
            for shape in shapes:
                keep |= (np.abs(shape).max(axis=1) > limit) if limit > 0 else (shape != 0).any(axis=1)
                if keep.all():
                    break
            continue
        axes = tuple(range(1, a.ndim))
        for r0 in range(0, v, ROW_CHUNK):
            block = a[r0:r0 + ROW_CHUNK]  # any memory layout (target-major views too)
            keep[r0:r0 + ROW_CHUNK] |= (np.abs(block).max(axis=axes) > limit) if limit > 0 else \
                (block != 0).any(axis=axes)
    return np.flatnonzero(keep)


def slots_of(rows: np.ndarray, vertex_count: int) -> np.ndarray | None:
    """The per-vertex slot index (row of each vertex, −1 for none), or None when every vertex has its own row in order
    (dense: no indirection)."""
    if len(rows) == vertex_count:
        return None
    slots = np.full(vertex_count, -1, dtype=np.int32)
    slots[rows] = np.arange(len(rows), dtype=np.int32)
    slots.flags.writeable = False
    return slots


def pack_rows(array: np.ndarray, rows: np.ndarray | None, precision: str) -> np.ndarray:
    """``array[rows]`` in the storage dtype (float32 or float16), read-only; no copy when dense and float32 (the
    result may then be a view in another memory layout, e.g. target-major: every reader handles that)."""
    dtype = np.float16 if precision == "half" else np.float32
    if rows is None and array.dtype == dtype:
        out = array
    else:
        n = len(array) if rows is None else len(rows)
        out = np.empty((n,) + array.shape[1:], dtype=dtype)
        for r0 in range(0, n, ROW_CHUNK):
            index = slice(r0, r0 + ROW_CHUNK) if rows is None else rows[r0:r0 + ROW_CHUNK]
            out[r0:r0 + ROW_CHUNK] = array[index]
    if out.flags.writeable and out is not array:
        out.flags.writeable = False
    return out


def half_error(stored: np.ndarray, original: np.ndarray, rows: np.ndarray | None) -> float:
    """Largest ``|stored − original|`` over the largest ``|original|`` (chunked; 0 for an all-zero set)."""
    top = 0.0
    err = 0.0
    n = len(stored)
    for r0 in range(0, n, ROW_CHUNK):
        index = slice(r0, r0 + ROW_CHUNK) if rows is None else rows[r0:r0 + ROW_CHUNK]
        o = np.asarray(original[index], np.float32)
        top = max(top, float(np.abs(o).max(initial=0.0)))
        err = max(err, float(np.abs(stored[r0:r0 + ROW_CHUNK].astype(np.float32) - o).max(initial=0.0)))
    return err / top if top > 0 else 0.0


def check_half_range(array: np.ndarray, what: str) -> None:
    """Refuse half storage for values float16 cannot hold (|x| > 65504 becomes infinite)."""
    top = 0.0
    for r0 in range(0, len(array), ROW_CHUNK):
        top = max(top, float(np.abs(array[r0:r0 + ROW_CHUNK]).max(initial=0.0)))
    if top > HALF_MAX:
        raise PsdError(f"{what} reach {top:.3g}, beyond float16's largest value {HALF_MAX:g}: use --storage float",
                       field=("storage", "precision"))
