#!/usr/bin/env bash
# The main job: set up, then open the viewer on the bundled arm rig (or the rig given as arguments).
# Where there is no display, `psd view` says so and renders a contact sheet to out/ instead.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/psd view "$@"
