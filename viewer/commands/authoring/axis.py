"""``psd axis add|remove``: a pose-space axis, joint-driven or abstract."""

from __future__ import annotations

from viewer.commands.arguments import Parser, add_edit_arguments, parse_triple
from viewer.errors import EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("axis", help="add or remove a pose-space axis (joint-driven or abstract)")
    axis = p.add_subparsers(dest="action", metavar="add|remove", parser_class=Parser, required=True)
    a = axis.add_parser("add", help="add an axis; a plain glTF becomes a rig")
    add_edit_arguments(a, name="the axis's name")
    a.add_argument("--joint", metavar="JOINT", help="node name or index: the axis turns this joint (degrees)")
    a.add_argument("--rotation-axis", metavar="X,Y,Z", help="a twist axis: the rotation axis in the joint's local "
                   "frame (default 0,0,1)")
    a.add_argument("--swing", action="store_true", help="a swing axis (ball joints): two axes NAME.x and NAME.y, the "
                   "swing of the joint about its twist axis, in degrees (docs/rig-format.md)")
    a.add_argument("--twist-axis", metavar="X,Y,Z", help="with --swing: the twist axis in the joint's local frame "
                   "(default: the direction to its first child)")
    a.add_argument("--driver", metavar="NAME", help="the driver (pose space) the axis goes in, made when new "
                   "(default: the driver of the joint's other axes, else a new one named after the joint; an abstract "
                   "axis goes with the other abstract axes)")
    a.add_argument("--min", type=float, required=True, metavar="A")
    a.add_argument("--max", type=float, required=True, metavar="B")
    a.add_argument("--default", type=float, metavar="D", help="the rest value (default 0 if in range, else min)")
    a.add_argument("--mesh", metavar="NODE", action="append", help="a mesh node the pose space deforms, when this "
                   "axis makes the file a rig (name or index, repeatable; default: every mesh node the scene draws)")
    add_edit_arguments(axis.add_parser("remove", help="remove an axis no example uses"), name="the axis to remove")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.axes import axis_add, axis_remove

    if args.action == "add":
        print(axis_add(args.rig, args.name, joint=args.joint,
                       rotation_axis=parse_triple(args.rotation_axis, "--rotation-axis"), minimum=args.min,
                       maximum=args.max, default=args.default, mesh=args.mesh, out=args.out, driver=args.driver,
                       swing=args.swing, twist_axis=parse_triple(args.twist_axis, "--twist-axis")))
    else:
        print(axis_remove(args.rig, args.name, out=args.out))
    return EXIT_OK
