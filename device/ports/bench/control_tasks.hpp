// A representative control core for the bare-metal images: the paper's five
// tasks (Table 6) on the task table, both links, built only from core parts.
// The device (core/device) composes the same parts with its state machine,
// queue and supervisor; this is the control path alone, so its cost can be
// measured and its target build checked without the device logic.
//
//   error (150 us):      samples both encoder counts (the paper's rate, or
//                        once per PD period); integers only, so the paper's
//                        6667 runs a second cost little more than the
//                        table's own overhead
//   pd (2.5 ms):         counts -> angles, reference from the trajectory
//                        (every period), speed estimate, controller update,
//                        duty out, both links
//   fuzzy (10 ms):       nothing extra: the paper controller reschedules its
//                        gains inside update() every 10 ms (counted in pd)
//   trajectory (25 ms):  the paper's Bezier task: both links' r(t)
//   comm (100 or 10 ms): a StateReport encoded into a frame and written
#pragma once

#include <cstdint>

#include "control/link_controllers.hpp"
#include "control/trajectory.hpp"
#include "hal/hardware.hpp"
#include "sched/task_table.hpp"

#if __has_include("protocol/messages.hpp")
#include "protocol/messages.hpp"
#define REHAP_BENCH_HAS_PROTOCOL 1
#endif

namespace rehap::bench {

class ControlTasks {
 public:
  static constexpr float kPdPeriodS = 0.0025f;
  static constexpr float kDegPerCount = 360.0f / 4096.0f;  // illustrative

  ControlTasks(hal::Clock& clock, hal::EncoderInput& encoders, hal::MotorOutput& motors, hal::ByteLink& link)
      : encoders_(encoders), motors_(motors), link_(link), table_(clock) {}

  // error_period_us: 150 (the paper) or 2500 (once per PD period).
  void setup(control::ControllerKind kind, uint32_t comm_period_us, uint32_t error_period_us = 150u) {
    using sched::Task;
    sched::TaskConfig error = sched::default_task_config(Task::kError);
    error.period_us = error_period_us;
    table_.add(error, &ControlTasks::error_task, this);
    table_.add(sched::default_task_config(Task::kPd), &ControlTasks::pd_task, this);
    table_.add(sched::default_task_config(Task::kFuzzy), &ControlTasks::fuzzy_task, this);
    table_.add(sched::default_task_config(Task::kTrajectory), &ControlTasks::trajectory_task, this);
    const uint8_t comm = table_.add(sched::default_task_config(Task::kComm), &ControlTasks::comm_task, this);
    table_.set_period(comm, comm_period_us);
    const control::LegModel leg = control::LegModel::from_patient(1.75f, 75.0f);
    links_[0].rehap().set_leg(leg);
    links_[1].rehap().set_leg(leg);
    links_[0].select(kind);
    links_[1].select(kind);
    moves_[0] = control::Move{0.0f, 90.0f, 10.0f};
    moves_[1] = control::Move{90.0f, 0.0f, 10.0f};
    table_.start();
  }

  sched::TaskTable& table() { return table_; }
  float duty(uint8_t link) const { return duty_[link]; }

 private:
  static void error_task(void* self) {
    auto& s = *static_cast<ControlTasks*>(self);
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) s.counts_[i] = s.encoders_.count(static_cast<hal::Link>(i));
  }

  static void pd_task(void* self) {
    auto& s = *static_cast<ControlTasks*>(self);
    s.move_t_s_ += kPdPeriodS;
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      const control::MoveSample r = s.moves_[i].sample(s.move_t_s_);
      s.reference_deg_[i] = r.position_deg;
      s.reference_deg_s_[i] = r.velocity_deg_s;
    }
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      s.measured_deg_[i] = static_cast<float>(s.counts_[i]) * kDegPerCount;
      // Speed from the angle difference, low-passed (tau ~ 10 ms).
      const float raw = (s.measured_deg_[i] - s.previous_deg_[i]) * (1.0f / kPdPeriodS);
      s.previous_deg_[i] = s.measured_deg_[i];
      s.velocity_deg_s_[i] += 0.2f * (raw - s.velocity_deg_s_[i]);
      control::JointSample sample;
      sample.reference_deg = s.reference_deg_[i];
      sample.reference_deg_s = s.reference_deg_s_[i];
      sample.measured_deg = s.measured_deg_[i];
      sample.measured_deg_s = s.velocity_deg_s_[i];
      sample.partner_deg = s.reference_deg_[1 - i];
      s.duty_[i] = s.links_[i].active().update(sample, kPdPeriodS);
      s.motors_.set_duty(static_cast<hal::Link>(i), s.duty_[i]);
    }
  }

  static void fuzzy_task(void*) {}

  static void trajectory_task(void* self) {
    auto& s = *static_cast<ControlTasks*>(self);
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) s.bezier_deg_[i] = s.moves_[i].position_deg(s.move_t_s_);
  }

  static void comm_task(void* self) {
    auto& s = *static_cast<ControlTasks*>(self);
#ifdef REHAP_BENCH_HAS_PROTOCOL
    protocol::StateReport report;
    report.device_time_us = static_cast<uint32_t>(s.move_t_s_ * 1e6f);
    report.femur.reference_deg = s.reference_deg_[0];
    report.femur.position_deg = s.measured_deg_[0];
    report.femur.velocity_deg_s = s.velocity_deg_s_[0];
    report.femur.output_duty = s.duty_[0];
    report.tibia.reference_deg = s.reference_deg_[1];
    report.tibia.position_deg = s.measured_deg_[1];
    report.tibia.velocity_deg_s = s.velocity_deg_s_[1];
    report.tibia.output_duty = s.duty_[1];
    report.counters.overruns = s.table_.total_misses();
    uint8_t frame[protocol::kMaxFrameBytes];
    const size_t n = protocol::encode_frame_for(s.seq_++, report, frame, sizeof frame);
    s.link_.write(frame, n);
#else
    uint8_t frame[64] = {};
    s.link_.write(frame, sizeof frame);
#endif
  }

  hal::EncoderInput& encoders_;
  hal::MotorOutput& motors_;
  hal::ByteLink& link_;
  sched::TaskTable table_;
  control::LinkControllers links_[hal::kLinkCount] = {control::LinkControllers(hal::Link::kFemur),
                                                       control::LinkControllers(hal::Link::kTibia)};
  control::Move moves_[hal::kLinkCount] = {};
  float move_t_s_ = 0.0f;
  int32_t counts_[hal::kLinkCount] = {0, 0};
  float measured_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float previous_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float velocity_deg_s_[hal::kLinkCount] = {0.0f, 0.0f};
  float reference_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float reference_deg_s_[hal::kLinkCount] = {0.0f, 0.0f};
  float bezier_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float duty_[hal::kLinkCount] = {0.0f, 0.0f};
  uint8_t seq_ = 0;
};

}  // namespace rehap::bench
