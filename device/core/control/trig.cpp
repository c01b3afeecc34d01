// Float sine and cosine in degrees; see trig.hpp.
#include "control/trig.hpp"

#include <cstdint>

#include "control/units.hpp"

namespace rehap::control {

namespace {

// On |x| <= pi/4: Taylor to x^9 (sin) / x^10 (cos); truncation < 4e-9.
inline float sin_poly(float x) {
  const float x2 = x * x;
  return x * (1.0f + x2 * (-1.0f / 6.0f + x2 * (1.0f / 120.0f +
                x2 * (-1.0f / 5040.0f + x2 * (1.0f / 362880.0f)))));
}

inline float cos_poly(float x) {
  const float x2 = x * x;
  return 1.0f + x2 * (-0.5f + x2 * (1.0f / 24.0f + x2 * (-1.0f / 720.0f +
                x2 * (1.0f / 40320.0f + x2 * (-1.0f / 3628800.0f)))));
}

}  // namespace

float sin_deg(float angle_deg) {
  if (!is_finite(angle_deg)) return 0.0f;
  // Fold into [-360, 360] first so the quadrant count fits in an int32.
  if (gt_f(abs_f(angle_deg), 360.0f)) {
    const int32_t turns = static_cast<int32_t>(angle_deg * (1.0f / 360.0f));
    angle_deg -= static_cast<float>(turns) * 360.0f;
  }
  // Nearest multiple of 90: angle = 90 q + r, |r| <= 45.
  const float qf = angle_deg * (1.0f / 90.0f);
  const int32_t q = static_cast<int32_t>(is_negative(qf) ? qf - 0.5f : qf + 0.5f);
  const float r_rad = (angle_deg - 90.0f * static_cast<float>(q)) * kRadPerDeg;
  switch (q & 3) {
    case 0: return sin_poly(r_rad);
    case 1: return cos_poly(r_rad);
    case 2: return -sin_poly(r_rad);
    default: return -cos_poly(r_rad);
  }
}

float cos_deg(float angle_deg) { return sin_deg(angle_deg + 90.0f); }

}  // namespace rehap::control
