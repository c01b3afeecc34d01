// The paper's fuzzy PD; see paper_fuzzy_pd.hpp.
#include "control/paper_fuzzy_pd.hpp"

#include "control/units.hpp"

namespace rehap::control {

PaperFuzzyPd::Config PaperFuzzyPd::femur_defaults() {
  Config c{};
  c.error_rad = {-kPi, kPi};
  c.error_rate_rad_s = {-0.5f * kPi, 0.5f * kPi};
  c.kp_per_rad = {{2.0f, 4.0f, 8.0f}};
  c.kv_per_rad_s = {{0.05f, 0.1f, 0.2f}};
  c.reference_period_s = 0.025f;
  c.fuzzy_period_s = 0.010f;
  c.nominal_dt_s = 0.0025f;
  return c;
}

PaperFuzzyPd::Config PaperFuzzyPd::tibia_defaults() {
  Config c{};
  c.error_rad = {-0.5f * kPi, 0.5f * kPi};
  c.error_rate_rad_s = {0.0f, 3.0f};
  c.kp_per_rad = {{2.5f, 5.0f, 10.0f}};
  c.kv_per_rad_s = {{0.02f, 0.04f, 0.08f}};
  c.reference_period_s = 0.025f;
  c.fuzzy_period_s = 0.010f;
  c.nominal_dt_s = 0.0025f;
  return c;
}

void PaperFuzzyPd::reset() {
  primed_ = false;
  held_reference_deg_ = 0.0f;
  since_reference_s_ = 0.0f;
  since_fuzzy_s_ = 0.0f;
  previous_error_rad_ = 0.0f;
  last_error_rate_rad_s_ = 0.0f;
  kp_ = config_.kp_per_rad.level[fuzzy::kNu];
  kv_ = config_.kv_per_rad_s.level[fuzzy::kNu];
}

float PaperFuzzyPd::update(const JointSample& sample, float dt_s) {
  if (!is_positive_finite(dt_s)) dt_s = config_.nominal_dt_s;

  // Bezier task: refresh the held reference every reference_period_s. The
  // half-period slack makes "every 10th period" exact despite float sums.
  since_reference_s_ += dt_s;
  if (!primed_ || ge_f(since_reference_s_ + 0.5f * dt_s, config_.reference_period_s)) {
    held_reference_deg_ = sample.reference_deg;
    since_reference_s_ = primed_ ? since_reference_s_ - config_.reference_period_s : 0.0f;
  }

  // Error task and PD task.
  const float error_rad = (held_reference_deg_ - sample.measured_deg) * kRadPerDeg;
  const float error_rate_rad_s = primed_ ? (error_rad - previous_error_rad_) / dt_s : 0.0f;
  previous_error_rad_ = error_rad;
  last_error_rate_rad_s_ = error_rate_rad_s;

  // Fuzzy task, standalone only: reschedule the gains every fuzzy_period_s
  // (and at once on the first period, which the paper's tasks all share at
  // t = 0). On the device the task table's fuzzy task calls
  // schedule_gains() instead.
  if (!external_schedule_) {
    since_fuzzy_s_ += dt_s;
    if (!primed_ || ge_f(since_fuzzy_s_ + 0.5f * dt_s, config_.fuzzy_period_s)) {
      since_fuzzy_s_ = primed_ ? since_fuzzy_s_ - config_.fuzzy_period_s : 0.0f;
      primed_ = true;  // schedule_gains() needs the error just computed
      schedule_gains();
    }
  }
  primed_ = true;

  const float duty = kp_ * error_rad + kv_ * error_rate_rad_s;
  return clamp_f(duty, -1.0f, 1.0f);  // a NaN duty becomes 0 here
}

void PaperFuzzyPd::schedule_gains() {
  if (!primed_) return;  // no error seen since reset()
  const fuzzy::Memberships e = fuzzy::memberships(previous_error_rad_, config_.error_rad);
  const fuzzy::Memberships de = fuzzy::memberships(last_error_rate_rad_s_, config_.error_rate_rad_s);
  const fuzzy::GainPair gains = fuzzy::infer_pair(e, de, config_.kp_per_rad, config_.kv_per_rad_s);
  kp_ = gains.first;
  kv_ = gains.second;
}

}  // namespace rehap::control
