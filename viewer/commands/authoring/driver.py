"""``psd driver list|rename|remove``: the rig's drivers (independent pose spaces), for housekeeping."""

from __future__ import annotations

from viewer.commands.arguments import RIG_HELP, Parser, add_edit_arguments
from viewer.errors import EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("driver", help="list, rename or remove the rig's drivers (independent pose spaces)")
    dr = p.add_subparsers(dest="action", metavar="list|rename|remove", parser_class=Parser, required=True)
    a = dr.add_parser("list", help="each driver with its axes, examples and solver")
    a.add_argument("rig", metavar="RIG", help=RIG_HELP)
    a = dr.add_parser("rename", help="rename a driver")
    add_edit_arguments(a, name="the driver to rename")
    a.add_argument("new_name", metavar="NEW")
    add_edit_arguments(dr.add_parser("remove", help="remove a driver no example uses, with its axes"),
                       name="the driver to remove")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.axes import driver_list, driver_remove, driver_rename

    if args.action == "list":
        print(driver_list(args.rig))
    elif args.action == "rename":
        print(driver_rename(args.rig, args.name, args.new_name, out=args.out))
    else:
        print(driver_remove(args.rig, args.name, out=args.out))
    return EXIT_OK
