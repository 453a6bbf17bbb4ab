"""Writing a rig as UsdSkel (``psd export RIG -o OUT.usda|OUT.usdc|OUT.usdz``), with Pixar's usd-core (the optional
extra ``psd-viewer[usd]``).

The stage, Y up, metres:

- ``/Root`` a ``SkelRoot`` (the default prim) holding
- ``/Root/Skeleton``: the joints of the deformed meshes' skins, parents first, with their bind transforms (the
  inverse of the inverse bind matrices) and rest transforms; an unskinned mesh's node is a joint too, with its
  ancestors (an eye turns about its own pivot), and the mesh is bound to it rigidly (``jointIndices`` of constant
  interpolation), so its node's motion plays. What never moves above the joints (an armature node, a Z-up rotation,
  a face's node scale) is the Skeleton prim's own transform, else it is folded into the root joints.
- ``/Root/Animations/CLIP``: one ``SkelAnimation`` per clip, joint translations, rotations and scales and
  ``blendShapeWeights`` per time code (24 per second), baked as :mod:`viewer.core.bake` does for glTF, except that
  every joint is resampled too: keys at the clip's own key times plus those that keep UsdSkel's interpolation
  (linear, slerp for rotations, scales in half precision as the schema stores them) within the tolerance of true
  PSD on the deformed vertices. With several clips, the SkelRoot's variant set ``animation`` chooses which one the
  Skeleton plays (``skel:animationSource``).
- one ``Mesh`` per glTF primitive (``points``, ``normals``, ``primvars:st``, ``primvars:skel:jointIndices`` and
  ``jointWeights``, ``skel:joints`` in the skin's joint order, ``geomBindTransform``), with one ``BlendShape`` per
  morph target, corrective or the file's own (``offsets``, ``normalOffsets``, sparse ``pointIndices``): UsdSkel
  applies blend shapes in the rest frame before skinning, as PSD does;
- ``/Root/Materials``: a ``UsdPreviewSurface`` per glTF material, its base colour a ``UsdUVTexture`` (the texture
  written as PNG beside the stage, or inside the ``.usdz``) times the base-colour factor.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from viewer.core import bake, skeleton, transforms
from viewer.errors import PsdError
from viewer.io.atomic import check_output, write_bytes_atomic
from viewer.io.export_gltf import mesh_target_slices
from viewer.io.images import encode_png

USD_MISSING = ("psd export to USD needs Pixar's usd-core, the optional extra: pip install 'psd-viewer[usd]' (or pip "
               "install usd-core)")
#: Time codes per second of the stage (a film frame per time code; keys between frames are fractional time codes).
TIME_CODES_PER_SECOND = 24.0
#: Interpolated joint states (translations over the mesh's size, rotation and scale components) that differ from
#: the true ones, per joint of the chain, by at most this fraction of the tolerance move no vertex by more than a
#: hundredth of it: the frame's error is then its weights' alone, measured without a full deform.
SAME_JOINTS = 1e-2
#: Skins that bind one joint with inverse bind matrices this far apart cannot share one UsdSkel Skeleton.
BIND_AGREEMENT = 1e-6
#: glTF sampler wrap modes as UsdUVTexture's.
WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}


def load_pxr() -> SimpleNamespace:
    """The usd-core modules, or a :class:`PsdError` saying how to install them."""
    try:
        from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, UsdUtils, Vt
    except ImportError:
        raise PsdError(USD_MISSING) from None
    return SimpleNamespace(Gf=Gf, Kind=Kind, Sdf=Sdf, Usd=Usd, UsdGeom=UsdGeom, UsdShade=UsdShade, UsdSkel=UsdSkel,
                           UsdUtils=UsdUtils, Vt=Vt)


# ------------------------------------------------------------------------------------------------------ the skeleton
def identifier(name: str, fallback: str) -> str:
    """``name`` as a USD prim name or path token: letters, digits and ``_``, not starting with a digit."""
    out = re.sub(r"[^A-Za-z0-9_]", "_", name or "") or fallback
    return f"_{out}" if out[0].isdigit() else out


def unique(name: str, taken: set) -> str:
    out, k = name, 2
    while out in taken:
        out, k = f"{name}_{k}", k + 1
    taken.add(out)
    return out


@dataclasses.dataclass
class Layout:
    """The UsdSkel skeleton of a rig.

    joints : the node of each USD joint, parents first: the skin joints, and each unskinned mesh node with its
        ancestors (so a node that turns, an eye, turns about its own pivot)
    parents : (J,) int, each joint's USD parent (−1 for a root)
    paths : J joint paths (``hips/knee``)
    frame : (4, 4) the Skeleton prim's transform ``F``: what never moves above the joints (the roots' common parent
        at rest, or the one root itself when nothing moves it: a face's node scale), else the identity
    bind : (J, 4, 4) bind transforms in skeleton space
    geom_bind : mesh node → its ``geomBindTransform`` (its points into skeleton space at bind)
    rest_world : (n_nodes, 4, 4) world matrices at the rest pose

    A joint's skeleton-space transform is ``F⁻¹ W`` (its node's world matrix ``W``); a skin joint's bind transform
    ``F⁻¹ IBM⁻¹`` with the mesh's ``geomBindTransform`` ``F⁻¹``, a rigidly bound mesh node's both ``F⁻¹ W_rest``: UsdSkel
    then puts a skinned point at ``Σ w W IBM p`` and a rigid one at ``W p``, as glTF does.
    """

    joints: list[int]
    parents: np.ndarray
    paths: list[str]
    frame: np.ndarray
    bind: np.ndarray
    geom_bind: dict[int, np.ndarray]
    rest_world: np.ndarray

    def skel_space(self, world: np.ndarray) -> np.ndarray:
        """Each joint's skeleton-space transform ``F⁻¹ W`` for the nodes' world matrices ``world`` ``(n, 4, 4)``."""
        return np.linalg.inv(self.frame) @ np.asarray(world, np.float64)[self.joints]

    def locals_of(self, skel: np.ndarray) -> np.ndarray:
        """Joint-local transforms (relative to the USD parent) of skeleton-space ones."""
        out = skel.copy()
        for j, p in enumerate(self.parents):
            if p >= 0:
                out[j] = np.linalg.inv(skel[p]) @ skel[j]
        return out

    def compose(self, local: np.ndarray) -> np.ndarray:
        """Skeleton-space transforms of joint-local ones (parents first)."""
        out = local.copy()
        for j, p in enumerate(self.parents):
            if p >= 0:
                out[j] = out[p] @ local[j]
        return out

    def world_of(self, skel: np.ndarray, world: np.ndarray) -> np.ndarray:
        """``world`` with the joints' nodes where skeleton-space ``skel`` puts them (``F S``): what a UsdSkel player
        skins with."""
        out = np.array(world, np.float64)
        out[self.joints] = self.frame @ skel
        return out


def _ancestors(scene, node: int) -> list[int]:
    out, p = [], scene.nodes[node].parent
    while p >= 0 and p not in out:
        out.append(p)
        p = scene.nodes[p].parent
    return out


def _moved_nodes(rig, clips) -> set[int]:
    """The nodes some clip moves (its channels; a sweep's joint axes) or the pose space moves (helper joints)."""
    moved: set[int] = set()
    for clip in clips:
        if clip.animation is not None:
            moved |= {c.node for c in rig.scene.animations[clip.animation].channels}
        elif rig.pose_space is not None:
            moved |= {a.joint for a in rig.pose_space.axes if a.joint is not None}
    return moved | set(bake.helper_joints(rig))


def skeleton_layout(rig, clips: Sequence) -> Layout:
    """The skeleton a rig's deformed meshes are bound to (see :class:`Layout`)."""
    scene = rig.scene
    meshes = [n for n, _ in mesh_target_slices(rig)]
    inverse_bind: dict[int, np.ndarray] = {}
    members: set[int] = set()
    for n in meshes:
        skin = scene.nodes[n].skin
        if skin is None:
            members |= {n, *_ancestors(scene, n)}
            continue
        for j, m in zip(scene.skins[skin].joints, scene.skins[skin].inverse_bind_matrices):
            if j in inverse_bind and np.max(np.abs(inverse_bind[j] - m)) > BIND_AGREEMENT:
                raise PsdError(f"joint {scene.nodes[j].name or j} is bound with two different inverse bind matrices "
                               "by the skins of the deformed meshes; one UsdSkel Skeleton cannot hold both",
                               file=rig.source, pointer=f"/skins/{skin}/inverseBindMatrices")
            inverse_bind.setdefault(j, np.asarray(m, np.float64))
    members |= set(inverse_bind)
    order, _parent = skeleton.traversal_order(scene)
    joints = [int(n) for n in order if int(n) in members]
    index = {n: k for k, n in enumerate(joints)}
    parents = [index.get(next((a for a in _ancestors(scene, n) if a in index), -1), -1) for n in joints]
    rest_world = skeleton.world_matrices(scene, skeleton.local_matrices(scene, rig.node_pose()[0]))
    # What never moves above the joints becomes the Skeleton prim's transform: joint-local transforms then keep
    # scales near 1, which the SkelAnimation stores in half precision.
    frame = np.eye(4)
    moved = _moved_nodes(rig, clips)
    roots = [n for n, p in zip(joints, parents) if p < 0]
    if len(roots) == 1 and not ({roots[0], *_ancestors(scene, roots[0])} & moved):
        frame = rest_world[roots[0]].copy()
    else:
        above = {scene.nodes[n].parent for n in roots}
        if len(above) == 1 and -1 not in above:
            top = above.pop()
            if not ({top, *_ancestors(scene, top)} & moved):
                frame = rest_world[top].copy()
    taken: dict[int, set] = {}
    paths: list[str] = []
    for n, p in zip(joints, parents):
        name = unique(identifier(scene.nodes[n].name, f"node_{n}"), taken.setdefault(p, set()))
        paths.append(name if p < 0 else f"{paths[p]}/{name}")
    inv = np.linalg.inv(frame)
    bind = np.array([inv @ np.linalg.inv(inverse_bind[n]) if n in inverse_bind else inv @ rest_world[n]
                     for n in joints]).reshape(-1, 4, 4)
    geom_bind = {n: inv if scene.nodes[n].skin is not None else inv @ rest_world[n] for n in meshes}
    return Layout(joints, np.array(parents, np.int64), paths, frame, bind, geom_bind, rest_world)


# ------------------------------------------------------------------------------------------------------ the bake
#: Per joint in a state: translation (3), rotation (4, xyzw), scale (3).
JOINT_STATE = 10


def _joint_state(local: np.ndarray) -> np.ndarray:
    """``(J, 10) float64``: translation, rotation and scale of each joint-local matrix (exact; :func:`_as_stored`
    rounds them as UsdSkel stores them)."""
    t, q, s = transforms.decompose_matrix(local)
    return np.concatenate([t, q, s], axis=1)


def _as_stored(joints: np.ndarray) -> np.ndarray:
    """Joint states ``(J, 10)`` rounded as the SkelAnimation holds them: float3 translations, quatf rotations, half3
    scales (what a player interpolates between)."""
    out = np.asarray(joints, np.float64).copy()
    out[:, :7] = out[:, :7].astype(np.float32)
    out[:, 7:] = out[:, 7:].astype(np.float16)
    return out


class UsdResponse:
    """What a UsdSkel player interpolates (every morph weight, then every joint's translation, rotation, scale) and
    the vertex error of an interpolated state against true PSD (see :func:`viewer.core.bake.refine_keys`).

    States are exact; the player rounds them as stored (:func:`_as_stored`) before it skins. Where the interpolated
    joints are the true ones to :data:`SAME_JOINTS` of the tolerance (a slerp about a fixed axis, a joint that does
    not move), the error is the weights' alone (:class:`viewer.core.bake._WeightResponse`, exact and cheap): what the
    storage precision costs is measured fully at the clip's own keys (the bake's floor)."""

    def __init__(self, rig, layout: Layout, mode: str, tolerance: float):
        self.rig, self.layout, self.mode = rig, layout, mode
        self.count = rig.geometry.target_count
        self.static = rig.static_inputs(mode, normals=False)
        self.weights = bake._WeightResponse(rig, mode)
        self.scale = max(bake.rest_diagonal(rig), 1e-12)
        self.same = SAME_JOINTS * tolerance / max(1, len(layout.joints))
        self.frames: dict[float, tuple] = {}
        self.budget = max(16, int(bake.FRAME_CACHE_BYTES // max(1, 12 * rig.vertex_count)))

    def truth(self, request: dict, t: float):
        if t not in self.frames:
            if len(self.frames) >= self.budget:
                self.frames.clear()
            node_pose, _ = self.rig.node_pose(**request)
            world = skeleton.world_matrices(self.rig.scene, skeleton.local_matrices(self.rig.scene, node_pose))
            weights = self.weights.state(request, t)
            local = self.layout.locals_of(self.layout.skel_space(world))
            state = np.concatenate([weights, _joint_state(local).ravel()])
            self.frames[t] = (state, world, None)
        return self.frames[t]

    def state(self, request: dict, t: float) -> np.ndarray:
        return self.truth(request, t)[0]

    def interpolate(self, s0: np.ndarray, s1: np.ndarray, alpha: float) -> np.ndarray:
        out = bake.lerp_states(s0, s1, alpha)
        j0 = s0[self.count:].reshape(-1, JOINT_STATE)
        j1 = s1[self.count:].reshape(-1, JOINT_STATE)
        joints = out[self.count:].reshape(-1, JOINT_STATE)
        joints[:, 3:7] = transforms.slerp(j0[:, 3:7], j1[:, 3:7], alpha)
        return out

    def played_world(self, state: np.ndarray, world: np.ndarray) -> np.ndarray:
        joints = _as_stored(state[self.count:].reshape(-1, JOINT_STATE))
        local = transforms.trs_matrix(joints[:, :3], joints[:, 3:7], joints[:, 7:])
        return self.layout.world_of(self.layout.compose(local), world)

    def error(self, state: np.ndarray, request: dict, t: float, *, exact: bool = False) -> float:
        """The largest vertex distance between what UsdSkel shows with ``state`` at ``t`` and true PSD; ``exact``
        deforms fully even where the joints are (nearly) the true ones (their storage precision included)."""
        from viewer.core.deform import deform_cpu

        true_state, world, _ = self.truth(request, t)
        a = state[self.count:].reshape(-1, JOINT_STATE)
        b = true_state[self.count:].reshape(-1, JOINT_STATE).copy()
        b[:, 3:7] *= np.where(np.sum(a[:, 3:7] * b[:, 3:7], axis=1) < 0, -1.0, 1.0)[:, None]  # q and -q
        d = np.abs(a - b)
        if not exact and (len(d) == 0 or (d[:, :3].max() <= self.same * self.scale and d[:, 3:].max() <= self.same)):
            return self.weights.error(state[:self.count], request, t)
        played = self.played_world(state, world)
        truth = deform_cpu(self.static, bake.frame_from_world(self.rig, world, self.weights.state(request, t)),
                           normals=False)[0]
        positions = deform_cpu(self.static, bake.frame_from_world(self.rig, played, state[:self.count]),
                               normals=False)[0]
        d = positions.astype(np.float64) - truth
        return float(np.sqrt(np.max(np.einsum("vi,vi->v", d, d), initial=0.0)))


def bake_clip(rig, layout: Layout, clip, *, tolerance: float, mode: str = "psd") -> bake.WeightBake:
    """``clip`` resampled for UsdSkel: its keys, each key's morph weights and joint states (``nodes`` holds the
    ``(K, J·10)`` joint states under the key ``-1``)."""
    response = UsdResponse(rig, layout, mode, tolerance)
    limit = tolerance * response.scale
    refined = bake.refine_keys(clip.key_times, state=lambda t: response.state(clip.request(t), t),
                               error=lambda s, t: response.error(s, clip.request(t), t), tolerance=limit,
                               interpolate=response.interpolate,
                               key_error=lambda s, t: response.error(s, clip.request(t), t, exact=True))
    count = response.count
    joints = refined.states[:, count:].reshape(len(refined.times), -1, JOINT_STATE).copy()
    for j in range(joints.shape[1]):  # each rotation in the hemisphere of the key before (the same rotations)
        joints[:, j, 3:7] = bake._continuous_quaternions(joints[:, j, 3:7])
    return bake.WeightBake(clip, refined.times, refined.states[:, :count], {-1: joints.reshape(len(joints), -1)},
                           refined, limit, response.scale)


# ------------------------------------------------------------------------------------------------------ the stage
@dataclasses.dataclass
class UsdReport:
    """What :func:`write_usd` tells its user: one line per clip, then what was written."""

    lines: list[str]
    bakes: list


def _matrix(pxr, m: np.ndarray):
    """Our column-vector matrix as a ``Gf.Matrix4d`` (USD multiplies row vectors: the transpose)."""
    return pxr.Gf.Matrix4d(*np.asarray(m, np.float64).T.ravel().tolist())


def _primitive_ranges(rig) -> list[tuple[int, int, slice, slice]]:
    """``(mesh node, primitive, vertex range in the rig's geometry, its targets in the activations)`` in order."""
    parts = getattr(rig, "parts", None)
    out = []
    for m, (node, targets) in enumerate(mesh_target_slices(rig)):
        start = parts.vertex_slices[m].start if parts is not None and not rig.whole_scene else 0
        mesh = rig.scene.meshes[rig.scene.nodes[node].mesh]
        for k, prim in enumerate(mesh.primitives):
            out.append((node, k, slice(start, start + len(prim.positions)), targets))
            start += len(prim.positions)
    return out


def _target_tokens(rig) -> list[str]:
    """A blend-shape token for every morph target in the activations' order (names made unique)."""
    taken: set = set()
    meshes = mesh_target_slices(rig)
    tokens = [""] * rig.geometry.target_count
    for node, targets in meshes:
        mesh = rig.scene.meshes[rig.scene.nodes[node].mesh]
        for t, index in enumerate(range(targets.start, targets.stop)):
            name = mesh.target_names[t] if t < len(mesh.target_names) else f"target_{t}"
            prefix = f"{identifier(mesh.name, 'mesh')}_" if len(meshes) > 1 else ""
            tokens[index] = unique(identifier(prefix + name, f"target_{t}"), taken)
    return tokens


def _material(pxr, stage, scene, prim, cache: dict, texture_paths: dict):
    """The ``UsdShade.Material`` of a glTF primitive (one per glTF material, made on first use)."""
    key = prim.material if prim.material is not None else "default"
    if key in cache:
        return cache[key]
    name = identifier(f"material_{key}", "material")
    path = f"/Root/Materials/{name}"
    material = pxr.UsdShade.Material.Define(stage, path)
    surface = pxr.UsdShade.Shader.Define(stage, f"{path}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    colour = [float(c) for c in prim.base_color]
    surface.CreateInput("roughness", pxr.Sdf.ValueTypeNames.Float).Set(0.8)
    surface.CreateInput("metallic", pxr.Sdf.ValueTypeNames.Float).Set(0.0)
    if prim.texture is not None and prim.texcoords is not None and prim.texture in texture_paths:
        reader = pxr.UsdShade.Shader.Define(stage, f"{path}/TexCoords")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        varname = material.CreateInput("frame:stPrimvarName", pxr.Sdf.ValueTypeNames.String)
        varname.Set("st")
        reader.CreateInput("varname", pxr.Sdf.ValueTypeNames.String).ConnectToSource(varname)
        reader.CreateOutput("result", pxr.Sdf.ValueTypeNames.Float2)
        texture = pxr.UsdShade.Shader.Define(stage, f"{path}/BaseColor")
        texture.CreateIdAttr("UsdUVTexture")
        texture.CreateInput("file", pxr.Sdf.ValueTypeNames.Asset).Set(texture_paths[prim.texture])
        texture.CreateInput("st", pxr.Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
        texture.CreateInput("sourceColorSpace", pxr.Sdf.ValueTypeNames.Token).Set("sRGB")
        texture.CreateInput("scale", pxr.Sdf.ValueTypeNames.Float4).Set(pxr.Gf.Vec4f(*colour))
        sampler = scene.textures[prim.texture]
        texture.CreateInput("wrapS", pxr.Sdf.ValueTypeNames.Token).Set(WRAP.get(sampler.wrap_s, "repeat"))
        texture.CreateInput("wrapT", pxr.Sdf.ValueTypeNames.Token).Set(WRAP.get(sampler.wrap_t, "repeat"))
        texture.CreateOutput("rgb", pxr.Sdf.ValueTypeNames.Float3)
        surface.CreateInput("diffuseColor", pxr.Sdf.ValueTypeNames.Color3f).ConnectToSource(
            texture.ConnectableAPI(), "rgb")
    else:
        surface.CreateInput("diffuseColor", pxr.Sdf.ValueTypeNames.Color3f).Set(pxr.Gf.Vec3f(*colour[:3]))
    if colour[3] < 1.0:
        surface.CreateInput("opacity", pxr.Sdf.ValueTypeNames.Float).Set(colour[3])
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    cache[key] = material
    return material


def build_stage(pxr, rig, layout: Layout, bakes: Sequence, texture_paths: dict):
    """The stage in memory (see the module's docstring)."""
    Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt = (pxr.Gf, pxr.Sdf, pxr.Usd, pxr.UsdGeom, pxr.UsdShade,
                                                    pxr.UsdSkel, pxr.Vt)
    scene, g = rig.scene, rig.geometry
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(TIME_CODES_PER_SECOND)
    stage.SetFramesPerSecond(TIME_CODES_PER_SECOND)
    root = UsdSkel.Root.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    pxr.Usd.ModelAPI(root.GetPrim()).SetKind(pxr.Kind.Tokens.component)

    skel = UsdSkel.Skeleton.Define(stage, "/Root/Skeleton")
    if not np.array_equal(layout.frame, np.eye(4)):
        UsdGeom.Xformable(skel).AddTransformOp().Set(_matrix(pxr, layout.frame))
    skel.CreateJointsAttr(Vt.TokenArray(layout.paths))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_matrix(pxr, m) for m in layout.bind]))
    rest_local = layout.locals_of(layout.skel_space(layout.rest_world))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_matrix(pxr, m) for m in rest_local]))
    skel_binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())

    tokens = _target_tokens(rig)
    animations = []
    if bakes:
        UsdGeom.Scope.Define(stage, "/Root/Animations")
    taken: set = set()
    for b in bakes:
        path = f"/Root/Animations/{unique(identifier(b.clip.name, 'clip'), taken)}"
        anim = UsdSkel.Animation.Define(stage, path)
        anim.CreateJointsAttr(Vt.TokenArray(layout.paths))
        anim.CreateBlendShapesAttr(Vt.TokenArray(tokens))
        translations, rotations, scales = (anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(),
                                           anim.CreateScalesAttr())
        weights = anim.CreateBlendShapeWeightsAttr()
        joints = b.nodes[-1].reshape(len(b.times), -1, JOINT_STATE)
        for t, w, j in zip(b.times, b.weights, joints):
            code = Usd.TimeCode(float(t) * TIME_CODES_PER_SECOND)
            translations.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, x)) for x in j[:, :3]]), code)
            rotations.Set(Vt.QuatfArray([Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2]))
                                         for q in j[:, 3:7]]), code)
            scales.Set(Vt.Vec3hArray([Gf.Vec3h(*map(float, s)) for s in j[:, 7:]]), code)
            weights.Set(Vt.FloatArray([float(x) for x in w]), code)
        animations.append((b.clip.name, path))
    if animations:
        starts = [float(b.times[0]) * TIME_CODES_PER_SECOND for b in bakes]
        ends = [float(b.times[-1]) * TIME_CODES_PER_SECOND for b in bakes]
        stage.SetStartTimeCode(min(starts))
        stage.SetEndTimeCode(max(ends))
    if len(animations) == 1:
        skel_binding.CreateAnimationSourceRel().SetTargets([Sdf.Path(animations[0][1])])
    elif animations:
        variants = root.GetPrim().GetVariantSets().AddVariantSet("animation")
        for name, path in animations:
            variant = identifier(name, "clip")
            variants.AddVariant(variant)
            variants.SetVariantSelection(variant)
            with variants.GetVariantEditContext():
                UsdSkel.BindingAPI(stage.GetPrimAtPath("/Root/Skeleton")).CreateAnimationSourceRel().SetTargets(
                    [Sdf.Path(path)])
        variants.SetVariantSelection(identifier(animations[0][0], "clip"))

    normal_deltas = g.normal_deltas() if g.target_count else np.zeros((0, g.vertex_count, 3), np.float32)
    materials: dict = {}
    mesh_names: set = set()
    for node, k, vertices, targets in _primitive_ranges(rig):
        n = scene.nodes[node]
        prim = scene.meshes[n.mesh].primitives[k]
        base = identifier(scene.nodes[node].name or scene.meshes[n.mesh].name, f"mesh_{node}")
        path = f"/Root/{unique(base if len(scene.meshes[n.mesh].primitives) == 1 else f'{base}_{k}', mesh_names)}"
        mesh = UsdGeom.Mesh.Define(stage, path)
        positions = np.asarray(g.positions[vertices], np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(positions))
        tri = np.asarray(prim.indices, np.int32).reshape(-1, 3)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(tri)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(tri.ravel()))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(g.normals[vertices], np.float32)))
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        if len(positions):
            mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, positions.min(axis=0))),
                                                 Gf.Vec3f(*map(float, positions.max(axis=0)))]))
        if prim.texcoords is not None:
            st = np.asarray(prim.texcoords, np.float32).copy()
            st[:, 1] = 1.0 - st[:, 1]  # glTF's UV origin is the top left, USD's the bottom left
            UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                    UsdGeom.Tokens.vertex).Set(Vt.Vec2fArray.FromNumpy(st))
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        if n.skin is not None:
            joints = np.asarray(prim.joints, np.int32)
            weights = np.asarray(prim.weights, np.float32)
            size = joints.shape[1]
            binding.CreateJointIndicesPrimvar(False, size).Set(Vt.IntArray.FromNumpy(joints.ravel()))
            binding.CreateJointWeightsPrimvar(False, size).Set(Vt.FloatArray.FromNumpy(weights.ravel()))
            binding.CreateJointsAttr(Vt.TokenArray([layout.paths[layout.joints.index(j)]
                                                    for j in scene.skins[n.skin].joints]))
        else:
            binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))
            binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
            binding.CreateJointsAttr(Vt.TokenArray([layout.paths[layout.joints.index(node)]]))
        binding.CreateGeomBindTransformAttr(_matrix(pxr, layout.geom_bind[node]))
        names, shape_paths = [], []
        for index in range(targets.start, targets.stop):
            offsets = np.asarray(g.targets[index, vertices], np.float32)
            moving = np.flatnonzero(np.any(offsets != 0, axis=1))
            shape = UsdSkel.BlendShape.Define(stage, f"{path}/{tokens[index]}")
            normals = np.asarray(normal_deltas[index, vertices], np.float32)
            if len(moving) < len(offsets):
                shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moving.astype(np.int32)))
                offsets, normals = offsets[moving], normals[moving]
            shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(offsets)))
            shape.CreateNormalOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals)))
            names.append(tokens[index])
            shape_paths.append(shape.GetPath())
        if names:
            binding.CreateBlendShapesAttr(Vt.TokenArray(names))
            binding.CreateBlendShapeTargetsRel().SetTargets(shape_paths)
        material = _material(pxr, stage, scene, prim, materials, texture_paths)
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    return stage


def _write_textures(rig, folder: Path, prefix: str) -> dict:
    """The base-colour textures the meshes use, as PNG files in ``folder``; texture → asset path (``prefix``/name)."""
    used = sorted({p.texture for node, k, _, _ in _primitive_ranges(rig)
                   for p in [rig.scene.meshes[rig.scene.nodes[node].mesh].primitives[k]]
                   if p.texture is not None and p.texcoords is not None})
    out = {}
    if used:
        folder.mkdir(parents=True, exist_ok=True)
    for t in used:
        name = f"texture_{t}.png"
        write_bytes_atomic(folder / name, encode_png(rig.scene.textures[t].image))
        out[t] = f"{prefix}/{name}"
    return out


def write_usd(rig, clips: Sequence, out: str | os.PathLike, *, tolerance: float = bake.DEFAULT_TOLERANCE,
              mode: str = "psd") -> UsdReport:
    """Write ``rig`` with ``clips`` (viewer.core.bake.Clip) baked as UsdSkel to ``out`` (``.usda``, ``.usdc`` or
    ``.usdz``, atomically; textures as PNG in ``OUT_textures/`` beside a ``.usda``/``.usdc``, inside a ``.usdz``).

    Raises :class:`PsdError` when usd-core is missing (:data:`USD_MISSING`), for weighted PSD (as glTF:
    ``viewer.core.bake.check_bakeable``), and when the skins cannot share one skeleton.
    """
    pxr = load_pxr()
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".usda", ".usdc", ".usdz"):
        raise PsdError(f"{out.name}: expected a .usda, .usdc or .usdz file name", file=str(out))
    check_output(out)
    bake.check_bakeable(rig)
    layout = skeleton_layout(rig, clips)
    bakes = [bake_clip(rig, layout, c, tolerance=tolerance, mode=mode) for c in clips]
    lines = [b.summary() for b in bakes]
    with tempfile.TemporaryDirectory(prefix=".psd-usd-", dir=str(out.parent.resolve())) as tmp:
        tmp = Path(tmp)
        if suffix == ".usdz":
            textures = _write_textures(rig, tmp / "textures", "textures")
            layer = tmp / f"{identifier(out.stem, 'rig')}.usdc"
            stage = build_stage(pxr, rig, layout, bakes, textures)  # held: the layer lives as long as its stage
            stage.GetRootLayer().Export(str(layer))
            package = tmp / "package.usdz"
            if not pxr.UsdUtils.CreateNewUsdzPackage(pxr.Sdf.AssetPath(str(layer)), str(package)):
                raise PsdError("usd-core could not package the stage as .usdz", file=str(out))
            write_bytes_atomic(out, package.read_bytes())
        else:
            folder = f"{out.stem}_textures"
            textures = _write_textures(rig, out.parent / folder, f"./{folder}")
            layer = tmp / f"stage{suffix}"
            stage = build_stage(pxr, rig, layout, bakes, textures)
            stage.GetRootLayer().Export(str(layer))
            os.replace(layer, out)
    return UsdReport(lines, bakes)
