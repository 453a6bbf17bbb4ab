"""Regenerate the reference images of tests/test_gpu_images.py.

    python tools/update_references.py            # every scene
    python tools/update_references.py arm_psd_90 # some scenes

Run it only after checking that a change in the pictures is intended (look at tests/_failures/ first); commit the
PNGs under tests/data/reference/. The references are rendered with Mesa llvmpipe through EGL; the test skips on
other renderers, whose rasterisation differs by more than its tolerance.

The scenes are deterministic: bundled rigs, fixed poses, fixed cameras, 4x MSAA.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from viewer import paths  # noqa: E402
from viewer.core.camera import Camera  # noqa: E402
from viewer.io.rigs import load_rig  # noqa: E402

REFERENCE_DIR = REPO / "tests" / "data" / "reference"
SIZE = (192, 192)
FACE_EMOTIONS = ("anger", "disgust", "fear", "joy", "sadness", "surprise")


def scenes() -> dict[str, dict]:
    """name -> dict(rig, mode, pose or example, camera angles)."""
    out = {}
    for angle in (0, 90, 135):
        for mode in ("ssd", "psd"):
            out[f"arm_{mode}_{angle}"] = dict(rig="arm", mode=mode, pose={"elbow": float(angle)}, azimuth=20.0,
                                              elevation=12.0, heatmap=False)
    out["arm_psd_135_heatmap"] = dict(rig="arm", mode="psd", pose={"elbow": 135.0}, azimuth=20.0, elevation=12.0,
                                      heatmap=True)
    for emotion in FACE_EMOTIONS:
        out[f"face_{emotion}"] = dict(rig="face", mode="psd", example=emotion, azimuth=0.0, elevation=0.0,
                                      heatmap=False)
    # a textured sample (its uv_texture.jpg tinted by two material colours), at the file's morph weights
    out["morph_primitives_textured"] = dict(rig="samples/MorphPrimitivesTest/glTF-Binary/MorphPrimitivesTest.glb",
                                            mode="blend", pose={}, azimuth=0.0, elevation=55.0, heatmap=False)
    return out


def _load(rig_name: str):
    """A bundled rig by name, or a file under assets/ by its relative path."""
    if "/" in rig_name:
        return load_rig(str(paths.assets_dir() / rig_name), whole_scene=True)
    return load_rig(paths.bundled_rig(rig_name))


_RIGS: dict = {}
_BOUNDS: dict = {}


def _bounds(rig_name: str):
    """World-space bounds of the rig over every pose its scenes use (one camera per rig, so poses compare)."""
    if rig_name not in _BOUNDS:
        rig = _RIGS[rig_name]
        points = []
        for scene in scenes().values():
            if scene["rig"] == rig_name:
                pose = rig.example_pose(scene["example"]) if "example" in scene else scene["pose"]
                points.append(rig.deform(pose or None, mode=scene["mode"]))
        points = np.concatenate(points)
        _BOUNDS[rig_name] = points.min(axis=0), points.max(axis=0)
    return _BOUNDS[rig_name]


def render_scene(ctx, name: str):
    """The ``(H, W, 4) uint8`` image of scene ``name``."""
    from viewer.gpu.offscreen import render_image
    from viewer.gpu.renderer import DrawStyle

    scene = scenes()[name]
    if scene["rig"] not in _RIGS:
        _RIGS[scene["rig"]] = _load(scene["rig"])
    rig = _RIGS[scene["rig"]]
    pose = rig.example_pose(scene["example"]) if "example" in scene else scene["pose"]
    lo, hi = _bounds(scene["rig"])
    camera = Camera.framing(lo, hi, azimuth_deg=scene["azimuth"], elevation_deg=scene["elevation"])
    style = DrawStyle(heatmap=scene["heatmap"])
    return render_image(ctx, rig.static_inputs(scene["mode"]), rig.frame_inputs(pose or None, mode=scene["mode"]),
                        camera, SIZE, style=style)


def main(argv: list[str]) -> int:
    from viewer.gpu.context import create_headless_context
    from viewer.io.images import save_png

    names = argv or list(scenes())
    unknown = [n for n in names if n not in scenes()]
    if unknown:
        print(f"unknown scene(s) {', '.join(unknown)}; known: {', '.join(scenes())}", file=sys.stderr)
        return 2
    ctx = create_headless_context()
    print(f"renderer: {ctx.info['GL_RENDERER']}")
    for name in names:
        path = REFERENCE_DIR / f"{name}.png"
        save_png(path, render_scene(ctx, name))
        print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
