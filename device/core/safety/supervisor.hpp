// The safety supervisor: the control loop's last line of defence.
//
// Once per PD period the device hands it a fresh sample of both links
// (measured angle and speed, reference angle and speed, the duty about to be
// applied, the raw encoder count). check() runs every fault monitor of
// faults.json on it; the first one that trips is latched and returned, and
// the device then calls MotorOutput::disable() in the same PD period, before
// any duty reaches the H-bridge. Nothing inside the supervisor clears a
// fault: only clear(), which the host's clear-fault command reaches, and it
// refuses while the cause persists (e.g. the leg still beyond its limit).
//
// Debounced monitors (overspeed, following error, stall, runaway) trip when
// their condition has held on every sample for at least its time; one
// sample without the condition restarts the count. This is Beckhoff's
// "window plus time": noise does not trip, a real fault trips at its time.
//
// The motion monitors run only while the motors are enabled: with the
// motors off a worm gear holds the leg and there is nothing to supervise
// but the encoders, whose checks run always. Their debounce timers restart
// whenever the motors are off, so a fault can never trip on stale history.
//
// Thresholds are configuration (SafetyConfig) with the defaults that
// device/FAULTS.md states and explains.
#pragma once

#include <cstdint>

#include "hal/hardware.hpp"
#include "safety/faults.hpp"
#include "safety/limits.hpp"

namespace rehap::safety {

struct SafetyConfig {
  // Position limits: measured angle beyond limit + margin trips at once.
  float hard_envelope_margin_deg = 1.0f;
  float soft_limit_margin_deg = 2.0f;
  // Overspeed: the encoder counts prove the link's mean speed above factor x
  // its speed limit over the last overspeed_fast_window_ms or the last
  // overspeed_window_ms, on every sample for the time. Proof, not estimate:
  // a count step of n says the link travelled more than n - 1 counts. The
  // fast window catches a runaway early, the long one resolves the margin
  // (at 11.1 counts/deg one count over 50 ms is 1.8 deg/s).
  float overspeed_factor = 1.2f;
  uint32_t overspeed_time_ms = 20;
  uint32_t overspeed_fast_window_ms = 20;
  uint32_t overspeed_window_ms = 50;
  // Following error: |ref - measured| > max(min, at_vmax x |v_cmd| / v_max).
  float following_min_deg = 4.0f;
  float following_deg_at_vmax = 8.0f;
  uint32_t following_time_ms = 100;
  // Stall: |duty| >= stall_duty with no more than stall_counts of motion,
  // for stall_time_ms while the reference is more than stall_counts + 1
  // counts away (it left, the link did not follow), or for
  // stall_rest_time_ms whatever the reference does (pushing hard at a still
  // or creeping reference: the worm holds a leg for free).
  float stall_duty = 0.30f;
  uint32_t stall_time_ms = 200;
  uint32_t stall_rest_time_ms = 1000;
  int32_t stall_counts = 2;
  // Runaway: duty and velocity of opposite signs, both clearly non-zero.
  float runaway_duty = 0.25f;
  float runaway_speed_deg_s = 3.0f;
  uint32_t runaway_time_ms = 100;
  // Encoder jump: a count step no link can make in one PD period. Steps are
  // computed in 64 bits: a wrap of the 32-bit count is a jump too (the
  // angle is computed from the count as it is).
  int32_t encoder_jump_counts = 3;
  float encoder_jump_speed_deg_s = 120.0f;
  // Host silence while the motors are enabled: hold, then fault.
  uint32_t host_hold_ms = 300;
  uint32_t host_fault_ms = 1000;

  // Every threshold positive and finite, hold before fault, margins >= 0,
  // and following_min_deg above the largest resistance lag threshold
  // (kResistanceLagMaxDeg), so resistance backs off before a fault cuts.
  bool valid() const;
};

// overspeed_factor x the speed limit x |counts_per_deg| in counts per
// microsecond, 8.24 fixed point, never below the exact product.
uint32_t overspeed_threshold_q24(float factor, float max_speed_deg_s, float counts_per_deg);

// The largest lag threshold the resistance detector uses: at the most
// relaxed sensitivity, ResistanceConfig::at_sensitivity gives 3.5 - 2 s deg.
constexpr float kResistanceLagMaxDeg = 3.5f;

// One link as the PD task saw it this period.
struct LinkSample {
  float measured_deg = 0.0f;
  float measured_velocity_deg_s = 0.0f;
  float reference_deg = 0.0f;
  float reference_velocity_deg_s = 0.0f;
  float duty = 0.0f;  // about to be applied, in [-1, 1]
  int32_t count = 0;  // raw encoder count
  bool quadrature_error = false;
};

struct SupervisorInput {
  uint32_t now_us = 0;
  bool motors_enabled = false;
  LinkSample link[hal::kLinkCount];
};

class Supervisor {
 public:
  // Count samples the overspeed windows can span: 77.5 ms of 2.5 ms periods.
  // A longer window (or a shorter period) uses the oldest sample kept, a
  // shorter span: the proof still holds, with a coarser resolution.
  static constexpr uint32_t kOverspeedSamples = 32;

  Supervisor();

  // Thresholds, the run's soft limits (angles and speed limit per link), the
  // encoder scale and the PD period. Keeps a latched fault: reconfiguring
  // never clears one. Restarts every debounce.
  void configure(const SafetyConfig& config, const LinkLimits soft[hal::kLinkCount],
                 const float counts_per_deg[hal::kLinkCount], float pd_period_s);

  // Runs every monitor on one PD period's sample. Returns the latched fault
  // (code kNone while none): the fault that tripped now, or the one already
  // latched. A caller that sees code != kNone must cut the motors.
  const FaultRecord& check(const SupervisorInput& input);

  // Latches a fault found outside check(): e-stop, scheduler overrun. The
  // first latched fault wins; later ones are ignored (the first is the cause).
  void trip(FaultCode code, uint8_t link, float value, uint32_t now_us);

  bool latched() const { return fault_.code != FaultCode::kNone; }
  const FaultRecord& fault() const { return fault_; }

  // True while the latched fault's cause is still present in `input`: a
  // measured angle beyond its limit + margin (hard envelope, soft limit) or
  // the decoder still flagging quadrature errors. Other causes end with the
  // motors off.
  bool cause_persists(const SupervisorInput& input) const;

  // Clears the latch unless the cause persists; returns whether it did.
  bool clear(const SupervisorInput& input);

  // Position validity (FAULTS.md, "Position"). True from construction (a
  // power-on: the links are at the parking pose); false once the port
  // reports another reset cause (invalidate_position) and from the first
  // encoder fault on (quadrature, jump), found in check() whatever is
  // latched. clear() never restores it: only position_referenced(), the
  // host's set_position after the therapist confirmed the pose.
  bool position_valid() const { return position_valid_; }
  void invalidate_position() { position_valid_ = false; }
  void position_referenced() { position_valid_ = true; }

  // A frame from the host proves it is alive (DeviceLink's host_frames).
  void host_contact(uint32_t now_us) { last_host_us_ = now_us; }
  uint32_t host_silence_ms(uint32_t now_us) const { return (now_us - last_host_us_) / 1000u; }
  // True once the host has been silent for host_hold_ms: the device holds.
  bool host_hold_due(uint32_t now_us) const {
    return host_silence_ms(now_us) >= config_.host_hold_ms;
  }

  const SafetyConfig& config() const { return config_; }
  const LinkLimits& soft_limits(hal::Link link) const {
    return soft_[static_cast<uint8_t>(link)];
  }

 private:
  // Condition held continuously since `since_us`.
  struct Debounce {
    bool active = false;
    uint32_t since_us = 0;
    // Feeds one sample; returns how long (ms) the condition has held.
    uint32_t update(bool condition, uint32_t now_us);
  };
  struct LinkMonitors {
    Debounce overspeed;
    Debounce following;
    Debounce runaway;
    Debounce stall;
    int32_t stall_anchor_count = 0;
    bool have_count = false;
    int32_t last_count = 0;
  };

  // Recent (time, count) samples of both links while the motors are on,
  // newest at head - 1: the overspeed monitor's window.
  struct CountHistory {
    uint32_t time_us[kOverspeedSamples] = {};
    int32_t count[kOverspeedSamples][hal::kLinkCount] = {};
    uint32_t head = 0;
    uint32_t filled = 0;
    // Each window's first sample: the newest kept at least the window old
    // (the oldest kept while none is; the newest itself while it is alone),
    // so a span is at least its window once the ring holds that much.
    uint32_t start = 0;
    uint32_t fast_start = 0;
    void push(const SupervisorInput& input, uint32_t fast_window_us, uint32_t window_us);
    void advance(uint32_t& first, uint32_t window_us) const;
    uint32_t newest() const { return (head + kOverspeedSamples - 1) % kOverspeedSamples; }
  };

  FaultRecord check_link(uint8_t index, const LinkSample& s, const SupervisorInput& input);
  // Whether the counts from history_ sample `first` to the newest prove the
  // link's mean speed above overspeed_factor x v_max; the window start that
  // proves it (newest(): none); and the measured mean speed from a sample.
  bool proven_since(uint8_t index, uint32_t first) const;
  uint32_t proven_overspeed(uint8_t index) const;
  float mean_speed_deg_s(uint8_t index, uint32_t first) const;
  void restart_motion_monitors();
  void latch(FaultCode code, uint8_t link, float value, uint32_t now_us);

  SafetyConfig config_;
  LinkLimits soft_[hal::kLinkCount];
  LinkLimits hard_[hal::kLinkCount];
  float counts_per_deg_[hal::kLinkCount];
  float jump_threshold_counts_[hal::kLinkCount];
  // Formed once at configure(), not per period: a count step at or below
  // jump_bound_counts_ is no jump (the float compare is made only above),
  // overspeed_factor x v_max in counts per microsecond (8.24 fixed point),
  // and stall_counts + 1 as a float.
  int64_t jump_bound_counts_[hal::kLinkCount];
  uint32_t overspeed_q24_[hal::kLinkCount];
  float stall_reference_counts_ = 0.0f;
  LinkMonitors monitors_[hal::kLinkCount];
  CountHistory history_;
  FaultRecord fault_;
  uint32_t last_host_us_ = 0;
  bool position_valid_ = true;
};

}  // namespace rehap::safety
