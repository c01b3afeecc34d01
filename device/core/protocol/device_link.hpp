// The device's end of the serial link, assembled: bytes from hal::ByteLink
// go through the FrameDecoder and the ReliableReceiver; Acks and Naks go
// straight back; commands go to a CommandSink. Outgoing messages are framed
// with the next expected host seq (PROTOCOL.md §5.1).
//
// The comm task calls poll() every run and send() for reports and events.
// Nothing here allocates or blocks; poll() does bounded work per call.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hal/hardware.hpp"
#include "protocol/frame.hpp"
#include "protocol/messages.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {

// Implemented by the device state machine (core/device).
class CommandSink {
 public:
  virtual ~CommandSink() = default;
  // A host -> device payload, not yet decoded (use dispatch()). `early` is
  // false for a frame delivered in order. It is true for a stop command
  // that arrived out of order: act on the stop now, and expect the same
  // command again in order later. It is also true for a duplicate of the
  // session's identify_request (same session_nonce): answer it again, and
  // do nothing else (PROTOCOL.md §5.2). A payload that does not decode should be
  // answered with CommandRejected (kUnknownType / kMalformed) when in order.
  virtual void on_command(const uint8_t* payload, size_t length, bool early) = 0;
};

class DeviceLink {
 public:
  explicit DeviceLink(hal::ByteLink& link) : link_(link) {}

  // Reads at most `max_bytes` from the link and handles every frame in
  // them. Returns the number of payloads passed to the sink.
  size_t poll(CommandSink& sink, size_t max_bytes = 256);

  // After poll(): when no byte has arrived for kFrameSilenceUs, a partial
  // frame left in the decoder is dropped and NAKed (the host resends at
  // once instead of after its retransmission timeout).
  static constexpr uint32_t kFrameSilenceUs = 20000;
  void expire_partial_frame(uint32_t now_us);

  // Frames and writes one device -> host message. False if the link did
  // not take the whole frame (counted in tx_dropped: a partial frame is
  // garbage the host will resync past).
  template <class M>
  bool send(const M& message) {
    static_assert(is_device_to_host(static_cast<uint8_t>(M::kType)), "device sends device -> host messages");
    uint8_t frame[kMaxFrameBytes];
    const size_t length = encode_frame_for(receiver_.next_expected_seq(), message, frame, sizeof frame);
    return write_frame(frame, length);
  }

  uint8_t next_expected_seq() const { return receiver_.next_expected_seq(); }
  const ReceiverCounters& receiver_counters() const { return receiver_.counters(); }
  const FrameDecoderCounters& decoder_counters() const { return decoder_.counters(); }
  uint32_t tx_dropped() const { return tx_dropped_; }

  // Copies the link's share of the sticky counters (frames_accepted,
  // bad_frames, naks_sent, tx_dropped); the rest belong to the device.
  void fill_counters(StickyCounters& counters) const;

 private:
  bool write_frame(const uint8_t* frame, size_t length);
  void reply(const ReceiveDecision& decision);

  hal::ByteLink& link_;
  FrameDecoder decoder_;
  ReliableReceiver receiver_;
  uint32_t tx_dropped_ = 0;
  bool received_ = false;  // the last poll() read at least one byte
  uint32_t last_byte_us_ = 0;
};

}  // namespace rehap::protocol
