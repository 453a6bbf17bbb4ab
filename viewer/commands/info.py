"""``psd info``: a plain-text description of a rig or a glTF file."""

from __future__ import annotations

from typing import TYPE_CHECKING

from viewer.commands import arguments
from viewer.errors import EXIT_OK

if TYPE_CHECKING:  # (the rig and the solver are imported where they are used: every psd command imports this one)
    from viewer.core.model import Scene
    from viewer.core.rig import Rig


def register(sub) -> None:
    p = sub.add_parser("info", help="describe a rig or glTF file")
    p.add_argument("rig", metavar="RIG", help=arguments.RIG_HELP)
    arguments.add_pose_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.io.gltf import load_scene
    from viewer.io.rig_format import default_mesh_node
    from viewer.io.rigs import rig_from_scene
    from viewer.paths import resolve_rig

    scene = load_scene(resolve_rig(args.rig))
    if "psd" not in scene.extras and default_mesh_node(scene) is None:
        print(describe_scene(scene))  # a valid file with nothing to deform is still described
        return EXIT_OK
    print(describe(arguments.with_overrides(rig_from_scene(scene), args)))
    return EXIT_OK


def describe_scene(scene: Scene) -> str:
    """A file with nothing to deform (no mesh node): its nodes, meshes, skins, animations and warnings."""
    out = _scene_lines(scene)
    out.append("deformed node: none (the file has no mesh node; psd pose needs one)")
    out.extend(_warning_lines(scene.warnings))
    return "\n".join(out)


def _warning_lines(warnings) -> list[str]:
    if not warnings:
        return ["warnings: none"]
    return [f"warnings ({len(warnings)}):"] + [f"  {w}" for w in warnings]


def _scene_lines(s: Scene) -> list[str]:
    out: list[str] = [f"file: {s.source}"]
    out.append(f"nodes: {len(s.nodes)}   meshes: {len(s.meshes)}   skins: {len(s.skins)}   "
               f"animations: {len(s.animations)}")
    out.append("meshes:")
    for i, m in enumerate(s.meshes):
        v = sum(len(p.positions) for p in m.primitives)
        t = sum(len(p.indices) for p in m.primitives)
        n_targets = len(m.primitives[0].targets) if m.primitives else 0
        out.append(f"  {i}: {m.name or '(unnamed)'}: {len(m.primitives)} primitive(s), {v} vertices, {t} triangles, "
                   f"{n_targets} morph target(s)")
        if n_targets:
            names = ", ".join(m.target_names[:12]) + (" ..." if n_targets > 12 else "")
            out.append(f"     targets: {names}")
    for i, sk in enumerate(s.skins):
        names = [s.nodes[j].name or f"node {j}" for j in sk.joints]
        shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
        out.append(f"skin {i}: {sk.name or '(unnamed)'}: {len(sk.joints)} joints: {shown}")
    for i, a in enumerate(s.animations):
        out.append(f"animation {i}: {a.name or '(unnamed)'}: {len(a.channels)} channels, {a.duration:.3f} s")
    return out


def describe(rig: Rig) -> str:
    """Meshes, skins, morph targets, animations, pose space, solver diagnostics, corrective memory, warnings."""
    s = rig.scene
    out = _scene_lines(s)
    node = s.nodes[rig.mesh_node]
    out.append(f"deformed node: {rig.mesh_node} ({node.name or 'unnamed'}), mesh {node.mesh}, "
               f"{rig.vertex_count} vertices, {_skinning_text(rig)}")
    ps = rig.pose_space
    if ps is None:
        out.append("pose space: none (plain glTF: modes ssd and blend)")
    else:
        if len(ps.meshes) > 1:
            out.append("deformed meshes: " + ", ".join(f"{m} ({s.nodes[m].name or 'unnamed'})" for m in ps.meshes) +
                       f": {rig.vertex_count} vertices in this order")
        solve = rig.solved
        several = len(ps.drivers) > 1
        out.append(f"pose space: {len(ps.axes)} axes, {len(ps.examples)} examples" +
                   (f" in {len(ps.drivers)} drivers (independent pose spaces; their correctives add up)" if several
                    else ""))
        for k, driver in enumerate(ps.drivers):
            lines = _driver_lines(rig, driver, solve.drivers[k], rig.solvers[k])
            if several:
                out.append(f"driver {driver.name}:")
                lines = ["  " + line for line in lines]
            out += lines
        form = ("per-vertex coefficients (weighted PSD)" if solve.weighted is not None
                else "Lagrange form: the examples' morph-target deltas, weighted per frame")
        out.append(f"  correctives: {form}")
        report = rig.storage_report("psd")
        if report is not None:
            out.append(f"  storage ({rig.storage.precision}, threshold {rig.storage.threshold:g}): "
                       f"{report.describe()}")
        for w in solve.warnings:
            out.append(f"  warning: {w}")
    out.extend(_warning_lines(rig.warnings))
    return "\n".join(out)


def _skinning_text(rig: Rig) -> str:
    if rig.skin_index is not None and rig.palette is None:
        return f"skinned (skin {rig.skin_index})"
    if rig.palette is not None:
        return f"on a palette of {len(rig.palette.nodes)} bones and nodes (several meshes)"
    return "unskinned"


def _axis_text(rig: Rig, a) -> str:
    s = rig.scene
    if a.kind == "abstract":
        return "abstract"
    joint = f"joint {a.joint} ({s.nodes[a.joint].name or 'unnamed'})"
    if a.kind == "swing":
        return (f"{joint} swing, component {a.swing}, about twist axis "
                f"[{', '.join(f'{x:g}' for x in a.twist_axis)}], degrees")
    return f"{joint} about [{', '.join(f'{x:g}' for x in a.rotation_axis)}], degrees"


def _driver_lines(rig: Rig, driver, solve, settings) -> list[str]:
    """The axes, examples, solver and diagnostics of one driver."""
    from viewer.core.kernels import KERNELS
    from viewer.core.solve import IMPLICIT_DEFAULT_NAME, leave_one_out_error

    out = []
    for a in driver.axes:
        out.append(f"  axis {a.name}: [{a.min:g}, {a.max:g}], default {a.default:g}, {_axis_text(rig, a)}")
    for e in driver.examples:
        pose = ", ".join(f"{k}={v:g}" for k, v in e.pose.items()) or "default pose"
        targets = ", ".join(f"{t} ({rig.geometry.target_names[t]})" for t in e.targets)
        helpers = f"; helper joints {', '.join(rig.scene.nodes[h.joint].name or str(h.joint) for h in e.helpers)}" \
            if e.helpers else ""
        out.append(f"  example {e.name}: target{'s' if len(e.targets) > 1 else ''} {targets}, pose {pose}{helpers}")
    out.append(f"solver: {settings.describe()}")
    if IMPLICIT_DEFAULT_NAME in solve.names:
        out.append("  the default pose is an implicit example with zero displacement")
    d = solve.diagnostics
    if d is not None:
        if KERNELS[solve.settings.kernel].shaped:
            sigma = f"{solve.settings.sigma:g}"
            if d.sigma_chosen_by_loo:
                sigma += f" (chosen by leave-one-out, LOO RMS error {d.loo_error:.3g})"
        else:
            sigma = f"none (the {solve.settings.kernel} kernel has no width)"
        out.append(f"  sigma: {sigma}")
        out.append(f"  condition number: {d.condition_number:.3g}   relative residual: {d.relative_residual:.3g}")
        if d.amplification is not None:
            out.append(f"  amplification: correctives reach about {d.amplification:.3g}x the largest sculpted "
                       "delta inside the axis ranges (the largest sum of |cardinal weights| sampled there)")
        if d.nearest_pair is not None:
            a, b, dist = d.nearest_pair
            out.append(f"  closest examples: {a} and {b}, distance {dist:.3g} (normalised units)")
        loo = leave_one_out_error(solve, rig.geometry)
        if loo is not None and not d.sigma_chosen_by_loo:
            out.append(f"  leave-one-out RMS error: {loo:.3g} (scene units, over every vertex coordinate)")
    return out
