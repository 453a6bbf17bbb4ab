"""The user-facing modes: one vocabulary for the command line, captions, the viewer's menu and the rig.

A mode is what a user picks (``--mode``, the viewer's mode selector, a caption); its *kind* is what the deformation
evaluates (``ssd``, ``blend`` or ``psd``: ``viewer.core.rig``), and its solver overrides say which pose-space
method it is. ``psd`` is the pose-space deformation with the rig's own solver settings (the file's, or the command
line's ``--method``/``--weighted``); ``wpsd`` and ``shepard`` force weighted PSD or Shepard. The viewer's menu
starts its ``psd`` entry from plain RBF, so its three pose-space entries differ.
"""

from __future__ import annotations

import dataclasses

#: What the deformation evaluates (``Rig.static_inputs`` / ``Rig.frame_inputs`` kinds).
DEFORM_KINDS = ("ssd", "blend", "psd")


@dataclasses.dataclass(frozen=True)
class Mode:
    """One user-facing mode.

    key : the name on the command line and in files (``psd``)
    label : what the viewer's menu says (``SSD (skinning only)``)
    caption : the short form in picture captions and overlays (``SSD``)
    kind : one of :data:`DEFORM_KINDS`
    overrides : solver settings the mode forces, as ``((name, value), ...)``
    """

    key: str
    label: str
    caption: str
    kind: str
    overrides: tuple[tuple[str, object], ...] = ()


MODES: dict[str, Mode] = {m.key: m for m in (
    Mode("ssd", "SSD (skinning only)", "SSD", "ssd"),
    Mode("psd", "PSD", "PSD", "psd"),
    Mode("wpsd", "Weighted PSD", "WPSD", "psd", (("method", "rbf"), ("weighted", True))),
    Mode("shepard", "Shepard", "Shepard", "psd", (("method", "shepard"),)),
    Mode("blend", "Shape interpolation (keys)", "blend", "blend"),
)}


#: The modes a picture can put beside the requested one (``psd render --compare``, a manifest's ``compare``): skinning
#: alone, and the morph targets blended as keys.
COMPARE_MODES: tuple[str, ...] = ("ssd", "blend")


def mode_of_settings(settings) -> str:
    """The psd-family mode a solver setting is: ``shepard``, ``wpsd`` or ``psd``."""
    if settings.method == "shepard":
        return "shepard"
    return "wpsd" if settings.weighted else "psd"


def caption(mode: str, settings=None) -> str:
    """The caption of a mode key; ``psd`` with ``settings`` says which pose-space method it is."""
    if mode == "psd" and settings is not None:
        mode = mode_of_settings(settings)
    return MODES[mode].caption if mode in MODES else mode
