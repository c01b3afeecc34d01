// The device state machine; see state_machine.hpp.
#include "device/state_machine.hpp"

namespace rehap::device {

const char* refusal_name(Refusal refusal) {
  switch (refusal) {
    case Refusal::kNone: return "none";
    case Refusal::kWrongState: return "wrong_state";
    case Refusal::kNotConfigured: return "not_configured";
    case Refusal::kCausePersists: return "cause_persists";
    case Refusal::kOutsideLimits: return "outside_limits";
    case Refusal::kBusy: return "busy";
  }
  return "unknown";
}

const char* state_name(DeviceState state) {
  switch (state) {
    case DeviceState::kBoot: return "boot";
    case DeviceState::kLocked: return "locked";
    case DeviceState::kIdle: return "idle";
    case DeviceState::kRunning: return "running";
    case DeviceState::kHeld: return "held";
    case DeviceState::kFault: return "fault";
  }
  return "unknown";
}

void StateMachine::boot_complete() {
  if (state_ == DeviceState::kBoot) state_ = DeviceState::kLocked;
}

Refusal StateMachine::unlock(bool configured, bool inside_limits) {
  if (state_ != DeviceState::kLocked) return Refusal::kWrongState;
  if (!configured) return Refusal::kNotConfigured;
  if (!inside_limits) return Refusal::kOutsideLimits;
  state_ = DeviceState::kIdle;
  return Refusal::kNone;
}

Refusal StateMachine::begin_run() {
  if (state_ != DeviceState::kIdle) return Refusal::kWrongState;
  state_ = DeviceState::kRunning;
  return Refusal::kNone;
}

void StateMachine::run_finished() {
  if (state_ == DeviceState::kRunning) state_ = DeviceState::kIdle;
}

void StateMachine::hold() {
  if (state_ == DeviceState::kRunning) state_ = DeviceState::kHeld;
}

Refusal StateMachine::resume(bool job_left) {
  if (state_ != DeviceState::kHeld) return Refusal::kWrongState;
  if (cancel_pending_) return Refusal::kBusy;
  state_ = job_left ? DeviceState::kRunning : DeviceState::kIdle;
  return Refusal::kNone;
}

void StateMachine::cancel() {
  if (state_ == DeviceState::kRunning || state_ == DeviceState::kHeld) {
    state_ = DeviceState::kHeld;
    cancel_pending_ = true;
  }
}

void StateMachine::cancel_complete() {
  if (state_ == DeviceState::kHeld && cancel_pending_) state_ = DeviceState::kIdle;
  cancel_pending_ = false;
}

void StateMachine::fault() {
  state_ = DeviceState::kFault;
  cancel_pending_ = false;
}

Refusal StateMachine::clear_fault(bool cause_persists) {
  if (state_ != DeviceState::kFault) return Refusal::kWrongState;
  if (cause_persists) return Refusal::kCausePersists;
  state_ = DeviceState::kLocked;
  return Refusal::kNone;
}

}  // namespace rehap::device
