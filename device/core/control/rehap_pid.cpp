// Our link controller; see rehap_pid.hpp.
#include "control/rehap_pid.hpp"

#include "control/units.hpp"

namespace rehap::control {

// The defaults are the drive train's physics (REFERENCE.md's wiper motor, the
// numbers rehap-sim's plant_default.json holds: 12 V, R 0.6 ohm, Kt = Ke
// 0.035, worm 1:60 at 40 %, the femur's 1:8 chain at 90 %), then the
// feedback gains tuned on rehap-sim (bench/tracking, device/sim/README.md).
// Per joint, N the total reduction, eta the driving efficiency:
//   stall torque  Kt V/R N eta         femur 0.035*20*480*0.36 = 121 N m,
//                                       tibia 0.035*20*60*0.40 = 16.8 N m
//   speed duty    (Ke N + R b_m N/Kt + R b_j/(N eta Kt)) / V per rad/s
//                                       femur 1/37.7 deg/s, tibia 1/293 deg/s
//   Coulomb duty  (brushes 0.02 N m x N eta + bearings) / stall torque
//                                       femur (3.46 + 1.0)/121 = 0.037,
//                                       tibia (0.48 + 0.3)/16.8 = 0.046
//   lowering      the worm still has to be driven: (1/eta_worm - 2) x chain
//                 of the load through the ideal gear, = 0.45 x 0.36 = 0.162
//                 (femur), 0.5 x 0.4 = 0.20 (tibia) of |g| / stall torque
//   dead zone     the H-bridge's 4 %.
RehapPid::Config RehapPid::femur_defaults() {
  Config c{};
  c.link = hal::Link::kFemur;
  c.kp_per_deg = 0.10f;
  c.ki_per_deg_s = 0.30f;
  c.kd_per_deg_s = 0.002f;
  c.integral_limit_duty = 0.4f;
  c.kv_ff_per_deg_s = 1.0f / 37.7f;
  c.ka_ff_per_deg_s2 = 0.0f;
  c.stall_torque_nm = 121.0f;
  c.gravity_lift_gain = 1.0f;
  // Lowering, the worm overhauls: the motor's current mostly feeds R i, so
  // speed answers the duty as steeply as lifting does (1 % of duty is
  // 3 deg/s at the knee) and an over-estimate races the link. The physics
  // says 0.162 / 0.20; a smaller gain errs on the safe side, and the
  // breakaway ramp finds the rest.
  c.gravity_lower_gain = 0.12f;
  c.gravity_lower_breakaway_gain = 0.14f;
  c.coulomb_duty = 0.037f;
  c.direction_band_deg_s = 0.5f;
  c.deadzone_duty = 0.04f;
  c.deadzone_ramp_duty = 0.02f;
  c.hold_band_deg = 0.1f;
  // Ahead of a slowly moving reference by up to 1 deg a link waits for it:
  // the femur bursting back (0.34 deg ahead after a lifting burst, 80 kg)
  // shoved the knee's worm loose while it lowered, and the knee overspeeded
  // (combined, 5.1 s); the knee bursting back lifted a shank its weak motor
  // (x 0.7) could hardly lift, and stalled.
  c.ahead_band_deg = 1.0f;
  c.burst_lead_s = 0.0f;
  c.creep_speed_deg_s = 3.0f;
  c.creep_min_duty = 0.25f;
  c.catch_speed_deg_s = 5.0f;
  c.breakaway_rate_duty_s = 1.5f;
  c.first_breakaway_rate_duty_s = 1.5f;
  c.first_preload_fraction = 0.0f;
  c.race_margin_deg_s = 4.0f;
  c.stuck_time_s = 0.04f;
  c.stuck_travel_deg = 0.2f;
  c.race_bleed_duty_s = 3.0f;
  c.race_bleed_lifting_duty_s = 3.0f;  // the hip: 1 % of duty is 0.4 deg/s
  c.restart_margin_duty = 0.05f;
  c.max_duty = 1.0f;
  c.max_slew_duty_s = 8.0f;
  // Falling faster (40 duty/s) helps the knee's lowering jump (2 of the 3
  // paper tibia runs complete instead of 0) but makes the host-port
  // integrator plant of test_device_random_commands overspeed: kept equal.
  c.max_release_duty_s = 8.0f;
  c.nominal_dt_s = 0.0025f;
  return c;
}

RehapPid::Config RehapPid::tibia_defaults() {
  Config c = femur_defaults();
  c.link = hal::Link::kTibia;
  // The knee is direct (1:60): 1 % of duty is 3 deg/s, eight times the
  // hip's, so a fifth of its gain gives the same loop speed.
  c.kp_per_deg = 0.025f;
  c.ki_per_deg_s = 0.06f;
  c.kd_per_deg_s = 0.0015f;
  c.kv_ff_per_deg_s = 1.0f / 293.0f;
  c.stall_torque_nm = 16.8f;
  c.creep_speed_deg_s = 2.0f;
  c.creep_min_duty = 0.0f;
  c.stuck_travel_deg = 0.0f;
  c.max_release_duty_s = 40.0f;
  c.catch_speed_deg_s = 7.0f;
  c.breakaway_rate_duty_s = 0.6f;  // 1 % of duty is 3 deg/s on the direct-drive knee
  // Before anything was learnt for a direction of the load, 2 duty/s: a
  // motor 30 % weaker than assumed needs 43 % more than the feed-forward,
  // and at 0.6 duty/s the first lift of combined's third move stalled.
  c.first_breakaway_rate_duty_s = 2.0f;
  // ... and the drive rises at the release rate to 0.8 of the feed-forward
  // first: at the slew limit alone the 75 kg knee, lifting the level shank
  // (0.86 duty) in a 0.5 deg move, took 110 ms to get there and stalled.
  // 0.8 of what holds the leg does not move it with a motor up to 25 %
  // stronger than assumed; the sweep's 30 % stronger one starts gently.
  c.first_preload_fraction = 0.8f;
  // The knee near its limit takes 100-150 ms to break loose and count again
  // (slew, then a slow start): bursts start and end 0.1 s of reference
  // travel early, so it moves before the stall monitor's window runs out.
  c.burst_lead_s = 0.1f;
  c.gravity_lower_gain = 0.05f;
  c.gravity_lower_breakaway_gain = 0.15f;
  c.coulomb_duty = 0.046f;
  // Lifting, 8 duty/s stops a motor 30 % stronger than assumed overspeeding
  // after breaking loose (3: 20 of the bench's 73 possible runs missed, 8: 14,
  // 10: 14 others, 15: 20, limit cycles).
  c.race_bleed_lifting_duty_s = 8.0f;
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
  const float creep_margin = config.creep_min_duty - config.coulomb_duty - config.deadzone_duty;
  creep_by_load_ = is_positive(config.creep_min_duty) && is_positive(inv_stall_torque_);
  creep_lift_load_ = creep_margin * reciprocal_or_zero(config.gravity_lift_gain);
  creep_lower_load_ = creep_margin * reciprocal_or_zero(config.gravity_lower_gain);
  // Per nominal period, so update() multiplies by dt only off-nominal.
  const float dt = config.nominal_dt_s;
  ki_dt_ = config.ki_per_deg_s * dt;
  breakaway_step_ = config.breakaway_rate_duty_s * dt;
  first_breakaway_step_ = config.first_breakaway_rate_duty_s * dt;
  race_bleed_step_ = config.race_bleed_duty_s * dt;
  race_bleed_lifting_step_ = config.race_bleed_lifting_duty_s * dt;
  rise_step_ = config.max_slew_duty_s * dt;
  fall_step_ = config.max_release_duty_s * dt;
  catch_ff_ = config.kv_ff_per_deg_s * config.catch_speed_deg_s;
  deadzone_slope_ = 1.0f - config.deadzone_duty;
  inv_deadzone_slope_ = reciprocal_or_zero(deadzone_slope_);
  // Whole periods (rounded up) the encoder must not count for "at rest".
  const float periods = config.stuck_time_s * reciprocal_or_zero(dt);
  stuck_periods_ = !lt_f(periods, static_cast<float>(kMaxPeriodsSinceCount))
                       ? kMaxPeriodsSinceCount
                       : (is_positive(periods) ? static_cast<uint16_t>(periods + 0.999f) : 0);
  reset();
}

void RehapPid::reset() {
  load_valid_ = false;
  integral_duty_ = 0.0f;
  last_duty_ = 0.0f;
  feedforward_ = 0.0f;
  gravity_ = 0.0f;
  saturated_ = false;
  catching_ = false;
  catch_sign_ = 0.0f;
  broke_loose_ = false;
  burst_fresh_ = false;
  slewing_ = false;
  periods_since_count_ = kMaxPeriodsSinceCount;
  last_interval_periods_ = kMaxPeriodsSinceCount;
  measured_ = false;
  stopped_travel_deg_ = 0.0f;
  speed_deg_s_ = 0.0f;
  last_step_deg_ = 0.0f;
  counted_from_rest_ = false;
  last_u_ = 0.0f;
  breakaway_ratio_[0] = breakaway_ratio_[1] = 0.0f;
  last_ff_ = 0.0f;
  racing_ = false;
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
  return gravity_feedforward(load_fraction(a.femur_deg, a.tibia_deg), direction(sample.reference_deg_s), false);
}

// The worm holds at rest (w = 0: no duty); lifting (moving the way the
// holding torque points) takes the whole load, lowering a little of it.
float RehapPid::gravity_feedforward(float load, float w, bool breaking_loose) const {
  if (is_zero(w) || !is_positive(inv_stall_torque_)) return 0.0f;
  const bool lifting = is_positive(w) == is_positive(load);
  const float gain = lifting ? config_.gravity_lift_gain
                             : (breaking_loose ? config_.gravity_lower_breakaway_gain : config_.gravity_lower_gain);
  return w * abs_f(load) * gain;
}

float RehapPid::compensate_deadzone(float u) const {
  const float magnitude = abs_f(u);
  if (!is_positive(magnitude)) return 0.0f;
  const float ramp = is_positive(inv_deadzone_ramp_) ? magnitude * inv_deadzone_ramp_ : 1.0f;
  const float lift = config_.deadzone_duty * min_f(ramp, 1.0f);
  return sign_f(u) * (lift + deadzone_slope_ * magnitude);
}

// The link's speed from the time between encoder counts: at a count,
// distance / time since the previous count; between counts, the last step
// over the time since it bounds the speed from above (the link would have
// counted by now if it were faster). At 11.1 counts/deg and 10 deg/s a count
// comes every 3.6 PD periods, so this sees a link break loose or race within
// one or two counts, where a 20 ms window reads in steps of 4.5 deg/s.
void RehapPid::estimate_speed(float measured_deg, float dt_s) {
  counted_from_rest_ = false;
  if (periods_since_count_ < kMaxPeriodsSinceCount) ++periods_since_count_;
  if (!measured_) {
    // The first sample after reset() is where the link is, not a count
    // (it would read as a step from wherever the last run ended).
    measured_ = true;
    last_measured_deg_ = measured_deg;
    return;
  }
  if (!(measured_deg == last_measured_deg_)) {
    last_step_deg_ = measured_deg - last_measured_deg_;
    last_measured_deg_ = measured_deg;
    speed_deg_s_ = periods_since_count_ > stuck_periods_
                       ? 0.0f
                       : last_step_deg_ / (static_cast<float>(periods_since_count_) * dt_s);
    counted_from_rest_ = periods_since_count_ > stuck_periods_;
    last_interval_periods_ = periods_since_count_;
    periods_since_count_ = 0;
    stopped_travel_deg_ = 0.0f;
    return;
  }
  // speed = step / (n dt) at the count: the bound step / (k dt) is lower
  // once k > n. After stuck_time_s without a count the link is at rest.
  if (periods_since_count_ <= last_interval_periods_ || is_zero(speed_deg_s_)) return;
  speed_deg_s_ = periods_since_count_ > stuck_periods_
                     ? 0.0f
                     : last_step_deg_ / (static_cast<float>(periods_since_count_) * dt_s);
}

// Stuck again: the integral that makes the drive (rest + integral) reach,
// in direction sign, restart_margin_duty below what last broke the link
// loose (unchanged if it already does, or nothing was learnt).
// A burst's first period (exact): the drive starts there whatever the
// integral asked, so a motor stronger than assumed does not race off at the
// feed-forward (the learnt breakaway caps the burst as well as floors it).
float RehapPid::restart(float integral, float rest, float sign, bool exact) const {
  const float u = restart_level();
  if (!is_positive(u) || !is_positive(config_.restart_margin_duty)) return integral;
  const float short_by = u - (rest + integral) * sign;
  return is_positive(short_by) || exact ? integral + sign * short_by : integral;
}

// restart_margin_duty below what last broke the link loose, as a duty before
// the dead zone (0: nothing learnt yet).
float RehapPid::restart_level() const {
  const float ratio = breakaway_ratio_[lowering_ ? 1 : 0];
  if (!is_positive(ratio)) return 0.0f;
  return min_f(ratio * abs_f(feedforward_), config_.max_duty) - config_.restart_margin_duty;
}

float RehapPid::update(const JointSample& sample, float dt_s) {
  if (!is_positive_finite(dt_s)) dt_s = config_.nominal_dt_s;
  const bool nominal = bits_of(dt_s) == bits_of(config_.nominal_dt_s);

  const float error_deg = sample.reference_deg - sample.measured_deg;
  estimate_speed(sample.measured_deg, dt_s);
  const float speed_deg_s = speed_deg_s_;

  // Creeping: the reference is still or slower than the stall monitor can
  // see motion at. The worm holds the leg inside the hold band (duty 0);
  // outside it, a catch-up burst at catch_speed_deg_s until the link crosses
  // the reference, then rest again.
  bool creeping = lt_f(abs_f(sample.reference_deg_s), config_.creep_speed_deg_s);
  preload_duty_ = 0.0f;
  // Only a link that needs a stall-monitor-sized duty to move must creep;
  // a light one follows a slow reference continuously (a femur bursting at
  // 1 deg/s jerks the knee it carries by +-4 deg/s).
  // (Compared as |load| against thresholds precomputed in configure():
  // need = |load| k + coulomb + dead zone >= creep_min_duty.)
  if (creeping && creep_by_load_ && !is_zero(sample.reference_deg_s)) {
    const float load = cached_load_fraction(sample);
    const bool lifting = is_positive(sample.reference_deg_s) == is_positive(load);
    creeping = !lt_f(abs_f(load), lifting ? creep_lift_load_ : creep_lower_load_);
  }
  if (periods_since_count_ != 0 && is_positive(config_.stuck_travel_deg)) {
    stopped_travel_deg_ += abs_f(sample.reference_deg_s) * dt_s;
  }
  const bool at_rest = periods_since_count_ >= stuck_periods_;
  // Bursts start and end on the error burst_lead_s ahead: a heavy link takes
  // that long to break loose again, and the stall monitor's window counts
  // from the first push.
  const float lead_error_deg =
      creeping && !is_zero(config_.burst_lead_s) ? error_deg + sample.reference_deg_s * config_.burst_lead_s : error_deg;
  if (!creeping) {
    catching_ = false;
  } else if (catching_) {
    if (sign_f(lead_error_deg) != catch_sign_) catching_ = false;  // crossed (or reached) it
  } else if (!lt_f(abs_f(lead_error_deg), config_.hold_band_deg) &&
             // Ahead of a (slowly) moving reference: it comes to the link;
             // bursting back would only start a limit cycle.
             !(sign_f(lead_error_deg) * sign_f(sample.reference_deg_s) < 0.0f &&
               lt_f(abs_f(lead_error_deg), config_.ahead_band_deg))) {
    catching_ = true;
    catch_sign_ = sign_f(lead_error_deg);
    broke_loose_ = false;
    burst_fresh_ = true;
    burst_start_deg_ = sample.measured_deg;
  }

  // Direction of the motion the feed-forward serves, and its speed term.
  float w = 0.0f;
  float speed_ff = 0.0f;
  float commanded_speed = 0.0f;
  if (!creeping) {
    w = direction(sample.reference_deg_s);
    speed_ff = config_.kv_ff_per_deg_s * sample.reference_deg_s;
    commanded_speed = abs_f(sample.reference_deg_s);
  } else if (catching_) {
    w = catch_sign_;
    speed_ff = catch_ff_ * catch_sign_;
    commanded_speed = config_.catch_speed_deg_s;
  }
  // A link at rest must first break the worm loose; lowering, that takes
  // more than keeping it moving (the plant's stick-slip: the knee at 60 kg,
  // shank level, starts at 0.19 duty and then runs at 24 deg/s, where 0.12
  // would keep it moving at 2 deg/s).
  const bool driven = !is_zero(w) && is_positive(inv_stall_torque_);
  const float load = driven ? cached_load_fraction(sample) : 0.0f;
  lowering_ = driven && !is_zero(load) && is_positive(w) != is_positive(load);
  gravity_ = driven ? gravity_feedforward(load, w, at_rest) : 0.0f;
  feedforward_ = speed_ff + gravity_ + w * config_.coulomb_duty;
  if (!is_zero(config_.ka_ff_per_deg_s2)) feedforward_ += config_.ka_ff_per_deg_s2 * sample.reference_deg_s2;

  // Breaking loose: the link counted, from rest, the way the last output
  // drove it: remember what it took (per direction of the load), so that
  // the next time it sticks the drive starts again just below it.
  // As a ratio to the feed-forward (the worm's friction grows with the
  // load), learnt only where the feed-forward is a real load, and bounded.
  if (counted_from_rest_ && driven && is_positive(last_step_deg_) == is_positive(last_u_) &&
      is_positive(last_u_) == is_positive(w) && gt_f(abs_f(last_ff_), kRestartMinFeedforward)) {
    // What was applied (before the dead zone), not what was asked: a drive
    // still slewing up has not reached its target.
    const float applied =
        min_f(abs_f(last_u_), clamp_f(abs_f(last_duty_) - config_.deadzone_duty, 0.0f, 1.0f) * inv_deadzone_slope_);
    breakaway_ratio_[lowering_ ? 1 : 0] = min_f(applied / abs_f(last_ff_), kRestartMaxRatio);
  }
  const float breakaway_step = nominal ? breakaway_step_ : config_.breakaway_rate_duty_s * dt_s;
  float target;
  if (creeping && !catching_) {
    last_u_ = 0.0f;
    // Close enough, and the worm holds: rest the motor, keep the integral
    // (it is the model's error, needed again at the next burst).
    target = 0.0f;
    saturated_ = false;
  } else {
    float proportional = 0.0f;
    float candidate_integral = integral_duty_;
    if (creeping) {
      // A burst: the feed-forward sets the speed. Whatever the model got
      // wrong (load, friction, motor constants) shows as a link that does
      // not break loose: until the encoder has counted, the integral ramps
      // at breakaway_rate, so the link moves well inside the stall
      // monitor's 200 ms; it keeps what it learnt for the next burst.
      // (A link still coasting backwards from the last burst has not broken
      // loose: the burst's start follows it until it moves the right way.)
      const float moved = (sample.measured_deg - burst_start_deg_) * catch_sign_;
      if (lt_f(moved, 0.0f)) burst_start_deg_ = sample.measured_deg;
      if (gt_f(moved, 0.0f)) broke_loose_ = true;
      // Ramp only while the output keeps up (not slew-limited), so the
      // integral never runs ahead of what the motor has been given.
      // Only a link at rest is held by its worm: one that moves (the wrong
      // way: pushed, dragged) is not helped by pushing harder.
      // Nothing learnt yet, lifting: up to first_preload_fraction of the
      // feed-forward, which holds the leg (a motor up to 1 / fraction times
      // stronger than assumed still does not move it).
      preload_duty_ = !at_rest ? 0.0f
                      : is_positive(breakaway_ratio_[lowering_ ? 1 : 0]) || lowering_
                          ? restart_level()
                          : config_.first_preload_fraction * abs_f(feedforward_);
      if (burst_fresh_ && at_rest) {
        candidate_integral = restart(candidate_integral, feedforward_, catch_sign_, true);
      } else if (!slewing_ && at_rest) {
        // Nothing learnt yet for this direction of the load: the model may be
        // far off (a motor 30 % weaker needs 43 % more), so ramp faster.
        const bool learnt = is_positive(breakaway_ratio_[lowering_ ? 1 : 0]);
        candidate_integral += catch_sign_ * (learnt ? breakaway_step
                                                    : (nominal ? first_breakaway_step_
                                                               : config_.first_breakaway_rate_duty_s * dt_s));
        candidate_integral = restart(candidate_integral, feedforward_, catch_sign_, false);
      }
      burst_fresh_ = false;
      // Lowering, the worm's stiction makes the link jump once loose (the
      // knee: 0 to 20 deg/s within a count): a burst is one impulse, cut
      // at the first count; the link coasts a few tenths of a degree.
      if (broke_loose_ && lowering_) {
        catching_ = false;
        feedforward_ = 0.0f;
        candidate_integral = integral_duty_;
      }
    } else {
      proportional = config_.kp_per_deg * error_deg +
                     config_.kd_per_deg_s * (sample.reference_deg_s - speed_deg_s);
      // Not while the output is still slewing to its target: the motor has
      // not been given what the integral already asks for.
      if (!slewing_) candidate_integral += (nominal ? ki_dt_ : config_.ki_per_deg_s * dt_s) * error_deg;
      // Stuck while the reference moves on (the worm took more than the
      // model said): break it loose at the breakaway rate, as a burst does.
      if (!slewing_ && at_rest &&
          (!is_positive(config_.stuck_travel_deg) || gt_f(stopped_travel_deg_, config_.stuck_travel_deg))) {
        candidate_integral += w * breakaway_step;
        candidate_integral = restart(candidate_integral, feedforward_ + proportional, sign_f(w), false);
      }
    }
    // Racing: the link runs faster than asked, along the motion, by more
    // than race_margin (a feed-forward or a learnt integral too high, most
    // likely just after breaking loose): give the integral back at the
    // race_bleed rate, long before the overspeed monitor (1.2 v_max, 20 ms).
    // Lifting a load, the bleed is faster (race_bleed_lifting_duty_s): less
    // drive only slows a lifting link, its worm holds it.
    const bool racing = !is_zero(w) && sign_f(speed_deg_s) == sign_f(w) &&
                        gt_f(abs_f(speed_deg_s) - commanded_speed, config_.race_margin_deg_s);
    if (racing) {
      const bool lifting = !lowering_ && !is_zero(load);
      const float step = !lifting ? (nominal ? race_bleed_step_ : config_.race_bleed_duty_s * dt_s)
                                  : (nominal ? race_bleed_lifting_step_ : config_.race_bleed_lifting_duty_s * dt_s);
      candidate_integral -= sign_f(w) * step;
    }
    racing_ = racing && lowering_;
    candidate_integral = clamp_f(candidate_integral, -config_.integral_limit_duty, config_.integral_limit_duty);
    // Racing while lowering: the worm's stiction let go (the knee jumps from
    // rest to 20 deg/s within a count) and only cutting the drive stops it
    // in time: the worm brakes the link within a few milliseconds.
    last_u_ = feedforward_ + proportional + candidate_integral;
    last_ff_ = feedforward_;
    const float unclamped = racing_ ? 0.0f
                            : catching_ || !creeping ? compensate_deadzone(feedforward_ + proportional + candidate_integral)
                                                     : 0.0f;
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
  // Towards zero it may fall faster (max_release_duty_s): less torque is
  // never a shock, and the worm holds the leg.
  const float rise = nominal ? rise_step_ : config_.max_slew_duty_s * dt_s;
  const float fall = nominal ? fall_step_ : config_.max_release_duty_s * dt_s;
  float up = is_negative(last_duty_) ? fall : rise;
  float down = is_positive(last_duty_) ? fall : rise;
  // At rest in a burst the worm holds the link: the drive may rise as fast
  // as it may fall up to just below what last broke it loose (the patient
  // feels nothing until it moves), then ramps.
  if (is_positive(preload_duty_)) {
    const float preload = compensate_deadzone(preload_duty_);
    if (is_positive(catch_sign_)) {
      up = max_f(up, min_f(fall_step_, preload - last_duty_));
    } else {
      down = max_f(down, min_f(fall_step_, preload + last_duty_));
    }
  }
  const float duty = clamp_f(target, last_duty_ - down, last_duty_ + up);
  slewing_ = !(duty == target);
  last_duty_ = duty;
  return duty;
}


}  // namespace rehap::control
