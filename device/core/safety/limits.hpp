// Angle and speed limits of one link: the one type every device layer
// checks against (the motion queue before a segment is accepted, the
// supervisor in the control loop, the back-off planner before it moves).
//
// Two sets exist per link. The hard envelope is the machine's own range,
// generated from routines/src/rehap_routines/envelope.json and never
// changed at run time. The soft limits are the patient's range of motion and
// speed limit for this run, sent by the host in the configuration; a valid
// configuration keeps them inside the hard envelope.
#pragma once

#include <cstdint>

#include "control/units.hpp"
#include "envelope.hpp"
#include "hal/hardware.hpp"

namespace rehap::safety {

// Helpers shared by the safety code: no <cmath> dependency on the target,
// NaN-aware, and done on the bit pattern. Without an FPU every float
// comparison is a libgcc call (~30 instructions, a subtract for x - x
// ~50), and the supervisor makes dozens per PD period; these are a few
// integer instructions each. Unlike control/units.hpp's, they give exactly
// the IEEE operators' answers, -0 == +0 included (both have key 0), so
// every check decides as the float expression it stands for: x < y below
// is `x < y` on floats, false for any NaN. Always inlined, as there.
[[gnu::always_inline]] inline int32_t ieee_key(float x) {
  const uint32_t b = control::bits_of(x);
  const int32_t magnitude = static_cast<int32_t>(b & 0x7fffffffu);
  return (b & 0x80000000u) != 0u ? -magnitude : magnitude;  // orders every non-NaN
}
[[gnu::always_inline]] inline bool is_nan(float x) { return control::is_nan(x); }
[[gnu::always_inline]] inline bool less(float a, float b) {
  return !is_nan(a) && !is_nan(b) && ieee_key(a) < ieee_key(b);
}
[[gnu::always_inline]] inline bool less_equal(float a, float b) {
  return !is_nan(a) && !is_nan(b) && ieee_key(a) <= ieee_key(b);
}
[[gnu::always_inline]] inline bool greater(float a, float b) { return less(b, a); }
[[gnu::always_inline]] inline bool greater_equal(float a, float b) { return less_equal(b, a); }

// x < 0 ? -x : x (so -0 stays -0), x - x == 0, a > b ? a : b, a < b ? a : b,
// and the sign with sign_f(NaN) = sign_f(+-0) = 0.
[[gnu::always_inline]] inline float abs_f(float x) {
  return less(x, 0.0f) ? control::from_bits(control::bits_of(x) ^ 0x80000000u) : x;
}
[[gnu::always_inline]] inline bool is_finite(float x) { return control::is_finite(x); }
[[gnu::always_inline]] inline float max_f(float a, float b) { return greater(a, b) ? a : b; }
[[gnu::always_inline]] inline float min_f(float a, float b) { return less(a, b) ? a : b; }
[[gnu::always_inline]] inline float sign_f(float x) {
  return greater(x, 0.0f) ? 1.0f : (less(x, 0.0f) ? -1.0f : 0.0f);
}

struct LinkLimits {
  float min_deg = 0.0f;
  float max_deg = 0.0f;
  float max_speed_deg_s = 0.0f;

  // Inclusive; false for NaN.
  bool contains(float angle_deg) const {
    return greater_equal(angle_deg, min_deg) && less_equal(angle_deg, max_deg);
  }

  // How far angle_deg lies outside [min, max] (0 inside; 1e30 for NaN so
  // that a NaN never looks safe). Only an angle outside costs a float
  // subtract: the comparisons are on the bits.
  float excess_deg(float angle_deg) const;

  // The nearest angle inside the range.
  float clamp(float angle_deg) const;

  // True when this range is well formed and inside `outer` (min < max,
  // finite, speed in (0, outer speed]).
  bool within(const LinkLimits& outer) const;
};

// The hard envelope of a link, from envelope.json.
LinkLimits hard_envelope(hal::Link link);

}  // namespace rehap::safety
