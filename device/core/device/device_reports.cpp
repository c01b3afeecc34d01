// The Device's reports, events and heartbeats (device/PROTOCOL.md §4), and
// the comm task that sends them. Events are queued by whichever task raises
// them and sent here, so the PD task never waits on the link.
#include "device/device.hpp"

namespace rehap::device {

using protocol::MessageType;

void Device::run_comm() {
  // Commands, events and reports see the angles of a sample taken now,
  // whatever the error task's period (two integer reads).
  latch_counts();
  update_angles();
  link_.poll(*this);
  const uint32_t now = clock_.now_us();
  link_.expire_partial_frame(now);
  // Only host -> device frames delivered in order or as duplicates prove the
  // host alive: not our own frames echoed back, not frames we dropped.
  const uint32_t valid = link_.receiver_counters().host_frames;
  if (valid != last_valid_frames_) {
    last_valid_frames_ = valid;
    supervisor_.host_contact(now);
  }
  flush_events();
  if (report_period_us_ != 0 && now - last_report_us_ >= report_period_us_) {
    last_report_us_ = now;
    send_report();
  }
  if (now - last_heartbeat_us_ >= protocol::kHeartbeatPeriodMs * 1000u) {
    last_heartbeat_us_ = now;
    send_heartbeat();
  }
}

void Device::push_event(const PendingEvent& event) {
  PendingEvent e = event;
  e.event_index = ++counters_.events_emitted;
  e.time_us = clock_.now_us();
  if (event_count_ == kEventSlots) {
    // Full (the link is stalled): drop the oldest. The host sees the gap in
    // event_index, and the report's counters and fault code still tell it
    // what state the lost events left behind.
    event_head_ = (event_head_ + 1) % kEventSlots;
    --event_count_;
  }
  events_[(event_head_ + event_count_) % kEventSlots] = e;
  ++event_count_;
}

void Device::emit_fault(const safety::FaultRecord& record) {
  PendingEvent e;
  e.type = MessageType::kFaultRaised;
  e.fault_code = static_cast<uint16_t>(record.code);
  e.femur_deg = measured_deg_[0];
  e.tibia_deg = measured_deg_[1];
  push_event(e);
}

void Device::emit_resistance(uint8_t link_mask) {
  PendingEvent e;
  e.type = MessageType::kResistanceDetected;
  e.link_mask = link_mask;
  e.femur_deg = measured_deg_[0];
  e.tibia_deg = measured_deg_[1];
  push_event(e);
}

void Device::emit_simple(MessageType type, uint32_t segment_id) {
  PendingEvent e;
  e.type = type;
  e.segment_id = segment_id;
  e.femur_deg = executor_.reference_deg(0);
  e.tibia_deg = executor_.reference_deg(1);
  push_event(e);
}

bool Device::send_event(const PendingEvent& e) {
  switch (e.type) {
    case MessageType::kFaultRaised: {
      protocol::FaultRaised m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.fault_code = e.fault_code;
      m.femur_deg = e.femur_deg;
      m.tibia_deg = e.tibia_deg;
      return link_.send(m);
    }
    case MessageType::kResistanceDetected: {
      protocol::ResistanceDetected m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.link_mask = e.link_mask;
      m.femur_deg = e.femur_deg;
      m.tibia_deg = e.tibia_deg;
      return link_.send(m);
    }
    case MessageType::kSegmentCompleted: {
      protocol::SegmentCompleted m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.segment_id = e.segment_id;
      return link_.send(m);
    }
    case MessageType::kHoldReached: {
      protocol::HoldReached m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.femur_deg = e.femur_deg;
      m.tibia_deg = e.tibia_deg;
      return link_.send(m);
    }
    case MessageType::kCommandRejected: {
      protocol::CommandRejected m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.rejected_type = e.rejected_type;
      m.reason = e.reason;
      m.detail = e.detail;
      return link_.send(m);
    }
    case MessageType::kPositionSet: {
      protocol::PositionSet m;
      m.event_index = e.event_index;
      m.device_time_us = e.time_us;
      m.femur_deg = e.femur_deg;
      m.tibia_deg = e.tibia_deg;
      m.femur_was_deg = e.was_deg[0];
      m.tibia_was_deg = e.was_deg[1];
      return link_.send(m);
    }
    default:
      return true;  // not an event: nothing to send
  }
}

void Device::flush_events() {
  while (event_count_ > 0) {
    // A frame the link refused is counted in tx_dropped and not retried:
    // device -> host messages are never resent (the counters cover them).
    send_event(events_[event_head_]);
    event_head_ = (event_head_ + 1) % kEventSlots;
    --event_count_;
  }
}

void Device::send_report() {
  protocol::StateReport r;
  r.device_time_us = clock_.now_us();
  r.state = machine_.state();
  r.queue_credits = static_cast<uint8_t>(queue_.credits());
  r.fault_code = static_cast<uint16_t>(supervisor_.fault().code);
  r.config_crc = config_crc();
  r.segment_id = executor_.segment_id();
  r.segment_elapsed_ms = executor_.segment_elapsed_ms();
  protocol::LinkReport* links[hal::kLinkCount] = {&r.femur, &r.tibia};
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    links[i]->reference_deg = executor_.reference_deg(i);
    links[i]->position_deg = measured_deg_[i];
    links[i]->velocity_deg_s = velocity_deg_s_[i];
    links[i]->output_duty = duty_[i];
  }
  counters_.overruns = tasks_.total_misses();
  r.counters = counters_;
  link_.fill_counters(r.counters);
  r.position_valid = supervisor_.position_valid() ? 1u : 0u;
  link_.send(r);
}

void Device::send_heartbeat() {
  protocol::DeviceHeartbeat h;
  h.device_time_us = clock_.now_us();
  h.boot_id = boot_id_;
  h.state = machine_.state();
  h.position_valid = supervisor_.position_valid() ? 1u : 0u;
  link_.send(h);
}

}  // namespace rehap::device
