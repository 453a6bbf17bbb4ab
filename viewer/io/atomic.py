"""Every write of a file: one path check for every output, then a temporary file beside the target, fsync, rename.
The old file survives a crash.

The rules (docs/reliability.md):

- :func:`check_outputs` checks every output of a command *before the first is written*, so a refusal leaves nothing
  behind: an empty name, a name ending in a separator (``newdir/`` names a folder), a name longer than the file
  system allows (255 bytes), an existing folder, a socket or a block device, a parent that is a file, a folder that
  cannot be written (permissions, a read-only file system), the same file named for two outputs. Every write runs
  the same check again (:func:`check_output`), so a path no command checked is refused the same way.
- A symbolic link is followed: its target is replaced, the link stays.
- A target that is not a regular file (a character device such as ``/dev/null``, a FIFO) is written directly, never
  replaced by a regular file; a FIFO gets :data:`FIFO_WAIT_SECONDS` for a reader to appear.
- Temporaries are named ``.NAME.PID.XXXX.tmp`` (NAME shortened so the temporary's name fits the file system); one
  whose writing process is gone (killed mid-write) is removed the next time NAME is written.
- :class:`StagedOutputs` writes several outputs as one: each is streamed to its temporary as it is made, and all are
  renamed at the end, so a failure half-way (a clip's frame 500) leaves none of them.
- Every failure is a :class:`~viewer.errors.PsdError` naming the path and the reason.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import io
import os
import re
import stat
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from viewer.errors import PsdError

#: The longest file name (one path component, in bytes) and path where the file system does not say.
NAME_MAX = 255
PATH_MAX = 4096
#: How long a write to a FIFO waits for a process to open it for reading before it is refused (not a hang).
FIFO_WAIT_SECONDS = 10.0
_RANDOM = 8  # characters mkstemp puts in a name
_SEPARATORS = tuple(s for s in (os.sep, os.altsep) if s)


def _reason(error: OSError) -> str:
    if error.errno == errno.ENOSPC:
        return "no space left on the device"
    if error.errno == errno.EROFS:
        return "the file system is read-only"
    if error.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if error.errno == errno.ENAMETOOLONG:
        return "the name is too long for the file system"
    return error.strerror or str(error)


class OutputError(PsdError):
    """A path that cannot be written: ``path`` (as given), ``reason`` (why, for a caller that words it its way) and
    the ``option`` that named it."""

    def __init__(self, message: str, *, path: str = "", reason: str = "", option: str | None = None, **kw):
        super().__init__(message, **kw)
        self.path, self.reason, self.option = path, reason, option

    def located(self, *, file=None, pointer=None) -> "OutputError":
        error = super().located(file=file, pointer=pointer)
        error.path, error.reason, error.option = self.path, self.reason, self.option
        return error


def _fail(path, error: OSError | str, option: str | None = None) -> OutputError:
    reason = error if isinstance(error, str) else _reason(error)
    given = f" ({option})" if option else ""
    return OutputError(f"cannot write {os.fspath(path)!r}{given}: {reason}", path=os.fspath(path), reason=reason,
                       option=option)


def _limit(folder: Path, name: str, default: int) -> int:
    try:
        return int(os.pathconf(folder, name))
    except (OSError, ValueError):
        return default


def missing_folders(folder: str | os.PathLike) -> list[Path]:
    """``folder`` and its parents that do not exist yet (what writing into it will make), deepest first: a
    command that refuses after writing a temporary there removes them again (``remove_empty_folders``)."""
    folder = Path(folder)
    out = []
    for p in (folder, *folder.parents):
        if os.path.lexists(p):
            break
        out.append(p)
    return out


def remove_empty_folders(folders: Iterable[Path]) -> None:
    """Remove each of ``folders`` (deepest first) that is empty: what a refused command made and left unused."""
    for folder in folders:
        with contextlib.suppress(OSError):
            folder.rmdir()


def _existing_ancestor(path: Path) -> Path:
    """The nearest folder (or file) above ``path`` that exists, ``.`` at the top of a relative path."""
    for parent in path.parents:
        if os.path.lexists(parent):
            return parent
    return Path(".")


def _shortened(name: str) -> str:
    return name if len(name) <= 40 else f"{name[:20]}...{name[-12:]}"


def _check_name(raw: str, option: str | None) -> Path:
    """The checks on the text of the path alone: empty, NUL, a trailing separator, lengths."""
    if raw == "":
        raise OutputError("cannot write an empty path: expected a file name" + (f" ({option})" if option else ""),
                          reason="an empty path: expected a file name", option=option)
    if "\0" in raw:
        raise _fail(raw.replace("\0", "\\0"), "the name holds a NUL character", option)
    if raw.endswith(_SEPARATORS) or os.path.basename(raw) in (".", ".."):
        raise _fail(raw, f"it ends with {raw[-1]!r}, so it names a folder: expected a file name", option)
    path = Path(raw)
    folder = _existing_ancestor(path)
    name_max = _limit(folder, "PC_NAME_MAX", NAME_MAX)
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > name_max and part not in _SEPARATORS:
            raise _fail(_shortened(raw), f"the name {_shortened(part)!r} is {size} bytes long, longer than the "
                        f"{name_max} bytes a file name may have here", option)
    path_max = _limit(folder, "PC_PATH_MAX", PATH_MAX)
    if len(os.fsencode(raw)) >= path_max:
        raise _fail(_shortened(raw), f"the path is {len(os.fsencode(raw))} bytes long, longer than the {path_max} "
                    "bytes a path may have", option)
    return path


def _writable_folder(folder: Path, path, option: str | None) -> None:
    """``folder`` (the nearest existing ancestor of what will be written) lets us create files."""
    try:
        st = os.stat(folder)
    except OSError as error:
        raise _fail(path, error, option) from None
    if not stat.S_ISDIR(st.st_mode):
        raise _fail(path, f"a parent of it, {str(folder)!r}, is a file, not a folder", option)
    with contextlib.suppress(OSError, AttributeError):
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            raise _fail(path, "the file system is read-only", option)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise _fail(path, f"permission denied (the folder {str(folder)!r})", option)


def check_output(path: str | os.PathLike, *, option: str | None = None) -> tuple[Path, os.stat_result | None]:
    """The one check of an output path, before anything is written; returns the file to write (a symbolic link's
    target) and its ``stat`` (None when it does not exist yet).

    Raises
    ------
    PsdError
        Naming the path (and ``option``, the flag that gave it) and the reason it cannot be written.
    """
    raw = os.fspath(path)
    target = _check_name(raw, option)
    try:
        if target.is_symlink():
            target = Path(os.path.realpath(target))
            _check_name(str(target), option)
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise _fail(raw, "a parent of it is a file, not a folder", option) from None
    except OSError as error:
        raise _fail(raw, error, option) from None
    if st is None:
        _writable_folder(_existing_ancestor(target), raw, option)
        return target, None
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        raise _fail(raw, "it is a directory; expected a file name", option)
    if stat.S_ISSOCK(mode):
        raise _fail(raw, "it is a socket", option)
    if stat.S_ISBLK(mode):
        raise _fail(raw, "it is a block device (a disk), not a file", option)
    if stat.S_ISREG(mode):
        _writable_folder(target.parent, raw, option)  # the new file is renamed into the folder
    elif not os.access(target, os.W_OK):  # a FIFO or a character device is written directly
        raise _fail(raw, "permission denied", option)
    return target, st


def check_name(path: str | os.PathLike, *, option: str | None = None, folder: bool = False) -> None:
    """The checks on the text of a path alone (empty, NUL, a component or the whole path too long for the file
    system; for a file, a trailing separator), for a name that is read as well as written (a manifest's references
    folder): raises :class:`OutputError` whose ``reason`` a caller can word its own way."""
    raw = os.fspath(path)
    if folder and raw.endswith(_SEPARATORS) and raw.strip("".join(_SEPARATORS)):
        raw = raw.rstrip("".join(_SEPARATORS))
    _check_name(raw, option)


def writes_directly(path: str | os.PathLike) -> bool:
    """Whether ``path`` is written directly rather than replaced (an existing FIFO or character device): such a
    write can still fail after :func:`check_outputs` (a FIFO nobody reads), so a command writes it first."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)


def check_folder(path: str | os.PathLike, *, option: str | None = None) -> Path:
    """The check of an output *folder* (``psd check --out``, a manifest's references): an existing folder, or one
    that can be made where it is named; nothing is created."""
    raw = os.fspath(path)
    if raw == "":
        raise OutputError("cannot write into an empty path: expected a folder name" +
                          (f" ({option})" if option else ""), reason="an empty path: expected a folder name",
                          option=option)
    folder = _check_name(raw.rstrip("".join(_SEPARATORS)) or raw, option)
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        _writable_folder(_existing_ancestor(folder), raw, option)
        return folder
    except NotADirectoryError:
        raise _fail(raw, "a parent of it is a file, not a folder", option) from None
    except OSError as error:
        raise _fail(raw, error, option) from None
    if not stat.S_ISDIR(st.st_mode):
        raise _fail(raw, "it is a file; expected a folder", option)
    _writable_folder(folder, raw, option)
    return folder


def check_outputs(outputs: Iterable) -> list[Path]:
    """Check every output of a command before the first is written: each item a path, or ``(option, path)``; None
    items are skipped. Two outputs naming the same file are refused too. Returns the files to write, in order."""
    seen: dict[str, str | None] = {}
    out = []
    for item in outputs:
        option, path = item if isinstance(item, tuple) else (None, item)
        if path is None:
            continue
        target, st = check_output(path, option=option)
        if st is not None and not stat.S_ISREG(st.st_mode):
            out.append(target)  # /dev/null twice is fine
            continue
        key = os.path.abspath(target)
        if key in seen:
            first = seen[key]
            both = f" ({first} and {option})" if first and option else ""
            raise _fail(path, f"it is named for two outputs{both}: expected a file each", None)
        seen[key] = option
        out.append(target)
    return out


# ------------------------------------------------------------------------------------------------ temporaries
def _temporary_prefix(folder: Path, name: str) -> str:
    """``.NAME.PID.``, NAME shortened (by bytes) so that the whole temporary name fits the file system."""
    room = _limit(folder, "PC_NAME_MAX", NAME_MAX) - len(f"..{os.getpid()}..tmp") - _RANDOM
    encoded = os.fsencode(name)
    if len(encoded) > room:
        name = os.fsdecode(encoded[:max(1, room)])  # a cut character stays bytes (surrogate escapes)
    return f".{name}.{os.getpid()}."


def sibling_name(path: str | os.PathLike, tag: str) -> str:
    """The name of a hidden file beside ``path``: ``.NAME.TAG`` (an edit's probe, ``.rig.glb.check.glb``), NAME
    shortened so that it fits the file system; ``tag`` stays whole."""
    path = Path(path)
    room = _limit(_existing_ancestor(path), "PC_NAME_MAX", NAME_MAX) - len(os.fsencode(tag)) - 2
    encoded = os.fsencode(path.name)
    name = os.fsdecode(encoded[:max(1, room)]) if len(encoded) > room else path.name
    return f".{name}.{tag}"


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[None]:
    """An exclusive lock (``flock``) on ``folder`` for the block: two edits of one file check that it is unchanged
    and replace it one after the other, never both at once. A folder that cannot be opened is not locked (it does
    not exist yet: no file in it can be edited at the same time)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _remove_stale_temporaries(folder: Path, names: Iterable[str]) -> None:
    """Remove the temporaries of ``names`` in ``folder`` whose writing process is gone (one listing of the folder
    for all of them)."""
    shorts = {_temporary_prefix(folder, name)[1:].rsplit(".", 2)[0] for name in names}
    pattern = re.compile(r"^\.(.+)\.(\d+)\.[^.]+\.tmp$")
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        match = pattern.match(entry.name)
        if not match or match.group(1) not in shorts:
            continue
        pid = int(match.group(2))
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


def _open_fifo(path: Path):
    """A FIFO opened for writing once a reader has it open; refused after :data:`FIFO_WAIT_SECONDS`."""
    deadline = time.monotonic() + FIFO_WAIT_SECONDS
    while True:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
            break
        except OSError as error:
            if error.errno != errno.ENXIO:
                raise
            if time.monotonic() > deadline:
                raise _fail(path, f"it is a FIFO that no process opened for reading within {FIFO_WAIT_SECONDS:g} s "
                            "(start its reader first)") from None
            time.sleep(0.05)
    fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
    return os.fdopen(fd, "wb")


def _make_folder(path: Path, parent: Path) -> None:
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise _fail(path, f"its folder {str(parent)!r} is a file") from None
    except NotADirectoryError:
        raise _fail(path, "a parent of it is a file, not a folder") from None
    except OSError as error:
        raise _fail(path, error) from None


def _new_temporary(path: Path, st: os.stat_result | None, *, clean: bool = True) -> tuple[int, str]:
    """A temporary beside ``path`` (its folder made if needed) with the mode a plain open() would give (or the old
    file's); ``clean``: remove the stale temporaries of ``path`` first."""
    parent = path.parent
    _make_folder(path, parent)
    if clean:
        _remove_stale_temporaries(parent, [path.name])
    try:
        fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(parent, path.name), suffix=".tmp", dir=parent)
    except OSError as error:
        raise _fail(path, error) from None
    if st is not None:
        mode = st.st_mode & 0o777
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    try:
        os.chmod(tmp, mode)
    except OSError as error:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise _fail(path, error) from None
    return fd, tmp


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator:
    """A binary file object whose contents replace ``path`` only when the block finishes without an exception.

    Raises
    ------
    PsdError
        Naming the path and the reason when the file cannot be written (:func:`check_output`).
    """
    path, st = check_output(path)
    if st is not None and not stat.S_ISREG(st.st_mode):  # a device or a FIFO: write to it, never replace it
        try:
            with (_open_fifo(path) if stat.S_ISFIFO(st.st_mode) else open(path, "wb")) as f:
                yield f
        except OSError as error:
            raise _fail(path, error) from None
        return
    fd, tmp = _new_temporary(path, st)
    try:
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


def write_bytes_atomic(path: str | os.PathLike, data) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the complete new one. ``data``: bytes,
    or a list or tuple of bytes-like pieces written one after the other (a large file is never joined in memory)."""
    with atomic_output(path) as f:
        for piece in (data if isinstance(data, (list, tuple)) else (data,)):
            f.write(piece)


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as the bytes of a ``.npy`` file."""
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def write_npy_atomic(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write ``array`` as a ``.npy`` file, atomically: saved straight into the temporary file, not through a copy in
    memory (the 12 MB of a 1M-vertex ``psd pose`` cost 0.02-0.13 s as bytes first, fresh pages each time, and
    0.011-0.013 s saved directly; the same bytes)."""
    with atomic_output(path) as f:
        np.save(f, array)


def write_npy_frames_atomic(path: str | os.PathLike, shape: tuple[int, ...], frames, dtype=np.float32) -> None:
    """Write a ``.npy`` array of ``shape`` (frames first) from an iterable of its frames, each written as it comes:
    the whole array is never held. Atomic: a frame that fails (or too few frames) leaves the old file."""
    dtype = np.dtype(dtype)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": np.lib.format.dtype_to_descr(dtype),
                                                  "fortran_order": False, "shape": tuple(int(n) for n in shape)})
    count = 0
    with atomic_output(path) as f:
        f.write(header.getvalue())
        for frame in frames:
            block = np.ascontiguousarray(frame, dtype=dtype)
            if block.shape != tuple(shape[1:]):
                raise ValueError(f"frame {count} has shape {block.shape}, expected {tuple(shape[1:])}")
            f.write(block.tobytes())
            count += 1
        if count != shape[0]:
            raise ValueError(f"{count} frames written, expected {shape[0]}")


class StagedOutputs:
    """Several outputs written as one (the frames of a clip, a manifest's references and its report).

    Every path is checked first (:func:`check_outputs`); :meth:`write` streams each one's bytes to a temporary
    beside it as soon as they are made (nothing is held in memory); leaving the ``with`` block renames them all
    into place, or, on any exception, removes every temporary, so a refusal half-way leaves none of them. A device
    or FIFO among the outputs is written directly at :meth:`write`.
    """

    def __init__(self, outputs: Iterable):
        items = [item for item in outputs if (item[1] if isinstance(item, tuple) else item) is not None]
        targets = check_outputs(items)
        self._targets = {os.fspath(item[1] if isinstance(item, tuple) else item): t for item, t in zip(items, targets)}
        self._staged: list[tuple[str, Path]] = []
        self._cleaned: set[Path] = set()
        self._new_folders = sorted({p for t in targets for p in missing_folders(t.parent)},
                                   key=lambda p: len(p.parts), reverse=True)  # removed again when nothing lands

    def write(self, path: str | os.PathLike, data: bytes) -> None:
        """Stage ``data`` for ``path`` (one of the outputs given)."""
        key = os.fspath(path)
        if key not in self._targets:
            raise ValueError(f"{key!r} is not one of the staged outputs")
        target, st = check_output(self._targets[key])
        if st is not None and not stat.S_ISREG(st.st_mode):
            write_bytes_atomic(target, data)
            return
        fd, tmp = _new_temporary(target, st, clean=False)
        if target.parent not in self._cleaned:  # one listing per folder, not one per file (a clip's 10 000 frames)
            self._cleaned.add(target.parent)
            names = [t.name for t in self._targets.values() if t.parent == target.parent]
            _remove_stale_temporaries(target.parent, names)
        self._staged.append((tmp, target))
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
        except OSError as error:
            raise _fail(target, error) from None

    def discard(self) -> None:
        """Remove every staged temporary, and the folders made for them that stayed empty (nothing is written)."""
        for tmp, _ in self._staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._staged = []
        remove_empty_folders(self._new_folders)
        self._new_folders = []

    def commit(self) -> None:
        """Rename every staged temporary over its target, once all of them are on the disk (one ``sync`` for a
        batch: a clip's thousands of frames, not a ``fsync`` each)."""
        try:
            if len(self._staged) > 1:
                os.sync()
            elif self._staged:
                tmp, target = self._staged[0]
                try:
                    with open(tmp, "rb+") as f:
                        os.fsync(f.fileno())
                except OSError as error:
                    raise _fail(target, error) from None
            for k, (tmp, target) in enumerate(self._staged):
                try:
                    os.replace(tmp, target)
                except OSError as error:
                    self._staged = self._staged[k + 1:]
                    raise _fail(target, error) from None
            self._staged = []
            self._new_folders = []
        finally:
            self.discard()

    def __enter__(self) -> "StagedOutputs":
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()
