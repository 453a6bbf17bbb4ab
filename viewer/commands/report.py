"""What a command tells its user besides its result: warnings, once each, after it has succeeded.

``warn(text)`` collects; :func:`flush` prints them as ``psd: warning: ...`` lines on stderr when the command has
succeeded (a failing command prints its one error line and nothing else). :func:`report_result` is the one report
of a deformed result (``Rig.result_warnings``: the solve's warnings and the result check).
"""

from __future__ import annotations

import sys

_said: list[str] = []


def warn(text: str) -> None:
    """A warning for this run: one line ``psd: warning: ...`` on stderr, once whatever repeats it."""
    if text not in _said:
        _said.append(text)


def flush() -> None:
    """Print the warnings collected so far, and forget them."""
    for text in _said:
        print(f"psd: warning: {text}", file=sys.stderr, flush=True)
    _said.clear()


def forget() -> None:
    """Drop the warnings collected so far (a new command starts; a failed one says only its error)."""
    _said.clear()


def report_result(rig, request: dict, positions) -> None:
    """Warn about a deformed result (raises :class:`~viewer.errors.PsdError` when a vertex is not finite)."""
    for text in rig.result_warnings(positions, **request):
        warn(text)
