// One motion segment: both links move from their start to their end angle
// in exactly duration_ms along the paper's smooth trajectory (DESIGN §3).
// A wait (the routine language's d<sec>) is a segment whose start equals its
// end. The gateway compiles routines into these and streams them.
#pragma once

#include <cstdint>

#include "hal/hardware.hpp"

namespace rehap::device {

struct Segment {
  uint32_t id = 0;
  uint32_t duration_ms = 0;
  float start_deg[hal::kLinkCount] = {0.0f, 0.0f};
  float end_deg[hal::kLinkCount] = {0.0f, 0.0f};

  float duration_s() const { return static_cast<float>(duration_ms) * 0.001f; }
};

}  // namespace rehap::device
