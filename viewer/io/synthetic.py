"""Synthetic rigs of any size, written as real rig files: for ``psd bench`` and the scale tests.

A tube of ``vertices`` vertices along +X, skinned to a three-joint chain (shoulder, elbow, wrist), with a pose space
of one joint axis (the elbow) and ``axes - 1`` abstract axes, and ``examples`` examples at distinct poses, each
with a smooth corrective as a morph target. ``band`` < 1 makes every corrective move only that fraction of the
vertices (a band around the elbow, as correctives do), so sparse storage has something to drop.

The GLB is streamed to disk one target at a time (:func:`write_synthetic_rig`): a 1M-vertex × 128-example rig
(1.6 GB) never needs its deltas in memory at once.
"""

from __future__ import annotations

import math
import os

import numpy as np

from viewer.core.geometry import column_extent
from viewer.io.atomic import atomic_output
from viewer.io.glb import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_INT, UNSIGNED_SHORT, glb_head, glb_padding

AMPLITUDE = 0.01  # largest corrective, metres (the tube is 1 m long)


def tube(vertices: int, *, length: float = 1.0, radius: float = 0.05):
    """A tube of about ``vertices`` vertices: (positions (V, 3), normals (V, 3), triangles (T, 3) uint32)."""
    segments = max(8, int(round(math.sqrt(vertices / 8.0))))
    rings = max(2, vertices // segments)
    x = np.linspace(0.0, length, rings, dtype=np.float32)
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False, dtype=np.float32)
    xx, aa = np.meshgrid(x, a, indexing="ij")
    normals = np.stack([np.zeros_like(aa), np.cos(aa), np.sin(aa)], axis=-1).reshape(-1, 3)
    positions = np.stack([xx, radius * np.cos(aa), radius * np.sin(aa)], axis=-1).reshape(-1, 3)
    r, s = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    i0 = r * segments + s
    i1 = r * segments + (s + 1) % segments
    j0, j1 = i0 + segments, i1 + segments
    tris = np.stack([np.stack([i0, i1, j1], -1), np.stack([i0, j1, j0], -1)], axis=2).reshape(-1, 3)
    return positions.astype(np.float32), normals.astype(np.float32), tris.astype(np.uint32)


def _skin(positions: np.ndarray, elbow: float, blend: float = 0.08):
    t = np.clip((positions[:, 0] - (elbow - blend)) / (2 * blend), 0.0, 1.0)
    t = t * t * (3 - 2 * t)
    joints = np.zeros((len(positions), 4), np.uint16)
    joints[:, 0], joints[:, 1] = 0, 1  # the upper arm follows the shoulder, the forearm the elbow
    weights = np.zeros((len(positions), 4), np.float32)
    weights[:, 0], weights[:, 1] = 1 - t, t
    return joints, weights


def example_poses(examples: int, axes: int, seed: int) -> np.ndarray:
    """``(N, A)`` distinct poses in normalised units (elbow in [0, 1], the others in [-0.5, 0.5])."""
    rng = np.random.default_rng(seed)
    out = rng.uniform(-0.5, 0.5, (examples, axes))
    out[:, 0] = rng.uniform(0.05, 1.0, examples)
    return out


def corrective(positions: np.ndarray, k: int, seed: int, band: float) -> np.ndarray:
    """Example ``k``'s smooth delta, ``(V, 3) float32``; zero outside its band when ``band`` < 1."""
    rng = np.random.default_rng(seed * 1000 + k)
    frequency = rng.normal(scale=6.0, size=(3, 3))
    phase = rng.uniform(0, 2 * np.pi, 3)
    d = AMPLITUDE * np.sin(positions.astype(np.float64) @ frequency + phase)
    if band < 1.0:  # a smooth window around the elbow, exactly zero outside it
        x = (positions[:, 0].astype(np.float64) - 0.5) / (0.5 * band)
        d *= np.where(np.abs(x) < 1.0, 0.5 + 0.5 * np.cos(np.pi * np.clip(x, -1, 1)), 0.0)[:, None]
    return d.astype(np.float32)


def write_synthetic_rig(path, vertices: int, examples: int, *, axes: int = 4, band: float = 1.0, seed: int = 0,
                        sigma: float = 0.5) -> dict:
    """Write the rig; returns what it holds (``vertices``, ``examples``, ``bytes``, ``poses``)."""
    positions, normals, tris = tube(vertices)
    v = len(positions)
    joints, weights = _skin(positions, 0.5)
    poses = example_poses(examples, axes, seed)
    views, accessors = [], []
    offset = 0
    blobs = []  # (offset, callable producing bytes) streamed in order

    def add(nbytes: int, produce, *, component: int, kind: str, count: int, target: int | None = None,
            bounds=None) -> int:
        nonlocal offset
        pad = -offset % 4
        offset += pad
        view = {"buffer": 0, "byteOffset": offset, "byteLength": nbytes}
        if target is not None:
            view["target"] = target
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": count, "type": kind}
        if bounds is not None:
            acc["min"], acc["max"] = bounds
        accessors.append(acc)
        blobs.append((pad, produce))
        offset += nbytes
        return len(accessors) - 1

    def bounds(a):
        lo, hi = column_extent(a)
        return [float(x) for x in lo], [float(x) for x in hi]

    pos_i = add(positions.nbytes, positions.tobytes, component=FLOAT, kind="VEC3", count=v, target=ARRAY_BUFFER,
                bounds=bounds(positions))
    nrm_i = add(normals.nbytes, normals.tobytes, component=FLOAT, kind="VEC3", count=v, target=ARRAY_BUFFER)
    jnt_i = add(joints.nbytes, joints.tobytes, component=UNSIGNED_SHORT, kind="VEC4", count=v, target=ARRAY_BUFFER)
    wgt_i = add(weights.nbytes, weights.tobytes, component=FLOAT, kind="VEC4", count=v, target=ARRAY_BUFFER)
    idx_i = add(tris.nbytes, tris.tobytes, component=UNSIGNED_INT, kind="SCALAR", count=tris.size,
                target=ELEMENT_ARRAY_BUFFER)
    ibm = np.tile(np.eye(4, dtype=np.float32), (3, 1, 1))
    ibm[1, 0, 3], ibm[2, 0, 3] = -0.5, -1.0  # joints at x = 0, 0.5, 1: the inverse binds translate back
    ibm_bytes = np.ascontiguousarray(ibm.transpose(0, 2, 1)).tobytes()
    ibm_i = add(len(ibm_bytes), lambda: ibm_bytes, component=FLOAT, kind="MAT4", count=3)
    targets = []
    for k in range(examples):
        targets.append({"POSITION": add(v * 12, lambda k=k: corrective(positions, k, seed, band).tobytes(),
                                        component=FLOAT, kind="VEC3", count=v, bounds=None)})
    # POSITION targets need min/max (glTF): computed on the fly would cost a pass; the amplitude bounds them.
    for t in targets:
        accessors[t["POSITION"]]["min"] = [-AMPLITUDE] * 3
        accessors[t["POSITION"]]["max"] = [AMPLITUDE] * 3
    binary_length = offset  # the BIN chunk's data; glb_padding ends it on a 4-byte boundary
    axes_json = [{"name": "elbow", "min": 0.0, "max": 150.0, "default": 0.0, "joint": 1, "rotation_axis": [0, 0, 1]}]
    axes_json += [{"name": f"axis_{a}", "min": -1.0, "max": 1.0, "default": 0.0} for a in range(1, axes)]
    spans = [150.0] + [2.0] * (axes - 1)
    examples_json = [{"name": f"example_{k}", "target": k,
                      "pose": {axes_json[a]["name"]: float(poses[k, a] * spans[a]) for a in range(axes)}}
                     for k in range(examples)]
    doc = {
        "asset": {"version": "2.0", "generator": "psd-viewer viewer.io.synthetic"},
        "scene": 0, "scenes": [{"nodes": [0, 3]}],
        "nodes": [{"name": "shoulder", "children": [1]}, {"name": "elbow", "translation": [0.5, 0, 0], "children": [2]},
                  {"name": "wrist", "translation": [0.5, 0, 0]}, {"name": "tube", "mesh": 0, "skin": 0}],
        "skins": [{"joints": [0, 1, 2], "inverseBindMatrices": ibm_i, "skeleton": 0}],
        "meshes": [{"name": "tube", "primitives": [{"attributes": {"POSITION": pos_i, "NORMAL": nrm_i,
                                                                   "JOINTS_0": jnt_i, "WEIGHTS_0": wgt_i},
                                                    "indices": idx_i, "targets": targets}],
                    "weights": [0.0] * examples, "extras": {"targetNames": [e["name"] for e in examples_json]}}],
        "buffers": [{"byteLength": binary_length}], "bufferViews": views, "accessors": accessors,
        "extras": {"psd": {"version": 1, "generator": "viewer.io.synthetic", "mesh_node": 3, "axes": axes_json,
                           "examples": examples_json,
                           "solver": {"method": "rbf", "kernel": "gaussian", "sigma": sigma, "polynomial": -1}}},
    }
    head = glb_head(doc, binary_length)  # the header, the JSON chunk, the BIN chunk's header; the data streams after
    total = len(head) + binary_length + len(glb_padding(binary_length))
    with atomic_output(path) as f:
        f.write(head)
        for pad, produce in blobs:
            f.write(b"\0" * pad)
            f.write(produce())
        f.write(glb_padding(binary_length))
    return {"vertices": v, "examples": examples, "bytes": total, "poses": poses, "path": os.fspath(path)}
