"""Typed reads out of a parsed JSON or TOML document, every fault a :class:`PsdError` naming the file and the field.

One reader for the documents this project parses: the glTF JSON (``viewer.io.gltf_accessors.Json``) and the rig
format's ``extras.psd`` (``viewer.io.rig_format``); the ``psd check`` manifests (TOML) fit it the same way. :class:`TypedJson` reads one
value at a time (``as_integer(value, *parts)``: ``parts`` is where the value sits, the JSON pointer of every error
and warning, under the reader's ``prefix``) and checks it the same way everywhere: a boolean is never a number, an
integral float (``2.0``) is an integer unless a reader says otherwise, a number is finite and fits a float64.

What a message says is the reader's own: each fault is worded by one overridable method (:meth:`~TypedJson.expected`
for a value of the wrong kind, :meth:`~TypedJson.refused` for one outside its range or choices,
:meth:`~TypedJson.dangling` for an index into an array that has no such element, :meth:`~TypedJson.unknown_field`),
so that a subclass words every check at once. The default wording is ``expected an integer, got a string``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Collection, Mapping, Sequence

import numpy as np

from viewer.errors import PsdError, PsdWarning, json_pointer

#: How messages name the kinds of JSON (and TOML) values.
KINDS = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
         dict: "an object"}


def kind(value: object) -> str:
    """What arrived, as a message says it: ``"null"``, ``"a boolean"``, ``"an integer"``, ``"a number"``,
    ``"a string"``, ``"an array"``, ``"an object"``, else the Python type's name (a TOML date: ``"datetime"``)."""
    if value is None:
        return "null"
    return KINDS.get(type(value), type(value).__name__)


def is_integer(value: object, *, integral_floats: bool = True) -> bool:
    """A JSON integer: never a boolean; an integral float (``1.0``) too unless ``integral_floats`` is False (the
    glTF-Validator accepts ``1.0`` where glTF wants an integer; TOML tells the two apart)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, int):
        return True
    return integral_floats and isinstance(value, float) and value.is_integer()


def is_number(value: object) -> bool:
    """A JSON number (integer or float, maybe not finite), never a boolean."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _bound(x: float) -> str:
    """A range bound as messages print it: an integer in full, a float in ``%g``."""
    return str(x) if isinstance(x, int) else f"{x:g}"


class TypedJson:
    """Typed reads out of one parsed document.

    Parameters
    ----------
    doc : Mapping or None
        The document's root object; :meth:`as_index` counts the arrays it names (None: a reader of values only).
    file : str or os.PathLike
        The file the document came from, named in every error.
    prefix : tuple of str/int, optional
        Pointer parts above ``doc``'s values: ``("extras", "psd")`` makes ``("axes", 0)`` ``/extras/psd/axes/0``.
    warnings : list of PsdWarning, optional
        Where :meth:`warn` appends (a new list by default).

    Attributes
    ----------
    UNKNOWN_FIELD_WARNING : str or None
        The warning code of an unknown key (:meth:`unknown`); None makes an unknown key an error.
    """

    UNKNOWN_FIELD_WARNING: str | None = None

    def __init__(self, doc: Mapping | None, file: str | os.PathLike, *, prefix: tuple = (),
                 warnings: list[PsdWarning] | None = None) -> None:
        self.doc = doc
        self.file = os.fspath(file)
        self.prefix = tuple(prefix)
        self.warnings: list[PsdWarning] = [] if warnings is None else warnings

    # ------------------------------------------------------------------------------------------ where
    def pointer(self, *parts: object) -> str:
        """The JSON pointer of ``parts`` under the prefix; ``"/"`` for the root itself."""
        return json_pointer(*self.prefix, *parts) or "/"

    def fail(self, message: str, *parts: object) -> PsdError:
        """The error (to raise) for the field at ``parts``."""
        return PsdError(message, file=self.file, pointer=self.pointer(*parts))

    def warn(self, code: str, message: str, *parts: object) -> None:
        """A finding about the field at ``parts``."""
        self.warnings.append(PsdWarning(code, message, self.pointer(*parts)))

    # ------------------------------------------------------------------------------------------ wording
    def expected(self, what: str, value: object, *parts: object, got: str | None = None) -> PsdError:
        """``value`` at ``parts`` is not ``what`` (``"an integer"``); ``got`` describes it where its kind does not
        (``"inf"``). Default: ``expected an integer, got a string``."""
        return self.fail(f"expected {what}, got {got if got is not None else kind(value)}", *parts)

    def refused(self, value: object, rule: str, *parts: object, what: str) -> PsdError:
        """``value`` is ``what`` (``"an integer"``) but breaks ``rule`` (``">= 0"``, ``"one of LINEAR, STEP"``).
        Default: ``expected >= 0, got -1``."""
        return self.fail(f"expected {rule}, got {value!r}", *parts)

    def dangling(self, value: int, target: str, *parts: object) -> PsdError:
        """Index ``value`` names no element of the document's array ``target``. Default:
        ``node 7 does not exist (valid: 0..2)``."""
        return self.fail(f"{singular(target)} {value} does not exist (valid: {self.valid_indices(target)})", *parts)

    def unknown_field(self, key: str, known: Collection[str], *parts: object) -> PsdError:
        """``key`` of the object at ``parts`` is not one of ``known``. Default:
        ``unknown field 'x', expected one of a, b``."""
        return self.fail(f"unknown field {key!r}, expected one of {_listing(known)}", *parts, key)

    # ------------------------------------------------------------------------------------------ values
    def as_object(self, value: object, *parts: object, what: str = "an object") -> Mapping:
        """``value`` if it is an object (a Mapping: a JSON object, a TOML table)."""
        if not isinstance(value, Mapping):
            raise self.expected(what, value, *parts)
        return value

    def as_array(self, value: object, *parts: object, what: str = "an array") -> list:
        """``value`` if it is an array (a list)."""
        if not isinstance(value, list):
            raise self.expected(what, value, *parts)
        return value

    def as_integer(self, value: object, *parts: object, minimum: int | None = None, maximum: int | None = None,
                   integral_floats: bool = True, what: str = "an integer") -> int:
        """``value`` as an int (``2.0`` too, unless ``integral_floats`` is False), within ``[minimum, maximum]``."""
        if not is_integer(value, integral_floats=integral_floats):
            raise self.expected(what, value, *parts)
        number = int(value)
        if minimum is not None and number < minimum:
            raise self.refused(number, f">= {_bound(minimum)}", *parts, what=what)
        if maximum is not None and number > maximum:
            raise self.refused(number, f"<= {_bound(maximum)}", *parts, what=what)
        return number

    def as_number(self, value: object, *parts: object, minimum: float | None = None, what: str = "a number") -> float:
        """``value`` as a finite float, at least ``minimum``. A JSON integer has no size limit: ``10**400`` does not
        fit a float64 and is refused, as are ``1e400`` (read as infinity) and NaN."""
        if not is_number(value):
            raise self.expected(what, value, *parts)
        try:
            number = float(value)
        except OverflowError:
            raise self.expected("a finite number", value, *parts, got="an integer too large for float64") from None
        if not math.isfinite(number):
            raise self.expected("a finite number", value, *parts, got=repr(number))
        if minimum is not None and number < minimum:
            raise self.refused(value, f">= {_bound(minimum)}", *parts, what=what)
        return number

    def as_bool(self, value: object, *parts: object, what: str = "true or false") -> bool:
        """``value`` if it is true or false."""
        if not isinstance(value, bool):
            raise self.expected(what, value, *parts)
        return value

    def as_string(self, value: object, *parts: object, nonempty: bool = False, choices: Sequence[str] | None = None,
                  what: str | None = None) -> str:
        """``value`` if it is a string (not empty, with ``nonempty``; one of ``choices`` when given)."""
        what = what or ("a non-empty string" if nonempty else "a string")
        if not isinstance(value, str) or (nonempty and not value):
            raise self.expected(what, value, *parts)
        if choices is not None and value not in choices:
            raise self.refused(value, f"one of {', '.join(choices)}", *parts, what=what)
        return value

    def as_index(self, value: object, target: str, *parts: object) -> int:
        """``value`` as an index into the document's top-level array ``target`` (``"nodes"``)."""
        index = self.as_integer(value, *parts)
        if not 0 <= index < self.count(target):
            raise self.dangling(index, target, *parts)
        return index

    def as_numbers(self, value: object, *parts: object, length: int | None = None, what: str | None = None
                   ) -> np.ndarray:
        """``value``, an array of ``length`` finite numbers (any length when None), as ``(length,) float64``; an
        element that is not a finite number is named by its own pointer (``parts`` + its position)."""
        what = what or (f"{length} numbers" if length is not None else "an array of numbers")
        if not isinstance(value, list) or (length is not None and len(value) != length):
            raise self.expected(what, value, *parts)
        return np.array([self.as_number(x, *parts, k) for k, x in enumerate(value)], dtype=np.float64)

    def unknown(self, obj: Mapping, known: Collection[str], *parts: object) -> None:
        """Check the keys of the object at ``parts`` against ``known``: each unknown key a warning
        (:attr:`UNKNOWN_FIELD_WARNING`, ``unknown field 'x' ignored``), or, without a warning code, the first an
        error (:meth:`unknown_field`)."""
        for key in obj:
            if key in known:
                continue
            if self.UNKNOWN_FIELD_WARNING is None:
                raise self.unknown_field(key, known, *parts)
            self.warn(self.UNKNOWN_FIELD_WARNING, f"unknown field {key!r} ignored", *parts, key)

    # ------------------------------------------------------------------------------------------ the document
    def count(self, target: str) -> int:
        """Length of the document's top-level array ``target`` (0 when absent or null)."""
        return len((self.doc or {}).get(target) or [])

    def valid_indices(self, target: str) -> str:
        """The indices ``target`` holds, as messages say them: ``0..2``, or ``none: the file has no nodes``."""
        n = self.count(target)
        return f"0..{n - 1}" if n else f"none: the file has no {target}"


def singular(target: str) -> str:
    """``nodes`` -> ``node``, ``meshes`` -> ``mesh``: how a message names one element of a top-level array."""
    if target.endswith(("shes", "ches", "xes")):
        return target[:-2]
    return target.removesuffix("s")


def _listing(known: Collection[str]) -> str:
    """The known keys in their own order (a set's sorted), comma-separated."""
    return ", ".join(sorted(known) if isinstance(known, (set, frozenset)) else known)
