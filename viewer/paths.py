"""Where the package's data lives, installed or in a source checkout.

A non-editable install puts ``shaders/`` and ``assets/`` inside the package (``viewer/shaders``,
``viewer/assets``, see pyproject.toml); a source checkout keeps them at the repository root.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The rigs that ship with the package, by the names the commands accept in place of a path.
BUNDLED_RIGS = ("arm", "face", "robot")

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
    """Path of a bundled rig: one of :data:`BUNDLED_RIGS`."""
    return assets_dir() / "rigs" / f"{name}.glb"


def is_bundled_name(arg: str) -> bool:
    """Whether ``arg`` names a bundled rig rather than a file: a file of that name wins (a folder never is a rig)."""
    return arg in BUNDLED_RIGS and not os.path.isfile(arg)


def resolve_rig(arg: str | None) -> str:
    """The file a command's ``RIG`` argument means: a path as given, a bundled rig's name (:data:`BUNDLED_RIGS`) as its
    file, None as the bundled arm."""
    if arg is None:
        return str(bundled_rig("arm"))
    return str(bundled_rig(arg)) if is_bundled_name(arg) else arg
