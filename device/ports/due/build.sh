#!/usr/bin/env bash
# Builds (and optionally uploads) the Due firmware with arduino-cli.
#
#   bash device/ports/due/build.sh                 # compile only
#   bash device/ports/due/build.sh --upload PORT   # compile and flash
#
# The sketch needs the portable core beside it, and the core is C++17: the
# script stages sketch + core into a build directory (Arduino compiles a
# sketch's src/ folder recursively) and compiles with a C++17-capable
# arm-none-eabi-g++ (see README.md for why the stock Due toolchain cannot).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
device=$(cd "$here/../.." && pwd)
fqbn=arduino:sam:arduino_due_x
stage=${REHAP_DUE_STAGE:-/tmp/rehap-due}
toolchain=${REHAP_DUE_TOOLCHAIN:-/usr/bin/}

command -v arduino-cli >/dev/null || { echo "arduino-cli not found: see device/ports/due/README.md" >&2; exit 2; }

# The envelope header generated from routines' envelope.json, as CMake does.
cmake -S "$device" -B "$stage/cmake" -DBUILD_TESTING=OFF >/dev/null

rm -rf "$stage/rehap_due"
mkdir -p "$stage/rehap_due/src/rehap_core"
cp "$here"/rehap_due/*.ino "$here"/rehap_due/*.h "$here"/rehap_due/*.cpp "$stage/rehap_due/"
(cd "$device/core" && find . \( -name '*.hpp' -o -name '*.cpp' \) -exec cp --parents {} "$stage/rehap_due/src/rehap_core/" \;)
cp "$stage/cmake/generated/envelope.hpp" "$stage/rehap_due/src/rehap_core/"

core_inc="$stage/rehap_due/src/rehap_core"
props=(
  --build-property "compiler.path=$toolchain"
  --build-property "compiler.cpp.extra_flags=-std=gnu++17 -Wdouble-promotion -I$core_inc"
)
arduino-cli compile --fqbn "$fqbn" "${props[@]}" --output-dir "$stage/out" "$stage/rehap_due"

if [ "${1:-}" = "--upload" ]; then
  port=${2:?usage: build.sh --upload /dev/ttyACMx}
  # arduino_due_x is the native USB port: to flash, arduino-cli opens it at
  # 1200 baud on purpose, which ERASES the board and starts the SAM-BA
  # bootloader, then bossac writes the image. That is why nothing else (the
  # gateway, a terminal) may ever open this port at 1200 baud.
  arduino-cli upload --fqbn "$fqbn" --port "$port" --input-dir "$stage/out"
fi
