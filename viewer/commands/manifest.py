"""``psd check`` manifests: the TOML file of ``[defaults]`` and ``[[case]]`` tables, every value checked, and a
:class:`Case` per picture (the ``psd_snapshot`` fixture's keywords are parsed as a case too). docs/check.md has
every key. A bad value is one :class:`~viewer.errors.PsdError` naming the file, the case and the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path

from viewer.commands.imagediff import DEFAULT_MAX_FRACTION, DEFAULT_THRESHOLD
from viewer.core.modes import COMPARE_MODES
from viewer.core.posespace import SOLVER_FIELDS
from viewer.errors import PsdError, json_pointer
from viewer.io.atomic import OutputError, check_name
from viewer.io.typed_json import TypedJson, is_number

DEFAULT_SIZE = (320, 240)
DEFAULT_VERTEX_TOLERANCE = 1e-5
DEFAULT_REFERENCES = "refs"
#: What [defaults] may set; every one of them can be set per case too.
DEFAULT_KEYS = ("size", "references", "threshold", "max_fraction", "vertex_tolerance", "camera", "target", "mode",
                "heatmap", "wireframe", "label", "solver")
CASE_KEYS = ("name", "rig", "animation", "time", "pose", "example", "joints", "mode", "solver", "weights", "heatmap",
             "wireframe", "label", "vertices", "size", "threshold", "max_fraction", "vertex_tolerance", "camera",
             "target", "compare")


@dataclasses.dataclass
class Case:
    """One checked picture: what to render, how to compare it, where its references are."""

    name: str
    rig: str  # the rig's file (a bundled rig's name resolved to its file)
    request: dict  # Rig.frame_inputs keywords + mode (+ joints)
    size: tuple[int, int]
    threshold: int
    max_fraction: float
    vertex_tolerance: float
    vertices: bool
    camera: tuple[float, float, float] | None  # (azimuth°, elevation°, distance)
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


# ------------------------------------------------------------------------------------------------ the manifest
class Manifest(TypedJson):
    """Typed access to the TOML (``viewer.io.typed_json``), with the file, the case and the key in every error.

    A value's place is ``where`` (the case's pointer, ``/case/0``, or the fixture's ``psd_snapshot NAME``) and its
    key; messages read ``key = value: expected ...``, as the manifest is written.
    """

    def __init__(self, path: str | os.PathLike):
        super().__init__(None, path)
        self.path = Path(path)

    def pointer(self, where: str = "", *parts: object) -> str:
        return f"{where}{json_pointer(*parts)}"

    def expected(self, what: str, value: object, *parts: object, got: str | None = None) -> PsdError:
        return self.fail(f"{parts[-1]} = {value!r}: expected {what}", *parts)

    def refused(self, value: object, rule: str, *parts: object, what: str) -> PsdError:
        return self.expected(what, value, *parts)  # ``what`` says the rule too (``a number >= 0``)

    def number(self, table: Mapping, key: str, where: str, *, default, minimum=None, integer=False):
        if key not in table:
            return default
        v = table[key]
        what = ("an integer" if integer else "a number") + (f" >= {minimum:g}" if minimum is not None else "")
        if integer:
            return self.as_integer(v, where, key, minimum=minimum, integral_floats=False, what=what)
        if is_number(v) and not isinstance(v, int) and not math.isfinite(v):
            raise self.expected(what, v, where, key)
        self.as_number(v, where, key, minimum=minimum, what=what)
        return v

    def flag(self, table: Mapping, key: str, where: str, default: bool) -> bool:
        return self.as_bool(table.get(key, default), where, key)

    def text(self, table: Mapping, key: str, where: str, default=None):
        v = table.get(key, default)
        return v if v is None else self.as_string(v, where, key)


def _size(m: Manifest, value, where: str) -> tuple[int, int]:
    from viewer.commands.arguments import parse_size

    if not isinstance(value, str):
        raise m.fail(f"size = {value!r}: expected a string WIDTHxHEIGHT such as \"320x240\"", where)
    try:
        return parse_size(value, option="size", example="320x240")
    except PsdError as e:
        raise m.fail(e.message, where) from None


def _camera(m: Manifest, value, where: str) -> tuple[float, float, float] | None:
    from viewer.commands.arguments import parse_camera

    if value is not None and not isinstance(value, str):
        raise m.fail(f"camera = {value!r}: expected \"AZIMUTH,ELEVATION,DISTANCE\" (degrees, degrees, scene units "
                     "> 0)", where)
    try:
        return parse_camera(value, option="camera =")
    except PsdError as e:
        raise m.fail(e.message, where) from None


def _target(m: Manifest, value, where: str):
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
    m = Manifest(path)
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


def parse_case(m: Manifest, c, defaults: Mapping, base: Path, where: str, i: int = 0) -> Case:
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
        from viewer.paths import BUNDLED_RIGS, bundled_rig

        if rig not in BUNDLED_RIGS:
            raise m.fail(f"{label}: rig {rig!r} not found (relative to the manifest's folder)", f"{where}/rig")
        rig_resolved = str(bundled_rig(rig))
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
        if key not in SOLVER_FIELDS:
            raise m.fail(f"{label}: unknown solver key {key!r}, expected one of {', '.join(SOLVER_FIELDS)}",
                         f"{where}/solver/{key}")
    compare = m.text(merged, "compare", where)
    if compare is not None and compare not in COMPARE_MODES:
        raise m.fail(f"{label}: compare = {compare!r}: expected " + " or ".join(f'"{c}"' for c in COMPARE_MODES),
                     f"{where}/compare")
    references = merged.get("references", DEFAULT_REFERENCES)
    if not isinstance(references, str) or not references.strip():  # "" was the manifest's own folder
        raise m.fail(f"{label}: references = {references!r}: expected a folder name such as \"{DEFAULT_REFERENCES}\" "
                     "(relative to the manifest's folder)", f"{where}/references")
    for key, path in (("references", base / references), ("name", base / references / f"{name}.npy")):
        try:  # read and written: a name the file system cannot hold was an OSError on reading
            check_name(path, folder=key == "references")
        except OutputError as e:
            raise m.fail(f"{label}: {key} = {merged.get(key)!r}: {e.reason}", f"{where}/{key}") from None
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


