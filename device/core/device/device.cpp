// The Device: construction, the task table and the control loop. Commands
// are in device_commands.cpp, reports and events in device_reports.cpp.
#include "device/device.hpp"

#include "control/units.hpp"

namespace rehap::device {

using safety::FaultCode;
using safety::is_finite;

bool DeviceOptions::valid() const {
  for (const LinkCalibration& c : calibration) {
    if (!is_finite(c.counts_per_deg) || !(safety::abs_f(c.counts_per_deg) > 0.0f) ||
        !is_finite(c.zero_offset_deg)) {
      return false;
    }
  }
  return error_period_us > 0 && pd_period_us > 0 && fuzzy_period_us > 0 && trajectory_period_us > 0 &&
         comm_period_us > 0 && velocity_window_us >= pd_period_us && safety.valid() &&
         resistance.valid() && motion.hold_ramp_s > 0.0f && motion.resume_ramp_s > 0.0f &&
         motion.backoff_speed_deg_s > 0.0f && motion.backoff_min_duration_s > 0.0f &&
         report_rate_hz <= 1000000u / pd_period_us &&
         velocity_window_us <= (Device::kVelocitySamples - 1) * pd_period_us;
}

Device::Device(hal::Clock& clock, hal::EncoderInput& encoders, hal::MotorOutput& motors,
               hal::ByteLink& link, hal::Watchdog& watchdog, uint32_t boot_id)
    : clock_(clock),
      encoders_(encoders),
      motors_(motors),
      watchdog_(watchdog),
      boot_id_(boot_id),
      tasks_(clock),
      link_(link),
      controllers_{control::LinkControllers(hal::Link::kFemur),
                   control::LinkControllers(hal::Link::kTibia)} {
  // The motors are off from the first instruction the core runs.
  motors_.disable();
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    soft_[i] = safety::hard_envelope(static_cast<hal::Link>(i));
    // The paper controller's gains change only in the fuzzy task.
    controllers_[i].paper().set_external_schedule(true);
  }
  apply_safety_limits();
}

bool Device::set_options(const DeviceOptions& options) {
  if (started_ || !options.valid()) return false;
  options_ = options;
  angles_valid_ = false;  // a new calibration: convert afresh
  apply_safety_limits();
  return true;
}

void Device::apply_safety_limits() {
  const float cpd[hal::kLinkCount] = {options_.calibration[0].counts_per_deg,
                                      options_.calibration[1].counts_per_deg};
  supervisor_.configure(options_.safety, soft_, cpd,
                        static_cast<float>(options_.pd_period_us) * 1.0e-6f);
  queue_.set_limits(soft_);
  executor_.set_limits(soft_);
  executor_.set_timing(options_.motion);
}

void Device::start() {
  if (started_) return;
  started_ = true;
  motors_.disable();
  using sched::Task;
  sched::TaskConfig error = sched::default_task_config(Task::kError);
  error.period_us = options_.error_period_us;
  error.deadline_us = options_.pd_period_us;
  sched::TaskConfig pd = sched::default_task_config(Task::kPd);
  pd.period_us = options_.pd_period_us;
  sched::TaskConfig fuzzy = sched::default_task_config(Task::kFuzzy);
  fuzzy.period_us = options_.fuzzy_period_us;
  sched::TaskConfig trajectory = sched::default_task_config(Task::kTrajectory);
  trajectory.period_us = options_.trajectory_period_us;
  sched::TaskConfig comm = sched::default_task_config(Task::kComm);
  comm.period_us = options_.comm_period_us;
  tasks_.add(error, &Device::error_task, this);
  tasks_.add(pd, &Device::pd_task, this);
  tasks_.add(fuzzy, &Device::fuzzy_task, this);  // ids follow sched::Task
  tasks_.add(trajectory, &Device::trajectory_task, this);
  tasks_.add(comm, &Device::comm_task, this);

  report_period_us_ = options_.report_rate_hz > 0 ? 1000000u / options_.report_rate_hz : 0u;
  pd_period_s_ = static_cast<float>(options_.pd_period_us) * 1.0e-6f;
  sample_encoders();
  executor_.hold_still(measured_deg_);
  queue_.flush(measured_deg_);
  const uint32_t now = clock_.now_us();
  last_report_us_ = now;
  last_heartbeat_us_ = now;
  supervisor_.host_contact(now);
  machine_.boot_complete();
  tasks_.start();
  send_heartbeat();
}

void Device::poll() {
  if (!started_) return;
  tasks_.poll();
  if (tasks_.overrun_flag()) {
    latch_counts();  // enter_fault records and holds the angles of now
    update_angles();
    // Timing is what every check relies on: with the motors enabled a
    // missed deadline is a fault; with them off it is only counted.
    if (machine_.motors_allowed()) {
      enter_fault(FaultCode::kTaskOverrun, safety::kNoLink,
                  static_cast<float>(tasks_.total_misses()));
    }
    tasks_.clear_overrun_flag();
  }
  // The watchdog proves the control loop alive, not the main loop: kick only
  // after a clean PD period. The PD task ran since the last kick (a frozen
  // clock runs no task), time moved on, and no deadline was missed in a whole
  // PD period: a miss restarts the count, and the next kick needs two PD
  // runs after it with no miss in between. A loop that keeps missing (even
  // every other period) lets the watchdog bite.
  const uint32_t pd_runs = tasks_.stats(static_cast<uint8_t>(sched::Task::kPd)).runs;
  const uint32_t misses = tasks_.total_misses();
  const uint32_t now = clock_.now_us();
  if (misses != misses_seen_) {
    misses_seen_ = misses;
    pd_runs_at_miss_ = pd_runs;
    return;
  }
  const bool clean_period = pd_runs - pd_runs_at_miss_ >= 2u;
  if (clean_period && pd_runs != pd_runs_at_kick_ && now != last_kick_us_ &&
      tasks_.all_deadlines_met()) {
    pd_runs_at_kick_ = pd_runs;
    last_kick_us_ = now;
    watchdog_.kick();
  }
}

void Device::set_reset_cause(hal::ResetCause cause) {
  if (started_) return;
  if (!hal::position_known_after(cause)) supervisor_.invalidate_position();
}

void Device::on_encoder_edge() { encoder_edges_ = encoder_edges_ + 1u; }

void Device::emergency_stop() {
  latch_counts();
  update_angles();
  enter_fault(FaultCode::kEmergencyStop, safety::kNoLink, 0.0f);
}

// ---------------------------------------------------------------------------
// Tasks

void Device::error_task(void* self) { static_cast<Device*>(self)->latch_counts(); }
void Device::pd_task(void* self) { static_cast<Device*>(self)->run_pd(); }
void Device::fuzzy_task(void* self) { static_cast<Device*>(self)->run_fuzzy(); }
void Device::trajectory_task(void* self) { static_cast<Device*>(self)->run_trajectory(); }
void Device::comm_task(void* self) { static_cast<Device*>(self)->run_comm(); }

// The error task (the paper's 150 us): integers only, so its thousands of
// runs a second cost little more than the task table's own bookkeeping.
// The tracking error it stands for is formed where it is consumed: the
// controllers take reference - measured in the PD task, which samples the
// encoders afresh (counts, quadrature flags, angles) at its own start. The
// quadrature flag latches in the decoder (hal::EncoderInput), so reading it
// once per PD period loses nothing.
void Device::latch_counts() {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) count_[i] = encoders_.count(static_cast<hal::Link>(i));
}

void Device::sample_encoders() {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    const hal::Link link = static_cast<hal::Link>(i);
    count_[i] = encoders_.count(link);
    quadrature_error_[i] = encoders_.quadrature_error(link);
  }
  update_angles();
}

float Device::angle_of(uint8_t i) const {
  if (angles_valid_ && count_[i] == angle_count_[i]) return measured_deg_[i];
  const LinkCalibration& cal = options_.calibration[i];
  return cal.zero_offset_deg + static_cast<float>(count_[i]) / cal.counts_per_deg;
}

void Device::update_angles() {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (angles_valid_ && count_[i] == angle_count_[i]) continue;
    measured_deg_[i] = angle_of(i);
    angle_count_[i] = count_[i];
  }
  angles_valid_ = true;
}

void Device::estimate_velocity(uint32_t now_us) {
  velocity_time_us_[velocity_head_] = now_us;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) velocity_angle_[velocity_head_][i] = measured_deg_[i];
  const size_t newest = velocity_head_;
  velocity_head_ = (velocity_head_ + 1) % kVelocitySamples;
  if (velocity_filled_ < kVelocitySamples) ++velocity_filled_;
  // The oldest sample inside the window (at least one period back).
  size_t back = 1;
  while (back + 1 < velocity_filled_ &&
         now_us - velocity_time_us_[(newest + kVelocitySamples - back - 1) % kVelocitySamples] <=
             options_.velocity_window_us) {
    ++back;
  }
  if (velocity_filled_ < 2) {
    velocity_deg_s_[0] = velocity_deg_s_[1] = 0.0f;
    return;
  }
  const size_t oldest = (newest + kVelocitySamples - back) % kVelocitySamples;
  const uint32_t span_us = now_us - velocity_time_us_[oldest];
  if (span_us == 0) return;
  if (span_us != velocity_span_us_) {
    velocity_span_us_ = span_us;
    velocity_inv_span_s_ = 1.0f / (static_cast<float>(span_us) * 1.0e-6f);
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    velocity_deg_s_[i] = (measured_deg_[i] - velocity_angle_[oldest][i]) * velocity_inv_span_s_;
  }
}

safety::SupervisorInput Device::supervisor_input(uint32_t now_us) const {
  safety::SupervisorInput in;
  in.now_us = now_us;
  in.motors_enabled = machine_.motors_allowed();
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    safety::LinkSample& s = in.link[i];
    s.measured_deg = measured_deg_[i];
    s.measured_velocity_deg_s = velocity_deg_s_[i];
    s.reference_deg = executor_.reference_deg(i);
    s.reference_velocity_deg_s = executor_.reference_velocity_deg_s(i);
    s.duty = duty_[i];
    s.count = count_[i];
    s.quadrature_error = quadrature_error_[i];
  }
  return in;
}

void Device::compute_duties(bool motors_allowed) {
  const float dt_s = pd_period_s_;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!motors_allowed) {
      duty_[i] = 0.0f;
      continue;
    }
    const uint8_t other = static_cast<uint8_t>(1 - i);
    control::JointSample sample;
    sample.reference_deg = executor_.reference_deg(i);
    sample.reference_deg_s = executor_.reference_velocity_deg_s(i);
    sample.measured_deg = measured_deg_[i];
    sample.measured_deg_s = velocity_deg_s_[i];
    sample.partner_deg = executor_.settled() ? measured_deg_[other] : executor_.reference_deg(other);
    duty_[i] = controllers_[i].active().update(sample, dt_s);
  }
}

void Device::run_pd() {
  const uint32_t now = clock_.now_us();
  const uint32_t dt_us = pd_primed_ ? now - last_pd_us_ : options_.pd_period_us;
  last_pd_us_ = now;
  pd_primed_ = true;
  sample_encoders();
  estimate_velocity(now);

  const bool allowed = machine_.motors_allowed() && !supervisor_.latched();
  if (allowed) {
    executor_.step(dt_us, queue_);
    // The host fell silent: hold first (a USB hiccup ends in a pause); the
    // supervisor faults at host_fault_ms.
    if (machine_.state() == DeviceState::kRunning && supervisor_.host_hold_due(now)) hold_job();
  } else {
    executor_.hold_still(measured_deg_);
  }
  compute_duties(allowed);

  // Patient resistance: only while the job moves the leg along its path.
  if (allowed && machine_.state() == DeviceState::kRunning &&
      executor_.mode() == MotionExecutor::Mode::kOnPath) {
    uint8_t mask = 0;
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      const float predicted =
          controller_kind_ == control::ControllerKind::kRehap
              ? controllers_[i].rehap().feedforward_duty()
              : resistance_.model_duty(i, executor_.reference_velocity_deg_s(i));
      if (resistance_.update(i, now, !control::is_zero(executor_.direction(i)), duty_[i], predicted,
                             executor_.reference_deg(i), measured_deg_[i],
                             executor_.reference_velocity_deg_s(i))) {
        mask = static_cast<uint8_t>(mask | (1u << i));
      }
    }
    if (mask != 0) {
      back_off(mask);
      compute_duties(allowed);  // the push stops in this very period
    }
  }

  const safety::FaultRecord& fault = supervisor_.check(supervisor_input(now));
  if (fault.code != FaultCode::kNone) {
    if (machine_.state() != DeviceState::kFault) enter_fault(fault.code, fault.link, fault.value);
    motors_.disable();
    duty_[0] = duty_[1] = 0.0f;
    return;
  }
  if (!allowed) {
    motors_.disable();  // refreshed every period: off unless driven
    return;
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) motors_.set_duty(static_cast<hal::Link>(i), duty_[i]);

  if (executor_.segments_completed() != completed_seen_) {
    completed_seen_ = executor_.segments_completed();
    counters_.last_completed_segment_id = executor_.last_completed_id();
    emit_simple(protocol::MessageType::kSegmentCompleted, executor_.last_completed_id());
  }
}

// The fuzzy task (Table 6: 10 ms, priority 3): reschedules the "paper"
// controller's kp, kv from the latest error and error rate its PD update saw
// (a link not updated since its reset keeps its Nu gains). Nothing to do
// for the "rehap" controller.
void Device::run_fuzzy() {
  if (controller_kind_ != control::ControllerKind::kPaper) return;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) controllers_[i].paper().schedule_gains();
}

void Device::run_trajectory() {
  switch (machine_.state()) {
    case DeviceState::kIdle:
      if (!queue_.empty()) start_next_segment();
      break;
    case DeviceState::kRunning:
      if (executor_.settled() && !executor_.has_segment()) {
        if (!queue_.empty()) {
          start_next_segment();
        } else {
          machine_.run_finished();
        }
      }
      break;
    case DeviceState::kHeld:
      if (!executor_.settled()) break;
      if (machine_.cancel_pending()) {
        executor_.hold_still(executor_.reference_deg());
        queue_.flush(executor_.reference_deg());
        machine_.cancel_complete();
        hold_reached_sent_ = true;
        break;
      }
      if (!hold_reached_sent_) {
        hold_reached_sent_ = true;
        emit_simple(protocol::MessageType::kHoldReached, 0);
      }
      break;
    default:
      break;
  }
}

void Device::enter_fault(FaultCode code, uint8_t link, float value) {
  // Motors first: everything else is bookkeeping.
  motors_.disable();
  duty_[0] = duty_[1] = 0.0f;
  const uint32_t now = clock_.now_us();
  supervisor_.trip(code, link, value, now);
  if (machine_.state() == DeviceState::kFault) return;
  machine_.fault();
  queue_.flush(measured_deg_);
  executor_.hold_still(measured_deg_);
  resistance_.reset();
  ++counters_.faults_raised;
  emit_fault(supervisor_.fault());
}

}  // namespace rehap::device
