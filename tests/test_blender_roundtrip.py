"""A rig through Blender, with Blender itself (issue 18): ``bpy`` from PyPI (Blender as a Python module) runs its own
glTF and OBJ importers and exporters in a child process, as an artist would use them.

- ``psd export``'s correctives arrive in Blender as shape keys named after the targets, and the baked weights as
  their animation, key for key;
- Blender's glTF export (its defaults plus "Custom Properties") keeps the geometry, and the file is still a rig that
  reproduces its examples (psd reads the pose space from the scene's extras, which Blender keeps);
- an OBJ sculpt exported Z-up (Blender's "Forward Y, Up Z") is refused in one line naming the axes; one exported
  with Blender's defaults is accepted.

The Python that has ``bpy`` is this one, or the one ``PSD_BPY_PYTHON`` names (bpy pins its own numpy: a virtual
environment of its own keeps the project's); without one the tests are skipped with the reason.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from three.harness import (
    BEND_CLIP,
    add_bend_clip,
    authored_figure,
    diagonal,
    largest_distance,
    psd,
    psd_pose,
)

from viewer.commands.main import main
from viewer.io.gltf_document import GltfDocument
from viewer.io.rigs import load_rig

pytestmark = pytest.mark.slow

#: Blender writes float32 positions it computed through its own matrices: a few float32 steps of the mesh's size.
GEOMETRY_BOUND = 1e-6

BLENDER = r'''
import json, sys
import bpy
job = json.loads(sys.argv[-1])
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=job["glb"])
out = {"scene_fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base, "shape_keys": {}, "curves": {}}
for o in bpy.data.objects:
    if o.type == "MESH" and o.data.shape_keys:
        out["shape_keys"][o.name] = [k.name for k in o.data.shape_keys.key_blocks]
for action in bpy.data.actions:
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for f in bag.fcurves:
                    if "key_blocks" in f.data_path:
                        out["curves"][action.name + " " + f.data_path] = [list(k.co) for k in f.keyframe_points]
if job.get("export_glb"):
    bpy.ops.export_scene.gltf(filepath=job["export_glb"], export_format="GLB", export_extras=True)
if job.get("export_obj"):
    mesh = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys][0]
    bpy.ops.object.select_all(action="DESELECT")
    mesh.select_set(True)
    bpy.context.view_layer.objects.active = mesh
    for path, up in job["export_obj"]:
        options = {} if up == "default" else {"forward_axis": "Y", "up_axis": "Z"}
        bpy.ops.wm.obj_export(filepath=path, export_selected_objects=True, export_uv=False, export_normals=False,
                              export_materials=False, apply_modifiers=False, **options)
print("PSD-JSON " + json.dumps(out))
'''


def bpy_python() -> str:
    """A Python interpreter that imports bpy, or a skip saying how to get one."""
    for candidate in filter(None, [os.environ.get("PSD_BPY_PYTHON"), sys.executable]):
        if shutil.which(candidate) or os.path.isfile(candidate):
            probe = subprocess.run([candidate, "-c", "import bpy"], capture_output=True, timeout=120)
            if probe.returncode == 0:
                return candidate
    pytest.skip("bpy (Blender as a Python module: pip install bpy, in a virtual environment of its own) is not "
                "installed here; set PSD_BPY_PYTHON to a Python that has it")


@pytest.fixture(scope="module")
def python() -> str:
    return bpy_python()


def blender(tmp_path, **job) -> dict:
    """Run the Blender script on ``job``; what it reports."""
    script = tmp_path / "blender_job.py"
    script.write_text(BLENDER)
    result = subprocess.run([bpy_python(), str(script), json.dumps({k: str(v) if not isinstance(v, list) else v
                                                                    for k, v in job.items()})],
                            capture_output=True, text=True, timeout=600)
    lines = [ln for ln in result.stdout.splitlines() if ln.startswith("PSD-JSON ")]
    assert result.returncode == 0 and lines, (result.returncode, result.stderr[-3000:])
    return json.loads(lines[-1][len("PSD-JSON "):])


@pytest.fixture(scope="module")
def figure(python, tmp_path_factory):
    folder = tmp_path_factory.mktemp("blender")
    return add_bend_clip(authored_figure(folder / "figure"), folder / "figure_bend.glb")


def test_the_baked_correctives_arrive_as_shape_keys_with_their_animation(figure, tmp_path):
    baked = tmp_path / "baked.glb"
    psd("export", figure, "-o", baked, "--animation", BEND_CLIP)
    report = blender(tmp_path, glb=baked)
    rig = load_rig(str(baked))
    names = rig.scene.meshes[rig.scene.nodes[rig.mesh_node].mesh].target_names
    assert list(report["shape_keys"].values()) == [["Basis", *names]]
    doc = GltfDocument(baked)
    anim = next(a for a in doc.doc["animations"] if a.get("name") == BEND_CLIP)
    channel = next(c for c in anim["channels"] if c["target"]["path"] == "weights")
    sampler = anim["samplers"][channel["sampler"]]
    times, weights = doc.read_floats(sampler["input"])[:, 0], doc.read_floats(sampler["output"]).reshape(-1, len(names))
    for t, name in enumerate(names):
        keys = np.array(report["curves"][f'{BEND_CLIP} key_blocks["{name}"].value'])
        assert np.allclose(keys[:, 0], times * report["scene_fps"], atol=1e-4)  # frames, at Blender's frame rate
        assert np.allclose(keys[:, 1], weights[:, t], atol=1e-6)


def test_blender_keeps_the_geometry(figure, tmp_path):
    out = tmp_path / "from_blender.glb"
    blender(tmp_path, glb=figure, export_glb=out)
    want = psd_pose(figure, tmp_path / "a", "--mode", "ssd")
    got = psd_pose(out, tmp_path / "b", "--mode", "ssd")
    assert got.shape == want.shape
    assert largest_distance(got, want) <= GEOMETRY_BOUND * diagonal(want)


def test_a_rig_exported_by_blender_is_still_a_rig(figure, tmp_path, capsys):
    out = tmp_path / "from_blender.glb"
    blender(tmp_path, glb=figure, export_glb=out)
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert "pose space: none" not in capsys.readouterr().out
    want = psd_pose(figure, tmp_path / "a", "--example", "knee_100")
    got = psd_pose(out, tmp_path / "b", "--example", "knee_100")
    assert largest_distance(got, want) <= GEOMETRY_BOUND * diagonal(want)


def test_sculpts_exported_z_up_are_refused_and_y_up_accepted(figure, tmp_path, capsys):
    rig = tmp_path / "figure.glb"
    shutil.copyfile(figure, rig)
    z_up, y_up = tmp_path / "z_up.obj", tmp_path / "y_up.obj"
    blender(tmp_path, glb=figure, export_obj=[[str(z_up), "z"], [str(y_up), "default"]])
    capsys.readouterr()
    assert main(["example", "add", str(rig), "rest_z", "--pose", "knee_L=0", "--sculpt", str(z_up)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Up Z" in err, err
    # the mesh at rest, exported with Blender's defaults: it is PSD at the default pose already
    assert main(["example", "add", str(rig), "rest_y", "--pose", "knee_L=0", "--sculpt", str(y_up)]) == 0
