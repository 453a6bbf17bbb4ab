#!/usr/bin/env bash
# Set up everything the project needs on a fresh Debian machine: system GL/X packages (when root and missing)
# and a virtual environment in .venv with the package installed (editable) plus the test tools.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

need_pkgs=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have_lib libEGL.so.1 || need_pkgs+=(libegl1)
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || [ -e /usr/lib/aarch64-linux-gnu/dri/swrast_dri.so ] \
  || need_pkgs+=(libgl1-mesa-dri libegl-mesa0)
have_lib libGL.so.1 || need_pkgs+=(libgl1)
command -v xvfb-run >/dev/null 2>&1 || need_pkgs+=(xvfb xauth)
# node for the Khronos glTF-Validator and three.js (tests/gltf_validator.py, tests/test_three_*.py); headless
# Chromium for the three.js demo page's browser test (tests/test_three_browser.py)
command -v npm >/dev/null 2>&1 || need_pkgs+=(nodejs npm)
command -v chromium >/dev/null 2>&1 || need_pkgs+=(chromium)
if [ ${#need_pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing Debian packages: ${need_pkgs[*]}"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_pkgs[@]}" >/dev/null
  else
    echo "setup: missing Debian packages (${need_pkgs[*]}); run as root or install them" >&2
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -e "$stamp" ]; then
  echo "setup: installing the package and its dependencies into .venv"
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e '.[test]'
  touch "$stamp"
fi
# The package's bytecode, as a non-editable install has it (docs/performance.md trap 10): where
# PYTHONDONTWRITEBYTECODE is set, every psd process otherwise compiles its modules again (0.15 s of each start
# here). Hash-checked, so an edited module is never run from a stale file (Python compares the source's hash;
# compiling them all takes 0.4 s).
.venv/bin/python -m compileall -q --invalidation-mode checked-hash viewer >/dev/null

# npm packages pinned by their package-lock.json, each in its own folder: the Khronos glTF-Validator
# (tools/gltf_validator, npm gltf-validator) for the tests that check written files (tests/gltf_validator.py), and
# three.js (runtimes/three: the live runtime PoseSpaceDeformer, its node and browser tests, the demo page).
# Optional: without npm the tests that need node are skipped; with npm but a failed install they fail, saying to
# run this script.
npm_install() {  # FOLDER WHAT
  local folder=$1 what=$2 stamp
  if ! command -v npm >/dev/null 2>&1; then
    echo "setup: npm not found; skipping $what (the tests that need it are skipped without node)" >&2
    return
  fi
  stamp=$folder/node_modules/.installed-$(sha1sum "$folder/package-lock.json" | cut -c1-12)
  [ -e "$stamp" ] && return
  echo "setup: installing $what into $folder/node_modules"
  if npm ci --no-audit --no-fund --prefix "$folder" >/dev/null 2>&1; then
    touch "$stamp"
  else
    echo "setup: warning: npm ci in $folder failed; the $what tests will fail until it installs" >&2
  fi
}
npm_install tools/gltf_validator "the glTF validator"
npm_install runtimes/three "three.js"

# Blender as a Python module (bpy, pinned) in a virtual environment of its own (it pins its own numpy), for the
# Blender round trip (tests/test_blender_roundtrip.py finds it through PSD_BPY_PYTHON, which scripts/test.sh sets).
# About 1 GB: PSD_SKIP_BLENDER=1 skips it; bpy 5.0 is built for Python 3.11 only. Without it the tests are skipped
# and say so.
BPY_VERSION=5.0.1
if [ -n "${PSD_SKIP_BLENDER:-}" ]; then
  echo "setup: PSD_SKIP_BLENDER is set; skipping Blender (bpy)" >&2
elif ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "setup: bpy $BPY_VERSION needs Python 3.11 ($PY is not); skipping Blender (its tests are skipped)" >&2
elif [ ! -e ".venv-bpy/.installed-$BPY_VERSION" ]; then
  echo "setup: installing Blender as a Python module (bpy $BPY_VERSION, about 1 GB) into .venv-bpy"
  if { [ -x .venv-bpy/bin/python ] || "$PY" -m venv .venv-bpy; } \
      && .venv-bpy/bin/python -m pip install -q "bpy==$BPY_VERSION" >/dev/null; then
    touch ".venv-bpy/.installed-$BPY_VERSION"
  else
    echo "setup: warning: installing bpy failed; the Blender round-trip tests are skipped until it installs" >&2
  fi
fi
