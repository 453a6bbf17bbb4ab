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
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.io.atomic import check_outputs, write_npy_atomic

    if args.vertices is None and args.obj is None:
        raise PsdError("psd pose needs --vertices OUT.npy or --obj OUT.obj (or both)")
    check_outputs([("--vertices", args.vertices), ("--obj", args.obj)])  # both, before any work: none is left alone
    rig = arguments.load_rig_from_args(args)
    request = arguments.pose_request(rig, args)
    if args.backend == "gpu":
        from viewer.gpu.readback import deform_gpu

        positions = deform_gpu(rig, **request)
    else:
        positions = rig.deform(**request)
    report_result(rig, request, positions)
    if args.vertices is not None:
        write_npy_atomic(args.vertices, np.asarray(positions, dtype=np.float32))
        print(f"wrote {args.vertices}: {len(positions)} vertices ({request['mode']}, {args.backend})")
    if args.obj is not None:
        from viewer.authoring.examples import write_posed_obj

        print(write_posed_obj(args.obj, rig, positions, request["mode"]))
    return EXIT_OK
