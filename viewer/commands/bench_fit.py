"""``psd bench --fit``: ``psd fit``'s skinning decomposition against Dem Bones (``py-dem-bones``) side by side, in one
run, on the same sequences with the same bones and influences: E_RMS, the largest vertex error over the bounding-box
diagonal, wall time, peak memory, and the bones each really used.

Each fit runs in a fresh Python process of its own (the sequence handed over as an ``.npz``; a fork would inherit
the parent's worker pools without their threads), so that its peak memory is its own (``VmHWM`` reset through ``/proc/self/clear_refs`` once the sequence is
in, read at the end) and one tool's allocator does not flatter the other's; the runs of the two tools alternate, and with ``repeats`` > 1 each keeps its fastest wall time.
Machines shared with other work are noisy: compare the ratios of one run, not absolute seconds across runs.

    rows = fit_benchmark(["../shared/sequences/cat-poses", "../shared/sequences/lion-poses"], bones=(10, 20))
    print(format_table(rows)); plot_fit(rows, "fit_bench.png")
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

TOOLS = ("psd fit", "dem bones")
#: Dem Bones' defaults as py-dem-bones 0.13.1 runs them (30 iterations); ours likewise at most 30.
ITERATIONS = 30


def load(source) -> tuple[str, object]:
    """A benchmark sequence: a ``MeshSequence``, a (name, MeshSequence) pair, a folder laid out as
    ``rest.obj`` + ``frames/`` (the shared sequences), or anything ``psd fit`` reads."""
    from viewer.io.sequences import MeshSequence, read_sequence

    if isinstance(source, MeshSequence):
        return Path(source.source).name or "sequence", source
    if isinstance(source, tuple):
        return source
    path = Path(source)
    if path.is_dir() and (path / "rest.obj").is_file() and (path / "frames").is_dir():
        return path.name, read_sequence(path / "frames", rest=path / "rest.obj")
    return path.stem or str(path), read_sequence(path)


def _peak_reset() -> bool:
    """Reset this process's peak RSS (Linux ≥ 4.0); False where it cannot (then the peak includes the parent's)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _rss(field: str) -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _run(tool: str, sequence, bones: int, influences: int, iterations: int) -> dict:
    """One fit, timed, in this (child) process: E_RMS, max error, wall seconds, peak bytes above the start."""
    from viewer.core import ssdr

    rest, frames, tris = sequence.rest, sequence.frames, sequence.triangles
    _peak_reset()
    base = _rss("VmRSS")
    start = time.perf_counter()
    if tool == "psd fit":
        fit = ssdr.fit_skinning(rest, frames, bones, influences=influences, iterations=iterations, triangles=tris)
        wall = time.perf_counter() - start
        approx = fit.reconstruct(rest)
        used = len(np.unique(fit.joints[fit.weights > 0]))
    else:
        import py_dem_bones

        result = py_dem_bones.solve_skinning(rest, frames, bones, faces=tris, max_influences=influences,
                                             iterations=iterations)
        wall = time.perf_counter() - start
        w, m = result.weights, result.transforms  # (B, V), (F, B, 4, 4)
        homogeneous = np.concatenate([rest, np.ones((len(rest), 1))], axis=1)
        approx = np.einsum("bv,fbij,vj->fvi", w, m[:, :, :3, :], homogeneous)
        used = int((w.max(axis=1) > 0).sum())
    peak = _rss("VmHWM") - base
    error = ssdr.fit_error(rest, frames, approx)
    return {"e_rms": error.e_rms, "max_error": error.max_error, "wall_s": wall, "peak_bytes": max(peak, 0),
            "bones_used": used}


def child_main(argv: list[str]) -> None:
    """The child process: ``TOOL SEQUENCE.npz BONES INFLUENCES ITERATIONS``; prints one JSON line."""
    tool, path, bones, influences, iterations = argv
    from viewer.io.sequences import MeshSequence

    with np.load(path) as data:
        triangles = data["triangles"] if data["triangles"].size else None
        seq = MeshSequence(data["frames"], data["rest"], triangles, (), path, "rest")
    try:
        result = _run(tool, seq, int(bones), int(influences), int(iterations))
    except Exception as e:  # the parent reports it in the row
        result = {"error": f"{type(e).__name__}: {e}"}
    print(json.dumps(result))


def _in_child(tool: str, sequence, bones: int, influences: int, iterations: int, folder: Path) -> dict:
    path = folder / "sequence.npz"
    if not path.exists():
        tris = sequence.triangles if sequence.triangles is not None else np.zeros((0, 3), np.int64)
        np.savez(path, frames=sequence.frames, rest=sequence.rest, triangles=tris)
    code = "import sys; from viewer.commands.bench_fit import child_main; child_main(sys.argv[1:])"
    done = subprocess.run([sys.executable, "-c", code, tool, str(path), str(bones), str(influences),
                           str(iterations)], capture_output=True, text=True, cwd=os.getcwd())
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        return {"error": f"the child process failed (exit {done.returncode}): {done.stderr.strip()[-300:]}"}
    return json.loads(lines[-1])


def dem_bones_available() -> bool:
    try:
        import py_dem_bones  # noqa: F401
    except ImportError:
        return False
    return True


def fit_benchmark(sequences: Iterable, bones: Sequence[int] = (10, 20), *, influences: int = 4,
                  iterations: int = ITERATIONS, repeats: int = 1, progress=None) -> list[dict]:
    """Both tools on every sequence and bone count; one row per (sequence, bones, tool).

    Row keys: ``sequence``, ``vertices``, ``frames``, ``bones``, ``influences``, ``tool``, ``e_rms``, ``max_error``
    (over the bbox diagonal), ``wall_s`` (the fastest of ``repeats``), ``peak_bytes`` (above the child's start),
    ``bones_used``; ``error`` instead of the numbers when a tool failed or is not installed.
    ``progress(text)`` is told what runs.
    """
    rows = []
    have_peer = dem_bones_available()
    for source in sequences:
        name, seq = load(source)
        with tempfile.TemporaryDirectory(prefix="psd-bench-fit-") as tmp:
            rows += _sequence_rows(name, seq, bones, influences, iterations, repeats, have_peer, Path(tmp), progress)
    return rows


def _sequence_rows(name, seq, bones, influences, iterations, repeats, have_peer, folder, progress) -> list[dict]:
    rows = []
    for b in bones:
        best: dict[str, dict] = {}
        for _ in range(max(1, repeats)):
            for tool in TOOLS:
                if tool == "dem bones" and not have_peer:
                    best[tool] = {"error": "py-dem-bones is not installed (pip install py-dem-bones)"}
                    continue
                if progress is not None:
                    progress(f"{name}: {tool}, {b} bones")
                r = _in_child(tool, seq, b, influences, iterations, folder)
                if tool not in best or ("wall_s" in r and r["wall_s"] < best[tool].get("wall_s", np.inf)):
                    best[tool] = r
        for tool in TOOLS:
            rows.append({"sequence": name, "vertices": seq.vertex_count, "frames": seq.frame_count, "bones": b,
                         "influences": influences, "tool": tool, **best[tool]})
    return rows


def format_table(rows: list[dict], machine: str | None = None) -> str:
    """The side-by-side table, with ours over Dem Bones' ratios of E_RMS and wall time."""
    header = ("sequence", "V", "F", "bones", "tool", "E_RMS", "max err/diag", "wall s", "peak MiB", "bones used",
              "E_RMS ratio", "wall ratio")
    lines = [header]
    peer = {(r["sequence"], r["bones"]): r for r in rows if r["tool"] == "dem bones" and "error" not in r}
    for r in rows:
        if "error" in r:
            lines.append((r["sequence"], str(r["vertices"]), str(r["frames"]), str(r["bones"]), r["tool"],
                          r["error"], "", "", "", "", "", ""))
            continue
        ratio_e = ratio_t = ""
        other = peer.get((r["sequence"], r["bones"]))
        if r["tool"] == "psd fit" and other is not None:
            ratio_e = f"{r['e_rms'] / other['e_rms']:.2f}" if other["e_rms"] > 0 else ""
            ratio_t = f"{r['wall_s'] / other['wall_s']:.2f}" if other["wall_s"] > 0 else ""
        lines.append((r["sequence"], str(r["vertices"]), str(r["frames"]), str(r["bones"]), r["tool"],
                      f"{r['e_rms']:.2f}", f"{r['max_error']:.2e}", f"{r['wall_s']:.2f}",
                      f"{r['peak_bytes'] / 2**20:.0f}", str(r["bones_used"]), ratio_e, ratio_t))
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    text = ["  ".join(c.ljust(w) if i in (0, 4) else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths)))
            .rstrip() for line in lines]
    text.insert(1, "  ".join("-" * w for w in widths))
    if machine:
        text.append(f"machine: {machine}")
    return "\n".join(text)


def plot_fit(rows: list[dict], path: str | os.PathLike, *, size: tuple[int, int] = (820, 500)) -> None:
    """E_RMS against bones, one line per (sequence, tool): ours solid, Dem Bones dashed. Written as PNG, atomically
    (Pillow, as ``psd bench``'s other plot)."""
    from PIL import Image, ImageDraw

    from viewer.commands.compose import font as label_font
    from viewer.io.images import save_png

    good = [r for r in rows if "error" not in r]
    if not good:
        return
    names = sorted({r["sequence"] for r in good})
    palette = [(70, 150, 255), (90, 200, 120), (230, 80, 80), (240, 180, 60), (190, 120, 230)]
    w, h = size
    left, right, top, bottom = 70, 230, 30, 60
    xs = sorted({r["bones"] for r in good})
    x0, x1 = min(xs), max(xs) if max(xs) > min(xs) else min(xs) + 1
    y1 = max(r["e_rms"] for r in good) * 1.1
    image = Image.new("RGB", (w, h), (24, 25, 28))
    draw = ImageDraw.Draw(image)
    font = label_font(12)

    def at(x, y):
        return (left + (x - x0) / (x1 - x0) * (w - left - right), h - bottom - y / y1 * (h - top - bottom))

    step = 10 ** np.floor(np.log10(max(y1, 1e-9) / 2))
    for y in np.arange(0, y1, step):
        _, py = at(x0, y)
        draw.line([(left, py), (w - right, py)], fill=(50, 52, 58))
        draw.text((left - 6, py), f"{y:g}", fill=(200, 200, 200), font=font, anchor="rm")
    for x in xs:
        px, _ = at(x, 0)
        draw.line([(px, top), (px, h - bottom)], fill=(50, 52, 58))
        draw.text((px, h - bottom + 6), str(x), fill=(200, 200, 200), font=font, anchor="ma")
    legend = 0
    for i, name in enumerate(names):
        colour = palette[i % len(palette)]
        for tool in TOOLS:
            pts = sorted((r["bones"], r["e_rms"]) for r in good if r["sequence"] == name and r["tool"] == tool)
            for (ax, ay), (bx, by) in zip(pts, pts[1:]):
                _line(draw, at(ax, ay), at(bx, by), colour, dashed=tool != "psd fit")
            for x, y in pts:
                cx, cy = at(x, y)
                draw.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=colour)
            draw.text((w - right + 16, top + 20 * legend), f"{name}: {tool}" + ("" if tool == "psd fit" else " (- -)"),
                      fill=colour, font=font)
            legend += 1
    draw.text((left + (w - left - right) / 2, h - 24), "bones", fill=(220, 220, 220), font=font, anchor="ma")
    draw.text((left, 8), "E_RMS (1000 x RMS error, rest bbox half-diagonal = 1)", fill=(220, 220, 220), font=font)
    save_png(path, np.asarray(image))


def _line(draw, a, b, colour, *, dashed: bool) -> None:
    if not dashed:
        draw.line([a, b], fill=colour, width=2)
        return
    (ax, ay), (bx, by) = a, b
    length = max(1.0, float(np.hypot(bx - ax, by - ay)))
    for s in np.arange(0.0, length, 12.0):
        e = min(length, s + 7.0)
        draw.line([(ax + (bx - ax) * s / length, ay + (by - ay) * s / length),
                   (ax + (bx - ax) * e / length, ay + (by - ay) * e / length)], fill=colour, width=2)
