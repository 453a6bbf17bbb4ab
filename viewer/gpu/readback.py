"""Deform a rig on the GPU and read the vertices back (``psd pose --backend gpu``, tests).

The positions come from transform feedback of ``shaders/mesh.vert``, the program that draws, so they are what
the viewer shows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import moderngl
import numpy as np

from viewer.gpu.context import create_headless_context
from viewer.gpu.renderer import MeshRenderer


def deform_gpu_with_normals(rig, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
                            weights: Sequence[float] | None = None, animation: int | None = None, time: float = 0.0,
                            joints: Mapping | None = None,
                            ctx: moderngl.Context | None = None) -> tuple[np.ndarray, np.ndarray]:
    """GPU twin of ``Rig.deform_with_normals``: ``(V, 3) float32`` world positions and unit normals.

    Parameters
    ----------
    rig : viewer.core.rig.Rig
    pose, mode, weights, animation, time, joints
        As ``Rig.frame_inputs``.
    ctx : moderngl.Context, optional
        A context to use; by default a headless one is created and released.

    Raises
    ------
    GLBackendError
        When no context can be made or the mesh does not fit the context's limits.
    """
    own = ctx is None
    ctx = create_headless_context() if own else ctx
    renderer = None
    try:
        renderer = MeshRenderer(ctx, rig.static_inputs(mode))
        renderer.update(rig.frame_inputs(pose, mode=mode, weights=weights, animation=animation, time=time,
                                         joints=joints))
        return renderer.read_positions(), renderer.read_normals()
    finally:
        if renderer is not None:
            renderer.release()
        if own:
            ctx.release()


def deform_gpu(rig, pose: Mapping[str, float] | None = None, *, mode: str | None = None,
               weights: Sequence[float] | None = None, animation: int | None = None, time: float = 0.0,
               joints: Mapping | None = None, ctx: moderngl.Context | None = None) -> np.ndarray:
    """GPU twin of ``Rig.deform``: world-space deformed positions ``(V, 3) float32``."""
    return deform_gpu_with_normals(rig, pose, mode=mode, weights=weights, animation=animation, time=time,
                                   joints=joints, ctx=ctx)[0]
