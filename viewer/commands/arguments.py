"""The command line's shared pieces: the argument parser, the option groups several commands take (pose, solver,
storage), and every value given as text (sizes, cameras, X,Y,Z triples, poses, joint angles, weights), parsed once,
here. A ``psd check`` manifest's values go through the same parsers, spelled as its keys.

Each parser raises :class:`~viewer.errors.PsdError` naming the option and what was expected. The choices (kernels,
polynomial degrees, modes, compare modes, methods, storage precisions) come from their one table in ``viewer.core``.
"""

from __future__ import annotations

import argparse
import re

import numpy as np

from viewer.core.kernels import KERNEL_NAMES
from viewer.core.modes import COMPARE_MODES, MODES
from viewer.core.posespace import METHODS, POLYNOMIAL_DEGREES, POLYNOMIAL_NAMES, SOLVER_FIELDS
from viewer.core.storage import PRECISIONS
from viewer.errors import EXIT_BAD_INPUT, PsdError

#: Image sizes (``psd render --size``): limits keep a typo from allocating gigabytes.
IMAGE_SIZE_RANGE = ((16, 16), (8192, 8192))
RIG_HELP = "a .glb/.gltf file, or arm / face / robot for the bundled rigs"
#: How the command line spells the fields core errors are keyed by (``PsdError.field[0]``).
OPTION_OF_FIELD = {"pose": "--pose", "example": "--example", "joints": "--joint", "animation": "--animation",
                   "time": "--time", "weights": "--weights", "mode": "--mode", "size": "--size"}


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message):  # noqa: D401
        self.exit(EXIT_BAD_INPUT, f"psd: error: {message} (see {self.prog} --help)\n")


# ------------------------------------------------------------------------------------------ option groups
def add_pose_options(p: argparse.ArgumentParser) -> None:
    """``--pose``, ``--example``, ``--joint``, ``--animation``, ``--time``, ``--clamp``, ``--weights``, ``--mode``, the
    solver overrides and the storage options (``psd info``, ``pose``, ``render``)."""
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
    s.add_argument("--polynomial", type=int, choices=POLYNOMIAL_DEGREES,
                   help="polynomial tail degree: " + ", ".join(f"{d} {n}" for d, n in
                                                               zip(POLYNOMIAL_DEGREES, POLYNOMIAL_NAMES)))
    s.add_argument("--weighted", action="store_true", default=None, help="weighted PSD (per-vertex pose distance)")
    s.add_argument("--power", type=float, help="Shepard exponent (default 2)")
    add_storage_options(p)


def add_storage_options(p: argparse.ArgumentParser) -> None:
    t = p.add_argument_group("storage of the per-vertex correctives (docs/gpu.md)")
    t.add_argument("--storage", choices=PRECISIONS, help="float (float32, default) or half (float16, RGBA16F)")
    t.add_argument("--threshold", type=float, metavar="T",
                   help="drop vertices whose largest delta is at most T x the bounding-box diagonal (default 0: "
                        "only vertices nothing moves)")


def add_edit_arguments(p: argparse.ArgumentParser, *, name: str | None = None) -> None:
    """What every editing command takes: the file (edited in place unless ``-o``), the ``name`` of what it edits
    (an axis, an example), and ``-o OUT``."""
    p.add_argument("rig", metavar="RIG", help="a .glb/.gltf file (edited in place unless -o)")
    if name is not None:
        p.add_argument("name", metavar="NAME", help=name)
    p.add_argument("-o", "--out", metavar="OUT", help="write here instead of editing RIG")


def add_compare_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compare", choices=COMPARE_MODES, help="render the same pose side by side in this mode")


def solver_overrides(args) -> dict:
    """The solver options given (``None`` for those not given), keyed by :data:`SOLVER_FIELDS`."""
    sigma = getattr(args, "sigma", None)
    if sigma is not None and sigma != "auto":
        try:
            sigma = float(sigma)
        except ValueError:
            raise PsdError(f"--sigma {args.sigma!r} is not a number or \"auto\"") from None
    values = {name: getattr(args, name, None) for name in SOLVER_FIELDS}  # a command without solver options: none
    values["sigma"] = sigma
    return values


def join_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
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


# ------------------------------------------------------------------------------------------ values
def parse_size(text: str, *, option: str = "--size", minimum: tuple[int, int] = IMAGE_SIZE_RANGE[0],
               maximum: tuple[int, int] = IMAGE_SIZE_RANGE[1], example: str = "960x720") -> tuple[int, int]:
    """``"960x720"`` → ``(960, 720)``, each side within ``minimum .. maximum``."""
    w, sep, h = str(text).strip().lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else None
    except ValueError:
        size = None
    if size is None:
        raise PsdError(f"{option} {text!r} is not WIDTHxHEIGHT, e.g. {example}")
    if not (minimum[0] <= size[0] <= maximum[0] and minimum[1] <= size[1] <= maximum[1]):
        raise PsdError(f"{option} {text!r}: expected WIDTHxHEIGHT between {minimum[0]}x{minimum[1]} and "
                       f"{maximum[0]}x{maximum[1]}, e.g. {example}")
    return size


def parse_camera(text: str | None, *, option: str = "--camera") -> tuple[float, float, float] | None:
    """``"AZIMUTH,ELEVATION,DISTANCE"`` (degrees, degrees, scene units > 0) → a tuple, or None for None."""
    if text is None:
        return None
    try:
        az, el, dist = (float(x) for x in str(text).split(","))
    except ValueError:
        raise PsdError(f"{option} {text!r} is not AZIMUTH,ELEVATION,DISTANCE (degrees, degrees, scene units > 0), "
                       "e.g. 20,12,1.5") from None
    if not all(np.isfinite([az, el, dist])) or dist <= 0:
        raise PsdError(f"{option} {text!r}: expected finite angles and a distance > 0")
    return az, el, dist


def parse_triple(text: str | None, option: str) -> tuple[float, float, float] | None:
    """``"X,Y,Z"`` → three finite floats (``--target``, ``--rotation-axis``), or None for None."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise PsdError(f"{option} {text!r} is not X,Y,Z (three finite numbers)")
    return values  # type: ignore[return-value]


def parse_target(text: str | None) -> np.ndarray | None:
    """``--target X,Y,Z`` (scene units), or None."""
    values = parse_triple(text, "--target")
    return None if values is None else np.array(values, dtype=np.float64)


def parse_pose_items(items) -> dict[str, float]:
    """``["elbow=90", "twist=-45"]`` (repeated ``--pose AXIS=VALUE``) → ``{"elbow": 90.0, "twist": -45.0}``; an axis
    given twice is refused. Names and finiteness are checked against the pose space by ``PoseSpace.complete``."""
    pose: dict[str, float] = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        if not sep:
            raise PsdError(f"--pose {item!r} is not AXIS=VALUE")
        name = name.strip()
        try:
            number = float(value)
        except ValueError:
            raise PsdError(f"--pose {item!r}: {value!r} is not a number") from None
        if name in pose:
            raise PsdError(f"--pose {name} is given twice ({pose[name]:g} and {number:g}); expected each axis once")
        pose[name] = number
    return pose


def parse_joint_items(items) -> dict[str, tuple[float, float, float]]:
    """``["elbow=0,45,0"]`` (repeated ``--joint JOINT=RX,RY,RZ``, degrees) → ``{"elbow": (0.0, 45.0, 0.0)}``."""
    joints: dict[str, tuple[float, float, float]] = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        name = name.strip()
        try:
            angles = tuple(float(x) for x in value.split(","))
        except ValueError:
            angles = ()
        if not sep or len(angles) != 3 or not all(np.isfinite(angles)):
            raise PsdError(f"--joint {item!r} is not JOINT=RX,RY,RZ (three finite angles in degrees)")
        if name in joints:
            raise PsdError(f"--joint {name} is given twice; expected each joint once")
        joints[name] = angles  # type: ignore[assignment]
    return joints


def parse_helper_items(items) -> dict[str, tuple[float, ...]]:
    """``["knee_cap=20,0,0:0,0.01,0"]`` (repeated ``--helper JOINT=RX,RY,RZ[:TX,TY,TZ]``) → ``{"knee_cap": (20, 0, 0,
    0, 0.01, 0)}`` (degrees, then scene units)."""
    helpers: dict[str, tuple[float, ...]] = {}
    for item in items or []:
        name, sep, value = str(item).partition("=")
        name = name.strip()
        rotation, colon, translation = value.partition(":")
        try:
            values = tuple(float(x) for x in rotation.split(",")) + (
                tuple(float(x) for x in translation.split(",")) if colon else ())
        except ValueError:
            values = ()
        if not sep or not name or len(values) not in (3, 6) or not all(np.isfinite(values)):
            raise PsdError(f"--helper {item!r} is not JOINT=RX,RY,RZ or JOINT=RX,RY,RZ:TX,TY,TZ (finite numbers)")
        if name in helpers:
            raise PsdError(f"--helper {name} is given twice; expected each helper joint once")
        helpers[name] = values
    return helpers


def parse_weights(text: str | None) -> list[float] | None:
    """``--weights W0,W1,...`` → finite floats, or None for None."""
    if text is None:
        return None
    try:
        weights = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise PsdError(f"--weights {text!r} is not a comma-separated list of numbers") from None
    if not all(np.isfinite(weights)):
        raise PsdError(f"--weights {text!r}: expected finite numbers")
    return weights


def parse_maps(items) -> list[tuple[str, str]]:
    """``["Left=Right"]`` (repeated ``--map LEFT=RIGHT``) → ``[("Left", "Right")]``."""
    maps = []
    for item in items or []:
        left, sep, right = str(item).partition("=")
        if not sep or not left or not right:
            raise PsdError(f"--map {item!r} is not LEFT=RIGHT")
        maps.append((left, right))
    return maps


# ------------------------------------------------------------------------------------------ rigs and requests
def with_overrides(rig, args):
    """``rig`` with the command line's solver and storage options applied; a bad value names its option."""
    overrides = solver_overrides(args)
    try:
        if any(v is not None for v in overrides.values()):
            rig = rig.with_solver(**overrides)
        if getattr(args, "storage", None) is not None or getattr(args, "threshold", None) is not None:
            rig = rig.with_storage(precision=args.storage, threshold=args.threshold)
    except PsdError as e:
        raise e.located(pointer=f"option --{e.field[-1]}" if e.field else "command line") from None
    return rig


def load_rig_from_args(args, *, whole_scene: bool = False):
    """The rig ``args.rig`` names (a path or a bundled rig) with the solver overrides applied; the file's findings go
    to the warnings (``whole_scene``: a plain glTF shows every mesh node, for pictures; ``psd pose`` keeps the
    single-node contract)."""
    from viewer.commands.report import warn
    from viewer.io.rigs import load_rig
    from viewer.paths import resolve_rig, rig_display_name

    rig = with_overrides(load_rig(resolve_rig(args.rig), whole_scene=whole_scene), args)
    for w in rig.warnings:  # the file's findings (psd info lists them on stdout)
        warn(f"{rig_display_name(rig.source)}: {w}")
    return rig


def pose_request(rig, args) -> dict:
    """``Rig.deform``'s keywords from the pose options (``viewer.commands.requests.resolve``).

    Contradictory input is refused (an axis given twice, ``--time`` without ``--animation``); values outside their
    range are used as given (extrapolated) with one warning each, or clamped with ``--clamp``.
    """
    from viewer.commands import requests
    from viewer.commands.report import warn

    return requests.resolve(rig, example=args.example or None, pose=parse_pose_items(args.pose),
                            joints=parse_joint_items(getattr(args, "joint", [])), animation=args.animation,
                            time=args.time, mode=args.mode, weights=parse_weights(args.weights),
                            clamp=getattr(args, "clamp", False), warn=warn, names=requests.CLI)
