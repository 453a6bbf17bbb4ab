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
    assert e2e["read_floor_s"] > 0 and e2e["mapped_floor_s"] > 0

    assert "load-time solve" in printed and "per frame" in printed and "end to end" in printed
    assert "targets: not judged" in printed
    image = np.asarray(Image.open(out_png))
    assert image.ndim == 3 and image.shape[0] > 100 and image.std() > 0


def test_both_read_floors_pass_over_every_byte_of_the_file(tmp_path):
    """The cat-like read and the mapping see the same bytes: the same sum of 64-bit words, over a file of several
    reads whose length is not a multiple of one."""
    from viewer.commands import bench_processes

    data = np.random.default_rng(0).integers(0, 256, 3 * bench_processes.READ_BYTES + 13, dtype=np.uint8)
    path = tmp_path / "bytes.bin"
    path.write_bytes(data.tobytes())
    words = data[:len(data) // 8 * 8].view(np.uint64)
    expected = int(words.sum(dtype=np.uint64)) & 0xFFFF
    assert bench_processes.read(str(path), {}, "") == bench_processes.floor(str(path), {}, "") == {"sum": expected}


def test_targets_are_judged_as_ratios_of_the_same_run():
    """``check_targets`` compares each row with its own run's peer: weighted PSD against plain PSD of the same
    table, psd pose against the read floor and scipy of the same rounds (issue 19's rows)."""
    from viewer.commands.bench import check_targets

    def judged(wpsd, floor_ratio, drawn=1.9):
        results = {
            "end_to_end": {"speedup": 31.0, "read_floor_ratio": floor_ratio, "mapped_floor_ratio": 2 * floor_ratio,
                           "ours_peak_rss_bytes": 1.7 * 2**30,
                           "memory_ratio": 0.2, "error_of_bbox": 1e-7, "vertices": 10, "examples": 2},
            "solve": [{"vertices": 10, "examples": 2, "speedup": 200.0}],
            "deform": {"ratio": 2.0, "vertices": 10, "examples": 2},
            "rhee": [{"PSD": 20.0, "WPSD": wpsd, "floor": 25.0}],
            "live_link": {"saves": [{"in_memory_s": 0.5, "drawn_s": 1.5}, {"in_memory_s": 0.9, "drawn_s": drawn}]},
        }
        return {text.split(" (")[0]: ok for text, ok in check_targets(results)}

    met = judged(wpsd=18.5, floor_ratio=2.9)
    assert met["Rhee 46k x 8: WPSD 0.93x the frame rate of PSD"] is True
    assert met["psd pose 2.90x the read floor"] is True
    assert met["Rhee 46k x 8: PSD 20 fps"] is False  # the absolute 2006-GPU target stays unmet on llvmpipe
    assert met["live link 10 x 2: every save drawn within 1.90 s"] is True
    missed = judged(wpsd=17.0, floor_ratio=3.1, drawn=9.1)
    assert missed["live link 10 x 2: every save drawn within 9.10 s"] is False
    # a save just over the target reads as over it (run 10 printed "within 2.0 s (<= 2 s)" for 2.02 s, judged NOT)
    assert judged(wpsd=18.5, floor_ratio=2.9, drawn=2.02)["live link 10 x 2: every save drawn within 2.02 s"] is False
    assert missed["Rhee 46k x 8: WPSD 0.85x the frame rate of PSD"] is False
    assert missed["psd pose 3.10x the read floor"] is False


def test_the_viewer_baseline_is_unpacked_from_history_or_not_at_all(tmp_path, monkeypatch):
    """The viewer rows run the baseline commit's own viewer on its own rig files (the bundled face has grown
    since); outside a history holding the commit there is no side-by-side, and the rows say so."""
    import subprocess

    from viewer.commands import bench

    repo = bench.Path(bench.__file__).resolve().parents[2]
    held = subprocess.run(["git", "-C", str(repo), "cat-file", "-e", f"{bench.VIEWER_BASELINE_COMMIT}^{{commit}}"],
                          capture_output=True).returncode == 0
    tree = bench._baseline_checkout(tmp_path / "a")
    if held:
        assert (tree / "viewer" / "app" / "app.py").is_file() and (tree / "assets" / "rigs" / "face.glb").is_file()
    else:
        assert tree is None
    monkeypatch.setattr(bench, "VIEWER_BASELINE_COMMIT", "0" * 40)
    assert bench._baseline_checkout(tmp_path / "b") is None
