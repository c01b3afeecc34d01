// Small float helpers shared by the control code: unit factors, and the
// tests, clamps and comparisons of the control loop done on the bit
// pattern.
//
// Why bits: without an FPU every float comparison is a library call, about
// 35 instructions on the M3 (bench/firmware_cycles measures it), and the
// control loop makes dozens per period. These are a few integer
// instructions each. They agree with the float operators except that -0
// orders just below +0; any NaN operand makes a comparison false, as the
// operators do. No libm, no double. Always inlined: -Os would otherwise
// call them out of line, and the call costs as much as the test (inlined,
// a comparison with a constant folds to two or three instructions).
#pragma once

#include <cstdint>
#include <cstring>

namespace rehap::control {

constexpr float kPi = 3.14159265f;
constexpr float kRadPerDeg = kPi / 180.0f;
constexpr float kDegPerRad = 180.0f / kPi;
constexpr float kGravity_m_s2 = 9.80665f;

[[gnu::always_inline]] inline uint32_t bits_of(float x) {
  uint32_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  return bits;
}

[[gnu::always_inline]] inline float from_bits(uint32_t bits) {
  float x;
  std::memcpy(&x, &bits, sizeof x);
  return x;
}

[[gnu::always_inline]] inline float abs_f(float x) { return from_bits(bits_of(x) & 0x7fffffffu); }

[[gnu::always_inline]] inline bool is_nan(float x) { return (bits_of(x) & 0x7fffffffu) > 0x7f800000u; }
[[gnu::always_inline]] inline bool is_finite(float x) {
  return (bits_of(x) & 0x7f800000u) != 0x7f800000u;
}
[[gnu::always_inline]] inline bool is_zero(float x) { return (bits_of(x) & 0x7fffffffu) == 0u; }

// x > 0 (false for 0, -0 and NaN).
[[gnu::always_inline]] inline bool is_positive(float x) {
  const uint32_t b = bits_of(x);
  return b != 0u && b <= 0x7f800000u;
}

// x < 0 (false for 0, -0 and NaN).
[[gnu::always_inline]] inline bool is_negative(float x) {
  const uint32_t b = bits_of(x);
  return b > 0x80000000u && b <= 0xff800000u;
}

// 0 < x < infinity: a usable period, gain or divisor.
[[gnu::always_inline]] inline bool is_positive_finite(float x) {
  const uint32_t b = bits_of(x);
  return b != 0u && b < 0x7f800000u;
}

// A signed integer that orders like the float (callers exclude NaN).
[[gnu::always_inline]] inline int32_t order_key(float x) {
  const uint32_t b = bits_of(x);
  return static_cast<int32_t>((b & 0x80000000u) != 0u ? (b ^ 0x7fffffffu) : b);
}

[[gnu::always_inline]] inline bool lt_f(float a, float b) {
  return !is_nan(a) && !is_nan(b) && order_key(a) < order_key(b);
}
[[gnu::always_inline]] inline bool gt_f(float a, float b) { return lt_f(b, a); }
[[gnu::always_inline]] inline bool le_f(float a, float b) {
  return !is_nan(a) && !is_nan(b) && order_key(a) <= order_key(b);
}
[[gnu::always_inline]] inline bool ge_f(float a, float b) { return le_f(b, a); }

[[gnu::always_inline]] inline float sign_f(float x) {
  return is_positive(x) ? 1.0f : (is_negative(x) ? -1.0f : 0.0f);
}

[[gnu::always_inline]] inline float min_f(float a, float b) { return lt_f(b, a) ? b : a; }
[[gnu::always_inline]] inline float max_f(float a, float b) { return lt_f(a, b) ? b : a; }

// Clamp that maps NaN to 0: a NaN never reaches a motor. The safety
// supervisor still sees the NaN in its own inputs.
[[gnu::always_inline]] inline float clamp_f(float x, float lo, float hi) {
  if (is_nan(x)) return 0.0f;
  const int32_t k = order_key(x);
  if (k > order_key(hi)) return hi;
  if (k < order_key(lo)) return lo;
  return x;
}

}  // namespace rehap::control
