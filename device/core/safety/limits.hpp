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

#include "envelope.hpp"
#include "hal/hardware.hpp"

namespace rehap::safety {

struct LinkLimits {
  float min_deg = 0.0f;
  float max_deg = 0.0f;
  float max_speed_deg_s = 0.0f;

  // Inclusive; false for NaN.
  bool contains(float angle_deg) const { return angle_deg >= min_deg && angle_deg <= max_deg; }

  // How far angle_deg lies outside [min, max] (0 inside; +inf for NaN so
  // that a NaN never looks safe).
  float excess_deg(float angle_deg) const;

  // The nearest angle inside the range.
  float clamp(float angle_deg) const;

  // True when this range is well formed and inside `outer` (min < max,
  // finite, speed in (0, outer speed]).
  bool within(const LinkLimits& outer) const;
};

// The hard envelope of a link, from envelope.json.
LinkLimits hard_envelope(hal::Link link);

// Helpers shared by the safety code: no <cmath> dependency on the target,
// NaN-aware.
inline float abs_f(float x) { return x < 0.0f ? -x : x; }
inline bool is_finite(float x) { return x - x == 0.0f; }
inline float max_f(float a, float b) { return a > b ? a : b; }
inline float min_f(float a, float b) { return a < b ? a : b; }
inline float sign_f(float x) { return x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : 0.0f); }

}  // namespace rehap::safety
