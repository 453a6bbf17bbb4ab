"""How long the viewer's live link takes from a sculpt's save to its new shape on the screen, on a large rig.

    python tools/live_link_time.py RIG.glb [--example NAME] [--saves 3] [--vertices 1000000 --examples 128]

Without RIG.glb a synthetic rig of ``--vertices`` x ``--examples`` is written to a temporary folder first
(``viewer.io.synthetic``, the psd bench rig). The viewer opens the rig in a window (run it under ``xvfb-run`` where
there is no display) and waits for the normal deltas of its correctives; the example's sculpt file is then linked as
the Sculpt panel links it (imported into the example by an edit and a reload, then watched) and saved ``--saves``
times as an artist would: the posed mesh with a brush stroke (``tools/stand_in_artist.py``'s formula), stronger
each time, each save once the previous one is on the screen. It prints, per save, when the viewer had the new
corrective (its log line) and when the first frame showing it was drawn, both after the save, and the peak
resident memory; the rig file is written behind by the viewer (docs/performance.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from viewer.app import viewport as viewport_module  # noqa: E402
from viewer.app.app import ViewerApp  # noqa: E402
from viewer.app.sculpting import LiveLink, _stamp  # noqa: E402
from viewer.app.state import ViewerState  # noqa: E402
from viewer.authoring.examples import write_posed_obj  # noqa: E402
from viewer.io.rigs import load_rig  # noqa: E402


def brush(points: np.ndarray, centre: np.ndarray, radius: float, push: np.ndarray) -> np.ndarray:
    """``tools/stand_in_artist.py``'s stroke: the vertices near ``centre`` pushed along ``push``, Gaussian falloff."""
    w = np.exp(-((points - centre) ** 2).sum(axis=1) / radius ** 2)
    return points + w[:, None] * push


def peak_gib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 2**20


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rig", nargs="?")
    p.add_argument("--example", default=None, help="the example to sculpt (default: the middle one)")
    p.add_argument("--saves", type=int, default=3)
    p.add_argument("--vertices", type=int, default=1_000_000)
    p.add_argument("--examples", type=int, default=128)
    a = p.parse_args(argv)
    folder = tempfile.mkdtemp(prefix="psd-live-")
    path = a.rig
    if path is None:
        from viewer.io.synthetic import write_synthetic_rig

        path = os.path.join(folder, "rig.glb")
        write_synthetic_rig(path, a.vertices, a.examples)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), path)
    rig = state.base_rig
    example = a.example or rig.example_names[len(rig.example_names) // 2]
    pose = rig.example_pose(example)
    state.pose = dict(pose)
    posed = rig.deform(pose).astype(np.float64)
    sculpt = os.path.join(folder, f"{example}.obj")
    write_posed_obj(sculpt, rig, posed, "psd")
    centre = posed[len(posed) // 2]
    radius = 0.03 * float(np.linalg.norm(np.ptp(posed, axis=0)))
    saves: list[dict] = []
    printed: set[str] = set()
    render = viewport_module.Viewport.render

    def timed_render(view, st, *args, **kwargs):
        texture = render(view, st, *args, **kwargs)
        last = saves[-1] if saves else None
        if last is not None and "drawn" not in last and st.content_version > last["version"]:
            view.ctx.finish()
            last["drawn"] = time.perf_counter() - last["at"]
        return texture

    viewport_module.Viewport.render = timed_render
    link = LiveLink(example, sculpt, pose, "posed", None)
    linked: list[int] = []  # the frame the link was made at
    imported: list[bool] = []

    def step(app: ViewerApp) -> None:
        for _level, text in state.messages:
            if text not in printed and ("re-imported" in text or "derived the normal" in text or "wrote" in text
                                        or "failed" in text):
                printed.add(text)
                print(f"  viewer: {text}", flush=True)
                if "re-imported" in text and saves and "corrective" not in saves[-1]:
                    saves[-1]["corrective"] = time.perf_counter() - saves[-1]["at"]
        if not imported and state.base_rig.geometry.normals_known:  # once the correctives' normals are derived
            # The link as the Sculpt panel makes it: the sculpt imported into the example by an edit and a reload
            # (what "add example" does, here replacing the example's own), watched from then on.
            link.stamp = _stamp(sculpt)
            state.sculpting._import(link, replace=True, live=True)
            imported.append(True)
        if not linked and link.imports and state.base_rig.geometry.normals_known and not state.worker.busy:
            linked.append(app.frame_index)
            compared = "the next save is compared with the imported sculpt" if link.baseline else "no baseline"
            print(f"  linked: {compared}", flush=True)
        ready = bool(linked) and app.frame_index > linked[0] + 2
        if ready and len(saves) < a.saves and (not saves or "drawn" in saves[-1]):
            shape = brush(posed, centre, radius, np.array([0.0, 0.3, 0.15]) * radius * (len(saves) + 1))
            np.savetxt(sculpt + ".tmp", shape, fmt="v %.9g %.9g %.9g")
            os.replace(sculpt + ".tmp", sculpt)
            saves.append({"at": time.perf_counter(), "version": state.content_version})
        if len(saves) == a.saves and "drawn" in saves[-1] or app.frame_index > 20000:
            app.exit()

    app = ViewerApp(state, size=(1280, 800))
    show = app._show_gui

    def show_and_step():
        show()
        step(app)

    app._show_gui = show_and_step
    app.run()
    state.close()
    print(f"rig {path}: {rig.vertex_count} vertices x {rig.geometry.target_count} targets, example {example}")
    for k, s in enumerate(saves, start=1):
        print(f"save {k}: corrective in memory after {s.get('corrective', float('nan')):.2f} s, new shape drawn after "
              f"{s.get('drawn', float('nan')):.2f} s")
    print(f"peak resident memory {peak_gib():.2f} GiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
