// "rehap": our link controller, built to track the paper's trajectory more
// closely than the paper's fuzzy PD, on the same plant.
//
//   duty = slew( clamp( deadzone( ff + fb ) ) )
//
//   ff = kv_ff * v_ref                       back-EMF: a DC motor's duty
//      + ka_ff * a_ref                         is torque/stall + speed/no-load
//      + w * |g| * (lifting ? k_lift : k_lower) gravity through the worm
//      + w * coulomb_duty                    friction
//   fb = kp e + ki integral(e) + kd (v_ref - v)
//
// with e = r - y, r evaluated every PD period (no staircase) and v_ref the
// trajectory's analytic speed, so the D term never sees a kick. The
// feed-forward does most of the work; the PID only corrects the model's
// error, which lets its gains stay low (quiet, no limit cycles).
//
// Gravity through a self-locking worm: g = tau_hold / tau_stall is the
// leg model's holding torque as a fraction of the joint's stall torque. At
// rest the worm holds the leg by itself, so no gravity duty is spent (no
// heating while holding). Lifting, the motor supplies the whole load
// (k_lift = 1); lowering, the worm does not back-drive, so the motor still
// drives the link down, against the worm's load-dependent friction: a small
// duty in the direction of motion (k_lower ~ tan(rho - lambda) /
// tan(rho + lambda), 0.15 for a worm of 40 % lifting efficiency). w =
// clamp(v_ref / direction_band, -1, 1) is the direction of motion, smoothed
// so the feed-forward fades in and out instead of switching.
//
// Dead zone: the H-bridge and motor do nothing below deadzone_duty; a
// command u maps to sign(u) (deadzone * min(1, |u| / deadzone_ramp) +
// (1 - deadzone) |u|), continuous and monotonic, so small corrections are
// not lost and zero stays zero.
//
// Anti-windup: the integrator only integrates when the output is not
// saturated, or when the error would drive it out of saturation
// (conditional integration), and its contribution is clamped to
// integral_limit_duty. Within hold_band_deg of a still reference the output
// is zero and the integrator frozen: the worm holds better than a dithering
// motor does.
//
// Clamp: |duty| <= max_duty; slew: |d duty / dt| <= max_slew_duty_s.
//
// Creep bursts (update()): below creep_speed_deg_s of reference speed a
// link that needs at least creep_min_duty to move (gravity + friction +
// dead zone, the stall monitor's 30 % in view) moves in bursts at
// catch_speed_deg_s and rests in between; a lighter one follows the slow
// reference continuously (the femur at 1 deg/s, bursting, jerked the knee
// it carries by +-4 deg/s and made it overspeed or stall). A moving
// reference whose link has not counted for stuck_time_s, while the
// reference travelled stuck_travel_deg, ramps the integral as a burst's
// breakaway does (the travel keeps a slow but moving link from ramping
// between two counts). Bursts start and end on the error burst_lead_s of
// reference travel ahead (knee 0.1 s: near its limit it takes 100-150 ms to
// count again); a link ahead of a slow reference by less than
// ahead_band_deg waits for it instead of bursting back.
//
// Speed (estimate_speed()): from the time between encoder counts, not the
// device's 20 ms window (which reads in steps of 4.5 deg/s at 11.1
// counts/deg): at a count, its step over the time since the previous one;
// between counts, the last step over the time since it bounds the speed
// from above; no count for stuck_time_s reads 0. The D term, the race test and "at rest" (no count for
// stuck_time_s) use it; the supervisor keeps its own estimate.
//
// Restart after sticking: the drive (before the dead zone) that last broke
// the link loose from rest, as a ratio to its feed-forward (the worm's
// friction grows with the load; learnt where the feed-forward is >= 0.1,
// bounded to 1.5, per direction of the load), is remembered; when the link
// sticks again (a burst, or the stuck ramp), the integral jumps so the
// drive starts restart_margin_duty below that and ramps from there. The
// heavy knee breaks loose at ~0.66 duty, runs at 8 deg/s, the race bleed
// brings it back to a stop at ~0.56, and ramping from there at 0.6 duty/s
// did not restart it within the stall monitor's 200 ms. What is learnt is
// the drive applied (after the slew limit), not the one asked for; a burst
// starts exactly there, below as well as above what the integral asks (a
// motor 30 % stronger than assumed broke loose at 0.74 of a 0.94
// feed-forward and raced off), and while the worm still holds the link the
// drive rises to it at max_release_duty_s (nothing moves until it breaks
// loose, so nothing is felt). Before anything is learnt for a direction of
// the load the ramp is first_breakaway_rate_duty_s, and lifting, the fast
// rise goes to first_preload_fraction of the feed-forward.
//
// Race bleed, by direction: lifting a load (a leg model, the link moving the
// way its holding torque points), a racing link gives its integral back
// at race_bleed_lifting_duty_s (knee 8 duty/s: the knee of a motor 30 %
// stronger than assumed broke loose at 0.7 of a 0.95 feed-forward and
// overspeeded at 3 duty/s; less drive only slows a lifting link, the worm
// holds it); lowering, or without a leg model, at race_bleed_duty_s (3;
// lowering, the drive is also cut, and a faster bleed let the knee lag into
// following errors).
//
// Cost: the leg model's two cosines are most of a period's soft-float work,
// and the angles move at most 0.075 deg per PD period, so the holding torque
// is re-evaluated only when either angle has moved more than
// kGravityRefreshDeg since the last evaluation: its error stays below
// sin(0.25 deg) = 0.44 % of the largest torque.
#pragma once

#include "control/controller.hpp"
#include "control/leg_model.hpp"
#include "hal/hardware.hpp"

namespace rehap::control {

class RehapPid final : public Controller {
 public:
  struct Config {
    hal::Link link;
    // Feedback (duty per deg, per deg s, per deg/s).
    float kp_per_deg;
    float ki_per_deg_s;
    float kd_per_deg_s;
    float integral_limit_duty;
    // Feed-forward.
    float kv_ff_per_deg_s;     // 1 / no-load joint speed
    float ka_ff_per_deg_s2;    // inertia; 0 by default (tiny at these speeds)
    float stall_torque_nm;     // at the joint, after all gearing
    float gravity_lift_gain;   // k_lift
    float gravity_lower_gain;  // k_lower, moving
    float gravity_lower_breakaway_gain;  // k_lower from rest (the worm's stiction)
    float coulomb_duty;        // friction, as a duty
    float direction_band_deg_s;  // |v_ref| above which w = +-1
    // Output stage.
    float deadzone_duty;
    float deadzone_ramp_duty;
    float hold_band_deg;
    // Ahead of a slowly moving reference by less than this: wait for it
    // (bursting back only starts a limit cycle).
    float ahead_band_deg;
    // Below creep_speed_deg_s of reference speed the link moves in bursts
    // (see update()): at catch_speed_deg_s, the integral ramping at
    // breakaway_rate_duty_s while the link fails to break loose.
    float creep_speed_deg_s;
    float creep_min_duty;  // ... if it needs at least this duty to move (0: always)
    float catch_speed_deg_s;
    float burst_lead_s;  // bursts start and end on the error this far ahead (reference speed x this)
    float breakaway_rate_duty_s;
    float first_breakaway_rate_duty_s;  // ... in a burst before anything was learnt for that load direction
    float first_preload_fraction;  // ... lifting, the drive rises fast to this times the feed-forward (0: off)
    float race_margin_deg_s;  // faster than commanded by this: bleed the integral
    float race_bleed_duty_s;  // ... at this rate (lowering)
    float race_bleed_lifting_duty_s;  // ... lifting (the worm stops a link that loses its drive)
    float stuck_time_s;       // moving reference, no count for this long: ramp as at breakaway
    float stuck_travel_deg;   // ... while the reference moved this far (two counts and more)
    float restart_margin_duty;  // stuck again: start the ramp this far below the last breakaway (0: off)
    float max_duty;
    float max_slew_duty_s;
    float max_release_duty_s;  // |duty| may fall this fast (towards zero)
    float nominal_dt_s;
  };

  static constexpr float kGravityRefreshDeg = 0.25f;
  // The restart after sticking (update()): learnt where the feed-forward is
  // at least this, and never more than this times it.
  static constexpr float kRestartMinFeedforward = 0.1f;
  static constexpr float kRestartMaxRatio = 1.5f;

  static Config femur_defaults();
  static Config tibia_defaults();

  explicit RehapPid(const Config& config) { configure(config); }

  // New gains; also resets (reciprocals of the divisors are precomputed
  // here: a soft-float divide costs several multiplies).
  void configure(const Config& config);
  const Config& config() const { return config_; }
  // The patient's leg; without one the gravity feed-forward is zero.
  void set_leg(const LegModel& leg) {
    leg_ = leg;
    load_valid_ = false;
  }
  const LegModel& leg() const { return leg_; }

  void reset() override;
  float update(const JointSample& sample, float dt_s) override;
  ControllerKind kind() const override { return ControllerKind::kRehap; }

  // Parts of the last output, for telemetry and tests.
  float feedforward_duty() const { return feedforward_; }
  float gravity_duty() const { return gravity_; }
  float integral_duty() const { return integral_duty_; }
  float speed_estimate_deg_s() const { return speed_deg_s_; }
  bool saturated() const { return saturated_; }

  // The gravity feed-forward alone, as a duty (exposed for tests).
  float gravity_feedforward(const JointSample& sample) const;

 private:
  float compensate_deadzone(float u) const;
  float direction(float reference_deg_s) const;
  float gravity_feedforward(float load, float w, bool breaking_loose) const;
  float load_fraction(float femur_deg, float tibia_deg) const;
  float cached_load_fraction(const JointSample& sample);
  void estimate_speed(float measured_deg, float dt_s);
  float restart(float integral, float rest, float sign, bool exact) const;
  float restart_level() const;

  // No count for this long (1 s): the speed is 0 and "since the last count"
  // saturates here.
  static constexpr uint16_t kMaxPeriodsSinceCount = 400;

  Config config_;
  float inv_stall_torque_ = 0.0f;
  float inv_direction_band_ = 0.0f;
  float inv_deadzone_ramp_ = 0.0f;
  bool creep_by_load_ = false;    // creep_min_duty > 0 and a stall torque
  float creep_lift_load_ = 0.0f;  // |load| at which the need reaches creep_min_duty
  float creep_lower_load_ = 0.0f;
  bool load_valid_ = false;
  float load_femur_deg_ = 0.0f;
  float load_tibia_deg_ = 0.0f;
  float load_ = 0.0f;  // holding torque / stall torque at those angles
  LegModel leg_{};
  float integral_duty_ = 0.0f;  // ki * integral(e), kept as a duty
  float last_duty_ = 0.0f;
  float feedforward_ = 0.0f;
  float gravity_ = 0.0f;
  bool saturated_ = false;
  bool catching_ = false;
  float catch_sign_ = 0.0f;
  bool broke_loose_ = false;
  bool burst_fresh_ = false;  // a burst's first period: restart from the learnt breakaway
  bool slewing_ = false;
  // Per nominal period (configure()).
  float ki_dt_ = 0.0f;
  float breakaway_step_ = 0.0f;
  float first_breakaway_step_ = 0.0f;
  float race_bleed_step_ = 0.0f;
  float race_bleed_lifting_step_ = 0.0f;
  float rise_step_ = 0.0f;
  float fall_step_ = 0.0f;
  float catch_ff_ = 0.0f;
  float deadzone_slope_ = 1.0f;
  float inv_deadzone_slope_ = 1.0f;
  float preload_duty_ = 0.0f;  // at rest in a burst: the drive may rise fast to this (restart_level())
  uint16_t stuck_periods_ = 0;
  // The speed estimate (estimate_speed()).
  uint16_t periods_since_count_ = kMaxPeriodsSinceCount;
  uint16_t last_interval_periods_ = kMaxPeriodsSinceCount;  // periods between the last two counts
  float last_step_deg_ = 0.0f;  // the last count's step
  float speed_deg_s_ = 0.0f;
  bool counted_from_rest_ = false;  // this period's count ended a rest
  float last_u_ = 0.0f;             // the last drive before the dead zone
  float last_ff_ = 0.0f;            // ... and its feed-forward
  float breakaway_ratio_[2] = {0.0f, 0.0f};  // drive / feed-forward that broke it loose: lifting, lowering
  float stopped_travel_deg_ = 0.0f;  // how far the reference moved since the last count
  bool lowering_ = false;
  bool racing_ = false;
  float last_measured_deg_ = 0.0f;
  bool measured_ = false;  // last_measured_deg_ holds a sample of this run
  float burst_start_deg_ = 0.0f;
};

}  // namespace rehap::control
