// One motion of both links (a segment or a back-off/return detour), sampled
// once per PD period by the motion executor.
//
// Both links of a motion share its duration, so s, its powers and the
// shape are the same for both: Move::sample() (control/trajectory.hpp) is
// evaluated once for the pair, and what depends only on the motion (each
// link's delta, delta / duration, 1 / duration) is formed when it is set,
// not every period. The per-link operations left are those of
// Move::sample, on the same operands in the same order, so position and
// velocity are the same floats (tests/test_device_motion.cpp and
// bench/firmware_cycles check them against Move::sample bit for bit).
#pragma once

#include "hal/hardware.hpp"

namespace rehap::device {

class LinkPairMove {
 public:
  LinkPairMove() = default;
  LinkPairMove(const float start_deg[hal::kLinkCount], const float end_deg[hal::kLinkCount],
               float duration_s);

  // Move{start, end, duration}.sample(t_s)'s position and velocity of
  // both links.
  void sample(float t_s, float position_deg[hal::kLinkCount],
              float velocity_deg_s[hal::kLinkCount]) const;

  float start_deg(uint8_t link) const { return start_deg_[link]; }
  float end_deg(uint8_t link) const { return end_deg_[link]; }
  float duration_s() const { return duration_s_; }

 private:
  float start_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float end_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float delta_deg_[hal::kLinkCount] = {0.0f, 0.0f};      // end - start
  float delta_per_s_[hal::kLinkCount] = {0.0f, 0.0f};    // delta x (1 / duration)
  float duration_s_ = 0.0f;
  float inv_duration_s_ = 0.0f;  // 1 / duration, 0 for a finished move
};

}  // namespace rehap::device
