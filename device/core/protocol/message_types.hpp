// Every message of the device protocol, one struct each (device/PROTOCOL.md
// §4 has the same tables as prose). This header holds only the types;
// include "protocol/messages.hpp", which adds the codec.
//
// A frame carries exactly one message: its first payload byte is the
// message type, the rest are the fields in the order `fields()` lists
// them, with no padding. The high bit of the type tells the direction:
// 0x01..0x7F host -> device, 0x80..0xFF device -> host.
//
// Each struct names its type id (kType), its name in the canonical
// description (kName), and lists its fields once, in wire order, in
// fields(); wire.hpp's visitors and messages.hpp's codec walk that list.
#pragma once

#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "device/device_state.hpp"
#include "protocol/wire.hpp"

namespace rehap::protocol {

// ---------------------------------------------------------------------------
// Type ids. Never renumber: add new ids, and the protocol hash changes.
enum class MessageType : uint8_t {
  // host -> device, through the reliable channel
  kIdentifyRequest = 0x01,
  kHostHeartbeat = 0x02,
  kSetReportRate = 0x03,
  kConfigure = 0x04,
  kQueueSegment = 0x05,
  // host -> device realtime commands: act at once, never queued
  kEstop = 0x10,
  kHold = 0x11,
  kResume = 0x12,
  kCancel = 0x13,
  kClearFault = 0x14,
  kDiscomfort = 0x15,
  kUnlock = 0x16,
  kSetPosition = 0x17,
  // device -> host, never resent
  kAck = 0x80,
  kNak = 0x81,
  kIdentifyResponse = 0x82,
  kDeviceHeartbeat = 0x83,
  kStateReport = 0x84,
  // device -> host events; each carries an event_index so losses show
  kFaultRaised = 0xA0,
  kResistanceDetected = 0xA1,
  kSegmentCompleted = 0xA2,
  kHoldReached = 0xA3,
  kCommandRejected = 0xA4,
  kPositionSet = 0xA5,
};

constexpr bool is_device_to_host(uint8_t type) { return (type & 0x80u) != 0; }
constexpr bool is_realtime_command(uint8_t type) { return type >= 0x10u && type <= 0x1Fu; }
// Stop commands: they never start a job or release the motors. estop and
// hold only take motion away; discomfort reverses it (a back-off of up to
// 5 deg) and then holds. The device acts on these even when they arrive
// out of order (a frame before them was lost), because waiting one
// retransmission to stop is the wrong trade; acted on again in order they
// change nothing more (a second discomfort finds the back-off under way or
// done; PROTOCOL.md §5.4).
constexpr bool is_stop_command(uint8_t type) {
  return type == static_cast<uint8_t>(MessageType::kEstop) ||
         type == static_cast<uint8_t>(MessageType::kHold) ||
         type == static_cast<uint8_t>(MessageType::kDiscomfort);
}

// ---------------------------------------------------------------------------
// Enumerations carried in fields (one byte each).

enum class Controller : uint8_t {
  kPaper = 0,  // the paper's fuzzy PD, kept for side-by-side comparison
  kRehap = 1,  // this project's controller
};

enum class NakReason : uint8_t {
  kBadFrame = 1,    // a frame failed length, sync or CRC
  kOutOfOrder = 2,  // a good frame whose seq was ahead: one was lost
};

// Why the device refused a well-framed, in-sequence command. The device
// acked the frame (it arrived); this says it will not act on it.
enum class RejectReason : uint8_t {
  kUnknownType = 1,        // type byte not a host -> device message
  kMalformed = 2,          // wrong length or an illegal field value
  kWrongState = 3,         // not allowed in the current device state
  kOutOfLimits = 4,        // angle or speed outside the envelope or config
  kQueueFull = 5,          // no credits left
  kConfigCrcMismatch = 6,  // configure's crc wrong, or unlock names another config
  kFaultMismatch = 7,      // clear_fault names a fault that is not the latched one
  kOutOfRange = 8,         // a number the device cannot honour (report rate, patient)
  kPositionUnknown = 9,    // unlock refused: the joint angles are not known (set_position)
};

template <> constexpr bool wire_enum_valid(Controller v) { return static_cast<uint8_t>(v) <= 1u; }
template <> constexpr bool wire_enum_valid(NakReason v) {
  return static_cast<uint8_t>(v) >= 1u && static_cast<uint8_t>(v) <= 2u;
}
template <> constexpr bool wire_enum_valid(RejectReason v) {
  return static_cast<uint8_t>(v) >= 1u && static_cast<uint8_t>(v) <= 9u;
}
template <> constexpr bool wire_enum_valid(DeviceState v) { return static_cast<uint8_t>(v) <= 5u; }

// Segment id 0 means "no segment"; hosts number segments from 1.
constexpr uint32_t kNoSegment = 0;
constexpr size_t kFirmwareVersionBytes = 32;

// Messages without fields. A macro rather than a template so each still
// reads as its own named struct in the lists below.
#define REHAP_EMPTY_MESSAGE(Name, type, name)                     \
  struct Name {                                                   \
    static constexpr MessageType kType = type;                    \
    static constexpr const char* kName = name;                    \
    template <class S, class V> static constexpr void fields(S&, V&) {} \
  }
// ---------------------------------------------------------------------------
// Host -> device

// Opens (or re-opens) a session. With a new session_nonce it is accepted
// whatever its seq: the device then expects seq + 1 (PROTOCOL.md §5.2). The
// same nonce again (a retransmission, a stale copy) is answered again but
// never rewinds the sequence. Answered by IdentifyResponse, which echoes the
// nonce. The host picks the nonce at random per session.
struct IdentifyRequest {
  static constexpr MessageType kType = MessageType::kIdentifyRequest;
  static constexpr const char* kName = "identify_request";
  uint32_t session_nonce = 0;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("session_nonce", s.session_nonce);
  }
};

// Sent by the host whenever it has sent nothing for kHeartbeatPeriodMs; the
// device holds, then faults, when the host falls silent.
struct HostHeartbeat {
  static constexpr MessageType kType = MessageType::kHostHeartbeat;
  static constexpr const char* kName = "host_heartbeat";
  uint32_t host_time_ms = 0;  // the host's clock, for traces only
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("host_time_ms", s.host_time_ms);
  }
};

struct SetReportRate {
  static constexpr MessageType kType = MessageType::kSetReportRate;
  static constexpr const char* kName = "set_report_rate";
  uint16_t report_rate_hz = 0;  // 0 stops state reports; heartbeats go on
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("report_rate_hz", s.report_rate_hz);
  }
};

struct LinkLimits {
  float min_deg = 0.0f;
  float max_deg = 0.0f;
  float max_speed_deg_s = 0.0f;
};

// The patient's limits and the controller to use. config_crc is the CRC-32
// of every payload byte before it (type byte included); the device refuses a
// configure whose crc is wrong and echoes the active one in every report.
// Use seal_configure() to fill it in.
struct Configure {
  static constexpr MessageType kType = MessageType::kConfigure;
  static constexpr const char* kName = "configure";
  LinkLimits femur;
  LinkLimits tibia;
  Controller controller = Controller::kRehap;
  float patient_height_m = 0.0f;
  float patient_weight_kg = 0.0f;
  float resistance_sensitivity = 0.0f;  // dimensionless, 0 = off .. 1 = most sensitive
  uint32_t config_crc = 0;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("femur_min_deg", s.femur.min_deg);
    v("femur_max_deg", s.femur.max_deg);
    v("femur_max_speed_deg_s", s.femur.max_speed_deg_s);
    v("tibia_min_deg", s.tibia.min_deg);
    v("tibia_max_deg", s.tibia.max_deg);
    v("tibia_max_speed_deg_s", s.tibia.max_speed_deg_s);
    v("controller", s.controller);
    v("patient_height_m", s.patient_height_m);
    v("patient_weight_kg", s.patient_weight_kg);
    v("resistance_sensitivity", s.resistance_sensitivity);
    v("config_crc", s.config_crc);
  }
};

// One motion segment: both links move from start to end angle along the
// eq. 3 trajectory in exactly duration_ms. Start angles let the device
// check continuity with the segment before it.
struct QueueSegment {
  static constexpr MessageType kType = MessageType::kQueueSegment;
  static constexpr const char* kName = "queue_segment";
  uint32_t segment_id = 0;
  uint32_t duration_ms = 0;
  float femur_start_deg = 0.0f;
  float femur_end_deg = 0.0f;
  float tibia_start_deg = 0.0f;
  float tibia_end_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("segment_id", s.segment_id);
    v("duration_ms", s.duration_ms);
    v("femur_start_deg", s.femur_start_deg);
    v("femur_end_deg", s.femur_end_deg);
    v("tibia_start_deg", s.tibia_start_deg);
    v("tibia_end_deg", s.tibia_end_deg);
  }
};

// Realtime commands without fields.
REHAP_EMPTY_MESSAGE(Estop, MessageType::kEstop, "estop");     // motors off now, FAULT
REHAP_EMPTY_MESSAGE(Hold, MessageType::kHold, "hold");        // decelerate and hold, HELD
REHAP_EMPTY_MESSAGE(Resume, MessageType::kResume, "resume");  // HELD -> RUNNING
REHAP_EMPTY_MESSAGE(Cancel, MessageType::kCancel, "cancel");  // drop the queue, stop, IDLE
// The patient's "stop, it hurts": during a job the device backs the leg off
// (up to 5 deg along the path) and then holds, as for felt resistance.
REHAP_EMPTY_MESSAGE(Discomfort, MessageType::kDiscomfort, "discomfort");

// Clears the latched fault, but only the one the host has seen: a fault
// raised after the host looked stays latched.
struct ClearFault {
  static constexpr MessageType kType = MessageType::kClearFault;
  static constexpr const char* kName = "clear_fault";
  uint16_t fault_code = 0;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("fault_code", s.fault_code);
  }
};

// LOCKED -> IDLE, only if config_crc names the active configuration, so
// the host can only release motion under the limits it believes are set.
struct Unlock {
  static constexpr MessageType kType = MessageType::kUnlock;
  static constexpr const char* kName = "unlock";
  uint32_t config_crc = 0;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("config_crc", s.config_crc);
  }
};

// Re-references the joint angles: the therapist has confirmed the leg's
// pose, and these are the angles the links are at now. Only in LOCKED; the
// one way to make a lost position valid again (FAULTS.md, "Position").
// Answered by the position_set event.
struct SetPosition {
  static constexpr MessageType kType = MessageType::kSetPosition;
  static constexpr const char* kName = "set_position";
  float femur_deg = 0.0f;
  float tibia_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("femur_deg", s.femur_deg);
    v("tibia_deg", s.tibia_deg);
  }
};

// ---------------------------------------------------------------------------
// Device -> host. The frame's seq byte is always the device's next expected
// host seq, so every device frame also acknowledges.

// A good frame arrived in order, or a duplicate of one already delivered.
REHAP_EMPTY_MESSAGE(Ack, MessageType::kAck, "ack");

struct Nak {
  static constexpr MessageType kType = MessageType::kNak;
  static constexpr const char* kName = "nak";
  NakReason reason = NakReason::kBadFrame;
  template <class S, class V> static constexpr void fields(S& s, V& v) { v("reason", s.reason); }
};

struct IdentifyResponse {
  static constexpr MessageType kType = MessageType::kIdentifyResponse;
  static constexpr const char* kName = "identify_response";
  uint32_t protocol_hash = 0;  // protocol_hash(): the host refuses to talk on mismatch
  uint32_t boot_id = 0;        // random per boot, from the port: a new one = device reset
  uint8_t queue_capacity = 0;  // segment slots in the motion queue
  uint8_t max_frame_bytes = 0;
  uint8_t window_frames = 0;
  char firmware_version[kFirmwareVersionBytes] = {};
  uint32_t session_nonce = 0;  // the identify_request's, echoed
  uint8_t position_valid = 0;  // 1: joint angles known; 0: unlock refused until set_position
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("protocol_hash", s.protocol_hash);
    v("boot_id", s.boot_id);
    v("queue_capacity", s.queue_capacity);
    v("max_frame_bytes", s.max_frame_bytes);
    v("window_frames", s.window_frames);
    v("firmware_version", s.firmware_version);
    v("session_nonce", s.session_nonce);
    v("position_valid", s.position_valid);
  }
};

// Sent every kHeartbeatPeriodMs whatever else flows, so the host sees the
// device alive (and a reboot, by boot_id) even with reports off.
struct DeviceHeartbeat {
  static constexpr MessageType kType = MessageType::kDeviceHeartbeat;
  static constexpr const char* kName = "device_heartbeat";
  uint32_t device_time_us = 0;
  uint32_t boot_id = 0;
  DeviceState state = DeviceState::kBoot;
  uint8_t position_valid = 0;  // as in identify_response
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("device_time_us", s.device_time_us);
    v("boot_id", s.boot_id);
    v("state", s.state);
    v("position_valid", s.position_valid);
  }
};

struct LinkReport {
  float reference_deg = 0.0f;   // trajectory reference at device_time_us
  float position_deg = 0.0f;    // measured
  float velocity_deg_s = 0.0f;  // measured
  float output_duty = 0.0f;     // motor command, -1..1
};

// Sticky counters: they only ever count up (wrapping at 2^32), so a host
// that missed reports still learns exactly what happened in between.
struct StickyCounters {
  uint32_t frames_accepted = 0;    // host frames delivered in order
  uint32_t bad_frames = 0;         // length, sync or CRC errors
  uint32_t naks_sent = 0;
  uint32_t overruns = 0;           // task deadlines missed
  uint32_t tx_dropped = 0;         // device frames the link refused
  uint32_t faults_raised = 0;
  uint32_t events_emitted = 0;     // = event_index of the latest event
  uint32_t commands_rejected = 0;
  uint32_t last_completed_segment_id = 0;
};

struct StateReport {
  static constexpr MessageType kType = MessageType::kStateReport;
  static constexpr const char* kName = "state_report";
  uint32_t device_time_us = 0;  // wraps after ~71.6 min; unwrap on the host
  DeviceState state = DeviceState::kBoot;
  uint8_t queue_credits = 0;    // free segment slots
  uint16_t fault_code = 0;      // latched fault (core/safety's codes), 0 = none
  uint32_t config_crc = 0;      // active configuration, 0 = none yet
  uint32_t segment_id = 0;      // executing segment, kNoSegment when none
  uint32_t segment_elapsed_ms = 0;
  LinkReport femur;
  LinkReport tibia;
  StickyCounters counters;
  uint8_t position_valid = 0;   // as in identify_response
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    v("device_time_us", s.device_time_us);
    v("state", s.state);
    v("queue_credits", s.queue_credits);
    v("fault_code", s.fault_code);
    v("config_crc", s.config_crc);
    v("segment_id", s.segment_id);
    v("segment_elapsed_ms", s.segment_elapsed_ms);
    v("femur_reference_deg", s.femur.reference_deg);
    v("femur_position_deg", s.femur.position_deg);
    v("femur_velocity_deg_s", s.femur.velocity_deg_s);
    v("femur_output_duty", s.femur.output_duty);
    v("tibia_reference_deg", s.tibia.reference_deg);
    v("tibia_position_deg", s.tibia.position_deg);
    v("tibia_velocity_deg_s", s.tibia.velocity_deg_s);
    v("tibia_output_duty", s.tibia.output_duty);
    v("frames_accepted", s.counters.frames_accepted);
    v("bad_frames", s.counters.bad_frames);
    v("naks_sent", s.counters.naks_sent);
    v("overruns", s.counters.overruns);
    v("tx_dropped", s.counters.tx_dropped);
    v("faults_raised", s.counters.faults_raised);
    v("events_emitted", s.counters.events_emitted);
    v("commands_rejected", s.counters.commands_rejected);
    v("last_completed_segment_id", s.counters.last_completed_segment_id);
    v("position_valid", s.position_valid);
  }
};

// Events. event_index counts every event the device has emitted since boot
// (1 for the first), so a gap tells the host it lost one; the report's
// counters and fault_code tell it what state the lost one left behind.
#define REHAP_EVENT_HEADER(S, V)              \
  V("event_index", S.event_index);            \
  V("device_time_us", S.device_time_us)

struct FaultRaised {
  static constexpr MessageType kType = MessageType::kFaultRaised;
  static constexpr const char* kName = "fault_raised";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  uint16_t fault_code = 0;
  float femur_deg = 0.0f;
  float tibia_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("fault_code", s.fault_code);
    v("femur_deg", s.femur_deg);
    v("tibia_deg", s.tibia_deg);
  }
};

constexpr uint8_t kFemurMask = 0x01;
constexpr uint8_t kTibiaMask = 0x02;

struct ResistanceDetected {
  static constexpr MessageType kType = MessageType::kResistanceDetected;
  static constexpr const char* kName = "resistance_detected";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  uint8_t link_mask = 0;  // kFemurMask | kTibiaMask: which links felt it
  float femur_deg = 0.0f;
  float tibia_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("link_mask", s.link_mask);
    v("femur_deg", s.femur_deg);
    v("tibia_deg", s.tibia_deg);
  }
};

struct SegmentCompleted {
  static constexpr MessageType kType = MessageType::kSegmentCompleted;
  static constexpr const char* kName = "segment_completed";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  uint32_t segment_id = 0;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("segment_id", s.segment_id);
  }
};

struct HoldReached {
  static constexpr MessageType kType = MessageType::kHoldReached;
  static constexpr const char* kName = "hold_reached";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  float femur_deg = 0.0f;
  float tibia_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("femur_deg", s.femur_deg);
    v("tibia_deg", s.tibia_deg);
  }
};

struct CommandRejected {
  static constexpr MessageType kType = MessageType::kCommandRejected;
  static constexpr const char* kName = "command_rejected";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  uint8_t rejected_type = 0;  // the command's type byte, as received
  RejectReason reason = RejectReason::kMalformed;
  uint32_t detail = 0;        // segment_id for queue_segment, else 0
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("rejected_type", s.rejected_type);
    v("reason", s.reason);
    v("detail", s.detail);
  }
};

// A set_position took effect: the angles before (as the device believed
// them) and after. position_valid is 1 from here on.
struct PositionSet {
  static constexpr MessageType kType = MessageType::kPositionSet;
  static constexpr const char* kName = "position_set";
  uint32_t event_index = 0;
  uint32_t device_time_us = 0;
  float femur_deg = 0.0f;
  float tibia_deg = 0.0f;
  float femur_was_deg = 0.0f;
  float tibia_was_deg = 0.0f;
  template <class S, class V> static constexpr void fields(S& s, V& v) {
    REHAP_EVENT_HEADER(s, v);
    v("femur_deg", s.femur_deg);
    v("tibia_deg", s.tibia_deg);
    v("femur_was_deg", s.femur_was_deg);
    v("tibia_was_deg", s.tibia_was_deg);
  }
};

#undef REHAP_EVENT_HEADER
#undef REHAP_EMPTY_MESSAGE

// ---------------------------------------------------------------------------
// The list of all messages, in type-id order. The protocol hash, dispatch()
// and the tests iterate it; a message missing here does not exist.
template <class... M>
struct MessageList {};
using AllMessages =
    MessageList<IdentifyRequest, HostHeartbeat, SetReportRate, Configure, QueueSegment, Estop, Hold,
                Resume, Cancel, ClearFault, Discomfort, Unlock, SetPosition, Ack, Nak,
                IdentifyResponse, DeviceHeartbeat, StateReport, FaultRaised, ResistanceDetected,
                SegmentCompleted, HoldReached, CommandRejected, PositionSet>;
constexpr size_t kMessageCount = 24;

// The host -> device subset: what a device should accept as a command.
using HostToDeviceMessages =
    MessageList<IdentifyRequest, HostHeartbeat, SetReportRate, Configure, QueueSegment, Estop, Hold,
                Resume, Cancel, ClearFault, Discomfort, Unlock, SetPosition>;

// Calls f(static_cast<M*>(nullptr)) for every message type M, in order.
template <class F, class... M>
constexpr void for_each_message(F&& f, MessageList<M...>) {
  (f(static_cast<M*>(nullptr)), ...);
}
template <class F>
constexpr void for_each_message(F&& f) {
  for_each_message(f, AllMessages{});
}

}  // namespace rehap::protocol
