// Faults through the whole Device: the motors are cut within one PD period,
// the fault latches, clear-fault is refused while the cause persists, and
// nothing restarts motion by itself after a fault, a reset or a reconnect.
#include <gtest/gtest.h>

#include <cmath>

#include "host_rig.hpp"

namespace rehap {
namespace {

using host::HostRig;
using protocol::RejectReason;
using safety::FaultCode;

constexpr uint32_t kPdPeriodUs = 2500;

class DeviceSafety : public ::testing::Test {
 protected:
  void SetUp() override {
    rig_.plant.link(hal::Link::kFemur).angle_deg = 10.0f;
    rig_.plant.link(hal::Link::kTibia).angle_deg = 20.0f;
    rig_.start();
  }
  void running_job() {
    ASSERT_TRUE(rig_.configure_and_unlock());
    rig_.queue_move(1, 8000, 40.0f, 50.0f);
    rig_.advance_ms(3000);
    ASSERT_EQ(rig_.device.state(), DeviceState::kRunning);
  }
  void clear(FaultCode code) {
    protocol::ClearFault c;
    c.fault_code = static_cast<uint16_t>(code);
    rig_.host.send(c);
    rig_.advance_ms(10);
  }
  // Moves the femur as an outside force would (the plant's worm gear cannot
  // be back-driven, so tests move it directly), at speed_deg_s, until the
  // angle passes target_deg or the motors go off. Returns the time the angle
  // first passed `mark_deg`.
  uint32_t drag_femur(float target_deg, float speed_deg_s, float mark_deg) {
    uint32_t marked_us = 0;
    const float step = speed_deg_s * static_cast<float>(HostRig::kStepUs) * 1.0e-6f;
    float& angle = rig_.plant.link(hal::Link::kFemur).angle_deg;
    while (angle < target_deg && rig_.motor.enabled()) {
      angle += step;
      if (marked_us == 0 && angle >= mark_deg) marked_us = rig_.clock.now_us();
      rig_.advance_us(HostRig::kStepUs);
    }
    return marked_us;
  }
  // Advances until the motors are off; returns how long that took (us).
  uint32_t time_to_motors_off(uint32_t timeout_ms = 100) {
    const uint32_t t0 = rig_.clock.now_us();
    rig_.run_until([&] { return !rig_.motor.enabled(); }, timeout_ms);
    return rig_.motor.disabled_at_us() - t0;
  }
  HostRig rig_;
};

TEST_F(DeviceSafety, MotorsAreOffFromConstructionToUnlock) {
  EXPECT_GE(rig_.motor.disable_calls(), 1u);
  EXPECT_EQ(rig_.motor.set_duty_calls(), 0u);
  rig_.configure();
  rig_.advance_ms(1000);
  EXPECT_EQ(rig_.motor.set_duty_calls(), 0u);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceSafety, EstopCutsTheMotorsAtOnceAndLatches) {
  running_job();
  rig_.host.send(protocol::Estop{});
  const uint32_t took = time_to_motors_off();
  EXPECT_LE(took, kPdPeriodUs);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kEmergencyStop);
  rig_.advance_ms(20);
  ASSERT_EQ(rig_.host.faults.size(), 1u);
  EXPECT_EQ(rig_.host.faults[0].fault_code, static_cast<uint16_t>(FaultCode::kEmergencyStop));
  EXPECT_EQ(rig_.host.last_report.fault_code, static_cast<uint16_t>(FaultCode::kEmergencyStop));
  EXPECT_EQ(rig_.host.last_report.counters.faults_raised, 1u);
  // Latched: the queue is gone and nothing moves the leg.
  EXPECT_EQ(rig_.device.queue().size(), 0u);
  rig_.host.send(protocol::Resume{});
  rig_.advance_ms(2000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceSafety, AnEstopThatOvertakesALostFrameStopsAtOnce) {
  running_job();
  rig_.host.set_next_seq(static_cast<uint8_t>(rig_.host.next_seq() + 3));  // three frames lost
  rig_.host.send(protocol::Estop{});
  const uint32_t took = time_to_motors_off();
  EXPECT_LE(took, kPdPeriodUs);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kEmergencyStop);
}

TEST_F(DeviceSafety, ALocalEmergencyStopIsTheSameAsTheHosts) {
  running_job();
  rig_.device.emergency_stop();
  EXPECT_FALSE(rig_.motor.enabled());
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kEmergencyStop);
}

TEST_F(DeviceSafety, ClearFaultLeadsToLockedAndNothingMovesUntilUnlock) {
  running_job();
  rig_.host.send(protocol::Estop{});
  rig_.advance_ms(10);
  clear(FaultCode::kEmergencyStop);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kNone);
  const uint32_t duty_calls = rig_.motor.set_duty_calls();
  rig_.advance_ms(3000);
  EXPECT_EQ(rig_.motor.set_duty_calls(), duty_calls);
  EXPECT_FALSE(rig_.motor.enabled());
  EXPECT_TRUE(rig_.host.completed.empty());
  // A fresh unlock is what releases motion; the old job is gone.
  protocol::Unlock u;
  u.config_crc = rig_.device.config_crc();
  rig_.host.send(u);
  rig_.advance_ms(1000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
  EXPECT_EQ(rig_.device.executor().segment_id(), 0u);
}

TEST_F(DeviceSafety, ClearFaultNamingAnotherFaultIsRefused) {
  running_job();
  rig_.host.send(protocol::Estop{});
  rig_.advance_ms(10);
  clear(FaultCode::kStall);
  EXPECT_EQ(rig_.host.rejected.back().reason, RejectReason::kFaultMismatch);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
}

TEST_F(DeviceSafety, ClearFaultWithoutAFaultIsRefused) {
  clear(FaultCode::kNone);
  EXPECT_EQ(rig_.host.rejected.back().reason, RejectReason::kWrongState);
}

TEST_F(DeviceSafety, SoftLimitBreachCutsTheMotorsWithinOnePdPeriod) {
  rig_.plant.link(hal::Link::kFemur).angle_deg = 89.0f;
  rig_.plant.publish();
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 30.0f));
  rig_.advance_ms(100);
  // Something pushes the leg past its range; the encoder reads 92.1 deg
  // (one count beyond soft limit + 2 deg) from 92.05 deg on.
  const uint32_t crossed_us = drag_femur(93.0f, 20.0f, 92.05f);
  ASSERT_NE(crossed_us, 0u);
  EXPECT_FALSE(rig_.motor.enabled());
  EXPECT_LE(rig_.motor.disabled_at_us() - crossed_us, kPdPeriodUs);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kSoftLimit);
  EXPECT_EQ(rig_.device.fault().link, 0u);
}

TEST_F(DeviceSafety, SoftLimitWithinTheMarginDoesNotTrip) {
  rig_.plant.link(hal::Link::kFemur).angle_deg = 89.0f;
  rig_.plant.publish();
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 30.0f));
  rig_.advance_ms(100);
  ASSERT_TRUE(rig_.motor.enabled());
  drag_femur(91.9f, 20.0f, 91.9f);
  rig_.advance_ms(50);
  EXPECT_NE(rig_.device.fault().code, FaultCode::kSoftLimit);
}

TEST_F(DeviceSafety, ClearFaultIsRefusedWhileTheLegIsBeyondItsLimit) {
  rig_.plant.link(hal::Link::kFemur).angle_deg = 89.0f;
  rig_.plant.publish();
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 30.0f));
  rig_.advance_ms(100);
  ASSERT_TRUE(rig_.motor.enabled());
  drag_femur(93.0f, 20.0f, 93.0f);
  rig_.plant.link(hal::Link::kFemur).angle_deg = 93.0f;  // and beyond, with the motors off
  rig_.advance_ms(10);
  ASSERT_EQ(rig_.device.fault().code, FaultCode::kSoftLimit);
  clear(FaultCode::kSoftLimit);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  EXPECT_EQ(rig_.host.rejected.back().reason, RejectReason::kOutOfLimits);
  EXPECT_EQ(rig_.host.rejected.back().detail, static_cast<uint32_t>(device::Refusal::kCausePersists));
  // The therapist moves the leg back (motors off, by hand or by service).
  rig_.plant.link(hal::Link::kFemur).angle_deg = 89.0f;
  rig_.advance_ms(10);
  clear(FaultCode::kSoftLimit);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceSafety, ALegBeyondItsRangeIsRecoveredByAWiderConfiguration) {
  rig_.plant.link(hal::Link::kFemur).angle_deg = 89.0f;
  rig_.plant.publish();
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 30.0f));
  rig_.advance_ms(100);
  drag_femur(93.0f, 20.0f, 93.0f);
  // On to 93 deg with the motors off, at a speed a leg can move (a jump
  // would be an encoder fault and lose the position).
  for (float& a = rig_.plant.link(hal::Link::kFemur).angle_deg; a < 93.0f; a += 0.001f) {
    rig_.advance_us(HostRig::kStepUs);
  }
  rig_.advance_ms(10);
  ASSERT_EQ(rig_.device.fault().code, FaultCode::kSoftLimit);
  // The therapist widens the range to include the leg: still latched.
  const uint32_t crc = rig_.configure(0.0f, 95.0f, 10.0f);
  rig_.advance_ms(10);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  clear(FaultCode::kSoftLimit);
  ASSERT_EQ(rig_.device.state(), DeviceState::kLocked);
  protocol::Unlock u;
  u.config_crc = crc;
  rig_.host.send(u);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 100));
  rig_.sync_anchor();
  rig_.queue_move(1, 4000, 85.0f, rig_.anchor_deg(hal::Link::kTibia));
  ASSERT_TRUE(rig_.run_until([&] { return rig_.host.completed.size() == 1; }, 6000));
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 85.0f, 1.0f);
}

TEST_F(DeviceSafety, AStuckEncoderWhileMovingFaultsAndCutsTheMotors) {
  running_job();
  rig_.encoder.set_stuck(hal::Link::kFemur, true);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kFault; }, 2000));
  const FaultCode code = rig_.device.fault().code;
  EXPECT_TRUE(code == FaultCode::kStall || code == FaultCode::kFollowingError)
      << safety::fault_name(code);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(DeviceSafety, QuadratureErrorFaultsEvenWhileLocked) {
  rig_.encoder.set_quadrature_error(hal::Link::kTibia, true);
  rig_.advance_ms(5);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kEncoderQuadrature);
  clear(FaultCode::kEncoderQuadrature);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault) << "the decoder still flags it";
  rig_.encoder.set_quadrature_error(hal::Link::kTibia, false);
  clear(FaultCode::kEncoderQuadrature);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceSafety, ReversedMotorIsARunaway) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.plant.link(hal::Link::kTibia).no_load_speed_deg_s = -300.0f;  // wired backwards
  rig_.queue_move(1, 8000, 10.0f, 50.0f);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kFault; }, 3000));
  const FaultCode code = rig_.device.fault().code;
  // Driven backwards at full speed it overspeeds first; slower, it would be
  // a runaway (see the supervisor tests); either way the motors go off.
  EXPECT_TRUE(code == FaultCode::kRunaway || code == FaultCode::kOverspeed ||
              code == FaultCode::kFollowingError)
      << safety::fault_name(code);
  EXPECT_EQ(rig_.device.fault().link, 1u);
  EXPECT_FALSE(rig_.motor.enabled());
  // Never beyond the tibia's limits on the way.
  EXPECT_GT(rig_.plant.link(hal::Link::kTibia).angle_deg, 0.0f - 2.0f);
}

TEST_F(DeviceSafety, HostSilenceHoldsAtThreeHundredMsThenFaultsAtOneSecond) {
  running_job();
  rig_.heartbeats = false;
  const uint32_t t0 = rig_.clock.now_us();
  rig_.advance_ms(200);
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kHeld; }, 200));
  const uint32_t hold_ms = (rig_.clock.now_us() - t0) / 1000u;
  EXPECT_GE(hold_ms, 300u - 100u);  // silence counts from the last heartbeat (<= 100 ms before t0)
  EXPECT_LE(hold_ms, 305u);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kFault; }, 1000));
  const uint32_t fault_ms = (rig_.clock.now_us() - t0) / 1000u;
  EXPECT_GE(fault_ms, 900u);
  EXPECT_LE(fault_ms, 1005u);
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kHostSilence);
  EXPECT_FALSE(rig_.motor.enabled());
  // The host comes back: still latched, and clearing leaves it LOCKED.
  rig_.heartbeats = true;
  rig_.advance_ms(500);
  EXPECT_EQ(rig_.device.state(), DeviceState::kFault);
  clear(FaultCode::kHostSilence);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceSafety, HostSilenceHoldIsNotUndoneWhenTheHostReturns) {
  running_job();
  rig_.heartbeats = false;
  rig_.advance_ms(500);
  ASSERT_EQ(rig_.device.state(), DeviceState::kHeld);
  rig_.heartbeats = true;
  rig_.advance_ms(2000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kHeld) << "resuming is the host's decision";
}

TEST_F(DeviceSafety, HostSilenceDoesNotMatterWhileLocked) {
  rig_.heartbeats = false;
  rig_.advance_ms(5000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

TEST_F(DeviceSafety, AMissedDeadlineWithMotorsOnIsATaskOverrunAndSkipsTheKick) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.advance_ms(10);
  const uint32_t kicks = rig_.watchdog.kicks();
  rig_.clock.advance_us(20000);  // the main loop stalled for 20 ms
  rig_.device.poll();
  EXPECT_EQ(rig_.device.fault().code, FaultCode::kTaskOverrun);
  EXPECT_FALSE(rig_.motor.enabled());
  EXPECT_EQ(rig_.watchdog.kicks(), kicks) << "no kick for a cycle that missed a deadline";
}

TEST_F(DeviceSafety, TheWatchdogIsKickedWhileEveryDeadlineIsMet) {
  // Once per clean PD period (2.5 ms): 40 in 100 ms.
  const uint32_t kicks = rig_.watchdog.kicks();
  rig_.advance_ms(100);
  EXPECT_GE(rig_.watchdog.kicks() - kicks, 39u);
  EXPECT_LE(rig_.watchdog.kicks() - kicks, 41u);
}

TEST(DeviceReset, ARebootedDeviceIsLockedAndUnconfigured) {
  // A reset is a new Device with a new boot id: whatever the old one was
  // doing, the new one starts LOCKED with the motors off and must be
  // configured and unlocked again.
  HostRig rig(0x0badf00du);
  rig.start();
  rig.advance_ms(500);
  EXPECT_EQ(rig.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig.device.configured());
  EXPECT_FALSE(rig.motor.enabled());
  EXPECT_EQ(rig.host.last_heartbeat.boot_id, 0x0badf00du);
}

}  // namespace
}  // namespace rehap
