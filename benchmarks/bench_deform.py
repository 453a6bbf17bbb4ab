"""Per-frame deformation time: CPU (numpy ``deform_cpu``) vs GPU (vertex shader), against the floor and the peer.

    python benchmarks/bench_deform.py [--vertices 100000] [--examples 32] [--repeats 15] [--no-gpu]

Rows: the bundled arm and face rigs (through ``Rig``, as the viewer uses them) and a synthetic skinned mesh
(default 100k vertices x 32 examples, 4 influences, 24 joints), plain PSD and weighted PSD.

Columns (medians of the repeats after a warm-up; the first GL frame compiles shaders, docs/performance.md trap 5):
- ``blend``: the corrective blend alone on the CPU (``pose_space_displacement``), the part PSD adds to skinning;
- ``floor``: reading every stored float32 coefficient once at the memory bandwidth measured in this run;
- ``scipy``: the peer, ``scipy.interpolate.RBFInterpolator`` over the example poses with 3V outputs, evaluated at
  one pose (the same corrective; plain PSD only);
- ``CPU``: the whole ``deform_cpu`` (corrective + skinning of positions and normals);
- ``GPU tf``: pose upload + the vertex program through transform feedback + readback (``psd pose --backend gpu``);
- ``GPU draw``: pose upload + one 1280x800 shaded frame, ``ctx.finish()`` (what the viewer does per frame); bundled
  rigs only (the synthetic mesh's random triangles would measure llvmpipe's fill rate, not deformation).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

# docs/performance.md trap 7: OPENBLAS_CORETYPE slows numpy here; a benchmark may unset it for its own process.
os.environ.pop("OPENBLAS_CORETYPE", None)

import numpy as np  # noqa: E402

from viewer.core.corrective import ALL_VERTICES, pose_space_displacement  # noqa: E402
from viewer.core.deform import deform_cpu  # noqa: E402
from viewer.core.skinning import bone_texture_data  # noqa: E402
from viewer.core.frame import (  # noqa: E402
    ACTIVATION_UNIFORM,
    ACTIVATION_WEIGHTED,
    FrameInputs,
    StaticInputs,
    WeightedParams,
)


def synthetic(vertices: int, examples: int, *, joints: int = 24, axes: int = 4, weighted: bool = False, seed: int = 0):
    """A random skinned mesh with ``examples`` correctives: (static, frame factory, centers, displacements, σ)."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1, 1, size=(vertices, 3)).astype(np.float32)
    normals = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    indices = rng.integers(0, vertices, size=(vertices * 2, 3)).astype(np.uint32)
    joint_ids = rng.integers(0, joints, size=(vertices, 4)).astype(np.uint16)
    weights = rng.random((vertices, 4)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    coefficients = (0.01 * rng.normal(size=(vertices, examples, 3))).astype(np.float32)
    centers = rng.uniform(-1, 1, (examples, axes)).astype(np.float32)
    params = WeightedParams(centers, rng.random((vertices, axes)).astype(np.float32), "gaussian", 0.5, -1) \
        if weighted else None
    static = StaticInputs(positions, normals.astype(np.float32), indices, joint_ids, weights, coefficients, None,
                          weighted=params)

    def frame():
        bones = np.tile(np.eye(4), (joints, 1, 1))
        bones[:, :3, 3] = rng.normal(scale=0.1, size=(joints, 3))
        if weighted:
            return FrameInputs(rng.uniform(-1, 1, axes).astype(np.float32), ACTIVATION_WEIGHTED,
                               bone_texture_data(bones), np.eye(4, dtype=np.float32))
        return FrameInputs(rng.random(examples).astype(np.float32), ACTIVATION_UNIFORM, bone_texture_data(bones),
                           np.eye(4, dtype=np.float32))

    sigma = None if weighted else 0.5  # the peer has no weighted PSD
    return static, frame, centers, coefficients.transpose(1, 0, 2).reshape(examples, -1), sigma


def rig_case(name: str):
    """A bundled rig at random poses: (static, frame factory, centers, displacements, σ)."""
    from viewer.io.rigs import load_rig
    from viewer.paths import bundled_rig

    rig = load_rig(bundled_rig(name))
    static = rig.static_inputs("psd")
    rng = np.random.default_rng(1)
    axes = rig.pose_space.axes

    def frame():
        pose = {a.name: float(rng.uniform(a.min, a.max)) for a in axes}
        return rig.frame_inputs(pose, mode="psd")

    s = rig.solved
    n = len(s.centers)
    displacements = np.concatenate([np.zeros((1, static.vertex_count * 3)),
                                    rig.geometry.targets[[e.target for e in rig.pose_space.examples]].reshape(n - 1, -1)])
    return static, frame, s.centers, displacements, float(s.settings.sigma)


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def bandwidth_gb_s() -> float:
    """Single-pass read bandwidth of numpy on this machine (a 256 MiB float32 sum)."""
    a = np.ones(64 * 2**20, dtype=np.float32)
    ms = median_ms(lambda: a.sum(), 5)
    return a.nbytes / (ms / 1000) / 1e9


def scipy_peer_ms(centers, displacements, sigma: float, repeats: int) -> float:
    from scipy.interpolate import RBFInterpolator

    # scipy's gaussian is exp(-(eps r)^2): eps = 1 / (sqrt(2) sigma) is our exp(-r^2 / (2 sigma^2)).
    interp = RBFInterpolator(np.asarray(centers, np.float64), np.asarray(displacements, np.float64),
                             kernel="gaussian", epsilon=1.0 / (np.sqrt(2.0) * sigma), degree=-1)
    x = np.asarray(centers[:1], np.float64) * 0.5
    return median_ms(lambda: interp(x), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vertices", type=int, default=100_000)
    parser.add_argument("--examples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--no-gpu", action="store_true", help="CPU columns only")
    args = parser.parse_args()

    ctx = None
    if not args.no_gpu:
        from viewer.gpu.context import create_headless_context

        ctx = create_headless_context()
    gbs = bandwidth_gb_s()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}; numpy {np.__version__}")
    if ctx is not None:
        print(f"GL: {ctx.info['GL_RENDERER']} / {ctx.info['GL_VERSION']}")
    print(f"measured read bandwidth: {gbs:.1f} GB/s; medians of {args.repeats}")
    header = (f"{'case':<22}{'V':>8}{'C':>4}{'blend':>9}{'floor':>8}{'scipy':>9}{'CPU':>9}{'GPU tf':>9}"
              f"{'GPU draw':>10}{'blend/floor':>12}{'scipy/blend':>12}{'CPU/GPU tf':>11}")
    print(header)
    print("-" * len(header))

    cases = [("arm (PSD)", lambda: rig_case("arm"), True), ("face (PSD)", lambda: rig_case("face"), True),
             (f"synthetic {args.vertices // 1000}k PSD", lambda: synthetic(args.vertices, args.examples), False),
             (f"synthetic {args.vertices // 1000}k WPSD",
              lambda: synthetic(args.vertices, args.examples, weighted=True), False)]
    for label, make, drawable in cases:
        static, next_frame, centers, displacements, sigma = make()
        frames = [next_frame() for _ in range(4)]
        v, c = static.vertex_count, static.coefficients.shape[1]
        floor = static.coefficients.nbytes / (gbs * 1e9) * 1000
        if frames[0].activation_mode == ACTIVATION_UNIFORM:
            blend = median_ms(lambda: pose_space_displacement(ALL_VERTICES, frames[0].activations, static.coefficients),
                              args.repeats)
        else:
            blend = median_ms(lambda: pose_space_displacement(ALL_VERTICES, frames[0].activations, static.coefficients,
                                                              weighted=static.weighted), args.repeats)
        peer = scipy_peer_ms(centers, displacements, sigma, args.repeats) if sigma is not None else float("nan")
        cpu = median_ms(lambda: deform_cpu(static, frames[0]), args.repeats)
        gpu_tf = gpu_draw = float("nan")
        if ctx is not None:
            from viewer.core.camera import Camera
            from viewer.core.geometry import bounding_box
            from viewer.gpu.offscreen import Offscreen
            from viewer.gpu.renderer import DrawStyle, MeshRenderer

            renderer = MeshRenderer(ctx, static)
            state = {"i": 0}

            def pose_next():
                state["i"] += 1
                renderer.update(frames[state["i"] % len(frames)])

            gpu_tf = median_ms(lambda: (pose_next(), renderer.read_positions(), renderer.read_normals()),
                               args.repeats)
            target = Offscreen(ctx, (1280, 800))
            camera = Camera.framing(*bounding_box(static.rest_positions))
            style = DrawStyle()

            def draw():
                pose_next()
                target.use()
                renderer.draw(camera, target.viewport, style=style)
                ctx.finish()

            if drawable:
                gpu_draw = median_ms(draw, args.repeats)
            target.release()
            renderer.release()
        print(f"{label:<22}{v:>8}{c:>4}{blend:>7.2f}ms{floor:>6.2f}ms{peer:>7.2f}ms{cpu:>7.1f}ms{gpu_tf:>7.1f}ms"
              f"{gpu_draw:>8.1f}ms{blend / floor:>11.1f}x{peer / blend:>11.1f}x{cpu / gpu_tf:>10.2f}x")
    if ctx is not None:
        ctx.release()


if __name__ == "__main__":
    main()
