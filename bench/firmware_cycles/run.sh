#!/usr/bin/env bash
# Measures the CPU cost of the firmware's control tasks on a Cortex-M3.
# See README.md for the method and its limits. Usage:
#   bash bench/firmware_cycles/run.sh            # build, run, print figures
#   CPI=2.0 bash bench/firmware_cycles/run.sh    # impose a CPI instead of the model's
# Needs arm-none-eabi-g++ and qemu-system-arm; prints "skipped" and exits 0
# without them only when REHAP_BENCH_OPTIONAL=1.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/../.." && pwd)
device="$repo/device"
out=${REHAP_BENCH_DIR:-$(mktemp -d /tmp/rehap-cycles.XXXXXX)}
[ -n "${REHAP_BENCH_DIR:-}" ] || trap 'rm -rf "$out"' EXIT
mkdir -p "$out/obj"

for tool in arm-none-eabi-g++ qemu-system-arm cmake; do
  if ! command -v "$tool" >/dev/null; then
    if [ "${REHAP_BENCH_OPTIONAL:-0}" = 1 ]; then echo "firmware_cycles: skipped ($tool not found)"; exit 0; fi
    echo "firmware_cycles: $tool not found" >&2; exit 2
  fi
done

cmake -S "$device" -B "$out/cmake" -DBUILD_TESTING=OFF >"$out/cmake.log" 2>&1 || { cat "$out/cmake.log" >&2; exit 1; }

# The same flags as device/tools/firmware-check.sh (and close to the
# Arduino build's -Os): what is measured is what the Due would run.
CXX=arm-none-eabi-g++
CPU=(-mcpu=cortex-m3 -mthumb)
CXXFLAGS=("${CPU[@]}" -Os -std=c++17 -fno-exceptions -fno-rtti -ffunction-sections -fdata-sections
  -fno-threadsafe-statics -Wno-psabi -I"$device/core" -I"$out/cmake/generated" -I"$device/ports/bench")
[ "${REHAP_BENCH_NO_DEVICE:-0}" = 1 ] && CXXFLAGS+=(-DREHAP_BENCH_NO_DEVICE)

objects=()
while IFS= read -r src; do
  obj="$out/obj/${src//\//_}.o"
  "$CXX" "${CXXFLAGS[@]}" -c "$device/$src" -o "$obj"
  objects+=("$obj")
done < <(cd "$device" && find core -name '*.cpp' | sort)
"$CXX" "${CXXFLAGS[@]}" -c "$device/ports/bench/startup.cpp" -o "$out/obj/startup.o"
"$CXX" "${CXXFLAGS[@]}" -c "$here/cycles_main.cpp" -o "$out/obj/cycles_main.o"
"$CXX" "${CPU[@]}" -Os --specs=nano.specs --specs=nosys.specs -nostartfiles -Wl,--gc-sections \
  -L"$device/ports/bench" -T"$here/mps2_an385.ld" \
  "$out/obj/startup.o" "$out/obj/cycles_main.o" "${objects[@]}" -o "$out/cycles.elf"

# -icount shift=0: 1 ns of virtual time per instruction, deterministic.
timeout 600 qemu-system-arm -M mps2-an385 -cpu cortex-m3 -nographic -monitor none -serial none \
  -icount shift=0,align=off,sleep=off -semihosting-config enable=on,target=native \
  -kernel "$out/cycles.elf" >"$out/qemu.log" 2>&1 || { cat "$out/qemu.log" >&2; echo "firmware_cycles: qemu failed" >&2; exit 1; }

grep -q '^done' "$out/qemu.log" || { cat "$out/qemu.log" >&2; echo "firmware_cycles: incomplete run" >&2; exit 1; }

# Cycles per instruction: replay the polls one instruction at a time and
# price them with the Cortex-M3 timings (cycle_model.py): trace 1 is 100 ms
# of the control path per controller, trace 2 300 ms of the whole Device.
# Each trace is a few hundred MB; it is deleted as soon as it is priced.
model() {  # $1 = trace mode, $2 = output name
  "$CXX" "${CXXFLAGS[@]}" -DREHAP_CYCLES_TRACE="$1" -c "$here/cycles_main.cpp" -o "$out/obj/trace$1.o"
  "$CXX" "${CPU[@]}" -Os --specs=nano.specs --specs=nosys.specs -nostartfiles -Wl,--gc-sections \
    -L"$device/ports/bench" -T"$here/mps2_an385.ld" \
    "$out/obj/startup.o" "$out/obj/trace$1.o" "${objects[@]}" -o "$out/trace$1.elf"
  timeout 600 qemu-system-arm -M mps2-an385 -cpu cortex-m3 -nographic -monitor none -serial none \
    -singlestep -d exec,nochain -D "$out/trace.log" -semihosting-config enable=on,target=native \
    -kernel "$out/trace$1.elf" >"$out/trace.out" 2>&1 || { cat "$out/trace.out" >&2; exit 1; }
  python3 "$here/cycle_model.py" "$out/trace$1.elf" "$out/trace.log" | sed "s/^cycle_model/cycle_model_$2/" >>"$out/model.txt"
  rm -f "$out/trace.log"
}
: >"$out/model.txt"
model 1 control
grep -q '^scenario device_locked' "$out/qemu.log" && model 2 device
model_cpi=$(sed -n 's/^cycle_model_control .*cpi_flash_4ws=\([0-9.]*\).*/\1/p' "$out/model.txt")
model_cpi0=$(sed -n 's/^cycle_model_control .*cpi_zero_wait=\([0-9.]*\).*/\1/p' "$out/model.txt")
device_cpi=$(sed -n 's/^cycle_model_device .*cpi_flash_4ws=\([0-9.]*\).*/\1/p' "$out/model.txt")
device_cpi0=$(sed -n 's/^cycle_model_device .*cpi_zero_wait=\([0-9.]*\).*/\1/p' "$out/model.txt")

# A CPI given in the environment replaces the model's for every scenario.
user_cpi=${CPI:-}
user_cpi0=${CPI_LOW:-}
CPI=${user_cpi:-$model_cpi} CPI_LOW=${user_cpi0:-$model_cpi0} \
  DEVICE_CPI=${user_cpi:-${device_cpi:-$model_cpi}} DEVICE_CPI_LOW=${user_cpi0:-${device_cpi0:-$model_cpi0}} \
  MHZ=${MHZ:-84} \
  awk -f "$here/report.awk" "$out/model.txt" "$out/qemu.log"
