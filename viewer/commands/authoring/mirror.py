"""``psd mirror``: each one-sided example mirrored to the other side."""

from __future__ import annotations

from viewer.commands.arguments import add_edit_arguments, parse_maps
from viewer.commands.report import warn
from viewer.errors import EXIT_OK


def register(sub) -> None:
    from viewer.core.symmetry import PLANES

    p = sub.add_parser("mirror", help="mirror each one-sided example to the other side")
    add_edit_arguments(p)
    p.add_argument("--plane", choices=tuple(PLANES), default="x", help="the symmetry plane's normal (default x)")
    p.add_argument("--map", action="append", default=[], metavar="LEFT=RIGHT",
                   help="a name pair (defaults: _L=_R, Left=Right, .L=.R)")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.mirroring import mirror

    print(mirror(args.rig, plane=args.plane, maps=parse_maps(args.map), out=args.out, warn=warn))
    return EXIT_OK
