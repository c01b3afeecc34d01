#include "protocol/device_link.hpp"

namespace rehap::protocol {

size_t DeviceLink::poll(CommandSink& sink, size_t max_bytes) {
  size_t delivered = 0;
  received_ = false;
  uint8_t chunk[32];
  while (max_bytes > 0) {
    const size_t want = max_bytes < sizeof chunk ? max_bytes : sizeof chunk;
    const size_t got = link_.read(chunk, want);
    if (got == 0) break;
    received_ = true;
    max_bytes -= got;
    for (size_t i = 0; i < got; ++i) {
      for (FrameDecoder::Result result = decoder_.push(chunk[i]); result != FrameDecoder::Result::kNeedMore;
           result = decoder_.poll()) {
        if (result == FrameDecoder::Result::kError) {
          reply(receiver_.on_bad_frame());
          continue;
        }
        const FrameView frame = decoder_.frame();
        const ReceiveDecision decision = receiver_.on_frame(frame);
        // Ack before acting: the host's timer should not wait on our work.
        reply(decision);
        // Early (not in order): a stop to act on now, or this session's
        // identify_request resent, to be answered again and nothing more.
        if (decision.verdict == Verdict::kDeliver || decision.act_on_stop ||
            decision.repeat_identify) {
          sink.on_command(frame.payload, frame.payload_length, decision.verdict != Verdict::kDeliver);
          ++delivered;
        }
      }
    }
    if (got < want) break;
  }
  return delivered;
}

void DeviceLink::expire_partial_frame(uint32_t now_us) {
  if (received_) {
    last_byte_us_ = now_us;
    return;
  }
  if (now_us - last_byte_us_ < kFrameSilenceUs) return;
  if (decoder_.expire() == FrameDecoder::Result::kError) reply(receiver_.on_bad_frame());
}

void DeviceLink::reply(const ReceiveDecision& decision) {
  if (decision.reply == Reply::kAck) {
    send(Ack{});
  } else if (decision.reply == Reply::kNak) {
    Nak nak;
    nak.reason = decision.nak_reason;
    send(nak);
  }
}

bool DeviceLink::write_frame(const uint8_t* frame, size_t length) {
  if (length == 0 || link_.write(frame, length) != length) {
    ++tx_dropped_;
    return false;
  }
  return true;
}

void DeviceLink::fill_counters(StickyCounters& counters) const {
  counters.frames_accepted = receiver_.counters().frames_accepted;
  counters.bad_frames = receiver_.counters().bad_frames;
  counters.naks_sent = receiver_.counters().naks_sent;
  counters.tx_dropped = tx_dropped_;
}

}  // namespace rehap::protocol
