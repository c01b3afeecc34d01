// A minimal host for the in-memory link; see host_client.hpp.
#include "host_client.hpp"

#include <type_traits>

namespace rehap::host {


void HostClient::poll() {
  uint8_t buffer[256];
  for (;;) {
    const size_t n = link_.read(buffer, sizeof buffer);
    if (n == 0) break;
    for (size_t i = 0; i < n; ++i) {
      const protocol::FrameDecoder::Result r = decoder_.push(buffer[i]);
      if (r == protocol::FrameDecoder::Result::kError) {
        ++bad_frames;
        continue;
      }
      if (r != protocol::FrameDecoder::Result::kFrame) continue;
      const protocol::FrameView f = decoder_.frame();
      protocol::dispatch(f.payload, f.payload_length, [&](const auto& m) {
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
    }
  }
}

}  // namespace rehap::host
