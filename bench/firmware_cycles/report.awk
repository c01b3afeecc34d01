# Turns the harness's instruction counts into cycles and CPU share.
# Input: model.txt (the cycle model's CPI per trace: control, locked,
# running_rehap, running_paper), then the harness's qemu.log.
# Environment: CPI / CPI_LOW (the control path's CPI with and without flash
# wait states), USER_CPI / USER_CPI_LOW (set: imposed on every scenario),
# MHZ.
BEGIN {
  cpi = ENVIRON["CPI"] + 0; cpi_lo = ENVIRON["CPI_LOW"] + 0; mhz = ENVIRON["MHZ"] + 0
  user_cpi = ENVIRON["USER_CPI"]; user_cpi_lo = ENVIRON["USER_CPI_LOW"]
  cur_cpi = cpi
  printf "Rehap firmware cost on a Cortex-M3 at %d MHz (no FPU), -Os build\n", mhz
  printf "instructions: QEMU mps2-an385, -icount shift=0 (exact counts)\n"
  printf "cycles = instructions x CPI from the cycle model (flash 4 wait states); the control path's CPI %.2f (%.2f without wait states)\n\n", cpi, cpi_lo
}
function field(name,   i, kv) {
  for (i = 1; i <= NF; i++) { split($i, kv, "="); if (kv[1] == name) return kv[2] }
  return ""
}
/^cycle_model_[a-z_]+ instructions=/ {
  what = $1; sub(/^cycle_model_/, "", what)
  model_cpi[what] = field("cpi_flash_4ws") + 0; model_cpi0[what] = field("cpi_zero_wait") + 0
  printf "cycle model (%s): %s traced instructions, CPI %s with flash wait states, %s without\n", \
    what, field("instructions"), field("cpi_flash_4ws"), field("cpi_zero_wait")
  next
}
/^cycle_model_[a-z_]+ mix:/ { what = $1; sub(/^cycle_model_/, "", what); sub(/^[^:]*: /, ""); printf "  mix (%s): %s\n", what, $0; next }
/^calibration/ {
  printf "calibration: a loop of %s instructions counted as %s\n", field("loop_insns_expected"), field("measured")
}
/^component / {
  if (!shown_components) { printf "\none call (mean over varying inputs):\n"; shown_components = 1 }
  n = field("insns_per_call") + 0
  printf "  %-30s %6d insn  %6.0f cycles  %5.1f us\n", $2, n, n * cpi, n * cpi / mhz
}
/^scenario controller=/ {
  cur_cpi = cpi
  ctrl = field("controller"); comm = field("comm_period_us"); sim = field("simulated_us") + 0
  total = field("total_insns") + 0
  share = 100 * total * cpi / (sim * mhz); share_lo = 100 * total * cpi_lo / (sim * mhz)
  printf "\ncontrol path alone (ControlTasks): controller %s, error task every %s us, comm every %d ms (%.1f s simulated, %s deadline misses)\n", \
    ctrl, field("error_period_us"), comm / 1000, sim / 1e6, field("misses")
  printf "  CPU %.2f %% (%.2f %% without wait states), %.2f M insn/s; goal all tasks <= 10 %%: %s\n", \
    share, share_lo, total / sim, (share <= 10.0) ? "met" : "NOT MET"
  next
}
/^  set=/ {
  set = field("set"); mean = field("mean_insns") + 0; mx = field("max_insns") + 0
  printf "  %-34s x%-6s mean %6d insn, worst %6d insn = %6.1f us\n", set, field("polls"), mean, mx, mx * cur_cpi / mhz
  next
}
/^scenario device / {
  job = field("job"); sim = field("simulated_us") + 0; total = field("total_insns") + 0
  # A variant (job_err150) is priced with its job's traced CPI.
  base = job; sub(/_err[0-9]+$/, "", base)
  c = user_cpi != "" ? user_cpi + 0 : ((base in model_cpi) ? model_cpi[base] : cpi)
  c0 = user_cpi_lo != "" ? user_cpi_lo + 0 : ((base in model_cpi0) ? model_cpi0[base] : cpi_lo)
  cur_cpi = c
  share = 100 * total * c / (sim * mhz)
  mx = field("max_insns") + 0
  printf "\nwhole rehap::device::Device, %s (error task %s us, comm task %s us; %.1f s simulated; %s polls, %s state reports, %s acks, %s segments completed, %s misses, run as intended: %s), CPI %.2f\n", \
    job, field("error_period_us"), field("comm_period_us"), sim / 1e6, field("polls"), field("reports"), field("acks"), \
    field("segments_completed"), field("misses"), field("healthy") == "1" ? "yes" : "NO", c
  printf "  CPU %.2f %% (%.2f %% without wait states), %.2f M insn/s; worst poll %d insn = %.1f us; goal all tasks <= 10 %%: %s\n", \
    share, 100 * total * c0 / (sim * mhz), total / sim, mx, mx * c / mhz, (share <= 10.0) ? "met" : "NOT MET"
  summary[++nsum] = sprintf("  %-22s error task %5s us  %6.2f %% CPU  worst poll %6d insn = %6.1f us", job, field("error_period_us"), share, mx, mx * c / mhz)
  next
}
END {
  if (nsum > 0) {
    printf "\nsummary, whole Device at %d MHz (CPU share over the run; worst single poll):\n", mhz
    for (i = 1; i <= nsum; i++) print summary[i]
  }
}
