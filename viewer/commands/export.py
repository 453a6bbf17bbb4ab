"""``psd export``: a rig made portable. Its correctives baked as morph-weight channels into glTF (``.glb``,
``.gltf``), or the whole rig as UsdSkel (``.usda``, ``.usdc``, ``.usdz``) — docs/export.md."""

from __future__ import annotations

import tempfile
from pathlib import Path

from viewer.commands import arguments
from viewer.errors import EXIT_OK, PsdError

GLTF_SUFFIXES = (".glb", ".gltf")
USD_SUFFIXES = (".usda", ".usdc", ".usdz")
#: ``--animation`` words that are not an animation of the file.
ALL, SWEEP, NONE = "all", "sweep", "none"


def register(sub) -> None:
    p = sub.add_parser("export", help="bake the correctives for other players: glTF morph weights or UsdSkel")
    p.add_argument("rig", metavar="RIG", help=arguments.RIG_HELP)
    p.add_argument("-o", "--out", required=True, metavar="OUT",
                   help="OUT.glb or OUT.gltf (the file with baked morph-weight channels), or OUT.usda, OUT.usdc, "
                        "OUT.usdz (UsdSkel; needs the usd extra: pip install 'psd-viewer[usd]')")
    p.add_argument("--animation", metavar="NAME|INDEX|all|sweep|none", default=ALL,
                   help="the clips to bake: one of the file's animations, all of them (default; a rig without "
                        "animations gets the sweep), sweep (a generated clip that takes each axis from its default "
                        "to its minimum, its maximum and back), or none (the rig at rest)")
    p.add_argument("--tolerance", type=float, metavar="T",
                   help="keys are inserted wherever linear interpolation of the baked weights would leave true PSD "
                        "by more than T x the bounding-box diagonal of the mesh (default 1e-4)")
    p.set_defaults(run=run)


def choose_clips(rig, which: str) -> tuple[list, str | None]:
    """The clips ``--animation which`` asks for, and a note for the user (why the sweep, or why no clip)."""
    from viewer.commands.requests import animation_index
    from viewer.core import bake

    animations = rig.scene.animations
    if which == NONE:
        return [], None
    if which == SWEEP or (which == ALL and not animations):
        if not rig.pose_space.axes:
            if which == SWEEP:
                raise PsdError("--animation sweep: the pose space has no axes to sweep", file=rig.source,
                               pointer="/extras/psd/axes")
            return [], "the file has no animations and no axes: exported at rest"
        note = None if which == SWEEP else (f"the file has no animations: baked the clip {bake.SWEEP_NAME!r}, which "
                                            "takes each axis from its default to its minimum, its maximum and back "
                                            "(--animation none exports the rig at rest)")
        return [bake.sweep_clip(rig.pose_space)], note
    if which == ALL:
        return [bake.animation_clip(rig.scene, i) for i in range(len(animations))], None
    if not animations:
        raise PsdError(f"--animation {which}: the file has no animations; --animation sweep bakes a clip that sweeps "
                       "each axis through its range, --animation none exports the rig at rest", file=rig.source,
                       pointer="/animations")
    return [bake.animation_clip(rig.scene, animation_index(rig, which))], None


def run(args) -> int:
    from viewer.core import bake
    from viewer.io.atomic import check_output
    from viewer.paths import resolve_rig

    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in GLTF_SUFFIXES + USD_SUFFIXES:
        raise PsdError(f"-o {args.out}: expected a file name ending in {', '.join(GLTF_SUFFIXES + USD_SUFFIXES)}")
    tolerance = bake.DEFAULT_TOLERANCE if args.tolerance is None else float(args.tolerance)
    if not (tolerance > 0 and tolerance < 1):
        raise PsdError(f"--tolerance {args.tolerance}: expected a fraction of the bounding-box diagonal in (0, 1), "
                       "e.g. 1e-4")
    check_output(out, option="-o")
    source = resolve_rig(args.rig)
    with tempfile.TemporaryDirectory(prefix="psd-export-") as folder:
        try:
            return export(source, out, args.animation, tolerance, Path(folder))
        except PsdError as e:  # a fault of the unbaked copy is the file's
            if e.file is not None and Path(e.file).parent == Path(folder):
                raise PsdError(e.message, file=source, pointer=e.pointer, field=e.field) from None
            raise


def unbaked(source: str, folder: Path) -> str:
    """``source``, or where it had helper joints baked by an earlier export, a copy in ``folder`` without them (psd
    offsets helper joints on top of the animation: baked in, they would be offset twice)."""
    from viewer.io.export_gltf import has_baked_helpers, unbake_helpers
    from viewer.io.gltf_document import GltfDocument

    doc = GltfDocument(source)
    if not has_baked_helpers(doc):
        return source
    unbake_helpers(doc)
    return str(doc.save(folder / Path(source).name))


def export(source: str, out: Path, which: str, tolerance: float, folder: Path) -> int:
    from viewer.commands.report import warn
    from viewer.core import bake
    from viewer.io.rigs import load_rig
    from viewer.paths import rig_display_name

    suffix = out.suffix.lower()
    source = unbaked(source, folder)
    rig = load_rig(source)
    for w in rig.warnings:
        warn(f"{rig_display_name(rig.source)}: {w}")
    if rig.pose_space is None:
        raise PsdError("this file has no pose space (extras.psd), so there are no correctives to bake: every glTF "
                       "player shows it as it is; make it a rig first (psd axis add, psd example add)",
                       file=rig.source, pointer="/extras/psd")
    try:
        bake.check_bakeable(rig)
    except PsdError as e:
        raise e.located(file=rig.source, pointer="/extras/psd/" + "/".join(map(str, e.field or ()))) from None
    rig.solve()
    clips, note = choose_clips(rig, which)
    if note:
        print(note)
    if suffix in GLTF_SUFFIXES:
        from viewer.io.export_gltf import write_baked_gltf

        bakes = [bake.bake_weights(rig, c, tolerance=tolerance, turned=bake.joints_turned_by(rig, c)) for c in clips]
        for b in bakes:
            print(b.summary())
        rest = rig.frame_inputs(mode="psd").activations
        write_baked_gltf(source, out, rig, bakes, rest_activations=rest)
        print(f"wrote {out}: {len(bakes)} clip(s) baked; extras.psd kept (the three.js runtime and psd read it live)")
    else:
        from viewer.io.usd_export import write_usd

        report = write_usd(rig, clips, out, tolerance=tolerance)
        for line in report.lines:
            print(line)
        print(f"wrote {out}: UsdSkel, {len(clips)} clip(s)")
    return EXIT_OK
