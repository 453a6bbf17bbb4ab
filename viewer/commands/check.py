"""``psd check``: render regression tests of a user's own rigs, from a TOML manifest.

    psd check MANIFEST [--update] [--junit REPORT.xml] [--out FAILURES_DIR] [--jobs N] [--case NAME ...]

Each ``[[case]]`` (``viewer.commands.manifest``) is rendered headless at exactly its size and compared with its
reference image (and, with ``vertices = true``, its deformed vertices with a stored ``.npy``) with the two-knob
tolerance of ``viewer.commands.imagediff``. Exit 0 when every case matches, 1 when any differs or has no reference,
2 for a bad manifest (one line naming the file, the case and the key). The same comparison backs the
``psd_snapshot`` pytest fixture (``viewer.pytest_plugin``). docs/check.md has the manifest reference and what
differs between drivers.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from viewer.commands.imagediff import ImageComparison, compare_images, diff_image
from viewer.commands.manifest import Case, load_manifest
from viewer.errors import EXIT_DIFFERS, EXIT_OK, PsdError
from viewer.io.atomic import StagedOutputs


def register(sub) -> None:
    p = sub.add_parser("check", help="render regression tests of your rigs from a TOML manifest (docs/check.md)")
    p.add_argument("manifest", metavar="MANIFEST", help="a .toml file of [defaults] and [[case]] tables")
    p.add_argument("--update", action="store_true", help="write the references (images, vertices) and exit 0")
    p.add_argument("--junit", metavar="REPORT.xml", help="also write a JUnit XML report, one testcase per case")
    p.add_argument("--out", metavar="FAILURES_DIR",
                   help="write NAME.actual.png, NAME.expected.png and NAME.diff.png of each failing case here")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="render in N processes (same results)")
    p.add_argument("--case", action="append", metavar="NAME", help="check only this case (repeatable)")
    p.set_defaults(run=run)


def run(args) -> int:
    from viewer.commands.report import warn

    return run_check(args.manifest, update=args.update, junit=args.junit, out_dir=args.out, jobs_count=args.jobs,
                     only=args.case or (), echo=lambda s: print(s, flush=True), warn=warn)


@dataclasses.dataclass
class Outcome:
    """What checking one case found."""

    case: Case
    status: str  # "pass", "fail", "missing", "updated"
    image: ImageComparison | None = None
    vertex_error: float | None = None  # of the bbox diagonal
    message: str = ""
    seconds: float = 0.0


# ------------------------------------------------------------------------------------------------ rendering
class RigCache:
    """Rigs by (file, solver settings), loaded once per process."""

    def __init__(self):
        self._cache: dict = {}

    def get(self, case: Case):
        from viewer.io.rigs import load_rig

        key = (case.rig, tuple(sorted(case.solver.items())))
        if key not in self._cache:
            base = self._cache.get((case.rig, ()))
            if base is None:
                base = load_rig(case.rig, whole_scene=True)
                self._cache[(case.rig, ())] = base
            rig = base
            if case.solver:
                try:
                    rig = base.with_solver(**case.solver)
                    if rig.pose_space is not None and rig.pose_space.examples:
                        rig.solved  # a solve the case cannot use is its error, named here
                except PsdError as e:
                    field = f"/{e.field[-1]}" if e.field and e.field[0] == "solver" else ""
                    raise PsdError(f"case {case.name!r}: {e.message}", file=case.manifest or e.file,
                                   pointer=f"{case.where}/solver{field}") from None
            self._cache[key] = rig
        return self._cache[key]


def resolve_request(rig, case: Case) -> dict:
    """The case's request with names resolved against the rig (``viewer.commands.requests.resolve``, as psd pose
    does); a refusal names the manifest, the case and the key (and the rig file)."""
    from viewer.commands import requests

    r = case.request
    try:
        return requests.resolve(rig, example=r.get("example"), pose=r.get("pose"), joints=r.get("joints"),
                                animation=r.get("animation"),
                                time=r.get("time") if r.get("animation") is not None else None, mode=r.get("mode"),
                                weights=r.get("weights"), names=requests.MANIFEST)
    except requests.RequestError as e:
        raise PsdError(f"case {case.name!r}: {e.message} (rig {rig.source})", file=case.manifest or e.file,
                       pointer=f"{case.where}/{e.key}") from None


def _case_points(rig, case: Case) -> np.ndarray:
    """The vertices a case's camera is fitted to (every panel, over its clip when animated)."""
    from viewer.commands.framing import deformed_points, frame_requests, framing_requests

    requests = framing_requests(rig, frame_requests(rig, resolve_request(rig, case), case.compare))
    return deformed_points(rig, requests, check=[])


def fit_cameras(cases: Sequence[Case], rigs: RigCache) -> dict[str, object]:
    """One camera per (rig, panel aspect) over every case of that rig without its own camera, or the case's own."""
    from viewer.commands.framing import fit_view

    groups: dict[tuple, list[Case]] = {}
    out: dict[str, object] = {}
    for c in cases:
        aspect = (c.size[0] // 2 if c.compare else c.size[0]) / c.size[1]
        if c.camera is None and c.target is None:
            groups.setdefault((c.rig, round(aspect, 6)), []).append(c)
        else:
            out[c.name] = fit_view(c.camera, _case_points(rigs.get(c), c), aspect,
                                   None if c.target is None else np.array(c.target))
    for (_, aspect), group in groups.items():
        camera = fit_view(None, np.concatenate([_case_points(rigs.get(c), c) for c in group]), aspect)
        for c in group:
            out[c.name] = camera
    return out


def render_cases(cases: Sequence[Case], cameras: Mapping[str, object]) -> dict[str, np.ndarray]:
    """The image of every case (one headless context per rig), by name."""
    from viewer.commands.framing import frame_requests
    from viewer.commands.pictures import frame_image
    from viewer.gpu.renderer import DrawStyle
    from viewer.gpu.session import RenderSession

    rigs = RigCache()
    images: dict[str, np.ndarray] = {}
    by_rig: dict[tuple, list[Case]] = {}
    for c in cases:
        by_rig.setdefault((c.rig, tuple(sorted(c.solver.items()))), []).append(c)
    for group in by_rig.values():
        rig = rigs.get(group[0])
        with RenderSession(rig) as session:
            for c in group:
                session.style = DrawStyle(heatmap=c.heatmap, wireframe=c.wireframe)
                request = resolve_request(rig, c)
                images[c.name] = frame_image(session, frame_requests(rig, request, c.compare), cameras[c.name],
                                             c.size, c.label)
    return images


def _render_worker(args) -> dict[str, bytes]:
    """A ``--jobs`` worker process: its own EGL context; images come back as PNG bytes."""
    cases, cameras = args
    from viewer.io.images import encode_png

    with np.errstate(all="ignore"):
        return {name: encode_png(image) for name, image in render_cases(cases, cameras).items()}


def render_all(cases: Sequence[Case], cameras: Mapping[str, object], jobs_count: int) -> dict[str, np.ndarray]:
    """Every case's image, in ``jobs_count`` processes (round-robin by rig, so a rig loads in one of them)."""
    if jobs_count <= 1 or len(cases) <= 1:
        return render_cases(cases, cameras)
    import concurrent.futures
    import multiprocessing

    from PIL import Image

    rig_order = list(dict.fromkeys(c.rig for c in cases))
    shares: list[list[Case]] = [[] for _ in range(min(jobs_count, len(cases)))]
    if len(rig_order) >= len(shares):
        for c in cases:
            shares[rig_order.index(c.rig) % len(shares)].append(c)
    else:
        for k, c in enumerate(cases):
            shares[k % len(shares)].append(c)
    shares = [s for s in shares if s]
    ctx = multiprocessing.get_context("spawn")  # no GL state, no threads inherited: each worker starts clean
    with concurrent.futures.ProcessPoolExecutor(max_workers=len(shares), mp_context=ctx) as pool:
        parts = list(pool.map(_render_worker, [(s, {c.name: cameras[c.name] for c in s}) for s in shares]))
    out: dict[str, np.ndarray] = {}
    for part in parts:
        for name, data in part.items():
            with Image.open(io.BytesIO(data)) as im:
                out[name] = np.asarray(im.convert("RGBA"))
    return out


# ------------------------------------------------------------------------------------------------ comparing
def compare_case(case: Case, image: np.ndarray, vertices: np.ndarray | None, *, update: bool,
                 out_dir: Path | None, staged=None) -> Outcome:
    """Compare (or, with ``update``, write) the references of one case; ``staged``
    (``viewer.io.atomic.StagedOutputs``): where the references go, to be put in place with the others at the end."""
    from viewer.core.geometry import bbox_diagonal
    from viewer.io.atomic import npy_bytes, write_bytes_atomic
    from viewer.io.images import encode_png, load_png, save_png

    if update:
        write = staged.write if staged is not None else write_bytes_atomic
        write(case.image_path, encode_png(image))
        if vertices is not None:
            write(case.vertices_path, npy_bytes(vertices))
        return Outcome(case, "updated", message=f"wrote {case.image_path.name}")
    if not case.image_path.is_file():
        return Outcome(case, "missing", message=f"no reference {case.image_path}: run psd check with --update")
    expected = load_png(case.image_path)
    comparison = compare_images(image, expected, threshold=case.threshold, max_fraction=case.max_fraction)
    vertex_error = None
    problems = [] if comparison.matches else [comparison.describe()]
    if vertices is not None:
        if not case.vertices_path.is_file():
            return Outcome(case, "missing", comparison,
                           message=f"no reference {case.vertices_path}: run psd check with --update")
        ref = np.load(case.vertices_path)
        if ref.shape != vertices.shape:
            vertex_error = math.inf
            problems.append(f"{len(vertices)} vertices against {len(ref)} in the reference")
        else:
            vertex_error = float(np.abs(vertices.astype(np.float64) - ref).max(initial=0.0) /
                                 (bbox_diagonal(ref) or 1.0))
            if not vertex_error <= case.vertex_tolerance:
                problems.append(f"vertices moved by {vertex_error:.3g} of the bounding-box diagonal "
                                f"(allowed {case.vertex_tolerance:g})")
    status = "pass" if not problems else "fail"
    if status == "fail" and out_dir is not None:
        save_png(out_dir / f"{case.name}.actual.png", image)
        save_png(out_dir / f"{case.name}.expected.png", expected)
        save_png(out_dir / f"{case.name}.diff.png", diff_image(image, expected))
    return Outcome(case, status, comparison, vertex_error, "; ".join(problems))


def junit_xml(outcomes: Sequence[Outcome], suite: str, seconds: float) -> str:
    """One ``<testcase>`` per case; a ``<failure>`` with the numbers for a failing or missing one."""
    # (imported here: every psd command imports this module for its parser)
    from xml.sax.saxutils import quoteattr

    failures = sum(o.status in ("fail", "missing") for o in outcomes)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<testsuites tests="{len(outcomes)}" failures="{failures}" time="{seconds:.3f}">',
             f'  <testsuite name={quoteattr(suite)} tests="{len(outcomes)}" failures="{failures}" errors="0" '
             f'skipped="0" time="{seconds:.3f}">']
    for o in outcomes:
        head = (f'    <testcase classname={quoteattr("psd.check." + suite)} name={quoteattr(o.case.name)} '
                f'time="{o.seconds:.3f}"')
        if o.status in ("fail", "missing"):
            numbers = ""
            if o.image is not None:
                numbers = (f"worst={o.image.worst} fraction={o.image.fraction:.6f} threshold={o.case.threshold} "
                           f"max_fraction={o.case.max_fraction:g}")
            if o.vertex_error is not None:
                numbers += f" vertex_error={o.vertex_error:.3g} vertex_tolerance={o.case.vertex_tolerance:g}"
            lines += [head + ">", f"      <failure message={quoteattr(o.message)} type={quoteattr(o.status)}>"
                      f"{_xml_text(numbers.strip())}</failure>", "    </testcase>"]
        else:
            lines.append(head + "/>")
    lines += ["  </testsuite>", "</testsuites>", ""]
    return "\n".join(lines)


def _xml_text(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def summary(outcomes: Sequence[Outcome]) -> str:
    """The table printed after a run: each case, its result, worst pixel difference and failing fraction."""
    rows = [("case", "result", "worst", "differing", "vertices", "seconds")]
    for o in outcomes:
        worst = "-" if o.image is None or not o.image.same_size else str(o.image.worst)
        frac = "-" if o.image is None else ("size" if not o.image.same_size else f"{100 * o.image.fraction:.3f} %")
        vert = "-" if o.vertex_error is None else f"{o.vertex_error:.2g}"
        rows.append((o.case.name, o.status, worst, frac, vert, f"{o.seconds:.2f}"))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    text = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    for o in outcomes:
        if o.status in ("fail", "missing"):
            text.append(f"{o.case.name}: {o.message}")
    return "\n".join(text)


# ------------------------------------------------------------------------------------------------ the command
def planned_outputs(cases: Sequence[Case], *, update: bool, junit: str | None, out_dir: str | None) -> list:
    """Every file a run may write, as ``(what, path)`` for ``viewer.io.atomic.check_outputs``: with ``update``
    each case's references, the ``--junit`` report, and in ``--out`` each case's three failure images (the folder
    checked as a folder). Checked before anything is rendered, so a refusal leaves nothing behind."""
    from viewer.io.atomic import check_folder

    outputs: list = [("--junit", junit)] if junit is not None else []
    for c in cases if update else []:
        outputs.append((f"case {c.name!r} reference", c.image_path))
        if c.vertices:
            outputs.append((f"case {c.name!r} vertices", c.vertices_path))
    if out_dir is not None:
        check_folder(out_dir, option="--out")
    for c in cases if out_dir is not None else []:
        outputs += [("--out", Path(out_dir) / f"{c.name}.{kind}.png") for kind in ("actual", "expected", "diff")]
    return outputs


def run_check(manifest: str | os.PathLike, *, update: bool = False, junit: str | None = None,
              out_dir: str | None = None, jobs_count: int = 1, only: Sequence[str] = (),
              echo: Callable[[str], None] = print, warn: Callable[[str], None] | None = None) -> int:
    """``psd check``: returns the exit status (0 match, 1 differs or missing; a bad manifest raises PsdError)."""
    t0 = time.perf_counter()
    cases = load_manifest(manifest)
    if only:
        names = {c.name for c in cases}
        unknown = [n for n in only if n not in names]
        if unknown:
            raise PsdError(f"--case {unknown[0]!r} is not in the manifest; its cases are "
                           f"{', '.join(sorted(names))}", file=str(manifest))
        cases = [c for c in cases if c.name in only]
    if not isinstance(jobs_count, int) or jobs_count < 1:
        raise PsdError(f"--jobs {jobs_count!r}: expected a positive number of processes")
    staged = StagedOutputs(planned_outputs(cases, update=update, junit=junit, out_dir=out_dir))  # checked first
    rigs = RigCache()
    vertices: dict[str, np.ndarray] = {}
    for c in cases:  # resolve everything (and refuse a bad case) before any rendering
        rig = rigs.get(c)
        request = resolve_request(rig, c)
        if c.vertices or warn is not None:
            points = rig.deform(**request)  # resolve_request gives exactly Rig.deform's keywords
            for text in rig.result_warnings(points, **request):
                if warn is not None:
                    warn(f"case {c.name!r}: {text}")
            if c.vertices:
                vertices[c.name] = points
    cameras = fit_cameras(cases, rigs)
    images = render_all(cases, cameras, jobs_count)
    out_path = Path(out_dir) if out_dir else None
    outcomes = []
    per_case = (time.perf_counter() - t0) / max(1, len(cases))
    with staged:  # the references and the report are put in place together, at the end
        for c in cases:
            o = compare_case(c, images[c.name], vertices.get(c.name), update=update, out_dir=out_path,
                             staged=staged)
            o.seconds = per_case
            outcomes.append(o)
        seconds = time.perf_counter() - t0
        if junit:
            staged.write(junit, junit_xml(outcomes, Path(manifest).stem, seconds).encode("utf-8"))
    echo(summary(outcomes))
    if update:
        echo(f"updated {len(outcomes)} reference(s) in {', '.join(sorted({str(c.references) for c in cases}))}")
        return EXIT_OK
    bad = [o for o in outcomes if o.status in ("fail", "missing")]
    if bad:
        missing = sum(o.status == "missing" for o in bad)
        echo(f"{len(bad)} of {len(outcomes)} case(s) " + ("differ" if not missing else
             f"differ or have no reference ({missing} missing: run with --update to write them)") +
             (f"; images in {out_dir}" if out_dir and len(bad) > missing else ""))
        return EXIT_DIFFERS
    echo(f"all {len(outcomes)} case(s) match ({seconds:.1f} s)")
    return EXIT_OK
