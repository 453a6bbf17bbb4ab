"""A non-editable install must carry shaders/ and assets/ as package data (pyproject maps them into the package)."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from viewer import paths

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_contains_shaders_and_assets(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    # none of the build's warnings are ours (issue 10: ~540 lines of them came from pyproject.toml)
    log = res.stdout + res.stderr
    for ours in ("Package would be ignored", "SetuptoolsDeprecationWarning", "License classifiers",
                 "`project.license` as a TOML table"):
        assert ours not in log, ours
    wheel = next(tmp_path.glob("*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for shader in (ROOT / "shaders").glob("*.*"):
        if shader.suffix != ".py":
            assert f"viewer/shaders/{shader.name}" in names, shader.name
    for rig in ("arm", "face"):
        assert f"viewer/assets/rigs/{rig}.glb" in names
    assert "viewer/assets/CREDITS.md" in names
    for asset in (ROOT / "assets").rglob("*"):  # every file, importable folder names or not (glTF-Binary)
        if asset.is_file():
            assert f"viewer/assets/{asset.relative_to(ROOT / 'assets').as_posix()}" in names, asset
    assert any(n.endswith(".dist-info/entry_points.txt") for n in names)


def test_source_checkout_finds_data():
    assert (paths.shaders_dir() / "mesh.vert").is_file()
    assert paths.bundled_rig("arm").is_file()
