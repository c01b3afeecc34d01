// The bit-pattern float tests agree with the float operators.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "control/units.hpp"

namespace {

using namespace rehap::control;

std::vector<float> interesting() {
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> v = {0.0f, -0.0f, 1.0f, -1.0f, 0.5f, -0.5f, 1e-38f, -1e-38f, 1e-45f, -1e-45f,
                          3.4e38f, -3.4e38f, inf, -inf, 123.456f, -123.456f, 2.5e-3f, 1.0000001f};
  for (int i = -50; i <= 50; ++i) v.push_back(static_cast<float>(i) * 0.37f);
  return v;
}

TEST(ControlUnits, ComparisonsAgreeWithTheOperatorsBarSignedZero) {
  const auto values = interesting();
  for (float a : values) {
    for (float b : values) {
      if (a == 0.0f && b == 0.0f) continue;  // -0 orders below +0 here
      EXPECT_EQ(lt_f(a, b), a < b) << a << " " << b;
      EXPECT_EQ(gt_f(a, b), a > b) << a << " " << b;
      EXPECT_EQ(le_f(a, b), a <= b) << a << " " << b;
      EXPECT_EQ(ge_f(a, b), a >= b) << a << " " << b;
    }
  }
}

TEST(ControlUnits, NanComparesFalseAndClampsToZero) {
  const float nan = std::nanf("");
  EXPECT_FALSE(lt_f(nan, 1.0f));
  EXPECT_FALSE(gt_f(nan, 1.0f));
  EXPECT_FALSE(le_f(1.0f, nan));
  EXPECT_FALSE(ge_f(nan, nan));
  EXPECT_FALSE(is_positive(nan));
  EXPECT_FALSE(is_negative(-nan));
  EXPECT_FALSE(is_finite(nan));
  EXPECT_EQ(clamp_f(nan, -1.0f, 1.0f), 0.0f);
  EXPECT_EQ(sign_f(nan), 0.0f);
}

TEST(ControlUnits, SignTestsAndClamp) {
  for (float x : interesting()) {
    EXPECT_EQ(is_positive(x), x > 0.0f) << x;
    EXPECT_EQ(is_negative(x), x < 0.0f) << x;
    EXPECT_EQ(is_zero(x), x == 0.0f) << x;
    EXPECT_EQ(is_positive_finite(x), x > 0.0f && std::isfinite(x)) << x;
    EXPECT_EQ(abs_f(x), std::fabs(x)) << x;
    EXPECT_EQ(clamp_f(x, -1.0f, 2.0f), std::fmin(std::fmax(x, -1.0f), 2.0f)) << x;
    EXPECT_EQ(sign_f(x), x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : 0.0f)) << x;
  }
}

}  // namespace
