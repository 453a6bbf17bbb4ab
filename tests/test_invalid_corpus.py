"""The glTF-Validator sample corpus (tests/data/invalid, Apache-2.0) by fault class.

The validator's own report (``<file>.report.json``) is the oracle of *what* is wrong; the table below is our
decision of what that means for a geometry reader: faults that change or endanger geometry (unresolved references,
out-of-bounds data, broken containers, cycles, skin data, bad URIs) raise PsdError naming the file and a pointer;
faults that do not (unused accessors, informative ``skin.skeleton``, matrix + TRS) load, often with a warning.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from viewer.errors import InternalError, PsdError
from viewer.io.gltf import load_scene

CORPUS = Path(__file__).parent / "data" / "invalid"

ERR, LOAD = "error", "load"
# file: (expectation, pattern the message must match (error) or a warning code it must give (load), why)
TABLE: dict[str, tuple[str, str | None, str]] = {
    # broken container
    "glb/bom.glb": (ERR, "byte order mark", "glTF JSON must not start with a BOM"),
    "glb/empty_file.glb": (ERR, "header needs 12 bytes", "no header"),
    "glb/empty_json_chunk.glb": (ERR, "JSON chunk is empty", ""),
    "glb/invalid_json_chunk.glb": (ERR, "invalid JSON", ""),
    "glb/invalid_magic.glb": (ERR, "magic", ""),
    "glb/invalid_version.glb": (ERR, "version is 0", ""),
    "glb/json_and_two_buffers.glb": (ERR, "second BIN chunk", ""),
    "glb/no_header.glb": (ERR, "header needs 12 bytes", ""),
    "glb/only_bin_chunk.glb": (ERR, "first GLB chunk", ""),
    "glb/truncated_chunk_data.glb": (ERR, "declares 48 bytes, the file has 47", "truncated"),
    "glb/unknown_chunk.glb": (ERR, "first GLB chunk", "an unknown chunk before JSON; later unknown chunks load"),
    "glb/valid.glb": (LOAD, None, ""),
    "glb/valid_buffer.glb": (LOAD, None, ""),
    "json/empty_file.gltf": (ERR, "invalid JSON", ""),
    "json/invalid_object.gltf": (ERR, "expected an object", ""),
    "json/invalid_syntax.gltf": (ERR, "invalid JSON", ""),
    "json/integer_written_as_float.gltf": (LOAD, "NORMALS_RENORMALISED", "1.0 accepted as an integer"),
    "root/empty_object.gltf": (ERR, "'asset' is required", "not a glTF document"),
    "root/undefined_used_extensions.gltf": (LOAD, "EXTENSION_REQUIRED_IGNORED", "we only need geometry"),
    "asset/1_0_version.gltf": (ERR, "expected 2.x", "glTF 1.0 is another format"),
    "asset/invalid_version.gltf": (ERR, "MAJOR.MINOR", ""),
    "asset/valid.gltf": (LOAD, None, ""),
    # buffers and URIs
    "buffer/invalid_uri_data.glb": (ERR, "malformed data: URI", ""),
    "buffer/invalid_uri_data.gltf": (ERR, "malformed data: URI", ""),
    "buffer/invalid_uri_data_bytelength.gltf": (ERR, "declares byteLength 2 but its data: URI holds 1", ""),
    "buffer/invalid_uri_scheme.gltf": (ERR, "refused", ""),
    "buffer/no_bin_chunk.glb": (ERR, "has none", "buffer 0 needs the BIN chunk"),
    "buffer/not_found.gltf": (ERR, "'not_found.bin' not found", "missing on purpose"),
    "buffer/valid.gltf": (LOAD, None, ""),
    # out-of-bounds data, bad stride or alignment
    "buffer_view/invalid_length.gltf": (ERR, "spans bytes 0..5 of buffer 0, which has 4", ""),
    "buffer_view/invalid_stride_multiple.gltf": (ERR, "multiple of 4", ""),
    "buffer_view/invalid_stride_wrong_target.gltf": (ERR, "tightly packed", "index views have no stride"),
    "buffer_view/valid.gltf": (LOAD, None, ""),
    "accessor/alignment.gltf": (ERR, "not a multiple of its component size", ""),
    "accessor/float_normalized.gltf": (ERR, "normalized", ""),
    "accessor/invalid_sparse_count_and_stride.gltf": (ERR, "sparse count 2 exceeds", ""),
    "accessor/unresolved_bufferviews.gltf": (ERR, "does not exist", "unresolved index"),
    "accessor/valid.gltf": (LOAD, None, ""),
    "accessor_data/get_elements.gltf": (LOAD, None, ""),
    "accessor_data/get_elements_sparse.gltf": (LOAD, None, ""),
    # NaN/Inf and min/max mismatches in accessors nothing uses: data is decoded only when geometry needs it
    # (test_gltf_loader.py::test_nan_position_rejected_with_accessor_and_element covers a used one)
    "accessor_data/invalid_elements_float.gltf": (LOAD, None, "accessor unused by any mesh, skin or animation"),
    "accessor_data/out_of_range_elements_float.gltf": (LOAD, None, "min/max are not trusted, so not checked"),
    # meshes
    "mesh/accessor_unequal_count.gltf": (ERR, "COLOR_0 has 4 elements but POSITION has 3", ""),
    "mesh/morph_attribute_invalid_count.gltf": (ERR, "has 4 elements but POSITION has 3", ""),
    "mesh/morph_attribute_no_base.gltf": (LOAD, "TARGET_ATTRIBUTE_IGNORED", "a NORMAL delta without base NORMAL"),
    "mesh/morph_position_accessor_no_bounds.gltf": (LOAD, None, "min/max are not used"),
    "mesh/morph_weights_wrong_count.gltf": (ERR, "2 default weights but 1 morph targets", ""),
    "mesh/primitive_no_position.gltf": (ERR, "no POSITION", "POSITION is required here"),
    "mesh/unresolved_positions.gltf": (ERR, "does not exist", ""),
    "mesh/valid.gltf": (LOAD, None, ""),
    "mesh_data/index_buffer_oob.gltf": (ERR, "expected < vertex count 4", ""),
    "mesh_data/index_buffer_primitive_restart.gltf": (ERR, "primitive-restart", ""),
    "mesh_data/joints_no_weights.gltf": (ERR, "spans bytes 0..32 of buffer 0, which has 16", ""),
    "mesh_data/normals_tangents_non_unit_invalid_sign.gltf": (LOAD, "NORMALS_RENORMALISED", "fixable"),
    # graph
    "node/node_loop.gltf": (ERR, r"cycle: \d -> \d -> \d -> \d", "the error lists the loop"),
    "node/matrix_trs.gltf": (LOAD, "NODE_MATRIX_AND_TRS", "the matrix wins"),
    "node/node_skin_without_skinned_mesh.gltf": (LOAD, "NODE_SKIN_IGNORED", ""),
    "node/node_skinned_mesh_without_skin.gltf": (LOAD, "SKINNED_MESH_WITHOUT_SKIN", "drawn unskinned"),
    "node/node_weights_invalid.gltf": (ERR, "2 morph weights but mesh 0 has 1", ""),
    "node/rotation_non_unit.gltf": (LOAD, "ROTATION_NORMALISED", ""),
    "node/skin_with_no_mesh.gltf": (LOAD, "NODE_SKIN_IGNORED", ""),
    "node/valid.gltf": (LOAD, None, ""),
    "scene/non_root_node.gltf": (ERR, "lists node 1 as a root, but it is a child of node 0", "drawn twice"),
    # skins
    "skin/buffer_view_bytestride.gltf": (ERR, "no data", "the IBM buffer has no uri"),
    "skin/empty_joints_array.gltf": (ERR, "no joints", ""),
    "skin/ibm_invalid_count.gltf": (ERR, "1 joints but 2 inverse bind matrices", ""),
    "skin/ignored_animated_transform.gltf": (LOAD, "CHANNEL_IGNORED", "sampler input has no data"),
    "skin/ignored_local_transform.gltf": (LOAD, "WEIGHTS_ZERO", "weights accessor has no data: all zeros"),
    "skin/ignored_parent_transform.gltf": (LOAD, "WEIGHTS_ZERO", ""),
    "skin/no_joints_in_scene.gltf": (LOAD, "WEIGHTS_ZERO", "joints outside the scene still have transforms"),
    "skin/skeleton_invalid.gltf": (LOAD, "SKIN_SKELETON_NOT_ANCESTOR", "skin.skeleton is informative"),
    "skin/unresolved_ibm.gltf": (ERR, "does not exist", ""),
    "skin/valid.gltf": (LOAD, "IBM_NO_DATA", "IBM accessor without data: identity, not zeros"),
    "skin_data/invalid_ibm.gltf": (ERR, r"last row \[1.0, 2.0, 3.0, 4.0\]", ""),
    # animations
    "animation/channel_node_no_morphs.gltf": (ERR, "no morph targets", ""),
    "animation/sampler_input_format_invalid.gltf": (ERR, "expected SCALAR floats", ""),
    "animation/unresolved_channel_target.gltf": (ERR, "does not exist", ""),
    "animation/valid.gltf": (LOAD, "CHANNEL_IGNORED", "sampler input has no data"),
    "animation_data/invalid_input_values.gltf": (ERR, "expected >= 0", "negative and non-increasing times"),
}

CORPUS_FILES = sorted(p.relative_to(CORPUS).as_posix() for p in CORPUS.rglob("*")
                      if p.suffix in (".gltf", ".glb"))


def severity0(name: str) -> list[str]:
    report = json.loads((CORPUS / f"{name}.report.json").read_text())
    return [m["code"] for m in report["issues"]["messages"] if m["severity"] == 0]


def test_table_covers_the_corpus():
    assert sorted(TABLE) == CORPUS_FILES


def test_valid_files_have_clean_reports_and_load():
    valid = [f for f in CORPUS_FILES if Path(f).stem.startswith("valid")]
    assert len(valid) >= 8
    for f in valid:
        assert severity0(f) == [], f
        assert TABLE[f][0] == LOAD, f


@pytest.mark.parametrize("name", CORPUS_FILES)
def test_corpus_file(name):
    expectation, pattern, _why = TABLE[name]
    path = CORPUS / name
    if expectation == ERR:
        assert severity0(name) or name == "mesh/primitive_no_position.gltf", "we are stricter than the validator"
        with pytest.raises(PsdError) as info:
            load_scene(path)
        text = str(info.value)
        assert re.search(pattern, text), text
        assert path.name in text, "the message names the file"
        assert info.value.pointer and (info.value.pointer.startswith("/") or info.value.pointer.startswith("byte")), \
            "the message names a JSON pointer or byte offset"
    else:
        scene = load_scene(path)
        if pattern is not None:
            assert pattern in [w.code for w in scene.warnings], scene.warnings


def test_only_psd_error_escapes():
    """The invariant: no corpus file raises anything but a PsdError of its own (never the loader's catch-all for
    our bugs, InternalError), and each refusal names the file; every file is either loaded or refused."""
    loaded = refused = 0
    for name in CORPUS_FILES:
        try:
            load_scene(CORPUS / name)
            loaded += 1
        except InternalError as e:
            pytest.fail(f"{name} reached the loader's catch-all: {e}")
        except PsdError as e:
            assert f"file {CORPUS / name}" in str(e), (name, str(e))
            refused += 1
    assert loaded + refused == len(CORPUS_FILES) and loaded and refused
