"""``psd render``: single frames, side-by-side comparisons, clips and contact sheets, headless.

Everything is solved on the CPU first (``Rig``); one :class:`~viewer.gpu.session.RenderSession` draws the whole job.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from viewer.commands import arguments
from viewer.commands.framing import (
    check_sheet_size,
    clip_times,
    deformed_points,
    fit_view,
    frame_requests,
    framing_requests,
    sheet_poses,
)
from viewer.commands.pictures import FRAME_SIZE, SHEET_CELL, frame_image, render_sheet
from viewer.commands.report import warn
from viewer.errors import EXIT_OK, PsdError
from viewer.gpu.renderer import DrawStyle
from viewer.gpu.session import RenderSession
from viewer.io.images import image_format, is_animation_file, save_animation, save_image, sequence_path, sequence_pattern


def register(sub) -> None:
    p = sub.add_parser("render", help="render a pose (or a contact sheet) to PNG, headless")
    p.add_argument("rig", metavar="RIG", help=arguments.RIG_HELP)
    arguments.add_pose_options(p)
    p.add_argument("--out", required=True, metavar="FRAME.png",
                   help="image to write (atomically), in the format of its extension (.png .jpg .webp .bmp .tif "
                        ".gif .apng); with --fps, a numbered name (frames/walk_%%04d.png) or an animated .gif/.apng")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="the written image's size, exactly (default 960x720; --compare halves it between the two "
                        "panels); with --sheet, each panel's size (default 300x300)")
    p.add_argument("--camera", metavar="AZIMUTH,ELEVATION,DISTANCE",
                   help="degrees, degrees, scene units around the target (default: a tight framing, over the whole "
                        "clip for --animation)")
    p.add_argument("--target", metavar="X,Y,Z", help="the point the camera looks at (scene units), e.g. a joint")
    p.add_argument("--label", action="store_true", help="draw each panel's mode and pose inside it")
    p.add_argument("--fps", type=float, metavar="N",
                   help="with --animation: render every frame of the clip at N frames per second")
    arguments.add_compare_option(p)
    p.add_argument("--heatmap", action="store_true", help="colour by corrective displacement magnitude")
    p.add_argument("--wireframe", action="store_true", help="overlay the mesh edges")
    p.add_argument("--sheet", action="store_true", help="contact sheet of the examples and poses between them")
    p.set_defaults(run=run)


def run(args) -> int:
    image_format(args.out)  # before any work: a name we cannot write is refused first
    orbit = arguments.parse_camera(args.camera)
    target = arguments.parse_target(args.target)
    size = arguments.parse_size(args.size) if args.size is not None else None
    rig = arguments.load_rig_from_args(args, whole_scene=True)
    style = DrawStyle(heatmap=args.heatmap, wireframe=args.wireframe)
    if args.sheet:
        if rig.pose_space is None or not rig.pose_space.examples:
            raise PsdError("--sheet needs a rig with examples (extras.psd); this file has none", file=rig.source,
                           pointer="/extras/psd/examples")
        check_sheet_size(len(sheet_poses(rig)), size or SHEET_CELL, option="--size")
        image = render_sheet(rig, cell=size or SHEET_CELL, style=style, orbit=orbit, warn=warn, target=target)
        save_image(args.out, image)
        print(f"wrote {args.out}: contact sheet {image.shape[1]}x{image.shape[0]}")
    else:
        print(render_frames(rig, arguments.pose_request(rig, args), out=args.out, size=size, compare=args.compare,
                            orbit=orbit, style=style, warn=warn, label=args.label, target=target, fps=args.fps))
    return EXIT_OK


def render_frames(rig, request: Mapping, *, out, size: tuple[int, int] | None = None, compare: str | None = None,
                  orbit: tuple[float, float, float] | None = None, style: DrawStyle | None = None,
                  warn: Callable[[str], None] | None = None, label: bool = False, target=None,
                  fps: float | None = None) -> str:
    """One frame of ``request`` (``Rig.frame_inputs`` keywords plus ``mode``), or a ``compare`` pair with that mode
    on the left, written to ``out``; with ``fps`` (an animated request) every frame of the clip, as numbered files
    (``out`` holds ``%04d``) or one animated GIF / APNG. Returns what was written, for the user.

    Parameters
    ----------
    size : (width, height) of the written image, :data:`FRAME_SIZE` when None; a compare pair splits the width
    orbit : (azimuth°, elevation°, distance) or None (a tight framing of every panel's vertices, over the whole
        clip for an animated request)
    label : draw each panel's caption (mode and pose) inside it
    target : (3,) point the camera looks at (``--target``), or None
    warn : callable(str), optional: where the result reports go (``Rig.result_warnings``)
    """
    size = size or FRAME_SIZE
    sequence = fps is not None
    if sequence:
        if request.get("animation") is None:
            raise PsdError("--fps needs --animation NAME|INDEX (a clip to render frame by frame)")
        if not (np.isfinite(fps) and 0 < fps <= 1000):
            raise PsdError(f"--fps {fps:g}: expected a rate in (0, 1000] frames per second")
        times = clip_times(rig, request["animation"], fps)
        check_sequence_output(out, len(times))
        frames = [frame_requests(rig, dict(request, time=t), compare) for t in times]
    else:
        frames = [frame_requests(rig, request, compare)]
    panel_aspect = (size[0] // 2 if len(frames[0]) == 2 else size[0]) / size[1]
    checked = frames[0] if not sequence else [r for f in frames for r in f]
    framing = framing_requests(rig, frames[0]) + ([r for f in frames[1:] for r in f] if sequence else [])
    view = fit_view(orbit, deformed_points(rig, framing, warn, check=checked), panel_aspect, target)
    with RenderSession(rig, style) as session:
        images = [frame_image(session, f, view, size, label) for f in frames]
    if not sequence:
        save_image(out, images[0])
        return f"wrote {out}: {size[0]}x{size[1]}"
    return write_sequence(out, images, fps)


def check_sequence_output(out, count: int) -> None:
    """A clip goes to numbered files (``%04d`` in the name) or one animated ``.gif`` / ``.apng``."""
    name = str(out)
    if is_animation_file(name):
        return
    if sequence_pattern(name) is None:
        raise PsdError(f"--out {name!r}: a clip of {count} frames needs a numbered name such as frames/walk_%04d.png, "
                       "or an animated .gif or .apng")


def write_sequence(out, images: list[np.ndarray], fps: float) -> str:
    name = str(out)
    if is_animation_file(name):
        save_animation(name, images, fps)
        return f"wrote {name}: {len(images)} frames at {fps:g} fps, {images[0].shape[1]}x{images[0].shape[0]}"
    paths = [sequence_path(name, k) for k in range(len(images))]
    for path, image in zip(paths, images):
        save_image(path, image)
    return f"wrote {len(images)} frames {paths[0]} .. {paths[-1]}: {images[0].shape[1]}x{images[0].shape[0]}"
