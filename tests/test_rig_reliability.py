"""docs/reliability.md rows for rigs: degenerate pose spaces (zero, one, identical, near-duplicate examples, NaN pose),
non-finite numbers in extras.psd and in sculpted shapes, and solver errors that name the file and the field.
Also the weighted solve's progress reports.

Oracles: the rig format's own definitions (the default pose is a zero-displacement example, so zero examples means
PSD equals SSD; an example reproduces its corrective), and the one-line exit-2 CLI contract.
"""

from __future__ import annotations

import numpy as np
import pytest

from rig_factory import chain_mesh, write_chain_rig
from viewer.commands.main import main
from viewer.core import wpsd
from viewer.io.rigs import load_rig
from viewer.errors import PsdError

#: float32 positions of a ~2 m rig: agreement to a few ulps of the coordinates.
POSITION_ATOL = 2e-5
V = len(chain_mesh()[0])


def _cli_error(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_zero_examples_load_with_a_warning_and_psd_equals_ssd(tmp_path):
    path = tmp_path / "zero.glb"
    write_chain_rig(path, examples=[], targets=np.zeros((0, V, 3), np.float32))
    rig = load_rig(path)
    assert any(w.code == "RIG_NO_EXAMPLES" and w.pointer == "/extras/psd/examples" for w in rig.warnings)
    for pose in ({}, {"bend": 90.0, "twist": -30.0, "tension": 0.5}):
        np.testing.assert_allclose(rig.deform(pose, mode="psd"), rig.deform(pose, mode="ssd"), atol=POSITION_ATOL)


def test_one_example_is_reproduced_and_vanishes_at_the_default(tmp_path):
    path = tmp_path / "one.glb"
    write_chain_rig(path, examples=[("bend_60", {"bend": 60.0})])
    rig = load_rig(path)
    np.testing.assert_allclose(rig.deform({"bend": 60.0}), rig.deform({"bend": 60.0}, mode="blend", weights=[1.0]),
                               atol=POSITION_ATOL)
    np.testing.assert_allclose(rig.deform({}), rig.deform({}, mode="ssd"), atol=POSITION_ATOL)


def test_all_examples_identical_are_named_refused_with_file_and_pointer_then_regularised(tmp_path, capsys):
    path = tmp_path / "same.glb"
    write_chain_rig(path, examples=[("a", {"bend": 60.0}), ("b", {"bend": 60.0}), ("c", {"bend": 60.0})])
    with pytest.raises(PsdError) as info:
        load_rig(path).solved
    text = str(info.value)
    assert "'a' and 'b' are 0 apart" in text and "3 such pairs" in text and "smoothing" in text
    assert str(path) in text and "/extras/psd/examples" in text
    err = _cli_error(["info", str(path)], capsys)
    assert str(path) in err and "/extras/psd/examples" in err
    smoothed = load_rig(path).with_solver(smoothing=1e-3)
    assert np.isfinite(smoothed.deform({"bend": 60.0})).all()
    assert any("closer than" in w or "apart" in w for w in smoothed.solved.warnings)


def test_near_duplicates_are_named_with_their_distance(tmp_path, capsys):
    path = tmp_path / "near.glb"
    write_chain_rig(path, examples=[("a", {"bend": 60.0}), ("b", {"bend": 60.0 + 1.2e-10})])
    err = _cli_error(["pose", str(path), "--vertices", str(tmp_path / "v.npy")], capsys)
    assert "'a' and 'b' are 1e-12 apart" in err and "/extras/psd/examples" in err
    assert main(["info", str(path), "--smoothing", "1e-4"]) == 0
    assert "closest examples: a and b, distance 1e-12" in capsys.readouterr().out


def test_solver_setting_errors_name_the_setting(tmp_path, capsys):
    path = tmp_path / "poly.glb"
    write_chain_rig(path, examples=[("bend_60", {"bend": 60.0})])
    err = _cli_error(["info", str(path), "--polynomial", "1"], capsys)
    assert "degree-1 polynomial" in err and "/extras/psd/solver/polynomial" in err and str(path) in err


def test_nan_and_inf_pose_values_are_refused_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "r.glb"
    write_chain_rig(path)
    for value in ("nan", "inf", "-inf"):
        err = _cli_error(["pose", str(path), "--pose", f"bend={value}", "--vertices", str(tmp_path / "v.npy")], capsys)
        assert "bend" in err and "finite" in err
    assert not (tmp_path / "v.npy").exists()


def _patch_glb_json(path, placeholder: str, replacement: str) -> None:
    """Replace a number in the GLB's JSON chunk by text json.dumps will not write (1e999 parses as inf),
    padded with spaces so the chunk keeps its length."""
    data = path.read_bytes()
    assert len(replacement) <= len(placeholder) and data.count(placeholder.encode()) == 1
    path.write_bytes(data.replace(placeholder.encode(), replacement.ljust(len(placeholder)).encode()))


@pytest.mark.parametrize("where, pointer", [
    ("axis_max", "/extras/psd/axes/0/max"),
    ("example_pose", "/extras/psd/examples/0/pose/bend"),
    ("sigma", "/extras/psd/solver/sigma"),
    ("rotation_axis", "/extras/psd/axes/0/rotation_axis/2"),
])
def test_infinite_numbers_in_extras_psd_are_refused_with_the_pointer(tmp_path, capsys, where, pointer):
    path = tmp_path / "inf.glb"
    axes = [dict(a) for a in write_chain_rig(path)["axes"]]
    examples = None
    solver = None
    if where == "axis_max":
        axes[0]["max"] = 123456.75
    elif where == "rotation_axis":
        axes[0]["rotation_axis"] = [0, 0, 123456.75]
    elif where == "example_pose":
        examples = [("e", {"bend": 123456.75})]
    else:
        solver = {"sigma": 123456.75}
    write_chain_rig(path, axes=axes, examples=examples, solver=solver)
    _patch_glb_json(path, "123456.75", "1e999")
    err = _cli_error(["info", str(path)], capsys)
    assert pointer in err and "finite" in err and str(path) in err


def test_integer_too_large_for_float64_in_extras_psd_is_refused_with_the_pointer(tmp_path, capsys):
    # JSON integers have no size limit: 10**400 parses as a Python int that float() cannot hold.
    path = tmp_path / "huge.glb"
    write_chain_rig(path, solver={"smoothing": 10**400})
    err = _cli_error(["info", str(path)], capsys)
    assert "/extras/psd/solver/smoothing" in err and "finite" in err and str(path) in err


def test_a_huge_rotation_axis_is_normalised_not_lost_to_overflow(tmp_path):
    # |[0, 0, 1e300]|^2 overflows float64; the direction is still +z, with the normalisation warning.
    path = tmp_path / "axis.glb"
    axes = [dict(a) for a in write_chain_rig(path)["axes"]]
    axes[0]["rotation_axis"] = [0, 0, 1e300]
    write_chain_rig(path, axes=axes)
    huge = load_rig(path)
    assert huge.pose_space.axes[0].rotation_axis == (0.0, 0.0, 1.0)
    assert any(w.code == "RIG_AXIS_NORMALISED" for w in huge.warnings)
    write_chain_rig(path)
    np.testing.assert_array_equal(huge.deform({"bend": 30.0}), load_rig(path).deform({"bend": 30.0}))


def test_nan_in_a_sculpted_shape_is_refused_naming_the_accessor(tmp_path, capsys):
    path = tmp_path / "nan_target.glb"
    targets = np.zeros((4, V, 3), np.float32)
    targets[2, 5, 1] = np.nan
    # The builder writes POSITION bounds for float VEC3; a NaN bound cannot be JSON, so bounds are not written:
    # the loader must find the NaN in the data itself.
    import viewer.io.gltf_builder as builder

    original = builder.GltfBuilder.add_accessor

    def no_bounds(self, array, **kw):
        kw["bounds"] = False
        return original(self, array, **kw)

    builder.GltfBuilder.add_accessor = no_bounds
    try:
        write_chain_rig(path, targets=targets)
    finally:
        builder.GltfBuilder.add_accessor = original
    err = _cli_error(["info", str(path)], capsys)
    assert "element 5" in err and "finite" in err and "/meshes/0/primitives/0/targets/2/POSITION" in err


def test_weighted_solve_reports_progress(tmp_path, monkeypatch):
    path = tmp_path / "w.glb"
    write_chain_rig(path, solver={"sigma": 0.5, "weighted": True})
    monkeypatch.setattr(wpsd, "GROUP_CHUNK", 2)  # the chain has ~12 distinct weight rows: several batches
    groups = len(np.unique(load_rig(path).axis_weights(), axis=0))
    assert groups > 4
    seen: list[float] = []
    rig = load_rig(path)
    rig.solve(progress=seen.append)
    assert len(seen) >= groups // 2
    assert all(0.0 <= f <= 1.0 for f in seen) and seen == sorted(seen) and seen[-1] == 1.0
    assert seen[0] < 1.0  # reported along the way, not only at the end
    # The batched solve equals the one-batch solve.
    monkeypatch.setattr(wpsd, "GROUP_CHUNK", 4096)
    np.testing.assert_allclose(rig.solved.weighted_coefficients, load_rig(path).solved.weighted_coefficients, atol=1e-6)


def test_solve_weighted_progress_directly():
    rng = np.random.default_rng(3)
    centers = rng.uniform(-1, 1, size=(5, 2))
    disp = rng.normal(size=(5, 40, 3))
    weights = rng.integers(0, 4, size=(40, 2)) / 3.0  # 16 distinct rows at most
    seen: list[float] = []
    wpsd.solve_weighted(centers, disp, weights, sigma=0.7, progress=seen.append)
    assert seen and seen[-1] == 1.0 and seen == sorted(seen)


def test_minimal_version_1_pose_space_loads_with_defaults_and_newer_versions_warn(tmp_path):
    path = tmp_path / "min.glb"
    # The smallest useful extras.psd: no version, mesh_node, default, rotation_axis or solver (all defaulted).
    minimal = {"axes": [{"name": "bend", "min": 0, "max": 120, "joint": 2}],
               "examples": [{"name": "bend_60", "target": 0, "pose": {"bend": 60}}]}
    write_chain_rig(path, examples=[("bend_60", {"bend": 60.0})], replace_psd=minimal)
    rig = load_rig(path)
    assert rig.mesh_node == 0 and rig.solver.kernel == "gaussian" and rig.solver.sigma == 0.35
    assert rig.pose_space.axes[0].rotation_axis == (0.0, 0.0, 1.0) and rig.pose_space.axes[0].default == 0.0
    assert not [w for w in rig.warnings if w.code.startswith("RIG_")]
    np.testing.assert_allclose(rig.deform({"bend": 60.0}), rig.deform({"bend": 60.0}, mode="blend", weights=[1.0]),
                               atol=POSITION_ATOL)
    write_chain_rig(path, examples=[("bend_60", {"bend": 60.0})],
                    replace_psd={**minimal, "version": 3, "future_block": {}})
    codes = {w.code for w in load_rig(path).warnings}
    assert {"RIG_NEWER_VERSION", "RIG_UNKNOWN_FIELD"} <= codes
