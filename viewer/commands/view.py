"""``psd view``: the interactive viewer, or a picture where there is no display.

The rig is loaded first (a bad file is one line and status 2, as for every command), then a window is tried; where
none can be made (no display, no GL 3.3 window) the command says so and renders the rig's contact sheet (a file
without examples: one frame at its default pose) instead, so a headless machine still gets a picture.
"""

from __future__ import annotations

import os

from viewer.commands import arguments
from viewer.errors import EXIT_OK, PsdError

DEFAULT_SIZE = "1280x800"  # the window's size the first time; later the remembered one, unless --size is given


def register(sub) -> None:
    p = sub.add_parser("view", help="open the interactive viewer (default: the bundled arm)")
    p.add_argument("rig", metavar="RIG", nargs="?",
                   help=arguments.RIG_HELP + " (default: the last file opened, else arm)")
    p.add_argument("--frames", type=int, metavar="N",
                   help="run N frames, then exit and print the median and 95th-percentile frame times")
    p.add_argument("--split", action="store_true", help="start in split view (the compare mode on the left)")
    p.add_argument("--sweep", metavar="AXIS",
                   help="move AXIS across its range over the frames, as a user dragging its slider (with --frames)")
    p.add_argument("--screenshot", metavar="OUT.png", help="save the window after the last frame")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="window size (default: the last one used, at first 1280x800)")
    p.add_argument("--animation", metavar="NAME|INDEX",
                   help="start playing this glTF animation (the rig's clips: psd info lists them)")
    p.add_argument("--time", type=float, metavar="SECONDS",
                   help="with --animation: start paused at this time of the clip")
    p.add_argument("--fallback", metavar="PICTURE.png", default=None,
                   help="where there is no display, render a picture here instead (default out/<rig>_sheet.png)")
    arguments.add_storage_options(p)
    p.set_defaults(run=run)


def window_size(text: str) -> tuple[int, int]:
    """``--size`` of the window: ``"1280x800"`` → ``(1280, 800)`` within the window limits."""
    from viewer.app.settings import MAX_WINDOW, MIN_WINDOW

    return arguments.parse_size(text, minimum=MIN_WINDOW, maximum=MAX_WINDOW, example=DEFAULT_SIZE)


def run(args) -> int:
    from viewer.app.settings import load_settings
    from viewer.io.atomic import check_outputs
    from viewer.io.images import image_format
    from viewer.io.rigs import load_rig
    from viewer.paths import resolve_rig

    settings = load_settings()
    rig_path = resolve_rig(args.rig)
    if args.rig is None and settings.last_file and os.path.isfile(settings.last_file):
        rig_path = settings.last_file
        print(f"psd view: reopening {rig_path}", flush=True)
    size = window_size(args.size) if args.size is not None else settings.window_size
    if args.frames is not None and args.frames < 1:
        raise PsdError(f"--frames {args.frames}: expected a positive number of frames")
    for option, path in (("--screenshot", args.screenshot), ("--fallback", args.fallback)):
        if path is not None:
            if not str(path).strip():
                raise PsdError(f"{option} {str(path)!r}: expected a file name such as out/view.png")
            image_format(path)  # a name Pillow cannot write is refused before the window opens
        check_outputs([(option, path)])  # one at a time: only one of them is written
    rig = arguments.with_overrides(load_rig(rig_path, whole_scene=True, editable=True), args)  # (the live link)
    clip = start_clip(rig, args.animation, args.time)

    from viewer.app.launch import display_problem, open_window

    problem = display_problem()
    if problem is not None:
        print(f"psd view: {problem}; cannot open a window", flush=True)
        return fallback_picture(rig, args, clip)
    from viewer.app.state import ViewerState

    state = ViewerState(rig, rig_path)
    if args.split:
        state.set_split(True)
    if clip is not None:
        state.set_animation(clip[0])
        if clip[1] is not None:
            state.set_time(clip[1])
            state.play(False)
    code, summary = open_window(state, size=size, frames=args.frames, screenshot=args.screenshot, sweep=args.sweep,
                                settings=settings if args.frames is None else None)
    if summary:
        print(f"psd view: {summary}", flush=True)
    return code


def start_clip(rig, animation, time) -> tuple[int, float | None] | None:
    """``--animation``/``--time``: the clip's index and the paused start time (None: play from 0), checked the way
    ``psd render`` checks them (an unknown clip lists the file's; a time outside the clip is a warning)."""
    from viewer.commands.report import warn
    from viewer.commands.requests import resolve

    if animation is None and time is None:
        return None
    return resolve(rig, animation=animation, time=time, warn=warn)["animation"], time


def fallback_picture(rig, args, clip: tuple[int, float | None] | None = None) -> int:
    """Where there is no window: the contact sheet of the rig's examples, or one frame of a file without any (or of
    the ``--animation`` clip at ``--time``, default 0), at ``--fallback`` (or the requested ``--screenshot``: the
    caller asked for a file there)."""
    from viewer.commands.framing import deformed_points, fit_view
    from viewer.commands.pictures import FRAME_SIZE, frame_image, render_sheet
    from viewer.commands.report import warn
    from viewer.gpu.session import RenderSession
    from viewer.io.atomic import check_outputs
    from viewer.io.images import save_image
    from viewer.paths import rig_display_name

    what = "sheet" if clip is None else "".join(c if c.isalnum() or c in "-_" else "_" for c in
                                               rig.scene.animations[clip[0]].name or f"animation{clip[0]}")
    out = args.fallback or args.screenshot or os.path.join("out", f"{rig_display_name(rig.source)}_{what}.png")
    check_outputs([out])  # the default name too, before anything is drawn
    if clip is not None:  # the frame psd render --animation --time --label draws
        from viewer.commands.render import render_frames

        request = {"pose": None, "mode": rig.default_mode, "animation": clip[0], "time": clip[1] or 0.0}
        render_frames(rig, request, out=out, warn=warn, label=True)
        name = rig.scene.animations[clip[0]].name or f"animation {clip[0]}"
        print(f"psd view: rendered {rig_display_name(rig.source)} in {name} at {clip[1] or 0.0:g} s to {out} instead "
              "of the window", flush=True)
        return EXIT_OK
    if rig.pose_space is not None and rig.pose_space.examples:
        save_image(out, render_sheet(rig, warn=warn))
        print(f"psd view: rendered a contact sheet to {out} instead of the window", flush=True)
        return EXIT_OK
    request = {"pose": None, "mode": rig.default_mode}
    view = fit_view(None, deformed_points(rig, [request], warn), FRAME_SIZE[0] / FRAME_SIZE[1])
    with RenderSession(rig) as session:
        save_image(out, frame_image(session, [request], view, FRAME_SIZE, label=True))
    print(f"psd view: rendered {rig_display_name(rig.source)} at its rest pose to {out} instead of the window "
          "(the file has no pose-space examples for a contact sheet)", flush=True)
    return EXIT_OK
