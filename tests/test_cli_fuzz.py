"""The command line under a seeded fuzz and fault campaign (``tests/cli_fuzz.py``): no case may end in a traceback,
the loader's catch-all, a non-finite or silently absurd output, a stray warning, a hang or a memory blow-up.

CI runs :data:`CASES` cases (a few hundred, ~15 s); ``PSD_FUZZ_CASES=20000`` runs the long campaign and
``PSD_FUZZ_SEED`` picks new seeds. The harness runs in its own process so that every case can be a fork of a
process with no GL context (the test session holds one).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CASES = int(os.environ.get("PSD_FUZZ_CASES", 300))
SEED = int(os.environ.get("PSD_FUZZ_SEED", 20261215))


@pytest.mark.slow
def test_the_cli_survives_a_seeded_fuzz_campaign(tmp_path):
    report = tmp_path / "fuzz.json"
    done = subprocess.run([sys.executable, str(HERE / "cli_fuzz.py"), "--cases", str(CASES), "--seed", str(SEED),
                           "--report", str(report)], capture_output=True, text=True, timeout=max(600, CASES),
                          cwd=HERE.parent)
    assert report.is_file(), done.stdout[-3000:] + done.stderr[-3000:]
    result = json.loads(report.read_text())
    counts = result["counts"]
    assert sum(counts.values()) == CASES
    assert counts.get("refused", 0) > 0 and counts.get("ok", 0) > 0  # the mutations reach both sides
    failures = "\n".join(f"{f['class']} #{f['index']} {f['source']} {f['mutation']} {f['command']} "
                         f"{' '.join(map(str, f['options']))}: {f['detail'].strip()[-300:]}"
                         for f in result["failures"][:20])
    assert not result["failures"], f"seed {SEED}: {counts}\n{failures}"
    assert done.returncode == 0
