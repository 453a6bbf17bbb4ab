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
# The package's bytecode, as a non-editable install has it: where PYTHONDONTWRITEBYTECODE is set, every psd process
# otherwise compiles its modules again (0.15 s of each start here). Hash-checked, so an edited module is never run
# from a stale file (Python compares the source's hash; compiling them all takes 0.4 s).
.venv/bin/python -m compileall -q --invalidation-mode checked-hash viewer >/dev/null

# The Khronos glTF-Validator (npm gltf-validator, pinned in tools/gltf_validator/package-lock.json) for the tests
# that check edited files (tests/gltf_validator.py). Optional: without npm, or when the install fails, setup goes
# on and those tests say how to get it.
validator=tools/gltf_validator
if command -v npm >/dev/null 2>&1; then
  vstamp=$validator/node_modules/.installed-$(sha1sum "$validator/package-lock.json" | cut -c1-12)
  if [ ! -e "$vstamp" ]; then
    echo "setup: installing the glTF validator into $validator/node_modules"
    if npm ci --no-audit --no-fund --prefix "$validator" >/dev/null 2>&1; then
      touch "$vstamp"
    else
      echo "setup: warning: npm ci in $validator failed; the glTF validator tests will fail until it installs" >&2
    fi
  fi
else
  echo "setup: npm not found; skipping the glTF validator (tests that need it are skipped without node)" >&2
fi

# three.js for the live runtime (runtimes/three: PoseSpaceDeformer, pinned in its package-lock.json), for its node
# and browser tests (tests/test_three_*.py) and the demo page. Optional like the validator: without npm the tests
# that need node are skipped; with npm but a failed install they fail, saying to run this script.
runtime=runtimes/three
if command -v npm >/dev/null 2>&1; then
  rstamp=$runtime/node_modules/.installed-$(sha1sum "$runtime/package-lock.json" | cut -c1-12)
  if [ ! -e "$rstamp" ]; then
    echo "setup: installing three.js into $runtime/node_modules"
    if npm ci --no-audit --no-fund --prefix "$runtime" >/dev/null 2>&1; then
      touch "$rstamp"
    else
      echo "setup: warning: npm ci in $runtime failed; the three.js runtime tests will fail until it installs" >&2
    fi
  fi
else
  echo "setup: npm not found; skipping three.js (the runtime tests that need node are skipped)" >&2
fi
