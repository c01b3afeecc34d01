// Both links' motion in one evaluation; see link_pair_move.hpp.
#include "device/link_pair_move.hpp"

#include "control/trajectory.hpp"
#include "control/units.hpp"

namespace rehap::device {

LinkPairMove::LinkPairMove(const float start_deg[hal::kLinkCount], const float end_deg[hal::kLinkCount],
                           float duration_s)
    : duration_s_(duration_s), inv_duration_s_(control::is_positive(duration_s) ? 1.0f / duration_s : 0.0f) {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    start_deg_[i] = start_deg[i];
    end_deg_[i] = end_deg[i];
    delta_deg_[i] = end_deg[i] - start_deg[i];
    delta_per_s_[i] = delta_deg_[i] * inv_duration_s_;
  }
}

void LinkPairMove::sample(float t_s, float position_deg[hal::kLinkCount],
                          float velocity_deg_s[hal::kLinkCount]) const {
  // Move::sample: the end (exactly) once t reaches the duration, the start
  // until s is positive (a NaN time included).
  const bool at_end = !control::is_positive(duration_s_) || control::ge_f(t_s, duration_s_);
  const float s = t_s * inv_duration_s_;
  if (at_end || !control::is_positive(s)) {
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      position_deg[i] = at_end ? end_deg_[i] : start_deg_[i];
      velocity_deg_s[i] = 0.0f;
    }
    return;
  }
  const control::ShapePoint point = control::trajectory_shape_point(s);
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    position_deg[i] = delta_deg_[i] * point.shape + start_deg_[i];
    velocity_deg_s[i] = delta_per_s_[i] * point.rate;
  }
}

}  // namespace rehap::device
