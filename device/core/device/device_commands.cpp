// The Device's answers to host commands (device/PROTOCOL.md §4). Each
// handler either acts or rejects with a reason; a rejected command changes
// nothing. Realtime commands act here, in the comm task that decoded them.
#include <cstring>
#include <type_traits>

#include "device/device.hpp"

namespace rehap::device {

using protocol::RejectReason;
using safety::FaultCode;

namespace {

// Patient parameters the leg model is built for (M3): outside them the
// feed-forward would command absurd gravity torques. 0 and 0 means "no
// patient data" (the default leg model).
constexpr float kPatientHeightMinM = 1.0f;
constexpr float kPatientHeightMaxM = 2.2f;
constexpr float kPatientWeightMinKg = 20.0f;
constexpr float kPatientWeightMaxKg = 200.0f;
constexpr uint32_t kDetailHeight = 1;
constexpr uint32_t kDetailWeight = 2;
constexpr uint32_t kDetailSensitivity = 3;

uint8_t link_mask_of(const MotionExecutor& executor) {
  uint8_t mask = 0;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (executor.direction(i) != 0.0f) mask = static_cast<uint8_t>(mask | (1u << i));
  }
  return mask;
}

}  // namespace

void Device::on_command(const uint8_t* payload, size_t length, bool early) {
  const uint8_t type = protocol::payload_type(payload, length);
  if (early) {
    // This session's identify_request again (its response was lost): answer
    // it again, and nothing more (no hold, no new session).
    protocol::IdentifyRequest again;
    if (protocol::decode_payload(payload, length, again)) {
      answer_identify(again.session_nonce);
      return;
    }
    // A stop command that overtook a lost frame: stop now; the in-order
    // copy arrives later and is harmless (stops are idempotent).
    protocol::dispatch(payload, length, [&](const auto& message) {
      using M = std::decay_t<decltype(message)>;
      if constexpr (protocol::is_stop_command(static_cast<uint8_t>(M::kType))) handle(message);
    });
    return;
  }
  rejecting_type_ = type;
  const protocol::DecodeStatus status =
      protocol::dispatch(payload, length, [&](const auto& message) { handle(message); });
  if (status == protocol::DecodeStatus::kUnknownType || status == protocol::DecodeStatus::kEmpty) {
    PendingEvent e;
    e.type = protocol::MessageType::kCommandRejected;
    e.rejected_type = type;
    e.reason = RejectReason::kUnknownType;
    ++counters_.commands_rejected;
    push_event(e);
  } else if (status == protocol::DecodeStatus::kMalformed) {
    PendingEvent e;
    e.type = protocol::MessageType::kCommandRejected;
    e.rejected_type = type;
    e.reason = RejectReason::kMalformed;
    ++counters_.commands_rejected;
    push_event(e);
  }
  rejecting_type_ = 0;
}

void Device::reject(RejectReason reason, uint32_t detail) {
  PendingEvent e;
  e.type = protocol::MessageType::kCommandRejected;
  e.rejected_type = rejecting_type_;
  e.reason = reason;
  e.detail = detail;
  ++counters_.commands_rejected;
  push_event(e);
}

template <class M>
void Device::handle(const M&) {
  // A device -> host message sent to the device.
  rejecting_type_ = static_cast<uint8_t>(M::kType);
  reject(RejectReason::kUnknownType);
}

void Device::handle(const protocol::IdentifyRequest& m) {
  answer_identify(m.session_nonce);
  // A new session knows nothing of the job that was running: hold it, and
  // let the host decide (resume or cancel). Never restart anything here.
  if (machine_.state() == DeviceState::kRunning) hold_job();
}

void Device::answer_identify(uint32_t session_nonce) {
  protocol::IdentifyResponse r;
  r.protocol_hash = protocol::protocol_hash();
  r.boot_id = boot_id_;
  r.queue_capacity = static_cast<uint8_t>(MotionQueue::kCapacity);
  r.max_frame_bytes = static_cast<uint8_t>(protocol::kMaxFrameBytes);
  r.window_frames = static_cast<uint8_t>(protocol::kWindowFrames);
  const char* v = options_.firmware_version != nullptr ? options_.firmware_version : "";
  std::strncpy(r.firmware_version, v, protocol::kFirmwareVersionBytes - 1);
  r.firmware_version[protocol::kFirmwareVersionBytes - 1] = '\0';
  r.session_nonce = session_nonce;
  r.position_valid = supervisor_.position_valid() ? 1u : 0u;
  link_.send(r);
}

void Device::handle(const protocol::SetReportRate& m) {
  const uint32_t pd_rate_hz = 1000000u / options_.pd_period_us;
  if (m.report_rate_hz > pd_rate_hz || m.report_rate_hz > 1000u) {
    reject(RejectReason::kOutOfRange, m.report_rate_hz);
    return;
  }
  report_period_us_ = m.report_rate_hz > 0 ? 1000000u / m.report_rate_hz : 0u;
}

void Device::handle(const protocol::Configure& m) {
  if (!protocol::configure_crc_ok(m)) {
    reject(RejectReason::kConfigCrcMismatch);
    return;
  }
  if (!machine_.accepts_configuration()) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kWrongState));
    return;
  }
  safety::LinkLimits soft[hal::kLinkCount] = {
      {m.femur.min_deg, m.femur.max_deg, m.femur.max_speed_deg_s},
      {m.tibia.min_deg, m.tibia.max_deg, m.tibia.max_speed_deg_s}};
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!soft[i].within(safety::hard_envelope(static_cast<hal::Link>(i)))) {
      reject(RejectReason::kOutOfLimits, i);
      return;
    }
  }
  const float s = m.resistance_sensitivity;
  if (!(s >= 0.0f && s <= 1.0f)) {
    reject(RejectReason::kOutOfRange, kDetailSensitivity);
    return;
  }
  const bool no_patient = m.patient_height_m == 0.0f && m.patient_weight_kg == 0.0f;
  if (!no_patient) {
    if (!(m.patient_height_m >= kPatientHeightMinM && m.patient_height_m <= kPatientHeightMaxM)) {
      reject(RejectReason::kOutOfRange, kDetailHeight);
      return;
    }
    if (!(m.patient_weight_kg >= kPatientWeightMinKg && m.patient_weight_kg <= kPatientWeightMaxKg)) {
      reject(RejectReason::kOutOfRange, kDetailWeight);
      return;
    }
  }
  if (machine_.state() == DeviceState::kIdle) {
    // Holding the leg: the new range must contain where the leg is (the
    // measured angle: the supervisor checks the measured one, and the
    // reference may sit up to the following error away from it), or the
    // supervisor would trip on the next period; and where it is held (the
    // reference the next segment must start from). The PD task's latest
    // sample (at most one period old) is the measured angle.
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      if (!soft[i].contains(measured_deg_[i]) || !soft[i].contains(executor_.reference_deg(i))) {
        reject(RejectReason::kOutOfLimits, i);
        return;
      }
    }
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) soft_[i] = soft[i];
  apply_safety_limits();
  controller_kind_ = m.controller == protocol::Controller::kPaper ? control::ControllerKind::kPaper
                                                                  : control::ControllerKind::kRehap;
  control::LegModel leg{};
  if (!no_patient) {
    leg = control::LegModel::from_patient(m.patient_height_m, m.patient_weight_kg);
  }
  for (control::LinkControllers& c : controllers_) {
    c.rehap().set_leg(leg);
    c.select(controller_kind_);
  }
  resistance_.configure(options_.resistance.at_sensitivity(s));
  config_crc_ = m.config_crc;
  configured_ = true;
  if (machine_.state() == DeviceState::kIdle) queue_.flush(executor_.reference_deg());
}

void Device::handle(const protocol::QueueSegment& m) {
  if (m.segment_id == protocol::kNoSegment) {
    reject(RejectReason::kMalformed, m.segment_id);
    return;
  }
  if (!machine_.accepts_segments()) {
    reject(RejectReason::kWrongState, m.segment_id);
    return;
  }
  Segment s;
  s.id = m.segment_id;
  s.duration_ms = m.duration_ms;
  s.start_deg[0] = m.femur_start_deg;
  s.end_deg[0] = m.femur_end_deg;
  s.start_deg[1] = m.tibia_start_deg;
  s.end_deg[1] = m.tibia_end_deg;
  const QueueResult result = queue_.push(s);
  if (result == QueueResult::kFull) {
    reject(RejectReason::kQueueFull, m.segment_id);
    return;
  }
  if (result != QueueResult::kAccepted) {
    reject(RejectReason::kOutOfLimits, m.segment_id);
    return;
  }
  if (machine_.state() == DeviceState::kIdle) start_next_segment();
}

void Device::start_next_segment() {
  if (!executor_.settled() || executor_.has_segment()) return;
  if (machine_.state() == DeviceState::kIdle && machine_.begin_run() != Refusal::kNone) return;
  if (machine_.state() != DeviceState::kRunning) return;
  executor_.start(queue_);
  resistance_.reset();
}

void Device::handle(const protocol::Estop&) {
  enter_fault(FaultCode::kEmergencyStop, safety::kNoLink, 0.0f);
}

void Device::hold_job() {
  if (machine_.state() != DeviceState::kRunning) return;
  executor_.request_hold();
  machine_.hold();
  hold_reached_sent_ = false;
}

void Device::handle(const protocol::Hold&) { hold_job(); }

void Device::handle(const protocol::Resume&) {
  if (machine_.state() != DeviceState::kHeld) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kWrongState));
    return;
  }
  if (machine_.cancel_pending()) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kBusy));
    return;
  }
  const bool on_path = executor_.has_segment();
  if (on_path && !executor_.request_resume()) {
    // Still backing off: resume once it has settled.
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kBusy));
    return;
  }
  if (!on_path && !executor_.settled()) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kBusy));
    return;
  }
  supervisor_.host_contact(clock_.now_us());
  resistance_.reset();
  machine_.resume(on_path || !queue_.empty());
  if (!on_path) start_next_segment();
}

void Device::handle(const protocol::Cancel&) {
  const DeviceState state = machine_.state();
  if (state == DeviceState::kRunning || state == DeviceState::kHeld) {
    executor_.request_hold();
    // No further segment may start while the cancel decelerates.
    queue_.flush(executor_.reference_deg());
    machine_.cancel();
  } else if (state == DeviceState::kIdle) {
    queue_.flush(executor_.reference_deg());
  }
}

void Device::handle(const protocol::ClearFault& m) {
  if (machine_.state() != DeviceState::kFault) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kWrongState));
    return;
  }
  if (m.fault_code != static_cast<uint16_t>(supervisor_.fault().code)) {
    reject(RejectReason::kFaultMismatch, static_cast<uint16_t>(supervisor_.fault().code));
    return;
  }
  sample_encoders();
  const safety::SupervisorInput input = supervisor_input(clock_.now_us());
  const bool persists = supervisor_.cause_persists(input);
  if (machine_.clear_fault(persists) != Refusal::kNone || !supervisor_.clear(input)) {
    const bool limits = supervisor_.fault().code == FaultCode::kHardEnvelope ||
                        supervisor_.fault().code == FaultCode::kSoftLimit;
    reject(limits ? RejectReason::kOutOfLimits : RejectReason::kWrongState,
           static_cast<uint32_t>(Refusal::kCausePersists));
    return;
  }
  // LOCKED: motors off until a fresh unlock.
  for (control::LinkControllers& c : controllers_) c.active().reset();
  motors_.disable();
}

void Device::back_off(uint8_t link_mask) {
  const DeviceState state = machine_.state();
  if (state != DeviceState::kRunning && state != DeviceState::kHeld) return;
  const uint8_t moving = link_mask_of(executor_);
  const bool moves = executor_.request_backoff(measured_deg_, resistance_.config().backoff_deg);
  // Already backing off (e.g. a discomfort repeated in order after acting
  // on it early): nothing new to do or report.
  if (!moves && executor_.mode() == MotionExecutor::Mode::kDetour) return;
  if (state == DeviceState::kRunning) machine_.hold();
  hold_reached_sent_ = false;
  resistance_.reset();
  emit_resistance(link_mask != 0 ? link_mask : moving);
}

void Device::handle(const protocol::Discomfort&) {
  // The patient asked to stop: the same response as felt resistance. With
  // no motion there is nothing to reverse; the event still records it.
  const DeviceState state = machine_.state();
  if (state == DeviceState::kRunning || state == DeviceState::kHeld) {
    back_off(0);
  } else {
    emit_resistance(0);
  }
}

bool Device::inside_soft_limits() const {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!soft_[i].contains(measured_deg_[i])) return false;
  }
  return true;
}

void Device::handle(const protocol::Unlock& m) {
  if (machine_.state() != DeviceState::kLocked) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kWrongState));
    return;
  }
  if (!configured_) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kNotConfigured));
    return;
  }
  if (m.config_crc != config_crc_) {
    reject(RejectReason::kConfigCrcMismatch, config_crc_);
    return;
  }
  if (!supervisor_.position_valid()) {
    // A reset other than power-on, or an encoder fault: the angles the
    // limits are checked against may be wrong. The host must re-reference
    // (set_position, after the therapist confirms the pose).
    reject(RejectReason::kPositionUnknown);
    return;
  }
  sample_encoders();
  if (machine_.unlock(configured_, inside_soft_limits()) != Refusal::kNone) {
    reject(RejectReason::kOutOfLimits, static_cast<uint32_t>(Refusal::kOutsideLimits));
    return;
  }
  // Hold exactly where the leg is; the first segment must start here.
  executor_.hold_still(measured_deg_);
  queue_.flush(measured_deg_);
  for (control::LinkControllers& c : controllers_) c.active().reset();
  resistance_.reset();
  supervisor_.host_contact(clock_.now_us());
}

void Device::handle(const protocol::SetPosition& m) {
  // Re-referencing moves every angle check: only with the motors off and
  // nothing latched, and never onto a failing encoder.
  if (machine_.state() != DeviceState::kLocked) {
    reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kWrongState));
    return;
  }
  const float target[hal::kLinkCount] = {m.femur_deg, m.tibia_deg};
  sample_encoders();
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!safety::hard_envelope(static_cast<hal::Link>(i)).contains(target[i])) {
      reject(RejectReason::kOutOfLimits, i);
      return;
    }
    if (quadrature_error_[i]) {
      reject(RejectReason::kWrongState, static_cast<uint32_t>(Refusal::kCausePersists));
      return;
    }
  }
  PendingEvent e;
  e.type = protocol::MessageType::kPositionSet;
  e.femur_deg = target[0];
  e.tibia_deg = target[1];
  e.was_deg[0] = measured_deg_[0];
  e.was_deg[1] = measured_deg_[1];
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    // angle = zero_offset + count / counts_per_deg: move the offset so the
    // count read now is the confirmed angle.
    LinkCalibration& cal = options_.calibration[i];
    const float shift = target[i] - measured_deg_[i];
    cal.zero_offset_deg = target[i] - static_cast<float>(count_[i]) / cal.counts_per_deg;
    // The speed estimate's history moves with it: no phantom velocity.
    for (size_t k = 0; k < kVelocitySamples; ++k) velocity_angle_[k][i] += shift;
  }
  angles_valid_ = false;  // a new calibration: convert afresh
  sample_encoders();
  executor_.hold_still(measured_deg_);
  queue_.flush(measured_deg_);
  supervisor_.position_referenced();
  push_event(e);
}

}  // namespace rehap::device
