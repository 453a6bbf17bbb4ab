"""The browser demo (``runtimes/three/demo.html``) in a real browser: headless Chromium opens it from a local HTTP
server on 127.0.0.1, at a fixed pose and camera; its screenshot's silhouette (the alpha channel: the page is
transparent where nothing is drawn) must agree with ``psd render``'s of the same pose and camera (everything not the
background colour) on at least 99 % of the pixels, and the page must say nothing at error level on its console.
"""

from __future__ import annotations

import io
import urllib.parse

import numpy as np
import pytest
from PIL import Image
from three.browser import Browser, Server
from three.harness import ROOT, THREE, psd_pose

from viewer.commands.main import main

#: The share of pixels whose silhouettes must agree (the issue's bound): the two rasterisers antialias the edges
#: differently, so a pixel of the outline may fall either way.
AGREEMENT = 0.99
#: psd render's pixels farther than this (8-bit, any channel) from its clear colour are the mesh; the browser's,
#: alpha at least half.
BACKGROUND_DISTANCE = 12
SIZE = (480, 360)


def psd_render(folder, rig: str, pose: dict, camera: str, target: str):
    out = folder / "psd_render.png"
    argv = ["render", rig, *sum((["--pose", f"{k}={v}"] for k, v in pose.items()), []), "--camera", camera,
            "--target", target, "--size", f"{SIZE[0]}x{SIZE[1]}", "--out", str(out)]
    if main(argv) != 0:
        pytest.skip("psd render could not draw here (no OpenGL through EGL): nothing to compare the browser with")
    return np.asarray(Image.open(out).convert("RGBA"))


def demo_screenshot(folder, rig_url: str, pose: dict, camera: str, target: str) -> tuple[np.ndarray, list[str]]:
    if not THREE.exists():
        pytest.fail("three.js is not installed: run scripts/setup.sh (npm ci --prefix runtimes/three)", pytrace=False)
    query = urllib.parse.urlencode({"rig": rig_url, "pose": ",".join(f"{k}:{v}" for k, v in pose.items()),
                                    "camera": camera, "target": target, "size": f"{SIZE[0]}x{SIZE[1]}",
                                    "transparent": "1"})
    with Server(ROOT) as server, Browser(folder / "profile", width=SIZE[0], height=SIZE[1]) as browser:
        browser.open(f"{server.url}/runtimes/three/demo.html?{query}")
        png = browser.screenshot()
        said = browser.console + [f"404: {path}" for path in server.missing]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA")), said


@pytest.mark.slow
@pytest.mark.parametrize("rig,pose,camera", [
    ("arm", {"elbow": 120, "twist": 45}, "30,15,1.2"),
    ("face", {"valence": 0.7, "arousal": 0.5}, "-25,5,0"),
])
def test_the_demo_draws_what_psd_render_draws(rig, pose, camera, tmp_path):
    positions = psd_pose(rig, tmp_path, *sum((["--pose", f"{k}={v}"] for k, v in pose.items()), []))
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    target = ",".join(f"{x:.9g}" for x in 0.5 * (lo + hi))
    az, el, distance = camera.split(",")
    if float(distance) == 0:  # a distance that frames the mesh: 1.6 bounding-box diagonals
        camera = f"{az},{el},{1.6 * float(np.linalg.norm(hi - lo)):.9g}"
    reference = psd_render(tmp_path, rig, pose, camera, target)
    shot, said = demo_screenshot(tmp_path, f"/assets/rigs/{rig}.glb", pose, camera, target)
    assert shot.shape == reference.shape
    background = reference[0, 0, :3].astype(int)
    theirs = np.abs(reference[:, :, :3].astype(int) - background).max(axis=-1) > BACKGROUND_DISTANCE
    ours = shot[:, :, 3] >= 128
    assert 0.01 < ours.mean() < 0.9, "the demo drew no mesh (or only mesh)"
    agreement = float(np.mean(theirs == ours))
    assert agreement >= AGREEMENT, f"{rig}: the silhouettes agree on {agreement:.2%} of the pixels"
    assert said == [], said
