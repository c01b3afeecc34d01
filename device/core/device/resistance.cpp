// Patient resistance detector; see resistance.hpp.
#include "device/resistance.hpp"

#include "control/units.hpp"
#include "safety/limits.hpp"

namespace rehap::device {

using safety::abs_f;
using safety::is_finite;

namespace {

// x * sign_f(v) (control/units.hpp's sign): a multiply by +1 or -1 is exact,
// so only a zero or NaN sign needs the real product.
float along(float x, float v) {
  if (control::is_positive(v)) return x;
  if (control::is_negative(v)) return control::from_bits(control::bits_of(x) ^ 0x80000000u);
  return x * 0.0f;
}

}  // namespace

bool ResistanceConfig::valid() const {
  for (const LinkResistance& l : link) {
    if (!is_finite(l.duty_static) || !is_finite(l.duty_per_deg_s) || !(l.duty_excess > 0.0f) ||
        !is_finite(l.duty_excess) || !(l.lag_deg > 0.0f) || !is_finite(l.lag_deg)) {
      return false;
    }
  }
  return debounce_ms > 0 && is_finite(still_deg) && still_deg > 0.0f && stopped_ms > 0 &&
         is_finite(backoff_deg) && backoff_deg >= 0.0f &&
         backoff_deg <= 30.0f && is_finite(min_speed_deg_s) && min_speed_deg_s >= 0.0f;
}

ResistanceConfig ResistanceConfig::at_sensitivity(float s) const {
  ResistanceConfig c = *this;
  if (!(s > 0.0f) || !(s <= 1.0f)) {
    c.enabled = false;
    return c;
  }
  c.enabled = true;
  for (LinkResistance& l : c.link) {
    l.lag_deg = 3.5f - 2.0f * s;
    l.duty_excess = 0.6f - 0.4f * s;
  }
  return c;
}

float ResistanceDetector::model_duty(uint8_t link, float reference_velocity_deg_s) const {
  if (link >= hal::kLinkCount) return 0.0f;
  const LinkResistance& c = config_.link[link];
  return c.duty_static + c.duty_per_deg_s * abs_f(reference_velocity_deg_s);
}

bool ResistanceDetector::trip(uint8_t link, float excess, float lag, Signal signal) {
  trip_.link = link;
  trip_.effort_excess = excess;
  trip_.lag_deg = lag;
  trip_.signal = static_cast<uint8_t>(signal);
  active_[link] = false;
  still_active_[link] = false;
  return true;
}

void ResistanceDetector::reset() {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    active_[i] = false;
    still_active_[i] = false;
  }
}

bool ResistanceDetector::update(uint8_t link, uint32_t now_us, bool moving, float duty,
                                float predicted_duty, float reference_deg, float measured_deg,
                                float reference_velocity_deg_s) {
  if (link >= hal::kLinkCount) return false;
  // Runs for both links every PD period: the comparisons are done on the
  // float bits (control/units.hpp: ~5 instructions instead of a ~30
  // instruction libgcc call). Every threshold is positive and finite
  // (ResistanceConfig::valid) and the absolute values are never -0, so each
  // comparison gives exactly the IEEE answer, false for NaN included.
  using control::abs_f;
  using control::ge_f;
  using control::gt_f;
  if (!config_.enabled || !moving) {
    active_[link] = false;
    still_active_[link] = false;
    return false;
  }
  const float speed = abs_f(reference_velocity_deg_s);
  const LinkResistance& c = config_.link[link];
  const float duty_abs = abs_f(duty);
  const float predicted_abs = abs_f(predicted_duty);
  const float excess = duty_abs - predicted_abs;
  const float lag = along(reference_deg - measured_deg, reference_velocity_deg_s);

  // Stopped: judged over the whole window, not per sample, so it also
  // works at CPM speeds where the reference moves a count every few periods.
  if (!still_active_[link] || gt_f(abs_f(measured_deg - still_measured_deg_[link]), config_.still_deg)) {
    still_active_[link] = true;
    still_since_us_[link] = now_us;
    still_measured_deg_[link] = measured_deg;
    still_reference_deg_[link] = reference_deg;
  } else if ((now_us - still_since_us_[link]) / 1000u >= config_.stopped_ms &&
             gt_f(abs_f(reference_deg - still_reference_deg_[link]), stopped_reference_deg_) &&
             ge_f(duty_abs, predicted_abs) && control::is_positive(duty * reference_velocity_deg_s)) {
    return trip(link, excess, lag, Signal::kStopped);
  }

  const bool resisting =
      ge_f(speed, config_.min_speed_deg_s) && (gt_f(excess, c.duty_excess) || gt_f(lag, c.lag_deg));
  if (!resisting) {
    active_[link] = false;
    return false;
  }
  if (!active_[link]) {
    active_[link] = true;
    since_us_[link] = now_us;
  }
  if ((now_us - since_us_[link]) / 1000u < config_.debounce_ms) return false;
  return trip(link, excess, lag, gt_f(excess, c.duty_excess) ? Signal::kEffort : Signal::kLag);
}

}  // namespace rehap::device
