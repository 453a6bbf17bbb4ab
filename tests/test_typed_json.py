"""The typed-JSON reader (``viewer.io.typed_json``): each read refuses each wrong kind of value with the file, the
JSON pointer (RFC 6901, under the reader's prefix) and a message saying what was expected and what arrived; the
values it accepts come back as Python numbers, strings and arrays; a reader words all its checks through one
method per kind of fault."""

from __future__ import annotations

import math

import numpy as np
import pytest

from viewer.errors import PsdError
from viewer.io.gltf_accessors import Json
from viewer.io.typed_json import TypedJson

FILE = "rigs/arm.glb"
DOC = {"nodes": [{}, {}, {}], "meshes": []}
WHERE = ("axes", 0, "min")
POINTER = "/extras/psd/axes/0/min"  # the prefix, then the parts

# What arrives, as the messages name it.
ARRIVALS = {None: "null", True: "a boolean", 3: "an integer", 2.5: "a number", "x": "a string", (): "an array",
            "{}": "an object"}


def value(key):
    return [] if key == () else {} if key == "{}" else key


def reader(**kw) -> TypedJson:
    return TypedJson(DOC, FILE, prefix=("extras", "psd"), **kw)


READS = [  # (read, expectation, the arrivals it refuses)
    ("as_object", "an object", [None, True, 3, 2.5, "x", ()]),
    ("as_array", "an array", [None, True, 3, 2.5, "x", "{}"]),
    ("as_integer", "an integer", [None, True, 2.5, "x", (), "{}"]),
    ("as_number", "a number", [None, True, "x", (), "{}"]),
    ("as_bool", "true or false", [None, 3, 2.5, "x", (), "{}"]),
    ("as_string", "a string", [None, True, 3, 2.5, (), "{}"]),
    ("as_numbers", "an array of numbers", [None, True, 3, 2.5, "x", "{}"]),
]


@pytest.mark.parametrize("read, what, arrival", [(r, w, a) for r, w, refused in READS for a in refused],
                         ids=lambda x: repr(x))
def test_each_read_refuses_each_wrong_kind_naming_file_pointer_and_expectation(read, what, arrival):
    with pytest.raises(PsdError) as info:
        getattr(reader(), read)(value(arrival), *WHERE)
    e = info.value
    assert (e.file, e.pointer, e.message) == (FILE, POINTER, f"expected {what}, got {ARRIVALS[arrival]}")


def test_an_index_refuses_a_non_integer_and_an_element_the_array_lacks():
    r = reader()
    assert r.as_index(2, "nodes", "mesh_node") == 2
    for bad, message in ((3, "node 3 does not exist (valid: 0..2)"), (-1, "node -1 does not exist (valid: 0..2)"),
                         ("0", "expected an integer, got a string"), (1.5, "expected an integer, got a number")):
        with pytest.raises(PsdError) as info:
            r.as_index(bad, "nodes", "mesh_node")
        assert (info.value.message, info.value.pointer) == (message, "/extras/psd/mesh_node")
    with pytest.raises(PsdError, match=r"mesh 0 does not exist \(valid: none: the file has no meshes\)"):
        r.as_index(0, "meshes", "mesh")


def test_numbers_name_the_element_that_is_wrong_and_the_length_expected():
    r = reader()
    assert r.as_numbers([1, 2.5, -3], *WHERE, length=3).tolist() == [1.0, 2.5, -3.0]
    cases = [([1, "a", 3], {}, "/extras/psd/axes/0/min/1", "expected a number, got a string"),
             ([1, math.inf], {}, "/extras/psd/axes/0/min/1", "expected a finite number, got inf"),
             ([1, 2], {"length": 3}, POINTER, "expected 3 numbers, got an array"),
             ("abc", {"length": 3}, POINTER, "expected 3 numbers, got a string")]
    for bad, kw, pointer, message in cases:
        with pytest.raises(PsdError) as info:
            r.as_numbers(bad, *WHERE, **kw)
        assert (info.value.pointer, info.value.message) == (pointer, message)


def test_integers_and_numbers_are_what_json_means_by_them():
    r = reader()
    assert r.as_integer(2.0, *WHERE) == 2 and type(r.as_integer(2.0, *WHERE)) is int  # 2.0 is the integer 2 ...
    with pytest.raises(PsdError, match="expected an integer, got a number"):  # ... unless the format tells them apart
        r.as_integer(2.0, *WHERE, integral_floats=False)
    assert type(r.as_number(3, *WHERE)) is float
    for bad, got in ((10**400, "an integer too large for float64"), (math.inf, "inf"), (math.nan, "nan")):
        with pytest.raises(PsdError) as info:
            r.as_number(bad, *WHERE)
        assert info.value.message == f"expected a finite number, got {got}"


def test_ranges_and_choices_say_the_rule_and_what_arrived():
    r = reader()
    assert r.as_integer(4, *WHERE, minimum=4, maximum=252) == 4
    cases = [(lambda: r.as_integer(-1, *WHERE, minimum=0), "expected >= 0, got -1"),
             (lambda: r.as_integer(300, *WHERE, maximum=252), "expected <= 252, got 300"),
             (lambda: r.as_number(-0.5, *WHERE, minimum=0.0), "expected >= 0, got -0.5"),
             (lambda: r.as_string("CUBIC", *WHERE, choices=("LINEAR", "STEP")),
              "expected one of LINEAR, STEP, got 'CUBIC'"),
             (lambda: r.as_string("", *WHERE, nonempty=True), "expected a non-empty string, got a string")]
    for read, message in cases:
        with pytest.raises(PsdError) as info:
            read()
        assert (info.value.message, info.value.pointer) == (message, POINTER)


def test_unknown_keys_are_warnings_with_a_code_or_else_errors():
    class Lenient(TypedJson):
        UNKNOWN_FIELD_WARNING = "RIG_UNKNOWN_FIELD"

    lenient = Lenient(None, FILE, prefix=("extras", "psd"))
    lenient.unknown({"name": "a", "colour": 1, "size": 2}, {"name"}, "axes", 0)
    assert [(w.code, w.message, w.pointer) for w in lenient.warnings] == [
        ("RIG_UNKNOWN_FIELD", "unknown field 'colour' ignored", "/extras/psd/axes/0/colour"),
        ("RIG_UNKNOWN_FIELD", "unknown field 'size' ignored", "/extras/psd/axes/0/size")]
    with pytest.raises(PsdError) as info:
        reader().unknown({"name": "a", "colour": 1}, ("size", "name"), "case", 2)
    assert (info.value.message, info.value.pointer) == ("unknown field 'colour', expected one of size, name",
                                                        "/extras/psd/case/2/colour")


def test_pointers_escape_slash_and_tilde_as_rfc_6901_says():
    r = TypedJson({}, FILE)
    assert r.fail("m", "a/b", "c~d", 0).pointer == "/a~1b/c~0d/0"
    assert r.fail("m").pointer == "/"


def test_a_reader_words_every_check_through_its_wording_methods():
    """The design the manifest reader can take: override the wording once; every read follows."""

    class Manifest(TypedJson):
        def expected(self, what, value, *parts, got=None):
            return self.fail(f"{parts[-1]} = {value!r}: expected {what}", *parts)

        def refused(self, value, rule, *parts, what):
            return self.fail(f"{parts[-1]} = {value!r}: expected {what} {rule}", *parts)

    m = Manifest(None, "psd.toml")
    cases = [(lambda: m.as_number("1", "case", 0, "time"), "time = '1': expected a number"),
             (lambda: m.as_number(-1, "case", 0, "time", minimum=0.0), "time = -1: expected a number >= 0"),
             (lambda: m.as_integer(1.0, "case", 0, "jobs", integral_floats=False), "jobs = 1.0: expected an integer"),
             (lambda: m.as_bool("yes", "defaults", "vertices"), "vertices = 'yes': expected true or false"),
             (lambda: m.as_object([], "defaults", what="a table"), "defaults = []: expected a table")]
    for read, message in cases:
        with pytest.raises(PsdError) as info:
            read()
        assert info.value.message == message and info.value.file == "psd.toml"


def test_the_gltf_reader_words_its_errors_after_the_key():
    js = Json({"nodes": [{}, {}]}, "scene.gltf")
    cases = [(lambda: js.int({"count": 1.5}, "count", "accessors", 3), "'count' must be an integer, got 1.5",
              "/accessors/3/count"),
             (lambda: js.int({"count": -1}, "count", "accessors", 3), "'count' is -1, expected >= 0",
              "/accessors/3/count"),
             (lambda: js.int({}, "count", "accessors", 3, required=True), "'count' is required", "/accessors/3"),
             (lambda: js.index({"mesh": 2}, "mesh", "meshes", "nodes", 0),
              "'mesh' refers to mesh 2, which does not exist (valid: none: the file has no meshes)", "/nodes/0/mesh"),
             (lambda: js.str({"path": "scale2"}, "path", "target", choices=("scale", "weights")),
              "'path' is 'scale2', expected one of scale, weights", "/target/path"),
             (lambda: js.obj({"asset": []}, "asset"), "'asset' must be an object, got list", "/asset"),
             (lambda: js.numbers({"weights": [1, True]}, "weights", "meshes", 0),
              "'weights' must be an array of numbers", "/meshes/0/weights")]
    for read, message, pointer in cases:
        with pytest.raises(PsdError) as info:
            read()
        assert (info.value.message, info.value.pointer, info.value.file) == (message, pointer, "scene.gltf")
    assert js.numbers({"t": [1, 2, 3]}, "t", length=3).dtype == np.float64
