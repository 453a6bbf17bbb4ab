"""``psd bench --fit`` (``viewer.commands.bench_fit``): both tools on one small sequence, side by side, the table and
the plot. No timing is asserted; the numbers are read back against the fit's own error measure."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from test_fit_command import sequence
from test_fit_sequences import figure_sequence
from viewer.commands.bench_fit import dem_bones_available, fit_benchmark, format_table, plot_fit
from viewer.core import ssdr


@pytest.mark.slow
def test_side_by_side_rows_table_and_plot(tmp_path):
    frames, rest, tris = figure_sequence(bulge=0.02, jiggle=0.01)
    seq = sequence(frames, rest, tris, name="figure")
    rows = fit_benchmark([("figure", seq)], bones=(4, 8), iterations=5)
    assert [(r["bones"], r["tool"]) for r in rows] == [(4, "psd fit"), (4, "dem bones"), (8, "psd fit"),
                                                       (8, "dem bones")]
    ours = [r for r in rows if r["tool"] == "psd fit"]
    for r in ours:
        assert r["bones_used"] == r["bones"] and r["peak_bytes"] >= 0 and r["wall_s"] > 0
        fit = ssdr.fit_skinning(rest, frames, r["bones"], triangles=tris, iterations=5)  # deterministic: the same
        assert r["e_rms"] == pytest.approx(ssdr.e_rms(rest, frames, fit.reconstruct(rest)), rel=1e-9)
    if dem_bones_available():
        theirs = [r for r in rows if r["tool"] == "dem bones"]
        assert all("e_rms" in r for r in theirs)
        assert all(np.isfinite(r["e_rms"]) for r in theirs)
    else:
        assert all("not installed" in r["error"] for r in rows if r["tool"] == "dem bones")
    text = format_table(rows, machine="test")
    assert "E_RMS ratio" in text and text.count("psd fit") == 2 and text.endswith("machine: test")
    plot_fit(rows, tmp_path / "fit.png")
    image = Image.open(tmp_path / "fit.png")
    assert image.size == (820, 500)
    assert len(np.unique(np.asarray(image).reshape(-1, 3), axis=0)) > 4  # lines drawn, not a blank canvas
