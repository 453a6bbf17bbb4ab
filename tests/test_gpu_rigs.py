"""GPU readback on real rigs, through ``load_rig``, as a matrix: every bundled rig and every sample model (each of
its deforming mesh nodes) × every mode (SSD, blend, RBF PSD with each kernel, weighted PSD, Shepard) × example poses,
random poses and animation frames. The oracle is ``Rig.deform_with_normals`` (``deform_cpu``).

The sample models have no pose space of their own; for the PSD modes each one gets a small synthetic one (smooth
correctives as extra targets, abstract axes, and a joint axis on a skin joint where the mesh is skinned), so the
correctives run on their real topology, skins, multi-primitive layouts and animations. A chain rig written through
the real file format (``tests/rig_factory.py``) carries an animation that drives a pose-space joint axis."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from viewer import paths
from viewer.core.frame import ACTIVATION_WEIGHTED
from viewer.core.posespace import Axis, Example, PoseSpace
from viewer.core.mesh_geometry import collect_geometry, derived_normal_deltas
from viewer.core.rig import Rig
from viewer.io.rigs import load_rig
from viewer.core.corrective import all_weighted_activations
from viewer.gpu.readback import deform_gpu_with_normals

pytestmark = pytest.mark.gl

READBACK_TOLERANCE = 1e-5  # of the bounding-box diagonal; float32, different summation order (as test_gpu_deform)
NORMAL_TOLERANCE = 1e-4
# Solved correctives can be large and cancel (weighted PSD on the arm has normal coefficients near 700 whose blend
# is ~0.02): any float32 evaluation of sum_k a_k C_k may then differ by about C * eps * sum_k |a_k C_k|, whoever
# computes it. That bound, with a factor 4 of slack, is added per vertex.
FLOAT32_EPS = float(np.finfo(np.float32).eps)
CANCELLATION_SLACK = 4.0
RANDOM_POSES = 2
ANIMATIONS_PER_MODEL = 2  # the first animations of a model (RobotExpressive has 14: two cover the path)
FRAMES_PER_ANIMATION = 3  # start, middle, end

SAMPLES = sorted(p for p in (paths.assets_dir() / "samples").rglob("*") if p.suffix in (".glb", ".gltf"))
BUNDLED = ["arm", "face"]

# Every mode: (id, mode, solver overrides). Kernels that need a polynomial tail to be well posed get one.
PSD_SOLVERS = [
    ("psd_gaussian", dict(kernel="gaussian", polynomial=-1)),
    ("psd_linear", dict(kernel="linear", polynomial=0)),
    ("psd_cubic", dict(kernel="cubic", polynomial=1)),
    ("psd_thin_plate", dict(kernel="thin_plate", polynomial=1)),
    ("psd_multiquadric", dict(kernel="multiquadric", polynomial=0)),
    ("psd_inverse_multiquadric", dict(kernel="inverse_multiquadric", polynomial=-1)),
    ("weighted_psd", dict(weighted=True, kernel="gaussian", polynomial=-1)),
    ("weighted_psd_cubic", dict(weighted=True, kernel="cubic", polynomial=1)),
    ("shepard", dict(method="shepard")),
]
MODES = [("ssd", "ssd", {}), ("blend", "blend", {})] + [(i, "psd", s) for i, s in PSD_SOLVERS]
MODE_IDS = [m[0] for m in MODES]


def cancellation_bound(static, frame, coefficients):
    """Per-vertex float32 rounding bound of the blend ``sum_k a_k C[slot, k]``: ``(V, 1)`` (0 for no row)."""
    out = np.zeros((static.vertex_count, 1))
    if coefficients is None or coefficients.shape[1] == 0 or not len(coefficients):
        return out
    if frame.activation_mode == ACTIVATION_WEIGHTED:
        activations = all_weighted_activations(static.weighted, frame.activations)
    else:
        activations = np.broadcast_to(frame.activations, coefficients.shape[:2])
    magnitude = np.einsum("vk,vk->v", np.abs(activations), np.abs(coefficients.astype(np.float32)).max(axis=2))
    rows = np.arange(static.vertex_count) if static.slots is None else np.flatnonzero(static.slots >= 0)
    slots = rows if static.slots is None else static.slots[rows]
    out[rows, 0] = CANCELLATION_SLACK * coefficients.shape[1] * FLOAT32_EPS * magnitude[slots]
    return out


def assert_gpu_matches(ctx, r, **request):
    positions, normals = deform_gpu_with_normals(r, ctx=ctx, **request)
    cpu_positions, cpu_normals = r.deform_with_normals(**request)
    static = r.static_inputs(request.get("mode"))
    frame = r.frame_inputs(**request)
    extent = cpu_positions.max(axis=0) - cpu_positions.min(axis=0) if len(cpu_positions) else np.ones(3)
    # Skin matrices here are rigid or near-rigid, so the rest-space bound carries over to world space.
    position_tolerance = READBACK_TOLERANCE * float(np.linalg.norm(extent)) + cancellation_bound(
        static, frame, static.coefficients)
    normal_tolerance = NORMAL_TOLERANCE + cancellation_bound(static, frame, static.normal_coefficients)
    where = f"{r.source} {request}"
    assert np.all(np.abs(positions - cpu_positions) <= position_tolerance), (where, np.abs(positions - cpu_positions).max())
    assert np.all(np.abs(normals - cpu_normals) <= normal_tolerance), (where, np.abs(normals - cpu_normals).max())
    return positions


def random_pose(r, rng):
    return {a.name: float(rng.uniform(a.min, a.max)) for a in r.pose_space.axes}


def run_matrix(ctx, r, mode: str, rng: np.random.Generator, *, examples: bool = True) -> int:
    """Every pose kind for ``mode``: examples, random poses (random morph weights in blend mode), animation frames.
    Returns the number of poses checked (so a test can assert it checked something)."""
    checked = 0
    requests: list[dict] = [dict(mode=mode)]
    if r.pose_space is not None:
        if examples:
            requests += [dict(mode=mode, pose=r.example_pose(name)) for name in r.example_names]
        requests += [dict(mode=mode, pose=random_pose(r, rng)) for _ in range(RANDOM_POSES)]
    targets = len(r.geometry.targets)
    if mode == "blend" and targets:
        requests += [dict(mode=mode, weights=[float(w) for w in rng.uniform(0, 1, size=targets)])
                     for _ in range(RANDOM_POSES)]
    for index, animation in enumerate(r.scene.animations[:ANIMATIONS_PER_MODEL]):
        for t in np.linspace(0.0, animation.duration, FRAMES_PER_ANIMATION):
            requests.append(dict(mode=mode, animation=index, time=float(t)))
    for request in requests:
        assert_gpu_matches(ctx, r, **request)
        checked += 1
    return checked


# ---- bundled rigs ----------------------------------------------------------------------------------------------
@functools.cache
def bundled(name):
    return load_rig(paths.bundled_rig(name))


@pytest.mark.parametrize(("mode_id", "mode", "solver"), MODES, ids=MODE_IDS)
@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_rig_every_mode_at_examples_and_random_poses(gl, name, mode_id, mode, solver):
    r = bundled(name).with_solver(**solver) if solver else bundled(name)
    assert run_matrix(gl, r, mode, np.random.default_rng(len(name) + len(mode_id))) >= 1 + RANDOM_POSES


def test_bundled_psd_moves_the_mesh(gl):
    """The readback at a bent example differs from the rest shape (so the matrix above compares real motion)."""
    r = bundled("arm")
    bent = assert_gpu_matches(gl, r, mode="psd", pose=r.example_pose(r.example_names[-1]))
    rest = r.deform(mode="ssd")
    assert np.abs(bent - rest).max() > 0.05 * np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))


# ---- sample models: every deforming mesh node, every mode --------------------------------------------------------
def deforming_nodes(scene) -> list[int]:
    """Mesh nodes that skin or morph (what a rig can deform)."""
    out = []
    for i, node in enumerate(scene.nodes):
        if node.mesh is None:
            continue
        primitives = scene.meshes[node.mesh].primitives
        if node.skin is not None or any(p.targets for p in primitives):
            out.append(i)
    return out


SAMPLE_NODES = [(p, n) for p in SAMPLES for n in deforming_nodes(load_rig(p).scene)]
SAMPLE_IDS = [f"{p.parent.name}/{p.name}#node{n}" for p, n in SAMPLE_NODES]
SYNTHETIC_SIGMA = 0.6  # normalised pose units: examples 0.5..1 apart overlap without being flat
SYNTHETIC_SCALE = 0.05  # corrective magnitude, fraction of the bounding-box diagonal


@functools.cache
def sample_rig(path, node: int) -> Rig:
    base = load_rig(path)
    return base if node == base.mesh_node else Rig(base.scene, None, node)


@functools.cache
def synthetic_psd_rig(path, node: int) -> Rig:
    """The sample with a small pose space: two abstract axes and, when skinned, a joint axis on a skin joint; one
    smooth synthetic corrective per example, appended to the mesh's own morph targets."""
    base = sample_rig(path, node)
    scene = base.scene
    geometry, warnings = collect_geometry(scene, node)
    g = geometry
    axes = [Axis("a", -1.0, 1.0, 0.0), Axis("b", -1.0, 1.0, 0.0)]
    poses = [{"a": 1.0}, {"b": -1.0}, {"a": 0.5, "b": 0.5}]
    if base.is_skinned:
        joints = scene.skins[base.skin_index].joints
        axes.append(Axis("bend", -90.0, 90.0, 0.0, joint=joints[min(1, len(joints) - 1)], rotation_axis=(0.0, 0.0, 1.0)))
        poses.append({"bend": 60.0})
    rng = np.random.default_rng(node + len(g.positions))
    extent = g.positions.max(axis=0) - g.positions.min(axis=0)
    diagonal = float(np.linalg.norm(extent)) or 1.0
    centred = (g.positions - g.positions.min(axis=0)) / np.maximum(extent, 1e-9)
    deltas = []
    for _ in poses:
        frequency, phase = rng.normal(size=(3, 3)) * 2.0, rng.uniform(0, 2 * np.pi, size=3)
        deltas.append(SYNTHETIC_SCALE * diagonal * np.sin(centred @ frequency + phase))
    deltas = np.asarray(deltas, np.float32)
    first = len(g.targets)
    geometry = dataclasses.replace(
        g, targets=np.concatenate([g.targets.reshape(first, *g.positions.shape), deltas]).astype(np.float32),
        target_normals=np.concatenate([g.normal_deltas().reshape(first, *g.positions.shape),
                                       derived_normal_deltas(g.positions, g.indices, deltas)]),
        target_names=list(g.target_names) + [f"synthetic_{k}" for k in range(len(poses))])
    examples = tuple(Example(f"e{k}", first + k, pose) for k, pose in enumerate(poses))
    pose_space = PoseSpace(node, tuple(axes), examples)
    rig = Rig(scene, pose_space, node, geometry=(geometry, warnings))
    return rig.with_solver(sigma=SYNTHETIC_SIGMA)


@pytest.mark.parametrize(("path", "node"), SAMPLE_NODES, ids=SAMPLE_IDS)
def test_sample_models_ssd_and_blend_at_animation_frames_and_random_weights(gl, path, node):
    r = sample_rig(path, node)
    rng = np.random.default_rng(3)
    checked = sum(run_matrix(gl, r, mode, rng) for mode in ("ssd", "blend"))
    assert checked >= 2


@pytest.mark.parametrize(("mode_id", "solver"), PSD_SOLVERS, ids=[s[0] for s in PSD_SOLVERS])
@pytest.mark.parametrize(("path", "node"), SAMPLE_NODES, ids=SAMPLE_IDS)
def test_sample_models_every_psd_solver_with_a_synthetic_pose_space(gl, path, node, mode_id, solver):
    r = synthetic_psd_rig(path, node).with_solver(**solver)
    assert run_matrix(gl, r, "psd", np.random.default_rng(node)) >= 1 + len(r.example_names) + RANDOM_POSES


# ---- an animation driving a pose-space joint axis ----------------------------------------------------------------
@pytest.fixture(scope="module")
def animated_chain(tmp_path_factory):
    from rig_factory import write_chain_rig
    from scipy.spatial.transform import Rotation

    path = tmp_path_factory.mktemp("chain") / "chain.glb"
    times = np.array([0.0, 1.0, 2.0])
    quats = Rotation.from_euler("z", [[0.0], [100.0], [40.0]], degrees=True).as_quat()
    write_chain_rig(path, rotation_animation=(2, times, quats))
    return load_rig(path)


@pytest.mark.parametrize(("mode_id", "mode", "solver"), MODES, ids=MODE_IDS)
def test_animation_frames_drive_the_pose_space(gl, animated_chain, mode_id, mode, solver):
    r = animated_chain.with_solver(**solver) if solver else animated_chain
    assert r.scene.animations, "the chain rig carries an animation"
    assert run_matrix(gl, r, mode, np.random.default_rng(11)) >= FRAMES_PER_ANIMATION
    if mode == "psd":  # the animated bend is read back as the pose, so the activations follow the animation
        a0 = r.frame_inputs(mode="psd", animation=0, time=0.0).activations
        a1 = r.frame_inputs(mode="psd", animation=0, time=1.0).activations
        assert np.abs(np.asarray(a0) - np.asarray(a1)).max() > 1e-3
