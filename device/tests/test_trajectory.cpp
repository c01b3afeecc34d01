// The firmware's float trajectory against the paper's eq. 3 computed in
// rational arithmetic (routines/vectors/trajectory.json).
//
// Tolerances, and why:
//  - position: 1e-6 * |delta| + 4 ulp of the angle. The shape is a sum of
//    positive terms (see trajectory.hpp), measured worst 2.9e-7 absolute over
//    10^6 points; the angle itself is a float (ulp 1.5e-5 deg at 135 deg).
//  - velocity: 2e-6 * |delta| / T + 1e-6 deg/s. shape_rate is a product of
//    factors (relative error ~10 ulp) times |delta| / T, and s = t/T is
//    rounded once (d rate/ds <= 8, so 1 ulp of s moves it by < 1e-6).
//  - acceleration: 2e-5 * |delta| / T^2 + 1e-6 deg/s^2: same reasoning, the
//    second derivative has a slope up to ~75 in s.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "control/trajectory.hpp"

namespace {

using rehap::control::Move;

nlohmann::json load_vectors() {
  std::ifstream in(REHAP_TRAJECTORY_VECTORS);
  EXPECT_TRUE(in.good()) << "cannot open " << REHAP_TRAJECTORY_VECTORS;
  return nlohmann::json::parse(in);
}

float ulp_of(float x) {
  const float a = std::fabs(x);
  return std::nextafter(a, 2.0f * a + 1.0f) - a;
}

TEST(Trajectory, MatchesExactVectorsWithinFloatTolerance) {
  const nlohmann::json doc = load_vectors();
  ASSERT_GE(doc["vectors"].size(), 70u);
  for (const auto& v : doc["vectors"]) {
    const Move move{v["start_deg"].get<float>(), v["end_deg"].get<float>(),
                    v["duration_s"].get<float>()};
    const float t_s = v["t_s"].get<float>();
    const double delta = std::fabs(static_cast<double>(move.end_deg - move.start_deg));
    const double duration = static_cast<double>(move.duration_s);
    const double expected_pos = v["position_deg"].get<double>();
    const double pos_tol =
        1e-6 * delta + 4.0 * static_cast<double>(ulp_of(static_cast<float>(expected_pos)));
    const double vel_tol = 2e-6 * delta / duration + 1e-6;
    const double acc_tol = 2e-5 * delta / (duration * duration) + 1e-6;
    SCOPED_TRACE(v.dump());
    EXPECT_NEAR(static_cast<double>(move.position_deg(t_s)), expected_pos, pos_tol);
    EXPECT_NEAR(static_cast<double>(move.velocity_deg_s(t_s)), v["velocity_deg_s"].get<double>(),
                vel_tol);
    EXPECT_NEAR(static_cast<double>(move.acceleration_deg_s2(t_s)),
                v["acceleration_deg_s2"].get<double>(), acc_tol);
  }
}

TEST(Trajectory, ShapeIsThePapersPolynomialAsWritten) {
  // The firmware evaluates the inner factor in u = 1 - s; this checks it is
  // the paper's polynomial, evaluated as written in double.
  for (int i = 0; i <= 10000; ++i) {
    const float s = static_cast<float>(i) * 1e-4f;
    const double sd = static_cast<double>(s);
    const double as_written =
        std::pow(sd, 5) * (252.0 - 1050.0 * sd + 1800.0 * sd * sd - 1575.0 * std::pow(sd, 3) +
                           700.0 * std::pow(sd, 4) - 126.0 * std::pow(sd, 5));
    EXPECT_NEAR(static_cast<double>(rehap::control::trajectory_shape(s)), as_written, 5e-7)
        << "at s = " << s;
  }
}

TEST(Trajectory, NeverOvershootsTheTarget) {
  for (int i = 0; i <= 100000; ++i) {
    const float shape = rehap::control::trajectory_shape(static_cast<float>(i) * 1e-5f);
    EXPECT_GE(shape, 0.0f);
    EXPECT_LE(shape, 1.0f);
  }
}

TEST(Trajectory, ShapeAtHalfIsTheAsymmetricValue) {
  const nlohmann::json doc = load_vectors();
  EXPECT_NEAR(static_cast<double>(rehap::control::trajectory_shape(0.5f)),
              doc["shape_at_half"].get<double>(), 2e-6);
}

TEST(Trajectory, PeakSpeedFactorMatchesVectors) {
  const nlohmann::json doc = load_vectors();
  EXPECT_NEAR(static_cast<double>(rehap::control::kPeakSpeedFactor),
              doc["peak_speed_factor"].get<double>(), 1e-6);
  EXPECT_NEAR(static_cast<double>(rehap::control::trajectory_shape_rate(rehap::control::kPeakSpeedS)),
              doc["peak_speed_factor"].get<double>(), 2e-6);
}

TEST(Trajectory, PeakAccelerationFactorIsTheMaximumOfTheSecondDerivative) {
  using namespace rehap::control;
  const double exact_s = (8.0 - std::sqrt(10.0)) / 18.0;
  EXPECT_NEAR(static_cast<double>(kPeakAccelerationS), exact_s, 1e-7);
  EXPECT_NEAR(static_cast<double>(trajectory_shape_rate2(kPeakAccelerationS)),
              static_cast<double>(kPeakAccelerationFactor), 1e-5);
  EXPECT_NEAR(static_cast<double>(-trajectory_shape_rate2(kPeakDecelerationS)),
              static_cast<double>(kPeakDecelerationFactor), 1e-5);
  float largest = 0.0f;
  for (int i = 0; i <= 100000; ++i) {
    largest = std::fmax(largest, std::fabs(trajectory_shape_rate2(static_cast<float>(i) * 1e-5f)));
  }
  EXPECT_NEAR(static_cast<double>(largest), static_cast<double>(kPeakAccelerationFactor), 1e-4);
}

TEST(Trajectory, EndsExactlyAtTheTargetAndHoldsThere) {
  const Move move{-5.0f, 115.0f, 12.0f};
  EXPECT_EQ(move.position_deg(12.0f), 115.0f);
  EXPECT_EQ(move.position_deg(1000.0f), 115.0f);
  EXPECT_EQ(move.velocity_deg_s(12.0f), 0.0f);
  EXPECT_EQ(move.acceleration_deg_s2(13.0f), 0.0f);
  EXPECT_EQ(move.position_deg(0.0f), -5.0f);
  EXPECT_EQ(move.position_deg(-1.0f), -5.0f);
  EXPECT_EQ(move.velocity_deg_s(-1.0f), 0.0f);
}

TEST(Trajectory, NanTimeGivesTheStartNotNan) {
  const Move move{10.0f, 20.0f, 2.0f};
  EXPECT_EQ(move.position_deg(std::nanf("")), 10.0f);
  EXPECT_EQ(move.velocity_deg_s(std::nanf("")), 0.0f);
}

TEST(Trajectory, ZeroDurationMoveIsAlreadyAtItsEnd) {
  const Move move{10.0f, 20.0f, 0.0f};
  EXPECT_EQ(move.position_deg(0.0f), 20.0f);
  EXPECT_EQ(move.velocity_deg_s(0.0f), 0.0f);
  EXPECT_EQ(move.peak_speed_deg_s(), 0.0f);
}

TEST(Trajectory, IsMonotonicInFloat) {
  // The reference must never step back by more than float rounding (the
  // shape's absolute error is < 3e-7, so two samples may disagree by 6e-7,
  // 0.0001 deg on a 140 deg move); the as-written form stepped back 1e-4.
  float previous = 0.0f;
  for (int i = 0; i <= 100000; ++i) {
    const float now = rehap::control::trajectory_shape(static_cast<float>(i) * 1e-5f);
    EXPECT_GE(now + 6e-7f, previous) << "at s = " << static_cast<float>(i) * 1e-5f;
    previous = std::fmax(previous, now);
  }
}

TEST(Trajectory, PeakSpeedBoundsEveryVelocity) {
  const Move move{0.0f, 90.0f, 10.0f};
  float fastest = 0.0f;
  for (int i = 0; i <= 10000; ++i) {
    fastest = std::fmax(fastest, std::fabs(move.velocity_deg_s(static_cast<float>(i) * 1e-3f)));
  }
  EXPECT_LE(fastest, move.peak_speed_deg_s() * (1.0f + 1e-6f));
  EXPECT_NEAR(fastest, move.peak_speed_deg_s(), 1e-3f);
  EXPECT_NEAR(rehap::control::shortest_duration_s(90.0f, move.peak_speed_deg_s()), 10.0f, 1e-5f);
}

}  // namespace

namespace {

TEST(Trajectory, SampleAgreesWithTheThreeCallsAndTheVectors) {
  const nlohmann::json doc = load_vectors();
  for (const auto& v : doc["vectors"]) {
    const Move move{v["start_deg"].get<float>(), v["end_deg"].get<float>(), v["duration_s"].get<float>()};
    const float t_s = v["t_s"].get<float>();
    const rehap::control::MoveSample s = move.sample(t_s);
    const double delta = std::fabs(static_cast<double>(move.end_deg - move.start_deg));
    const double duration = static_cast<double>(move.duration_s);
    SCOPED_TRACE(v.dump());
    EXPECT_NEAR(static_cast<double>(s.position_deg), static_cast<double>(move.position_deg(t_s)),
                1e-6 * delta + 4.0 * static_cast<double>(ulp_of(s.position_deg)));
    EXPECT_NEAR(static_cast<double>(s.velocity_deg_s), v["velocity_deg_s"].get<double>(),
                2e-6 * delta / duration + 1e-6);
    EXPECT_NEAR(static_cast<double>(s.acceleration_deg_s2), v["acceleration_deg_s2"].get<double>(),
                2e-5 * delta / (duration * duration) + 1e-6);
  }
  const Move move{-5.0f, 115.0f, 12.0f};
  EXPECT_EQ(move.sample(12.0f).position_deg, 115.0f);
  EXPECT_EQ(move.sample(-1.0f).position_deg, -5.0f);
  EXPECT_EQ(move.sample(std::nanf("")).position_deg, -5.0f);
}

}  // namespace
