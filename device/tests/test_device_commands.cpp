// The Device through the protocol: every state transition the host can ask
// for, and every refusal, with what the motors do.
#include <gtest/gtest.h>

#include <cmath>

#include "host_rig.hpp"

namespace rehap {
namespace {

using host::HostRig;
using protocol::RejectReason;

class DeviceCommands : public ::testing::Test {
 protected:
  void SetUp() override {
    rig_.plant.link(hal::Link::kFemur).angle_deg = 10.0f;
    rig_.plant.link(hal::Link::kTibia).angle_deg = 20.0f;
    rig_.start();
  }
  const protocol::CommandRejected& last_rejection() const { return rig_.host.rejected.back(); }
  void send_unlock(uint32_t crc) {
    protocol::Unlock u;
    u.config_crc = crc;
    rig_.host.send(u);
    rig_.advance_ms(10);
  }
  void running_job() {
    ASSERT_TRUE(rig_.configure_and_unlock());
    rig_.queue_move(1, 8000, 40.0f, 20.0f);
    rig_.queue_move(2, 8000, 10.0f, 20.0f);
    rig_.advance_ms(3000);
    ASSERT_EQ(rig_.device.state(), DeviceState::kRunning);
  }
  HostRig rig_;
};

TEST_F(DeviceCommands, UnlockBeforeAnyConfigurationIsRefused) {
  send_unlock(0);
  ASSERT_FALSE(rig_.host.rejected.empty());
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
  EXPECT_EQ(last_rejection().detail, static_cast<uint32_t>(device::Refusal::kNotConfigured));
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceCommands, ConfigureAloneDoesNotUnlock) {
  const uint32_t crc = rig_.configure();
  rig_.advance_ms(100);
  EXPECT_TRUE(rig_.device.configured());
  EXPECT_EQ(rig_.device.config_crc(), crc);
  EXPECT_EQ(rig_.host.last_report.config_crc, crc);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceCommands, ConfigureWithABadCrcIsRefused) {
  protocol::Configure c;
  c.femur = {0.0f, 90.0f, 10.0f};
  c.tibia = {0.0f, 90.0f, 10.0f};
  protocol::seal_configure(c);
  c.config_crc ^= 1u;
  rig_.host.send(c);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kConfigCrcMismatch);
  EXPECT_FALSE(rig_.device.configured());
}

TEST_F(DeviceCommands, ConfigureBeyondTheEnvelopeIsRefused) {
  rig_.configure(0.0f, envelope::kFemur.max_deg + 1.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kOutOfLimits);
  EXPECT_FALSE(rig_.device.configured());
  rig_.configure(0.0f, 90.0f, envelope::kFemur.max_speed_deg_s + 1.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kOutOfLimits);
  EXPECT_FALSE(rig_.device.configured());
}

TEST_F(DeviceCommands, UnlockNamingAnotherConfigurationIsRefused) {
  const uint32_t crc = rig_.configure();
  rig_.advance_ms(10);
  send_unlock(crc + 1);
  EXPECT_EQ(last_rejection().reason, RejectReason::kConfigCrcMismatch);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceCommands, UnlockWithTheLegOutsideItsRangeIsRefused) {
  const uint32_t crc = rig_.configure(15.0f, 90.0f);  // femur is at 10
  rig_.advance_ms(10);
  send_unlock(crc);
  EXPECT_EQ(last_rejection().reason, RejectReason::kOutOfLimits);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceCommands, UnlockHoldsTheLegWhereItIs) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
  rig_.advance_ms(1000);
  EXPECT_TRUE(rig_.motor.enabled());
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 10.0f, 0.2f);
  EXPECT_NEAR(rig_.device.reference_deg(hal::Link::kTibia), 20.0f, 0.01f);
}

TEST_F(DeviceCommands, UnlockWhenAlreadyUnlockedIsRefused) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  send_unlock(rig_.device.config_crc());
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
}

TEST_F(DeviceCommands, SegmentsAreRefusedWhileLocked) {
  rig_.configure();
  rig_.advance_ms(10);
  rig_.sync_anchor();
  rig_.queue_move(1, 8000, 40.0f, 20.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
  EXPECT_EQ(last_rejection().detail, 1u);
  EXPECT_EQ(rig_.device.queue().size(), 0u);
}

TEST_F(DeviceCommands, ConfigurationIsRefusedDuringAJob) {
  running_job();
  rig_.configure(0.0f, 80.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
}

TEST_F(DeviceCommands, HoldDeceleratesSmoothlyThenHoldsPosition) {
  running_job();
  rig_.host.send(protocol::Hold{});
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  EXPECT_FALSE(rig_.device.executor().settled()) << "decelerating, not stopped dead";
  ASSERT_TRUE(rig_.run_until([&] { return !rig_.host.holds_reached.empty(); }, 600));
  const float held = rig_.device.reference_deg(hal::Link::kFemur);
  rig_.advance_ms(2000);
  EXPECT_EQ(rig_.device.reference_deg(hal::Link::kFemur), held);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), held, 0.5f);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  EXPECT_EQ(rig_.host.last_report.segment_id, 1u);
}

TEST_F(DeviceCommands, ResumeContinuesTheJobToTheEnd) {
  running_job();
  rig_.host.send(protocol::Hold{});
  rig_.advance_ms(1000);
  rig_.host.send(protocol::Resume{});
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 20000));
  rig_.advance_ms(20);
  ASSERT_EQ(rig_.host.completed.size(), 2u);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 10.0f, 1.0f);
}

TEST_F(DeviceCommands, ResumeOutsideHeldIsRefused) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.host.send(protocol::Resume{});
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
}

TEST_F(DeviceCommands, CancelStopsSmoothlyFlushesTheQueueAndEndsIdle) {
  running_job();
  rig_.host.send(protocol::Cancel{});
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  EXPECT_EQ(rig_.device.queue().size(), 0u);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 700));
  EXPECT_EQ(rig_.device.queue_credits(), device::MotionQueue::kCapacity);
  rig_.advance_ms(3000);
  EXPECT_TRUE(rig_.host.completed.empty()) << "the cancelled job never completes a segment";
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
  // The next job starts where the leg was stopped.
  rig_.sync_anchor();
  rig_.queue_move(10, 8000, 20.0f, 20.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
}

TEST_F(DeviceCommands, SegmentsDuringACancelAreRefused) {
  running_job();
  rig_.host.send(protocol::Cancel{});
  rig_.advance_ms(5);
  rig_.queue_move(3, 8000, 40.0f, 20.0f);
  rig_.advance_ms(5);
  EXPECT_EQ(last_rejection().reason, RejectReason::kWrongState);
}

TEST_F(DeviceCommands, CancelFromHeldFlushesAtOnce) {
  running_job();
  rig_.host.send(protocol::Hold{});
  rig_.advance_ms(1000);
  rig_.host.send(protocol::Cancel{});
  rig_.advance_ms(40);
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
  EXPECT_EQ(rig_.device.queue().size(), 0u);
}

TEST_F(DeviceCommands, StopCommandsAreAcceptedQuietlyWithoutMotion) {
  rig_.host.send(protocol::Hold{});
  rig_.host.send(protocol::Cancel{});
  rig_.advance_ms(10);
  EXPECT_TRUE(rig_.host.rejected.empty());
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceCommands, ADeviceToHostMessageSentToTheDeviceIsRejected) {
  rig_.host.send(protocol::Ack{});
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kUnknownType);
}

TEST_F(DeviceCommands, ReconnectHoldsARunningJobAndNeverRestartsIt) {
  running_job();
  rig_.host.send(protocol::IdentifyRequest{});
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  rig_.advance_ms(3000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld);
  EXPECT_TRUE(rig_.host.completed.empty());
}

TEST_F(DeviceCommands, ReportRateAboveThePdRateIsRefused) {
  protocol::SetReportRate rate;
  rate.report_rate_hz = 1000;
  rig_.host.send(rate);
  rig_.advance_ms(10);
  EXPECT_EQ(last_rejection().reason, RejectReason::kOutOfRange);
}

}  // namespace
}  // namespace rehap
