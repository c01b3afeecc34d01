// A segment for tests: id, duration and both links' start and end angles.
#pragma once

#include <cstdint>

#include "device/segment.hpp"

namespace rehap::device::test_support {

inline Segment segment(uint32_t id, uint32_t ms, float femur_from, float femur_to, float tibia_from, float tibia_to) {
  Segment s;
  s.id = id;
  s.duration_ms = ms;
  s.start_deg[0] = femur_from;
  s.end_deg[0] = femur_to;
  s.start_deg[1] = tibia_from;
  s.end_deg[1] = tibia_to;
  return s;
}

}  // namespace rehap::device::test_support
