"""Atomic writes: the old file survives a failed write; new files get ordinary permissions."""

from __future__ import annotations

import os

import pytest

from viewer.io import atomic


def test_new_file_has_umask_mode(tmp_path):
    path = tmp_path / "a.bin"
    atomic.write_bytes_atomic(path, b"abc")
    umask = os.umask(0)
    os.umask(umask)
    assert path.read_bytes() == b"abc"
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "rig.glb"
    path.write_bytes(b"old")

    def boom(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        atomic.write_bytes_atomic(path, b"new and longer")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["rig.glb"]  # no temporary left behind
