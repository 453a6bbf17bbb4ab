"""The authoring commands: ``psd joints``, ``axis``, ``example``, ``mirror``, ``tune`` (docs/authoring.md). Each
module parses its command line and prints; the edits themselves are ``viewer.authoring``'s, which the viewer's
Sculpt section calls too."""
