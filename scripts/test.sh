#!/usr/bin/env bash
# Set up, then run the tests (headless GL through EGL; window tests under Xvfb).
#   bash scripts/test.sh           the whole suite (what CI runs)
#   bash scripts/test.sh --quick   the fast lane: everything not marked slow (fuzz, bench, subprocess end-to-end,
#                                  workflow scripts), on every core; about a minute on 2 cores
# Further arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# Blender (bpy), installed by setup.sh in a virtual environment of its own, for tests/test_blender_roundtrip.py
if [ -z "${PSD_BPY_PYTHON:-}" ] && [ -x .venv-bpy/bin/python ]; then
  export PSD_BPY_PYTHON="$PWD/.venv-bpy/bin/python"
fi
args=()
if [ "${1:-}" = "--quick" ]; then
  shift
  workers=$(nproc 2>/dev/null || echo 1)
  args=(-m "not slow")
  [ "$workers" -gt 1 ] && args+=(-n "$workers")
fi
if [ -z "${DISPLAY:-}" ] && command -v xvfb-run >/dev/null 2>&1; then
  exec xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python -m pytest -q "${args[@]}" "$@"
fi
exec .venv/bin/python -m pytest -q "${args[@]}" "$@"
