# Turns the harness's instruction counts into cycles and CPU share.
# Environment: CPI (the estimate: the cycle model with the Due's flash wait
# states), CPI_LOW (the model without wait states), MHZ.
BEGIN {
  cpi = ENVIRON["CPI"] + 0; cpi_lo = ENVIRON["CPI_LOW"] + 0; mhz = ENVIRON["MHZ"] + 0
  dcpi = ENVIRON["DEVICE_CPI"] + 0; dcpi_lo = ENVIRON["DEVICE_CPI_LOW"] + 0
  printf "Rehap firmware control cost on a Cortex-M3 at %d MHz (no FPU), -Os build\n", mhz
  printf "instructions: QEMU mps2-an385, -icount shift=0 (exact counts)\n"
  printf "cycles = instructions x CPI, CPI %.2f (model, flash 4 wait states); %.2f without wait states\n\n", cpi, cpi_lo
}
function field(name,   i, kv) {
  for (i = 1; i <= NF; i++) { split($i, kv, "="); if (kv[1] == name) return kv[2] }
  return ""
}
/^cycle_model_[a-z]+ instructions=/ {
  what = $1; sub(/^cycle_model_/, "", what)
  printf "cycle model (%s): %s traced instructions, CPI %s with flash wait states, %s without\n", \
    what, field("instructions"), field("cpi_flash_4ws"), field("cpi_zero_wait")
  next
}
/^cycle_model_[a-z]+ mix:/ { what = $1; sub(/^cycle_model_/, "", what); sub(/^[^:]*: /, ""); printf "  mix (%s): %s\n", what, $0; next }
/^calibration/ {
  printf "calibration: a loop of %s instructions counted as %s\n", field("loop_insns_expected"), field("measured")
}
/^component / {
  if (!shown_components) { printf "\none call (mean over varying inputs):\n"; shown_components = 1 }
  n = field("insns_per_call") + 0
  printf "  %-30s %6d insn  %6.0f cycles  %5.1f us\n", $2, n, n * cpi, n * cpi / mhz
}
/^scenario controller=/ {
  ctrl = field("controller"); comm = field("comm_period_us"); sim = field("simulated_us") + 0
  total = field("total_insns") + 0
  share = 100 * total * cpi / (sim * mhz); share_lo = 100 * total * cpi_lo / (sim * mhz)
  printf "\ncontroller %s, error task every %s us, comm every %d ms (%.1f s simulated, %s deadline misses)\n", \
    ctrl, field("error_period_us"), comm / 1000, sim / 1e6, field("misses")
  printf "  CPU %.2f %% (%.2f %% without wait states), %.2f M insn/s; goal all tasks <= 10 %%: %s\n", \
    share, share_lo, total / sim, (share <= 10.0) ? "met" : "NOT MET"
  next
}
/^  set=/ {
  set = field("set"); mean = field("mean_insns") + 0; mx = field("max_insns") + 0
  printf "  %-34s x%-6s mean %6d insn, worst %6d insn = %6.1f us\n", set, field("polls"), mean, mx, mx * cpi / mhz
  next
}
/^scenario device_locked/ {
  sim = field("simulated_us") + 0; total = field("total_insns") + 0
  printf "\nwhole rehap::device::Device as booted (LOCKED, no job: reports, heartbeat, error task, supervisor), CPI %.2f\n", dcpi
  printf "  CPU %.2f %% (%.2f %% without wait states), %.2f M insn/s; worst poll %d insn = %.1f us; %s misses\n", \
    100 * total * dcpi / (sim * mhz), 100 * total * dcpi_lo / (sim * mhz), total / sim, field("max_insns"), \
    field("max_insns") * dcpi / mhz, field("misses")
}
