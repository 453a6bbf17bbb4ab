"""The loader's large-file paths, exercised on small files by lowering their thresholds: a mapped file decodes to the
same arrays and refuses the same faults (file and JSON pointer) as a read one; the one-pass range that checks
finiteness and magnitude is numpy's min and max; the chunked skin-weight renormalisation gives the arrays and the
warnings of one chunk.

Oracles: the read path of the same file, numpy's reductions, and the chunk size set so large that one chunk holds
every vertex.
"""

from __future__ import annotations

import json
import mmap
import struct

import numpy as np
import pytest

from viewer.core import geometry
from viewer.errors import PsdError
from viewer.io import gltf, gltf_container
from viewer.io.gltf import load_scene
from viewer.io.gltf_builder import GltfBuilder
from viewer.io.synthetic import write_synthetic_rig


@pytest.fixture
def mapped(monkeypatch):
    """Every file mapped, however small."""
    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)


def _arrays(scene) -> list[np.ndarray]:
    out = []
    for mesh in scene.meshes:
        for p in mesh.primitives:
            out += [p.positions, p.normals, p.indices, p.joints, p.weights]
            out += [a for t in p.targets for a in (t.position, t.normal) if a is not None]
    return out + [s.inverse_bind_matrices for s in scene.skins]


def _root(a: np.ndarray):
    while isinstance(a, np.ndarray) and a.base is not None:
        a = a.base
    return a


def test_a_mapped_file_decodes_to_the_arrays_of_a_read_one(tmp_path, monkeypatch):
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 3000, 6)
    read = load_scene(path)
    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    mapped = load_scene(path)
    assert [str(w) for w in mapped.warnings] == [str(w) for w in read.warnings]
    for a, b in zip(_arrays(mapped), _arrays(read), strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    target = mapped.meshes[0].primitives[0].targets[0].position
    assert isinstance(_root(target), mmap.mmap) and not target.flags.writeable  # a view of the map, no copy


def _poke_float(path, accessor: int, element: int, value: float) -> None:
    """Overwrite one float32 of accessor ``accessor`` in the GLB at ``path`` (its first component of ``element``)."""
    data = bytearray(path.read_bytes())
    json_length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(bytes(data[20:20 + json_length]))
    acc = doc["accessors"][accessor]
    view = doc["bufferViews"][acc["bufferView"]]
    start = 20 + json_length + 8 + view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    struct.pack_into("<f", data, start + 12 * element, value)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("value, needle", [
    (float("nan"), r"accessor 9 element 1234 is \[nan, .*expected finite numbers .*used by "
                   r"/meshes/0/primitives/0/targets/3/POSITION"),
    (float("inf"), r"accessor 9 element 1234 is \[inf, .*expected finite numbers"),
    (5e4, r"morph target 3 POSITION deltas holds 50000 \(element 1234\), beyond"),
])
def test_a_mapped_file_refuses_a_bad_morph_target_as_a_read_one_does(tmp_path, monkeypatch, value, needle):
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 3000, 6)
    _poke_float(path, 9, 1234, value)  # accessors: positions, normals, joints, weights, indices, ibm, then targets
    errors = []
    for threshold in (2**40, 0):  # read, then mapped
        monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", threshold)
        with pytest.raises(PsdError, match=needle) as e:
            load_scene(path)
        errors.append(str(e.value))
    assert errors[0] == errors[1] and str(path) in errors[0]


def test_a_mapped_gltf_with_its_text_loads(tmp_path, mapped):
    b = GltfBuilder()
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": b.add_accessor(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32))}}]}]
    b.json["nodes"] = [{"mesh": 0}]
    path = tmp_path / "t.glb"
    b.write(path)
    assert load_scene(path).meshes[0].primitives[0].positions.shape == (3, 3)


@pytest.mark.parametrize("shape, chunk", [((1000, 3), 7), ((1000, 3), 10**6), ((4, 4, 4), 3), ((5,), 2)])
def test_value_range_is_the_min_and_max_of_the_array(monkeypatch, shape, chunk):
    monkeypatch.setattr(geometry, "RANGE_CHUNK", chunk)
    monkeypatch.setattr(geometry, "RANGE_PARALLEL_MIN", 16)  # the threaded path too
    a = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    for values in (a, a[..., ::2], a[::3]):  # contiguous, strided columns, strided rows
        assert geometry.value_range(values) == (float(values.min()), float(values.max()))
    for bad, lo_finite, hi_finite in ((np.nan, False, False), (np.inf, True, False), (-np.inf, False, True)):
        b = a.copy()
        b.reshape(-1)[len(b.reshape(-1)) // 2 + 1] = bad
        lo, hi = geometry.value_range(b)
        assert (np.isfinite(lo), np.isfinite(hi)) == (lo_finite, hi_finite)
    assert geometry.value_range(np.zeros((0, 3), np.float32)) == (0.0, 0.0)


@pytest.mark.parametrize("block_bytes, parallel_min", [(1 << 22, 1 << 21), (64, 16)])  # one block; many, threaded
def test_row_ranges_are_each_rows_min_and_max(monkeypatch, block_bytes, parallel_min):
    monkeypatch.setattr(geometry, "ROW_RANGE_BLOCK_BYTES", block_bytes)
    monkeypatch.setattr(geometry, "RANGE_PARALLEL_MIN", parallel_min)
    big = np.random.default_rng(6).normal(size=(7, 5003)).astype(np.float32)
    rows = big[::2, 1:]  # rows apart in memory, as morph targets with something between them
    lo, hi = geometry.row_ranges(rows)
    np.testing.assert_array_equal(lo, rows.min(axis=1))
    np.testing.assert_array_equal(hi, rows.max(axis=1))
    bad = rows.copy()
    bad[1, 4000], bad[2, 17], bad[3, 2500] = np.nan, np.inf, -np.inf
    lo, hi = geometry.row_ranges(bad)
    assert np.isfinite(lo).tolist() == [True, False, True, False]
    assert np.isfinite(hi).tolist() == [True, False, False, True]
    assert [len(x) for x in geometry.row_ranges(np.zeros((3, 0), np.float32))] == [3, 3]


def _weighted_triangles(weights: np.ndarray, joints: np.ndarray) -> GltfBuilder:
    v = len(weights)
    b = GltfBuilder()
    attrs = {"POSITION": b.add_accessor(np.random.default_rng(1).normal(size=(v, 3)).astype(np.float32)),
             "WEIGHTS_0": b.add_accessor(weights[:, :4], bounds=False),
             "JOINTS_0": b.add_accessor(joints[:, :4])}
    if weights.shape[1] > 4:
        attrs["WEIGHTS_1"] = b.add_accessor(weights[:, 4:], bounds=False)
        attrs["JOINTS_1"] = b.add_accessor(joints[:, 4:])
    b.json["meshes"] = [{"primitives": [{"attributes": attrs, "mode": 0}]}]
    b.json["nodes"] = [{"mesh": 0, "skin": 0}, {"name": "a"}, {"name": "b"}]
    b.json["skins"] = [{"joints": [1, 2]}]
    return b


@pytest.mark.parametrize("sets", [1, 2])
def test_chunked_skin_weights_give_the_arrays_and_warnings_of_one_chunk(tmp_path, monkeypatch, sets):
    rng = np.random.default_rng(2)
    v = 200
    weights = rng.uniform(0, 1, (v, 4 * sets)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    weights[[3, 57, 150]] *= np.float32(1.5)  # off in three chunks, the worst in the last
    weights[151] *= np.float32(1.7)
    weights[[10, 120]] = 0  # no weight at all
    joints = rng.integers(0, 2, (v, 4 * sets)).astype(np.uint8)
    path = tmp_path / "w.glb"
    _weighted_triangles(weights, joints).write(path)
    results = []
    for chunk in (10**6, 16):
        monkeypatch.setattr(gltf, "VERTEX_CHUNK", chunk)
        scene = load_scene(path)
        p = scene.meshes[0].primitives[0]
        results.append((p.joints, p.weights, [str(w) for w in scene.warnings]))
    (j1, w1, warn1), (j2, w2, warn2) = results
    np.testing.assert_array_equal(j1, j2)
    np.testing.assert_array_equal(w1, w2)
    assert warn1 == warn2
    if sets == 1:  # (two sets are reduced to the four largest and renormalised first)
        assert any("weights of 4 vertices did not sum to 1 (worst: vertex 151" in w for w in warn1)
        assert any("weights of 2 vertices sum to 0" in w for w in warn1)
    assert w1.dtype == np.float32 and j1.dtype == np.uint16 and w1[10, 0] == 1 and j1[120, 0] == 0


def test_a_negative_weight_in_a_later_chunk_is_refused_naming_it(tmp_path, monkeypatch):
    weights = np.tile(np.array([0.5, 0.5, 0, 0], np.float32), (100, 1))
    weights[77, 1] = -0.25
    path = tmp_path / "w.glb"
    _weighted_triangles(weights, np.zeros((100, 4), np.uint8)).write(path)
    monkeypatch.setattr(gltf, "VERTEX_CHUNK", 16)
    with pytest.raises(PsdError, match=r"weight -0.25 of vertex 77 \(influence 1\) is negative; 1 vertices") as e:
        load_scene(path)
    assert "/meshes/0/primitives/0/attributes/WEIGHTS_0" in str(e.value)


def test_the_loaders_largest_deltas_are_those_of_the_arrays(tmp_path):
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 5)
    from viewer.io.rigs import load_rig

    geometry = load_rig(path).geometry
    known = geometry.largest_deltas.copy()
    geometry.largest_deltas = None  # found again from the arrays
    np.testing.assert_array_equal(geometry.largest_target_deltas(), known)
    assert known.shape == (5,) and np.all(known > 0)


@pytest.mark.parametrize("mode, storage", [("psd", "float"), ("psd", "half"), ("shepard", "float"),
                                           ("wpsd", "float"), ("blend", "float")])
def test_the_correctives_bound_is_never_below_what_they_move(tmp_path, mode, storage):
    """Rig.check_result skips the second pass over the deltas where the bound says nothing can be absurd: the bound
    must hold at every pose, in range and far outside it."""
    from viewer.io.rigs import load_rig

    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    rig = load_rig(path).with_storage(precision=storage)
    rng = np.random.default_rng(3)
    for k in range(12):
        pose = {"elbow": float(rng.uniform(-300, 450)), "axis_1": float(rng.uniform(-4, 4)),
                "axis_2": float(rng.uniform(-1, 1))}
        weights = rng.normal(scale=10.0 ** (k % 4), size=6) if mode == "blend" else None
        d = rig.corrective(pose, mode=mode, weights=weights).astype(np.float64)
        reach = float(np.sqrt(np.max(np.einsum("vi,vi->v", d, d))))
        assert reach <= rig._corrective_bound(pose, mode=mode, weights=weights)
