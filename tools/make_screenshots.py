"""Regenerate the viewer screenshots of the README and docs/viewer.md (needs a display: run under Xvfb).

    xvfb-run -a -s "-screen 0 1920x1080x24" python tools/make_screenshots.py [--arm] [--robot]

Each image is a 1280x800 (the sculpt one 1280x1000) ``psd view`` window driven through the same state methods the widgets call:
- docs/images/viewer_arm.png: the arm at elbow 110°, split view SSD | PSD, activation bars and sweep, the camera fitted to that pose;
- docs/images/viewer_face.png: the face between joy and surprise on the valence x arousal pad;
- docs/images/viewer_robot.png (``--robot``): the robot paused in its Walking clip at 0.32 s, split SSD | PSD (what
  ``psd view robot --animation Walking --time 0.32 --split`` opens on);
- docs/images/viewer_sculpt.png (``--sculpt``): the README workflow's RiggedFigure rig (tools/rigger_workflow.sh,
  run into a temporary folder) at knee 100°, split SSD | PSD, the Skeleton section turning the right arm and the
  Sculpt section open.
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


def shoot(rig_name: str, out: Path, setup, size: tuple[int, int] = SIZE) -> None:
    """Open ``rig_name`` (a bundled rig or a path), apply ``setup(state)``, fit the camera to the mesh as posed,
    save the window."""
    path = str(paths.bundled_rig(rig_name)) if not Path(rig_name).suffix else rig_name
    state = ViewerState(load_rig(path, whole_scene=True), path)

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

    ViewerApp(state, size=size, script=script).run()
    print(f"wrote {out}")


def _arm(state: ViewerState) -> None:
    state.set_split(True)
    state.set_axis("elbow", 110.0)


def _face(state: ViewerState) -> None:
    state.set_axis("valence", 0.62)
    state.set_axis("arousal", 0.6)


def _robot(state: ViewerState) -> None:
    state.set_split(True)
    state.set_animation(state.animation_names().index("Walking"))
    state.set_time(0.32)
    state.play(False)


def _sculpt(state: ViewerState) -> None:
    state.open_sections = {"Skeleton", "Sculpt"}
    state.closed_sections = {"Examples", "Compare", "Tune solver", "Animation", "View"}
    state.set_split(True)
    state.set_axis("knee_L", 100.0)
    arm = next(i for i, _, name in state.joint_tree() if name == "arm_joint_R_1")
    state.select_joint(arm)
    state.set_joint_rotation(arm, (0.0, 0.0, -50.0))
    state.sculpting.example_name = "knee_100"
    state.sculpting.sculpt_path = str(Path(state.path).with_name("knee_100_sculpt.obj"))


def main(argv: list[str]) -> int:
    images = ROOT / "docs" / "images"
    if "--sculpt" in argv:
        import subprocess
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix="psd-workflow-"))
        subprocess.run(["bash", str(ROOT / "tools" / "rigger_workflow.sh"), str(folder)], check=True,
                       stdout=subprocess.DEVNULL)
        shoot(str(folder / "figure.glb"), images / "viewer_sculpt.png", _sculpt, size=(1280, 1000))
        return 0
    if "--arm" in argv:
        shoot("arm", images / "viewer_arm.png", _arm)
    if "--robot" in argv:
        shoot("robot", images / "viewer_robot.png", _robot)
    shoot("face", images / "viewer_face.png", _face)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
