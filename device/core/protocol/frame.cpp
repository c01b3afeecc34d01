#include "protocol/frame.hpp"

#include <cstring>

#include "protocol/checksum.hpp"

namespace rehap::protocol {

size_t encode_frame(uint8_t seq, const uint8_t* payload, size_t payload_length, uint8_t* out,
                    size_t capacity) {
  if (payload_length > kMaxPayloadBytes) return 0;
  const size_t total = payload_length + kFrameOverheadBytes;
  if (out == nullptr || capacity < total) return 0;
  out[0] = static_cast<uint8_t>(total);
  out[1] = seq;
  if (payload_length > 0) std::memcpy(out + kFrameHeaderBytes, payload, payload_length);
  const size_t crc_at = kFrameHeaderBytes + payload_length;
  const uint16_t crc = crc16_ccitt(out, crc_at);
  out[crc_at] = static_cast<uint8_t>(crc & 0xFFu);
  out[crc_at + 1] = static_cast<uint8_t>(crc >> 8);
  out[crc_at + 2] = kSync;
  return total;
}

FrameDecoder::Result FrameDecoder::push(uint8_t byte) {
  pop(pending_pop_);
  pending_pop_ = 0;
  if (filled_ == sizeof buffer_) {
    // Only reachable if the caller did not drain poll(): start over rather
    // than overrun.
    filled_ = 0;
    hunting_ = true;
  }
  buffer_[filled_++] = byte;
  return poll();
}

FrameDecoder::Result FrameDecoder::poll() {
  pop(pending_pop_);
  pending_pop_ = 0;
  for (;;) {
    if (hunting_) {
      size_t at = 0;
      while (at < filled_ && buffer_[at] != kSync) ++at;
      if (at == filled_) {
        counters_.discarded_bytes += static_cast<uint32_t>(filled_);
        filled_ = 0;
        return Result::kNeedMore;
      }
      counters_.discarded_bytes += static_cast<uint32_t>(at);
      ++counters_.filler_bytes;
      pop(at + 1);
      hunting_ = false;
    }
    if (filled_ == 0) return Result::kNeedMore;
    const uint8_t length = buffer_[0];
    if (length == kSync) {  // filler between frames, not an error
      ++counters_.filler_bytes;
      pop(1);
      continue;
    }
    if (length < kMinFrameBytes || length > kMaxFrameBytes) return fail(FrameError::kBadLength);
    if (filled_ < length) return Result::kNeedMore;
    if (buffer_[length - 1] != kSync) {
      // The length was wrong (bytes lost or inserted): only a sync byte can
      // say where the next frame starts, and it may be in what we hold.
      return fail(FrameError::kMissingSync);
    }
    const size_t crc_at = length - kFrameTrailerBytes;
    const uint16_t wire_crc =
        static_cast<uint16_t>(buffer_[crc_at] | (static_cast<uint16_t>(buffer_[crc_at + 1]) << 8));
    // Even with the sync byte where the length said, a bad CRC may mean a
    // wrong length (a truncated frame followed by filler): rescan rather
    // than trust it.
    if (crc16_ccitt(buffer_, crc_at) != wire_crc) return fail(FrameError::kBadCrc);
    ++counters_.frames;
    pending_pop_ = length;
    return Result::kFrame;
  }
}

FrameDecoder::Result FrameDecoder::fail(FrameError error) {
  switch (error) {
    case FrameError::kBadLength: ++counters_.bad_length; break;
    case FrameError::kMissingSync: ++counters_.missing_sync; break;
    case FrameError::kBadCrc: ++counters_.bad_crc; break;
    case FrameError::kTruncated: ++counters_.truncated; break;
    case FrameError::kNone: break;
  }
  last_error_ = error;
  // buffer_[0] is a length byte, never a sync: the hunt starts after it.
  pop(1);
  ++counters_.discarded_bytes;
  hunting_ = true;
  return Result::kError;
}

void FrameDecoder::pop(size_t count) {
  if (count == 0) return;
  if (count >= filled_) {
    filled_ = 0;
    return;
  }
  std::memmove(buffer_, buffer_ + count, filled_ - count);
  filled_ -= count;
}

FrameView FrameDecoder::frame() const {
  const size_t length = buffer_[0];
  return FrameView{buffer_[1], buffer_ + kFrameHeaderBytes, length - kFrameOverheadBytes};
}

FrameDecoder::Result FrameDecoder::expire() {
  pop(pending_pop_);
  pending_pop_ = 0;
  hunting_ = false;  // silence is a frame boundary: the next byte is a length
  if (filled_ == 0) return Result::kNeedMore;
  counters_.discarded_bytes += static_cast<uint32_t>(filled_);
  ++counters_.truncated;
  filled_ = 0;
  last_error_ = FrameError::kTruncated;
  return Result::kError;
}

void FrameDecoder::reset() {
  filled_ = 0;
  pending_pop_ = 0;
  hunting_ = false;
  last_error_ = FrameError::kNone;
}

}  // namespace rehap::protocol
