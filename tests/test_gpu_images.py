"""Images: GPU-deformed geometry against the same frame drawn from CPU-deformed positions through
shaders/passthrough.vert; the styles do what they say; reference images of deterministic scenes (regenerate with
``python tools/update_references.py``; a missing reference fails; on failure the actual, expected and amplified
diff images are written to tests/_failures/)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tool_modules import load_tool

from viewer import paths
from viewer.commands import imagediff
from viewer.core.camera import Camera
from viewer.io.rigs import load_rig
from viewer.core.shading import heat_ramp
from viewer.gpu.offscreen import render_image, render_positions_image
from viewer.io.images import load_png, save_png
from viewer.gpu.renderer import DrawStyle

pytestmark = pytest.mark.gl

# Image tolerance (docs/style.md, after Filament's renderdiff; viewer.commands.imagediff): a pixel fails when a channel differs
# by more than 5/255; at most 0.1 % of the pixels may fail (edge pixels where float32 rounding moves coverage samples).
CHANNEL_TOLERANCE = 5
FAILING_PIXEL_BUDGET = 0.001

REFERENCE_DIR = Path(__file__).resolve().parent / "data" / "reference"
FAILURE_DIR = Path(__file__).resolve().parent / "_failures"
SIZE = (160, 160)


TOOL = load_tool("update_references")  # the reference scenes, loaded once


def compare_images(actual: np.ndarray, expected: np.ndarray, name: str) -> None:
    """Assert the two-knob tolerance; write actual, expected and an amplified diff on failure."""
    result = imagediff.compare_images(actual, expected, threshold=CHANNEL_TOLERANCE,
                                      max_fraction=FAILING_PIXEL_BUDGET)
    if not result.matches:
        save_png(FAILURE_DIR / f"{name}_actual.png", actual)
        save_png(FAILURE_DIR / f"{name}_expected.png", expected)
        save_png(FAILURE_DIR / f"{name}_diff.png", imagediff.diff_image(actual, expected))
        pytest.fail(f"{name}: {result.describe()}; images in {FAILURE_DIR}")


@pytest.fixture(scope="module")
def arm():
    return load_rig(paths.bundled_rig("arm"))


def arm_frame(arm, elbow=120.0):
    static = arm.static_inputs("psd")
    frame = arm.frame_inputs({"elbow": elbow, "twist": 30.0}, mode="psd")
    return static, frame


def arm_camera(arm):
    positions = arm.deform({"elbow": 120.0, "twist": 30.0}, mode="psd")
    return Camera.framing(positions.min(axis=0), positions.max(axis=0), azimuth_deg=25.0, elevation_deg=15.0)


@pytest.mark.parametrize("style", [DrawStyle(), DrawStyle(heatmap=True, heatmap_scale=0.05),
                                   DrawStyle(wireframe=True), DrawStyle(lighting="headlight")],
                         ids=["studio", "heatmap", "wireframe", "headlight"])
def test_gpu_frame_equals_cpu_deformed_frame(gl, arm, style):
    static, frame = arm_frame(arm)
    camera = arm_camera(arm)
    gpu = render_image(gl, static, frame, camera, SIZE, style=style)
    positions, normals = arm.deform_with_normals({"elbow": 120.0, "twist": 30.0}, mode="psd")
    displacement = np.linalg.norm(arm.corrective({"elbow": 120.0, "twist": 30.0}, mode="psd"), axis=1)
    cpu = render_positions_image(gl, positions, normals, static.indices, camera, SIZE, displacement=displacement,
                                 base_color=static.base_color, style=style)
    assert (gpu[..., :3] != gpu[0, 0, :3]).any(axis=2).mean() > 0.05, "the arm covers part of the image"
    compare_images(gpu, cpu, f"gpu_vs_cpu_{style.lighting}_{style.heatmap}_{style.wireframe}")


def test_styles_do_what_they_say(gl, arm):
    static, frame = arm_frame(arm)
    camera = arm_camera(arm)
    background = (0.25, 0.5, 0.75)
    plain = render_image(gl, static, frame, camera, SIZE, style=DrawStyle(background=background))
    np.testing.assert_allclose(plain[0, 0, :3], np.round(np.array(background) * 255), atol=1)
    covered = (plain[..., :3] != plain[0, 0, :3]).any(axis=2)
    wire = render_image(gl, static, frame, camera, SIZE, style=DrawStyle(wireframe=True, background=background))
    darker = (wire[..., :3].astype(int).sum(axis=2) < plain[..., :3].astype(int).sum(axis=2) - 30) & covered
    assert darker.mean() > 0.02, "wireframe draws dark edges over the surface"
    heat = render_image(gl, static, frame, camera, SIZE, style=DrawStyle(heatmap=True, background=background))
    # The ramp's top is red, its bottom blue: both ends appear (large and no displacement on the arm).
    pixels = heat[covered][:, :3].astype(int)
    assert (pixels[:, 2] > pixels[:, 0] + 40).mean() > 0.1 and (pixels[:, 0] > pixels[:, 2] + 40).mean() > 0.005
    np.testing.assert_allclose(heat_ramp([0.0, 1.0]), [[0.05, 0.05, 0.35], [0.85, 0.10, 0.05]])


def test_lighting_depends_on_the_normal(gl):
    """A flat quad facing the camera is brighter than the same quad turned 75 degrees away (Lambert), and its
    back face (reversed winding, normal pointing away) is lit like the front (two-sided)."""
    quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    indices = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    camera = Camera(0.0, 0.0, 4.0, np.zeros(3))
    brightness = {}
    for name, normal in {"facing": [0, 0, 1], "turned": [np.sin(1.3), 0, np.cos(1.3)], "back": [0, 0, -1]}.items():
        normals = np.tile(np.asarray(normal, np.float32), (4, 1))
        winding = indices[:, ::-1] if name == "back" else indices
        image = render_positions_image(gl, quad, normals, winding, camera, (64, 64),
                                       style=DrawStyle(lighting="headlight"))
        brightness[name] = float(image[32, 32, :3].astype(int).sum())
    assert brightness["facing"] > brightness["turned"] + 60
    assert abs(brightness["back"] - brightness["facing"]) < 3


REFERENCE_SCENES = list(TOOL.scenes())


@pytest.mark.parametrize("name", REFERENCE_SCENES)
def test_reference_images(gl, name):
    if "llvmpipe" not in gl.info["GL_RENDERER"]:
        pytest.skip(f"references are llvmpipe renderings; this renderer is {gl.info['GL_RENDERER']}")
    path = REFERENCE_DIR / f"{name}.png"
    actual = TOOL.render_scene(gl, name)
    if not path.exists():
        save_png(FAILURE_DIR / f"{name}_actual.png", actual)
        pytest.fail(f"reference {path} is missing; run python tools/update_references.py {name} after checking "
                    f"{FAILURE_DIR / (name + '_actual.png')}")
    compare_images(actual, load_png(path), name)
