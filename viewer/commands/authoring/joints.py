"""``psd joints RIG``: every node as a tree, to pick the joint an axis turns."""

from __future__ import annotations

from viewer.commands.arguments import RIG_HELP
from viewer.errors import EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("joints", help="every node as a tree: joints, parents, skins, rest rotations, positions")
    p.add_argument("rig", metavar="RIG", help=RIG_HELP)
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.joints import joints_text
    from viewer.paths import resolve_rig

    print(joints_text(resolve_rig(args.rig)))
    return EXIT_OK
