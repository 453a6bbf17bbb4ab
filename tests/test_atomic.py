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


# ---- what a write must never do (docs/reliability.md) ---------------------------------------------------------
import errno  # noqa: E402
import stat  # noqa: E402
import threading  # noqa: E402

from viewer.errors import PsdError  # noqa: E402


@pytest.mark.parametrize("make, needle", [
    (lambda d: d / "folder", "is a directory"),
    (lambda d: d / "afile" / "child.png", "is a file"),
])
def test_unwritable_targets_are_one_clear_error(tmp_path, make, needle):
    (tmp_path / "folder").mkdir()
    (tmp_path / "afile").write_bytes(b"x")
    target = make(tmp_path)
    with pytest.raises(PsdError, match=needle) as info:
        atomic.write_bytes_atomic(target, b"data")
    assert str(target) in str(info.value)


def test_an_empty_path_is_refused():
    with pytest.raises(PsdError, match="empty path"):
        atomic.write_bytes_atomic("", b"data")


@pytest.mark.parametrize("code, needle", [(errno.EROFS, "read-only"), (errno.ENOSPC, "no space left"),
                                          (errno.EACCES, "permission denied")])
def test_file_system_failures_name_the_path_and_the_reason(tmp_path, monkeypatch, code, needle):
    path = tmp_path / "out.npy"
    path.write_bytes(b"old")

    def fail(*_a, **_k):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(atomic.os, "fsync", fail)
    with pytest.raises(PsdError, match=needle) as info:
        atomic.write_bytes_atomic(path, b"new")
    assert str(path) in str(info.value) and path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.npy"]


def test_a_device_is_written_not_replaced():
    atomic.write_bytes_atomic("/dev/null", b"discarded")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_a_fifo_stays_a_fifo_and_gets_the_bytes(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    atomic.write_bytes_atomic(fifo, b"through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_symlink_is_followed_and_kept(tmp_path):
    real = tmp_path / "real.png"
    real.write_bytes(b"old")
    link = tmp_path / "link.png"
    link.symlink_to(real)
    atomic.write_bytes_atomic(link, b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"


def test_a_dead_writers_temporary_is_removed_and_a_live_ones_kept(tmp_path):
    dead = tmp_path / ".rig.glb.999999999.abcd.tmp"
    live = tmp_path / f".rig.glb.{os.getppid()}.efgh.tmp"
    dead.write_bytes(b"half")
    live.write_bytes(b"in progress")
    atomic.write_bytes_atomic(tmp_path / "rig.glb", b"whole")
    assert not dead.exists() and live.exists() and (tmp_path / "rig.glb").read_bytes() == b"whole"
