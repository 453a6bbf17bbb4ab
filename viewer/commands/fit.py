"""``psd fit``: a mesh sequence in, a rig out — proxy bones and weights by skinning decomposition, and what skinning
cannot fit kept as per-frame correctives (``--correctives C``) or pose-space correctives (``--pose-space``).

Stages, each reported with its time and its errors (E_RMS, the largest vertex error over the rest mesh's
bounding-box diagonal, the worst frame): read the sequence (``viewer.io.sequences``), fit linear blend skinning
(``viewer.core.ssdr``), the correctives (``viewer.core.fit_correctives``), write the GLB
(``viewer.io.fitted_rig``), and replay it: the written file posed at every frame through the runtime
(``viewer.io.rigs.load_rig(...).deform``, what ``psd pose --animation 0 --time T`` does). docs/fit.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable

import numpy as np

from viewer.errors import EXIT_OK, PsdError

#: Default number of pose-space examples (``--examples``).
DEFAULT_EXAMPLES = 16
PROGRESS_WIDTH = 24


def register(sub) -> None:
    p = sub.add_parser("fit", help="fit proxy bones, weights and correctives to a mesh sequence; write a glTF rig",
                       description="Fit B rigid proxy bones and sparse convex weights to a mesh sequence (skinning "
                                   "decomposition), keep what skinning cannot fit as correctives, and write a "
                                   "glTF 2.0 rig that replays the sequence (docs/fit.md).")
    p.add_argument("sequence", metavar="SEQUENCE",
                   help="a folder of OBJ frames (natural order), a quoted glob, an .npz (frames, rest, faces), an "
                        ".npy (F, V, 3), or a glTF/GLB with --animation")
    p.add_argument("-o", "--out", metavar="OUT.glb", required=True, help="the fitted rig (glTF binary)")
    p.add_argument("--bones", type=int, required=True, metavar="B", help="the number of proxy bones")
    p.add_argument("--influences", type=int, default=4, metavar="K",
                   help="at most K bones per vertex (default 4; above 4 a second JOINTS/WEIGHTS set is written, "
                        "which most runtimes ignore)")
    p.add_argument("--iterations", type=int, default=30, metavar="N",
                   help="at most N alternations of the weight and bone updates (default 30; stops earlier when "
                        "E_RMS improves by less than 0.1%% three times running)")
    p.add_argument("--correctives", type=int, default=0, metavar="C",
                   help="keep the residual as C truncated-SVD shapes in the rest frame (morph targets with a "
                        "weight animation)")
    p.add_argument("--pose-space", action="store_true",
                   help="keep the residual as pose-space correctives on the fitted bones: a driver per bone, its "
                        "swing and twist (extras.psd version 2)")
    p.add_argument("--examples", type=int, default=None, metavar="N",
                   help=f"with --pose-space: at most N example frames per driver, farthest-point over its pose "
                        f"space (default {DEFAULT_EXAMPLES})")
    p.add_argument("--one-pose-space", action="store_true",
                   help="with --pose-space: one pose space over every bone's rotation (version 1: three twist axes "
                        "per bone, one set of examples) instead of a driver per bone")
    p.add_argument("--rest", metavar="REST.obj", help="the rest mesh (default: the first frame)")
    p.add_argument("--animation", metavar="NAME|INDEX", help="the clip of a glTF/GLB sequence")
    p.add_argument("--fps", type=float, default=24.0, metavar="F",
                   help="frames per second of the written animation, and the sampling rate of a glTF clip "
                        "(default 24)")
    p.add_argument("--smoothness", type=float, default=None, metavar="L",
                   help="the Laplacian weight of the weight solve (default 1e-3; 0 turns it off)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="the initialisation's random seed (default 0)")
    p.add_argument("--report", metavar="REPORT.json", help="write the stage table and errors as JSON")
    p.set_defaults(run=run)


# ------------------------------------------------------------------------------------------------ the pipeline
@dataclasses.dataclass(frozen=True)
class FitOptions:
    """The options of one fit (the command line's, checked by :meth:`validate`)."""

    bones: int
    influences: int = 4
    iterations: int = 30
    correctives: int = 0
    pose_space: bool = False
    examples: int | None = None
    one_pose_space: bool = False
    fps: float = 24.0
    smoothness: float | None = None
    seed: int = 0

    def validate(self, vertex_count: int | None = None) -> "FitOptions":
        from viewer.core.ssdr import MAX_INFLUENCES

        if self.bones < 1:
            raise PsdError(f"--bones {self.bones}: expected at least 1 bone")
        if vertex_count is not None and self.bones > vertex_count:
            raise PsdError(f"--bones {self.bones} is more than the {vertex_count} vertices of the sequence: each "
                           f"bone needs a vertex of its own (expected 1 to {vertex_count})")
        if not 1 <= self.influences <= MAX_INFLUENCES:
            raise PsdError(f"--influences {self.influences}: expected 1 to {MAX_INFLUENCES}")
        if self.iterations < 0:
            raise PsdError(f"--iterations {self.iterations}: expected 0 or more")
        if self.correctives < 0:
            raise PsdError(f"--correctives {self.correctives}: expected 0 or more shapes")
        if self.pose_space and self.correctives:
            raise PsdError("--pose-space and --correctives both keep the residual: choose one (per-frame shapes "
                           "replay the sequence; the pose space corrects other poses too)")
        if self.examples is not None and not self.pose_space:
            raise PsdError("--examples needs --pose-space")
        if self.one_pose_space and not self.pose_space:
            raise PsdError("--one-pose-space needs --pose-space")
        if self.examples is not None and self.examples < 1:
            raise PsdError(f"--examples {self.examples}: expected at least 1")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise PsdError(f"--fps {self.fps:g}: expected frames per second > 0")
        if self.smoothness is not None and not (math.isfinite(self.smoothness) and self.smoothness >= 0):
            raise PsdError(f"--smoothness {self.smoothness:g}: expected a number >= 0")
        return self


@dataclasses.dataclass
class Stage:
    """One row of the report: what ran, how long, and (where there is an approximation) its errors."""

    name: str
    seconds: float
    error: object | None = None  # viewer.core.ssdr.FitError
    note: str = ""

    def as_dict(self, labels: tuple[str, ...] = ()) -> dict:
        out = {"stage": self.name, "seconds": round(self.seconds, 4)}
        if self.error is not None:
            out.update(self.error.as_dict())
            if labels:
                out["worst_frame_label"] = labels[self.error.worst_frame]
        if self.note:
            out["note"] = self.note
        return out


@dataclasses.dataclass
class FitResult:
    """What :func:`fit_sequence` made: the rig to write, the stages so far, the reconstruction it promises (the
    LBS fit plus the correctives, ``(F, V, 3) float64``) and the LBS fit itself."""

    rig: object  # viewer.io.fitted_rig.FittedRig
    stages: list[Stage]
    reconstruction: np.ndarray
    fit: object  # viewer.core.ssdr.SkinningFit
    warnings: list[str]


def fit_sequence(sequence, options: FitOptions, *, progress: Callable | None = None) -> FitResult:
    """Fit a read sequence (``viewer.io.sequences.MeshSequence``): the LBS fit, then the correctives."""
    from viewer.core import fit_correctives as fc
    from viewer.core import ssdr
    from viewer.io.fitted_rig import FittedRig

    options = options.validate(sequence.vertex_count)
    rest, frames = sequence.rest, sequence.frames
    stages: list[Stage] = []
    warnings: list[str] = []
    start = time.perf_counter()
    smoothness = ssdr.SMOOTHNESS if options.smoothness is None else options.smoothness
    fit = ssdr.fit_skinning(rest, frames, options.bones, influences=options.influences,
                            iterations=options.iterations, triangles=sequence.triangles, smoothness=smoothness,
                            seed=options.seed, progress=progress)
    reconstruction = fit.reconstruct(rest)
    iterations_run = len(fit.history) - 1
    stages.append(Stage(f"skinning ({options.bones} bones, K={min(options.influences, options.bones)})",
                        time.perf_counter() - start, ssdr.fit_error(rest, frames, reconstruction),
                        f"{iterations_run} iterations"))
    used = np.unique(fit.joints[fit.weights > 0])
    if len(used) < options.bones:
        warnings.append(f"{options.bones - len(used)} of the {options.bones} bones lost every vertex during the "
                        "weight updates (the sequence moves fewer independent parts than bones): they are kept as "
                        "joints without influence; fewer --bones fits as well")
    if sequence.triangles is None:
        warnings.append("the sequence has no faces: the weights are solved without the smoothness term and the "
                        "rig is written as points")
    parents = fc.bone_tree(fit)
    centres = fc.bone_centres(rest, fit)
    targets = np.zeros((0, len(rest), 3))
    target_weights = np.zeros((fit.frame_count, 0))
    names: tuple[str, ...] = ()
    pose_space = None
    if options.correctives or options.pose_space:
        start = time.perf_counter()
        residuals = fc.rest_residuals(rest, frames, fit)
        if residuals.ill_conditioned:
            warnings.append(f"{residuals.ill_conditioned} (frame, vertex) pairs have a singular blended skin matrix "
                            "and their residual was taken back to the rest frame by least squares")
        if options.correctives:
            corr = fc.compress(residuals.deltas, options.correctives)
            targets, target_weights = corr.basis, corr.coefficients
            names = tuple(f"corrective_{c}" for c in range(len(targets)))
            reconstruction = fc.skinned_with(rest, fit, corr.displacements())
            label = f"correctives ({len(targets)} shapes, {100 * corr.energy:.4g}% of the residual)"
            if len(targets) < options.correctives:
                warnings.append(f"--correctives {options.correctives}: the residual has rank {len(targets)}, so "
                                f"{len(targets)} shapes keep all of it")
        else:
            count = options.examples or DEFAULT_EXAMPLES
            local = fc.local_rotations(fit.rotations, parents)
            if options.one_pose_space:
                space = fc.fit_pose_space(residuals.deltas, local, parents, examples=count)
            else:
                space = fc.fit_drivers(residuals.deltas, local, parents, fit, fc.bone_directions(rest, fit),
                                       examples=count)
            targets, target_weights = space.shapes, space.activations
            names = tuple(e.name for e in space.pose_space.examples)
            reconstruction = fc.skinned_with(rest, fit, np.einsum("fn,nvi->fvi", target_weights, targets))
            drivers = space.pose_space.drivers
            if not names:
                warnings.append("no fitted bone turns by 1 degree or more over the sequence: the rig has no "
                                "pose-space correctives")
                label = "pose space (no turning bone)"
            else:
                pose_space = space.pose_space
                sigmas = [d.solver.sigma for d in drivers]
                label = (f"pose space ({len(pose_space.axes)} axes, {len(names)} examples, sigma "
                         f"{pose_space.solver.sigma:.3g})" if options.one_pose_space else
                         f"drivers ({len(drivers)} bones, {len(pose_space.axes)} axes, {len(names)} examples, sigma "
                         f"{min(sigmas):.3g}-{max(sigmas):.3g})")
            short = [len(d.examples) for d in drivers if len(d.examples) < count] if names else []
            if short and options.one_pose_space:
                warnings.append(f"--examples {count}: the sequence has {len(names)} distinct poses, all of them "
                                "examples")
            elif short:
                warnings.append(f"--examples {count}: {len(short)} of the {len(drivers)} drivers have fewer distinct "
                                f"poses (as few as {min(short)}), all of them examples")
        stages.append(Stage(label, time.perf_counter() - start, ssdr.fit_error(rest, frames, reconstruction)))
    description = (f"psd fit of {os.path.basename(sequence.source.rstrip('/')) or sequence.source}: "
                   f"{options.bones} bones, {fit.frame_count} frames")
    rig = FittedRig(rest, sequence.triangles, fit, parents, centres, options.fps, targets, target_weights, names,
                    pose_space, description)
    return FitResult(rig, stages, reconstruction, fit, warnings)


def replay(path: str | os.PathLike, frame_count: int, fps: float) -> np.ndarray:
    """The written rig posed at every key time ``k / fps`` through the runtime (``psd pose --animation 0 --time``),
    ``(F, V, 3) float64``."""
    from viewer.io.rigs import load_rig
    from viewer.io.sequences import animation_frames

    frames, _ = animation_frames(load_rig(path), 0, fps)
    if len(frames) != frame_count:
        raise PsdError(f"the written animation has {len(frames)} frames at {fps:g} fps, expected {frame_count}",
                       file=path, pointer="/animations/0")
    return frames.astype(np.float64)


# ------------------------------------------------------------------------------------------------ output
class ProgressBar:
    """A one-line progress bar with the current error on a terminal (nothing when the stream is not one)."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self.shown = False

    def __call__(self, stage: str, done: int, total: int, e_rms: float | None) -> None:
        if not self.live:
            return
        filled = PROGRESS_WIDTH * done // max(1, total)
        bar = "#" * filled + "-" * (PROGRESS_WIDTH - filled)
        error = f"  E_RMS {e_rms:.3f}" if e_rms is not None else ""
        self.stream.write(f"\rpsd fit: {stage:<10} [{bar}] {done}/{total}{error}   ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False


def table(stages: list[Stage], labels: tuple[str, ...] = ()) -> str:
    """The stage table printed after a fit."""
    rows = [("stage", "seconds", "E_RMS", "max error", "worst frame")]
    for s in stages:
        e = s.error
        worst = "" if e is None else (f"{e.worst_frame}" + (f" ({labels[e.worst_frame]})" if labels else ""))
        rows.append((s.name + (f" [{s.note}]" if s.note else ""), f"{s.seconds:.2f}",
                     "" if e is None else f"{e.e_rms:.3f}", "" if e is None else f"{e.max_error:.2e}", worst))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = ["  ".join(c.ljust(w) if i in (0, 4) else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


def run(args) -> int:
    from viewer.commands.report import warn
    from viewer.core import ssdr
    from viewer.io.atomic import write_bytes_atomic
    from viewer.io.fitted_rig import write_fitted_rig
    from viewer.io.sequences import read_sequence

    options = FitOptions(bones=args.bones, influences=args.influences, iterations=args.iterations,
                         correctives=args.correctives, pose_space=args.pose_space, examples=args.examples,
                         one_pose_space=args.one_pose_space, fps=args.fps, smoothness=args.smoothness,
                         seed=args.seed).validate()
    if not str(args.out).lower().endswith(".glb"):
        raise PsdError(f"-o {args.out}: psd fit writes a glTF binary, expected a .glb name")
    start = time.perf_counter()
    sequence = read_sequence(args.sequence, rest=args.rest, animation=args.animation, fps=args.fps)
    read = Stage(f"read ({sequence.frame_count} frames, {sequence.vertex_count} vertices)",
                 time.perf_counter() - start)
    bar = ProgressBar()
    try:
        result = fit_sequence(sequence, options, progress=bar)
    finally:
        bar.close()
    stages = [read] + result.stages
    start = time.perf_counter()
    write_fitted_rig(args.out, result.rig)
    stages.append(Stage("write", time.perf_counter() - start))
    start = time.perf_counter()
    replayed = replay(args.out, sequence.frame_count, options.fps)
    stages.append(Stage("replay (the written file, posed by psd)", time.perf_counter() - start,
                        ssdr.fit_error(sequence.rest, sequence.frames, replayed)))
    labels = sequence.labels
    print(table(stages, labels))
    space = result.rig.pose_space
    kept = (f", {len(result.rig.targets)} correctives" if options.correctives else
            "" if not options.pose_space or space is None else
            f", pose space of {len(space.examples)} examples" if options.one_pose_space else
            f", {len(space.drivers)} drivers of {len(space.examples)} examples")
    print(f"wrote {args.out}: {sequence.vertex_count} vertices, {options.bones} bones, "
          f"{min(options.influences, options.bones)} influences{kept}, {sequence.frame_count} frames at "
          f"{options.fps:g} fps")
    if args.report:
        doc = {"sequence": sequence.source, "rest": sequence.rest_source, "frames": sequence.frame_count,
               "vertices": sequence.vertex_count, "output": os.fspath(args.out),
               "options": dataclasses.asdict(options), "e_rms_history": list(result.fit.history),
               "stages": [s.as_dict(labels) for s in stages]}
        write_bytes_atomic(args.report, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))
    for text in result.warnings:
        warn(text)
    return EXIT_OK
