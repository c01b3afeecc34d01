#!/usr/bin/env bash
# The tracking benchmark (see run.py). Builds rehap-sim if needed.
set -euo pipefail
cd "$(dirname "$0")/../.."
if [ -z "${REHAP_SIM_BIN:-}" ] && [ ! -x build/device/rehap-sim ]; then
  cmake -S device -B build/device -G Ninja -Wno-dev >/dev/null && cmake --build build/device --target rehap-sim >/dev/null
fi
exec .venv/bin/python bench/tracking/run.py "$@"
