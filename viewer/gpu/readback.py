"""``psd pose --backend gpu``: the same contract as the CPU backend, positions read back by transform feedback."""

from __future__ import annotations

import numpy as np

from viewer.gpu.context import create_headless_context
from viewer.gpu.renderer import MeshRenderer


def deform_gpu(rig, pose=None, *, mode=None, weights=None, animation=None, time=0.0) -> np.ndarray:
    """World-space positions ``(V, 3) float32`` of ``rig`` at a pose, computed by the vertex shader.

    Loading and solving happen on the CPU before any GL call, so a GL failure (raised as GLBackendError with the
    backend tried and the fix) loses nothing: ``--backend cpu`` gives the same answer.
    """
    mode = rig.check_mode(mode)
    static = rig.static_inputs(mode)
    frame = rig.frame_inputs(pose, mode=mode, weights=weights, animation=animation, time=time)
    ctx = create_headless_context()
    renderer = MeshRenderer(ctx, static)
    try:
        renderer.update(frame)
        return renderer.read_positions()
    finally:
        renderer.release()
        ctx.release()
