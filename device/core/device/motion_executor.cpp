// The motion executor; see motion_executor.hpp.
#include "device/motion_executor.hpp"

#include "control/trajectory.hpp"
#include "control/units.hpp"

namespace rehap::device {

using safety::abs_f;
using safety::max_f;
using safety::min_f;
using safety::sign_f;

namespace {

// Below this a link is not moving on a segment (a wait, or the other link's
// move).
constexpr float kStillDeltaDeg = 1.0e-3f;

control::Move move_of(const Segment& s, uint8_t link) {
  return control::Move{s.start_deg[link], s.end_deg[link], s.duration_s()};
}

// +1, -1, or 0 for a move shorter than kStillDeltaDeg.
float direction_of(float from_deg, float to_deg) {
  const float d = to_deg - from_deg;
  return abs_f(d) > kStillDeltaDeg ? sign_f(d) : 0.0f;
}

}  // namespace

void MotionExecutor::set_limits(const safety::LinkLimits soft[hal::kLinkCount]) {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) soft_[i] = soft[i];
}

void MotionExecutor::hold_still(const float hold_deg[hal::kLinkCount]) {
  mode_ = Mode::kStill;
  has_segment_ = false;
  off_path_ = false;
  resume_after_detour_ = false;
  ramping_ = false;
  lambda_ = 0.0f;
  tau_us_ = 0;
  tau_frac_us_ = 0.0f;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    hold_deg_[i] = hold_deg[i];
    reference_deg_[i] = hold_deg[i];
    reference_velocity_deg_s_[i] = 0.0f;
  }
}

bool MotionExecutor::start(MotionQueue& queue) {
  if (mode_ != Mode::kStill || has_segment_) return false;
  if (!queue.pop(&segment_)) return false;
  segment_changed();
  has_segment_ = true;
  off_path_ = false;
  tau_us_ = 0;
  tau_frac_us_ = 0.0f;
  lambda_ = 1.0f;  // a segment starts from rest: no ramp needed
  ramping_ = false;
  mode_ = Mode::kOnPath;
  update_path_reference();
  return true;
}

void MotionExecutor::set_lambda_ramp(float target) {
  const float duration =
      (target > lambda_ ? timing_.resume_ramp_s : timing_.hold_ramp_s) * abs_f(target - lambda_);
  if (!(duration > 0.0f)) {
    lambda_ = target;
    ramping_ = false;
    return;
  }
  ramp_from_ = lambda_;
  ramp_to_ = target;
  ramp_t_s_ = 0.0f;
  ramp_duration_s_ = duration;
  ramping_ = true;
}

void MotionExecutor::request_hold() {
  if (mode_ == Mode::kOnPath) {
    set_lambda_ramp(0.0f);
  } else if (mode_ == Mode::kDetour && resume_after_detour_) {
    // Returning to the path: finish the (short, smooth) return move and stay
    // there paused instead of ramping the job back up.
    resume_after_detour_ = false;
  }
}

bool MotionExecutor::request_resume() {
  if (mode_ == Mode::kOnPath && ramping_ && ramp_to_ < lambda_ + 1.0e-6f && ramp_to_ < 1.0f) {
    set_lambda_ramp(1.0f);  // resumed while still decelerating
    return true;
  }
  if (mode_ != Mode::kStill || !has_segment_) return false;
  if (off_path_) {
    float path[hal::kLinkCount];
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) path[i] = path_position(i);
    begin_detour(hold_deg_, path);
    resume_after_detour_ = true;
    return true;
  }
  mode_ = Mode::kOnPath;
  lambda_ = 0.0f;
  set_lambda_ramp(1.0f);
  return true;
}

void MotionExecutor::segment_changed() {
  segment_move_ = LinkPairMove(segment_.start_deg, segment_.end_deg, segment_.duration_s());
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    segment_direction_[i] = direction_of(segment_.start_deg[i], segment_.end_deg[i]);
  }
}

float MotionExecutor::direction(uint8_t link) const {
  if (mode_ == Mode::kDetour) return detour_direction_[link];
  if (mode_ == Mode::kOnPath && has_segment_) return segment_direction_[link];
  return 0.0f;
}

bool MotionExecutor::request_backoff(const float measured_deg[hal::kLinkCount], float backoff_deg) {
  // Already backing off: the patient is being moved away; nothing to add.
  if (mode_ == Mode::kDetour && !resume_after_detour_) return false;
  const Mode was = mode_;
  float dir[hal::kLinkCount];
  bool any = false;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    dir[i] = direction(i);
    any = any || dir[i] != 0.0f;
  }
  if (mode_ == Mode::kOnPath) {
    // Pause the path where it is; resume comes back to this point.
    lambda_ = 0.0f;
    ramping_ = false;
    update_path_reference();
    if (has_segment_) off_path_ = true;
  }
  resume_after_detour_ = false;
  if (!any) {
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      hold_deg_[i] = reference_deg_[i];
      reference_velocity_deg_s_[i] = 0.0f;
    }
    // Paused right here: on the path if it was just moving along it (or had
    // finished an empty return); a hold that was already off it stays off.
    if (was != Mode::kStill) off_path_ = false;
    mode_ = Mode::kStill;
    return false;
  }
  float from[hal::kLinkCount];
  float to[hal::kLinkCount];
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (dir[i] != 0.0f && safety::is_finite(measured_deg[i])) {
      // A leg that overshot its range by a little (less than the fault
      // margin) is picked up at the limit: the reference never leaves it.
      from[i] = soft_[i].clamp(measured_deg[i]);
      to[i] = soft_[i].clamp(from[i] - dir[i] * backoff_deg);
    } else {
      from[i] = reference_deg_[i];
      to[i] = from[i];
    }
  }
  begin_detour(from, to);
  return true;
}

void MotionExecutor::begin_detour(const float from_deg[hal::kLinkCount],
                                  const float to_deg[hal::kLinkCount]) {
  float duration = timing_.backoff_min_duration_s;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    const float speed = min_f(timing_.backoff_speed_deg_s, soft_[i].max_speed_deg_s);
    duration = max_f(duration, control::shortest_duration_s(to_deg[i] - from_deg[i], speed));
  }
  detour_ = LinkPairMove(from_deg, to_deg, duration);
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    detour_direction_[i] = direction_of(from_deg[i], to_deg[i]);
    reference_deg_[i] = from_deg[i];
    reference_velocity_deg_s_[i] = 0.0f;
  }
  detour_t_s_ = 0.0f;
  mode_ = Mode::kDetour;
}

float MotionExecutor::path_position(uint8_t link) const {
  return move_of(segment_, link).position_deg(static_cast<float>(tau_us_) * 1.0e-6f);
}

void MotionExecutor::update_path_reference() {
  const float tau_s = static_cast<float>(tau_us_) * 1.0e-6f;
  // Both links in one evaluation, the same values as Move::position_deg()
  // and velocity_deg_s() (see LinkPairMove).
  float velocity[hal::kLinkCount];
  segment_move_.sample(tau_s, reference_deg_, velocity);
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) reference_velocity_deg_s_[i] = velocity[i] * lambda_;
}

uint32_t MotionExecutor::segment_elapsed_ms() const {
  return has_segment_ ? tau_us_ / 1000u : 0u;
}

void MotionExecutor::step(uint32_t dt_us, MotionQueue& queue) {
  const float dt_s = static_cast<float>(dt_us) * 1.0e-6f;
  switch (mode_) {
    case Mode::kStill:
      for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
        reference_deg_[i] = hold_deg_[i];
        reference_velocity_deg_s_[i] = 0.0f;
      }
      return;

    case Mode::kDetour: {
      detour_t_s_ += dt_s;
      if (detour_t_s_ >= detour_.duration_s()) {
        for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
          hold_deg_[i] = detour_.end_deg(i);
          reference_deg_[i] = hold_deg_[i];
          reference_velocity_deg_s_[i] = 0.0f;
        }
        mode_ = Mode::kStill;
        if (off_path_ && has_segment_ && !resume_after_detour_) {
          // Either the end of a back-off (off the path) or a return that a
          // hold interrupted (back on it).
          bool on_path = true;
          for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
            on_path = on_path && abs_f(hold_deg_[i] - path_position(i)) <= kStillDeltaDeg;
          }
          off_path_ = !on_path;
        }
        if (resume_after_detour_) {
          resume_after_detour_ = false;
          off_path_ = false;
          mode_ = Mode::kOnPath;
          lambda_ = 0.0f;
          set_lambda_ramp(1.0f);
          update_path_reference();
        }
        return;
      }
      detour_.sample(detour_t_s_, reference_deg_, reference_velocity_deg_s_);
      return;
    }

    case Mode::kOnPath: {
      const float lambda_before = lambda_;
      if (ramping_) {
        ramp_t_s_ += dt_s;
        if (ramp_t_s_ >= ramp_duration_s_) {
          lambda_ = ramp_to_;
          ramping_ = false;
        } else {
          lambda_ = ramp_from_ +
                    (ramp_to_ - ramp_from_) * control::trajectory_shape(ramp_t_s_ / ramp_duration_s_);
        }
      }
      // Trapezoidal rule on the clock rate; exact (integer) when lambda = 1.
      // That case (a job running as planned: every period but the ramps)
      // is done in integers, with the same result as the float expression
      // (0.5 (1 + 1) dt + 0 = dt exactly, no fraction left).
      constexpr uint32_t kOneBits = 0x3f800000u;  // 1.0f
      if (control::bits_of(lambda_before) == kOneBits && control::bits_of(lambda_) == kOneBits &&
          control::is_zero(tau_frac_us_)) {
        tau_us_ += dt_us;
      } else {
        const float advance_us =
            0.5f * (lambda_before + lambda_) * static_cast<float>(dt_us) + tau_frac_us_;
        const uint32_t whole = advance_us > 0.0f ? static_cast<uint32_t>(advance_us) : 0u;
        tau_frac_us_ = advance_us - static_cast<float>(whole);
        tau_us_ += whole;
      }
      while (has_segment_ && tau_us_ >= segment_.duration_ms * 1000u) {
        const uint32_t carry_us = tau_us_ - segment_.duration_ms * 1000u;
        ++segments_completed_;
        last_completed_id_ = segment_.id;
        for (uint8_t i = 0; i < hal::kLinkCount; ++i) hold_deg_[i] = segment_.end_deg[i];
        if (queue.pop(&segment_)) {
          segment_changed();
          tau_us_ = carry_us;
        } else {
          has_segment_ = false;
          tau_us_ = 0;
          tau_frac_us_ = 0.0f;
          lambda_ = 0.0f;
          ramping_ = false;
          mode_ = Mode::kStill;
          for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
            reference_deg_[i] = hold_deg_[i];
            reference_velocity_deg_s_[i] = 0.0f;
          }
          return;
        }
      }
      update_path_reference();
      if (!ramping_ && !(lambda_ > 0.0f)) {
        mode_ = Mode::kStill;  // paused on the path
        for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
          hold_deg_[i] = reference_deg_[i];
          reference_velocity_deg_s_[i] = 0.0f;
        }
      }
      return;
    }
  }
}

}  // namespace rehap::device
