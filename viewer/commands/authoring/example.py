"""``psd example add|remove``: a sculpt at a pose becomes an example, or an example goes with its morph target."""

from __future__ import annotations

from viewer.commands.arguments import Parser, add_edit_arguments, parse_helper_items, parse_pose_items
from viewer.commands.report import warn
from viewer.errors import EXIT_OK, PsdError


def register(sub) -> None:
    p = sub.add_parser("example", help="add an example from a sculpt, or remove one")
    ex = p.add_subparsers(dest="action", metavar="add|remove", parser_class=Parser, required=True)
    a = ex.add_parser("add", help="the sculpt at a pose becomes an example (a new morph target)")
    add_edit_arguments(a, name="the example's name")
    a.add_argument("--pose", action="append", default=[], metavar="AXIS=VALUE", help="the example's pose")
    a.add_argument("--sculpt", metavar="FILE", help=".obj, .glb/.gltf or .npy, vertices in psd pose --obj's order")
    a.add_argument("--target", metavar="MORPH", help="instead of --sculpt: an existing morph target (name or index, "
                   "rest frame) becomes the example's corrective (a shape key sculpted in Blender)")
    a.add_argument("--space", choices=("posed", "rest"), default="posed",
                   help="posed (default): the sculpt as seen at the pose, skinning inverted; rest: as is")
    a.add_argument("--driver", metavar="NAME", help="the example's driver (default: the driver of its --pose axes; "
                   "needed for an example at the default pose of a rig with several drivers)")
    a.add_argument("--helper", action="append", default=[], metavar="JOINT=RX,RY,RZ[:TX,TY,TZ]",
                   help="a helper joint's offset at this example: degrees about its local X, Y, Z (applied X first, "
                        "as --joint) and a translation; interpolated with the example's weight (repeatable)")
    add_edit_arguments(ex.add_parser("remove", help="remove an example and its morph target"),
                       name="the example to remove")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.examples import example_add, example_remove

    if args.action == "add":
        if (args.sculpt is None) == (args.target is None):
            raise PsdError("psd example add needs --sculpt FILE or --target MORPH (one of them)")
        print(example_add(args.rig, args.name, parse_pose_items(args.pose), args.sculpt, space=args.space,
                          out=args.out, warn=warn, driver=args.driver, helpers=parse_helper_items(args.helper),
                          target=args.target))
    else:
        print(example_remove(args.rig, args.name, out=args.out))
    return EXIT_OK
