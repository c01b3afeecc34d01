// The independent safety review of device/ (H1-H5, M1-M6, L1-L7): each test
// states a finding and asserts the FIXED behaviour. The reviewer's probes
// (which passed while the problem existed) are P1-P8 below, inverted.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "host_rig.hpp"
#include "protocol/reliable.hpp"
#include "safety/supervisor.hpp"

namespace rehap {
namespace {

using host::HostRig;
using protocol::RejectReason;
using safety::FaultCode;

constexpr uint32_t kNonce = 0x5e55104e;

struct Review : ::testing::Test {
  void SetUp() override {
    rig.plant.link(hal::Link::kFemur).angle_deg = 10.0f;
    rig.plant.link(hal::Link::kTibia).angle_deg = 20.0f;
  }
  void start(hal::ResetCause cause = hal::ResetCause::kPowerOn) {
    rig.reset_cause = cause;
    rig.start();
    rig.advance_ms(5);
  }
  void running_job() {
    ASSERT_TRUE(rig.configure_and_unlock());
    rig.queue_move(1, 8000, 40.0f, 50.0f);
    rig.advance_ms(3000);
    ASSERT_EQ(rig.device.state(), DeviceState::kRunning);
  }
  bool rejected_with(RejectReason reason) const {
    return std::any_of(rig.host.rejected.begin(), rig.host.rejected.end(),
                       [&](const protocol::CommandRejected& r) { return r.reason == reason; });
  }
  uint32_t unlock_with(uint32_t crc) {
    protocol::Unlock u;
    u.config_crc = crc;
    rig.host.send(u);
    rig.advance_ms(10);
    return crc;
  }
  void set_position(float femur_deg, float tibia_deg) {
    protocol::SetPosition p;
    p.femur_deg = femur_deg;
    p.tibia_deg = tibia_deg;
    rig.host.send(p);
    rig.advance_ms(10);
  }
  // An encoder count step no leg can make: 5 deg in one 50 us step.
  void encoder_jump() {
    rig.plant.link(hal::Link::kFemur).angle_deg += 5.0f;
    rig.advance_ms(10);
  }
  HostRig rig;
};

// ---------------------------------------------------------------------------
// H1: position validity.

TEST_F(Review, H1_PowerOnResetLeavesThePositionValid) {
  start(hal::ResetCause::kPowerOn);
  EXPECT_TRUE(rig.device.position_valid());
  EXPECT_EQ(rig.host.last_heartbeat.position_valid, 1u);
  EXPECT_TRUE(rig.configure_and_unlock());
}

TEST_F(Review, H1_WatchdogSoftwareOrUserResetRefusesUnlockUntilSetPosition) {
  for (hal::ResetCause cause :
       {hal::ResetCause::kWatchdog, hal::ResetCause::kSoftware, hal::ResetCause::kUser,
        hal::ResetCause::kUnknown}) {
    HostRig r;
    r.reset_cause = cause;
    r.start();
    r.advance_ms(5);
    EXPECT_FALSE(r.device.position_valid()) << static_cast<int>(cause);
    EXPECT_FALSE(r.configure_and_unlock()) << static_cast<int>(cause);
    ASSERT_FALSE(r.host.rejected.empty());
    EXPECT_EQ(r.host.rejected.back().reason, RejectReason::kPositionUnknown);
    EXPECT_EQ(r.device.state(), DeviceState::kLocked);
    EXPECT_FALSE(r.motor.enabled());
  }
}

TEST_F(Review, H1_PositionFlagIsInIdentifyHeartbeatAndStateReport) {
  start(hal::ResetCause::kWatchdog);
  protocol::IdentifyRequest id;
  id.session_nonce = kNonce;
  rig.host.send(id);
  rig.advance_ms(200);
  ASSERT_TRUE(rig.host.have_identify);
  EXPECT_EQ(rig.host.identify.position_valid, 0u);
  EXPECT_EQ(rig.host.identify.session_nonce, kNonce);
  EXPECT_EQ(rig.host.last_heartbeat.position_valid, 0u);
  ASSERT_TRUE(rig.host.have_report);
  EXPECT_EQ(rig.host.last_report.position_valid, 0u);

  set_position(10.0f, 20.0f);
  rig.advance_ms(200);
  EXPECT_EQ(rig.host.last_heartbeat.position_valid, 1u);
  EXPECT_EQ(rig.host.last_report.position_valid, 1u);
  rig.host.send(id);  // same nonce: answered again
  rig.advance_ms(10);
  EXPECT_EQ(rig.host.identify.position_valid, 1u);
}

TEST_F(Review, H1_SetPositionReReferencesRecordsAnEventAndAllowsUnlock) {
  rig.plant.link(hal::Link::kFemur).angle_deg = 0.0f;  // the count is 0 here
  rig.plant.link(hal::Link::kTibia).angle_deg = 0.0f;
  start(hal::ResetCause::kWatchdog);
  // The therapist confirms the leg is really at femur 12.5, tibia 30.
  set_position(12.5f, 30.0f);
  EXPECT_TRUE(rig.device.position_valid());
  EXPECT_NEAR(rig.device.measured_deg(hal::Link::kFemur), 12.5f, 0.11f);
  EXPECT_NEAR(rig.device.measured_deg(hal::Link::kTibia), 30.0f, 0.11f);
  EXPECT_NEAR(rig.device.measured_velocity_deg_s(hal::Link::kFemur), 0.0f, 0.5f) << "no phantom speed";
  ASSERT_EQ(rig.host.positions_set.size(), 1u);
  EXPECT_EQ(rig.host.positions_set[0].femur_deg, 12.5f);
  EXPECT_EQ(rig.host.positions_set[0].tibia_deg, 30.0f);
  EXPECT_NEAR(rig.host.positions_set[0].femur_was_deg, 0.0f, 0.11f);
  EXPECT_GT(rig.host.positions_set[0].event_index, 0u);
  EXPECT_TRUE(rig.host.rejected.empty());
  const uint32_t crc = rig.configure();
  rig.advance_ms(10);
  unlock_with(crc);
  EXPECT_EQ(rig.device.state(), DeviceState::kIdle);
}

TEST_F(Review, H1_SetPositionIsOnlyTakenInLockedAndInsideTheHardEnvelope) {
  start();
  set_position(400.0f, 20.0f);
  ASSERT_FALSE(rig.host.rejected.empty());
  EXPECT_EQ(rig.host.rejected.back().reason, RejectReason::kOutOfLimits);
  ASSERT_TRUE(rig.configure_and_unlock());
  rig.host.rejected.clear();
  set_position(11.0f, 21.0f);
  ASSERT_FALSE(rig.host.rejected.empty());
  EXPECT_EQ(rig.host.rejected.back().reason, RejectReason::kWrongState);
  EXPECT_TRUE(rig.host.positions_set.empty());
  EXPECT_NEAR(rig.device.measured_deg(hal::Link::kFemur), 10.0f, 0.2f);
}

TEST_F(Review, H1_EncoderJumpInvalidatesThePositionAndClearFaultDoesNotRestoreIt) {
  start();
  ASSERT_TRUE(rig.configure_and_unlock());
  const uint32_t crc = rig.device.config_crc();
  encoder_jump();
  ASSERT_EQ(rig.device.fault().code, FaultCode::kEncoderJump);
  EXPECT_FALSE(rig.device.position_valid());
  protocol::ClearFault c;
  c.fault_code = static_cast<uint16_t>(FaultCode::kEncoderJump);
  rig.host.send(c);
  rig.advance_ms(10);
  ASSERT_EQ(rig.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig.device.position_valid()) << "clear-fault never restores the position";
  unlock_with(crc);
  EXPECT_EQ(rig.device.state(), DeviceState::kLocked);
  EXPECT_EQ(rig.host.rejected.back().reason, RejectReason::kPositionUnknown);
  // Recovery: the therapist confirms the pose, the host re-references.
  set_position(15.0f, 20.0f);
  unlock_with(crc);
  EXPECT_EQ(rig.device.state(), DeviceState::kIdle);
}

TEST_F(Review, H1_QuadratureErrorInvalidatesThePosition) {
  start();
  rig.encoder.set_quadrature_error(hal::Link::kTibia, true);
  rig.advance_ms(10);
  EXPECT_EQ(rig.device.fault().code, FaultCode::kEncoderQuadrature);
  EXPECT_FALSE(rig.device.position_valid());
}

TEST_F(Review, H1_AnEncoderJumpWhileAnotherFaultIsLatchedStillInvalidates) {
  start();
  rig.device.emergency_stop();
  rig.advance_ms(5);
  ASSERT_EQ(rig.device.fault().code, FaultCode::kEmergencyStop);
  encoder_jump();
  EXPECT_EQ(rig.device.fault().code, FaultCode::kEmergencyStop) << "the first fault stays the cause";
  EXPECT_FALSE(rig.device.position_valid());
}

// ---------------------------------------------------------------------------
// H2 / M2: the watchdog proves the PD loop alive.

// P1: a frozen clock runs no task; the watchdog must not be fed.
TEST_F(Review, H2_P1_FrozenClockStarvesTheWatchdog) {
  start();
  running_job();
  const uint32_t kicks = rig.watchdog.kicks();
  const uint32_t pd_runs = rig.device.tasks().stats(1).runs;
  for (int i = 0; i < 100000; ++i) {
    rig.plant.step(50e-6f);
    rig.device.poll();  // clock NOT advanced
  }
  EXPECT_EQ(rig.device.tasks().stats(1).runs, pd_runs);
  EXPECT_EQ(rig.watchdog.kicks(), kicks) << "fed although the PD never ran";
}

// P2: a miss every cycle with the motors off must not keep the watchdog fed.
TEST_F(Review, H2_P2_RecurringMissesWhileLockedStarveTheWatchdog) {
  start();
  const uint32_t kicks = rig.watchdog.kicks();
  for (int i = 0; i < 200; ++i) {
    rig.clock.advance_us(20000);  // miss
    rig.device.poll();
    rig.clock.advance_us(50);
    rig.device.poll();
  }
  EXPECT_EQ(rig.watchdog.kicks(), kicks);
  EXPECT_EQ(rig.device.state(), DeviceState::kLocked);
}

TEST_F(Review, H2_OneKickPerCleanPdPeriodAndKicksResumeAfterAGlitch) {
  start();
  uint32_t kicks = rig.watchdog.kicks();
  rig.advance_ms(25);
  EXPECT_NEAR(static_cast<double>(rig.watchdog.kicks() - kicks), 10.0, 1.0);
  rig.clock.advance_us(20000);  // one glitch (motors off: counted, no fault)
  rig.device.poll();
  kicks = rig.watchdog.kicks();
  rig.advance_us(2000);
  EXPECT_LE(rig.watchdog.kicks() - kicks, 1u);
  rig.advance_ms(25);
  EXPECT_GE(rig.watchdog.kicks() - kicks, 9u) << "a clean period after the glitch kicks again";
}

// ---------------------------------------------------------------------------
// H4: host silence counts host frames only.

// P3: the device's own frames echoed back are no host.
TEST_F(Review, H4_P3_EchoOfDeviceOutputDoesNotDefeatHostSilence) {
  start();
  running_job();
  rig.heartbeats = false;
  auto& host_end = rig.wire.host();
  bool held = false;
  for (int step = 0; step < 3000 * 20; ++step) {  // 3 s
    rig.clock.advance_us(50);
    rig.plant.step(50e-6f);
    rig.device.poll();
    uint8_t buf[512];
    size_t n;
    while ((n = host_end.read(buf, sizeof buf)) > 0) host_end.write(buf, n);  // echo
    if (rig.device.state() == DeviceState::kHeld) held = true;
  }
  EXPECT_TRUE(held) << "held at host_hold_ms";
  EXPECT_EQ(rig.device.fault().code, FaultCode::kHostSilence);
  EXPECT_FALSE(rig.motor.enabled());
}

TEST(ReviewReceiver, H4_HostFramesCountOnlyHostTypesDeliveredOrDuplicate) {
  protocol::ReliableReceiver rx;
  const uint8_t identify[] = {0x01, 1, 2, 3, 4};
  const uint8_t heartbeat[] = {0x02, 0, 0, 0, 0};
  const uint8_t report[] = {0x84};
  rx.on_frame(protocol::FrameView{0, identify, sizeof identify});
  EXPECT_EQ(rx.counters().host_frames, 1u);
  rx.on_frame(protocol::FrameView{1, report, sizeof report});  // an echoed device frame
  EXPECT_EQ(rx.counters().host_frames, 1u);
  rx.on_frame(protocol::FrameView{2, heartbeat, sizeof heartbeat});
  EXPECT_EQ(rx.counters().host_frames, 2u);
  rx.on_frame(protocol::FrameView{2, heartbeat, sizeof heartbeat});  // duplicate: the host is there
  EXPECT_EQ(rx.counters().host_frames, 3u);
  rx.on_frame(protocol::FrameView{9, heartbeat, sizeof heartbeat});  // dropped, out of order
  EXPECT_EQ(rx.counters().host_frames, 3u);
}

// ---------------------------------------------------------------------------
// H5: identify nonce.

// P4: a stale identify (same session) then an old resume: nothing replays.
TEST_F(Review, H5_P4_StaleIdentifyDoesNotLetADeliveredResumeReplay) {
  start();
  running_job();
  rig.host.set_next_seq(50);
  protocol::IdentifyRequest id;
  id.session_nonce = kNonce;
  rig.host.send(id);
  rig.advance_ms(5);
  ASSERT_EQ(rig.device.state(), DeviceState::kHeld);
  rig.advance_ms(700);
  const uint8_t resume_seq = rig.host.send(protocol::Resume{});
  rig.advance_ms(5);
  ASSERT_EQ(rig.device.state(), DeviceState::kRunning);
  rig.host.send(protocol::Hold{});
  rig.advance_ms(1000);
  ASSERT_EQ(rig.device.state(), DeviceState::kHeld);
  const uint32_t answers = rig.host.identify_responses;
  uint8_t f[protocol::kMaxFrameBytes];
  size_t n = protocol::encode_frame_for(static_cast<uint8_t>(resume_seq - 1), id, f, sizeof f);
  rig.host.send_raw(f, n);
  n = protocol::encode_frame_for(resume_seq, protocol::Resume{}, f, sizeof f);
  rig.host.send_raw(f, n);
  rig.advance_ms(5);
  EXPECT_EQ(rig.device.state(), DeviceState::kHeld) << "a replayed resume restarted motion";
  EXPECT_EQ(rig.host.identify_responses, answers + 1) << "the repeated identify is answered again";
  EXPECT_EQ(rig.host.identify.session_nonce, kNonce);
  // The session goes on in its own numbering.
  rig.host.send(protocol::Resume{});
  rig.advance_ms(5);
  EXPECT_EQ(rig.device.state(), DeviceState::kRunning);
}

TEST_F(Review, H5_ANewNonceStillOpensASessionAtAnySeq) {
  start();
  protocol::IdentifyRequest id;
  id.session_nonce = kNonce;
  rig.host.set_next_seq(10);
  rig.host.send(id);
  rig.advance_ms(5);
  id.session_nonce = kNonce + 1;
  rig.host.set_next_seq(200);
  rig.host.send(id);
  rig.advance_ms(5);
  EXPECT_EQ(rig.host.identify.session_nonce, kNonce + 1);
  EXPECT_TRUE(rig.configure_and_unlock()) << "the device counts in the new session";
}

// ---------------------------------------------------------------------------
// M3: patient parameters.

// P6: absurd (finite, positive) patient parameters are refused.
TEST_F(Review, M3_P6_ConfigureRefusesAbsurdPatient) {
  start();
  struct Case {
    float height_m, weight_kg;
    bool ok;
  } cases[] = {{1.0e6f, 1.0e9f, false}, {1.75f, 1.0e9f, false}, {0.3f, 70.0f, false},
               {2.3f, 70.0f, false},    {1.75f, 10.0f, false},  {1.75f, 250.0f, false},
               {0.0f, 70.0f, false},    {1.0f, 20.0f, true},    {2.2f, 200.0f, true},
               {0.0f, 0.0f, true}};
  for (const Case& k : cases) {
    rig.host.rejected.clear();
    protocol::Configure c;
    c.femur = {0.0f, 90.0f, 10.0f};
    c.tibia = {0.0f, 90.0f, 10.0f};
    c.patient_height_m = k.height_m;
    c.patient_weight_kg = k.weight_kg;
    c.resistance_sensitivity = 0.0f;
    protocol::seal_configure(c);
    rig.host.send(c);
    rig.advance_ms(10);
    if (k.ok) {
      EXPECT_TRUE(rig.host.rejected.empty()) << k.height_m << " m " << k.weight_kg << " kg";
      EXPECT_EQ(rig.device.config_crc(), c.config_crc);
    } else {
      ASSERT_FALSE(rig.host.rejected.empty()) << k.height_m << " m " << k.weight_kg << " kg";
      EXPECT_EQ(rig.host.rejected.back().reason, RejectReason::kOutOfRange);
      EXPECT_NE(rig.device.config_crc(), c.config_crc);
    }
  }
}

// ---------------------------------------------------------------------------
// L1: no signed overflow on wild counts (UBSan: fuzz/fuzz_supervisor_counts).

// P8
TEST(ReviewSupervisor, L1_P8_WildCountStepIsAJumpWithoutOverflow) {
  safety::Supervisor s;
  safety::SupervisorInput in;
  in.now_us = 1000;
  in.link[0].count = 2147483600;
  s.check(in);
  in.now_us = 3500;
  in.link[0].count = -2147483600;
  EXPECT_EQ(s.check(in).code, FaultCode::kEncoderJump);
  EXPECT_FALSE(s.position_valid());
}

TEST(ReviewSupervisor, L1_StallWindowWithWildCountsRestartsWithoutOverflow) {
  safety::Supervisor s;
  safety::SupervisorInput in;
  in.motors_enabled = true;
  in.link[0].duty = 0.5f;
  in.link[0].count = INT32_MIN;
  in.link[0].measured_deg = 10.0f;
  in.link[0].reference_deg = 10.0f;
  in.now_us = 1000;
  s.check(in);
  in.link[0].count = INT32_MAX;  // also a jump, reported first
  in.now_us = 3500;
  EXPECT_EQ(s.check(in).code, FaultCode::kEncoderJump);
}

// ---------------------------------------------------------------------------
// L3: configure in IDLE checks the new range against the measured angle.

TEST_F(Review, L3_ConfigureInIdleChecksTheMeasuredAngle) {
  rig.plant.link(hal::Link::kFemur).angle_deg = 45.0f;
  start();
  ASSERT_TRUE(rig.configure_and_unlock(0.0f, 90.0f, 10.0f));
  ASSERT_EQ(rig.device.state(), DeviceState::kIdle);
  const float reference = rig.device.reference_deg(hal::Link::kFemur);
  // The leg is pushed 1.5 deg past where it is held (within the
  // following-error floor): measured 46.5, reference 45.
  auto hold_leg_at = [&](float deg, uint32_t ms) {
    for (uint32_t t = 0; t < ms * 1000u; t += HostRig::kStepUs) {
      rig.plant.link(hal::Link::kFemur).angle_deg = deg;
      rig.advance_us(HostRig::kStepUs);
    }
  };
  // Slowly (2 deg/s): no encoder jump, no runaway against the holding duty.
  for (float a = 45.0f; a < 46.5f; a += 0.0001f) {
    rig.plant.link(hal::Link::kFemur).angle_deg = a;
    rig.advance_us(HostRig::kStepUs);
  }
  hold_leg_at(46.5f, 20);
  ASSERT_EQ(rig.device.fault().code, FaultCode::kNone);
  ASSERT_NEAR(rig.device.measured_deg(hal::Link::kFemur), 46.5f, 0.11f);
  ASSERT_NEAR(rig.device.reference_deg(hal::Link::kFemur), reference, 0.11f);
  rig.host.rejected.clear();
  const uint32_t crc = rig.configure(0.0f, 46.0f, 10.0f);  // contains the reference, not the leg
  hold_leg_at(46.5f, 10);
  ASSERT_FALSE(rig.host.rejected.empty());
  EXPECT_EQ(rig.host.rejected.back().reason, RejectReason::kOutOfLimits);
  EXPECT_NE(rig.device.config_crc(), crc);
}

// ---------------------------------------------------------------------------
// L7: the resistance lag stays below the following-error floor.

TEST(ReviewSafetyConfig, L7_FollowingFloorMustStayAboveTheResistanceLag) {
  safety::SafetyConfig c;
  EXPECT_TRUE(c.valid());
  c.following_min_deg = safety::kResistanceLagMaxDeg;
  EXPECT_FALSE(c.valid());
  c.following_min_deg = 3.0f;
  EXPECT_FALSE(c.valid());
  c.following_min_deg = 3.6f;
  EXPECT_TRUE(c.valid());
  // And the detector's most relaxed lag is that bound.
  device::ResistanceConfig r;
  EXPECT_LE(r.at_sensitivity(1.0e-6f).link[0].lag_deg, safety::kResistanceLagMaxDeg);
}

}  // namespace
}  // namespace rehap
