#!/usr/bin/env bash
# Target build check of the portable core (DESIGN §4).
#
# Compiles every device/core/**/*.cpp for the Arduino Due's Cortex-M3 with
# arm-none-eabi-g++, links them with a minimal main that instantiates the
# core (device/ports/bench/check_main.cpp) into a SAM3X8E image, prints its
# flash and RAM use, and fails if any core object or the image uses a
# double-precision soft-float routine (the M3 has no FPU; double costs
# several times float) or a double libm function, or if the compiler finds
# an implicit float -> double promotion (-Werror=double-promotion).
#
# Usage (from anywhere): bash device/tools/firmware-check.sh [-v]
#   -v  also list each object's size
# REHAP_FWCHECK_NO_DEVICE=1 leaves rehap::device::Device out of the image
# (every core object is still compiled and checked), to tell a problem in
# the device wiring from one in the rest of the core.
# Exit 0 clean, 1 on a double routine or a build failure, 2 if the
# toolchain is missing. Build products go to a temp dir (REHAP_FWCHECK_DIR
# to keep them).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
device=$(cd "$here/.." && pwd)
repo=$(cd "$device/.." && pwd)
verbose=0
[ "${1:-}" = "-v" ] && verbose=1

for tool in arm-none-eabi-g++ arm-none-eabi-nm arm-none-eabi-size cmake; do
  command -v "$tool" >/dev/null || { echo "firmware-check: $tool not found (apt install gcc-arm-none-eabi libnewlib-arm-none-eabi)" >&2; exit 2; }
done

out=${REHAP_FWCHECK_DIR:-$(mktemp -d /tmp/rehap-fwcheck.XXXXXX)}
mkdir -p "$out/obj"
[ -n "${REHAP_FWCHECK_DIR:-}" ] || trap 'rm -rf "$out"' EXIT

# The generated envelope header, made by the same CMake code as the host
# build (one source of truth: routines/src/rehap_routines/envelope.json).
cmake -S "$device" -B "$out/cmake" -DBUILD_TESTING=OFF >"$out/cmake.log" 2>&1 || {
  cat "$out/cmake.log" >&2; echo "firmware-check: cmake configure failed" >&2; exit 1; }
generated="$out/cmake/generated"

CXX=arm-none-eabi-g++
CPU=(-mcpu=cortex-m3 -mthumb)
CXXFLAGS=("${CPU[@]}" -Os -std=c++17 -fno-exceptions -fno-rtti -ffunction-sections -fdata-sections
  -fno-threadsafe-statics -Wall -Wextra -Wdouble-promotion -Werror=double-promotion -Wno-psabi
  -I"$device/core" -I"$generated" -I"$device/ports/bench")

# Double-precision soft-float entry points (ARM RTABI and libgcc names) and
# double libm functions. A float function (sinf, ...) does not match.
DOUBLE_RE='^(__aeabi_d[a-z0-9]+|__aeabi_[a-z0-9]+2d|__aeabi_f2d|__aeabi_d2[a-z0-9]+|__(add|sub|mul|div|neg)df3|__(eq|ne|lt|le|gt|ge|unord|cmp)df2|__extendsfdf2|__truncdfsf2|__fix(uns)?df[sd]i|__float(un)?[sdt]idf|(sin|cos|tan|asin|acos|atan|atan2|sinh|cosh|tanh|exp|exp2|log|log2|log10|pow|sqrt|cbrt|floor|ceil|round|lround|trunc|fmod|fabs|hypot|ldexp|frexp|modf)|__ieee754_[a-z0-9]+[^f]|strtod|atof)$'

status=0
mapfile -t sources < <(cd "$device" && find core -name '*.cpp' | sort)
if [ ${#sources[@]} -eq 0 ]; then echo "firmware-check: no core sources" >&2; exit 1; fi

objects=()
for src in "${sources[@]}"; do
  obj="$out/obj/${src//\//_}.o"
  if ! "$CXX" "${CXXFLAGS[@]}" -c "$device/$src" -o "$obj" 2>"$out/cc.log"; then
    cat "$out/cc.log" >&2
    echo "firmware-check: FAIL compiling $src" >&2
    status=1
    continue
  fi
  if grep -q 'warning' "$out/cc.log"; then cat "$out/cc.log" >&2; fi
  objects+=("$obj")
  bad=$(arm-none-eabi-nm -u "$obj" | awk '{print $NF}' | grep -E "$DOUBLE_RE" || true)
  if [ -n "$bad" ]; then
    echo "firmware-check: FAIL $src uses double precision: $(echo $bad)" >&2
    status=1
  fi
done

# The image: core objects + start-up + the check main, SAM3X8E memory map.
main_flags=()
[ "${REHAP_FWCHECK_NO_DEVICE:-0}" = 1 ] && main_flags+=(-DREHAP_CHECK_NO_DEVICE)
for extra in startup check_main; do
  "$CXX" "${CXXFLAGS[@]}" "${main_flags[@]}" -c "$device/ports/bench/$extra.cpp" -o "$out/obj/bench_$extra.o"
done
image="$out/rehap-core-sam3x8e.elf"
if ! "$CXX" "${CPU[@]}" -Os --specs=nano.specs --specs=nosys.specs -nostartfiles \
    -Wl,--gc-sections -Wl,-Map="$out/image.map" \
    -L"$device/ports/bench" -T"$device/ports/bench/sam3x8e.ld" \
    "$out/obj/bench_startup.o" "$out/obj/bench_check_main.o" "${objects[@]}" -o "$image" 2>"$out/ld.log"; then
  cat "$out/ld.log" >&2
  echo "firmware-check: FAIL linking the image" >&2
  exit 1
fi

# In the image the routines are defined (linked in from libgcc/libm), so
# look at every symbol, not only the undefined ones.
bad=$(arm-none-eabi-nm "$image" | awk '{print $NF}' | grep -E "$DOUBLE_RE" || true)
if [ -n "$bad" ]; then
  echo "firmware-check: FAIL the image links double precision: $(echo $bad)" >&2
  status=1
fi
bad=$(arm-none-eabi-nm -u "$image" | awk '{print $NF}' || true)
if [ -n "$bad" ]; then
  echo "firmware-check: FAIL unresolved symbols in the image: $(echo $bad)" >&2
  status=1
fi

read -r text data bss _ < <(arm-none-eabi-size "$image" | awk 'NR==2 {print $1, $2, $3}')
flash=$((text + data))
ram=$((data + bss))
printf 'firmware-check: %d core sources, arm-none-eabi-g++ %s -mcpu=cortex-m3 -mthumb -Os\n' \
  "${#sources[@]}" "$("$CXX" -dumpversion)"
printf 'firmware-check: image flash %d bytes (text %d + data %d) of 524288 (%.1f %%)\n' \
  "$flash" "$text" "$data" "$(awk "BEGIN{print 100*$flash/524288}")"
printf 'firmware-check: image RAM   %d bytes (data %d + bss %d) of 98304 (%.1f %%), stack not included\n' \
  "$ram" "$data" "$bss" "$(awk "BEGIN{print 100*$ram/98304}")"
if [ "$verbose" = 1 ]; then
  arm-none-eabi-size "${objects[@]}" | sed "s|$out/obj/||"
fi
if [ "$status" = 0 ]; then
  echo "firmware-check: OK, no double-precision soft-float in the core or the image"
fi
exit "$status"
