// The safety helpers on the float bits give exactly the float operators'
// answers (signed zeros and NaN included), and LinkLimits with them.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "safety/limits.hpp"

namespace rehap::safety {
namespace {

uint32_t bits(float x) {
  uint32_t b;
  std::memcpy(&b, &x, sizeof b);
  return b;
}

// Bit for bit, so that -0 and +0 (and NaN from NaN) are told apart.
#define EXPECT_SAME_FLOAT(a, b) EXPECT_EQ(bits(a), bits(b))

std::vector<float> interesting() {
  const float inf = std::numeric_limits<float>::infinity();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<float> v = {0.0f,    -0.0f,   1.0f,     -1.0f,    0.5f,   -0.5f,       1e-38f,
                          -1e-38f, 1e-45f,  -1e-45f,  3.4e38f,  -3.4e38f, inf,       -inf,
                          nan,     -nan,    123.456f, -123.456f, 2.5e-3f, 1.0000001f, 90.0f};
  for (int i = -40; i <= 40; ++i) v.push_back(static_cast<float>(i) * 0.37f);
  return v;
}

// The expressions the helpers stand for, on floats.
float float_abs(float x) { return x < 0.0f ? -x : x; }
float float_max(float a, float b) { return a > b ? a : b; }
float float_min(float a, float b) { return a < b ? a : b; }
float float_sign(float x) { return x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : 0.0f); }

TEST(SafetyLimits, ComparisonsAreTheFloatOperatorsSignedZeroAndNanIncluded) {
  const auto values = interesting();
  for (float a : values) {
    for (float b : values) {
      EXPECT_EQ(less(a, b), a < b) << a << " " << b;
      EXPECT_EQ(greater(a, b), a > b) << a << " " << b;
      EXPECT_EQ(less_equal(a, b), a <= b) << a << " " << b;
      EXPECT_EQ(greater_equal(a, b), a >= b) << a << " " << b;
      EXPECT_SAME_FLOAT(max_f(a, b), float_max(a, b)) << a << " " << b;
      EXPECT_SAME_FLOAT(min_f(a, b), float_min(a, b)) << a << " " << b;
    }
  }
}

TEST(SafetyLimits, AbsSignAndFinitenessAreTheFloatExpressions) {
  for (float x : interesting()) {
    if (std::isnan(x)) {
      EXPECT_TRUE(std::isnan(abs_f(x)));
    } else {
      EXPECT_SAME_FLOAT(abs_f(x), float_abs(x)) << x;  // -0 stays -0
    }
    EXPECT_SAME_FLOAT(sign_f(x), float_sign(x)) << x;
    EXPECT_EQ(is_finite(x), x - x == 0.0f) << x;
    EXPECT_EQ(is_nan(x), x != x) << x;
  }
}

TEST(SafetyLimits, ExcessContainsAndClampAgreeWithTheRangeOnEveryValue) {
  const LinkLimits range{-10.0f, 90.0f, 10.0f};
  for (float x : interesting()) {
    const bool inside = x >= -10.0f && x <= 90.0f;
    EXPECT_EQ(range.contains(x), inside) << x;
    const float excess = range.excess_deg(x);
    if (std::isnan(x)) {
      EXPECT_EQ(excess, 1.0e30f);
      EXPECT_EQ(range.clamp(x), -10.0f);
    } else if (inside) {
      EXPECT_SAME_FLOAT(excess, 0.0f) << x;
      EXPECT_SAME_FLOAT(range.clamp(x), x) << x;
    } else if (x < -10.0f) {
      EXPECT_SAME_FLOAT(excess, -10.0f - x) << x;
      EXPECT_EQ(range.clamp(x), -10.0f) << x;
    } else {
      EXPECT_SAME_FLOAT(excess, x - 90.0f) << x;
      EXPECT_EQ(range.clamp(x), 90.0f) << x;
    }
  }
}

TEST(SafetyLimits, SignedZeroBoundsTreatBothZerosAsInside) {
  const LinkLimits at_zero{0.0f, -0.0f, 1.0f};  // [+0, -0]: both zeros only
  EXPECT_TRUE(at_zero.contains(0.0f));
  EXPECT_TRUE(at_zero.contains(-0.0f));
  EXPECT_EQ(at_zero.excess_deg(-0.0f), 0.0f);
  EXPECT_FALSE(greater(at_zero.excess_deg(0.0f), -0.0f));  // a -0 margin is a 0 margin
}

}  // namespace
}  // namespace rehap::safety
