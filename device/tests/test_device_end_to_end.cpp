// End to end: a Device driven through the real protocol over an in-memory
// link, closing the loop through a tiny integrator plant, runs a routine's
// segments to completion, as the gateway and the Due would.
#include <gtest/gtest.h>

#include <cmath>
#include <utility>

#include "host_rig.hpp"

namespace rehap {
namespace {

using host::HostRig;

class EndToEnd : public ::testing::Test {
 protected:
  void SetUp() override {
    rig_.plant.link(hal::Link::kFemur).angle_deg = 10.0f;
    rig_.plant.link(hal::Link::kTibia).angle_deg = 20.0f;
    rig_.start();
  }
  HostRig rig_;
};

TEST_F(EndToEnd, BootsLockedWithMotorsOffAndIdentifies) {
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig_.motor.enabled());
  rig_.host.send(protocol::IdentifyRequest{});
  rig_.advance_ms(10);
  ASSERT_TRUE(rig_.host.have_identify);
  EXPECT_EQ(rig_.host.identify.boot_id, 0x1234abcdu);
  EXPECT_EQ(rig_.host.identify.protocol_hash, protocol::protocol_hash());
  EXPECT_EQ(rig_.host.identify.queue_capacity, device::MotionQueue::kCapacity);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
  EXPECT_FALSE(rig_.motor.enabled());
}

TEST_F(EndToEnd, ReportsStateAtOneHundredHertzAndHeartbeats) {
  rig_.advance_ms(1000);
  EXPECT_NEAR(static_cast<double>(rig_.host.reports), 100.0, 2.0);
  EXPECT_GE(rig_.host.heartbeats, 9u);
  ASSERT_TRUE(rig_.host.have_report);
  EXPECT_EQ(rig_.host.last_report.state, DeviceState::kLocked);
  EXPECT_NEAR(rig_.host.last_report.femur.position_deg, 10.0f, 0.1f);
  EXPECT_EQ(rig_.host.last_report.queue_credits, device::MotionQueue::kCapacity);
}

TEST_F(EndToEnd, SetReportRateChangesTheRate) {
  protocol::SetReportRate rate;
  rate.report_rate_hz = 50;
  rig_.host.send(rate);
  rig_.advance_ms(10);
  const uint32_t before = rig_.host.reports;
  rig_.advance_ms(1000);
  EXPECT_NEAR(static_cast<double>(rig_.host.reports - before), 50.0, 2.0);
}

TEST_F(EndToEnd, RunsASegmentToCompletion) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  EXPECT_NEAR(rig_.anchor_deg(hal::Link::kFemur), 10.0f, 0.1f);
  rig_.queue_move(1, 8000, 40.0f, 50.0f);
  rig_.advance_ms(50);
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
  EXPECT_TRUE(rig_.motor.enabled());
  EXPECT_EQ(rig_.host.last_report.segment_id, 1u);

  float worst_error = 0.0f;
  rig_.run_until(
      [&] {
        for (hal::Link l : {hal::Link::kFemur, hal::Link::kTibia}) {
          worst_error = std::fmax(worst_error, std::fabs(rig_.device.reference_deg(l) -
                                                         rig_.device.measured_deg(l)));
        }
        return rig_.device.state() == DeviceState::kIdle;
      },
      10000);
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
  rig_.advance_ms(500);
  ASSERT_EQ(rig_.host.completed.size(), 1u);
  EXPECT_EQ(rig_.host.completed[0].segment_id, 1u);
  EXPECT_EQ(rig_.host.last_report.counters.last_completed_segment_id, 1u);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 40.0f, 1.0f);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kTibia), 50.0f, 1.0f);
  EXPECT_LT(worst_error, 4.0f) << "tracking stayed inside the following-error floor";
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
  EXPECT_GT(rig_.watchdog.kicks(), 1000u);
  EXPECT_TRUE(rig_.host.rejected.empty());
}

TEST_F(EndToEnd, ThePaperControllerRunsTheSameSegment) {
  // The baseline for side-by-side comparison. Resistance off: its normal
  // lag (the paper reports 2-2.5 deg) sits at the lag threshold.
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 10.0f, 0.0f, protocol::Controller::kPaper));
  rig_.queue_move(1, 8000, 40.0f, 50.0f);
  rig_.advance_ms(50);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 10000));
  rig_.advance_ms(1000);
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kFemur), 40.0f, 3.0f);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kTibia), 50.0f, 3.0f);
}

TEST_F(EndToEnd, TheFuzzyTaskIsInTheTableEvery10msAtPriority3) {
  const sched::TaskTable& t = rig_.device.tasks();
  ASSERT_EQ(t.size(), sched::kDefaultTaskCount);
  const uint8_t fuzzy = static_cast<uint8_t>(sched::Task::kFuzzy);
  EXPECT_STREQ(t.config(fuzzy).name, "fuzzy");
  EXPECT_EQ(t.config(fuzzy).period_us, 10000u);
  EXPECT_EQ(t.config(fuzzy).priority, 3u);
  // The task ids follow sched::Task (Table 6 order).
  EXPECT_STREQ(t.config(static_cast<uint8_t>(sched::Task::kPd)).name, "pd");
  EXPECT_STREQ(t.config(static_cast<uint8_t>(sched::Task::kTrajectory)).name, "trajectory");
  EXPECT_STREQ(t.config(static_cast<uint8_t>(sched::Task::kComm)).name, "comm");
  const uint32_t runs = t.stats(fuzzy).runs;
  rig_.advance_ms(1000);
  EXPECT_NEAR(static_cast<double>(t.stats(fuzzy).runs - runs), 100.0, 1.0);
  EXPECT_EQ(t.stats(fuzzy).misses, 0u);
}

TEST_F(EndToEnd, ThePaperControllersGainsChangeOnlyWhenTheFuzzyTaskRuns) {
  ASSERT_TRUE(rig_.configure_and_unlock(0.0f, 90.0f, 10.0f, 0.0f, protocol::Controller::kPaper));
  rig_.queue_move(1, 8000, 40.0f, 50.0f);
  const uint8_t fuzzy = static_cast<uint8_t>(sched::Task::kFuzzy);
  const sched::TaskTable& t = rig_.device.tasks();
  auto gains = [&](hal::Link l) {
    const control::PaperFuzzyPd& p = rig_.device.link_controllers(l).paper();
    return std::make_pair(p.kp_per_rad(), p.kv_per_rad_s());
  };
  uint32_t changes = 0;
  for (uint32_t us = 0; us < 3000000u; us += HostRig::kStepUs) {
    const auto femur = gains(hal::Link::kFemur);
    const auto tibia = gains(hal::Link::kTibia);
    const uint32_t runs = t.stats(fuzzy).runs;
    rig_.advance_us(HostRig::kStepUs);
    if (gains(hal::Link::kFemur) != femur || gains(hal::Link::kTibia) != tibia) {
      ++changes;
      ASSERT_EQ(t.stats(fuzzy).runs, runs + 1) << "gains moved without the fuzzy task, at " << us;
    }
  }
  EXPECT_EQ(rig_.device.state(), DeviceState::kRunning);
  EXPECT_GT(changes, 10u) << "the fuzzy task rescheduled the gains along the move";
  EXPECT_EQ(rig_.device.fault().code, safety::FaultCode::kNone);
}

TEST_F(EndToEnd, TheFuzzyTaskLeavesThePaperGainsAloneUnderTheRehapController) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.queue_move(1, 2000, 30.0f, 40.0f);
  const uint8_t fuzzy = static_cast<uint8_t>(sched::Task::kFuzzy);
  const uint32_t runs = rig_.device.tasks().stats(fuzzy).runs;
  rig_.advance_ms(1000);
  EXPECT_GE(rig_.device.tasks().stats(fuzzy).runs - runs, 99u);
  const control::PaperFuzzyPd& p = rig_.device.link_controllers(hal::Link::kFemur).paper();
  EXPECT_FLOAT_EQ(p.kp_per_rad(), control::PaperFuzzyPd::femur_defaults().kp_per_rad.level[1]);
}

TEST_F(EndToEnd, OverrunAccountingCoversTheFuzzyTask) {
  // Locked (motors off): a stall is counted, not a fault.
  rig_.advance_ms(20);
  const sched::TaskTable& t = rig_.device.tasks();
  const uint8_t fuzzy = static_cast<uint8_t>(sched::Task::kFuzzy);
  ASSERT_EQ(t.stats(fuzzy).misses, 0u);
  rig_.clock.advance_us(35000);  // the main loop stalled for 35 ms
  rig_.device.poll();
  EXPECT_GE(t.stats(fuzzy).misses, 2u) << "the late release and the skipped ones";
  uint32_t sum = 0;
  for (uint8_t id = 0; id < t.size(); ++id) sum += t.stats(id).misses;
  EXPECT_EQ(t.total_misses(), sum);
  rig_.advance_ms(200);
  EXPECT_EQ(rig_.host.last_report.counters.overruns, t.total_misses());
}

TEST_F(EndToEnd, ChainedSegmentsRunBackToBackAndReportProgress) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.queue_move(1, 4000, 20.0f, 20.0f);
  rig_.queue_move(2, 1000, 20.0f, 20.0f);  // a wait
  rig_.queue_move(3, 4000, 10.0f, 30.0f);
  rig_.host.keep_reports = true;
  rig_.advance_ms(2000);
  EXPECT_EQ(rig_.host.last_report.segment_id, 1u);
  EXPECT_NEAR(static_cast<double>(rig_.host.last_report.segment_elapsed_ms), 2000.0, 20.0);
  EXPECT_EQ(rig_.host.last_report.queue_credits, device::MotionQueue::kCapacity - 2);
  ASSERT_TRUE(rig_.run_until([&] { return rig_.device.state() == DeviceState::kIdle; }, 12000));
  rig_.advance_ms(50);
  ASSERT_EQ(rig_.host.completed.size(), 3u);
  EXPECT_EQ(rig_.host.completed[2].segment_id, 3u);
  EXPECT_NEAR(rig_.device.measured_deg(hal::Link::kTibia), 30.0f, 1.0f);
  // The device never left RUNNING between chained segments.
  bool went_idle_midway = false;
  bool running_seen = false;
  for (const auto& r : rig_.host.report_log) {
    if (r.state == DeviceState::kRunning) running_seen = true;
    if (running_seen && r.state == DeviceState::kIdle && r.counters.last_completed_segment_id < 3) {
      went_idle_midway = true;
    }
  }
  EXPECT_FALSE(went_idle_midway);
}

TEST_F(EndToEnd, ARejectedSegmentIsReportedWithItsId) {
  ASSERT_TRUE(rig_.configure_and_unlock());
  rig_.queue_move(7, 500, 80.0f, 20.0f);  // far too fast
  rig_.advance_ms(20);
  ASSERT_EQ(rig_.host.rejected.size(), 1u);
  EXPECT_EQ(rig_.host.rejected[0].reason, protocol::RejectReason::kOutOfLimits);
  EXPECT_EQ(rig_.host.rejected[0].detail, 7u);
  EXPECT_EQ(rig_.host.rejected[0].rejected_type, static_cast<uint8_t>(protocol::MessageType::kQueueSegment));
  EXPECT_EQ(rig_.device.state(), DeviceState::kIdle);
}

TEST_F(EndToEnd, CorruptFramesAreNakedAndCounted) {
  const uint8_t noise[] = {0x07, 0x00, 0x02, 0x01, 0x02, 0x03, 0x7E};
  rig_.host.send_raw(noise, sizeof noise);
  rig_.advance_ms(20);
  EXPECT_GE(rig_.host.naks, 1u);
  EXPECT_GE(rig_.host.last_report.counters.bad_frames, 1u);
  EXPECT_EQ(rig_.device.state(), DeviceState::kLocked);
}

}  // namespace
}  // namespace rehap
