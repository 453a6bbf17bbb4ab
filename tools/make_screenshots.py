"""Regenerate the viewer screenshots of the README and docs/viewer.md (needs a display: run under Xvfb).

    xvfb-run -a -s "-screen 0 1920x1080x24" python tools/make_screenshots.py [--arm]

Each image is a 1280x800 ``psd view`` window driven through the same state methods the widgets call:
- docs/images/viewer_arm.png: the arm at elbow 110°, split view SSD | PSD, activation bars and sweep, the camera fitted to that pose;
- docs/images/viewer_face.png: the face between joy and surprise on the valence x arousal pad.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from viewer import paths  # noqa: E402
from viewer.app.app import ViewerApp  # noqa: E402
from viewer.app.state import ViewerState  # noqa: E402
from viewer.core.camera import fit_camera  # noqa: E402
from viewer.io.rigs import load_rig  # noqa: E402

SIZE = (1280, 800)
SETTLE_FRAMES = 6  # frames after the last change: the worker thread's analysis and the plots catch up


def shoot(rig_name: str, out: Path, setup) -> None:
    """Open ``rig_name``, apply ``setup(state)``, fit the camera to the mesh as posed, save the window."""
    path = str(paths.bundled_rig(rig_name))
    state = ViewerState(load_rig(path), path)

    def script(app: ViewerApp, frame: int) -> None:
        if frame == 1:
            setup(app.state)
        elif frame == 2:
            app.state.wait_idle()  # the solve lands on the next poll, and a new solve re-frames the view once
        elif frame == 4:  # fit this pose, not every example pose as the F key does (the bent arm would be small)
            s = app.state
            s.camera = fit_camera(s.base_rig.deform(s.effective_pose(), mode="psd"), aspect=s.viewport_aspect)
        elif frame == 4 + SETTLE_FRAMES:
            app.state.request_screenshot(str(out))
        elif frame == 6 + SETTLE_FRAMES:
            app.exit()

    ViewerApp(state, size=SIZE, script=script).run()
    print(f"wrote {out}")


def _arm(state: ViewerState) -> None:
    state.set_split(True)
    state.set_axis("elbow", 110.0)


def _face(state: ViewerState) -> None:
    state.set_axis("valence", 0.62)
    state.set_axis("arousal", 0.6)


def main(argv: list[str]) -> int:
    images = ROOT / "docs" / "images"
    if "--arm" in argv:
        shoot("arm", images / "viewer_arm.png", _arm)
    shoot("face", images / "viewer_face.png", _face)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
