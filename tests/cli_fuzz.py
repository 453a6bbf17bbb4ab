"""A seeded fuzz and fault harness that drives the ``psd`` command's own ``main`` in-process, one case per forked
child with a time and memory limit, and classifies every outcome.

    python tests/cli_fuzz.py --cases 10000 --seed 7 --start 0 &     # the long run on two cores
    python tests/cli_fuzz.py --cases 10000 --seed 7 --start 10000   # (docs/reliability.md)
    PSD_FUZZ_CASES=20000 pytest tests/test_cli_fuzz.py              # the same through the test

Each case takes a source (the bundled rigs, the sample models), applies one mutation, and runs ``psd info``,
``psd pose`` (CPU) or ``psd render`` (64x64) on it, sometimes with mutated options. Mutations:

- **structure**: an integer of the JSON (count, offset, index, ...) replaced by an edge value, a key deleted, a
  value of the wrong type;
- **psd**: a field of ``extras.psd`` (axis ranges, example poses, solver settings, targets) replaced by an edge
  value: tiny and huge numbers, negatives, strings, duplicates;
- **bytes**: the container truncated or bytes flipped;
- **values**: float32s of the binary chunk overwritten with extreme values (±3e38, 1e30, denormals, ±1e9);
- **options**: extreme ``--pose`` values, ``--sigma``, ``--kernel``, ``--mode``, ``--smoothing``.

Outcomes (:data:`CLASSES`): ``ok`` (exit 0, every output value finite), ``refused`` (exit 2 and one
``psd: error:`` line); the failures are ``traceback`` (an exception left ``main``), ``internal`` (the loader's
catch-all for our bugs), ``nonfinite`` (exit 0 with NaN or infinity written), ``absurd`` (exit 0, no warning, and
the vertices spread over more than :data:`ABSURD_SPREAD` times both the unmutated result and the mutated file's own
rest mesh), ``stray`` (stderr lines that
are not ours: a raw numpy warning), ``multiline`` (an error of more than one line), ``timeout``, ``memory``.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import os
import pickle
import resource
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

FAILURES = ("traceback", "internal", "nonfinite", "absurd", "stray", "multiline", "timeout", "memory")
CLASSES = ("ok", "refused") + FAILURES
CASE_SECONDS = 60
CASE_MEMORY_BYTES = 6 * 1024**3
#: exit 0 with vertices spread this much wider than the unmutated file's, and no warning, is "silent absurd".
ABSURD_SPREAD = 1000.0

EDGE_NUMBERS = [0, -1, 1, 1e-300, 1e-30, 1e-7, 1e7, 1e30, 1e38, 1e308, -1e308, 3.5, 2**31, 2**53, -0.0]
EDGE_VALUES = EDGE_NUMBERS + ["x", None, [], {}, True]
EXTREME_FLOATS = [3e38, -3e38, 1e30, -1e30, 1e9, -1e9, 1e-40, 6e4, -6e4]
INT_KEYS = ("count", "byteOffset", "byteLength", "byteStride", "bufferView", "buffer", "componentType", "indices",
            "POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0", "mesh", "skin", "input", "output", "sampler", "node",
            "inverseBindMatrices", "mode", "scene", "skeleton", "target", "mesh_node", "joint")


# ------------------------------------------------------------------------------------------------ sources
def sources() -> list[Path]:
    """The files cases start from: the bundled rigs and one file of each sample model (GLB preferred)."""
    from viewer.paths import assets_dir, bundled_rig

    out = [bundled_rig("arm"), bundled_rig("face")]
    for model in sorted((assets_dir() / "samples").iterdir()):
        for variant in ("glTF-Binary", "glTF-Embedded", "glTF", "."):
            found = sorted((model / variant).glob("*.gl[bt]*")) if (model / variant).is_dir() else []
            if found:
                out.append(found[0])
                break
    return out


def split_glb(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n]), data[20 + n:]


def join_glb(doc: dict, rest: bytes) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# ------------------------------------------------------------------------------------------------ mutations
def _slots(obj, want=lambda k, v: True):
    """Every (container, key) under ``obj`` whose value satisfies ``want(key, value)``."""
    out, stack = [], [obj]
    while stack:
        o = stack.pop()
        for k, v in (o.items() if isinstance(o, dict) else enumerate(o)):
            if isinstance(v, (dict, list)):
                stack.append(v)
            if want(k, v):
                out.append((o, k))
    return out


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def mutate_structure(doc: dict, rng) -> str:
    kind = int(rng.integers(3))
    if kind == 0:
        slots = _slots(doc, lambda k, v: isinstance(v, int) and not isinstance(v, bool) and
                       (k in INT_KEYS or isinstance(k, int)))
        if slots:
            o, k = _pick(rng, slots)
            old, o[k] = o[k], _pick(rng, [-1, 0, 1, o[k] + 1, o[k] * 2, 2**31, 2**62, 5121, 5126, 3.5, "x", None])
            return f"structure {k}: {old!r} -> {o[k]!r}"
    if kind == 1:
        slots = _slots(doc, lambda k, v: isinstance(k, str))
        if slots:
            o, k = _pick(rng, slots)
            del o[k]
            return f"structure delete {k!r}"
    slots = _slots(doc, lambda k, v: True)
    o, k = _pick(rng, slots)
    old, o[k] = o[k], _pick(rng, EDGE_VALUES)
    return f"structure {k}: {str(old)[:40]} -> {o[k]!r}"


def mutate_psd(doc: dict, rng) -> str:
    psd = doc.get("extras", {}).get("psd")
    if not isinstance(psd, dict):
        return mutate_structure(doc, rng)
    slots = _slots(psd, lambda k, v: isinstance(v, (int, float, str, bool)) or v is None)
    kind = int(rng.integers(4))
    if kind == 0 and isinstance(psd.get("examples"), list) and psd["examples"]:
        examples = psd["examples"]
        e = json.loads(json.dumps(_pick(rng, examples)))
        e["name"] = f"{e.get('name', 'x')}_near"
        pose = e.get("pose") if isinstance(e.get("pose"), dict) else {}
        for axis in pose:
            if isinstance(pose[axis], (int, float)):
                pose[axis] = pose[axis] + _pick(rng, [0.0, 1e-9, 1e-6, 1e-4, 1e-2])
        examples.append(e)
        return f"psd duplicate example {e['name']!r}"
    if kind == 1 and isinstance(psd.get("solver"), dict):
        key = _pick(rng, ["sigma", "smoothing", "polynomial", "kernel", "method", "weighted", "power"])
        psd["solver"][key] = _pick(rng, EDGE_VALUES + ["auto", "gaussian", "cubic", "shepard", 2, -1])
        return f"psd solver {key} -> {psd['solver'][key]!r}"
    if not slots:
        return mutate_structure(doc, rng)
    o, k = _pick(rng, slots)
    old, o[k] = o[k], _pick(rng, EDGE_VALUES)
    return f"psd {k}: {old!r} -> {o[k]!r}"


def mutate_bytes(data: bytes, rng) -> tuple[str, bytes]:
    if rng.random() < 0.4:
        cut = int(rng.integers(0, len(data)))
        return f"bytes truncate at {cut}", data[:cut]
    b = bytearray(data)
    where = rng.integers(0, min(len(b), 4096) if rng.random() < 0.7 else len(b), size=int(rng.integers(1, 9)))
    for w in where:
        b[w] ^= 1 << int(rng.integers(8))
    return f"bytes flip {sorted(int(w) for w in where)}", bytes(b)


def mutate_values(data: bytes, rng) -> tuple[str, bytes]:
    """Overwrite aligned float32s of the BIN chunk (GLB only) with extreme values."""
    doc, rest = split_glb(data)
    if len(rest) < 16:
        return mutate_bytes(data, rng)
    b = bytearray(rest)
    n = int(rng.integers(1, 64))
    value = float(_pick(rng, EXTREME_FLOATS))
    start = 8 + 4 * int(rng.integers(0, (len(b) - 8) // 4))
    for k in range(n):
        at = start + 4 * k * int(rng.integers(1, 4))
        if at + 4 <= len(b):
            struct.pack_into("<f", b, at, value)
    return f"values {n} floats from byte {start} -> {value:g}", join_glb(doc, bytes(b))


def options(rng, doc) -> list[str]:
    """Extra command-line options, sometimes extreme."""
    out: list[str] = []
    psd = doc.get("extras", {}).get("psd") if isinstance(doc, dict) else None
    axes = [a.get("name") for a in psd.get("axes", []) if isinstance(a, dict)] if isinstance(psd, dict) and \
        isinstance(psd.get("axes"), list) else []
    if axes and rng.random() < 0.6:
        axis = _pick(rng, axes)
        out += ["--pose", f"{axis}={_pick(rng, [0, 30, -1, 2, 500, -1e5, 1e10, 1e40, 1e300, 0.5])}"]
    if rng.random() < 0.2:
        out += ["--sigma", str(_pick(rng, [1e-300, 1e-7, 1e-3, 0.5, 10, 1e7, 1e300, "auto", -1, 0]))]
    if rng.random() < 0.15:
        out += ["--kernel", _pick(rng, ["gaussian", "linear", "cubic", "thin_plate", "multiquadric",
                                        "inverse_multiquadric"])]
    if rng.random() < 0.15:
        out += ["--mode", _pick(rng, ["ssd", "psd", "wpsd", "shepard", "blend"])]
    if rng.random() < 0.1:
        out += ["--smoothing", str(_pick(rng, [0, 1e-12, 1e-3, 1, 1e30]))]
    return out


def make_case(seed: int, index: int, srcs: list[Path]) -> dict:
    """The case ``index`` of a run: source, mutation, command line (deterministic in ``seed``)."""
    rng = np.random.default_rng([seed, index])
    src = srcs[int(rng.integers(len(srcs)))]
    data = src.read_bytes()
    is_glb = data[:4] == b"glTF"
    kind = _pick(rng, ["structure", "psd", "bytes", "values", "options"])
    doc = {}
    if kind == "bytes" or (kind == "values" and not is_glb):
        what, blob = mutate_bytes(data, rng)
    elif kind == "values":
        what, blob = mutate_values(data, rng)
        doc = split_glb(data)[0]
    else:
        doc, rest = split_glb(data) if is_glb else (json.loads(data), b"")
        if kind == "structure":
            what = mutate_structure(doc, rng)
        elif kind == "psd":
            what = mutate_psd(doc, rng)
        else:
            what = "options only"
        blob = join_glb(doc, rest) if is_glb else json.dumps(doc).encode()
    command = _pick(rng, ["info", "pose", "pose", "render"]) if kind != "options" else _pick(rng, ["pose", "render"])
    extra = options(rng, doc) if command != "info" and (kind == "options" or rng.random() < 0.3) else []
    return {"index": index, "source": str(src), "glb": is_glb, "mutation": f"{kind}: {what}", "blob": blob,
            "command": command, "options": extra}


# ------------------------------------------------------------------------------------------------ running
def _argv(case: dict, path: Path, out: Path) -> list[str]:
    if case["command"] == "info":
        return ["info", str(path)]
    if case["command"] == "pose":
        return ["pose", str(path), "--vertices", str(out / "v.npy"), *case["options"]]
    return ["render", str(path), "--out", str(out / "r.png"), "--size", "64x64", *case["options"]]


def run_in_child(case: dict, folder: Path) -> dict:
    """Write the case's file, run ``main`` on it in a forked child with the limits, return its raw outcome."""
    suffix = ".glb" if case["glb"] else ".gltf"
    src = Path(case["source"])
    work = folder / f"case{case['index']}"
    work.mkdir()
    for sibling in src.parent.iterdir():  # external buffers and images travel with a .gltf
        if sibling.is_file() and sibling.suffix in (".bin", ".png", ".jpg", ".jpeg"):
            shutil.copy(sibling, work / sibling.name)
    path = work / ("fuzz" + suffix)
    path.write_bytes(case["blob"])
    argv = _argv(case, path, work)
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: limits, then main, then the outcome through the pipe
        os.close(read_fd)
        code = 1
        payload: dict = {}
        try:
            resource.setrlimit(resource.RLIMIT_AS, (CASE_MEMORY_BYTES, CASE_MEMORY_BYTES))
            from viewer.commands.main import main

            err, out = io.StringIO(), io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                try:
                    code = main(argv)
                except SystemExit as e:
                    code = e.code if isinstance(e.code, int) else 2
                except MemoryError:
                    payload["memory"] = True
                except BaseException:  # noqa: BLE001 - what the harness looks for
                    payload["traceback"] = traceback.format_exc()[-2000:]
            payload.update(code=code, stderr=err.getvalue()[-4000:], stdout=out.getvalue()[-2000:])
            if code == 0 and case["command"] == "pose":
                payload["rest_spread"] = _rest_spread(path)
        except BaseException:  # noqa: BLE001
            payload = {"code": 1, "traceback": traceback.format_exc()[-2000:], "stderr": ""}
        with os.fdopen(write_fd, "wb") as fh:
            fh.write(pickle.dumps(payload))
        os._exit(0)
    os.close(write_fd)
    deadline = time.monotonic() + CASE_SECONDS
    chunks = []
    os.set_blocking(read_fd, False)
    status = None
    while True:
        try:
            chunk = os.read(read_fd, 1 << 16)
            if chunk:
                chunks.append(chunk)
            elif status is not None:
                break
        except BlockingIOError:
            pass
        if status is None:
            done, status_code = os.waitpid(pid, os.WNOHANG)
            if done:
                status = status_code
                continue
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(read_fd)
            return {"timeout": True}
        time.sleep(0.002)
    os.close(read_fd)
    if not chunks:
        return {"memory": True, "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None}
    result = pickle.loads(b"".join(chunks))
    result["outputs"] = {p.name: p for p in work.iterdir() if p.name in ("v.npy", "r.png")}
    return result


def _rest_spread(path: Path) -> float | None:
    """The bounding-box diagonal of the mutated file's own rest mesh (what it asks for, before any deformation)."""
    try:
        import warnings

        from viewer.io.rigs import load_rig

        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            p = load_rig(str(path)).geometry.positions
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    except Exception:  # noqa: BLE001
        return None


def classify(case: dict, result: dict, reference_spread: dict) -> str:
    if result.get("timeout"):
        return "timeout"
    if result.get("memory"):
        return "memory"
    if result.get("traceback"):
        return "traceback"
    lines = [ln for ln in result.get("stderr", "").splitlines() if ln.strip()]
    if any("internal error" in ln for ln in lines):
        return "internal"
    if any(not ln.startswith(("psd: warning:", "psd: error:", "psd view:")) for ln in lines):
        return "stray"
    code = result.get("code")
    if code == 2:
        errors = [ln for ln in lines if ln.startswith("psd: error:")]
        return "refused" if len(errors) == 1 and lines[-1] == errors[0] else "multiline"
    if code != 0:
        return "traceback"
    vertices = result.get("outputs", {}).get("v.npy")
    if vertices is not None:
        v = np.load(vertices)
        if not np.isfinite(v).all():
            return "nonfinite"
        spread = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
        # absurd: far wider than the unmutated file's result *and* than the mutated file's own rest mesh (a file
        # whose vertices are 1e5 apart deforms to a result that size, faithfully)
        ref = max(reference_spread.get(case["source"]) or 0.0, result.get("rest_spread") or 0.0)
        warned = any(ln.startswith("psd: warning:") for ln in lines)
        if ref and spread > ABSURD_SPREAD * ref and not warned:
            return "absurd"
    return "ok"


def reference_spreads(srcs: list[Path]) -> dict:
    """The bounding-box diagonal of each unmutated source's default ``psd pose`` result."""
    from viewer.io.rigs import load_rig

    out = {}
    for src in srcs:
        try:
            v = load_rig(str(src)).deform()
            out[str(src)] = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
        except Exception:  # noqa: BLE001 - a sample without a deformable node: no reference
            pass
    return out


def run(cases: int, seed: int, *, start: int = 0, echo=None) -> tuple[collections.Counter, list[dict]]:
    """Run cases ``start .. start + cases - 1`` of ``seed``; returns the counts by class and the failing cases
    (mutation, class, detail). Two runs with disjoint ranges use two cores."""
    # Every module a command imports lazily, imported once here and inherited by every forked child: the cases
    # then run the code as it was when the campaign started (and start faster).
    import viewer.commands.main
    import viewer.commands.pictures
    import viewer.commands.render
    import viewer.gpu.readback
    import viewer.gpu.session
    import viewer.io.rigs

    viewer.commands.main.build_parser()  # imports every command module

    assert viewer.commands.render and viewer.commands.pictures and viewer.gpu.readback and viewer.gpu.session \
        and viewer.io.rigs

    srcs = sources()
    spreads = reference_spreads(srcs)
    counts: collections.Counter = collections.Counter()
    failures: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="psd-fuzz-") as tmp:
        folder = Path(tmp)
        for index in range(start, start + cases):
            case = make_case(seed, index, srcs)
            result = run_in_child(case, folder)
            outcome = classify(case, result, spreads)
            counts[outcome] += 1
            if outcome in FAILURES:
                failures.append({"index": index, "class": outcome, "source": Path(case["source"]).name,
                                 "mutation": case["mutation"], "command": case["command"], "options": case["options"],
                                 "detail": (result.get("traceback") or result.get("stderr") or "")[-600:]})
            shutil.rmtree(folder / f"case{index}", ignore_errors=True)
            if echo and (index + 1) % 500 == 0:
                echo(f"{index + 1} cases: {dict(counts)}")
    return counts, failures


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=int(os.environ.get("PSD_FUZZ_CASES", 300)))
    p.add_argument("--seed", type=int, default=int(os.environ.get("PSD_FUZZ_SEED", 20261215)))
    p.add_argument("--start", type=int, default=0, help="first case index (split a long run over processes)")
    p.add_argument("--report", metavar="OUT.json")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    counts, failures = run(a.cases, a.seed, start=a.start, echo=lambda s: print(s, flush=True))
    print(f"{a.cases} cases, seed {a.seed}, {time.perf_counter() - t0:.0f} s")
    for name in CLASSES:
        print(f"  {name:10s} {counts.get(name, 0)}")
    for f in failures[:50]:
        print(f"FAIL {f['class']} #{f['index']} {f['source']} {f['mutation']} {f['command']} {f['options']}\n"
              f"     {f['detail'].strip().splitlines()[-1] if f['detail'].strip() else ''}")
    if a.report:
        Path(a.report).write_text(json.dumps({"counts": dict(counts), "failures": failures}, indent=1))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
