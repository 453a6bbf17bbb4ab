"""Atomic file writes: a temporary file beside the target, fsync, rename. The old file survives a crash.

The rules (docs/reliability.md):

- A symbolic link is followed: its target is replaced, the link stays.
- A target that is not a regular file (a device such as ``/dev/null``, a FIFO) is written directly, never replaced
  by a regular file; a directory or a socket is refused.
- Temporaries are named ``.NAME.PID.XXXX.tmp``; one whose writing process is gone (killed mid-write) is removed the
  next time NAME is written.
- Every failure (no such folder and none can be made, a parent that is a file, permissions, a read-only
  filesystem, a full disk, an empty path) is a :class:`~viewer.errors.PsdError` naming the path and the reason.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from viewer.errors import PsdError


def _reason(error: OSError) -> str:
    if error.errno == errno.ENOSPC:
        return "no space left on the device"
    if error.errno == errno.EROFS:
        return "the file system is read-only"
    if error.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    return error.strerror or str(error)


def _fail(path, error: OSError | str) -> PsdError:
    reason = error if isinstance(error, str) else _reason(error)
    return PsdError(f"cannot write {os.fspath(path)!r}: {reason}")


def _target(path: Path) -> Path:
    """The file to write: ``path``, or what its symbolic link points to."""
    if path.is_symlink():
        return Path(os.path.realpath(path))
    return path


def _remove_stale_temporaries(folder: Path, name: str) -> None:
    pattern = re.compile(rf"^\.{re.escape(name)}\.(\d+)\.[^.]+\.tmp$")
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        match = pattern.match(entry.name)
        if not match:
            continue
        pid = int(match.group(1))
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
            continue  # its writer is alive (maybe writing now)
        except ProcessLookupError:
            pass
        except OSError:
            continue  # exists, another user's: leave it
        with contextlib.suppress(OSError):
            os.unlink(entry.path)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator:
    """A binary file object whose contents replace ``path`` only when the block finishes without an exception.

    Raises
    ------
    PsdError
        Naming the path and the reason when the file cannot be written.
    """
    if os.fspath(path) == "":
        raise PsdError("cannot write an empty path: expected a file name")
    path = _target(Path(path))
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise _fail(path, "a parent of it is a file, not a folder") from None
    except OSError as error:
        raise _fail(path, error) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise _fail(path, "it is a directory; expected a file name")
    if st is not None and stat.S_ISSOCK(st.st_mode):
        raise _fail(path, "it is a socket")
    if st is not None and not stat.S_ISREG(st.st_mode):  # a device or a FIFO: write to it, never replace it
        try:
            with open(path, "wb") as f:
                yield f
        except OSError as error:
            raise _fail(path, error) from None
        return
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise _fail(path, f"its folder {str(parent)!r} is a file") from None
    except NotADirectoryError:
        raise _fail(path, "a parent of it is a file, not a folder") from None
    except OSError as error:
        raise _fail(path, error) from None
    _remove_stale_temporaries(parent, path.name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=parent)
    except OSError as error:
        raise _fail(path, error) from None
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (or the old file's mode).
        if st is not None:
            mode = st.st_mode & 0o777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(error, OSError):
            raise _fail(path, error) from None
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the complete new one."""
    with atomic_output(path) as f:
        f.write(data)


def write_npy_atomic(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write ``array`` as a ``.npy`` file, atomically."""
    buffer = io.BytesIO()
    np.save(buffer, array)
    write_bytes_atomic(path, buffer.getvalue())
