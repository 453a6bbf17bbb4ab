"""The package list, discovered (everything else is in pyproject.toml).

``shaders/`` and ``assets/`` are installed inside the package as ``viewer/shaders`` and ``viewer/assets``.
setuptools treats every folder with an importable name as a package; listing each one here (``SimpleSkin``,
``glTF``, ...) keeps the build free of one "Package would be ignored" warning per folder, and a new sample model
needs no edit. Folders whose names cannot be imported (``glTF-Binary``) travel as the package data of the nearest
package above them (``package-data`` in pyproject.toml).
"""

import re
from pathlib import Path

from setuptools import setup

ROOT = Path(__file__).resolve().parent
CODE = ["viewer", "viewer.core", "viewer.io", "viewer.gpu", "viewer.app"]


def data_packages(folder: str, package: str) -> list[str]:
    """``package`` and one dotted name per importable sub-folder of ``folder``."""
    base = ROOT / folder
    out = [package]
    for d in sorted(p for p in base.rglob("*") if p.is_dir()):
        parts = d.relative_to(base).parts
        if all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", part) for part in parts):
            out.append(".".join((package, *parts)))
    return out


setup(packages=CODE + data_packages("shaders", "viewer.shaders") + data_packages("assets", "viewer.assets"))
