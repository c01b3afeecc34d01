// Our link controller; see rehap_pid.hpp.
#include "control/rehap_pid.hpp"

#include "control/units.hpp"

namespace rehap::control {

// Wiper motor: ~50 rpm no-load at 12 V = 300 deg/s at the output, ~17 N m
// stall. The femur's 1:8 chain makes that 37.5 deg/s and ~130 N m (with
// ~95 % chain efficiency). Feedback gains: full duty at 20 deg of error,
// the integrator removes 1 deg in ~1 s. Untuned: rehap-sim tunes them.
RehapPid::Config RehapPid::femur_defaults() {
  Config c{};
  c.link = hal::Link::kFemur;
  c.kp_per_deg = 0.05f;
  c.ki_per_deg_s = 0.05f;
  c.kd_per_deg_s = 0.002f;
  c.integral_limit_duty = 0.3f;
  c.kv_ff_per_deg_s = 1.0f / 37.5f;
  c.ka_ff_per_deg_s2 = 0.0f;
  c.stall_torque_nm = 130.0f;
  c.gravity_lift_gain = 1.0f;
  c.gravity_lower_gain = 0.15f;
  c.coulomb_duty = 0.03f;
  c.direction_band_deg_s = 0.5f;
  c.deadzone_duty = 0.08f;
  c.deadzone_ramp_duty = 0.02f;
  c.hold_band_deg = 0.1f;
  c.max_duty = 1.0f;
  c.max_slew_duty_s = 8.0f;
  c.nominal_dt_s = 0.0025f;
  return c;
}

RehapPid::Config RehapPid::tibia_defaults() {
  Config c = femur_defaults();
  c.link = hal::Link::kTibia;
  c.kp_per_deg = 0.04f;
  c.ki_per_deg_s = 0.04f;
  c.kd_per_deg_s = 0.001f;
  c.kv_ff_per_deg_s = 1.0f / 300.0f;
  c.stall_torque_nm = 17.0f;
  return c;
}

namespace {

inline float reciprocal_or_zero(float x) { return is_positive_finite(x) ? 1.0f / x : 0.0f; }

}  // namespace

void RehapPid::configure(const Config& config) {
  config_ = config;
  inv_stall_torque_ = reciprocal_or_zero(config.stall_torque_nm);
  inv_direction_band_ = reciprocal_or_zero(config.direction_band_deg_s);
  inv_deadzone_ramp_ = reciprocal_or_zero(config.deadzone_ramp_duty);
  reset();
}

void RehapPid::reset() {
  load_valid_ = false;
  integral_duty_ = 0.0f;
  last_duty_ = 0.0f;
  feedforward_ = 0.0f;
  gravity_ = 0.0f;
  saturated_ = false;
}

// Direction of motion in [-1, 1], smoothed over direction_band_deg_s.
float RehapPid::direction(float reference_deg_s) const {
  return is_positive(inv_direction_band_) ? clamp_f(reference_deg_s * inv_direction_band_, -1.0f, 1.0f)
                                    : sign_f(reference_deg_s);
}

float RehapPid::load_fraction(float femur_deg, float tibia_deg) const {
  return leg_.gravity_torque_nm(config_.link, femur_deg, tibia_deg) * inv_stall_torque_;
}

// The link angles as the leg model wants them: femur, tibia.
namespace {
struct LegAngles {
  float femur_deg;
  float tibia_deg;
};
inline LegAngles leg_angles(hal::Link link, const JointSample& sample) {
  return link == hal::Link::kFemur ? LegAngles{sample.reference_deg, sample.partner_deg}
                                   : LegAngles{sample.partner_deg, sample.reference_deg};
}
}  // namespace

float RehapPid::cached_load_fraction(const JointSample& sample) {
  const LegAngles a = leg_angles(config_.link, sample);
  if (!load_valid_ || gt_f(abs_f(a.femur_deg - load_femur_deg_), kGravityRefreshDeg) ||
      gt_f(abs_f(a.tibia_deg - load_tibia_deg_), kGravityRefreshDeg)) {
    load_ = load_fraction(a.femur_deg, a.tibia_deg);
    load_femur_deg_ = a.femur_deg;
    load_tibia_deg_ = a.tibia_deg;
    // A NaN angle must not stick in the cache: re-evaluate next time.
    load_valid_ = is_finite(load_);
  }
  return load_;
}

float RehapPid::gravity_feedforward(const JointSample& sample) const {
  const LegAngles a = leg_angles(config_.link, sample);
  return gravity_feedforward(load_fraction(a.femur_deg, a.tibia_deg), direction(sample.reference_deg_s));
}

// The worm holds at rest (w = 0: no duty); lifting (moving the way the
// holding torque points) takes the whole load, lowering a little of it.
float RehapPid::gravity_feedforward(float load, float w) const {
  if (is_zero(w) || !is_positive(inv_stall_torque_)) return 0.0f;
  const bool lifting = is_positive(w) == is_positive(load);
  const float gain = lifting ? config_.gravity_lift_gain : config_.gravity_lower_gain;
  return w * abs_f(load) * gain;
}

float RehapPid::compensate_deadzone(float u) const {
  const float magnitude = abs_f(u);
  if (!is_positive(magnitude)) return 0.0f;
  const float ramp = is_positive(inv_deadzone_ramp_) ? magnitude * inv_deadzone_ramp_ : 1.0f;
  const float lift = config_.deadzone_duty * min_f(ramp, 1.0f);
  return sign_f(u) * (lift + (1.0f - config_.deadzone_duty) * magnitude);
}

float RehapPid::update(const JointSample& sample, float dt_s) {
  if (!is_positive_finite(dt_s)) dt_s = config_.nominal_dt_s;

  const float error_deg = sample.reference_deg - sample.measured_deg;
  const float error_rate_deg_s = sample.reference_deg_s - sample.measured_deg_s;

  const float w = direction(sample.reference_deg_s);
  gravity_ = is_zero(w) || !is_positive(inv_stall_torque_) ? 0.0f : gravity_feedforward(cached_load_fraction(sample), w);
  feedforward_ = config_.kv_ff_per_deg_s * sample.reference_deg_s +
                 config_.ka_ff_per_deg_s2 * sample.reference_deg_s2 + gravity_ + w * config_.coulomb_duty;

  float target;
  const bool still = is_zero(sample.reference_deg_s);
  if (still && lt_f(abs_f(error_deg), config_.hold_band_deg)) {
    // Close enough, and the worm holds: rest the motor, freeze the integral.
    target = 0.0f;
    saturated_ = false;
  } else {
    const float proportional = config_.kp_per_deg * error_deg + config_.kd_per_deg_s * error_rate_deg_s;
    const float candidate_integral =
        clamp_f(integral_duty_ + config_.ki_per_deg_s * error_deg * dt_s, -config_.integral_limit_duty,
                config_.integral_limit_duty);
    const float unclamped = compensate_deadzone(feedforward_ + proportional + candidate_integral);
    saturated_ = gt_f(abs_f(unclamped), config_.max_duty);
    // Conditional integration: accept the new integral unless saturated in
    // the direction the error pushes.
    if (!saturated_ || is_positive(error_deg) != is_positive(unclamped)) {
      integral_duty_ = candidate_integral;
      target = unclamped;
    } else {
      target = compensate_deadzone(feedforward_ + proportional + integral_duty_);
    }
  }
  target = clamp_f(target, -config_.max_duty, config_.max_duty);

  // Slew limit: the gearbox and the patient see no step in torque.
  const float step = config_.max_slew_duty_s * dt_s;
  const float duty = clamp_f(target, last_duty_ - step, last_duty_ + step);
  last_duty_ = duty;
  return duty;
}

}  // namespace rehap::control
