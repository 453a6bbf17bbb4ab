"""The ``psd`` command: the parser, the dispatch, and the one error exit.

Each command is a module of this package listed in :data:`COMMANDS` (in ``psd --help`` order). A command module
has ``register(sub)``, which adds its parser to the subparsers ``sub`` and sets ``run`` as its default
(``p.set_defaults(run=run)``), and ``run(args) -> int``, which returns the exit status and raises
:class:`~viewer.errors.PsdError` for bad input. Warnings go through ``viewer.commands.report.warn``. To add a
command, write its module and add its name here.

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

#: The command modules (``viewer.commands.NAME``), in the order ``psd --help`` lists them.
COMMANDS = ("info", "pose", "render", "view", "authoring.joints", "authoring.axis", "authoring.example",
            "authoring.mirror", "authoring.tune", "authoring.driver", "fit", "export", "check", "bench")

#: What each command can do without OpenGL, appended to a GL failure.
GL_ADVICE = {
    "pose": "; psd pose --backend cpu deforms without OpenGL",
    "render": "; psd render needs OpenGL (EGL); psd pose --backend cpu writes the deformed vertices without it",
    "view": "; without a window, psd render draws pictures headless",
    "bench": "; psd bench --no-gpu runs the CPU tables",
    "check": "; psd check renders through OpenGL (EGL); psd pose --backend cpu compares vertices without it",
}


def build_parser() -> Parser:
    parser = Parser(prog="psd", description="Pose-space deformation viewer and rig toolkit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"viewer.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(join_negative_values(parser, list(sys.argv[1:] if argv is None else argv)))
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
