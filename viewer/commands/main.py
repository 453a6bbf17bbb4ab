"""The ``psd`` command: the parser, the dispatch, and the one error exit.

Each command is a module of this package listed in :data:`COMMANDS` (in ``psd --help`` order) with its one-line
help. A command module has ``register(sub)``, which adds its parser to the subparsers ``sub`` and sets ``run`` as
its default (``p.set_defaults(run=run)``), and ``run(args) -> int``, which returns the exit status and raises
:class:`~viewer.errors.PsdError` for bad input. Warnings go through ``viewer.commands.report.warn``. To add a
command, write its module and add it here. Only the module of the command that runs is imported: the others are
listed by name and help (importing all of them cost 0.04 s of every start).

Bad input of any kind exits with status 2 and one line on stderr naming the file and the field; never a traceback.
"""

from __future__ import annotations

import importlib
import os
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from viewer.commands import report
from viewer.commands.arguments import Parser, join_negative_values
from viewer.errors import EXIT_BAD_INPUT, EXIT_OK, GLBackendError, PsdError

#: The command modules (``viewer.commands.MODULE``, the command named by its last part), in the order
#: ``psd --help`` lists them, with the help line it lists (the module's own parser has the same:
#: ``tests/test_cli.py``).
COMMANDS = {
    "info": "describe a rig or glTF file",
    "pose": "write deformed vertex positions to a .npy file",
    "render": "render a pose (or a contact sheet) to PNG, headless",
    "view": "open the interactive viewer (default: the bundled arm)",
    "authoring.joints": "every node as a tree: joints, parents, skins, rest rotations, positions",
    "authoring.axis": "add or remove a pose-space axis (joint-driven or abstract)",
    "authoring.example": "add an example from a sculpt, or remove one",
    "authoring.mirror": "mirror each one-sided example to the other side",
    "authoring.tune": "leave-one-out error of each kernel over sigma and smoothing",
    "authoring.driver": "list, rename or remove the rig's drivers (independent pose spaces)",
    "fit": "fit proxy bones, weights and correctives to a mesh sequence; write a glTF rig",
    "export": "bake the correctives for other players: glTF morph weights or UsdSkel",
    "check": "render regression tests of your rigs from a TOML manifest (docs/check.md)",
    "bench": "measure the solve, the frame and the viewer against the floor and the peers",
}

#: What each command can do without OpenGL, appended to a GL failure.
GL_ADVICE = {
    "pose": "; psd pose --backend cpu deforms without OpenGL",
    "render": "; psd render needs OpenGL (EGL); psd pose --backend cpu writes the deformed vertices without it",
    "view": "; without a window, psd render draws pictures headless",
    "bench": "; psd bench --no-gpu runs the CPU tables",
    "check": "; psd check renders through OpenGL (EGL); psd pose --backend cpu compares vertices without it",
}


def build_parser(only: str | None = None) -> Parser:
    """The ``psd`` parser: every command's, or (``only``, a command's name) that command's, the others listed by
    name and help alone, their modules not imported."""
    parser = Parser(prog="psd", description="Pose-space deformation viewer and rig toolkit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module, help_line in COMMANDS.items():
        name = module.rpartition(".")[2]
        if only is None or name == only:
            importlib.import_module(f"viewer.commands.{module}").register(sub)
        else:
            sub.add_parser(name, help=help_line)
    return parser


def _command_named(argv: list[str]) -> str | None:
    """The command ``argv`` runs (its first word, when that names one), else None (help, or a mistake that the
    whole parser reports)."""
    names = {module.rpartition(".")[2] for module in COMMANDS}
    return argv[0] if argv and argv[0] in names else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_named(argv))
    args = parser.parse_args(join_negative_values(parser, argv))
    if not args.command:
        parser.print_help()
        return EXIT_BAD_INPUT
    report.forget()
    try:
        # Warnings are ours, worded and once (report.warn); numpy's floating-point RuntimeWarnings are not shown:
        # every output is checked for what they would have meant (non-finite values) before it is written.
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            code = args.run(args)
        report.flush()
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
