"""The one place that creates OpenGL contexts.

Two ways in, both OpenGL 3.3 core or newer:

- :func:`create_headless_context` — a standalone context through EGL (no display; Mesa llvmpipe on CI).
- :func:`wrap_current_context` — the context a window (glfw) made current, wrapped by moderngl.

Limits the renderer checks *before* it uploads anything are read into ``viewer.gpu.shader_plan.GLLimits``.
``ctx.error`` is sticky (docs/performance.md trap 5): :func:`clear_errors` drains it before the call one means to check,
:func:`check_errors` raises :class:`~viewer.errors.GLBackendError` naming what was being done.
"""

from __future__ import annotations

import os

import moderngl

from viewer.errors import GLBackendError

REQUIRED_VERSION = 330  # OpenGL 3.3 core: texelFetch, integer attributes, transform feedback, geometry shaders

_INSTALL_HINT = "install libegl1 and Mesa (apt-get install libegl1 libgl1-mesa-dri)"


def create_headless_context(*, backend: str = "egl") -> moderngl.Context:
    """A standalone OpenGL 3.3+ context with no window.

    Parameters
    ----------
    backend : str
        The glcontext backend to try; ``"egl"`` is the headless one.

    Returns
    -------
    moderngl.Context

    Raises
    ------
    GLBackendError
        When no context can be made, with the backend tried and how to fix it.
    """
    try:
        ctx = moderngl.create_context(standalone=True, backend=backend, require=REQUIRED_VERSION)
    except Exception as error:  # glcontext raises plain Exception / OSError / moderngl.Error by platform
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise GLBackendError(
            f"could not create an OpenGL 3.3 context through EGL (tried backend {backend}): {reason}; {_INSTALL_HINT}"
        ) from error
    _check_version(ctx, f"backend {backend}")
    return ctx


def wrap_current_context() -> moderngl.Context:
    """Wrap the OpenGL context a window made current (the interactive viewer's glfw window).

    Raises
    ------
    GLBackendError
        When there is no current context or it is older than 3.3.
    """
    try:
        ctx = moderngl.create_context(require=REQUIRED_VERSION)
    except Exception as error:
        display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        hint = ("update the graphics driver" if display else
                "no display is set (DISPLAY / WAYLAND_DISPLAY): run under a desktop or xvfb-run, or use psd render")
        raise GLBackendError(
            f"could not use the window's OpenGL context (backend: glfw window, needs OpenGL 3.3 core): "
            f"{str(error).strip() or type(error).__name__}; {hint}"
        ) from error
    _check_version(ctx, "the window's context")
    return ctx


def make_current(ctx: moderngl.Context) -> moderngl.Context:
    """Make ``ctx`` the current context of this thread again and return it.

    Creating a second standalone context makes that one current, and releasing it leaves none current: a caller
    that keeps its own context (the test session, a window that ran a headless ``psd render`` job) calls this
    before using it again.
    """
    ctx.__enter__()
    return ctx


def _check_version(ctx: moderngl.Context, where: str) -> None:
    if ctx.version_code < REQUIRED_VERSION:
        version = ctx.info.get("GL_VERSION", str(ctx.version_code))
        ctx.release()
        raise GLBackendError(f"OpenGL {version} from {where} is older than the 3.3 the viewer needs; {_INSTALL_HINT}")


def clear_errors(ctx: moderngl.Context) -> None:
    """Drain the sticky GL error flag(s) so the next :func:`check_errors` sees only what follows."""
    for _ in range(16):  # a driver may queue one flag per error kind
        if ctx.error == "GL_NO_ERROR":
            return


def check_errors(ctx: moderngl.Context, what: str) -> None:
    """Raise :class:`GLBackendError` if a GL error is pending, naming ``what`` was being done."""
    error = ctx.error
    if error != "GL_NO_ERROR":
        clear_errors(ctx)
        raise GLBackendError(
            f"OpenGL reported {error} after {what} (renderer {ctx.info.get('GL_RENDERER', '?')}); the sizes were "
            f"checked against this context's limits first, so the driver refused it (out of memory, or a driver "
            f"limit): use smaller sizes or update the driver")


def parking_framebuffer(ctx: moderngl.Context) -> moderngl.Framebuffer:
    """A 1×1 framebuffer owned by the context (kept in ``ctx.extra["psd_parking_fbo"]``), never released by us.

    Two uses: transform feedback on a standalone EGL context writes nothing unless *some* framebuffer is bound
    (docs/performance.md trap 1); and before releasing a framebuffer that is bound, bind this one instead, because
    moderngl re-binds ``ctx.fbo`` after creating objects and a deleted name there is ``GL_INVALID_OPERATION``.
    """
    if ctx.extra is None:
        ctx.extra = {}
    store = ctx.extra if isinstance(ctx.extra, dict) else {}
    fbo = store.get("psd_parking_fbo")
    if fbo is None:
        fbo = ctx.simple_framebuffer((1, 1))
        store["psd_parking_fbo"] = fbo
    return fbo


def release_framebuffer(ctx: moderngl.Context, fbo: moderngl.Framebuffer, restore: moderngl.Framebuffer | None) -> None:
    """Release ``fbo`` and bind ``restore`` (or the parking framebuffer when there is none)."""
    (restore if restore is not None and restore is not fbo else parking_framebuffer(ctx)).use()
    fbo.release()
