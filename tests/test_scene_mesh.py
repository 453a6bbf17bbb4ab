"""Whole-scene preview: every mesh node merged into one palette-skinned mesh deforms exactly as each node alone."""

from __future__ import annotations

import numpy as np
import pytest

from viewer import paths
from viewer.core.rig import Rig
from viewer.io.rigs import load_rig

SAMPLES = paths.assets_dir() / "samples"
#: Merged and single-node paths do the same float32 arithmetic in a different grouping: agreement to ~1e-6 relative.
RELATIVE_ATOL = 1e-6


@pytest.mark.parametrize("path, animation, time", [
    (SAMPLES / "RobotExpressive" / "RobotExpressive.glb", 10, 0.4),
    (SAMPLES / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb", 0, 0.6),
    (SAMPLES / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb", None, 0.0),
], ids=lambda p: getattr(p, "stem", str(p)))
def test_merged_scene_equals_each_node_alone(path, animation, time):
    whole = load_rig(path, whole_scene=True)
    assert whole.whole_scene and whole.parts.nodes
    merged = whole.deform(animation=animation, time=time)
    scale = float(np.abs(merged).max())
    for node, vs in zip(whole.parts.nodes, whole.parts.vertex_slices):
        single = Rig(whole.scene, None, node)
        np.testing.assert_allclose(merged[vs], single.deform(animation=animation, time=time),
                                   atol=RELATIVE_ATOL * scale, err_msg=f"node {node}")


def test_robot_is_whole():
    whole = load_rig(SAMPLES / "RobotExpressive" / "RobotExpressive.glb", whole_scene=True)
    assert whole.vertex_count == 7214 and len(whole.parts.nodes) == 14  # assets/CREDITS.md: 14 meshes, 7214 vertices
    head = whole.parts.nodes.index(next(n for n in whole.parts.nodes if whole.scene.nodes[n].name == "Head"))
    names = whole.geometry.target_names[whole.parts.target_slices[head]]
    assert [n.split("/")[-1] for n in names] == ["Angry", "Surprised", "Sad"]
    # Blend weights address each node's own targets: one-hot on the head's "Surprised" moves only head vertices.
    w = np.zeros(len(whole.geometry.targets))
    w[whole.parts.target_slices[head].start + 1] = 1.0
    moved = np.abs(whole.deform(mode="blend", weights=w) - whole.deform(mode="blend")).max(axis=1) > 0
    hs = whole.parts.vertex_slices[head]
    assert moved[hs].any() and not moved[:hs.start].any() and not moved[hs.stop:].any()


def test_rigs_ignore_whole_scene():
    rig = load_rig(paths.bundled_rig("arm"), whole_scene=True)
    assert not rig.whole_scene and rig.palette is None


def test_gpu_draws_the_merged_scene_as_the_cpu_computes_it(gl):
    from viewer.core.geometry import bbox_diagonal
    from viewer.gpu.readback import deform_gpu

    whole = load_rig(SAMPLES / "RobotExpressive" / "RobotExpressive.glb", whole_scene=True)
    cpu = whole.deform(animation=6, time=0.5)
    gpu = deform_gpu(whole, animation=6, time=0.5, ctx=gl)
    assert np.abs(gpu - cpu).max() <= 1e-5 * bbox_diagonal(cpu)  # the GPU readback tolerance of docs/gpu.md
