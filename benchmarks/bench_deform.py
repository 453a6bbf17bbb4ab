"""Per-frame deformation time, CPU (numpy ``deform_cpu``) vs GPU (vertex shader + transform feedback), on a
synthetic skinned mesh: default 100k vertices x 32 examples, 4 influences, 24 joints.

    python benchmarks/bench_deform.py [--vertices 100000] [--examples 32] [--repeats 15]

GPU "deform" = update (bones + activations) + transform feedback pass + ctx.finish(); "+readback" adds copying
the positions and normals back. Medians of the repeats after a warm-up (the first frame compiles the shaders,
PERFORMANCE.md trap 5). Weighted PSD evaluates the kernels per vertex on both sides.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

# PERFORMANCE.md trap 7: OPENBLAS_CORETYPE slows numpy here; a benchmark may unset it for its own process.
os.environ.pop("OPENBLAS_CORETYPE", None)

import numpy as np  # noqa: E402

from viewer.core.deform import bone_texture_data, deform_cpu  # noqa: E402
from viewer.core.frame import ACTIVATION_UNIFORM, ACTIVATION_WEIGHTED, FrameInputs, StaticInputs, WeightedParams  # noqa: E402


def synthetic(vertices: int, examples: int, *, joints: int = 24, axes: int = 4, weighted: bool = False, seed: int = 0):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1, 1, size=(vertices, 3)).astype(np.float32)
    normals = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    indices = rng.integers(0, vertices, size=(vertices * 2, 3)).astype(np.uint32)
    joint_ids = rng.integers(0, joints, size=(vertices, 4)).astype(np.uint16)
    weights = rng.random((vertices, 4)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    coefficients = (0.01 * rng.normal(size=(vertices, examples, 3))).astype(np.float32)
    params = None
    if weighted:
        params = WeightedParams(rng.uniform(-1, 1, (examples, axes)).astype(np.float32),
                                rng.random((vertices, axes)).astype(np.float32), "gaussian", 0.5, -1)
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

    return static, frame


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vertices", type=int, default=100_000)
    parser.add_argument("--examples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()

    from viewer.gpu.context import create_headless_context
    from viewer.gpu.renderer import MeshRenderer

    ctx = create_headless_context()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}")
    print(f"GL: {ctx.info['GL_RENDERER']} / {ctx.info['GL_VERSION']}; numpy {np.__version__}")
    print(f"mesh: {args.vertices} vertices x {args.examples} examples, 4 influences; median of {args.repeats}")
    print(f"{'case':<16}{'CPU deform_cpu':>16}{'GPU deform':>14}{'GPU +readback':>16}{'CPU/GPU':>10}")
    for label, weighted in (("PSD + SSD", False), ("WPSD + SSD", True)):
        static, next_frame = synthetic(args.vertices, args.examples, weighted=weighted)
        frames = [next_frame() for _ in range(4)]
        cpu = median_ms(lambda: deform_cpu(static, frames[0]), args.repeats)
        renderer = MeshRenderer(ctx, static)
        state = {"i": 0}

        def gpu_pass(read: bool):
            state["i"] += 1
            renderer.update(frames[state["i"] % len(frames)])
            if read:
                renderer.read_positions()
                renderer.read_normals()
            else:
                # transform feedback without copying back: the deformation the draw would do
                program, vao = renderer._program("feedback")
                renderer._bind(program)
                from viewer.gpu.context import parking_framebuffer

                parking_framebuffer(ctx).use()
                if renderer._feedback_buffer is None:
                    renderer._feedback_buffer = ctx.buffer(reserve=renderer.vertex_count * 24)
                vao.transform(renderer._feedback_buffer, mode=0, vertices=renderer.vertex_count)
                ctx.finish()

        gpu = median_ms(lambda: gpu_pass(False), args.repeats)
        gpu_read = median_ms(lambda: gpu_pass(True), args.repeats)
        renderer.release()
        print(f"{label:<16}{cpu:>13.1f} ms{gpu:>11.1f} ms{gpu_read:>13.1f} ms{cpu / gpu:>9.2f}x")
    ctx.release()


if __name__ == "__main__":
    main()
