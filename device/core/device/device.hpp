// The Device: the whole firmware core wired together, behind the five hal
// interfaces. The Due sketch and rehap-sim both do exactly this:
//
//   Device device(clock, encoders, motors, serial, watchdog, boot_id);
//   device.start();                     // motors off, LOCKED, tasks running
//   for (;;) device.poll();             // main loop
//   // encoder interrupt (optional):     device.on_encoder_edge();
//
// What it does each poll(): runs the task table (device_options.hpp lists
// the tasks), then kicks the watchdog only after a clean PD period: the PD
// task ran since the last kick, the clock moved on, and no task missed a
// deadline since the last kick (a frozen clock or recurring misses starve
// it); a missed deadline with the motors enabled is the task_overrun fault.
//
// From the host (device/PROTOCOL.md) it takes configure (the patient's
// limits, controller, resistance sensitivity), unlock, segments into the
// motion queue, and realtime commands that act at once: e-stop, hold,
// resume, cancel, clear-fault, discomfort. It answers with acks/naks,
// state reports at the configured rate (default 100 Hz), events (fault,
// resistance, segment completed, hold reached, command rejected) and a
// heartbeat every 100 ms.
//
// Safety, in one place (details in state_machine.hpp, FAULTS.md):
//   - motors disabled from construction until an unlock; disabled again by
//     any fault within the PD period that found it, and refreshed every PD
//     period (a state without motion calls disable() each time);
//   - nothing restarts motion by itself: not a clear-fault (-> LOCKED), not
//     a reset (BOOT -> LOCKED), not a reconnect (identify holds a running
//     job; the host must resume);
//   - the host falling silent holds the job at 300 ms and faults at 1 s;
//   - patient resistance and discomfort back the leg off and hold.
//
// Single-threaded: every task runs from poll(); only on_encoder_edge() may
// run in an interrupt, and it touches nothing but two words.
#pragma once

#include <cstddef>
#include <cstdint>

#include "control/link_controllers.hpp"
#include "device/device_options.hpp"
#include "device/device_state.hpp"
#include "device/motion_executor.hpp"
#include "device/motion_queue.hpp"
#include "device/resistance.hpp"
#include "device/state_machine.hpp"
#include "hal/hardware.hpp"
#include "protocol/device_link.hpp"
#include "protocol/messages.hpp"
#include "safety/supervisor.hpp"
#include "sched/task_table.hpp"

namespace rehap::device {

class Device final : private protocol::CommandSink {
 public:
  // PD samples kept for the speed estimate: the longest velocity window is
  // (kVelocitySamples - 1) PD periods.
  static constexpr uint32_t kVelocitySamples = 32;

  Device(hal::Clock& clock, hal::EncoderInput& encoders, hal::MotorOutput& motors,
         hal::ByteLink& link, hal::Watchdog& watchdog, uint32_t boot_id);

  // Machine options; only before start() (later calls are ignored). Returns
  // false, keeping the defaults, for an invalid set.
  bool set_options(const DeviceOptions& options);

  // Why the processor last reset, from the port; only before start()
  // (default: power-on). Any cause but power-on leaves the joint angles
  // unknown: unlock is refused until the host's set_position (FAULTS.md,
  // "Position").
  void set_reset_cause(hal::ResetCause cause);
  // False after a non-power-on reset or any encoder fault, until a
  // set_position; reported in identify, heartbeats and state reports.
  bool position_valid() const { return supervisor_.position_valid(); }

  // Disables the motors, enters LOCKED and starts the task table.
  void start();
  // Runs every task that is due; call as often as possible.
  void poll();
  // From the encoder interrupt, if the port has one: counts edges only.
  void on_encoder_edge();

  // A local emergency stop (a port's button or the simulator's console):
  // the same as the host's e-stop.
  void emergency_stop();

  // Observers, for the ports, the simulator and the tests.
  DeviceState state() const { return machine_.state(); }
  const safety::FaultRecord& fault() const { return supervisor_.fault(); }
  bool configured() const { return configured_; }
  uint32_t config_crc() const { return configured_ ? config_crc_ : 0; }
  size_t queue_credits() const { return queue_.credits(); }
  const MotionQueue& queue() const { return queue_; }
  const MotionExecutor& executor() const { return executor_; }
  // The angle of the latest encoder sample (the error task's, or a fresher
  // one taken by the PD task or a command).
  float measured_deg(hal::Link link) const { return angle_of(index(link)); }
  float measured_velocity_deg_s(hal::Link link) const { return velocity_deg_s_[index(link)]; }
  float reference_deg(hal::Link link) const { return executor_.reference_deg(index(link)); }
  float duty(hal::Link link) const { return duty_[index(link)]; }
  uint32_t encoder_edges() const { return encoder_edges_; }
  const sched::TaskTable& tasks() const { return tasks_; }
  // One link's controllers (telemetry and tests: e.g. the paper
  // controller's scheduled gains).
  const control::LinkControllers& link_controllers(hal::Link link) const {
    return controllers_[static_cast<uint8_t>(link)];
  }
  const DeviceOptions& options() const { return options_; }
  const protocol::StickyCounters& counters() const { return counters_; }

 private:
  static constexpr size_t kEventSlots = 16;

  // A queued device -> host event (built into its message when sent).
  struct PendingEvent {
    protocol::MessageType type = protocol::MessageType::kFaultRaised;
    uint32_t event_index = 0;
    uint32_t time_us = 0;
    uint16_t fault_code = 0;
    uint8_t link_mask = 0;
    float femur_deg = 0.0f;
    float tibia_deg = 0.0f;
    uint32_t segment_id = 0;
    uint8_t rejected_type = 0;
    protocol::RejectReason reason = protocol::RejectReason::kMalformed;
    uint32_t detail = 0;
    float was_deg[hal::kLinkCount] = {0.0f, 0.0f};  // position_set: the angles before
  };

  static uint8_t index(hal::Link link) { return static_cast<uint8_t>(link); }

  // Tasks (device.cpp).
  static void error_task(void* self);
  static void pd_task(void* self);
  static void fuzzy_task(void* self);
  static void trajectory_task(void* self);
  static void comm_task(void* self);
  void latch_counts();
  void sample_encoders();
  void update_angles();
  float angle_of(uint8_t link) const;
  void run_pd();
  void run_fuzzy();
  void run_trajectory();
  void run_comm();
  void estimate_velocity(uint32_t now_us);
  void compute_duties(bool motors_allowed);
  safety::SupervisorInput supervisor_input(uint32_t now_us) const;
  void enter_fault(safety::FaultCode code, uint8_t link, float value);
  void apply_safety_limits();

  // Commands (device_commands.cpp).
  void on_command(const uint8_t* payload, size_t length, bool early) override;
  void handle(const protocol::IdentifyRequest&);
  void handle(const protocol::HostHeartbeat&) {}
  void handle(const protocol::SetReportRate&);
  void handle(const protocol::Configure&);
  void handle(const protocol::QueueSegment&);
  void handle(const protocol::Estop&);
  void handle(const protocol::Hold&);
  void handle(const protocol::Resume&);
  void handle(const protocol::Cancel&);
  void handle(const protocol::ClearFault&);
  void handle(const protocol::Discomfort&);
  void handle(const protocol::Unlock&);
  void handle(const protocol::SetPosition&);
  void answer_identify(uint32_t session_nonce);
  template <class M> void handle(const M&);  // device -> host types: rejected
  void hold_job();
  void back_off(uint8_t link_mask);
  void start_next_segment();
  void reject(protocol::RejectReason reason, uint32_t detail = 0);
  bool inside_soft_limits() const;

  // Reports and events (device_reports.cpp).
  void push_event(const PendingEvent& event);
  void emit_fault(const safety::FaultRecord& record);
  void emit_resistance(uint8_t link_mask);
  void emit_simple(protocol::MessageType type, uint32_t segment_id);
  void flush_events();
  void send_report();
  void send_heartbeat();
  bool send_event(const PendingEvent& event);

  hal::Clock& clock_;
  hal::EncoderInput& encoders_;
  hal::MotorOutput& motors_;
  hal::Watchdog& watchdog_;
  const uint32_t boot_id_;

  DeviceOptions options_;
  bool started_ = false;
  sched::TaskTable tasks_;
  protocol::DeviceLink link_;

  StateMachine machine_;
  MotionQueue queue_;
  MotionExecutor executor_;
  safety::Supervisor supervisor_;
  ResistanceDetector resistance_;
  control::LinkControllers controllers_[hal::kLinkCount];

  // Per-run configuration from the host.
  bool configured_ = false;
  uint32_t config_crc_ = 0;
  safety::LinkLimits soft_[hal::kLinkCount];
  control::ControllerKind controller_kind_ = control::ControllerKind::kRehap;

  // The latest sample of both links. The error task only latches the
  // counts (integers); measured_deg_ follows them through update_angles(),
  // which converts a count only when it changed (the float divide is the
  // costly part, and a still link's count does not change), so every
  // reader sees the angle of the latest count, exactly as if converted at
  // once.
  int32_t count_[hal::kLinkCount] = {0, 0};
  bool quadrature_error_[hal::kLinkCount] = {false, false};
  float measured_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  int32_t angle_count_[hal::kLinkCount] = {0, 0};  // the count measured_deg_ is of
  bool angles_valid_ = false;                      // measured_deg_ matches angle_count_
  float velocity_deg_s_[hal::kLinkCount] = {0.0f, 0.0f};
  float duty_[hal::kLinkCount] = {0.0f, 0.0f};
  float velocity_angle_[kVelocitySamples][hal::kLinkCount] = {};
  uint32_t velocity_time_us_[kVelocitySamples] = {};
  size_t velocity_head_ = 0;
  size_t velocity_filled_ = 0;
  uint32_t last_pd_us_ = 0;
  bool pd_primed_ = false;
  float pd_period_s_ = 0.0025f;  // options_.pd_period_us in seconds (start())
  // The speed estimate's span and its reciprocal: the span is the same
  // every period once the window is full, so the divide is done once.
  uint32_t velocity_span_us_ = 0;
  float velocity_inv_span_s_ = 0.0f;

  // Watchdog: kicked only after a clean PD period (device.cpp, poll()).
  uint32_t pd_runs_at_kick_ = 0;
  uint32_t pd_runs_at_miss_ = 0;
  uint32_t misses_seen_ = 0;
  uint32_t last_kick_us_ = 0;

  // Job bookkeeping.
  uint32_t completed_seen_ = 0;
  bool hold_reached_sent_ = true;

  // Comm.
  uint8_t rejecting_type_ = 0;  // type byte of the command being handled
  uint32_t last_valid_frames_ = 0;
  uint32_t report_period_us_ = 10000;
  uint32_t last_report_us_ = 0;
  uint32_t last_heartbeat_us_ = 0;
  PendingEvent events_[kEventSlots];
  size_t event_head_ = 0;
  size_t event_count_ = 0;
  protocol::StickyCounters counters_;

  volatile uint32_t encoder_edges_ = 0;
};

}  // namespace rehap::device

namespace rehap {
// The ports name it rehap::Device.
using device::Device;
}  // namespace rehap
