// The safety supervisor; see supervisor.hpp and device/FAULTS.md.
#include "safety/supervisor.hpp"

#include <cstdint>

namespace rehap::safety {

namespace {

bool positive(float x) { return is_finite(x) && greater(x, 0.0f); }

// a - b of two raw counts without signed overflow (a wild count is exactly
// what the encoder checks exist for).
int64_t count_step(int32_t a, int32_t b) { return static_cast<int64_t>(a) - static_cast<int64_t>(b); }
int64_t abs_i64(int64_t x) { return x < 0 ? -x : x; }

// The largest step that float(step) > threshold certainly rejects: floor of
// the threshold while every count below 2^24 converts exactly, else -1
// (check the float). A NaN threshold rejects every step.
int64_t jump_bound(float threshold_counts) {
  if (is_nan(threshold_counts)) return INT64_MAX;
  if (less(threshold_counts, 0.0f) || !less(threshold_counts, 16777216.0f)) return -1;
  return static_cast<int32_t>(threshold_counts);  // float -> int64 would link libgcc's double code
}

// now - then of two raw counts modulo 2^32, and the magnitude of such a
// step: the overspeed window's steps (the encoder-jump check lets no wild
// one through, so they are far from 2^31).
uint32_t count_delta(int32_t now, int32_t then) {
  return static_cast<uint32_t>(now) - static_cast<uint32_t>(then);
}
uint32_t magnitude(uint32_t delta) { return (delta & 0x80000000u) != 0u ? 0u - delta : delta; }

// Microseconds to whole milliseconds, as the thresholds are stated.
uint32_t elapsed_ms(uint32_t now_us, uint32_t since_us) { return (now_us - since_us) / 1000u; }

}  // namespace

// Two units over the float's floor: the three float products may each have
// rounded down, together by less than a unit below 2^22, so the proof only
// gets stricter. At or above 256 counts/us (no encoder comes near) it
// saturates; NaN: likewise (the configuration is validated before it gets
// here).
uint32_t overspeed_threshold_q24(float factor, float max_speed_deg_s, float counts_per_deg) {
  const float q = factor * max_speed_deg_s * abs_f(counts_per_deg) * 1.0e-6f * 16777216.0f;
  if (is_nan(q) || !less(q, 4294967040.0f)) return UINT32_MAX;  // the largest float below 2^32
  if (!greater(q, 0.0f)) return 0;
  return static_cast<uint32_t>(q) + 2u;  // at most 2^32 - 254
}

bool SafetyConfig::valid() const {
  return is_finite(hard_envelope_margin_deg) && hard_envelope_margin_deg >= 0.0f &&
         is_finite(soft_limit_margin_deg) && soft_limit_margin_deg >= 0.0f &&
         is_finite(overspeed_factor) && overspeed_factor >= 1.0f && overspeed_time_ms > 0 &&
         overspeed_fast_window_ms > 0 && overspeed_window_ms >= overspeed_fast_window_ms &&
         positive(following_min_deg) && following_min_deg > kResistanceLagMaxDeg &&
         positive(following_deg_at_vmax) &&
         following_time_ms > 0 && positive(stall_duty) && stall_duty <= 1.0f &&
         stall_time_ms > 0 && stall_rest_time_ms >= stall_time_ms && stall_counts >= 0 && positive(runaway_duty) &&
         runaway_duty <= 1.0f && positive(runaway_speed_deg_s) && runaway_time_ms > 0 &&
         encoder_jump_counts > 0 && positive(encoder_jump_speed_deg_s) && host_hold_ms > 0 &&
         host_fault_ms > host_hold_ms;
}

uint32_t Supervisor::Debounce::update(bool condition, uint32_t now_us) {
  if (!condition) {
    active = false;
    return 0;
  }
  if (!active) {
    active = true;
    since_us = now_us;
  }
  return elapsed_ms(now_us, since_us);
}

Supervisor::Supervisor() {
  const LinkLimits soft[hal::kLinkCount] = {hard_envelope(hal::Link::kFemur),
                                            hard_envelope(hal::Link::kTibia)};
  const float counts_per_deg[hal::kLinkCount] = {1.0f, 1.0f};
  configure(SafetyConfig{}, soft, counts_per_deg, 0.0025f);
}

void Supervisor::configure(const SafetyConfig& config, const LinkLimits soft[hal::kLinkCount],
                           const float counts_per_deg[hal::kLinkCount], float pd_period_s) {
  config_ = config;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    soft_[i] = soft[i];
    hard_[i] = hard_envelope(static_cast<hal::Link>(i));
    counts_per_deg_[i] = counts_per_deg[i];
    const float by_speed = config.encoder_jump_speed_deg_s * pd_period_s * abs_f(counts_per_deg[i]);
    jump_threshold_counts_[i] = max_f(static_cast<float>(config.encoder_jump_counts), by_speed);
    jump_bound_counts_[i] = jump_bound(jump_threshold_counts_[i]);
    overspeed_q24_[i] = overspeed_threshold_q24(config.overspeed_factor, soft[i].max_speed_deg_s,
                                                counts_per_deg[i]);
    monitors_[i].have_count = false;
  }
  stall_reference_counts_ = static_cast<float>(config.stall_counts + 1);
  restart_motion_monitors();
}

void Supervisor::CountHistory::push(const SupervisorInput& input, uint32_t fast_window_us,
                                    uint32_t window_us) {
  if (filled == 0) {
    fast_start = start = head;
  } else if (filled == kOverspeedSamples) {
    // The oldest sample is about to be overwritten.
    if (start == head) start = (start + 1) % kOverspeedSamples;
    if (fast_start == head) fast_start = (fast_start + 1) % kOverspeedSamples;
  }
  time_us[head] = input.now_us;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) count[head][i] = input.link[i].count;
  head = (head + 1) % kOverspeedSamples;
  if (filled < kOverspeedSamples) ++filled;
  advance(start, window_us);
  advance(fast_start, fast_window_us);
}

// A window starts at the newest sample at least window_us old (the oldest
// kept while none is): once the ring holds that much, a span is never
// shorter than its window, however late a PD period runs. Times only grow,
// so the start only moves forward.
void Supervisor::CountHistory::advance(uint32_t& first, uint32_t window_us) const {
  const uint32_t last = newest();
  for (uint32_t next = (first + 1) % kOverspeedSamples;
       first != last && next != last && time_us[last] - time_us[next] >= window_us;
       next = (next + 1) % kOverspeedSamples) {
    first = next;
  }
}

// The link's true travel over a span is more than |step| - 1 counts (each
// count is an interval of angle), so (|step| - 1) >= overspeed counts per
// us x span proves its mean speed over the span above the threshold. In
// integers: 8.24 fixed point, one UMULL. A step of 0 or 1 proves nothing
// (a link resting on an edge toggles by 1).
bool Supervisor::proven_since(uint8_t i, uint32_t first) const {
  const uint32_t last = history_.newest();
  const uint32_t step = magnitude(count_delta(history_.count[last][i], history_.count[first][i]));
  if (step < 2u) return false;
  const uint32_t span_us = history_.time_us[last] - history_.time_us[first];
  return static_cast<uint64_t>(step - 1u) << 24 >=
         static_cast<uint64_t>(overspeed_q24_[i]) * span_us;
}

// The long window resolves the margin (a count is small against it), the
// fast one proves a runaway early. Returns the start of the window that
// proves it, or the newest sample when neither does.
uint32_t Supervisor::proven_overspeed(uint8_t i) const {
  if (proven_since(i, history_.start)) return history_.start;
  if (proven_since(i, history_.fast_start)) return history_.fast_start;
  return history_.newest();
}

float Supervisor::mean_speed_deg_s(uint8_t i, uint32_t first) const {
  const uint32_t last = history_.newest();
  const uint32_t span_us = history_.time_us[last] - history_.time_us[first];
  if (span_us == 0 || !greater(abs_f(counts_per_deg_[i]), 0.0f)) return 0.0f;
  const uint32_t delta = count_delta(history_.count[last][i], history_.count[first][i]);
  const float step = static_cast<float>(magnitude(delta));
  const float signed_step = (delta & 0x80000000u) != 0u ? -step : step;
  return signed_step / (counts_per_deg_[i] * static_cast<float>(span_us) * 1.0e-6f);
}

void Supervisor::restart_motion_monitors() {
  history_.filled = 0;
  for (LinkMonitors& m : monitors_) {
    m.overspeed.active = false;
    m.following.active = false;
    m.runaway.active = false;
    m.stall.active = false;
  }
}

void Supervisor::latch(FaultCode code, uint8_t link, float value, uint32_t now_us) {
  if (latched() || code == FaultCode::kNone) return;
  fault_.code = code;
  fault_.link = link;
  fault_.value = value;
  fault_.time_us = now_us;
}

void Supervisor::trip(FaultCode code, uint8_t link, float value, uint32_t now_us) {
  latch(code, link, value, now_us);
}

// Runs for both links every PD period, so it is written for a CPU without
// an FPU: every comparison is on the float bits (limits.hpp: the IEEE
// answers exactly), products of configuration are formed at configure(),
// and the few float operations left are computed only when their
// comparison can still change the outcome (each && and || below is of
// side-effect-free terms, so the order is free). The faults trip exactly
// where the float expressions in the comments would.
FaultRecord Supervisor::check_link(uint8_t i, const LinkSample& s, const SupervisorInput& in) {
  LinkMonitors& m = monitors_[i];
  const uint32_t now = in.now_us;
  FaultRecord r;
  r.link = i;
  r.time_us = now;

  // Encoders: always, motors on or off. A position we cannot trust makes
  // every other check meaningless.
  if (s.quadrature_error) {
    position_valid_ = false;
    r.code = FaultCode::kEncoderQuadrature;
    return r;
  }
  if (m.have_count) {
    // float(step) > jump_threshold_counts_: a step within the integer bound
    // cannot pass it, so the conversion is made only beyond it.
    const int64_t step = abs_i64(count_step(s.count, m.last_count));
    if (step > jump_bound_counts_[i] &&
        greater(static_cast<float>(step), jump_threshold_counts_[i])) {
      m.last_count = s.count;
      position_valid_ = false;
      r.code = FaultCode::kEncoderJump;
      r.value = static_cast<float>(step);
      return r;
    }
  }
  m.have_count = true;
  m.last_count = s.count;

  if (!in.motors_enabled) return r;

  if (!is_finite(s.measured_deg) || !is_finite(s.measured_velocity_deg_s) ||
      !is_finite(s.reference_deg) || !is_finite(s.reference_velocity_deg_s) ||
      !is_finite(s.duty)) {
    r.code = FaultCode::kInternal;
    return r;
  }

  // Position limits: no debounce, so the trip is within this PD period.
  if (greater(hard_[i].excess_deg(s.measured_deg), config_.hard_envelope_margin_deg)) {
    r.code = FaultCode::kHardEnvelope;
    r.value = s.measured_deg;
    return r;
  }
  if (greater(soft_[i].excess_deg(s.measured_deg), config_.soft_limit_margin_deg)) {
    r.code = FaultCode::kSoftLimit;
    r.value = s.measured_deg;
    return r;
  }

  const float speed = abs_f(s.measured_velocity_deg_s);
  const float duty_abs = abs_f(s.duty);

  // Runaway: the worm gear cannot be back-driven, so motion against a
  // clear drive means the motor or encoder is reversed.
  // duty * v < 0 needs opposite sign bits (a product's sign is their XOR).
  const bool against = greater_equal(duty_abs, config_.runaway_duty) &&
                       greater_equal(speed, config_.runaway_speed_deg_s) &&
                       ((control::bits_of(s.duty) ^ control::bits_of(s.measured_velocity_deg_s)) &
                        0x80000000u) != 0u &&
                       less(s.duty * s.measured_velocity_deg_s, 0.0f);
  if (m.runaway.update(against, now) >= config_.runaway_time_ms) {
    r.code = FaultCode::kRunaway;
    r.value = s.measured_velocity_deg_s;
    return r;
  }

  // The counts prove the mean speed over the last 20 ms or 50 ms (a span at
  // least that long) above overspeed_factor x v_max. Not the 20 ms speed
  // estimate: at 11.1 counts/deg its steps of 4.5 deg/s exceed the 20 %
  // margin of 10 deg/s.
  const uint32_t proof = proven_overspeed(i);
  if (m.overspeed.update(proof != history_.newest(), now) >= config_.overspeed_time_ms) {
    r.code = FaultCode::kOverspeed;
    r.value = mean_speed_deg_s(i, proof);
    return r;
  }

  // Stall: the window restarts whenever the link moved more than
  // stall_counts since it began, so real motion, however slow, never trips.
  // It trips at stall_time_ms once the reference is more than stall_counts
  // + 1 counts away (the link should be moving and is not), else at
  // stall_rest_time_ms: a slow reference (every smooth move starts and ends
  // slowly, and a heavy leg needs well over stall_duty to be lifted at all)
  // is followed count by count, each count in its own window.
  const bool pushing = greater_equal(duty_abs, config_.stall_duty);
  if (pushing && m.stall.active) {
    const int64_t moved = abs_i64(count_step(s.count, m.stall_anchor_count));
    if (moved > static_cast<int64_t>(config_.stall_counts)) {
      m.stall.active = false;  // restart the window here
    }
  }
  if (pushing && !m.stall.active) m.stall_anchor_count = s.count;
  const uint32_t stalled_ms = m.stall.update(pushing, now);
  // |reference - measured| x |counts per deg| > stall_counts + 1
  if (stalled_ms >= config_.stall_rest_time_ms ||
      (stalled_ms >= config_.stall_time_ms &&
       greater(abs_f(s.reference_deg - s.measured_deg) * abs_f(counts_per_deg_[i]),
               stall_reference_counts_))) {
    r.code = FaultCode::kStall;
    r.value = s.duty;
    return r;
  }

  // Following error, scaled with commanded speed (LinuxCNC) with a floor:
  // error > max(min, at_vmax x |v_cmd| / v_max). An error within the floor
  // passes whatever the allowance (max_f gives at least the floor, or NaN),
  // so the allowance and its divide are worked out only beyond it (or for
  // a NaN floor, which max_f passes over).
  const float error = abs_f(s.reference_deg - s.measured_deg);
  bool lagging = false;
  if (greater(error, config_.following_min_deg) || is_nan(config_.following_min_deg)) {
    const float v_max = soft_[i].max_speed_deg_s;
    const float allowed =
        max_f(config_.following_min_deg,
              greater(v_max, 0.0f)
                  ? config_.following_deg_at_vmax * abs_f(s.reference_velocity_deg_s) / v_max
                  : config_.following_min_deg);
    lagging = greater(error, allowed);
  }
  if (m.following.update(lagging, now) >= config_.following_time_ms) {
    r.code = FaultCode::kFollowingError;
    r.value = s.reference_deg - s.measured_deg;
    return r;
  }
  return r;
}

const FaultRecord& Supervisor::check(const SupervisorInput& input) {
  if (input.motors_enabled) {
    history_.push(input, config_.overspeed_fast_window_ms * 1000u,
                  config_.overspeed_window_ms * 1000u);
  } else {
    restart_motion_monitors();
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    const FaultRecord r = check_link(i, input.link[i], input);
    if (r.code != FaultCode::kNone) latch(r.code, r.link, r.value, r.time_us);
  }
  if (input.motors_enabled && host_silence_ms(input.now_us) >= config_.host_fault_ms) {
    latch(FaultCode::kHostSilence, kNoLink, static_cast<float>(host_silence_ms(input.now_us)),
          input.now_us);
  }
  return fault_;
}

bool Supervisor::cause_persists(const SupervisorInput& input) const {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    const LinkSample& s = input.link[i];
    switch (fault_.code) {
      case FaultCode::kHardEnvelope:
        if (hard_[i].excess_deg(s.measured_deg) > config_.hard_envelope_margin_deg) return true;
        break;
      case FaultCode::kSoftLimit:
        if (soft_[i].excess_deg(s.measured_deg) > config_.soft_limit_margin_deg) return true;
        break;
      case FaultCode::kEncoderQuadrature:
        if (s.quadrature_error) return true;
        break;
      default:
        break;
    }
  }
  return false;
}

bool Supervisor::clear(const SupervisorInput& input) {
  if (cause_persists(input)) return false;
  fault_ = FaultRecord{};
  for (LinkMonitors& m : monitors_) m.have_count = false;
  restart_motion_monitors();
  return true;
}

}  // namespace rehap::safety
