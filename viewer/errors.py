"""The project's error and warning types.

Every fault a user can cause (a bad file, a bad option, a degenerate pose space, a GL failure) is raised as a
:class:`PsdError` whose message names the file, the field (a JSON pointer where there is one) and what was
expected. Nothing else may escape to the user: the CLI prints ``str(error)`` on one line and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import os

#: Exit statuses of every ``psd`` command: success, a difference found (``psd check``), bad input of any kind.
EXIT_OK = 0
EXIT_DIFFERS = 1
EXIT_BAD_INPUT = 2


class PsdError(Exception):
    """A user-facing error.

    Parameters
    ----------
    message : str
        What is wrong and what was expected, e.g. ``"weights sum to 0.25, expected 1"``.
    file : str or os.PathLike, optional
        The file the fault is in.
    pointer : str, optional
        JSON pointer of the field (``/meshes/0/primitives/0/attributes/WEIGHTS_0``), or a byte offset
        written as ``"byte 1234"`` for binary containers.
    field : tuple of str/int, optional
        Where the fault is in the pose space's own terms, for errors raised by the math, which knows no files:
        ``("solver", "sigma")``, ``("examples",)``. The layer that knows the source turns it into a pointer
        (``viewer.io.rig_format.field_pointer``), a command-line option or a panel name (:meth:`located`).
    """

    def __init__(self, message: str, *, file: str | os.PathLike | None = None, pointer: str | None = None,
                 field: tuple | None = None):
        self.message = message
        self.file = os.fspath(file) if file is not None else None
        self.pointer = pointer
        self.field = tuple(field) if field is not None else None
        super().__init__(self.__str__())

    def located(self, *, file: str | os.PathLike | None = None, pointer: str | None = None) -> "PsdError":
        """The same error (same class, same field) naming ``file`` and ``pointer`` where it named none."""
        error = type(self)(self.message, file=self.file if self.file is not None else file,
                           pointer=self.pointer if self.pointer else pointer, field=self.field)
        error.__cause__ = self.__cause__
        return error

    def __str__(self) -> str:
        where = []
        if self.file is not None:
            where.append(f"file {self.file}")
        if self.pointer:
            where.append(self.pointer)
        return f"{self.message} ({', '.join(where)})" if where else self.message


class InternalError(PsdError):
    """A fault of ours, caught at a boundary that promises only PsdError (the glTF loader): still one line for the
    user, but a distinct class, so tests and the fuzz harness can assert it never happens."""


class GLBackendError(PsdError):
    """OpenGL could not be used (no EGL, no display, compile/link error, limits exceeded, GL error)."""


@dataclasses.dataclass(frozen=True)
class PsdWarning:
    """A named, non-fatal finding, e.g. weights renormalised on 752 vertices.

    ``code`` is a stable identifier (``WEIGHTS_RENORMALISED``) tests and tools can match on.
    """

    code: str
    message: str
    pointer: str | None = None

    def __str__(self) -> str:
        return f"{self.code}: {self.message}" + (f" ({self.pointer})" if self.pointer else "")


def json_pointer(*parts: object) -> str:
    """Build a JSON pointer (RFC 6901) from path parts: ``json_pointer("meshes", 0, "name") == "/meshes/0/name"``."""
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1") for p in parts)
