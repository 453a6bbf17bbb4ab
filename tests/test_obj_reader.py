"""The OBJ sculpt reader: numpy's reader of whole runs of ``v`` lines and the line-by-line one read the same numbers,
by the same objects, on every kind of file an exporter writes; files the run reader cannot take (malformed lines,
vertices interleaved with other lines, bare carriage returns) go line by line, which names the line at fault."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.errors import PsdError
from viewer.io import sculpts


def _line_by_line(path, limit=None):
    """The reader with the run reader switched off."""
    saved = sculpts.OBJ_WHOLE_READ_BYTES
    sculpts.OBJ_WHOLE_READ_BYTES = -1
    try:
        return sculpts._obj_objects(path, None, limit)
    finally:
        sculpts.OBJ_WHOLE_READ_BYTES = saved


def _same(a, b):
    (objects_a, found_a), (objects_b, found_b) = a, b
    assert found_a == found_b
    assert [name for name, _ in objects_a] == [name for name, _ in objects_b]
    for (_, pa), (_, pb) in zip(objects_a, objects_b):
        assert pa.dtype == pb.dtype == np.float64
        np.testing.assert_array_equal(pa, pb)  # bit for bit: both parse with correct rounding


def _points(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-6, 6, size=(n, 1))).tolist()


def _v_lines(points, fmt="v {:.9g} {:.9g} {:.9g}", newline="\n"):
    return newline.join(fmt.format(*p) for p in points) + newline


FILES = {
    "bare": lambda p: _v_lines(p),
    "with faces, normals and uvs": lambda p: ("# exported\nmtllib a.mtl\n" + _v_lines(p) + "vt 0 0\nvt 1 0\n"
                                              "vn 0 0 1\nf 1/1/1 2/2/1 3/1/1\n"),
    "crlf": lambda p: _v_lines(p, newline="\r\n") + "f 1 2 3\r\n",
    "tabs and repr": lambda p: _v_lines(p, fmt="v\t{!r}\t{!r}\t{!r}"),
    "vertex colours": lambda p: _v_lines(p, fmt="v {} {} {} 0.5 0.25 1"),
    "trailing comment": lambda p: _v_lines(p, fmt="v {} {} {} # moved"),
    "no final newline": lambda p: _v_lines(p).rstrip("\n"),
    "objects": lambda p: ("o body\n" + _v_lines(p[:7]) + "f 1 2 3\no eyes\n" + _v_lines(p[7:12]) + "f 8 9 10\n"
                          "o  teeth \n" + _v_lines(p[12:])),
    "vertices before the first object": lambda p: _v_lines(p[:5]) + "o rest\n" + _v_lines(p[5:]),
    "an object in two runs": lambda p: "o a\n" + _v_lines(p[:6]) + "vn 0 1 0\n" + _v_lines(p[6:]),
    "interleaved": lambda p: "".join(f"v {x!r} {y!r} {z!r}\nvn 0 0 1\n" for x, y, z in p),
    "bare carriage returns": lambda p: _v_lines(p, newline="\r"),
    "special values": lambda p: _v_lines(p) + "v nan inf -inf\nv 1e5000 -0 +3\n",
    "digits grouped by underscores": lambda p: _v_lines(p) + "v 1_000 2 3\n",  # float() reads them, numpy not
    "empty object": lambda p: "o nothing\no something\n" + _v_lines(p),
    "non-utf8 name": lambda p: "o caf\xe9\n" + _v_lines(p),
}


@pytest.mark.parametrize("kind", FILES)
def test_both_readers_read_every_kind_of_file_the_same(kind, tmp_path):
    path = tmp_path / "s.obj"
    text = FILES[kind](_points(300, len(kind)))
    path.write_bytes(text.encode("latin-1" if "utf8" in kind else "utf-8"))
    _same(sculpts._obj_objects(path, None), _line_by_line(path))
    _same(sculpts._obj_objects(path, None, 100), _line_by_line(path, 100))  # the limit keeps the first ones


def test_run_reader_takes_the_files_exporters_write_and_leaves_the_rest(tmp_path):
    p = _points(50, 1)
    taken = ["bare", "with faces, normals and uvs", "crlf", "objects", "an object in two runs", "special values"]
    for kind in taken:
        assert sculpts._obj_runs(FILES[kind](p).encode(), None) is not None, kind
    for kind in ["bare carriage returns", "digits grouped by underscores"]:
        assert sculpts._obj_runs(FILES[kind](p).encode(), None) is None, kind
    interleaved = FILES["interleaved"](_points(sculpts.OBJ_MAX_RUNS + 1, 2)).encode()
    assert sculpts._obj_runs(interleaved, None) is None  # one run per vertex: line by line is as fast


@pytest.mark.parametrize("line, number", [("v 1 2", 3), ("v 1 2 x", 3), ("v 0x1p3 1 1", 3), ("v 1,5 2 3", 3)])
def test_a_malformed_v_line_is_named_by_its_number(line, number, tmp_path):
    path = tmp_path / "s.obj"
    path.write_text(f"v 0 0 0\nv 1 1 1\n{line}\nv 2 2 2\n")
    with pytest.raises(PsdError, match=f"line {number} is not 'v X Y Z'"):
        sculpts._obj_objects(path, None)


def test_a_large_sculpt_reads_as_written(tmp_path):
    points = np.array(_points(200_000, 3))
    path = tmp_path / "big.obj"
    np.savetxt(path, points, fmt="v %.9g %.9g %.9g")
    objects, found = sculpts._obj_objects(path, None)
    assert found == len(points) and len(objects) == 1
    np.testing.assert_array_equal(objects[0][1], np.loadtxt(path, usecols=(1, 2, 3)))
    np.testing.assert_allclose(objects[0][1], points, rtol=1e-8)


@pytest.mark.parametrize("moved", [None, 0, 2])
def test_a_sculpt_of_one_repeated_point_is_refused_and_one_moved_vertex_is_not(moved, tmp_path):
    points = np.tile([[0.5, -1.0, 2.0]], (3, 1))
    if moved is not None:
        points[moved, 1] += 1e-6
    path = tmp_path / "s.obj"
    np.savetxt(path, points, fmt="v %.9g %.9g %.9g")
    if moved is None:
        with pytest.raises(PsdError, match="every vertex of the sculpt is at the same point"):
            sculpts.read_sculpt(path, 3)
    else:
        np.testing.assert_array_equal(sculpts.read_sculpt(path, 3), np.loadtxt(path, usecols=(1, 2, 3)))
