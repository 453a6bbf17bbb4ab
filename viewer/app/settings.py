"""Settings remembered between runs: window size, last file, display choices.

One JSON file, ``$XDG_CONFIG_HOME/psd-viewer/settings.json`` (``~/.config/psd-viewer/`` when the variable is unset),
written atomically (``viewer.io.atomic``). A missing, unreadable or malformed file means defaults, with a warning in
the log: the viewer never refuses to start because of its own settings.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from pathlib import Path

from viewer.io.atomic import write_bytes_atomic

log = logging.getLogger("psd.viewer")

APP_FOLDER = "psd-viewer"
FILE_NAME = "settings.json"
MIN_WINDOW = (640, 480)  # smaller windows leave no room for the panels
MAX_WINDOW = (16384, 16384)
RECENT_FILES = 8


@dataclasses.dataclass
class Settings:
    """What is remembered. Unknown keys in the file are ignored; wrong types fall back to the default."""

    window_size: tuple[int, int] = (1280, 800)
    last_file: str | None = None
    recent_files: list[str] = dataclasses.field(default_factory=list)
    lighting: str = "studio"
    background: tuple[float, float, float] = (0.16, 0.17, 0.20)

    def remember_file(self, path: str) -> None:
        path = os.path.abspath(path)
        self.last_file = path
        self.recent_files = [path] + [p for p in self.recent_files if p != path][: RECENT_FILES - 1]


def config_dir() -> Path:
    """``$XDG_CONFIG_HOME/psd-viewer`` (``~/.config/psd-viewer`` when unset or not absolute, per the XDG spec)."""
    base = os.environ.get("XDG_CONFIG_HOME", "")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".config"
    return root / APP_FOLDER


def settings_path() -> Path:
    return config_dir() / FILE_NAME


def _size(value, default):
    if (isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                     for v in value)):
        return (min(max(value[0], MIN_WINDOW[0]), MAX_WINDOW[0]), min(max(value[1], MIN_WINDOW[1]), MAX_WINDOW[1]))
    return default


def _color(value, default):
    if (isinstance(value, (list, tuple)) and len(value) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= 1.0 for v in value)):
        return tuple(float(v) for v in value)
    return default


def load_settings(path: Path | None = None) -> Settings:
    """Read the settings file; defaults (and a logged warning) when it is missing or malformed."""
    path = Path(path) if path is not None else settings_path()
    defaults = Settings()
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return defaults
    except (OSError, ValueError, UnicodeDecodeError) as e:
        log.warning("ignoring the viewer settings %s: %s", path, e)
        return defaults
    if not isinstance(raw, dict):
        log.warning("ignoring the viewer settings %s: expected a JSON object", path)
        return defaults
    last = raw.get("last_file")
    recent = raw.get("recent_files")
    return Settings(
        window_size=_size(raw.get("window_size"), defaults.window_size),
        last_file=last if isinstance(last, str) else None,
        recent_files=[p for p in recent if isinstance(p, str)][:RECENT_FILES] if isinstance(recent, list) else [],
        lighting=raw["lighting"] if isinstance(raw.get("lighting"), str) else defaults.lighting,
        background=_color(raw.get("background"), defaults.background),
    )


def save_settings(settings: Settings, path: Path | None = None) -> None:
    """Write the settings atomically; a failure is logged, never raised (the session's work is not at stake)."""
    path = Path(path) if path is not None else settings_path()
    data = dataclasses.asdict(settings)
    data["window_size"] = list(settings.window_size)
    data["background"] = list(settings.background)
    try:
        write_bytes_atomic(path, (json.dumps(data, indent=2) + "\n").encode("utf-8"))
    except OSError as e:
        log.warning("could not save the viewer settings to %s: %s", path, e)
