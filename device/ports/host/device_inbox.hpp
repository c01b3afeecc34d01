// What a host keeps of the device's messages: counts, the latest report,
// heartbeat and identify, every event in order. One dispatch for the
// in-memory test host (HostClient) and the batch simulator's host.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "protocol/messages.hpp"

namespace rehap::host {

struct DeviceInbox {
  // Files one device -> host payload; returns its message type byte.
  uint8_t take(const uint8_t* payload, size_t length);

  uint32_t acks = 0;
  uint32_t naks = 0;
  uint32_t heartbeats = 0;
  uint32_t reports = 0;
  bool have_report = false;
  protocol::StateReport last_report;
  bool have_identify = false;
  protocol::IdentifyResponse identify;
  uint32_t identify_responses = 0;  // every one, repeats included
  protocol::DeviceHeartbeat last_heartbeat;
  std::vector<protocol::FaultRaised> faults;
  std::vector<protocol::ResistanceDetected> resistances;
  std::vector<protocol::SegmentCompleted> completed;
  std::vector<protocol::HoldReached> holds_reached;
  std::vector<protocol::CommandRejected> rejected;
  std::vector<protocol::PositionSet> positions_set;
  std::vector<protocol::StateReport> report_log;  // only when keep_reports
  bool keep_reports = false;
};

}  // namespace rehap::host
