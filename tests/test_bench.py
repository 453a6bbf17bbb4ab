"""``psd bench --quick``: the harness runs end to end and what it compares is the same thing.

Timings are never asserted (docs/performance.md: speed goals live in the benchmark, not in timed tests); the
test checks that every section produced its rows, that ``psd pose`` and the scipy peer computed the same
deformation (the end-to-end comparison is only meaningful if they agree), and that the JSON and the plot are
written.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from viewer.commands.main import main


@pytest.mark.slow
def test_quick_bench_runs_every_section_and_the_peers_agree(tmp_path, capsys):
    out_json, out_png = tmp_path / "bench.json", tmp_path / "bench.png"
    assert main(["bench", "--quick", "--no-viewer", "--json", str(out_json), "--plot", str(out_png)]) == 0
    printed = capsys.readouterr().out
    results = json.loads(out_json.read_text())

    assert results["quick"] is True
    assert results["machine"]["cores"] >= 1 and results["bandwidth_bytes_per_s"] > 0
    for section in ("solve", "frame"):
        assert results[section], section
        for row in results[section]:
            assert row["vertices"] > 0 and row["examples"] > 0
            assert all(v is None or v > 0 for k, v in row.items() if k.endswith("_s")), row
    assert results["deform"]["deform_s"] > 0 and results["deform"]["blend_s"] > 0  # measured, never compared

    e2e = results["end_to_end"]
    assert e2e["file_bytes"] > 0 and e2e["ours_peak_rss_bytes"] > 0 and e2e["scipy_peak_rss_bytes"] > 0
    assert e2e["error_of_bbox"] < 1e-5, "psd pose and scipy's float64 RBFInterpolator disagree"

    assert "load-time solve" in printed and "per frame" in printed and "end to end" in printed
    assert "targets: not judged" in printed
    image = np.asarray(Image.open(out_png))
    assert image.ndim == 3 and image.shape[0] > 100 and image.std() > 0
