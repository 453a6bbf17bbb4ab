"""The one place that loads shader source.

A stage file (``mesh.vert``) may pull in shared code with ``#include "deform.glsl"`` on a line of its own; an
included file may include others. Each file is included at most once per program (an implicit include guard),
a cycle or a missing file is a :class:`~viewer.errors.GLBackendError` naming the including file and line.

``#line`` directives keep the compiler's line numbers pointing into the original files. Drivers disagree about
reporting the source-string number (Mesa prints ``0:<line>`` whatever ``#line`` said), so the file is encoded in
the line number itself: file ``k`` of a program (0 = the stage file, then includes in order of first use) is
numbered from ``k * LINE_STRIDE + 1``; :func:`build_program` decodes ``k`` and the line back and names the file.

Defines (``{"HAS_SKIN": 1}``) are inserted after ``#version`` and do not shift line numbers.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import moderngl

from viewer.errors import GLBackendError
from viewer.paths import shaders_dir

LINE_STRIDE = 100_000  # no shader file is that long; line L of file k is reported as k * LINE_STRIDE + L

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_VERSION = re.compile(r"^\s*#\s*version\b")
# Mesa / ANGLE "0:12(5): error: ..." ; NVIDIA "0(12) : error C0000: ..." ; AMD/Intel "ERROR: 0:12: ..."
_LOCATIONS = (re.compile(r"\b(\d+):(\d+)\((\d+)\)"), re.compile(r"\b(\d+)\((\d+)\)"), re.compile(r"\b(\d+):(\d+)\b"))


@dataclasses.dataclass
class ShaderSource:
    """One stage's expanded source and the files it came from (``files[k]`` is file ``k`` of the line code)."""

    name: str
    text: str
    files: list[Path]

    def locate(self, reported_line: int) -> tuple[Path, int]:
        """Map a line number the compiler reported to ``(file, line)`` in the original sources."""
        k, line = divmod(int(reported_line), LINE_STRIDE)
        if 0 <= k < len(self.files):
            return self.files[k], line
        return self.files[0], int(reported_line)


def load_source(name: str, *, defines: Mapping[str, object] | None = None, root: Path | None = None) -> ShaderSource:
    """Read ``root/name`` and resolve its includes.

    Parameters
    ----------
    name : str
        A file in the shader folder, e.g. ``"mesh.vert"``.
    defines : mapping, optional
        ``#define KEY VALUE`` lines placed right after ``#version``.
    root : Path, optional
        The folder to read from (default: the package's ``shaders/``).

    Returns
    -------
    ShaderSource
    """
    root = Path(root) if root is not None else shaders_dir()
    files: list[Path] = []
    out: list[str] = []
    stack: list[Path] = []

    def emit_file(path: Path, including: tuple[Path, int] | None) -> None:
        if path in stack:
            chain = " -> ".join(p.name for p in [*stack, path])
            raise GLBackendError(f"shader include cycle: {chain}", file=str(including[0]), pointer=f"line {including[1]}")
        if path in files:
            return  # implicit include guard
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            if including is None:
                raise GLBackendError(f"cannot read shader {path.name}: {error.strerror}", file=str(path)) from error
            raise GLBackendError(
                f'#include "{path.name}" not found in {root}', file=str(including[0]), pointer=f"line {including[1]}"
            ) from error
        k = len(files)
        files.append(path)
        stack.append(path)
        base = k * LINE_STRIDE
        lines = text.splitlines()
        start = 0
        if k == 0:
            if not lines or not _VERSION.match(lines[0]):
                raise GLBackendError("a stage shader must start with #version", file=str(path), pointer="line 1")
            out.append(lines[0])
            for key, value in (defines or {}).items():
                out.append(f"#define {key} {value}")
            start = 1
        out.append(f"#line {base + start + 1} {k}")
        for number, line in enumerate(lines[start:], start=start + 1):
            match = _INCLUDE.match(line)
            if match:
                emit_file((path.parent / match.group(1)).resolve(), (path, number))
                out.append(f"#line {base + number + 1} {k}")
            else:
                out.append(line)
        stack.pop()

    emit_file((root / name).resolve(), None)
    return ShaderSource(name=name, text="\n".join(out) + "\n", files=files)


def _translate(message: str, source: ShaderSource) -> str:
    """Rewrite compiler messages so each location names the original file and line."""
    lines = []
    for raw in message.splitlines():
        raw = raw.strip()
        if not raw or set(raw) <= {"="} or raw in {"vertex_shader", "fragment_shader", "geometry_shader",
                                                    "compute_shader", "GLSL Compiler failed"}:
            continue
        for pattern in _LOCATIONS:
            match = pattern.search(raw)
            if match:
                line_number = int(match.group(2))
                path, line = source.locate(line_number)
                rest = raw[match.end():].lstrip(" :")
                raw = f"{path.name} line {line}: {rest}"
                break
        lines.append(raw)
    return "; ".join(lines)


_STAGE_KEYS = {"vertex_shader": "vertex", "fragment_shader": "fragment", "geometry_shader": "geometry"}


def build_program(
    ctx: moderngl.Context,
    vertex: str,
    fragment: str | None = None,
    *,
    geometry: str | None = None,
    defines: Mapping[str, object] | None = None,
    varyings: Sequence[str] = (),
    root: Path | None = None,
) -> moderngl.Program:
    """Compile and link a program from shader files.

    Parameters
    ----------
    ctx : moderngl.Context
    vertex, fragment, geometry : str
        File names in the shader folder; ``fragment=None`` for a transform-feedback-only program.
    defines : mapping, optional
        Shared by every stage.
    varyings : sequence of str
        Transform feedback outputs (interleaved).

    Raises
    ------
    GLBackendError
        Compile errors name the shader file (the included one where the error is) and its line; link errors
        name the program's files.
    """
    sources = {"vertex_shader": load_source(vertex, defines=defines, root=root)}
    if fragment is not None:
        sources["fragment_shader"] = load_source(fragment, defines=defines, root=root)
    if geometry is not None:
        sources["geometry_shader"] = load_source(geometry, defines=defines, root=root)
    try:
        return ctx.program(**{key: s.text for key, s in sources.items()}, varyings=tuple(varyings))
    except moderngl.Error as error:
        message = str(error)
        if "Compiler failed" in message:
            stage_key = next((k for k in sources if f"\n{k}\n" in message), "vertex_shader")
            source = sources[stage_key]
            detail = _translate(message, source)
            first = re.match(r"(\S+) line (\d+):", detail)
            file = next((p for p in source.files if first and p.name == first.group(1)), source.files[0])
            pointer = f"line {first.group(2)}" if first else None
            raise GLBackendError(
                f"could not compile {_STAGE_KEYS[stage_key]} shader {source.name}: {detail}", file=str(file), pointer=pointer
            ) from error
        names = " + ".join(s.name for s in sources.values())
        detail = "; ".join(ln.strip() for ln in message.splitlines()[1:] if ln.strip() and set(ln.strip()) - {"="})
        raise GLBackendError(f"could not link shader program {names}: {detail}", file=str(sources["vertex_shader"].files[0])) from error


#: The GL version (as ``ctx.version_code``) that has compute shaders and image stores.
COMPUTE_VERSION = 430


def build_compute(ctx: moderngl.Context, name: str, *, defines: Mapping[str, object] | None = None,
                  root: Path | None = None) -> moderngl.ComputeShader:
    """Compile a compute shader from a file in the shader folder (GL 4.3: check ``ctx.version_code`` against
    :data:`COMPUTE_VERSION` first).

    Raises
    ------
    GLBackendError
        Compile errors name the shader file and line, as :func:`build_program`'s do.
    """
    source = load_source(name, defines=defines, root=root)
    try:
        return ctx.compute_shader(source.text)
    except moderngl.Error as error:
        detail = _translate(str(error), source)
        first = re.match(r"(\S+) line (\d+):", detail)
        file = next((p for p in source.files if first and p.name == first.group(1)), source.files[0])
        raise GLBackendError(f"could not compile compute shader {source.name}: {detail}", file=str(file),
                             pointer=f"line {first.group(2)}" if first else None) from error
