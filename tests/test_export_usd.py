"""``psd export RIG -o OUT.usda|OUT.usdc|OUT.usdz``: UsdSkel, checked with Pixar's usd-core itself.

``UsdSkel.BakeSkinning`` (usd-core's own skinning: blend shapes in the rest frame, then linear blend skinning of the
joints it reads from the SkelAnimation) of the exported stage must equal ``psd pose --animation CLIP --time T`` (or
``--pose ...`` at the generated sweep's axis values) to 1e-5 of the bounding-box diagonal at 20 of the clip's keys
on the arm, the face, the robot (14 meshes on two skins) and RiggedFigure with an authored knee, and to the
export's tolerance (plus that) at 20 frames
between keys, where UsdSkel interpolates; usd-core's validators (``UsdValidation``, what ``usdchecker`` runs;
``UsdUtils.ComplianceChecker`` too where the installed usd-core still has it) must report no error.
"""

from __future__ import annotations

import sys
import zipfile

import numpy as np
import pytest
from three.harness import (
    BEND_CLIP,
    add_bend_clip,
    add_helper,
    authored_figure,
    diagonal,
    largest_distance,
    psd,
    psd_pose,
)

from viewer import paths
from viewer.commands.main import main
from viewer.core.bake import SWEEP_NAME, sweep
from viewer.io.gltf_document import GltfDocument
from viewer.io.rigs import load_rig

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'psd-viewer[usd]')")
from pxr import Gf, Usd, UsdGeom, UsdShade, UsdSkel, UsdUtils

#: The issue's bound for BakeSkinning against psd pose, where nothing is interpolated (at the keys).
BOUND = 1e-5
#: The export's tolerance (the default): between keys UsdSkel's interpolation may add up to this.
TOLERANCE = 1e-4
TIMES = 20
FPS = 24.0


class Exports:
    """Each rig exported once, when a test first asks: ``exports[key]`` is (source, exported stage)."""

    def __init__(self, folder):
        self.folder, self.done = folder, {}

    def __getitem__(self, key: str):
        if key not in self.done:
            if key == "figure":
                source = add_bend_clip(authored_figure(self.folder / "figure"), self.folder / "figure_bend.glb")
            elif key == "helper":
                source = add_helper(self["figure"][0], self.folder / "figure_helper.glb")
            else:
                source = paths.bundled_rig(key)
            target = self.folder / f"{key}.usda"
            psd("export", source, "-o", target)
            self.done[key] = (source, target)
        return self.done[key]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return Exports(tmp_path_factory.mktemp("export_usd"))


def baked_points(stage, times) -> list[np.ndarray]:
    """UsdSkel.BakeSkinning's world-space points of every mesh (in prim order) at each time code (which it must have
    baked: it bakes every frame strictly inside the interval, and the times the stage has samples at; a rigidly bound
    mesh without blend shapes it bakes as the prim's transform, its points unchanged)."""
    assert UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(min(times) - 1, max(times) + 1))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    out = []
    for code in times:
        parts = []
        for m in meshes:
            baked = m.GetPointsAttr().GetTimeSamples() or UsdGeom.Xformable(m).GetTimeSamples()
            assert code in baked, (m.GetPath(), code)
            p = np.array(m.GetPointsAttr().Get(code), np.float64)
            xf = np.array(UsdGeom.Xformable(m).ComputeLocalToWorldTransform(code), np.float64).T
            parts.append(p @ xf[:3, :3].T + xf[:3, 3])
        out.append(np.concatenate(parts))
    return out


def select(stage, clip: str) -> None:
    variants = stage.GetDefaultPrim().GetVariantSets()
    if variants.HasVariantSet("animation"):
        variants.GetVariantSet("animation").SetVariantSelection(clip)


def clip_codes(stage, clip_prim: str, seed: int, *, keys: bool) -> list[float]:
    """20 time codes of the clip: its keys (the SkelAnimation's time samples), or whole frames between them (both
    are what BakeSkinning bakes: the stage's time samples and every frame)."""
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"/Root/Animations/{clip_prim}"))
    samples = anim.GetBlendShapeWeightsAttr().GetTimeSamples() or anim.GetRotationsAttr().GetTimeSamples()
    frames = np.arange(np.ceil(samples[0]), np.floor(samples[-1]) + 1)
    candidates = np.asarray(samples) if keys else np.setdiff1d(frames, samples)
    rng = np.random.default_rng(seed)
    return sorted(rng.choice(candidates, size=min(TIMES, len(candidates)), replace=False).tolist())


def check_against_psd_pose(source, target, clip: str, folder, *, keys: bool = True, seed: int = 0) -> float:
    stage = Usd.Stage.Open(str(target))
    select(stage, clip)
    codes = clip_codes(stage, clip, seed, keys=keys)
    baked = baked_points(stage, codes)
    rig = load_rig(str(source))
    worst = 0.0
    for code, points in zip(codes, baked):
        t = code / FPS
        if clip == SWEEP_NAME:
            pose = sweep(rig.pose_space).pose(t)
            options = sum((["--pose", f"{n}={v:.12g}"] for n, v in pose.items()), [])
        else:
            options = ["--animation", clip, "--time", f"{t:.12g}"]
        want = psd_pose(source, folder, *options)
        worst = max(worst, largest_distance(points, want) / diagonal(want))
    return worst


CLIPS = [("arm", SWEEP_NAME), ("face", SWEEP_NAME), ("figure", BEND_CLIP), ("figure", "animation_0"),
         ("helper", BEND_CLIP), ("robot", "Walking")]


@pytest.mark.slow
@pytest.mark.parametrize("key,clip", CLIPS)
def test_bake_skinning_is_psd_pose_at_the_keys(exported, key, clip, tmp_path):
    source, target = exported[key]
    error = check_against_psd_pose(source, target, clip, tmp_path)
    assert error <= BOUND, f"{key} {clip}: UsdSkel.BakeSkinning is {error:.3g} of the bbox from psd pose"


@pytest.mark.slow
@pytest.mark.parametrize("key,clip", CLIPS)
def test_bake_skinning_between_the_keys_is_within_the_tolerance(exported, key, clip, tmp_path):
    source, target = exported[key]
    error = check_against_psd_pose(source, target, clip, tmp_path, keys=False, seed=1)
    assert error <= TOLERANCE + BOUND, f"{key} {clip}: UsdSkel.BakeSkinning is {error:.3g} of the bbox from psd pose"


def validation_errors(stage) -> list[str]:
    """usd-core's validators on ``stage``: the messages of every error (warnings are not errors)."""
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    found = UsdValidation.ValidationContext(validators).Validate(stage)
    errors = [f"{e.GetName()}: {e.GetMessage()}" for e in found
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    checker = getattr(UsdUtils, "ComplianceChecker", None)  # gone from usd-core 25 on; run it where it is
    if checker is not None:
        c = checker()
        c.CheckCompliance(stage.GetRootLayer().identifier)
        errors += list(c.GetErrors()) + list(c.GetFailedChecks())
    return errors


@pytest.mark.parametrize("key", ["arm", "figure", pytest.param("face", marks=pytest.mark.slow),
                                 pytest.param("robot", marks=pytest.mark.slow)])
def test_usd_validators_report_no_error(exported, key):
    assert validation_errors(Usd.Stage.Open(str(exported[key][1]))) == []


def test_the_stage_holds_the_rig(exported):
    source, target = exported["figure"]
    rig = load_rig(str(source))
    stage = Usd.Stage.Open(str(target))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Root/Skeleton"))
    joints = list(skel.GetJointsAttr().Get())
    assert len(joints) == len(rig.scene.skins[0].joints)
    assert len(skel.GetBindTransformsAttr().Get()) == len(skel.GetRestTransformsAttr().Get()) == len(joints)
    assert sorted(root.GetVariantSets().GetVariantSet("animation").GetVariantNames()) == sorted(
        a.name for a in rig.scene.animations)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Proxy"))
    binding = UsdSkel.BindingAPI(mesh.GetPrim())
    assert len(mesh.GetNormalsAttr().Get()) == rig.vertex_count
    assert list(binding.GetBlendShapesAttr().Get()) == ["knee_100"]
    shape = UsdSkel.BlendShape(stage.GetPrimAtPath("/Root/Proxy/knee_100"))
    indices = shape.GetPointIndicesAttr().Get()
    offsets = np.array(shape.GetOffsetsAttr().Get())
    dense = np.zeros((rig.vertex_count, 3))
    dense[list(indices) if indices else slice(None)] = offsets
    assert np.array_equal(dense.astype(np.float32), rig.geometry.targets[0])  # the corrective, in the rest frame
    assert len(binding.GetJointsAttr().Get()) == len(joints) and binding.GetJointIndicesPrimvar().GetElementSize() == 4
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    assert material and material.ComputeSurfaceSource()[0].GetIdAttr().Get() == "UsdPreviewSurface"


@pytest.fixture(scope="module")
def textured(tmp_path_factory):
    """MorphPrimitivesTest (Khronos: two primitives, a base-colour texture, a morph target) made a rig: one
    abstract axis whose example is its morph target."""
    folder = tmp_path_factory.mktemp("textured")
    source = paths.assets_dir() / "samples" / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"
    doc = GltfDocument(source)
    node = next(i for i, n in enumerate(doc.doc["nodes"]) if "mesh" in n)
    doc.doc.setdefault("extras", {})["psd"] = {"version": 1, "mesh_node": node,
                                               "axes": [{"name": "bulge", "min": 0, "max": 1}],
                                               "examples": [{"name": "bulged", "target": 0, "pose": {"bulge": 1}}]}
    rig = folder / "textured.glb"
    doc.save(rig)
    return rig


@pytest.mark.parametrize("suffix", [".usdz", ".usdc", ".usda"])
def test_every_form_validates_and_carries_the_texture(textured, suffix, tmp_path):
    target = tmp_path / f"textured{suffix}"
    psd("export", textured, "-o", target)
    stage = Usd.Stage.Open(str(target))
    assert validation_errors(stage) == []
    textures = [p for p in stage.Traverse() if p.IsA(UsdShade.Shader)
                and UsdShade.Shader(p).GetIdAttr().Get() == "UsdUVTexture"]
    assert textures
    asset = UsdShade.Shader(textures[0]).GetInput("file").Get()
    if suffix == ".usdz":
        with zipfile.ZipFile(target) as z:
            names = z.namelist()
        assert names[0].endswith(".usdc") and any(n.endswith(".png") for n in names)
    else:
        assert (target.parent / asset.path).is_file()
    assert asset.resolvedPath  # usd-core finds it where the stage says
    error = check_against_psd_pose(textured, target, SWEEP_NAME, tmp_path / "pose")
    assert error <= BOUND


def test_missing_usd_core_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
    code = main(["export", "arm", "-o", str(tmp_path / "arm.usda")])
    err = capsys.readouterr().err
    assert code == 2 and "pip install 'psd-viewer[usd]'" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "arm.usda").exists()
