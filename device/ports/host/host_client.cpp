// A minimal host for the in-memory link; see host_client.hpp.
#include "host_client.hpp"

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
      take(f.payload, f.payload_length);
    }
  }
}

}  // namespace rehap::host
