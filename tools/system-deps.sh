#!/usr/bin/env bash
# The Debian packages Rehap builds and tests with, installed if missing.
# `make` runs it before anything else (so `make run` / `make test` work on
# a fresh Debian machine) and .ci/run does too. Without apt-get, or without
# root or sudo, it names what is missing and stops.
set -euo pipefail
packages=(
  cmake ninja-build g++ make python3-venv            # build and venv
  libgtest-dev googletest nlohmann-json3-dev         # C++ tests, JSON in rehap-sim
  gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib qemu-system-arm  # firmware-check, bench
  iproute2 util-linux                                # tools/loopback-only (ip, unshare)
  faketime                                           # tests/faults: the wall-clock step (libfaketime)
)
# Extra packages by flag: .ci/run sets REHAP_EXTRA_PACKAGES=chromium so CI always has the
# browser the console's tests drive (tests/console/); without it `make test` skips them, saying so.
[ "${REHAP_EXTRA_PACKAGES:-}" ] && read -r -a extra <<< "$REHAP_EXTRA_PACKAGES" && packages+=("${extra[@]}")

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0

sudo=""
if [ "$(id -u)" != 0 ]; then
  if command -v sudo >/dev/null && sudo -n true 2>/dev/null; then sudo="sudo"; else
    echo "system-deps: missing Debian packages: ${missing[*]}" >&2
    echo "system-deps: install them (sudo apt-get install ${missing[*]}) and run make again" >&2
    exit 1
  fi
fi
if ! command -v apt-get >/dev/null; then
  echo "system-deps: missing ${missing[*]} and no apt-get here: install them by hand" >&2
  exit 1
fi
echo "system-deps: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
