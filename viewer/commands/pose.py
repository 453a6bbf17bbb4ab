"""``psd pose``: the deformed vertices at a pose, as ``.npy`` (world space) and/or OBJ (the mesh to sculpt on)."""

from __future__ import annotations

import numpy as np

from viewer.commands import arguments
from viewer.commands.report import report_result
from viewer.errors import EXIT_OK, PsdError


def register(sub) -> None:
    p = sub.add_parser("pose", help="write deformed vertex positions to a .npy file")
    p.add_argument("rig", metavar="RIG", help=arguments.RIG_HELP)
    arguments.add_pose_options(p)
    p.add_argument("--backend", choices=("cpu", "gpu"), default="cpu")
    p.add_argument("--vertices", metavar="OUT.npy", help="float32 (V, 3) world positions")
    p.add_argument("--obj", metavar="OUT.obj", help="the posed mesh as OBJ (vertices in order, never welded): "
                                                   "the mesh to sculpt on")
    p.add_argument("--fps", type=float, metavar="N",
                   help="with --animation and --vertices: every frame of the clip at N frames per second, as "
                        "(frames, V, 3) float32 (streamed to the file)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="with --fps: the most frames a clip may have (default 10000)")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.io.atomic import check_outputs, write_npy_atomic, writes_directly

    if args.vertices is None and args.obj is None:
        raise PsdError("psd pose needs --vertices OUT.npy or --obj OUT.obj (or both)")
    check_outputs([("--vertices", args.vertices), ("--obj", args.obj)])  # both, before any work: none is left alone
    rig = arguments.load_rig_from_args(args)
    request = arguments.pose_request(rig, args)
    if args.fps is not None:
        return _clip(rig, request, args)
    if args.backend == "gpu":
        from viewer.gpu.readback import deform_gpu

        positions = deform_gpu(rig, **request)
    else:
        positions = rig.deform(**request)
    report_result(rig, request, positions)

    def vertices() -> str:
        write_npy_atomic(args.vertices, np.asarray(positions, dtype=np.float32))
        return f"wrote {args.vertices}: {len(positions)} vertices ({request['mode']}, {args.backend})"

    def obj() -> str:
        from viewer.authoring.examples import write_posed_obj

        return write_posed_obj(args.obj, rig, positions, request["mode"])

    writes = [(path, write) for path, write in ((args.obj, obj), (args.vertices, vertices)) if path is not None]
    # A FIFO or device first, then the OBJ: those can still fail after the check (a FIFO nobody reads; the OBJ's
    # .mtl and texture names, known only now), and then nothing is left behind.
    for _, write in sorted(writes, key=lambda w: not writes_directly(w[0])):
        print(write())
    return EXIT_OK


def _clip(rig, request: dict, args) -> int:
    """``psd pose --animation A --fps F --vertices OUT.npy``: every frame of the clip as ``(frames, V, 3)``, each
    frame deformed, checked and written in turn (``Rig.result_warnings``), the clip's length bounded first."""
    from viewer.commands.framing import MAX_FRAMES, check_clip_length, clip_times
    from viewer.io.atomic import write_npy_frames_atomic

    if request.get("animation") is None:
        raise PsdError("--fps needs --animation NAME|INDEX (a clip to pose frame by frame)")
    if args.vertices is None or args.obj is not None:
        raise PsdError("--fps writes the clip's frames with --vertices OUT.npy (and no --obj)")
    if args.backend != "cpu":
        raise PsdError("--fps poses on the CPU: leave --backend gpu out")
    count = check_clip_length(rig, request["animation"], args.fps, args.max_frames or MAX_FRAMES)
    times = clip_times(rig, request["animation"], args.fps)

    def frames():
        for t in times:
            frame = dict(request, time=float(t))
            positions = rig.deform(**frame)
            report_result(rig, frame, positions)
            yield positions

    write_npy_frames_atomic(args.vertices, (count, rig.vertex_count, 3), frames())
    print(f"wrote {args.vertices}: {count} frames x {rig.vertex_count} vertices at {args.fps:g} fps "
          f"(t = 0 .. {times[-1]:.6g} s, {request['mode']})")
    return EXIT_OK
