"""The ``psd`` command: ``info``, ``pose``, ``render``, ``view``, ``check``, ``bench``, and the authoring commands
``joints``, ``axis``, ``example``, ``mirror``, ``tune`` (``viewer.authoring``).

Bad input of any kind exits with status 2 and one line on stderr naming the file and the field; never a traceback.
"""

from __future__ import annotations

import argparse
import io
import os
import re
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from viewer.errors import GLBackendError, PsdError
from viewer.options import parse_pose_items

EXIT_OK = 0
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message):  # noqa: D401
        self.exit(EXIT_BAD_INPUT, f"psd: error: {message} (see {self.prog} --help)\n")


def _add_pose_options(p: argparse.ArgumentParser) -> None:
    from viewer.core.kernels import KERNEL_NAMES
    from viewer.core.modes import MODES
    from viewer.core.posespace import METHODS

    g = p.add_argument_group("pose")
    g.add_argument("--pose", action="append", default=[], metavar="AXIS=VALUE",
                   help="set a pose-space axis (degrees for joint axes); repeatable")
    g.add_argument("--example", metavar="NAME", help="start from the pose of a named example")
    g.add_argument("--joint", action="append", default=[], metavar="JOINT=RX,RY,RZ",
                   help="set a joint's rotation directly: degrees about its local X, Y, Z (applied X first) on top "
                        "of its rest rotation; repeatable")
    g.add_argument("--animation", metavar="NAME|INDEX", help="sample a glTF animation")
    g.add_argument("--time", type=float, default=None, metavar="SECONDS",
                   help="animation time (with --animation; default 0)")
    g.add_argument("--clamp", action="store_true",
                   help="clamp pose values into their axis ranges (default: extrapolate, with a warning)")
    g.add_argument("--weights", metavar="W0,W1,...", help="morph weights for --mode blend")
    g.add_argument("--mode", choices=tuple(MODES),
                   help="ssd: skinning only; blend: shape interpolation; psd: correctives + skinning (default for "
                        "rigs); wpsd: weighted PSD; shepard: Shepard interpolation")
    s = p.add_argument_group("solver (overrides the file's extras.psd.solver)")
    s.add_argument("--method", choices=METHODS)
    s.add_argument("--kernel", choices=KERNEL_NAMES)
    s.add_argument("--sigma", metavar="S|auto", help="kernel width in normalised pose units, or auto (LOO-CV)")
    s.add_argument("--smoothing", type=float, metavar="L", help="Tikhonov regularisation λ")
    s.add_argument("--polynomial", type=int, choices=(-1, 0, 1), help="polynomial tail degree (-1 none)")
    s.add_argument("--weighted", action="store_true", default=None, help="weighted PSD (per-vertex pose distance)")
    s.add_argument("--power", type=float, help="Shepard exponent (default 2)")
    _add_storage_options(p)


def _add_storage_options(p: argparse.ArgumentParser) -> None:
    from viewer.core.storage import PRECISIONS

    t = p.add_argument_group("storage of the per-vertex correctives (docs/gpu.md)")
    t.add_argument("--storage", choices=PRECISIONS, help="float (float32, default) or half (float16, RGBA16F)")
    t.add_argument("--threshold", type=float, metavar="T",
                   help="drop vertices whose largest delta is at most T x the bounding-box diagonal (default 0: "
                        "only vertices nothing moves)")


RIG_HELP = "a .glb/.gltf file, or arm / face for the bundled rigs"
KERNEL_CHOICES = ("gaussian", "linear", "cubic", "thin_plate", "multiquadric", "inverse_multiquadric")
BUNDLED_RIGS = ("arm", "face")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="psd", description="Pose-space deformation viewer and rig toolkit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("info", help="describe a rig or glTF file")
    p.add_argument("rig", metavar="RIG", help=RIG_HELP)
    _add_pose_options(p)

    p = sub.add_parser("pose", help="write deformed vertex positions to a .npy file")
    p.add_argument("rig", metavar="RIG", help=RIG_HELP)
    _add_pose_options(p)
    p.add_argument("--backend", choices=("cpu", "gpu"), default="cpu")
    p.add_argument("--vertices", metavar="OUT.npy", help="float32 (V, 3) world positions")
    p.add_argument("--obj", metavar="OUT.obj", help="the posed mesh as OBJ (vertices in order, never welded): "
                                                   "the mesh to sculpt on")

    p = sub.add_parser("render", help="render a pose (or a contact sheet) to PNG, headless")
    p.add_argument("rig", metavar="RIG", help=RIG_HELP)
    _add_pose_options(p)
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
    p.add_argument("--compare", choices=("ssd", "blend"), help="render the same pose side by side in this mode")
    p.add_argument("--heatmap", action="store_true", help="colour by corrective displacement magnitude")
    p.add_argument("--wireframe", action="store_true", help="overlay the mesh edges")
    p.add_argument("--sheet", action="store_true", help="contact sheet of the examples and poses between them")

    p = sub.add_parser("view", help="open the interactive viewer (default: the bundled arm)")
    p.add_argument("rig", metavar="RIG", nargs="?", help=RIG_HELP + " (default: the last file opened, else arm)")
    p.add_argument("--frames", type=int, metavar="N",
                   help="run N frames, then exit and print the median and 95th-percentile frame times")
    p.add_argument("--split", action="store_true", help="start in split view (the compare mode on the left)")
    p.add_argument("--sweep", metavar="AXIS",
                   help="move AXIS across its range over the frames, as a user dragging its slider (with --frames)")
    p.add_argument("--screenshot", metavar="OUT.png", help="save the window after the last frame")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="window size (default: the last one used, at first 1280x800)")
    p.add_argument("--fallback", metavar="SHEET.png", default=None,
                   help="where there is no display, render a contact sheet here instead (default out/<rig>_sheet.png)")
    _add_storage_options(p)

    p = sub.add_parser("joints", help="every node as a tree: joints, parents, skins, rest rotations, positions")
    p.add_argument("rig", metavar="RIG", help=RIG_HELP)

    p = sub.add_parser("axis", help="add or remove a pose-space axis (joint-driven or abstract)")
    axis = p.add_subparsers(dest="action", metavar="add|remove", parser_class=_Parser, required=True)
    a = axis.add_parser("add", help="add an axis; a plain glTF becomes a rig")
    a.add_argument("rig", metavar="RIG", help="a .glb/.gltf file (edited in place unless -o)")
    a.add_argument("name", metavar="NAME")
    a.add_argument("--joint", metavar="JOINT", help="node name or index: the axis turns this joint (degrees)")
    a.add_argument("--rotation-axis", metavar="X,Y,Z", help="in the joint's local frame (default 0,0,1)")
    a.add_argument("--min", type=float, required=True, metavar="A")
    a.add_argument("--max", type=float, required=True, metavar="B")
    a.add_argument("--default", type=float, metavar="D", help="the rest value (default 0 if in range, else min)")
    a.add_argument("--mesh", metavar="NODE", help="the mesh node the pose space deforms, when this axis makes the "
                   "file a rig (name or index; default: the first skinned or morphed mesh node)")
    a.add_argument("-o", "--out", metavar="OUT", help="write here instead of editing RIG")
    a = axis.add_parser("remove", help="remove an axis no example uses")
    a.add_argument("rig", metavar="RIG")
    a.add_argument("name", metavar="NAME")
    a.add_argument("-o", "--out", metavar="OUT")

    p = sub.add_parser("example", help="add an example from a sculpt, or remove one")
    ex = p.add_subparsers(dest="action", metavar="add|remove", parser_class=_Parser, required=True)
    a = ex.add_parser("add", help="the sculpt at a pose becomes an example (a new morph target)")
    a.add_argument("rig", metavar="RIG")
    a.add_argument("name", metavar="NAME")
    a.add_argument("--pose", action="append", default=[], metavar="AXIS=VALUE", help="the example's pose")
    a.add_argument("--sculpt", required=True, metavar="FILE",
                   help=".obj, .glb/.gltf or .npy, vertices in psd pose --obj's order")
    a.add_argument("--space", choices=("posed", "rest"), default="posed",
                   help="posed (default): the sculpt as seen at the pose, skinning inverted; rest: as is")
    a.add_argument("-o", "--out", metavar="OUT")
    a = ex.add_parser("remove", help="remove an example and its morph target")
    a.add_argument("rig", metavar="RIG")
    a.add_argument("name", metavar="NAME")
    a.add_argument("-o", "--out", metavar="OUT")

    p = sub.add_parser("mirror", help="mirror each one-sided example to the other side")
    p.add_argument("rig", metavar="RIG")
    p.add_argument("--plane", choices=("x", "y", "z"), default="x", help="the symmetry plane's normal (default x)")
    p.add_argument("--map", action="append", default=[], metavar="LEFT=RIGHT",
                   help="a name pair (defaults: _L=_R, Left=Right, .L=.R)")
    p.add_argument("-o", "--out", metavar="OUT")

    p = sub.add_parser("tune", help="leave-one-out error of each kernel over sigma and smoothing")
    p.add_argument("rig", metavar="RIG")
    p.add_argument("--kernel", action="append", choices=KERNEL_CHOICES, metavar="K",
                   help="only this kernel (repeatable; default all)")
    p.add_argument("--write", action="store_true", help="store the best setting in extras.psd.solver")
    p.add_argument("-o", "--out", metavar="OUT")

    p = sub.add_parser("check", help="render regression tests of your rigs from a TOML manifest (docs/check.md)")
    p.add_argument("manifest", metavar="MANIFEST", help="a .toml file of [defaults] and [[case]] tables")
    p.add_argument("--update", action="store_true", help="write the references (images, vertices) and exit 0")
    p.add_argument("--junit", metavar="REPORT.xml", help="also write a JUnit XML report, one testcase per case")
    p.add_argument("--out", metavar="FAILURES_DIR",
                   help="write NAME.actual.png, NAME.expected.png and NAME.diff.png of each failing case here")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="render in N processes (same results)")
    p.add_argument("--case", action="append", metavar="NAME", help="check only this case (repeatable)")

    p = sub.add_parser("bench", help="measure the solve, the frame and the viewer against the floor and the peers")
    p.add_argument("--quick", action="store_true",
                   help="the small sizes only (under a minute): checks the harness, not the machine")
    p.add_argument("--json", metavar="OUT.json", help="also write the results as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="also write a log-log plot of the costs against V x N")
    p.add_argument("--no-gpu", action="store_true", help="skip the GL columns and the Rhee 2006 table")
    p.add_argument("--no-viewer", action="store_true", help="skip the viewer frame times (they need a display or Xvfb)")
    return parser


# ------------------------------------------------------------------------------------------ warnings
_said: list[str] = []


def warn(text: str) -> None:
    """A warning for this run: one line ``psd: warning: ...`` on stderr, once whatever repeats it. They are shown
    when the command has succeeded; a failing command prints its one error line and nothing else."""
    if text not in _said:
        _said.append(text)


def _flush_warnings() -> None:
    for text in _said:
        print(f"psd: warning: {text}", file=sys.stderr, flush=True)
    _said.clear()


def report_result(rig, request: dict, positions) -> None:
    """The solve's warnings, and what :meth:`Rig.check_result` finds in ``positions`` (raises when not finite)."""
    mode_rig, kind = rig.for_mode(request["mode"])
    if kind == "psd":
        for text in mode_rig.solved.warnings:
            warn(f"solve: {text}")
    for text in rig.check_result(positions, **request):
        warn(text)


# ------------------------------------------------------------------------------------------ helpers
def _resolve_rig_path(arg: str | None) -> str:
    from viewer import paths

    if arg is None:
        return str(paths.bundled_rig("arm"))
    if arg in BUNDLED_RIGS and not os.path.isfile(arg):  # a file of that name wins; a folder never is a rig
        return str(paths.bundled_rig(arg))
    return arg


def _solver_overrides(args) -> dict:
    sigma = args.sigma
    if sigma is not None and sigma != "auto":
        try:
            sigma = float(sigma)
        except ValueError:
            raise PsdError(f"--sigma {args.sigma!r} is not a number or \"auto\"") from None
    return {"method": args.method, "kernel": args.kernel, "sigma": sigma, "smoothing": args.smoothing,
            "polynomial": args.polynomial, "weighted": args.weighted, "power": args.power}


def load_rig_from_args(args, *, whole_scene: bool = False):
    """Load the rig named by ``args.rig`` with the command line's solver overrides applied (``whole_scene``: a plain
    glTF shows every mesh node, for pictures; ``psd pose`` keeps the single-node contract)."""
    from viewer.io.rigs import load_rig
    from viewer.paths import rig_display_name

    rig = _with_overrides(load_rig(_resolve_rig_path(args.rig), whole_scene=whole_scene), args)
    for w in rig.warnings:  # the file's findings (psd info lists them on stdout)
        warn(f"{rig_display_name(rig.source)}: {w}")
    return rig


def _with_overrides(rig, args):
    overrides = _solver_overrides(args)
    try:
        if any(v is not None for v in overrides.values()):
            rig = rig.with_solver(**overrides)
            rig.solver.validate()
        if getattr(args, "storage", None) is not None or getattr(args, "threshold", None) is not None:
            rig = rig.with_storage(precision=args.storage, threshold=args.threshold)
    except PsdError as e:
        raise e.located(pointer=f"option --{e.field[-1]}" if e.field else "command line") from None
    return rig


def pose_request(rig, args) -> dict:
    """Keyword arguments for ``Rig.frame_inputs`` / ``Rig.deform`` from the pose options (``viewer.requests``).

    Contradictory input is refused (an axis given twice, ``--time`` without ``--animation``); values outside their
    range are used as given (extrapolated) with one warning each, or clamped with ``--clamp``.
    """
    from viewer import requests

    weights = None
    if args.weights is not None:
        try:
            weights = [float(x) for x in args.weights.split(",") if x.strip()]
        except ValueError:
            raise PsdError(f"--weights {args.weights!r} is not a comma-separated list of numbers") from None
        if not all(np.isfinite(weights)):
            raise PsdError(f"--weights {args.weights!r}: expected finite numbers")
    joints: dict[str, tuple[float, ...]] = {}
    for item in getattr(args, "joint", []) or []:
        name, sep, value = item.partition("=")
        name = name.strip()
        try:
            angles = tuple(float(x) for x in value.split(","))
        except ValueError:
            angles = ()
        if not sep or len(angles) != 3 or not all(np.isfinite(angles)):
            raise PsdError(f"--joint {item!r} is not JOINT=RX,RY,RZ (three finite angles in degrees)")
        if name in joints:
            raise PsdError(f"--joint {name} is given twice; expected each joint once")
        joints[name] = angles
    return requests.resolve(rig, example=args.example or None, pose=parse_pose_items(args.pose), joints=joints,
                            animation=args.animation, time=args.time, mode=args.mode, weights=weights,
                            clamp=getattr(args, "clamp", False), warn=warn, names=requests.CLI)


def _save_npy_atomic(path: str, array: np.ndarray) -> None:
    from viewer.io.atomic import write_bytes_atomic

    buf = io.BytesIO()
    np.save(buf, array)
    write_bytes_atomic(path, buf.getvalue())


# ------------------------------------------------------------------------------------------ commands
def cmd_info(args) -> int:
    from viewer.io.rigs import rig_from_scene
    from viewer.info import describe, describe_scene
    from viewer.io.gltf import load_scene
    from viewer.io.rig_format import default_mesh_node

    scene = load_scene(_resolve_rig_path(args.rig))
    if "psd" not in scene.extras and default_mesh_node(scene) is None:
        print(describe_scene(scene))  # a valid file with nothing to deform is still described
        return EXIT_OK
    print(describe(_with_overrides(rig_from_scene(scene), args)))
    return EXIT_OK


def cmd_pose(args) -> int:
    if args.vertices is None and args.obj is None:
        raise PsdError("psd pose needs --vertices OUT.npy or --obj OUT.obj (or both)")
    rig = load_rig_from_args(args)
    request = pose_request(rig, args)
    if args.backend == "gpu":
        from viewer.gpu.readback import deform_gpu

        positions = deform_gpu(rig, **request)
    else:
        positions = rig.deform(**request)
    report_result(rig, request, positions)
    if args.vertices is not None:
        _save_npy_atomic(args.vertices, np.asarray(positions, dtype=np.float32))
        print(f"wrote {args.vertices}: {len(positions)} vertices ({request['mode']}, {args.backend})")
    if args.obj is not None:
        from viewer import authoring

        print(authoring.write_posed_obj(args.obj, rig, positions, request["mode"]))
    return EXIT_OK


def cmd_render(args) -> int:
    from viewer.gpu import jobs
    from viewer.gpu.renderer import DrawStyle
    from viewer.io.images import image_format
    from viewer.options import parse_size

    image_format(args.out)  # before any work: a name we cannot write is refused first
    rig = load_rig_from_args(args, whole_scene=True)
    size = parse_size(args.size) if args.size is not None else None
    style = DrawStyle(heatmap=args.heatmap, wireframe=args.wireframe)
    target = jobs.parse_target(args.target)
    if args.sheet:
        print(jobs.render_sheet_command(rig, out=args.out, cell=size, camera=args.camera, style=style, warn=warn,
                                        target=target))
    else:
        print(jobs.render_command(rig, pose_request(rig, args), out=args.out, size=size, compare=args.compare,
                                  camera=args.camera, style=style, warn=warn, label=args.label, target=target,
                                  fps=args.fps))
    return EXIT_OK


def cmd_view(args) -> int:
    from viewer.app import launch

    return launch.run_view(args, _resolve_rig_path(args.rig))


def cmd_joints(args) -> int:
    from viewer import authoring

    print(authoring.joints_text(_resolve_rig_path(args.rig)))
    return EXIT_OK


def cmd_axis(args) -> int:
    from viewer import authoring
    from viewer.options import parse_triple

    if args.action == "add":
        print(authoring.axis_add(args.rig, args.name, joint=args.joint,
                                 rotation_axis=parse_triple(args.rotation_axis, "--rotation-axis"), minimum=args.min,
                                 maximum=args.max, default=args.default, mesh=args.mesh, out=args.out))
    else:
        print(authoring.axis_remove(args.rig, args.name, out=args.out))
    return EXIT_OK


def cmd_example(args) -> int:
    from viewer import authoring

    if args.action == "add":
        print(authoring.example_add(args.rig, args.name, parse_pose_items(args.pose), args.sculpt, space=args.space,
                                    out=args.out, warn=warn))
    else:
        print(authoring.example_remove(args.rig, args.name, out=args.out))
    return EXIT_OK


def cmd_mirror(args) -> int:
    from viewer import authoring

    maps = []
    for item in args.map:
        left, sep, right = item.partition("=")
        if not sep or not left or not right:
            raise PsdError(f"--map {item!r} is not LEFT=RIGHT")
        maps.append((left, right))
    print(authoring.mirror(args.rig, plane=args.plane, maps=maps, out=args.out, warn=warn))
    return EXIT_OK


def cmd_tune(args) -> int:
    from viewer import authoring

    print(authoring.tune_text(args.rig, kernels=args.kernel, write=args.write, out=args.out))
    return EXIT_OK


def cmd_check(args) -> int:
    from viewer import check

    return check.run_check(args.manifest, update=args.update, junit=args.junit, out_dir=args.out,
                           jobs_count=args.jobs, only=args.case or (), echo=lambda s: print(s, flush=True), warn=warn)


def cmd_bench(args) -> int:
    from viewer import bench

    results = bench.run(quick=args.quick, json_path=args.json, plot_path=args.plot, gpu=not args.no_gpu,
                        viewer=not args.no_viewer, echo=lambda line: print(line, file=sys.stderr, flush=True))
    print(bench.report(results))
    return EXIT_OK


COMMANDS = {"info": cmd_info, "pose": cmd_pose, "render": cmd_render, "view": cmd_view, "check": cmd_check,
            "joints": cmd_joints, "axis": cmd_axis, "example": cmd_example, "mirror": cmd_mirror, "tune": cmd_tune,
            "bench": cmd_bench}


def _join_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``--camera -90,0,3`` as ``--camera=-90,0,3``: argparse reads a value that starts with ``-`` as an option
    unless it is a plain number."""
    takes_value = {opt for action in _all_actions(parser) if action.nargs != 0 for opt in action.option_strings}
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in takes_value and i + 1 < len(argv) and re.match(r"^-[\d.]", argv[i + 1]):
            out.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


def _all_actions(parser: argparse.ArgumentParser):
    for action in parser._actions:
        yield action
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _all_actions(sub)


#: What each command can do without OpenGL, appended to a GL failure.
GL_ADVICE = {
    "pose": "; psd pose --backend cpu deforms without OpenGL",
    "render": "; psd render needs OpenGL (EGL); psd pose --backend cpu writes the deformed vertices without it",
    "view": "; without a window, psd render draws pictures headless",
    "bench": "; psd bench --no-gpu runs the CPU tables",
    "check": "; psd check renders through OpenGL (EGL); psd pose --backend cpu compares vertices without it",
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    argv = _join_negative_values(parser, list(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_BAD_INPUT
    _said.clear()
    try:
        # Warnings are ours, worded and once (warn); numpy's floating-point RuntimeWarnings are not shown: every
        # output is checked for what they would have meant (non-finite values) before it is written.
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            code = COMMANDS[args.command](args)
        _flush_warnings()
        return code
    except GLBackendError as e:
        print(f"psd: error: {e}{GL_ADVICE.get(args.command, '')}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except PsdError as e:
        print(f"psd: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("psd: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `psd info RIG | head`: the reader left; not an error of ours, and no traceback
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return EXIT_OK
    except MemoryError:
        print("psd: error: out of memory (the file declares more data than fits)", file=sys.stderr)
        return EXIT_BAD_INPUT
