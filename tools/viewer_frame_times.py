"""Frame times of the whole viewer window while one axis sweeps its range (a user dragging its slider).

    xvfb-run -a python tools/viewer_frame_times.py face --frames 200
    xvfb-run -a python tools/viewer_frame_times.py arm --split --frames 200
    PYTHONPATH=/path/to/an/older/checkout xvfb-run -a python tools/viewer_frame_times.py face   # a baseline

It drives the window through ``ViewerApp``'s script hook only, which older checkouts have too, so the same
measurement runs against both sides of a change (``psd view --frames N --sweep AXIS`` is the product's own). The
first 10 frames (shader compilation, the first solve) are not counted.
"""
import argparse
import statistics
import time
p = argparse.ArgumentParser()
p.add_argument("rig"); p.add_argument("--split", action="store_true"); p.add_argument("--frames", type=int, default=120)
p.add_argument("--axis"); p.add_argument("--size", default="1280x800")
a = p.parse_args()
try:
    from viewer.io.rigs import load_rig
except ImportError:
    from viewer.core.rig import load_rig
from viewer import paths
from viewer.app.state import ViewerState
from viewer.app.app import ViewerApp
# paths.resolve_rig is the one resolver; a baseline checkout older than it (PYTHONPATH=...) resolves as it did then
path = paths.resolve_rig(a.rig) if hasattr(paths, "resolve_rig") else str(paths.bundled_rig(a.rig)) \
    if a.rig in ("arm", "face") else a.rig
rig = load_rig(path, whole_scene=True)
state = ViewerState(rig, path)
if a.split: state.set_split(True)
axis = a.axis or state.axes[0].name
ax = rig.pose_space.axis(axis)
stamps = []
WARM = 10
def script(app, i):
    stamps.append(time.perf_counter())
    t = (i % 60) / 59.0
    state.set_axis(axis, ax.min + (ax.max - ax.min) * t)
w, h = (int(x) for x in a.size.split("x"))
app = ViewerApp(state, size=(w, h), frames=a.frames + WARM, script=script)
app.deterministic = False  # a user's session: no waiting for the worker each frame
app.run()
d = [1000 * (b - a_) for a_, b in zip(stamps[WARM:], stamps[WARM + 1:])]
d.sort()
print(f"{a.rig}{' split' if a.split else ''}: median {statistics.median(d):.1f} ms, p95 {d[int(0.95 * (len(d) - 1))]:.1f} ms over {len(d)} frames")
