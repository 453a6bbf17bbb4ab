"""``psd check``: render regression tests of a user's own rigs, from a TOML manifest.

    psd check MANIFEST [--update] [--junit REPORT.xml] [--out FAILURES_DIR] [--jobs N] [--case NAME ...]

Each ``[[case]]`` is rendered headless at exactly its size and compared with its reference image (and, with
``vertices = true``, its deformed vertices with a stored ``.npy``) with the two-knob tolerance of
``viewer.imagediff``. Exit 0 when every case matches, 1 when any differs or has no reference, 2 for a bad manifest
(one line naming the file, the case and the key). The same comparison backs the ``psd_snapshot`` pytest fixture
(``viewer.pytest_plugin``). docs/check.md has the manifest reference and what differs between drivers.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from viewer.errors import PsdError
from viewer.imagediff import DEFAULT_MAX_FRACTION, DEFAULT_THRESHOLD, ImageComparison, compare_images, diff_image

DEFAULT_SIZE = (320, 240)
DEFAULT_VERTEX_TOLERANCE = 1e-5
DEFAULT_REFERENCES = "refs"
#: What [defaults] may set; every one of them can be set per case too.
DEFAULT_KEYS = ("size", "references", "threshold", "max_fraction", "vertex_tolerance", "camera", "target", "mode",
                "heatmap", "wireframe", "label", "solver")
CASE_KEYS = ("name", "rig", "animation", "time", "pose", "example", "joints", "mode", "solver", "weights", "heatmap",
             "wireframe", "label", "vertices", "size", "threshold", "max_fraction", "vertex_tolerance", "camera",
             "target", "compare")
SOLVER_KEYS = ("method", "kernel", "sigma", "smoothing", "polynomial", "weighted", "power")
EXIT_OK, EXIT_DIFFERS, EXIT_BAD_MANIFEST = 0, 1, 2


@dataclasses.dataclass
class Case:
    """One checked picture: what to render, how to compare it, where its references are."""

    name: str
    rig: str  # a path (resolved) or a bundled rig name
    request: dict  # Rig.frame_inputs keywords + mode (+ joints)
    size: tuple[int, int]
    threshold: int
    max_fraction: float
    vertex_tolerance: float
    vertices: bool
    camera: str | None
    target: tuple[float, float, float] | None
    heatmap: bool
    wireframe: bool
    label: bool
    solver: dict
    compare: str | None
    references: Path
    manifest: str = ""  # the file the case came from, and its pointer there, for errors found later
    where: str = ""

    @property
    def image_path(self) -> Path:
        return self.references / f"{self.name}.png"

    @property
    def vertices_path(self) -> Path:
        return self.references / f"{self.name}.npy"


@dataclasses.dataclass
class Outcome:
    """What checking one case found."""

    case: Case
    status: str  # "pass", "fail", "missing", "updated"
    image: ImageComparison | None = None
    vertex_error: float | None = None  # of the bbox diagonal
    message: str = ""
    seconds: float = 0.0


# ------------------------------------------------------------------------------------------------ the manifest
class _Manifest:
    """Typed access to the TOML with the file, the case and the key in every error."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, message: str, where: str) -> PsdError:
        return PsdError(message, file=str(self.path), pointer=where)

    def number(self, table: Mapping, key: str, where: str, *, default, minimum=None, integer=False):
        if key not in table:
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)) \
                or not math.isfinite(v) or (minimum is not None and v < minimum):
            kind = "an integer" if integer else "a number"
            raise self.fail(f"{key} = {v!r}: expected {kind}" + (f" >= {minimum:g}" if minimum is not None else ""),
                            f"{where}/{key}")
        return v

    def flag(self, table: Mapping, key: str, where: str, default: bool) -> bool:
        v = table.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"{key} = {v!r}: expected true or false", f"{where}/{key}")
        return v

    def text(self, table: Mapping, key: str, where: str, default=None):
        v = table.get(key, default)
        if v is not None and not isinstance(v, str):
            raise self.fail(f"{key} = {v!r}: expected a string", f"{where}/{key}")
        return v


def _size(m: _Manifest, value, where: str) -> tuple[int, int]:
    from viewer.options import parse_size

    if not isinstance(value, str):
        raise m.fail(f"size = {value!r}: expected a string WIDTHxHEIGHT such as \"320x240\"", where)
    try:
        return parse_size(value, option="size", example="320x240")
    except PsdError as e:
        raise m.fail(e.message, where) from None


def _camera(m: _Manifest, value, where: str) -> str | None:
    if value is None:
        return None
    parts = str(value).split(",") if isinstance(value, str) else []
    try:
        ok = len(parts) == 3 and all(math.isfinite(float(p)) for p in parts) and float(parts[2]) > 0
    except ValueError:
        ok = False
    if not ok:
        raise m.fail(f"camera = {value!r}: expected \"AZIMUTH,ELEVATION,DISTANCE\" (degrees, degrees, scene units "
                     "> 0)", where)
    return value


def _target(m: _Manifest, value, where: str):
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise m.fail(f"target = {value!r}: expected [x, y, z] (scene units)", where)
    return tuple(float(v) for v in value)


def _name_ok(name: str) -> bool:
    return bool(name) and all(c.isalnum() or c in "-_." for c in name) and not name.startswith(".")


def load_manifest(path: str | os.PathLike) -> list[Case]:
    """The cases of a manifest, every value checked; a PsdError names the file, the case and the key."""
    path = Path(path)
    m = _Manifest(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PsdError("manifest not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise PsdError(f"cannot read the manifest: {e}", file=str(path)) from None
    except tomllib.TOMLDecodeError as e:
        raise PsdError(f"not valid TOML: {e}", file=str(path)) from None
    for key in raw:
        if key not in ("defaults", "case"):
            raise m.fail(f"unknown table {key!r}: expected [defaults] and [[case]]", f"/{key}")
    defaults = raw.get("defaults", {})
    if not isinstance(defaults, dict):
        raise m.fail("[defaults] must be a table", "/defaults")
    for key in defaults:
        if key not in DEFAULT_KEYS:
            raise m.fail(f"unknown key {key!r} in [defaults]: expected one of {', '.join(DEFAULT_KEYS)}",
                         f"/defaults/{key}")
    cases_raw = raw.get("case", [])
    if not isinstance(cases_raw, list) or not cases_raw:
        raise m.fail("no [[case]] tables: expected at least one case", "/case")
    base = path.parent
    out: list[Case] = []
    for i, c in enumerate(cases_raw):
        case = parse_case(m, c, defaults, base, f"/case/{i}", i)
        if any(o.name == case.name for o in out):
            raise m.fail(f"case {case.name!r}: the name is used twice; expected unique names", f"/case/{i}/name")
        out.append(case)
    return out


def parse_case(m: _Manifest, c, defaults: Mapping, base: Path, where: str, i: int = 0) -> Case:
    """One ``[[case]]`` table (or the ``psd_snapshot`` fixture's keywords) with ``defaults``, paths relative to
    ``base``; a PsdError names the file, the case and the key."""
    if not isinstance(c, dict):
        raise m.fail("each [[case]] must be a table", where)
    name = c.get("name")
    label = f"case {name!r}" if isinstance(name, str) else f"case {i}"
    for key in c:
        if key not in CASE_KEYS:
            raise m.fail(f"{label}: unknown key {key!r}, expected one of {', '.join(CASE_KEYS)}", f"{where}/{key}")
    if not isinstance(name, str) or not _name_ok(name):
        raise m.fail(f"{label}: name {name!r}: expected letters, digits, '-', '_' or '.' (file names derive "
                     "from it)", f"{where}/name")
    merged = {**defaults, **c}
    rig = merged.get("rig")
    if not isinstance(rig, str) or not rig:
        raise m.fail(f"{label}: rig = {rig!r}: expected a path or a bundled rig name", f"{where}/rig")
    rig_path = base / rig
    if not rig_path.is_file():
        from viewer.cli import BUNDLED_RIGS

        if rig not in BUNDLED_RIGS:
            raise m.fail(f"{label}: rig {rig!r} not found (relative to the manifest's folder)", f"{where}/rig")
        rig_resolved = rig
    else:
        rig_resolved = str(rig_path)
    request: dict = {"pose": {}, "mode": m.text(merged, "mode", where), "weights": None, "animation": None,
                     "time": 0.0, "joints": None}
    pose = merged.get("pose", {})
    if not isinstance(pose, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                             for v in pose.values()):
        raise m.fail(f"{label}: pose = {pose!r}: expected a table of axis = number", f"{where}/pose")
    request["pose"] = {str(k): float(v) for k, v in pose.items()}
    example = m.text(merged, "example", where)
    if example is not None:
        request["example"] = example
    if "animation" in merged:
        a = merged["animation"]
        if isinstance(a, bool) or not isinstance(a, (int, str)):
            raise m.fail(f"{label}: animation = {a!r}: expected an index or a name", f"{where}/animation")
        request["animation"] = a
    request["time"] = float(m.number(merged, "time", where, default=0.0, minimum=0.0))
    if "time" in merged and "animation" not in merged:
        raise m.fail(f"{label}: time needs animation", f"{where}/time")
    joints = merged.get("joints")
    if joints is not None:
        if not isinstance(joints, dict) or not all(
                isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and
                                                            not isinstance(x, bool) for x in v)
                for v in joints.values()):
            raise m.fail(f"{label}: joints = {joints!r}: expected a table of joint = [rx, ry, rz] (degrees)",
                         f"{where}/joints")
        request["joints"] = {str(k): tuple(float(x) for x in v) for k, v in joints.items()}
    weights = merged.get("weights")
    if weights is not None:
        if not isinstance(weights, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                    for x in weights):
            raise m.fail(f"{label}: weights = {weights!r}: expected a list of numbers", f"{where}/weights")
        request["weights"] = [float(x) for x in weights]
    solver = merged.get("solver", {})
    if not isinstance(solver, dict):
        raise m.fail(f"{label}: solver must be a table", f"{where}/solver")
    for key in solver:
        if key not in SOLVER_KEYS:
            raise m.fail(f"{label}: unknown solver key {key!r}, expected one of {', '.join(SOLVER_KEYS)}",
                         f"{where}/solver/{key}")
    compare = m.text(merged, "compare", where)
    if compare not in (None, "ssd", "blend"):
        raise m.fail(f"{label}: compare = {compare!r}: expected \"ssd\" or \"blend\"", f"{where}/compare")
    references = merged.get("references", DEFAULT_REFERENCES)
    if not isinstance(references, str):
        raise m.fail(f"{label}: references = {references!r}: expected a folder name", f"{where}/references")
    return Case(
        name=name, rig=rig_resolved, request=request,
        size=_size(m, merged.get("size", f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}"), f"{where}/size"),
        threshold=int(m.number(merged, "threshold", where, default=DEFAULT_THRESHOLD, minimum=0, integer=True)),
        max_fraction=float(m.number(merged, "max_fraction", where, default=DEFAULT_MAX_FRACTION, minimum=0)),
        vertex_tolerance=float(m.number(merged, "vertex_tolerance", where, default=DEFAULT_VERTEX_TOLERANCE,
                                        minimum=0)),
        vertices=m.flag(merged, "vertices", where, False),
        camera=_camera(m, merged.get("camera"), f"{where}/camera"),
        target=_target(m, merged.get("target"), f"{where}/target"),
        heatmap=m.flag(merged, "heatmap", where, False), wireframe=m.flag(merged, "wireframe", where, False),
        label=m.flag(merged, "label", where, False), solver=dict(solver), compare=compare,
        references=(base / references), manifest=str(m.path), where=where)


# ------------------------------------------------------------------------------------------------ rendering
class _Rigs:
    """Rigs by (file, solver settings), loaded once per process."""

    def __init__(self):
        self._cache: dict = {}

    def get(self, case: Case, where: str = ""):
        from viewer import paths
        from viewer.io.rigs import load_rig

        key = (case.rig, tuple(sorted(case.solver.items())))
        if key not in self._cache:
            base = self._cache.get((case.rig, ()))
            if base is None:
                path = str(paths.bundled_rig(case.rig)) if not os.path.isfile(case.rig) else case.rig
                base = load_rig(path, whole_scene=True)
                self._cache[(case.rig, ())] = base
            rig = base
            if case.solver:
                try:
                    rig = base.with_solver(**case.solver)
                    rig.solver.validate()
                    if rig.pose_space is not None and rig.pose_space.examples:
                        rig.solved  # a solve the case cannot use is its error, named here
                except PsdError as e:
                    field = f"/{e.field[-1]}" if e.field and e.field[0] == "solver" else ""
                    raise PsdError(f"case {case.name!r}: {e.message}", file=case.manifest or e.file,
                                   pointer=f"{case.where}/solver{field}") from None
            self._cache[key] = rig
        return self._cache[key]


def resolve_request(rig, case: Case) -> dict:
    """The case's request with names resolved against the rig (``viewer.requests.resolve``, as psd pose does); a
    refusal names the manifest, the case and the key (and the rig file)."""
    from viewer import requests

    r = case.request
    try:
        return requests.resolve(rig, example=r.get("example"), pose=r.get("pose"), joints=r.get("joints"),
                                animation=r.get("animation"),
                                time=r.get("time") if r.get("animation") is not None else None, mode=r.get("mode"),
                                weights=r.get("weights"), names=requests.MANIFEST)
    except requests.RequestError as e:
        raise PsdError(f"case {case.name!r}: {e.message} (rig {rig.source})", file=case.manifest or e.file,
                       pointer=f"{case.where}/{e.key}") from None


def fit_cameras(cases: Sequence[Case], rigs: _Rigs) -> dict[str, object]:
    """One camera per (rig, panel aspect) over every case of that rig without its own camera, or the case's own."""
    from viewer.gpu import jobs

    groups: dict[tuple, list[Case]] = {}
    out: dict[str, object] = {}
    for c in cases:
        aspect = (c.size[0] // 2 if c.compare else c.size[0]) / c.size[1]
        if c.camera is None and c.target is None:
            groups.setdefault((c.rig, round(aspect, 6)), []).append(c)
        else:
            rig = rigs.get(c)
            requests = jobs._framing_requests(rig, jobs.frame_requests(rig, resolve_request(rig, c), c.compare))
            out[c.name] = jobs.fit_view(c.camera, jobs._deformed_points(rig, requests, check=[]), aspect,
                                        None if c.target is None else np.array(c.target))
    for (_, aspect), group in groups.items():
        clouds = []
        for c in group:
            rig = rigs.get(c)
            requests = jobs._framing_requests(rig, jobs.frame_requests(rig, resolve_request(rig, c), c.compare))
            clouds.append(jobs._deformed_points(rig, requests, check=[]))
        camera = jobs.fit_view(None, np.concatenate(clouds), aspect)
        for c in group:
            out[c.name] = camera
    return out


def render_cases(cases: Sequence[Case], cameras: Mapping[str, object]) -> dict[str, np.ndarray]:
    """The image of every case (one headless context for all), by name."""
    from viewer.gpu import jobs
    from viewer.gpu.renderer import DrawStyle

    rigs = _Rigs()
    images: dict[str, np.ndarray] = {}
    by_rig: dict[tuple, list[Case]] = {}
    for c in cases:
        by_rig.setdefault((c.rig, tuple(sorted(c.solver.items()))), []).append(c)
    for group in by_rig.values():
        rig = rigs.get(group[0])
        with jobs._job(rig, DrawStyle()) as job:
            for c in group:
                job.style = DrawStyle(heatmap=c.heatmap, wireframe=c.wireframe)
                request = resolve_request(rig, c)
                images[c.name] = jobs._frame_image(job, rig, jobs.frame_requests(rig, request, c.compare),
                                                   cameras[c.name], c.size, c.label)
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
                 out_dir: Path | None) -> Outcome:
    """Compare (or, with ``update``, write) the references of one case."""
    from viewer.core.geometry import bbox_diagonal
    from viewer.io.atomic import write_bytes_atomic
    from viewer.io.images import load_png, save_png

    if update:
        save_png(case.image_path, image)
        if vertices is not None:
            buffer = io.BytesIO()
            np.save(buffer, vertices)
            write_bytes_atomic(case.vertices_path, buffer.getvalue())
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
    rigs = _Rigs()
    vertices: dict[str, np.ndarray] = {}
    for c in cases:  # resolve everything (and refuse a bad case) before any rendering
        rig = rigs.get(c)
        request = resolve_request(rig, c)
        if c.vertices or warn is not None:
            points = rig.deform(**request)  # resolve_request gives exactly Rig.deform's keywords
            for text in rig.check_result(points, **request):
                if warn is not None:
                    warn(f"case {c.name!r}: {text}")
            if c.vertices:
                vertices[c.name] = points
    cameras = fit_cameras(cases, rigs)
    images = render_all(cases, cameras, jobs_count)
    out_path = Path(out_dir) if out_dir else None
    outcomes = []
    per_case = (time.perf_counter() - t0) / max(1, len(cases))
    for c in cases:
        o = compare_case(c, images[c.name], vertices.get(c.name), update=update, out_dir=out_path)
        o.seconds = per_case
        outcomes.append(o)
    seconds = time.perf_counter() - t0
    if junit:
        from viewer.io.atomic import write_bytes_atomic

        write_bytes_atomic(junit, junit_xml(outcomes, Path(manifest).stem, seconds).encode("utf-8"))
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
