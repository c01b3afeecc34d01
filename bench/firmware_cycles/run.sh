#!/usr/bin/env bash
# Measures the CPU cost of the firmware's control tasks and of the whole
# Device (LOCKED, RUNNING "rehap", RUNNING "paper") on a Cortex-M3.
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
# of the control path per controller, traces 2-4 300 ms of the whole Device
# in each job (LOCKED, RUNNING rehap, RUNNING paper). REHAP_BENCH_PROFILE=1
# (with REHAP_BENCH_DIR) also writes a per-function profile of each trace.
# Each trace is a few hundred MB; it is deleted as soon as it is priced.
model() {  # $1 = trace mode, $2 = output name
  "$CXX" "${CXXFLAGS[@]}" -DREHAP_CYCLES_TRACE="$1" -c "$here/cycles_main.cpp" -o "$out/obj/trace$1.o"
  "$CXX" "${CPU[@]}" -Os --specs=nano.specs --specs=nosys.specs -nostartfiles -Wl,--gc-sections \
    -L"$device/ports/bench" -T"$here/mps2_an385.ld" \
    "$out/obj/startup.o" "$out/obj/trace$1.o" "${objects[@]}" -o "$out/trace$1.elf"
  timeout 600 qemu-system-arm -M mps2-an385 -cpu cortex-m3 -nographic -monitor none -serial none \
    -singlestep -d exec,nochain -D "$out/trace.log" -semihosting-config enable=on,target=native \
    -kernel "$out/trace$1.elf" >"$out/trace.out" 2>&1 || { cat "$out/trace.out" >&2; exit 1; }
  python3 "$here/cycle_model.py" "$out/trace$1.elf" "$out/trace.log" ${REHAP_BENCH_PROFILE:+--profile "$out/profile_$2.txt"} \
    | sed "s/^cycle_model/cycle_model_$2/" >>"$out/model.txt"
  rm -f "$out/trace.log"
}
: >"$out/model.txt"
model 1 control
if grep -q '^scenario device ' "$out/qemu.log"; then
  model 2 locked
  model 3 running_rehap
  model 4 running_paper
fi
model_cpi=$(sed -n 's/^cycle_model_control .*cpi_flash_4ws=\([0-9.]*\).*/\1/p' "$out/model.txt")
model_cpi0=$(sed -n 's/^cycle_model_control .*cpi_zero_wait=\([0-9.]*\).*/\1/p' "$out/model.txt")

# The whole Device's scenarios must have run as intended (still in the job's
# state, no fault, no rejection, no deadline miss): a figure from a run that
# went wrong measures the wrong code.
if grep -q '^selfcheck .* mismatches=[1-9]' "$out/qemu.log"; then
  grep '^selfcheck' "$out/qemu.log" >&2
  echo "firmware_cycles: the executor's pair evaluation differs from Move::sample" >&2; exit 1
fi
# The default configuration's scenarios gate the run; a variant (the paper's
# 150 us error task) that went wrong is left out of the table and named.
if grep '^scenario device ' "$out/qemu.log" | grep -v '_err150 ' | grep -q 'healthy=0'; then
  grep '^scenario device ' "$out/qemu.log" >&2
  echo "firmware_cycles: a Device scenario did not run as intended" >&2; exit 1
fi
for job in $(sed -n 's/^scenario device job=\([a-z_0-9]*\) .*healthy=0.*/\1/p' "$out/qemu.log"); do
  echo "firmware_cycles: variant $job did not run as intended (see its scenario line); not reported" >&2
  grep "^scenario device job=$job " "$out/qemu.log" >&2
  sed -i "/job=$job /d" "$out/qemu.log"
done

# A CPI given in the environment replaces the model's for every scenario.
user_cpi=${CPI:-}
user_cpi0=${CPI_LOW:-}
CPI=${user_cpi:-$model_cpi} CPI_LOW=${user_cpi0:-$model_cpi0} USER_CPI=$user_cpi USER_CPI_LOW=$user_cpi0 \
  MHZ=${MHZ:-84} \
  awk -f "$here/report.awk" "$out/model.txt" "$out/qemu.log"
