// One dispatch of the device's messages; see device_inbox.hpp.
#include "device_inbox.hpp"

#include <type_traits>

namespace rehap::host {

uint8_t DeviceInbox::take(const uint8_t* payload, size_t length) {
  protocol::dispatch(payload, length, [&](const auto& m) {
    using M = std::decay_t<decltype(m)>;
    if constexpr (std::is_same_v<M, protocol::Ack>) {
      ++acks;
    } else if constexpr (std::is_same_v<M, protocol::Nak>) {
      ++naks;
    } else if constexpr (std::is_same_v<M, protocol::DeviceHeartbeat>) {
      ++heartbeats;
      last_heartbeat = m;
    } else if constexpr (std::is_same_v<M, protocol::StateReport>) {
      ++reports;
      have_report = true;
      last_report = m;
      if (keep_reports) report_log.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::IdentifyResponse>) {
      have_identify = true;
      identify = m;
      ++identify_responses;
    } else if constexpr (std::is_same_v<M, protocol::FaultRaised>) {
      faults.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::ResistanceDetected>) {
      resistances.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::SegmentCompleted>) {
      completed.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::HoldReached>) {
      holds_reached.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::CommandRejected>) {
      rejected.push_back(m);
    } else if constexpr (std::is_same_v<M, protocol::PositionSet>) {
      positions_set.push_back(m);
    }
  });
  return protocol::payload_type(payload, length);
}

}  // namespace rehap::host
