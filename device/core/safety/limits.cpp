// Limits of one link; see limits.hpp.
#include "safety/limits.hpp"

namespace rehap::safety {

float LinkLimits::excess_deg(float angle_deg) const {
  if (less(angle_deg, min_deg)) return min_deg - angle_deg;
  if (greater(angle_deg, max_deg)) return angle_deg - max_deg;
  if (contains(angle_deg)) return 0.0f;
  return 1.0e30f;  // NaN: never inside
}

float LinkLimits::clamp(float angle_deg) const {
  if (greater(angle_deg, max_deg)) return max_deg;
  if (greater_equal(angle_deg, min_deg)) return angle_deg;
  return min_deg;  // below the range, or NaN
}

bool LinkLimits::within(const LinkLimits& outer) const {
  if (!is_finite(min_deg) || !is_finite(max_deg) || !is_finite(max_speed_deg_s)) return false;
  if (!(min_deg < max_deg)) return false;
  if (min_deg < outer.min_deg || max_deg > outer.max_deg) return false;
  return max_speed_deg_s > 0.0f && max_speed_deg_s <= outer.max_speed_deg_s;
}

LinkLimits hard_envelope(hal::Link link) {
  const envelope::LinkEnvelope& e =
      link == hal::Link::kFemur ? envelope::kFemur : envelope::kTibia;
  return LinkLimits{e.min_deg, e.max_deg, e.max_speed_deg_s};
}

}  // namespace rehap::safety
