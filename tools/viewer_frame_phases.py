"""Where the viewer window's frame goes while one axis sweeps: hello_imgui's callbacks timestamped, per phase.

    xvfb-run -a python tools/viewer_frame_phases.py face --frames 150
    xvfb-run -a python tools/viewer_frame_phases.py arm --split --axis elbow
    xvfb-run -a python tools/viewer_frame_phases.py face --skip analysis,present   # a part switched off

Phases of one frame (medians over the frames after the first 20):

- ``gui``: new frame, the panels' Python and the 3-D view's draw call (on llvmpipe its vertex stage and triangle
  setup run here, on the calling thread);
- ``present``: copying the view onto the window (it waits for the view's rasterisation);
- ``imgui``: ImGui's draw calls;
- ``raster``: a ``ctx.finish()`` before the swap, so that rasterising the window (panels, the present's quad) shows
  on its own line instead of inside the swap;
- ``swap``: the swap.

``--skip`` replaces parts with nothing (``controls``, ``analysis``, ``log``, ``present``): the difference is what the
part costs, its rasterisation included. Unlike ``tools/viewer_frame_times.py`` it needs this checkout's viewer (its
callbacks), not an older one's. docs/performance.md ("Issue 19, fifth pass") shows what it found.
"""
import argparse
import statistics
import time

from viewer import paths
from viewer.app import panels
from viewer.app import viewport as viewport_module
from viewer.app.app import ViewerApp
from viewer.app.state import ViewerState
from viewer.io.rigs import load_rig

WARM = 20
PARTS = {"controls": (panels, "controls_panel"), "analysis": (panels, "analysis_panel"),
         "log": (panels, "log_panel"), "present": (viewport_module.Viewport, "present")}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("rig")
    p.add_argument("--split", action="store_true")
    p.add_argument("--axis")
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--size", default="1280x800")
    p.add_argument("--skip", default="", help="comma-separated parts to switch off: " + ", ".join(PARTS))
    a = p.parse_args()
    for name in filter(None, a.skip.split(",")):
        owner, attribute = PARTS[name]
        setattr(owner, attribute, lambda *args, **kwargs: None)
    stamps: list[tuple[str, float]] = []
    runner_params = ViewerApp._runner_params

    def instrumented(app):
        rp = runner_params(app)
        cb = rp.callbacks
        present, before_swap = cb.before_imgui_render, cb.before_swap

        def timed_present():
            stamps.append(("present", time.perf_counter()))
            present()
            stamps.append(("imgui", time.perf_counter()))

        def timed_swap():
            stamps.append(("raster", time.perf_counter()))
            before_swap()
            if app.ctx is not None:
                app.ctx.finish()
            stamps.append(("swap", time.perf_counter()))

        cb.pre_new_frame = lambda: stamps.append(("gui", time.perf_counter()))
        cb.before_imgui_render, cb.before_swap = timed_present, timed_swap
        cb.after_swap = lambda: stamps.append(("end", time.perf_counter()))
        return rp

    ViewerApp._runner_params = instrumented
    path = paths.resolve_rig(a.rig)
    rig = load_rig(path, whole_scene=True)
    state = ViewerState(rig, path)
    if a.split:
        state.set_split(True)
    axis = rig.pose_space.axis(a.axis or state.axes[0].name)

    def script(app, i):
        state.set_axis(axis.name, axis.min + (axis.max - axis.min) * ((i % 60) / 59.0))

    w, h = (int(x) for x in a.size.split("x"))
    app = ViewerApp(state, size=(w, h), frames=a.frames + WARM + 1, script=script)  # + 1: the last one's end
    app.deterministic = False  # a user's session: no waiting for the worker each frame
    app.run()
    frames, current = [], {}
    for name, t in stamps:
        if name == "gui":
            if "end" in current:
                frames.append((current, t))
            current = {}
        current[name] = t
    frames = frames[WARM:WARM + a.frames]
    order = ["gui", "present", "imgui", "raster", "swap", "end"]

    def median_ms(values):
        return 1000 * statistics.median(values)

    print(f"{a.rig}{' split' if a.split else ''}{' without ' + a.skip if a.skip else ''}: "
          f"{len(frames)} frames, median {median_ms([nxt - f['gui'] for f, nxt in frames]):.1f} ms")
    for first, second in zip(order, order[1:]):
        print(f"  {first:8s} {median_ms([f[second] - f[first] for f, _ in frames]):6.2f} ms")


if __name__ == "__main__":
    main()
