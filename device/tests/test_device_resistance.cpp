// Patient resistance (CPM "reverse on load") and the discomfort command:
// stop pushing, back off along a smooth move inside the limits, hold.
#include <gtest/gtest.h>

#include <cmath>

#include "device/resistance.hpp"
#include "host_rig.hpp"

namespace rehap {
namespace {

using device::ResistanceConfig;
using device::ResistanceDetector;
using host::HostRig;

constexpr uint32_t kDtUs = 2500;

class Detector : public ::testing::Test {
 protected:
  void SetUp() override { detector_.configure(ResistanceConfig{}.at_sensitivity(0.5f)); }
  // Feeds `n` periods of one sample of the femur; returns whether it tripped.
  bool feed(int n, float duty, float predicted, float lag_deg, float v_ref = 10.0f) {
    bool tripped = false;
    for (int i = 0; i < n && !tripped; ++i) {
      now_ += kDtUs;
      tripped = detector_.update(0, now_, true, duty, predicted, 50.0f, 50.0f - lag_deg, v_ref);
    }
    return tripped;
  }
  ResistanceDetector detector_;
  uint32_t now_ = 0;
};

TEST_F(Detector, LagAgainstTheMotionTripsAfterTheDebounce) {
  const float lag = detector_.config().link[0].lag_deg;  // 2.5 deg at sensitivity 0.5
  EXPECT_FLOAT_EQ(lag, 2.5f);
  EXPECT_FALSE(feed(20, 0.3f, 0.3f, lag + 0.1f));  // 50 ms of debounce needs 21 samples
  EXPECT_TRUE(feed(1, 0.3f, 0.3f, lag + 0.1f));
  EXPECT_EQ(detector_.last_trip().link, 0u);
  EXPECT_NEAR(detector_.last_trip().lag_deg, lag + 0.1f, 1e-4f);
}

TEST_F(Detector, LagBelowTheThresholdNeverTrips) {
  EXPECT_FALSE(feed(1000, 0.3f, 0.3f, 2.4f));
}

TEST_F(Detector, LeadingTheReferenceIsNotResistance) {
  EXPECT_FALSE(feed(1000, 0.3f, 0.3f, -3.0f));
}

TEST_F(Detector, EffortBeyondThePredictionTrips) {
  const float excess = detector_.config().link[0].duty_excess;  // 0.4 at 0.5
  EXPECT_FALSE(feed(1000, 0.2f + excess - 0.01f, 0.2f, 0.0f));
  EXPECT_TRUE(feed(21, 0.2f + excess + 0.01f, 0.2f, 0.0f));
}

TEST_F(Detector, NothingIsJudgedWhileTheLinkIsNotCommandedToMove) {
  EXPECT_FALSE(feed(1000, 1.0f, 0.0f, 10.0f, 0.1f));
  for (int i = 0; i < 100; ++i) {
    now_ += kDtUs;
    EXPECT_FALSE(detector_.update(0, now_, false, 1.0f, 0.0f, 50.0f, 40.0f, 10.0f));
  }
}

TEST_F(Detector, OneQuietSampleRestartsTheDebounce) {
  for (int round = 0; round < 10; ++round) {
    ASSERT_FALSE(feed(20, 0.3f, 0.3f, 3.0f));
    ASSERT_FALSE(feed(1, 0.3f, 0.3f, 0.0f));
  }
}

TEST_F(Detector, ALinkThatStopsWhileItsReferenceMovesOnTripsWithinTheStoppedTime) {
  // Reference at 9 deg/s, link held still by the patient: the lag is still
  // small (below the lag threshold) when the stopped signal trips.
  float reference = 50.0f;
  bool tripped = false;
  int periods = 0;
  while (!tripped && periods < 400) {
    now_ += kDtUs;
    reference += 9.0f * 0.0025f;
    tripped = detector_.update(0, now_, true, 0.3f, 0.3f, reference, 50.0f, 9.0f);
    ++periods;
  }
  EXPECT_TRUE(tripped);
  EXPECT_EQ(detector_.last_trip().signal, static_cast<uint8_t>(ResistanceDetector::Signal::kStopped));
  EXPECT_LE(static_cast<float>(periods) * 2.5f, 105.0f);
  EXPECT_LT(static_cast<float>(periods) * 2.5f, static_cast<float>(safety::SafetyConfig{}.stall_time_ms))
      << "resistance answers before the stall fault";
}

TEST_F(Detector, SlowRealMotionIsNotStopped) {
  // 1 deg/s, the link following one 0.1 deg count at a time.
  float reference = 50.0f;
  for (int i = 0; i < 4000; ++i) {
    now_ += kDtUs;
    reference += 1.0f * 0.0025f;
    const float measured = std::floor((reference - 0.05f) * 10.0f) / 10.0f;
    ASSERT_FALSE(detector_.update(0, now_, true, 0.2f, 0.2f, reference, measured, 1.0f)) << i;
  }
}

TEST(ResistanceSensitivity, ThresholdsStayBelowTheFollowingErrorFloor) {
  const ResistanceConfig base;
  for (float s = 0.01f; s <= 1.0f; s += 0.01f) {
    const ResistanceConfig c = base.at_sensitivity(s);
    EXPECT_TRUE(c.enabled);
    EXPECT_TRUE(c.valid());
    EXPECT_LT(c.link[0].lag_deg, safety::SafetyConfig{}.following_min_deg);
    EXPECT_GT(c.link[1].lag_deg, 1.0f);
  }
  EXPECT_FALSE(base.at_sensitivity(0.0f).enabled);
  EXPECT_FALSE(base.at_sensitivity(std::nanf("")).enabled);
  EXPECT_FALSE(base.at_sensitivity(1.5f).enabled);
  EXPECT_GT(base.at_sensitivity(0.2f).link[0].lag_deg, base.at_sensitivity(0.8f).link[0].lag_deg)
      << "more sensitive trips sooner";
}

class DeviceResistance : public ::testing::Test {
 protected:
  void start_job(float sensitivity, float femur_from, float femur_to) {
    rig_.plant.link(hal::Link::kFemur).angle_deg = femur_from;
    rig_.plant.link(hal::Link::kTibia).angle_deg = 20.0f;
    rig_.start();
    ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 10.0f, sensitivity));
    rig_.queue_move(1, 8000, femur_to, 20.0f);
    rig_.advance_ms(10);
    ASSERT_EQ(rig_.device.state(), DeviceState::kRunning);
  }
  // The patient stops the femur going up.
  void patient_resists() { rig_.plant.link(hal::Link::kFemur).disturbance_deg_s = -40.0f; }
  void patient_relaxes() { rig_.plant.link(hal::Link::kFemur).disturbance_deg_s = 0.0f; }
  HostRig rig_;
};

TEST_F(DeviceResistance, ResistanceStopsBacksOffFiveDegreesAndHolds) {
  start_job(0.5f, 10.0f, 40.0f);
  rig_.advance_ms(3000);
  patient_resists();
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.resistances.empty(); }, 1000));
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  const auto& event = rig_.host.resistances[0];
  EXPECT_EQ(event.link_mask, protocol::kFemurMask);
  const float stopped_at = event.femur_deg;
  EXPECT_NEAR(stopped_at, rig_.device.measured_deg(hal::Link::kFemur), 0.5f);
  EXPECT_LT(stopped_at, 25.0f) << "caught within ~100 ms, not after a long push";
  patient_relaxes();  // the spasm passes; the device must not go forward again by itself
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.holds_reached.empty(); }, 3000));
  rig_.advance_ms(500);
  EXPECT_NEAR(rig_.device.reference_deg(hal::Link::kFemur), stopped_at - 5.0f, 0.2f);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), stopped_at - 5.0f, 0.5f);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kTibia), 20.0f, 0.3f) << "the tibia was not moving";
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
}

TEST_F(DeviceResistance, ResumeAfterABackOffReturnsAndFinishesTheJob) {
  start_job(0.5f, 10.0f, 40.0f);
  rig_.advance_ms(3000);
  patient_resists();
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.holds_reached.empty(); }, 4000));
  patient_relaxes();
  rig_.host.send(protocol::Resume{});
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 15000));
  rig_.advance_ms(20);
  ASSERT_EQ(rig_.host.completed.size(), 1u);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 40.0f, 1.0f);
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
}

TEST_F(DeviceResistance, BackingOffNearALimitStopsAtTheLimit) {
  start_job(0.5f, 1.0f, 30.0f);
  rig_.advance_ms(1500);  // still within 5 deg of the 0 deg soft limit
  ASSERT_LT(rig_.device.reference_deg(hal::Link::kFemur), 5.0f);
  patient_resists();
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.resistances.empty(); }, 2000));
  float lowest_reference = 1e9f;
  float lowest_measured = 1e9f;
  rig_.run_until(
      [&] {
        lowest_reference = std::fmin(lowest_reference, rig_.device.reference_deg(hal::Link::kFemur));
        lowest_measured = std::fmin(lowest_measured, rig_.device.measured_deg(hal::Link::kFemur));
        return !rig_.host.holds_reached.empty();
      },
      3000);
  rig_.advance_ms(500);
  EXPECT_GE(lowest_reference, 0.0f) << "the back-off never commands beyond the soft limit";
  EXPECT_GE(lowest_measured, -0.5f);
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
}

TEST_F(DeviceResistance, WithSensitivityOffTheFaultsStillCatchAStalledLeg) {
  start_job(0.0f, 10.0f, 40.0f);
  rig_.advance_ms(3000);
  patient_resists();
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kFault; }, 2000));
  EXPECT_TRUE(rig_.host.resistances.empty());
  const safety::FaultCode code = rig_.device.fault().code;
  EXPECT_TRUE(code == safety::FaultCode::kFollowingError || code == safety::FaultCode::kStall)
      << safety::fault_name(code);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceResistance, DiscomfortBacksOffAtOnceLikeResistance) {
  start_job(0.5f, 10.0f, 40.0f);
  rig_.advance_ms(3000);
  const float at = rig_.device.measured_deg(hal::Link::kFemur);
  rig_.host.send(protocol::Discomfort{});
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  ASSERT_EQ(rig_.host.resistances.size(), 1u);
  EXPECT_EQ(rig_.host.resistances[0].link_mask, protocol::kFemurMask);
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.holds_reached.empty(); }, 3000));
  EXPECT_NEAR(rig_.device.reference_deg(hal::Link::kFemur), at - 5.0f, 0.5f);
}

TEST_F(DeviceResistance, DiscomfortWithoutMotionIsRecordedAndChangesNothing) {
  rig_.start();
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.host.send(protocol::Discomfort{});
  rig_.advance_ms(10);
  ASSERT_EQ(rig_.host.resistances.size(), 1u);
  EXPECT_EQ(rig_.host.resistances[0].link_mask, 0u);
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
}

}  // namespace
}  // namespace rehap
