"""``psd tune``: leave-one-out error of each kernel over sigma and smoothing; ``--write`` stores the best."""

from __future__ import annotations

from viewer.commands.arguments import add_edit_arguments
from viewer.core.kernels import KERNEL_NAMES
from viewer.errors import EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("tune", help="leave-one-out error of each kernel over sigma and smoothing")
    add_edit_arguments(p)
    p.add_argument("--kernel", action="append", choices=KERNEL_NAMES, metavar="K",
                   help="only this kernel (repeatable; default all)")
    p.add_argument("--write", action="store_true", help="store the best setting in each driver's solver")
    p.add_argument("--driver", metavar="NAME", help="tune this driver only (default: each one)")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.authoring.tune import tune_text

    print(tune_text(args.rig, kernels=args.kernel, write=args.write, out=args.out, driver=args.driver))
    return EXIT_OK
