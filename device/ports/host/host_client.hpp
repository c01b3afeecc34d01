// A minimal host for the in-memory link: frames commands with a running
// seq, decodes everything the device sends and keeps it (DeviceInbox) for
// inspection.
// The end-to-end tests drive a Device through it exactly as the gateway
// does over serial; it does no retransmission (the link is lossless).
#pragma once

#include <cstdint>
#include <vector>

#include "device_inbox.hpp"
#include "hal/hardware.hpp"
#include "protocol/frame.hpp"
#include "protocol/messages.hpp"

namespace rehap::host {

class HostClient : public DeviceInbox {
 public:
  explicit HostClient(hal::ByteLink& link) : link_(link) {}

  // Frames and writes one host -> device message; returns the seq used.
  template <class M>
  uint8_t send(const M& message) {
    uint8_t frame[protocol::kMaxFrameBytes];
    const uint8_t seq = next_seq_++;
    const size_t n = protocol::encode_frame_for(seq, message, frame, sizeof frame);
    link_.write(frame, n);
    return seq;
  }
  // Writes raw bytes (corrupt frames, noise).
  void send_raw(const uint8_t* data, size_t length) { link_.write(data, length); }
  void set_next_seq(uint8_t seq) { next_seq_ = seq; }
  uint8_t next_seq() const { return next_seq_; }

  // Reads and decodes everything the device has sent.
  void poll();

  uint32_t bad_frames = 0;

 private:
  hal::ByteLink& link_;
  protocol::FrameDecoder decoder_;
  uint8_t next_seq_ = 0;
};

}  // namespace rehap::host
