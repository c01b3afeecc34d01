// The device state machine (DESIGN §6): which command is allowed in which
// state, and where it leads. It holds only the state; the Device carries out
// the motion each transition implies (motion_executor.hpp) and the
// supervisor decides when to fault (safety/supervisor.hpp).
//
//   BOOT --start--> LOCKED --unlock (configured, inside limits)--> IDLE
//   IDLE --segment queued--> RUNNING --queue ran out--> IDLE
//   RUNNING --hold / resistance / discomfort / host silent 300 ms--> HELD
//   HELD --resume--> RUNNING (or IDLE when nothing is left to run)
//   RUNNING, HELD --cancel--> HELD until stopped, then queue flushed --> IDLE
//   any --fault / e-stop--> FAULT --clear-fault (cause gone)--> LOCKED
//
// Rules that make it safe:
//   - FAULT is latched. Clearing it leads to LOCKED, never to motion; motion
//     needs a fresh unlock, so nothing restarts by itself after a fault, a
//     reset (BOOT -> LOCKED) or a reconnect.
//   - Commands that only take motion away (hold, cancel, discomfort,
//     e-stop) are never refused: in states without motion they are accepted
//     and change nothing.
//   - Commands that can lead to motion (unlock, resume, segments) are
//     refused, with a reason, unless every precondition holds.
#pragma once

#include <cstdint>

#include "device/device_state.hpp"

namespace rehap::device {

enum class Refusal : uint8_t {
  kNone = 0,           // accepted
  kWrongState = 1,     // not allowed in this state
  kNotConfigured = 2,  // unlock before a valid configuration
  kCausePersists = 3,  // clear-fault while the fault's cause is still there
  kOutsideLimits = 4,  // unlock with a link outside its soft limits
  kBusy = 5,           // a cancel is still stopping the motion
};

const char* refusal_name(Refusal refusal);
const char* state_name(DeviceState state);

class StateMachine {
 public:
  DeviceState state() const { return state_; }
  // A cancel is decelerating (state HELD); the queue is flushed when it stops.
  bool cancel_pending() const { return cancel_pending_; }

  // Motors may be driven only in these states.
  bool motors_allowed() const {
    return state_ == DeviceState::kIdle || state_ == DeviceState::kRunning ||
           state_ == DeviceState::kHeld;
  }
  // Segments may be queued in these (a cancel in progress refuses them: they
  // would be flushed).
  bool accepts_segments() const { return motors_allowed() && !cancel_pending_; }
  // Configuration may change only with no job in progress.
  bool accepts_configuration() const {
    return state_ == DeviceState::kLocked || state_ == DeviceState::kIdle ||
           state_ == DeviceState::kFault;
  }

  // BOOT -> LOCKED once the device is up (motors still off).
  void boot_complete();
  // LOCKED -> IDLE.
  Refusal unlock(bool configured, bool inside_limits);
  // IDLE -> RUNNING when the first segment starts.
  Refusal begin_run();
  // RUNNING -> IDLE when the last queued segment has ended.
  void run_finished();
  // RUNNING -> HELD (operator hold, resistance, discomfort, host silence).
  // Never refused.
  void hold();
  // HELD -> RUNNING; with nothing left to run (`job_left` false) HELD -> IDLE.
  Refusal resume(bool job_left);
  // RUNNING -> HELD with a cancel pending; HELD -> cancel pending; the
  // device calls cancel_complete() once the motion has stopped. In other
  // states nothing happens (the queue is flushed by the device). Never
  // refused.
  void cancel();
  // HELD (cancel pending) -> IDLE after the queue is flushed.
  void cancel_complete();
  // any -> FAULT.
  void fault();
  // FAULT -> LOCKED unless the cause persists.
  Refusal clear_fault(bool cause_persists);

 private:
  DeviceState state_ = DeviceState::kBoot;
  bool cancel_pending_ = false;
};

}  // namespace rehap::device
