"""``psd render``: single frames, side-by-side comparisons, clips and contact sheets, headless.

Everything is solved on the CPU first (``Rig``); one :class:`~viewer.gpu.session.RenderSession` draws the whole job.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from viewer.commands import arguments
from viewer.commands.framing import (
    MAX_FRAMES,
    check_clip_length,
    check_sheet_size,
    clip_times,
    deformed_points,
    fit_view,
    frame_requests,
    framing_requests,
    sheet_poses,
)
from viewer.commands.report import warn
from viewer.core.camera import framing_sample
from viewer.errors import EXIT_OK, PsdError

# The renderer, the pictures and the image files (moderngl, Pillow, the shader sources) are imported by the functions
# that use them: every psd command imports this module for its parser, and psd pose should not pay for them.
if TYPE_CHECKING:
    from viewer.gpu.renderer import DrawStyle

#: An animated GIF / APNG is built in memory (Pillow holds every frame, and so do we): at most this many pixels in
#: all (512 MiB of RGBA a copy). Numbered frames have no such bound: each is written as it is rendered.
ANIMATION_MAX_PIXELS = 128_000_000
#: The longest frame each animated format can say (ms): GIF's delay is 16 bits of 1/100 s, APNG's (as Pillow
#: writes it) 16 bits of 1/1000 s.
ANIMATION_LONGEST_FRAME_MS = {".gif": 655_350.0, ".apng": 65_535.0}
#: Fitting one camera to a clip: frames deformed per batch, and the most points kept between batches.
FRAMING_BATCH = 64
FRAMING_MAX_POINTS = 4_000_000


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
    p.add_argument("--max-frames", type=int, default=MAX_FRAMES, metavar="N",
                   help=f"with --fps: the most frames a clip may have (default {MAX_FRAMES}; each numbered frame is "
                        "written as it is rendered)")
    arguments.add_compare_option(p)
    p.add_argument("--heatmap", action="store_true", help="colour by corrective displacement magnitude")
    p.add_argument("--wireframe", action="store_true", help="overlay the mesh edges")
    p.add_argument("--sheet", action="store_true", help="contact sheet of the examples and poses between them")
    p.add_argument("--reference", metavar="MESH.obj|.npy",
                   help="colour each vertex by its distance to this mesh at the pose (the same vertices in the same "
                        "order: a frame of the sequence psd fit read, psd pose --obj), world units on the legend")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.commands.pictures import SHEET_CELL, render_sheet
    from viewer.gpu.renderer import DrawStyle
    from viewer.io.atomic import check_outputs
    from viewer.io.images import image_format, is_animation_file, save_image

    if args.fps is None or is_animation_file(args.out):  # numbered frames are checked once their count is known
        check_outputs([("--out", args.out)])
    image_format(args.out)  # before any work: a name we cannot write is refused first
    orbit = arguments.parse_camera(args.camera)
    target = arguments.parse_target(args.target)
    size = arguments.parse_size(args.size) if args.size is not None else None
    rig = arguments.load_rig_from_args(args, whole_scene=True)
    style = DrawStyle(heatmap=args.heatmap, wireframe=args.wireframe)
    if args.reference is not None:
        print(render_reference(rig, arguments.pose_request(rig, args), args.reference, out=args.out, size=size,
                               orbit=orbit, wireframe=args.wireframe, label=args.label, target=target,
                               refused=[o for o, given in (("--sheet", args.sheet), ("--fps", args.fps is not None),
                                                            ("--compare", args.compare)) if given]))
    elif args.sheet:
        if rig.pose_space is None or not rig.pose_space.examples:
            raise PsdError("--sheet needs a rig with examples (extras.psd); this file has none", file=rig.source,
                           pointer="/extras/psd/examples")
        check_sheet_size(len(sheet_poses(rig)), size or SHEET_CELL, option="--size")
        image = render_sheet(rig, cell=size or SHEET_CELL, style=style, orbit=orbit, warn=warn, target=target)
        save_image(args.out, image)
        print(f"wrote {args.out}: contact sheet {image.shape[1]}x{image.shape[0]}")
    else:
        print(render_frames(rig, arguments.pose_request(rig, args), out=args.out, size=size, compare=args.compare,
                            orbit=orbit, style=style, warn=warn, label=args.label, target=target, fps=args.fps,
                            max_frames=args.max_frames))
    return EXIT_OK


def render_frames(rig, request: Mapping, *, out, size: tuple[int, int] | None = None, compare: str | None = None,
                  orbit: tuple[float, float, float] | None = None, style: DrawStyle | None = None,
                  warn: Callable[[str], None] | None = None, label: bool = False, target=None,
                  fps: float | None = None, max_frames: int = MAX_FRAMES) -> str:
    """One frame of ``request`` (``Rig.frame_inputs`` keywords plus ``mode``), or a ``compare`` pair with that mode
    on the left, written to ``out``; with ``fps`` (an animated request) every frame of the clip, as numbered files
    (``out`` holds ``%04d``) or one animated GIF / APNG. Returns what was written, for the user.

    A clip is bounded before anything is computed: at most ``max_frames`` frames (:data:`MAX_FRAMES` by default),
    and an animated file, which is built in memory, at most :data:`ANIMATION_MAX_PIXELS` pixels in all. Numbered
    frames are streamed: each is written (to a temporary beside it) as soon as it is rendered, and all are put in
    place at the end, so a failure half-way leaves none of them.

    Parameters
    ----------
    size : (width, height) of the written image, :data:`FRAME_SIZE` when None; a compare pair splits the width
    orbit : (azimuth°, elevation°, distance) or None (a tight framing of every panel's vertices, over the whole
        clip for an animated request)
    label : draw each panel's caption (mode and pose) inside it
    target : (3,) point the camera looks at (``--target``), or None
    warn : callable(str), optional: where the result reports go (``Rig.result_warnings``)
    """
    from viewer.commands.pictures import FRAME_SIZE, frame_image
    from viewer.gpu.session import RenderSession
    from viewer.io.atomic import StagedOutputs
    from viewer.io.images import (
        encode_image,
        image_format,
        is_animation_file,
        save_animation,
        save_image,
        sequence_path,
    )

    size = size or FRAME_SIZE
    if fps is None:
        frames = [frame_requests(rig, request, compare)]
        view = fit_view(orbit, deformed_points(rig, framing_requests(rig, frames[0]), warn, check=frames[0]),
                        _aspect(frames[0], size), target)
        with RenderSession(rig, style) as session:
            image = frame_image(session, frames[0], view, size, label)
        save_image(out, image)
        return f"wrote {out}: {size[0]}x{size[1]}"
    if request.get("animation") is None:
        raise PsdError("--fps needs --animation NAME|INDEX (a clip to render frame by frame)")
    if not (np.isfinite(fps) and 0 < fps <= 1000):
        raise PsdError(f"--fps {fps:g}: expected a rate in (0, 1000] frames per second")
    count = check_clip(rig, request["animation"], fps, size, out, max_frames)
    animated = is_animation_file(out)
    paths = [] if animated else [sequence_path(str(out), k) for k in range(count)]
    staged = StagedOutputs([("--out", p) for p in paths])  # every frame's name checked before any work
    times = clip_times(rig, request["animation"], fps)
    frames = [frame_requests(rig, dict(request, time=t), compare) for t in times]
    view = fit_view(orbit, clip_points(rig, frames, warn), _aspect(frames[0], size), target)
    images = []
    with staged, RenderSession(rig, style) as session:
        for k, f in enumerate(frames):
            image = frame_image(session, f, view, size, label)
            if animated:
                images.append(image)
            else:
                staged.write(paths[k], encode_image(image, image_format(paths[k])))
    if animated:
        save_animation(str(out), images, fps)
        return f"wrote {out}: {len(images)} frames at {fps:g} fps, {size[0]}x{size[1]}"
    return f"wrote {len(paths)} frames {paths[0]} .. {paths[-1]}: {size[0]}x{size[1]}"


def _aspect(panels: list, size: tuple[int, int]) -> float:
    return (size[0] // 2 if len(panels) == 2 else size[0]) / size[1]


def check_clip(rig, animation: int, fps: float, size: tuple[int, int], out, max_frames: int = MAX_FRAMES) -> int:
    """The number of frames of clip ``animation`` at ``fps``, refused before any of them is computed when it is
    over ``max_frames`` (``--max-frames``), or, for an animated ``.gif`` / ``.apng`` (built in memory), when its
    pixels are over :data:`ANIMATION_MAX_PIXELS`; and ``out`` checked for a clip (a numbered name or an animated
    file)."""
    from viewer.io.images import is_animation_file, sequence_pattern

    name = str(out)
    count = check_clip_length(rig, animation, fps, max_frames)
    if is_animation_file(name):
        ext = os.path.splitext(name)[1].lower()
        longest = ANIMATION_LONGEST_FRAME_MS[ext]
        if 1000.0 / fps > longest:
            raise PsdError(f"--fps {fps:g}: a frame of an animated {ext} lasts at most {longest / 1000:g} s (its delay "
                           f"field), so --fps must be at least {1000.0 / longest:.3g}; or write numbered frames")
        pixels = count * size[0] * size[1]
        if pixels > ANIMATION_MAX_PIXELS:
            raise PsdError(f"--out {name!r}: an animated {os.path.splitext(name)[1]} is built in memory, and {count} "
                           f"frames of {size[0]}x{size[1]} are {pixels / 1e6:.0f} Mpx, over its limit of "
                           f"{ANIMATION_MAX_PIXELS / 1e6:.0f} Mpx: write numbered frames instead (--out "
                           "frames/clip_%04d.png, each written as it is rendered), or lower --fps or --size")
        return count
    if sequence_pattern(name) is None:
        raise PsdError(f"--out {name!r}: a clip of {count} frames needs a numbered name such as frames/walk_%04d.png, "
                       "or an animated .gif or .apng")
    return count


def clip_points(rig, frames: list[list[dict]], warn: Callable[[str], None] | None = None) -> np.ndarray:
    """The vertices one camera is fitted to over a clip: the first frame's framing (its panels and the clip sampled
    end to end), then every frame, each result checked (``Rig.result_warnings``); deformed a batch of frames at a
    time and thinned (``framing_sample``: every axis extreme kept) whenever the cloud passes
    :data:`FRAMING_MAX_POINTS`, so a long clip of a large mesh is never held whole."""
    cloud = deformed_points(rig, framing_requests(rig, frames[0]), warn, check=frames[0])
    for start in range(1, len(frames), FRAMING_BATCH):
        batch = [r for f in frames[start:start + FRAMING_BATCH] for r in f]
        cloud = np.concatenate([cloud, deformed_points(rig, batch, warn)])
        if len(cloud) > FRAMING_MAX_POINTS:
            cloud = framing_sample(cloud, FRAMING_MAX_POINTS // 2)
    return cloud


def render_reference(rig, request: Mapping, reference, *, out, size=None, orbit=None, wireframe: bool = False,
                     label: bool = False, target=None, refused=()) -> str:
    """``psd render --reference MESH``: one frame coloured by each vertex's distance to ``reference`` (the heat
    ramp from 0 to the largest distance), the legend in world units."""
    from viewer.commands.compose import overlay_legend
    from viewer.commands.framing import deform_keywords, fit_view
    from viewer.commands.pictures import FRAME_SIZE, frame_image
    from viewer.core.shading import heat_ramp
    from viewer.core.ssdr import vertex_distances
    from viewer.gpu.renderer import DrawStyle
    from viewer.gpu.session import RenderSession
    from viewer.io.images import save_image
    from viewer.io.sculpts import read_sculpt

    if refused:
        raise PsdError(f"--reference colours one frame: it does not go with {', '.join(refused)}")
    size = size or FRAME_SIZE
    reference_points = read_sculpt(reference, rig.vertex_count, option="--reference")
    keywords = deform_keywords(request)
    positions = rig.deform(**keywords)
    for text in rig.result_warnings(positions, **keywords):
        warn(text)
    distance = vertex_distances(positions, reference_points)
    scale = float(distance.max(initial=0.0))
    colors = np.ones((rig.vertex_count, 4), np.float32)
    colors[:, :3] = heat_ramp(distance / scale if scale > 0 else distance)
    view = fit_view(orbit, framing_sample(positions), size[0] / size[1], target)
    with RenderSession(rig, DrawStyle(wireframe=wireframe), vertex_colors=colors) as session:
        image = frame_image(session, [dict(request)], view, size, label)
    image = overlay_legend(image, scale, unit=" m")
    save_image(out, image)
    mean = float(distance.mean()) if len(distance) else 0.0
    return (f"wrote {out}: {size[0]}x{size[1]}, distance to {reference}: largest {scale:.4g}, mean {mean:.4g} "
            "(scene units)")
