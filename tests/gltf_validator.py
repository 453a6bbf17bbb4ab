"""The Khronos glTF-Validator from the tests: ``validate(path)`` runs ``tools/gltf_validator/validate.mjs`` (npm
``gltf-validator``, pinned in its package-lock.json; ``scripts/setup.sh`` installs it) and returns its summary.

A machine without ``node`` skips the calling test (with the reason); one with node but without the installed module
fails it, saying to run ``scripts/setup.sh``, so that a missing install never passes for a valid file.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parent.parent / "tools" / "gltf_validator"
SCRIPT = TOOL / "validate.mjs"
MODULE = TOOL / "node_modules" / "gltf-validator" / "package.json"


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node (Node.js) is not installed on this machine, so the Khronos glTF-Validator "
                    "(tools/gltf_validator) cannot run")
    if not MODULE.exists():
        pytest.fail(f"the glTF validator is not installed ({MODULE.parent} is missing): run scripts/setup.sh "
                    f"(or: npm ci --prefix {TOOL.relative_to(TOOL.parent.parent)})", pytrace=False)
    return node


def validate_many(paths: list[str | os.PathLike]) -> list[dict]:
    """The validator's summary of each file, in order: ``numErrors``, ``numWarnings``, ``numInfos``, ``numHints``
    and the ``errors`` / ``warnings`` / ``infos`` / ``hints`` lists (``{"code", "pointer", "message"}``)."""
    node = _node()
    result = subprocess.run([node, str(SCRIPT), *[str(p) for p in paths]], capture_output=True, text=True,
                            timeout=300)
    lines = [ln for ln in result.stdout.splitlines() if ln.strip()]
    if result.returncode not in (0, 1) or len(lines) != len(paths):
        pytest.fail(f"the glTF validator failed (exit {result.returncode}): {result.stderr.strip()[-2000:]}",
                    pytrace=False)
    reports = [json.loads(ln) for ln in lines]
    for report in reports:
        if "failure" in report:
            pytest.fail(f"the glTF validator could not read {report['file']}: {report['failure']}", pytrace=False)
    return reports


def validate(path: str | os.PathLike) -> dict:
    """The validator's summary of one file (see :func:`validate_many`)."""
    return validate_many([path])[0]


def issue_set(report: dict, kind: str = "errors") -> set[tuple[str, str, str]]:
    """``{(code, pointer, message)}`` of one severity of a report."""
    return {(m["code"], str(m["pointer"]), m["message"]) for m in report[kind]}
