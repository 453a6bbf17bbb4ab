"""``psd bench``: what the Lagrange form, the storage and the renderer cost, against the floor and the peers.

Everything is measured in one run, medians after a warm-up (the first GL frame compiles shaders,
docs/performance.md trap 5), and printed as tables with the machine first:

- **solve**: the load-time work for V vertices x N examples (ours: factor the N x N system and prepare the rows;
  the peer: build ``scipy.interpolate.RBFInterpolator`` over the same examples), time and peak memory;
- **frame**: the per-frame CPU blend against the bandwidth floor measured here and scipy's call; the whole
  ``deform_cpu``; the GPU (llvmpipe here) through transform feedback, and one 1280x800 draw;
- **Rhee 2006**: SSD, PSD and weighted PSD frames per second through the vertex shader (deform + draw at 1280x720)
  at the paper's three sizes with 8 examples, its 2006 GPU numbers beside ours;
- **end to end**: ``psd pose`` on a rig file against loading the same file, building scipy's interpolator and
  calling it, each in its own process (wall time, peak resident memory, and the difference of the results), and
  against two floors: the file read as ``cat`` reads it with one numpy pass over it (issue 19's read floor, the
  target), and the file mapped with one pass (the fastest way to have its bytes: shown, no target);
- **viewer**: ``psd view --frames N --sweep AXIS`` (the face; the arm in split view), median and 95th percentile;
- a log-log plot (PNG) of the costs against V x N, so a reader sees the growth is linear.

``--quick`` runs the small end (well under a minute): what the tests exercise, for the harness, never timing.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from viewer.errors import EXIT_OK

# docs/performance.md trap 7: OPENBLAS_CORETYPE may slow numpy here; the benchmark unsets it for its own
# processes (before numpy starts its threads in a child), never for the tests.
os.environ.pop("OPENBLAS_CORETYPE", None)

#: Rhee, Lewis, Neumann 2006, Table 1: GPU frames per second, 8 examples.
RHEE_SIZES = (2972, 11574, 46036)
RHEE_2006_FPS = {"SSD": (1425, 630, 164), "PSD": (1230, 530, 140), "WPSD": (85, 25, 7)}
#: The targets (issue: the Lagrange form).
TARGETS = {
    "pose_speedup": 8.0,  # psd pose end to end vs scipy build + call (issue 19; 4x, a wall ratio of 0.25, before)
    "pose_over_read_floor": 3.0,  # psd pose end to end vs reading the file (as cat does) and one numpy pass (issue 19)
    "pose_peak_bytes": 2.2 * 2**30,  # psd pose's peak resident memory at 1M x 128 (issue 19)
    "pose_memory_ratio": 1 / 2.5,
    "view_first_picture_s": 15.0,  # psd view of the 1M x 128 rig: its first picture (issue 19)
    "view_first_picture_bytes": 4 * 2**30,
    "live_link_s": 2.0,  # the live link on the 1M x 128 rig: a sculpt's save to its new shape drawn (issue 19)
    "solve_speedup": 100.0,  # load-time solve vs scipy's build, at the largest size
    "deform_over_blend": 4.0,  # whole deform_cpu vs the blend alone, 100k x 32
    "rhee_psd_fps": 300.0,
    "rhee_wpsd_fps": 140.0,
    "rhee_wpsd_over_psd": 0.9,  # weighted PSD's frame rate against plain PSD's at 46k x 8 (issue 19)
    "pose_equal_to_float64": 1e-5,  # of the bbox diagonal
}
#: The viewer's frame before this work (commit 0ce1d98), measured side by side with tools/viewer_frame_times.py on
#: this machine kind: whole window 1280x800 under Xvfb while an axis sweeps, medians of 150 frames.
VIEWER_BASELINE_MS = {"face": 87.0, "arm split": 62.0}
#: The commit the viewer's frame is compared with, run side by side where the history holds it (bench_viewer).
VIEWER_BASELINE_COMMIT = "0ce1d98"
VIEWER_FRAME_TOOL = Path("tools") / "viewer_frame_times.py"
LIVE_LINK_TOOL = Path("tools") / "live_link_time.py"
#: The checkout this module runs from (its tools/ and history exist only there, not in an installed package).
REPO = Path(__file__).resolve().parents[2]
VIEWER_TARGET_SPEEDUP = {"face": 3.0, "arm split": 2.5}


@dataclasses.dataclass
class Sizes:
    solve: list[tuple[int, int]]
    frame: list[tuple[int, int]]
    deform: tuple[int, int]
    end_to_end: tuple[int, int]
    repeats: int
    viewer_frames: int


FULL = Sizes(solve=[(v, n) for v in (10_000, 100_000, 1_000_000) for n in (8, 32, 128)],
             frame=[(v, n) for v in (10_000, 100_000, 1_000_000) for n in (8, 32, 128)],
             deform=(100_000, 32), end_to_end=(1_000_000, 128), repeats=9, viewer_frames=150)
QUICK = Sizes(solve=[(2_000, 8), (10_000, 8)], frame=[(2_000, 8), (10_000, 8)], deform=(10_000, 8),
              end_to_end=(5_000, 8), repeats=3, viewer_frames=30)


#: Fast calls are repeated until they have run this long (a median of 9 calls of 1 ms is at the mercy of one
#: descheduled BLAS thread on two cores).
MIN_TIMED_S = 0.2
MAX_CALLS = 200


def median_s(fn, repeats: int, *, warm_up: bool = True) -> float:
    """Median wall time of ``fn()`` in seconds over at least ``repeats`` calls (more for fast calls, up to
    :data:`MAX_CALLS` or :data:`MIN_TIMED_S` of timing), after one warm-up call."""
    if warm_up:
        fn()
    times: list[float] = []
    while len(times) < repeats or (sum(times) < MIN_TIMED_S and len(times) < MAX_CALLS):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def peak_bytes(fn):
    """``(result, peak bytes allocated during fn)`` by tracemalloc (numpy reports its buffers to it)."""
    gc.collect()
    tracemalloc.start()
    try:
        result = fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak


# ---- the machine --------------------------------------------------------------------------------------------------
def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = None
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        pass
    import scipy

    return {"cpu": cpu, "cores": os.cpu_count(), "memory_bytes": memory, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "gl": "not used", "platform": platform.platform()}


def bandwidth_bytes_per_s(size_bytes: int, repeats: int) -> float:
    """The floor's bandwidth: reading a float32 matrix once through the same GEMV the blend uses."""
    rows = 128
    a = np.ones((rows, size_bytes // (4 * rows)), np.float32)
    w = np.ones(rows, np.float32)
    t = median_s(lambda: w @ a, repeats)
    return a.nbytes / t


# ---- synthetic data -----------------------------------------------------------------------------------------------
def synthetic_geometry(vertices: int, examples: int, *, axes: int = 4, seed: int = 0, band: float = 1.0):
    """A tube rig in memory: (MeshGeometry, PoseSpace, deltas (N, V, 3))."""
    from viewer.core.mesh_geometry import MeshGeometry
    from viewer.core.posespace import Axis, Example, PoseSpace, SolverSettings
    from viewer.io.synthetic import _skin, corrective, example_poses, tube

    positions, normals, tris = tube(vertices)
    v = len(positions)
    joints, weights = _skin(positions, 0.5)
    deltas = np.empty((examples, v, 3), np.float32)
    for k in range(examples):
        deltas[k] = corrective(positions, k, seed, band)
    geometry = MeshGeometry(positions, normals, tris, joints, weights, deltas, None,
                            [f"example_{k}" for k in range(examples)], np.ones((v, 4), np.float32), [0])
    poses = example_poses(examples, axes, seed)
    ax = tuple([Axis("elbow", 0.0, 150.0, 0.0, 1, (0.0, 0.0, 1.0))] +
               [Axis(f"axis_{a}", -1.0, 1.0, 0.0) for a in range(1, axes)])
    spans = [150.0] + [2.0] * (axes - 1)
    ex = tuple(Example(f"example_{k}", k, {ax[a].name: float(poses[k, a] * spans[a]) for a in range(axes)})
               for k in range(examples))
    return geometry, PoseSpace(0, ax, ex, SolverSettings(sigma=0.5)), deltas


def _scipy_epsilon(sigma: float) -> float:
    """scipy's gaussian is exp(-(eps r)^2): eps = 1 / (sqrt(2) sigma) is ours, exp(-r^2 / (2 sigma^2))."""
    return 1.0 / (math.sqrt(2.0) * sigma)


# ---- sections -----------------------------------------------------------------------------------------------------
def bench_solve(sizes: Sizes) -> list[dict]:
    """Load-time solve: ours (factor + rows) against scipy's build, time and peak memory."""
    rows = []
    for v, n in sizes.solve:
        rows.append(_solve_row(v, n, sizes.repeats))
        gc.collect()
    return rows


def _solve_row(v: int, n: int, repeats: int) -> dict:
    from scipy.interpolate import RBFInterpolator

    from viewer.core import storage
    from viewer.core.solve import basis_examples, solve_pose_space

    geometry, pose_space, deltas = synthetic_geometry(v, n)

    def ours():
        s = solve_pose_space(pose_space, geometry, pose_space.solver)
        storage.moving_rows(geometry.targets.transpose(1, 0, 2))
        return s

    _, ours_peak = peak_bytes(ours)
    ours_t = median_s(ours, max(1, repeats // 3))
    centers, _, _ = basis_examples(pose_space)

    def peer():
        values = np.zeros((len(centers), 3 * geometry.vertex_count))
        values[1:] = deltas.reshape(n, -1)  # the implicit zero example at the default pose first
        return RBFInterpolator(centers, values, kernel="gaussian", epsilon=_scipy_epsilon(0.5), degree=-1)

    _, peer_peak = peak_bytes(peer)
    peer_t = median_s(peer, 1 if v * n >= 10**8 else max(1, repeats // 3), warm_up=False)
    return {"vertices": v, "examples": n, "ours_s": ours_t, "ours_peak_bytes": ours_peak,
            "scipy_s": peer_t, "scipy_peak_bytes": peer_peak, "speedup": peer_t / ours_t}


def bench_frame(sizes: Sizes, bandwidth: float) -> list[dict]:
    """Per-frame on the CPU: the corrective blend against the bandwidth floor and scipy's call."""
    rows = []
    for v, n in sizes.frame:
        rows.append(_frame_row(v, n, sizes.repeats, bandwidth))
        gc.collect()
    return rows


def _frame_rig(v: int, n: int):
    """(rig, frames at four random poses, deltas) of a synthetic tube."""
    from viewer.core.rig import Rig

    geometry, pose_space, deltas = synthetic_geometry(v, n)
    rig = Rig(_scene_for(geometry), pose_space, 3, geometry=(geometry, []))
    rng = np.random.default_rng(1)
    poses = [{a.name: float(rng.uniform(a.min, a.max)) for a in pose_space.axes} for _ in range(4)]
    return rig, poses, deltas


def _frame_row(v: int, n: int, repeats: int, bandwidth: float) -> dict:
    from scipy.interpolate import RBFInterpolator

    from viewer.core.corrective import ALL_VERTICES, pose_space_displacement

    rig, poses, deltas = _frame_rig(v, n)
    activations = rig.frame_inputs(poses[0]).activations
    static = rig.static_inputs("psd", normals=False)
    blend = median_s(lambda: pose_space_displacement(ALL_VERTICES, activations, static.coefficients), repeats)
    floor = deltas.nbytes / bandwidth
    values = np.zeros((len(rig.solved.centers), 3 * rig.vertex_count))
    values[1:] = deltas.reshape(n, -1)
    peer = RBFInterpolator(rig.solved.centers, values, kernel="gaussian", epsilon=_scipy_epsilon(0.5), degree=-1)
    values = None  # scipy keeps its own copy
    u = rig.pose_space.normalise(poses[0])[None]
    scipy_call = median_s(lambda: peer(u), max(3, repeats // 3))
    return {"vertices": v, "examples": n, "blend_s": blend, "floor_s": floor, "scipy_call_s": scipy_call,
            "gpu_feedback_s": None, "gpu_draw_s": None}


#: The GPU columns stop here: llvmpipe's larger frames take seconds each and say nothing new.
GPU_FRAME_LIMIT = 100_000 * 128


def bench_gpu_frame(rows: list[dict], ctx, repeats: int) -> None:
    """The GPU columns of the frame table (after every CPU section: llvmpipe's worker threads share the cores)."""
    for row in rows:
        if row["vertices"] * row["examples"] <= GPU_FRAME_LIMIT:
            rig, poses, _ = _frame_rig(row["vertices"], row["examples"])
            row.update(_gpu_frame(ctx, rig, [rig.frame_inputs(p) for p in poses], repeats))
            gc.collect()


def _scene_for(geometry):
    """The minimal scene of a synthetic tube: a three-joint chain and the mesh node (index 3)."""
    from viewer.core.model import Mesh, Node, Primitive, Scene, Skin

    nodes = [Node("shoulder", children=[1]), Node("elbow", parent=0, children=[2], translation=np.array([0.5, 0, 0])),
             Node("wrist", parent=1, translation=np.array([0.5, 0, 0])), Node("tube", mesh=0, skin=0)]
    ibm = np.tile(np.eye(4), (3, 1, 1))
    ibm[1, 0, 3], ibm[2, 0, 3] = -0.5, -1.0
    prim = Primitive(geometry.positions, geometry.normals, geometry.indices, geometry.joints, geometry.weights)
    return Scene("synthetic", nodes, [Mesh("tube", [prim], np.zeros(geometry.target_count), geometry.target_names)],
                 [Skin("skin", [0, 1, 2], ibm)], [], roots=[0, 3])


def _gpu_frame(ctx, rig, frames, repeats: int) -> dict:
    from viewer.core.camera import fit_camera
    from viewer.gpu.offscreen import Offscreen
    from viewer.gpu.renderer import DrawStyle, MeshRenderer

    renderer = MeshRenderer(ctx, rig.static_inputs("psd"))
    i = {"k": 0}

    def pose():
        i["k"] += 1
        renderer.update(frames[i["k"] % len(frames)])

    feedback = median_s(lambda: (pose(), renderer.read_positions()), repeats)
    target = Offscreen(ctx, (1280, 800), samples=0)
    camera = fit_camera(rig.geometry.positions, aspect=1280 / 800)

    def draw():
        pose()
        target.use()
        renderer.draw(camera, target.viewport, style=DrawStyle())
        ctx.finish()

    drawn = median_s(draw, repeats)
    target.release()
    renderer.release()
    return {"gpu_feedback_s": feedback, "gpu_draw_s": drawn}


def bench_deform(sizes: Sizes) -> dict:
    """The whole CPU deform against the corrective blend alone (skinning and normals included)."""
    from viewer.core.corrective import ALL_VERTICES, pose_space_displacement
    from viewer.core.deform import deform_cpu
    from viewer.core.rig import Rig

    v, n = sizes.deform
    geometry, pose_space, _ = synthetic_geometry(v, n)
    rig = Rig(_scene_for(geometry), pose_space, 3, geometry=(geometry, []))
    frame = rig.frame_inputs({"elbow": 60.0, "axis_1": 0.3})
    static = rig.static_inputs("psd", normals=False)
    reps = sizes.repeats * 3
    blend = median_s(lambda: pose_space_displacement(ALL_VERTICES, frame.activations, static.coefficients), reps)
    whole = median_s(lambda: deform_cpu(static, frame), reps)
    return {"vertices": v, "examples": n, "blend_s": blend, "deform_s": whole, "ratio": whole / blend}


def bench_rhee(ctx, repeats: int) -> list[dict]:
    """Rhee et al.'s sizes, 8 examples: fps of SSD, PSD, weighted PSD through the vertex shader at 1280x720."""
    from viewer.core.camera import fit_camera
    from viewer.core.rig import Rig
    from viewer.gpu.offscreen import Offscreen
    from viewer.gpu.renderer import DrawStyle, MeshRenderer

    rows = []
    target = Offscreen(ctx, (1280, 720), samples=0)
    try:
        for v in RHEE_SIZES:
            geometry, pose_space, _ = synthetic_geometry(v, 8)
            base = Rig(_scene_for(geometry), pose_space, 3, geometry=(geometry, []))
            row = {"vertices": geometry.vertex_count}
            for label, rig, mode in (("SSD", base, "ssd"), ("PSD", base, "psd"),
                                     ("WPSD", base.with_solver(weighted=True), "psd")):
                renderer = MeshRenderer(ctx, rig.static_inputs(mode))
                frames = [rig.frame_inputs({"elbow": e, "axis_1": 0.2}, mode=mode) for e in (20.0, 60.0, 100.0)]
                camera = fit_camera(geometry.positions, aspect=1280 / 720)
                i = {"k": 0}

                def frame():
                    i["k"] += 1
                    renderer.update(frames[i["k"] % len(frames)])
                    target.use()
                    renderer.draw(camera, target.viewport, style=DrawStyle())
                    ctx.finish()

                row[label] = 1.0 / median_s(frame, repeats)
                renderer.release()
            row["floor"] = 1.0 / _passthrough_draw_s(ctx, base, target, camera, repeats)
            rows.append(row)
    finally:
        target.release()
    return rows


# The peak resident memory of the process itself: VmHWM starts afresh at exec, where getrusage's ru_maxrss of a
# forked child starts at its parent's (the benchmark's own gigabytes).
def _passthrough_draw_s(ctx, rig, target, camera, repeats: int) -> float:
    """The draw floor of a mesh: its already-deformed triangles through ``passthrough.vert`` (no texel reads, no
    skinning), the same fragment stage and size: what llvmpipe's triangle setup and raster cost alone."""
    from viewer.core.deform import deform_cpu
    from viewer.gpu.renderer import DrawStyle, PassthroughRenderer

    static = rig.static_inputs("psd")
    deformed = deform_cpu(static, rig.frame_inputs({"elbow": 60.0}))
    renderer = PassthroughRenderer(ctx, static.indices)
    try:
        renderer.update(deformed[0], deformed[1])

        def frame():
            target.use()
            renderer.draw(camera, target.viewport, style=DrawStyle())
            ctx.finish()

        return median_s(frame, repeats)
    finally:
        renderer.release()


def _run_program(which: str, *argv: str) -> dict:
    """One of ``viewer.commands.bench_processes``' programs in its own process; its JSON line."""
    done = subprocess.run([sys.executable, "-m", "viewer.commands.bench_processes", which, *argv], capture_output=True,
                          text=True, timeout=3600, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    if done.returncode != 0:
        raise RuntimeError(f"benchmark process failed: {done.stderr.strip()[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_end_to_end(sizes: Sizes, folder: Path) -> dict:
    """``psd pose`` on a rig file vs loading it, building scipy's interpolator and calling it (own processes)."""
    from viewer.core.geometry import bbox_diagonal
    from viewer.io.synthetic import write_synthetic_rig

    v, n = sizes.end_to_end
    path = folder / f"synthetic_{v}x{n}.glb"
    info = write_synthetic_rig(path, v, n)
    pose = {"elbow": 70.0, "axis_1": 0.3, "axis_2": -0.2}
    arguments = (str(path), json.dumps(pose), str(folder / "ours.npy"))
    _run_program("ours", *arguments)  # the page cache warm for what follows
    runs = {"ours": [], "read": [], "floor": []}
    for _ in range(END_TO_END_ROUNDS):  # alternating, so that a load from elsewhere weighs on both alike
        for which in runs:
            runs[which].append(_run_program(which, *arguments))
    peer = _run_program("peer", str(path), json.dumps(pose), str(folder / "peer.npy"))
    ours = _median_run(runs["ours"])
    read = _median_run(runs["read"])
    mapped = _median_run(runs["floor"])
    a, b = np.load(folder / "ours.npy"), np.load(folder / "peer.npy")
    error = float(np.abs(a - b).max() / (bbox_diagonal(b) or 1.0))
    return {"vertices": info["vertices"], "examples": n, "file_bytes": info["bytes"], "path": str(path),
            "ours_s": ours["seconds"], "ours_peak_rss_bytes": ours["peak_rss_bytes"],
            "read_floor_s": read["seconds"], "read_floor_peak_rss_bytes": read["peak_rss_bytes"],
            "mapped_floor_s": mapped["seconds"], "mapped_floor_peak_rss_bytes": mapped["peak_rss_bytes"],
            "scipy_s": peer["seconds"], "scipy_peak_rss_bytes": peer["peak_rss_bytes"],
            "wall_ratio": ours["seconds"] / peer["seconds"], "speedup": peer["seconds"] / ours["seconds"],
            "read_floor_ratio": ours["seconds"] / read["seconds"],
            "mapped_floor_ratio": ours["seconds"] / mapped["seconds"],
            "memory_ratio": ours["peak_rss_bytes"] / peer["peak_rss_bytes"], "error_of_bbox": error,
            "rounds": {k: [r["seconds"] for r in v] for k, v in runs.items()}}


#: psd pose and the two floors are each run this many times, alternating; the medians are compared (single runs of
#: psd pose on the 1M x 128 rig vary by 0.2-0.4 s here with what backing fresh memory costs the VM at the time).
END_TO_END_ROUNDS = 5


def _median_run(runs: list[dict]) -> dict:
    """The run of median wall time (its peak memory with it)."""
    return sorted(runs, key=lambda r: r["seconds"])[len(runs) // 2]


def bench_viewer_open(path: Path) -> dict:
    """``psd view RIG --frames 3`` under the display (or Xvfb): when its first picture of the mesh came after the
    process started, and the peak resident memory then (the viewer's log line says both)."""
    prefix = _display_prefix()
    if prefix is None:
        return {"skipped": "no display and no xvfb-run"}
    with tempfile.TemporaryDirectory() as config:
        done = _run_window(prefix, ["-m", "viewer", "view", str(path), "--frames", "3", "--size", "1280x800"], config)
    line = next((ln for ln in (done.stderr + done.stdout).splitlines() if "first picture of" in ln), None)
    if line is None:
        return {"skipped": _why(done)}
    seconds = float(line.split("first picture of")[1].split(": ")[1].split(" s after the process")[0])
    peak = float(line.split("peak resident ")[1].split(" GiB")[0]) * 2**30
    return {"first_picture_s": seconds, "peak_bytes": peak}


def _run_window(prefix: list[str], argv: list[str], config: str, *, source: Path | None = None,
                timeout: float = 900) -> subprocess.CompletedProcess:
    """This interpreter on ``argv`` in a window (``prefix``: :func:`_display_prefix`), with a settings folder of
    its own (``config``) and the package of ``source`` (a baseline's tree; default: this process's path)."""
    path = str(source) if source is not None else os.pathsep.join(sys.path)
    return subprocess.run(prefix + [sys.executable, *argv], capture_output=True, text=True, timeout=timeout,
                          cwd=str(source) if source is not None else None,
                          env=dict(os.environ, XDG_CONFIG_HOME=config, PYTHONPATH=path))


def _why(done: subprocess.CompletedProcess) -> str:
    """What a window program that printed no result said last."""
    return (done.stderr.strip() or done.stdout.strip())[-200:]


def _display_prefix() -> list[str] | None:
    """What runs a window here: nothing under a display, ``xvfb-run`` without one, None when neither exists."""
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return []
    if shutil.which("xvfb-run") is None:
        return None
    return ["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24"]


def bench_live_link(path: Path, saves: int = 3) -> dict:
    """The live link on the end-to-end rig: ``tools/live_link_time.py`` in a window (the display or Xvfb) saves a
    sculpt of one example ``saves`` times, each once the previous one is drawn, and says when the viewer had each
    new corrective and when a frame showed it, after the save (skipped outside a checkout holding the tool)."""
    tool = REPO / LIVE_LINK_TOOL
    prefix = _display_prefix()
    if prefix is None:
        return {"skipped": "no display and no xvfb-run"}
    if not tool.is_file():
        return {"skipped": f"{LIVE_LINK_TOOL} is not here (an installed package, not a checkout)"}
    with tempfile.TemporaryDirectory() as config:
        done = _run_window(prefix, [str(tool), str(path), "--saves", str(saves)], config, source=REPO, timeout=1800)
    rows = []
    peak = None
    for line in done.stdout.splitlines():
        if line.startswith("save ") and "new shape drawn after" in line:
            rows.append({"in_memory_s": float(line.split("in memory after ")[1].split(" s")[0]),
                         "drawn_s": float(line.split("drawn after ")[1].split(" s")[0])})
        elif line.startswith("peak resident memory"):
            peak = float(line.split("memory ")[1].split(" GiB")[0]) * 2**30
    if not rows:
        return {"skipped": _why(done)}
    return {"saves": rows, "peak_bytes": peak}


def _baseline_checkout(folder: Path) -> Path | None:
    """The source tree of :data:`VIEWER_BASELINE_COMMIT`, unpacked from this repository's history into ``folder``
    (None outside a git checkout holding it, or without ``tools/viewer_frame_times.py``, as in a shallow clone)."""
    if not (REPO / VIEWER_FRAME_TOOL).is_file() or shutil.which("git") is None:
        return None
    try:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", VIEWER_BASELINE_COMMIT],
                                 capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if archive.returncode != 0:
        return None
    import io
    import tarfile

    out = folder / "baseline"
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(out, filter="data")
    return out


def _frame_times(prefix: list[str], source: Path, rig: Path, argv: list[str], frames: int, config: str) -> dict:
    """``tools/viewer_frame_times.py`` on ``rig`` with the package of ``source`` (this tree or the baseline's)."""
    done = _run_window(prefix, [str(REPO / VIEWER_FRAME_TOOL), str(rig), *argv, "--frames", str(frames),
                                "--size", "1280x800"], config, source=source)
    line = next((ln for ln in done.stdout.splitlines() if ": median " in ln), None)
    if line is None:
        return {"skipped": _why(done)}
    return {"median_ms": float(line.split("median ")[1].split(" ms")[0]),
            "p95_ms": float(line.split("p95 ")[1].split(" ms")[0])}


def bench_viewer(frames: int, rounds: int = 2) -> list[dict]:
    """The whole window while an axis sweeps.

    Where this repository's history holds :data:`VIEWER_BASELINE_COMMIT`, the viewer of that commit and this one
    run side by side on the rig files of that commit (the bundled face has grown since: 24,102 vertices on five
    meshes in three drivers, against 18,069 and one), ``rounds`` times alternating, and the medians are compared:
    the target's like-for-like ratio. Otherwise the bundled rigs run through ``psd view --frames N --sweep AXIS``
    against :data:`VIEWER_BASELINE_MS`, measured that way before, which is what the row then says."""
    cases = [("face", "face.glb", ["--axis", "valence"], ["--sweep", "valence"]),
             ("arm split", "arm.glb", ["--split", "--axis", "elbow"], ["--split", "--sweep", "elbow"])]
    prefix = _display_prefix()
    if prefix is None:
        return [{"case": c[0], "skipped": "no display and no xvfb-run"} for c in cases]
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        config = str(Path(folder) / "config")
        baseline = _baseline_checkout(Path(folder))
        for case, rig_name, tool_argv, view_argv in cases:
            if baseline is not None:
                rig = baseline / "assets" / "rigs" / rig_name
                runs: dict[str, list[dict]] = {"after": [], "before": []}
                for _ in range(rounds):
                    for side, source in (("after", REPO), ("before", baseline)):
                        runs[side].append(_frame_times(prefix, source, rig, tool_argv, frames, config))
                failed = [r for rs in runs.values() for r in rs if "skipped" in r]
                if failed:
                    rows.append({"case": case, "skipped": failed[0]["skipped"]})
                    continue
                median = statistics.median(r["median_ms"] for r in runs["after"])
                base = statistics.median(r["median_ms"] for r in runs["before"])
                rows.append({"case": case, "median_ms": median,
                             "p95_ms": statistics.median(r["p95_ms"] for r in runs["after"]),
                             "baseline_ms": base, "speedup": base / median, "target": VIEWER_TARGET_SPEEDUP[case],
                             "side_by_side": True, "rounds": runs})
                continue
            done = _run_window(prefix, ["-m", "viewer", "view", rig_name.removesuffix(".glb"), *view_argv,
                                        "--frames", str(frames), "--size", "1280x800"], config)
            line = next((ln for ln in done.stdout.splitlines() if "frame time:" in ln), None)
            if line is None:
                rows.append({"case": case, "skipped": _why(done)})
                continue
            median = float(line.split("median ")[1].split(" ms")[0])
            p95 = float(line.split("percentile ")[1].split(" ms")[0])
            base = VIEWER_BASELINE_MS[case]
            rows.append({"case": case, "median_ms": median, "p95_ms": p95, "baseline_ms": base,
                         "speedup": base / median, "target": VIEWER_TARGET_SPEEDUP[case], "side_by_side": False})
    return rows


# ---- reporting ----------------------------------------------------------------------------------------------------
def _mib(n) -> str:
    return f"{n / 2**20:.0f} MiB" if n is not None else "-"


def _ms(s) -> str:
    return "-" if s is None else (f"{1000 * s:.2f} ms" if s < 0.1 else f"{s:.2f} s" if s >= 1 else f"{1000 * s:.0f} ms")


def report(results: dict) -> str:
    m = results["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, {_mib(m['memory_bytes'])} RAM; Python {m['python']}, numpy "
             f"{m['numpy']}, scipy {m['scipy']}; GL {m['gl']}",
             f"measured bandwidth (float32 GEMV read): {results['bandwidth_bytes_per_s'] / 1e9:.1f} GB/s", ""]
    lines += ["load-time solve (ours: factor + rows; scipy: RBFInterpolator build)",
              "| V | N | ours | ours peak | scipy | scipy peak | speed-up |", "|---|---|---|---|---|---|---|"]
    for r in results["solve"]:
        lines.append(f"| {r['vertices']} | {r['examples']} | {_ms(r['ours_s'])} | {_mib(r['ours_peak_bytes'])} | "
                     f"{_ms(r['scipy_s'])} | {_mib(r['scipy_peak_bytes'])} | {r['speedup']:.0f}x |")
    lines += ["", "per frame (CPU blend vs the floor and scipy's call; GPU = llvmpipe here)",
              "| V | N | blend | floor | blend/floor | scipy call | scipy/blend | GPU feedback | GPU draw 1280x800 |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in results["frame"]:
        lines.append(f"| {r['vertices']} | {r['examples']} | {_ms(r['blend_s'])} | {_ms(r['floor_s'])} | "
                     f"{r['blend_s'] / r['floor_s']:.1f}x | {_ms(r['scipy_call_s'])} | "
                     f"{r['scipy_call_s'] / r['blend_s']:.1f}x | {_ms(r['gpu_feedback_s'])} | {_ms(r['gpu_draw_s'])} |")
    d = results["deform"]
    lines += ["", f"whole deform_cpu at {d['vertices']} x {d['examples']}: {_ms(d['deform_s'])}, blend alone "
              f"{_ms(d['blend_s'])}: {d['ratio']:.1f}x"]
    if results.get("rhee"):
        lines += ["", "Rhee, Lewis, Neumann 2006 sizes, 8 examples, fps through the vertex shader at 1280x720 "
                  "(2006 GPU in brackets; floor: the same triangles already deformed, through a passthrough vertex "
                  "stage)", "| V | SSD | PSD | WPSD | floor |", "|---|---|---|---|---|"]
        for i, r in enumerate(results["rhee"]):
            lines.append(f"| {r['vertices']} | {r['SSD']:.0f} ({RHEE_2006_FPS['SSD'][i]}) | {r['PSD']:.0f} "
                         f"({RHEE_2006_FPS['PSD'][i]}) | {r['WPSD']:.0f} ({RHEE_2006_FPS['WPSD'][i]}) | "
                         f"{r['floor']:.0f} |")
    e = results["end_to_end"]
    lines += ["", f"end to end, {e['vertices']} x {e['examples']} rig file ({e['file_bytes'] / 1e9:.2f} GB), each in "
              f"its own process, medians of {len(e['rounds']['ours'])} alternating runs:",
              f"  psd pose {_ms(e['ours_s'])}, {_mib(e['ours_peak_rss_bytes'])} peak",
              f"  read floor (the file read as cat reads it, one numpy pass over it: issue 19's) "
              f"{_ms(e['read_floor_s'])}, {_mib(e['read_floor_peak_rss_bytes'])} peak: psd pose is "
              f"{e['read_floor_ratio']:.2f}x it",
              f"  mapped floor (the file mapped, its pages mapped in one call, one numpy pass over it; no target) "
              f"{_ms(e['mapped_floor_s'])}, {_mib(e['mapped_floor_peak_rss_bytes'])} peak: psd pose is "
              f"{e['mapped_floor_ratio']:.2f}x it",
              f"  scipy load + build + call {_ms(e['scipy_s'])}, {_mib(e['scipy_peak_rss_bytes'])} peak: psd pose is "
              f"{e['speedup']:.1f}x faster (wall {e['wall_ratio']:.3f}x), memory {e['memory_ratio']:.3f}x; results "
              f"differ by {e['error_of_bbox']:.2g} of the bbox diagonal"]
    v = results.get("viewer_open")
    if v:
        lines.append(f"  psd view of the same file: skipped ({v['skipped']})" if "skipped" in v else
                     f"  psd view of the same file: first picture {v['first_picture_s']:.2f} s after the process "
                     f"started, {v['peak_bytes'] / 2**30:.2f} GiB peak")
    link = results.get("live_link")
    if link:
        lines.append(f"  the live link on the same file: skipped ({link['skipped']})" if "skipped" in link else
                     "  the live link on the same file (tools/live_link_time.py, a sculpt saved again once drawn): " +
                     ", ".join(f"save {i} in memory {r['in_memory_s']:.1f} s, drawn {r['drawn_s']:.1f} s"
                               for i, r in enumerate(link["saves"], start=1)) +
                     (f"; {link['peak_bytes'] / 2**30:.2f} GiB peak" if link.get("peak_bytes") else ""))
    if results.get("viewer"):
        lines += ["", "viewer, whole window 1280x800 while an axis sweeps"]
        for r in results["viewer"]:
            if "skipped" in r:
                lines.append(f"  {r['case']}: skipped ({r['skipped']})")
                continue
            how = (f"this tree and {VIEWER_BASELINE_COMMIT} side by side on {VIEWER_BASELINE_COMMIT}'s rig files, "
                   f"medians of {len(r['rounds']['after'])} alternating runs") if r.get("side_by_side") else \
                f"psd view --sweep on today's bundled rig; before: measured so at {VIEWER_BASELINE_COMMIT} earlier"
            lines.append(f"  {r['case']} ({how}): median {r['median_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms; before "
                         f"{r['baseline_ms']:.1f} ms: {r['speedup']:.2f}x (target {r['target']}x)")
    if results["quick"]:
        lines += ["", "targets: not judged (--quick runs the small sizes; the targets are set at the full ones)"]
    else:
        lines += ["", "targets"] + [f"  {'met ' if ok else 'NOT '} {text}" for text, ok in results["targets"]]
    return "\n".join(lines)


def check_targets(results: dict) -> list[tuple[str, bool]]:
    out = []
    e = results["end_to_end"]
    out.append((f"psd pose {e['speedup']:.1f}x faster than scipy's build + call (>= {TARGETS['pose_speedup']:g}x)",
                e["speedup"] >= TARGETS["pose_speedup"]))
    out.append((f"psd pose {e['read_floor_ratio']:.2f}x the read floor (<= {TARGETS['pose_over_read_floor']:g}x; "
                f"{e['mapped_floor_ratio']:.2f}x the mapped floor)",
                e["read_floor_ratio"] <= TARGETS["pose_over_read_floor"]))
    out.append((f"psd pose peak memory {e['ours_peak_rss_bytes'] / 2**30:.2f} GiB "
                f"(<= {TARGETS['pose_peak_bytes'] / 2**30:.1f} GiB)",
                e["ours_peak_rss_bytes"] <= TARGETS["pose_peak_bytes"]))
    out.append((f"psd pose peak memory {e['memory_ratio']:.3f}x of scipy's (<= {TARGETS['pose_memory_ratio']:.2f})",
                e["memory_ratio"] <= TARGETS["pose_memory_ratio"]))
    out.append((f"psd pose equals the float64 peer to {e['error_of_bbox']:.2g} of the bbox "
                f"(<= {TARGETS['pose_equal_to_float64']:g})", e["error_of_bbox"] <= TARGETS["pose_equal_to_float64"]))
    big = max(results["solve"], key=lambda r: r["vertices"] * r["examples"])
    out.append((f"load-time solve {big['speedup']:.0f}x faster than scipy's build at {big['vertices']} x "
                f"{big['examples']} (>= {TARGETS['solve_speedup']:.0f}x)", big["speedup"] >= TARGETS["solve_speedup"]))
    d = results["deform"]
    out.append((f"deform_cpu {d['ratio']:.1f}x the blend at {d['vertices']} x {d['examples']} "
                f"(<= {TARGETS['deform_over_blend']}x)", d["ratio"] <= TARGETS["deform_over_blend"]))
    if results.get("rhee"):
        r = results["rhee"][-1]
        limit = f"; a passthrough draw of the same triangles runs {r['floor']:.0f} fps here"
        out.append((f"Rhee 46k x 8: PSD {r['PSD']:.0f} fps (>= {TARGETS['rhee_psd_fps']:.0f}{limit})",
                    r["PSD"] >= TARGETS["rhee_psd_fps"]))
        out.append((f"Rhee 46k x 8: WPSD {r['WPSD']:.0f} fps (>= {TARGETS['rhee_wpsd_fps']:.0f}{limit})",
                    r["WPSD"] >= TARGETS["rhee_wpsd_fps"]))
        out.append((f"Rhee 46k x 8: WPSD {r['WPSD'] / r['PSD']:.2f}x the frame rate of PSD "
                    f"(>= {TARGETS['rhee_wpsd_over_psd']:g}x)", r["WPSD"] >= TARGETS["rhee_wpsd_over_psd"] * r["PSD"]))
    v = results.get("viewer_open") or {}
    if "first_picture_s" in v:
        out.append((f"psd view {e['vertices']} x {e['examples']}: first picture after {v['first_picture_s']:.1f} s "
                    f"(<= {TARGETS['view_first_picture_s']:g} s)",
                    v["first_picture_s"] <= TARGETS["view_first_picture_s"]))
        out.append((f"psd view {e['vertices']} x {e['examples']}: {v['peak_bytes'] / 2**30:.2f} GiB peak then "
                    f"(<= {TARGETS['view_first_picture_bytes'] / 2**30:g} GiB)",
                    v["peak_bytes"] <= TARGETS["view_first_picture_bytes"]))
    link = results.get("live_link") or {}
    if link.get("saves"):
        slowest = max(r["drawn_s"] for r in link["saves"])
        out.append((f"live link {e['vertices']} x {e['examples']}: every save drawn within {slowest:.2f} s "
                    f"(<= {TARGETS['live_link_s']:g} s)", slowest <= TARGETS["live_link_s"]))
    for r in results.get("viewer") or []:
        if "speedup" in r:
            out.append((f"viewer {r['case']} {r['speedup']:.2f}x the frame rate before (>= {r['target']}x)",
                        r["speedup"] >= r["target"]))
    return out


def plot(results: dict, path) -> None:
    """Log-log plot of cost against V x N (blend, floor, scipy call; solve ours vs scipy), written atomically."""
    from PIL import Image, ImageDraw

    from viewer.commands.compose import font as label_font
    from viewer.io.images import save_png

    series = {
        "blend (ours, per frame)": [(r["vertices"] * r["examples"], r["blend_s"]) for r in results["frame"]],
        "floor (bandwidth)": [(r["vertices"] * r["examples"], r["floor_s"]) for r in results["frame"]],
        "scipy call (per frame)": [(r["vertices"] * r["examples"], r["scipy_call_s"]) for r in results["frame"]],
        "solve (ours)": [(r["vertices"] * r["examples"], r["ours_s"]) for r in results["solve"]],
        "scipy build": [(r["vertices"] * r["examples"], r["scipy_s"]) for r in results["solve"]],
    }
    colours = [(70, 150, 255), (160, 160, 160), (255, 140, 60), (90, 200, 120), (230, 80, 80)]
    w, h, left, bottom, top, right = 900, 560, 80, 60, 30, 240
    xs = [x for s in series.values() for x, _ in s]
    ys = [y for s in series.values() for _, y in s if y]
    lx0, lx1 = math.floor(math.log10(min(xs))), math.ceil(math.log10(max(xs)))
    ly0, ly1 = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
    image = Image.new("RGB", (w, h), (24, 25, 28))
    draw = ImageDraw.Draw(image)
    font = label_font(12)

    def at(x, y):
        fx = (math.log10(x) - lx0) / max(lx1 - lx0, 1)
        fy = (math.log10(y) - ly0) / max(ly1 - ly0, 1)
        return left + fx * (w - left - right), h - bottom - fy * (h - bottom - top)

    for e in range(lx0, lx1 + 1):
        x, _ = at(10.0 ** e, 10.0 ** ly0)
        draw.line([(x, top), (x, h - bottom)], fill=(50, 52, 58))
        draw.text((x, h - bottom + 6), f"1e{e}", fill=(200, 200, 200), font=font, anchor="ma")
    for e in range(ly0, ly1 + 1):
        _, y = at(10.0 ** lx0, 10.0 ** e)
        draw.line([(left, y), (w - right, y)], fill=(50, 52, 58))
        draw.text((left - 6, y), f"1e{e} s", fill=(200, 200, 200), font=font, anchor="rm")
    for i, (name, points) in enumerate(series.items()):
        pts = sorted((x, y) for x, y in points if y)
        for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
            draw.line([at(x0, y0), at(x1, y1)], fill=colours[i], width=2)
        for x, y in pts:
            cx, cy = at(x, y)
            draw.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=colours[i])
        draw.text((w - right + 16, top + 20 * i), name, fill=colours[i], font=font)
    draw.text((left + (w - left - right) / 2, h - 24), "vertices x examples", fill=(220, 220, 220), font=font,
              anchor="ma")
    save_png(path, np.asarray(image))


def register(sub) -> None:
    p = sub.add_parser("bench", help="measure the solve, the frame and the viewer against the floor and the peers")
    p.add_argument("--quick", action="store_true",
                   help="the small sizes only (under a minute): checks the harness, not the machine")
    p.add_argument("--json", metavar="OUT.json", help="also write the results as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="also write a log-log plot of the costs against V x N")
    p.add_argument("--no-gpu", action="store_true", help="skip the GL columns and the Rhee 2006 table")
    p.add_argument("--no-viewer", action="store_true", help="skip the viewer frame times (they need a display or Xvfb)")
    p.add_argument("--fit", nargs="+", metavar="SEQUENCE",
                   help="instead: psd fit against Dem Bones (py-dem-bones) on these sequences (folders of OBJ frames "
                        "with a rest.obj beside them, or .npz), side by side in one run (docs/fit.md)")
    p.add_argument("--bones", default="10,20", metavar="B1,B2,...", help="with --fit: the bone counts (default 10,20)")
    p.set_defaults(run=run_command)


def run_command(args) -> int:
    echo = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    if args.fit:
        return run_fit_command(args, echo)
    results = run(quick=args.quick, json_path=args.json, plot_path=args.plot, gpu=not args.no_gpu,
                  viewer=not args.no_viewer, echo=echo)
    print(report(results))
    return EXIT_OK


def run_fit_command(args, echo) -> int:
    """``psd bench --fit SEQUENCE ...``: the table of ``viewer.commands.bench_fit``; ``--json``, ``--plot``."""
    from viewer.commands.bench_fit import fit_benchmark, format_table, plot_fit
    from viewer.errors import PsdError
    from viewer.io.atomic import write_bytes_atomic

    try:
        bones = tuple(int(b) for b in str(args.bones).split(","))
    except ValueError:
        bones = ()
    if not bones or min(bones) < 1:
        raise PsdError(f"--bones {args.bones!r}: expected positive bone counts such as 10,20")
    rows = fit_benchmark(args.fit, bones=bones, progress=echo)
    m = machine()
    print(format_table(rows, machine=f"{m['cpu']}, {m['cores']} cores"))
    if args.json:
        write_bytes_atomic(args.json, json.dumps({"machine": m, "fit": rows}, indent=2, default=float).encode())
    if args.plot:
        plot_fit(rows, args.plot)
    return EXIT_OK


def run(*, quick: bool = False, json_path=None, plot_path=None, gpu: bool = True, viewer: bool = True,
        echo=print) -> dict:
    """Run every section; return the results (also written as JSON / PNG when paths are given)."""
    sizes = QUICK if quick else FULL
    results: dict = {"quick": quick, "machine": machine()}
    echo(f"machine: {results['machine']['cpu']}, {results['machine']['cores']} cores")
    # The CPU sections first, with no GL context alive: llvmpipe's worker threads would share the two cores.
    results["bandwidth_bytes_per_s"] = bandwidth_bytes_per_s(16 * 2**20 if quick else 512 * 2**20, sizes.repeats)
    echo("solve ...")
    results["solve"] = bench_solve(sizes)
    echo("frame ...")
    results["frame"] = bench_frame(sizes, results["bandwidth_bytes_per_s"])
    echo("deform ...")
    results["deform"] = bench_deform(sizes)
    echo("end to end ...")
    with tempfile.TemporaryDirectory(prefix="psd-bench-") as folder:
        results["end_to_end"] = bench_end_to_end(sizes, Path(folder))
        if viewer:
            echo("psd view of that file ...")
            results["viewer_open"] = bench_viewer_open(Path(results["end_to_end"]["path"]))
            if not quick:
                echo("the live link on that file ...")
                results["live_link"] = bench_live_link(Path(results["end_to_end"]["path"]))
    results["rhee"] = []
    if gpu:
        ctx = None
        try:
            from viewer.gpu.context import create_headless_context

            ctx = create_headless_context()
        except Exception as e:  # noqa: BLE001 — the CPU tables stand without it
            results["machine"]["gl"] = f"none ({str(e).splitlines()[0][:120]})"
            echo(f"no GL context; GPU columns skipped ({e})")
        if ctx is not None:
            try:
                results["machine"]["gl"] = f"{ctx.info.get('GL_RENDERER')} ({ctx.info.get('GL_VERSION')})"
                echo(f"GPU ({results['machine']['gl']}) ...")
                bench_gpu_frame(results["frame"], ctx, sizes.repeats)
                if not quick:
                    results["rhee"] = bench_rhee(ctx, sizes.repeats)
            finally:
                ctx.release()
    if viewer:
        echo("viewer ...")
        results["viewer"] = bench_viewer(sizes.viewer_frames)
    results["targets"] = check_targets(results)
    if json_path:
        from viewer.io.atomic import write_bytes_atomic

        write_bytes_atomic(json_path, json.dumps(results, indent=2, default=float).encode("utf-8"))
    if plot_path:
        plot(results, plot_path)
    return results
