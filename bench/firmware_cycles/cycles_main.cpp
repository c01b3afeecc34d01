// Instruction counts of the control tasks on a Cortex-M3 (QEMU mps2-an385).
//
// QEMU runs with -icount shift=0: virtual time advances exactly 1 ns per
// executed instruction. The board's CMSDK APB timer 0 counts that virtual
// time at 25 MHz, so one timer tick is 40 instructions. Each measurement
// reads the timer before and after and converts; the harness calibrates the
// read overhead and checks the 40-per-tick ratio on a loop of known length.
//
// The control core (device/ports/bench/control_tasks.hpp) runs on a fake
// clock that jumps from one release to the next, so only task work and
// scheduler overhead are counted, never idle polling. Every poll() is
// measured and classified by the set of tasks it ran. A tiny plant model
// (outside the measured window) moves the encoders so the controllers see
// real errors. The whole Device runs the same way in its three jobs
// (device/ports/bench/device_scenario.hpp: LOCKED; RUNNING "rehap" and
// "paper" with a simulated host and a stub plant), each with its default
// error task and with the paper's 150 us one. Output goes through
// semihosting; run.sh turns the counts into cycles and CPU share.
#include <cstddef>
#include <cstdint>
#include <new>

#include "bench_hal.hpp"
#include "control/trig.hpp"
#include "control/units.hpp"
#include "control_tasks.hpp"

#if __has_include("device/device.hpp") && !defined(REHAP_BENCH_NO_DEVICE)
#include "device/device.hpp"
#include "device_scenario.hpp"
#define REHAP_BENCH_HAS_DEVICE 1
#endif

namespace {

// --- semihosting -----------------------------------------------------------

int semihost(int op, const void* arg) {
  register int r0 asm("r0") = op;
  register const void* r1 asm("r1") = arg;
  asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void put(const char* s) { semihost(0x04, s); }  // SYS_WRITE0

void put_u(uint64_t v) {
  char buf[24];
  int i = 23;
  buf[i] = 0;
  do {
    buf[--i] = static_cast<char>('0' + v % 10u);
    v /= 10u;
  } while (v != 0u && i > 0);
  put(&buf[i]);
}

// SYS_EXIT: on AArch32 r1 holds the reason itself. ApplicationExit makes
// QEMU exit 0; anything else (RunTimeErrorUnknown) exits 1.
[[noreturn]] void exit_qemu(bool ok) {
  semihost(0x18, reinterpret_cast<const void*>(ok ? 0x20026u : 0x20023u));
  for (;;) {
  }
}

// --- the instruction counter -----------------------------------------------

struct CmsdkTimer {
  volatile uint32_t ctrl;
  volatile uint32_t value;
  volatile uint32_t reload;
  volatile uint32_t intstatus;
};
CmsdkTimer& timer0 = *reinterpret_cast<CmsdkTimer*>(0x40000000u);

constexpr uint32_t kInsnPerTick = 40u;  // 1 ns per insn, 25 MHz timer
uint32_t g_overhead_ticks = 0;

inline uint32_t ticks() { return timer0.value; }  // counts down

// Instructions between two reads, read overhead removed.
inline uint32_t insns_between(uint32_t before, uint32_t after) {
  const uint32_t t = before - after;
  const uint32_t net = t > g_overhead_ticks ? t - g_overhead_ticks : 0u;
  return net * kInsnPerTick;
}

__attribute__((noinline)) void known_loop(uint32_t n) {
  // 2 instructions per iteration (subs + bne), checked in the disassembly.
  asm volatile(
      "1: subs %0, %0, #1\n"
      "   bne 1b\n"
      : "+r"(n)
      :
      : "cc");
}

// --- harness -----------------------------------------------------------------

rehap::bench::BenchClock g_clock;
rehap::bench::BenchEncoders g_encoders;
rehap::bench::BenchMotors g_motors;
rehap::bench::BenchLink g_link;
rehap::bench::BenchWatchdog g_watchdog;

// Per task-set statistics (bit i = task i ran in this poll).
struct Bucket {
  uint32_t polls;
  uint64_t insns;
  uint32_t max_insns;
};

constexpr uint32_t kHyperperiodUs = 300000u;  // lcm(150, 2500, 10000, 25000, 100000)
// The Device's default table (error 150 us, pd 2.5 ms, trajectory 25 ms,
// comm 2 ms) repeats every lcm = 150 ms; heartbeats and reports add 100 ms
// and 10 ms. 12 s is 80 of its hyperperiods (40 of 300 ms, where the host
// heartbeats too) and crosses a segment boundary (every 10 s) of the job.
constexpr uint32_t kDeviceSimulatedUs = 12000000u;

// Markers for the cycle model (cycle_model.py): every instruction executed
// between a call to trace_begin() and the next call to trace_end() is a
// poll()'s. Empty and not inlined, so their addresses show in the trace.
extern "C" __attribute__((noinline, used)) void trace_begin() { asm volatile(""); }
extern "C" __attribute__((noinline, used)) void trace_end() { asm volatile(""); }

void report_buckets(const Bucket* buckets, size_t n, const char* const* names) {
  for (size_t mask = 1; mask < n; ++mask) {
    if (buckets[mask].polls == 0) continue;
    put("  set=");
    bool first = true;
    for (size_t t = 0; t < 5; ++t) {
      if (mask & (1u << t)) {
        if (!first) put("+");
        put(names[t]);
        first = false;
      }
    }
    put(" polls=");
    put_u(buckets[mask].polls);
    put(" mean_insns=");
    put_u(buckets[mask].insns / buckets[mask].polls);
    put(" max_insns=");
    put_u(buckets[mask].max_insns);
    put("\n");
  }
}

// Runs `duration_us` of the control core and prints the counts.
void bench_control(rehap::control::ControllerKind kind, uint32_t comm_period_us, uint32_t duration_us,
                   uint32_t error_period_us = 150u) {
  // A fresh instance per scenario, placed in static storage: no heap.
  alignas(rehap::bench::ControlTasks) static uint8_t storage[sizeof(rehap::bench::ControlTasks)];
  g_clock.now = 0;
  auto* core = new (storage) rehap::bench::ControlTasks(g_clock, g_encoders, g_motors, g_link);
  core->setup(kind, comm_period_us, error_period_us);
  rehap::sched::TaskTable& table = core->table();

  Bucket buckets[32] = {};
  uint32_t runs_before[5];
  uint64_t total_insns = 0;
  float angle[2] = {0.0f, 90.0f};
  const uint32_t end_us = duration_us;
  while (g_clock.now < end_us) {
    for (uint8_t t = 0; t < 5; ++t) runs_before[t] = table.stats(t).runs;
    trace_begin();
    const uint32_t t0 = ticks();
    table.poll();
    const uint32_t t1 = ticks();
    trace_end();
    const uint32_t n = insns_between(t0, t1);
    uint32_t mask = 0;
    for (uint8_t t = 0; t < 5; ++t) {
      if (table.stats(t).runs != runs_before[t]) mask |= 1u << t;
    }
    buckets[mask].polls += 1;
    buckets[mask].insns += n;
    if (n > buckets[mask].max_insns) buckets[mask].max_insns = n;
    total_insns += n;
    uint8_t sink[64];
    while (g_link.take_outbox(sink, sizeof sink) > 0) {
    }
    // Plant: each link follows its duty at up to 40 deg/s (outside the window).
    if (mask & 2u) {
      for (int i = 0; i < 2; ++i) {
        angle[i] += core->duty(static_cast<uint8_t>(i)) * 40.0f * 0.0025f;
        g_encoders.counts[i] = static_cast<int32_t>(angle[i] / rehap::bench::ControlTasks::kDegPerCount);
      }
    }
    g_clock.now = g_clock.now + table.us_until_next_release();
  }
  const char* names[5] = {"error", "pd", "fuzzy", "trajectory", "comm"};
  put("scenario controller=");
  put(rehap::control::controller_name(kind));
  put(" comm_period_us=");
  put_u(comm_period_us);
  put(" error_period_us=");
  put_u(error_period_us);
  put(" simulated_us=");
  put_u(end_us);
  put(" total_insns=");
  put_u(total_insns);
  put(" misses=");
  put_u(table.total_misses());
  put("\n");
  report_buckets(buckets, 32, names);
  core->~ControlTasks();
}

#ifdef REHAP_BENCH_HAS_DEVICE
// The whole device (state machine, supervisor, protocol, reports) on the
// bench HAL, in one of three jobs (device_scenario.hpp): LOCKED as booted,
// or RUNNING a job with "rehap" or "paper", host frames coming in and state
// reports going out. Every poll() is measured and grouped by the set of
// tasks it ran; the host and the plant run between polls, unmeasured.
void bench_device(rehap::bench::DeviceScenario::Job job, const char* name, uint32_t duration_us,
                  uint32_t error_period_us = 0) {
  using rehap::bench::DeviceScenario;
  alignas(rehap::device::Device) static uint8_t device_storage[sizeof(rehap::device::Device)];
  alignas(DeviceScenario) static uint8_t storage[sizeof(DeviceScenario)];
  auto* scenario = new (storage) DeviceScenario(g_clock, g_encoders, g_motors, g_link, g_watchdog, device_storage);
  const bool ready = scenario->setup(job, error_period_us);
  rehap::device::Device& device = scenario->device();
  const rehap::sched::TaskTable& table = device.tasks();
  const size_t tasks = table.size() < 5 ? table.size() : 5;

  Bucket buckets[32] = {};
  uint32_t runs_before[5] = {};
  uint64_t total = 0;
  uint32_t polls = 0, worst = 0;
  bool healthy = ready;
  const uint32_t reports_before = scenario->host().reports;
  const uint32_t acks_before = scenario->host().acks;
  const uint32_t start_us = g_clock.now;
  while (g_clock.now - start_us < duration_us) {
    for (uint8_t t = 0; t < tasks; ++t) runs_before[t] = table.stats(t).runs;
    trace_begin();
    const uint32_t t0 = ticks();
    device.poll();
    const uint32_t t1 = ticks();
    trace_end();
    const uint32_t n = insns_between(t0, t1);
    uint32_t mask = 0;
    for (uint8_t t = 0; t < tasks; ++t) {
      if (table.stats(t).runs != runs_before[t]) mask |= 1u << t;
    }
    buckets[mask].polls += 1;
    buckets[mask].insns += n;
    if (n > buckets[mask].max_insns) buckets[mask].max_insns = n;
    total += n;
    if (n > worst) worst = n;
    ++polls;
    scenario->step();
    healthy = healthy && scenario->healthy();
  }
  const rehap::bench::BenchHost& host = scenario->host();
  put("scenario device job=");
  put(name);
  put(" simulated_us=");
  put_u(duration_us);
  put(" total_insns=");
  put_u(total);
  put(" polls=");
  put_u(polls);
  put(" max_insns=");
  put_u(worst);
  put(" misses=");
  put_u(table.total_misses());
  put(" healthy=");
  put_u(healthy ? 1u : 0u);
  put(" reports=");
  put_u(host.reports - reports_before);
  put(" acks=");
  put_u(host.acks - acks_before);
  put(" segments_completed=");
  put_u(host.completed);
  put(" state=");
  put_u(static_cast<uint32_t>(device.state()));
  put(" fault=");
  put_u(static_cast<uint32_t>(device.fault().code));
  put(" host_faults=");
  put_u(host.faults);
  put(" rejected=");
  put_u(host.rejected);
  put(" resistance_events=");
  put_u(host.resistances);
  put(" naks=");
  put_u(host.naks);
  put(" device_bad_frames=");
  put_u(host.last_report.counters.bad_frames);
  put(" device_naks_sent=");
  put_u(host.last_report.counters.naks_sent);
  put(" error_period_us=");
  put_u(device.options().error_period_us);
  put(" comm_period_us=");
  put_u(device.options().comm_period_us);
  put("\n");
  const char* names[5] = {"error", "pd", "trajectory", "comm", "?"};
  for (size_t t = 0; t < tasks; ++t) names[t] = table.config(static_cast<uint8_t>(t)).name;
  report_buckets(buckets, 32, names);
  scenario->~DeviceScenario();
}

// The executor evaluates both links' reference in one go
// (device::LinkPairMove); it must give exactly Move::sample's floats.
void check_sample_pair() {
  const float starts[3][2] = {{20.0f, 30.0f}, {40.0f, 55.0f}, {10.0f, 10.0f}};
  const float ends[3][2] = {{40.0f, 55.0f}, {20.0f, 30.0f}, {10.0f, 85.0f}};
  const float durations[3] = {10.0f, 0.4f, 7.3f};
  uint32_t checked = 0, mismatches = 0;
  for (int m = 0; m < 3; ++m) {
    for (int k = -10; k <= 2010; ++k) {
      const float t = static_cast<float>(k) * durations[m] * 0.0005f;
      float p[2], v[2];
      rehap::device::LinkPairMove(starts[m], ends[m], durations[m]).sample(t, p, v);
      for (int i = 0; i < 2; ++i) {
        const rehap::control::MoveSample r = rehap::control::Move{starts[m][i], ends[m][i], durations[m]}.sample(t);
        ++checked;
        if (rehap::control::bits_of(r.position_deg) != rehap::control::bits_of(p[i]) ||
            rehap::control::bits_of(r.velocity_deg_s) != rehap::control::bits_of(v[i])) {
          ++mismatches;
        }
      }
    }
  }
  put("selfcheck link_pair_move checked=");
  put_u(checked);
  put(" mismatches=");
  put_u(mismatches);
  put("\n");
}

void bench_devices(uint32_t duration_us) {
  check_sample_pair();
  using Job = rehap::bench::DeviceScenario::Job;
  // The Device's defaults, then the same with the paper's 150 us error task.
  bench_device(Job::kLocked, "locked", duration_us);
  bench_device(Job::kRunningRehap, "running_rehap", duration_us);
  bench_device(Job::kRunningPaper, "running_paper", duration_us);
  constexpr uint32_t kPaper = rehap::device::DeviceOptions::kPaperErrorPeriodUs;
  bench_device(Job::kLocked, "locked_err150", duration_us, kPaper);
  bench_device(Job::kRunningRehap, "running_rehap_err150", duration_us, kPaper);
  bench_device(Job::kRunningPaper, "running_paper_err150", duration_us, kPaper);
}
#endif

volatile float g_a = 1.2345f, g_b = 0.678f;
volatile int32_t g_i = 12345;

// One component, called `n` times on varying inputs; prints the mean.
template <class F>
void bench_component(const char* name, uint32_t n, F&& f) {
  volatile float sink = 0.0f;
  const uint32_t t0 = ticks();
  for (uint32_t i = 0; i < n; ++i) sink = sink + f(i);
  const uint32_t t1 = ticks();
  // Loop overhead (counter, the volatile add) is measured alongside and
  // taken off: the baseline adds a volatile float, as f's result is added.
  const uint32_t e0 = ticks();
  for (uint32_t i = 0; i < n; ++i) sink = sink + g_a;
  const uint32_t e1 = ticks();
  const uint32_t all = insns_between(t0, t1), empty = insns_between(e0, e1);
  put("component ");
  put(name);
  put(" calls=");
  put_u(n);
  put(" insns_per_call=");
  put_u((all > empty ? all - empty : 0u) / n);
  put("\n");
}

void bench_components() {
  using namespace rehap::control;
  // Soft-float primitives (libgcc's __aeabi_f*), call included.
  bench_component("float_add", 2000u, [](uint32_t) { return g_a + g_b; });
  bench_component("float_mul", 2000u, [](uint32_t) { return g_a * g_b; });
  bench_component("float_div", 2000u, [](uint32_t) { return g_a / g_b; });
  bench_component("float_compare", 2000u, [](uint32_t) { return g_a < g_b ? 1.0f : 0.0f; });
  bench_component("int_to_float", 2000u, [](uint32_t) { return static_cast<float>(g_i); });
  const Move move{0.0f, 90.0f, 10.0f};
  const uint32_t n = 2000u;
  auto t_of = [](uint32_t i) { return static_cast<float>(i % 4000u) * 0.0025f; };
  bench_component("trajectory_position_deg", n, [&](uint32_t i) { return move.position_deg(t_of(i)); });
  bench_component("trajectory_velocity_deg_s", n, [&](uint32_t i) { return move.velocity_deg_s(t_of(i)); });
  bench_component("trajectory_sample_all_three", n, [&](uint32_t i) {
    const MoveSample s = move.sample(t_of(i));
    return s.position_deg + s.velocity_deg_s;
  });
  bench_component("cos_deg", n, [&](uint32_t i) { return cos_deg(static_cast<float>(i % 180u)); });
  const LegModel leg = LegModel::from_patient(1.75f, 75.0f);
  bench_component("leg_gravity_torque_femur", n, [&](uint32_t i) {
    return leg.gravity_torque_nm(rehap::hal::Link::kFemur, static_cast<float>(i % 90u), 30.0f);
  });
  const fuzzy::Universe u{-kPi, kPi}, v{-0.5f * kPi, 0.5f * kPi};
  const fuzzy::GainLevels levels{{2.0f, 4.0f, 8.0f}};
  bench_component("fuzzy_memberships_and_infer", n, [&](uint32_t i) {
    const float x = static_cast<float>(i % 64u) * 0.05f - 1.6f;
    return fuzzy::infer(fuzzy::memberships(x, u), fuzzy::memberships(0.5f * x, v), levels);
  });
  static RehapPid rehap(RehapPid::femur_defaults());
  rehap.set_leg(leg);
  bench_component("rehap_pid_update", n, [&](uint32_t i) {
    JointSample s;
    s.reference_deg = static_cast<float>(i % 4000u) * 0.01f;  // 10 deg/s
    s.reference_deg_s = 10.0f;
    s.measured_deg = s.reference_deg - 0.5f;
    s.measured_deg_s = 9.0f;
    s.partner_deg = 30.0f;
    return rehap.update(s, 0.0025f);
  });
  static PaperFuzzyPd paper(PaperFuzzyPd::femur_defaults());
  bench_component("paper_fuzzy_pd_update_mean", n, [&](uint32_t i) {
    JointSample s;
    s.reference_deg = static_cast<float>(i % 50u);
    s.measured_deg = s.reference_deg - 0.5f;
    return paper.update(s, 0.0025f);
  });
}

}  // namespace

int main() {
  timer0.ctrl = 0;
  timer0.reload = 0xFFFFFFFFu;
  timer0.value = 0xFFFFFFFFu;
  timer0.ctrl = 1u;  // enable, internal clock

  // Read overhead: two back-to-back reads.
  uint32_t best = 0xFFFFFFFFu;
  for (int i = 0; i < 64; ++i) {
    const uint32_t a = ticks();
    const uint32_t b = ticks();
    if (a - b < best) best = a - b;
  }
  g_overhead_ticks = best;

  // Calibration: a loop of exactly 2 x 1,000,000 instructions.
  const uint32_t c0 = ticks();
  known_loop(1000000u);
  const uint32_t c1 = ticks();
  put("calibration loop_insns_expected=2000000 measured=");
  put_u(insns_between(c0, c1));
  put(" read_overhead_ticks=");
  put_u(g_overhead_ticks);
  put("\n");

#if defined(REHAP_CYCLES_TRACE) && REHAP_CYCLES_TRACE == 1
  // Cycle-model runs (run.sh, under -singlestep -d exec). 1: the control
  // path, one 100 ms window per controller from where all five tasks
  // coincide. 2: the whole Device, 300 ms.
  bench_control(rehap::control::ControllerKind::kRehap, 10000u, 100000u);
  bench_control(rehap::control::ControllerKind::kPaper, 10000u, 100000u);
  put("done\n");
  exit_qemu(true);
#elif defined(REHAP_CYCLES_TRACE) && REHAP_CYCLES_TRACE >= 2
  // 2, 3, 4: the whole Device, 300 ms of each job (LOCKED, RUNNING
  // "rehap", RUNNING "paper"), one trace each.
#ifdef REHAP_BENCH_HAS_DEVICE
  using Job = rehap::bench::DeviceScenario::Job;
  constexpr Job kJobs[3] = {Job::kLocked, Job::kRunningRehap, Job::kRunningPaper};
  constexpr const char* kNames[3] = {"locked", "running_rehap", "running_paper"};
  bench_device(kJobs[REHAP_CYCLES_TRACE - 2], kNames[REHAP_CYCLES_TRACE - 2], 300000u);
#endif
  put("done\n");
  exit_qemu(true);
#endif
  bench_components();

  const uint32_t hyper = 10u * kHyperperiodUs;  // 3 s of control time per scenario
  bench_control(rehap::control::ControllerKind::kRehap, 100000u, hyper);
  bench_control(rehap::control::ControllerKind::kRehap, 10000u, hyper);
  bench_control(rehap::control::ControllerKind::kPaper, 100000u, hyper);
  bench_control(rehap::control::ControllerKind::kPaper, 10000u, hyper);
  // Our configuration: the error computed once per PD period.
  bench_control(rehap::control::ControllerKind::kRehap, 10000u, hyper, 2500u);
  bench_control(rehap::control::ControllerKind::kPaper, 10000u, hyper, 2500u);
#ifdef REHAP_BENCH_HAS_DEVICE
  bench_devices(kDeviceSimulatedUs);
#endif
  put("done\n");
  exit_qemu(true);
}
