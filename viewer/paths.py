"""Where the package's data lives, installed or in a source checkout.

A non-editable install puts ``shaders/`` and ``assets/`` inside the package (``viewer/shaders``,
``viewer/assets``, see pyproject.toml); a source checkout keeps them at the repository root.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    installed = _PACKAGE / name
    if installed.is_dir():
        return installed
    return _PACKAGE.parent / name


def shaders_dir() -> Path:
    """Folder holding the GLSL sources."""
    return _data_dir("shaders")


def assets_dir() -> Path:
    """Folder holding the bundled rigs and sample models."""
    return _data_dir("assets")


def rig_display_name(path) -> str:
    """The name a rig goes by in titles, captions and file names: its file name without the extension."""
    return Path(str(path)).stem


def bundled_rig(name: str) -> Path:
    """Path of a bundled rig: ``"arm"`` or ``"face"``."""
    return assets_dir() / "rigs" / f"{name}.glb"
