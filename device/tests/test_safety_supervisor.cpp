// The safety supervisor: every fault trips at its threshold and not below,
// debounced ones only after their time, all of them latch, and clear-fault
// is refused while the cause persists.
#include <gtest/gtest.h>

#include <cmath>

#include "safety/supervisor.hpp"

namespace rehap::safety {
namespace {

constexpr uint32_t kPeriodUs = 2500;  // PD period
constexpr float kVmax = 10.0f;

class SupervisorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    soft_[0] = LinkLimits{0.0f, 90.0f, kVmax};
    soft_[1] = LinkLimits{0.0f, 100.0f, kVmax};
    const float cpd[2] = {10.0f, 10.0f};
    sup_.configure(SafetyConfig{}, soft_, cpd, 0.0025f);
    input_.motors_enabled = true;
    for (LinkSample& s : input_.link) {
      s.measured_deg = 45.0f;
      s.reference_deg = 45.0f;
      s.count = 450;
    }
    sup_.host_contact(0);
  }

  // Feeds `periods` PD periods of the current input; returns the fault code
  // after the last one.
  FaultCode run(int periods) {
    FaultCode code = FaultCode::kNone;
    for (int i = 0; i < periods; ++i) {
      input_.now_us += kPeriodUs;
      sup_.host_contact(input_.now_us);
      code = sup_.check(input_).code;
    }
    return code;
  }
  // How many periods a debounce of `ms` needs: the first sample starts it.
  static int periods_for_ms(uint32_t ms) { return static_cast<int>(ms * 1000 / kPeriodUs) + 1; }

  LinkLimits soft_[2];
  Supervisor sup_;
  SupervisorInput input_;
};

TEST_F(SupervisorTest, QuietSampleTripsNothing) { EXPECT_EQ(run(1000), FaultCode::kNone); }

TEST_F(SupervisorTest, SoftLimitTripsInTheSamePeriodJustBeyondTheMargin) {
  input_.link[0].measured_deg = 90.0f + 2.0f;
  input_.link[0].reference_deg = 90.0f;
  EXPECT_EQ(run(200), FaultCode::kNone);  // exactly at soft limit + 2 deg: allowed
  input_.link[0].measured_deg = 92.01f;
  EXPECT_EQ(run(1), FaultCode::kSoftLimit);
  EXPECT_EQ(sup_.fault().link, 0u);
}

TEST_F(SupervisorTest, SoftLimitBelowTheMinimumTripsToo) {
  input_.link[1].measured_deg = -2.01f;
  input_.link[1].reference_deg = 0.0f;
  EXPECT_EQ(run(1), FaultCode::kSoftLimit);
  EXPECT_EQ(sup_.fault().link, 1u);
}

TEST_F(SupervisorTest, HardEnvelopeTripsBeyondItsMargin) {
  const LinkLimits hard[2] = {hard_envelope(hal::Link::kFemur), hard_envelope(hal::Link::kTibia)};
  const float cpd[2] = {10.0f, 10.0f};
  sup_.configure(SafetyConfig{}, hard, cpd, 0.0025f);
  input_.link[0].measured_deg = hard[0].max_deg + 1.0f;
  input_.link[0].reference_deg = hard[0].max_deg;
  EXPECT_EQ(run(10), FaultCode::kNone);
  input_.link[0].measured_deg = hard[0].max_deg + 1.01f;
  EXPECT_EQ(run(1), FaultCode::kHardEnvelope);
}

// Overspeed has its own file: test_safety_overspeed.cpp.

TEST_F(SupervisorTest, FollowingErrorAtRestTripsAboveFourDegreesAfterOneHundredMs) {
  input_.link[0].measured_deg = 45.0f - 4.0f;
  EXPECT_EQ(run(400), FaultCode::kNone);
  input_.link[0].measured_deg = 45.0f - 4.1f;
  EXPECT_EQ(run(periods_for_ms(100) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kFollowingError);
}

TEST_F(SupervisorTest, FollowingErrorWindowScalesWithCommandedSpeed) {
  input_.link[1].reference_velocity_deg_s = kVmax;  // window = 8 deg
  input_.link[1].measured_deg = 45.0f - 7.9f;
  EXPECT_EQ(run(400), FaultCode::kNone);
  input_.link[1].measured_deg = 45.0f - 8.1f;
  EXPECT_EQ(run(periods_for_ms(100) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kFollowingError);
}

TEST_F(SupervisorTest, StallTripsAfterTwoHundredMsOnceTheReferenceHasLeft) {
  // 10 counts per degree: the reference leaves by more than 3 counts at once.
  input_.link[0].duty = 0.30f;
  input_.link[0].reference_deg = 45.5f;
  EXPECT_EQ(run(periods_for_ms(200) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kStall);
}

TEST_F(SupervisorTest, StallAtAStillReferenceTripsAfterOneSecond) {
  // Pushing hard where nothing should move: the worm would hold for free.
  input_.link[0].duty = 0.30f;
  EXPECT_EQ(run(periods_for_ms(1000) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kStall);
}

TEST_F(SupervisorTest, StallWaitsForACreepingReferenceToLeaveByThreeCounts) {
  // 1 deg/s: the reference needs 300 ms to be more than 3 counts away, then
  // the 200 ms (already elapsed) trip at once: 301 ms, not 200 ms.
  input_.link[0].duty = 0.6f;
  int periods = 0;
  FaultCode code = FaultCode::kNone;
  while (code == FaultCode::kNone && periods < 1000) {
    input_.link[0].reference_deg += 1.0f * 0.0025f;
    code = run(1);
    ++periods;
  }
  EXPECT_EQ(code, FaultCode::kStall);
  EXPECT_GE(periods, 120);
  EXPECT_LE(periods, 125);
}

TEST_F(SupervisorTest, StallIgnoresDutyBelowThirtyPercent) {
  input_.link[0].duty = 0.29f;
  input_.link[0].reference_deg = 46.0f;
  EXPECT_EQ(run(1000), FaultCode::kNone);
}

TEST_F(SupervisorTest, StallToleratesTwoCountsButNotSlowRealMotion) {
  input_.link[0].duty = -0.8f;
  input_.link[0].reference_deg = 44.0f;
  // Two counts of jitter inside the window still count as "not moving".
  for (int i = 0; i < periods_for_ms(200) - 1; ++i) {
    input_.link[0].count = 450 + (i % 3);
    ASSERT_EQ(run(1), FaultCode::kNone);
  }
  input_.link[0].count = 451;
  EXPECT_EQ(run(1), FaultCode::kStall);
}

TEST_F(SupervisorTest, ALinkFollowingASlowReferenceUnderHeavyLoadIsNotAStall) {
  // A heavy leg lifted: 90 % duty, the reference accelerating from 0.25 deg/s
  // (a count every 400 ms) and the link one count behind it all the way (the
  // fixed 200 ms window tripped here at every loaded move's start and end).
  input_.link[0].duty = 0.9f;
  double reference = 45.0;
  for (int i = 520; i < 2400; ++i) {
    const double t = i * 0.0025;
    reference = 45.0 + 0.05 * t * t * t;  // 0.3 deg after 1.8 s, 5.4 deg/s at 6 s
    input_.link[0].reference_deg = static_cast<float>(reference);
    input_.link[0].count = static_cast<int32_t>(std::floor(reference * 10.0)) - 1;
    input_.link[0].measured_deg = static_cast<float>(input_.link[0].count) / 10.0f;
    input_.link[0].reference_velocity_deg_s = static_cast<float>(0.15 * t * t);
    ASSERT_EQ(run(1), FaultCode::kNone) << i;
  }
}

TEST_F(SupervisorTest, SlowButRealMotionIsNotAStall) {
  input_.link[0].duty = 0.9f;
  for (int i = 0; i < 2000; ++i) {
    input_.link[0].count = 450 + i / 20;  // 3 counts every 60 periods (150 ms)
    ASSERT_EQ(run(1), FaultCode::kNone) << i;
  }
}

TEST_F(SupervisorTest, RunawayTripsWhenTheLinkMovesAgainstTheDrive) {
  input_.link[1].duty = 0.3f;
  input_.link[1].measured_velocity_deg_s = -4.0f;
  EXPECT_EQ(run(periods_for_ms(100) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kRunaway);
}

TEST_F(SupervisorTest, RunawayIgnoresMotionWithTheDriveAndWeakDrive) {
  SafetyConfig no_stall;
  no_stall.stall_duty = 1.0f;  // the counts stand still here: keep the stall monitor out of it
  const float cpd[2] = {10.0f, 10.0f};
  sup_.configure(no_stall, soft_, cpd, 0.0025f);
  input_.link[1].duty = 0.3f;
  input_.link[1].measured_velocity_deg_s = 4.0f;
  EXPECT_EQ(run(200), FaultCode::kNone);
  input_.link[1].duty = 0.2f;
  input_.link[1].measured_velocity_deg_s = -4.0f;
  EXPECT_EQ(run(200), FaultCode::kNone);
  input_.link[1].duty = 0.3f;
  input_.link[1].measured_velocity_deg_s = -2.9f;
  EXPECT_EQ(run(200), FaultCode::kNone);
}

TEST_F(SupervisorTest, QuadratureErrorTripsAtOnceEvenWithMotorsOff) {
  input_.motors_enabled = false;
  input_.link[1].quadrature_error = true;
  EXPECT_EQ(run(1), FaultCode::kEncoderQuadrature);
  EXPECT_EQ(sup_.fault().link, 1u);
}

TEST_F(SupervisorTest, EncoderJumpTripsOnAStepNoLinkCanMake) {
  run(1);
  input_.link[0].count += 3;  // 3 counts = 0.3 deg in 2.5 ms = 120 deg/s: the limit
  EXPECT_EQ(run(1), FaultCode::kNone);
  input_.link[0].count += 4;
  EXPECT_EQ(run(1), FaultCode::kEncoderJump);
}

// The jump check compares counts in integers below the threshold: it must
// trip exactly where float(step) > threshold does, at every encoder scale
// (the thresholds of the large ones are beyond float's integers).
TEST_F(SupervisorTest, EncoderJumpTripsExactlyWhereTheFloatComparisonDoesAtEveryScale) {
  const SafetyConfig config;
  for (const float cpd : {1.0f, 10.0f, 11.377f, 1000.0f, 123456.7f, 1.0e8f}) {
    const float threshold =
        std::fmax(static_cast<float>(config.encoder_jump_counts),
                  config.encoder_jump_speed_deg_s * 0.0025f * cpd);
    const auto floor_step = static_cast<int32_t>(threshold);
    for (int32_t step = floor_step - 2; step <= floor_step + 2; ++step) {
      if (step < 0) continue;
      const float cpds[2] = {cpd, cpd};
      Supervisor sup;
      sup.configure(config, soft_, cpds, 0.0025f);
      SupervisorInput in;  // motors off: only the encoder checks run
      in.now_us = 2500;
      in.link[0].count = 1;
      ASSERT_EQ(sup.check(in).code, FaultCode::kNone);
      in.now_us += 2500;
      in.link[0].count = 1 + step;
      const bool expected = static_cast<float>(step) > threshold;
      EXPECT_EQ(sup.check(in).code == FaultCode::kEncoderJump, expected)
          << "cpd " << cpd << " step " << step << " threshold " << threshold;
    }
  }
}

TEST_F(SupervisorTest, MotionMonitorsSleepWhileTheMotorsAreOff) {
  input_.motors_enabled = false;
  input_.link[0].measured_deg = 200.0f;  // beyond everything
  input_.link[0].measured_velocity_deg_s = 100.0f;
  input_.link[0].duty = 1.0f;
  EXPECT_EQ(run(1000), FaultCode::kNone);
}

TEST_F(SupervisorTest, DebounceRestartsWhenTheMotorsComeBack) {
  input_.link[0].measured_deg = 45.0f - 5.0f;
  run(periods_for_ms(100) - 1);
  input_.motors_enabled = false;
  run(1);
  input_.motors_enabled = true;
  EXPECT_EQ(run(periods_for_ms(100) - 1), FaultCode::kNone);
  EXPECT_EQ(run(1), FaultCode::kFollowingError);
}

TEST_F(SupervisorTest, HostSilenceRequestsHoldAtThreeHundredMsAndFaultsAtOneSecond) {
  sup_.host_contact(input_.now_us);
  const uint32_t t0 = input_.now_us;
  EXPECT_FALSE(sup_.host_hold_due(t0 + 299000));
  EXPECT_TRUE(sup_.host_hold_due(t0 + 300000));
  input_.now_us = t0 + 999000;
  EXPECT_EQ(sup_.check(input_).code, FaultCode::kNone);
  input_.now_us = t0 + 1000000;
  EXPECT_EQ(sup_.check(input_).code, FaultCode::kHostSilence);
}

TEST_F(SupervisorTest, HostSilenceDoesNotMatterWithTheMotorsOff) {
  input_.motors_enabled = false;
  sup_.host_contact(0);
  input_.now_us = 5000000;
  EXPECT_EQ(sup_.check(input_).code, FaultCode::kNone);
}

TEST_F(SupervisorTest, NonFiniteDutyIsAnInternalFault) {
  input_.link[0].duty = std::nanf("");
  EXPECT_EQ(run(1), FaultCode::kInternal);
}

TEST_F(SupervisorTest, FaultsLatchAndTheFirstOneWins) {
  input_.link[0].measured_deg = 95.0f;
  ASSERT_EQ(run(1), FaultCode::kSoftLimit);
  input_.link[0].measured_deg = 45.0f;
  sup_.trip(FaultCode::kEmergencyStop, kNoLink, 0.0f, input_.now_us);
  EXPECT_EQ(run(100), FaultCode::kSoftLimit);
  const float cpd[2] = {10.0f, 10.0f};
  sup_.configure(SafetyConfig{}, soft_, cpd, 0.0025f);
  EXPECT_TRUE(sup_.latched()) << "reconfiguring must never clear a fault";
}

TEST_F(SupervisorTest, ClearIsRefusedWhileTheLegIsStillBeyondItsLimit) {
  input_.link[0].measured_deg = 95.0f;
  ASSERT_EQ(run(1), FaultCode::kSoftLimit);
  EXPECT_TRUE(sup_.cause_persists(input_));
  EXPECT_FALSE(sup_.clear(input_));
  EXPECT_TRUE(sup_.latched());
  input_.link[0].measured_deg = 91.0f;  // back inside limit + margin
  EXPECT_TRUE(sup_.clear(input_));
  EXPECT_FALSE(sup_.latched());
}

TEST_F(SupervisorTest, ClearIsRefusedWhileTheDecoderStillFlagsErrors) {
  input_.link[0].quadrature_error = true;
  ASSERT_EQ(run(1), FaultCode::kEncoderQuadrature);
  EXPECT_FALSE(sup_.clear(input_));
  input_.link[0].quadrature_error = false;
  EXPECT_TRUE(sup_.clear(input_));
}

TEST_F(SupervisorTest, DefaultsAreValidAndBrokenThresholdsAreNot) {
  EXPECT_TRUE(SafetyConfig{}.valid());
  SafetyConfig c;
  c.host_fault_ms = c.host_hold_ms;
  EXPECT_FALSE(c.valid());
  c = SafetyConfig{};
  c.following_min_deg = std::nanf("");
  EXPECT_FALSE(c.valid());
  c = SafetyConfig{};
  c.overspeed_fast_window_ms = 0;
  EXPECT_FALSE(c.valid());
  c = SafetyConfig{};
  c.overspeed_window_ms = c.overspeed_fast_window_ms - 1;  // the long window shorter than the fast one
  EXPECT_FALSE(c.valid());
}

}  // namespace
}  // namespace rehap::safety
