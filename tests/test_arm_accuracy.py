"""The bundled arm: SSD vs PSD vs weighted PSD against the independent sculptor (tools/sculptor.py).

The sculptor is the oracle: pure geometry on the rest shape, sharing no code with skinning. Its own analytic
properties are checked first (volume, radii, the forearm following the elbow joint), then the rig through the
runtime (``viewer.core.rig``): every example reproduces the sculptor to float32 precision, and at held-out poses
PSD cuts the mean error several-fold. The table is printed (``pytest -s``); ``python tools/make_arm.py --report``
writes the same table to docs/accuracy.md, which is checked against a fresh measurement here.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tool_modules import load_tool
from viewer.io.rigs import load_rig
from viewer.io.gltf import load_scene
from viewer.paths import bundled_rig

ROOT = Path(__file__).resolve().parent.parent


make_arm = load_tool("make_arm")
sculptor = make_arm.sculptor

ARM = bundled_rig("arm")

# PSD must cut the mean held-out vertex error at least this many times vs SSD (measured: 5.8x PSD, 6.0x wPSD).
MIN_IMPROVEMENT = 3.0
# PSD's and weighted PSD's max vertex errors must be below SSD's max times this at every held-out pose
# (measured ratio <= 0.54 for PSD, <= 0.52 for weighted PSD).
MAX_ERROR_RATIO = 1.0
# PSD must cut the mean |volume change| vs SSD at least this many times (measured: 12.1 % -> 1.1 %).
MIN_VOLUME_IMPROVEMENT = 4.0
# At an example pose PSD reproduces the sculptor up to float32 rounding: positions ~0.6 m carry ~6e-8 m per ulp, and
# rest + delta, the blended matrix and its product each round; 2 µm is ~30 ulp, far below any modelling error (mm).
EXAMPLE_TOLERANCE_M = 2e-6
# Flat-faced 64-gon tube: the continuum sculptor keeps volume exactly, the mesh loses a little where the bend's
# cross-sections fan out between rings (measured 0.10 % at 150°). SSD loses 3-20 %.
SCULPTOR_VOLUME_TOLERANCE_PCT = 0.5
# The sculpted elbow must keep the inner sides of upper arm and forearm apart (measured 2.7 mm at 150°).
MIN_INNER_GAP_M = 1e-3
# Float64 geometry compared with an analytic rigid motion.
ANALYTIC_TOLERANCE_M = 1e-12
# docs/accuracy.md prints two decimals.
REPORT_TOLERANCE = 0.011


@pytest.fixture(scope="module")
def rig():
    return load_rig(ARM)


@pytest.fixture(scope="module")
def rest(rig):
    return rig.geometry.positions.astype(np.float64)


@pytest.fixture(scope="module")
def rows():
    return make_arm.accuracy_rows(ARM)


# ------------------------------------------------------------------------------------------ the oracle itself
def test_sculptor_rest_pose_is_identity(rest):
    assert np.array_equal(sculptor.sculpt(rest, 0.0, 0.0), rest)


@pytest.mark.parametrize("elbow", [30.0, 90.0, 150.0])
def test_sculptor_forearm_follows_the_elbow_joint(rest, elbow):
    """Beyond the bend zone the forearm is the elbow joint's rotation about (0.3, 0, 0), analytically."""
    h = sculptor.bend_half_length(np.radians(elbow))
    beyond = rest[:, 0] >= sculptor.ELBOW_X + h
    c, s = np.cos(np.radians(elbow)), np.sin(np.radians(elbow))
    d = rest[beyond] - [sculptor.ELBOW_X, 0.0, 0.0]
    expected = np.stack([sculptor.ELBOW_X + c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    np.testing.assert_allclose(sculptor.sculpt(rest, elbow, 0.0)[beyond], expected, atol=ANALYTIC_TOLERANCE_M)
    upper = rest[:, 0] <= sculptor.ELBOW_X - h
    np.testing.assert_array_equal(sculptor.sculpt(rest, elbow, 0.0)[upper], rest[upper])


@pytest.mark.parametrize("twist", [-90.0, 45.0, 90.0])
def test_sculptor_twist_keeps_every_radius(rest, twist):
    """No candy wrap: a twist rotates cross-sections, so each vertex keeps its distance to the axis and its x."""
    out = sculptor.sculpt(rest, 0.0, twist)
    np.testing.assert_allclose(np.hypot(out[:, 1], out[:, 2]), np.hypot(rest[:, 1], rest[:, 2]), atol=1e-12)
    np.testing.assert_array_equal(out[:, 0], rest[:, 0])
    end = rest[:, 0] == rest[:, 0].max()  # the wrist cap turns by the whole twist
    angle = np.arctan2(out[end, 2], out[end, 1]) - np.arctan2(rest[end, 2], rest[end, 1])
    r = np.hypot(rest[end, 1], rest[end, 2]) > 0
    np.testing.assert_allclose(np.cos(angle[r]), np.cos(np.radians(twist)), atol=1e-9)


@pytest.mark.parametrize("elbow, twist", [(75.0, 0.0), (150.0, 0.0), (0.0, 90.0), (120.0, -60.0)])
def test_sculptor_preserves_volume(rig, rest, elbow, twist):
    tris = rig.geometry.indices.astype(np.int64)
    v0 = make_arm.signed_volume(rest, tris)
    v = make_arm.signed_volume(sculptor.sculpt(rest, elbow, twist), tris)
    assert abs(100.0 * (v0 - v) / v0) < SCULPTOR_VOLUME_TOLERANCE_PCT


@pytest.mark.parametrize("elbow", [50.0, 100.0, 150.0])
def test_sculptor_bend_has_no_pinch_and_no_contact(rig, rest, elbow):
    """The inner side compresses without folding and the two halves stay apart.

    Every side triangle keeps a positive area ratio (>= 1/3: no collapsed ring, no cone point), and every vertex of
    the upper arm stays on its side of the plane bisecting the elbow (through the joint, containing z), the
    forearm's on the other: by the mirror symmetry of the bend the two halves cannot touch.
    """
    tris = rig.geometry.indices.astype(np.int64)
    out = sculptor.sculpt(rest, elbow, 0.0)

    def areas(p):
        q = p[tris]
        return np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1)

    a0 = areas(rest)
    side = a0 > 0
    assert (areas(out)[side] / a0[side]).min() > 1.0 / 3.0
    b = np.radians(90.0 + elbow / 2.0) + np.pi / 2.0  # normal of the bisector, toward the upper arm
    d = (out[:, :2] - [sculptor.ELBOW_X, 0.0]) @ [np.cos(b), np.sin(b)]
    upper, fore = rest[:, 0] < sculptor.ELBOW_X - 0.005, rest[:, 0] > sculptor.ELBOW_X + 0.005
    assert d[upper].min() > 0.0 and d[fore].max() < 0.0
    inner = np.abs(rest[:, 0] - sculptor.ELBOW_X) > 0.05  # away from the joint's own section
    assert np.abs(d[inner]).min() > MIN_INNER_GAP_M / 2.0


# ------------------------------------------------------------------------------------------ the file
def test_arm_file_structure():
    scene = load_scene(ARM)
    ps = scene.extras["psd"]
    names = [n.name for n in scene.nodes]
    assert names[:3] == ["shoulder", "elbow", "wrist"]
    assert scene.nodes[0].children == [1] and scene.nodes[1].children == [2] and scene.nodes[0].parent == -1
    np.testing.assert_allclose(scene.nodes[1].translation, [0.3, 0, 0])
    np.testing.assert_allclose(scene.nodes[2].translation, [0.3, 0, 0])
    mesh_node = scene.nodes[ps["mesh_node"]]
    assert mesh_node.skin is not None and mesh_node.mesh is not None
    prim = scene.meshes[mesh_node.mesh].primitives[0]
    assert prim.joints.dtype == np.uint16 and prim.joints.shape[1] == 4
    assert np.all((prim.weights > 0).sum(axis=1) <= 4)
    np.testing.assert_allclose(prim.weights.sum(axis=1), 1.0, atol=1e-6)
    assert not scene.warnings
    assert 2000 <= len(prim.positions) <= 10000
    assert [a["name"] for a in ps["axes"]] == ["elbow", "twist"]
    assert len(ps["examples"]) == len(prim.targets) == 4  # the foundation issue: several-fold with 3-4 examples
    assert all(t.normal is not None for t in prim.targets)


def test_committed_arm_is_what_the_generator_writes(tmp_path):
    out = tmp_path / "arm.glb"
    make_arm.build(out, verbose=False)
    a, b = load_scene(ARM), load_scene(out)
    assert a.extras == b.extras
    pa, pb = a.meshes[0].primitives[0], b.meshes[0].primitives[0]
    np.testing.assert_array_equal(pa.positions, pb.positions)
    np.testing.assert_array_equal(pa.joints, pb.joints)
    for ta, tb in zip(pa.targets, pb.targets):
        np.testing.assert_allclose(ta.position, tb.position, atol=1e-7)


# ------------------------------------------------------------------------------------------ the rig vs the oracle
def test_rest_pose_is_rest(rig, rest):
    for mode in ("ssd", "psd"):
        np.testing.assert_allclose(rig.deform({}, mode=mode), rest, atol=EXAMPLE_TOLERANCE_M)


@pytest.mark.parametrize("name, elbow, twist", make_arm.EXAMPLES)
def test_examples_reproduce_the_sculptor(rig, rest, name, elbow, twist):
    expected = sculptor.sculpt(rest, elbow, twist)
    assert rig.example_pose(name) == {"elbow": elbow, "twist": twist}
    got = rig.deform({"elbow": elbow, "twist": twist}, mode="psd")
    assert np.abs(got - expected).max() < EXAMPLE_TOLERANCE_M
    ssd = rig.deform({"elbow": elbow, "twist": twist}, mode="ssd")
    assert np.abs(ssd - expected).max() > 1e-3  # the corrective is doing real work (SSD is off by mm)


def test_held_out_poses_are_not_examples():
    examples = {(e, t) for _n, e, t in make_arm.EXAMPLES}
    assert not examples & set(make_arm.HELD_OUT_POSES)
    assert not examples & set(make_arm.VALIDATION_POSES)
    assert not set(make_arm.HELD_OUT_POSES) & set(make_arm.VALIDATION_POSES)
    assert any(e and t for e, t in make_arm.HELD_OUT_POSES)  # combined poses are included


def test_psd_cuts_held_out_error(rows):
    print("\n" + make_arm.format_table(rows))
    ssd = np.mean([r["ssd_mean"] for r in rows])
    psd = np.mean([r["psd_mean"] for r in rows])
    wpsd = np.mean([r["wpsd_mean"] for r in rows])
    print(f"mean held-out error: SSD {ssd:.2f} mm, PSD {psd:.2f} mm ({ssd / psd:.1f}x), "
          f"weighted PSD {wpsd:.2f} mm ({ssd / wpsd:.1f}x)")
    assert ssd / psd >= MIN_IMPROVEMENT
    assert ssd / wpsd >= MIN_IMPROVEMENT
    for r in rows:  # and at every single held-out pose, PSD is better than SSD, in the mean and in the max
        assert r["psd_mean"] < r["ssd_mean"] and r["wpsd_mean"] < r["ssd_mean"], r["pose"]
        assert r["psd_max"] < MAX_ERROR_RATIO * r["ssd_max"], r["pose"]
        assert r["wpsd_max"] < MAX_ERROR_RATIO * r["ssd_max"], r["pose"]


def test_psd_keeps_volume_better_than_ssd(rows):
    ssd = np.mean([abs(r["ssd_volume"]) for r in rows])
    psd = np.mean([abs(r["psd_volume"]) for r in rows])
    assert ssd > 5.0  # SSD's familiar collapse, in percent
    assert psd < ssd / MIN_VOLUME_IMPROVEMENT


def test_accuracy_doc_matches_a_fresh_measurement(rows):
    """docs/accuracy.md is regenerated with the rig (``python tools/make_arm.py --report``)."""
    text = (ROOT / "docs" / "accuracy.md").read_text(encoding="utf-8")
    assert "python tools/make_arm.py --report" in text
    for r in rows:
        e, t = r["pose"]
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {e:g} | {t:g} |"))
        numbers = [float(x) for x in re.findall(r"-?\d+\.\d+", line)]
        expected = [r[k] for k in ("ssd_mean", "ssd_max", "psd_mean", "psd_max", "wpsd_mean", "wpsd_max",
                                   "ssd_volume", "psd_volume", "wpsd_volume", "sculptor_volume")]
        np.testing.assert_allclose(numbers, expected, atol=REPORT_TOLERANCE)
