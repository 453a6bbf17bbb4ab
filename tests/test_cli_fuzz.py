"""The command line under a seeded fuzz and fault campaign (``tests/cli_fuzz.py``): no case may end in a traceback,
the loader's catch-all, a non-finite or silently absurd output, a stray warning, a hang, a memory blow-up, an edit
that writes a file ``psd info`` refuses, a refusal that leaves a file behind or changes its input, or a rotation lost
in normalisation.

CI runs :data:`CASES` cases (a few hundred, in two processes over halves of the range, ~25 s on 2 cores);
``PSD_FUZZ_CASES=20000`` runs the long campaign and ``PSD_FUZZ_SEED`` picks new seeds. The harness runs in its own
processes so that every case can be a fork of a process with no GL context (the test session holds one).
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CASES = int(os.environ.get("PSD_FUZZ_CASES", 300))
SEED = int(os.environ.get("PSD_FUZZ_SEED", 20261215))
PARTS = 2  # processes, each over its share of the range (the machine has 2 cores)


@pytest.mark.slow
def test_the_cli_survives_a_seeded_fuzz_campaign(tmp_path):
    from cli_fuzz import KINDS

    share = -(-CASES // PARTS)
    runs = []
    for k in range(PARTS):
        start, count = k * share, min(share, CASES - k * share)
        report = tmp_path / f"fuzz{k}.json"
        runs.append((report, subprocess.Popen(
            [sys.executable, str(HERE / "cli_fuzz.py"), "--cases", str(count), "--seed", str(SEED), "--start",
             str(start), "--report", str(report)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=HERE.parent)))
    counts: collections.Counter = collections.Counter()
    kinds: set[str] = set()
    failures = []
    for report, child in runs:
        out, err = child.communicate(timeout=max(600, 2 * CASES))
        assert report.is_file(), out[-3000:] + err[-3000:]
        result = json.loads(report.read_text())
        counts.update(result["counts"])
        kinds.update(result["kinds"])
        failures += result["failures"]
    assert sum(counts.values()) == CASES
    assert counts.get("refused", 0) > 0 and counts.get("ok", 0) > 0  # the mutations reach both sides
    assert kinds == set(KINDS) or CASES < 100  # every kind of mutation was drawn
    listed = "\n".join(f"{f['class']} #{f['index']} {f['source']} {f['mutation']} {f['command']} "
                       f"{' '.join(map(str, f['options']))}: {f['detail'].strip()[-300:]}" for f in failures[:20])
    assert not failures, f"seed {SEED}: {dict(counts)}\n{listed}"
