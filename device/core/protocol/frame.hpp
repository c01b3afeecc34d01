// Framing: how one message travels as bytes (device/PROTOCOL.md §2).
//
//   <len:u8> <seq:u8> <payload: len-5 bytes> <crc16:u16 LE> <sync:0x7E>
//
// `len` counts the whole frame, header and trailer included, so it is 5..120.
// The CRC covers len, seq and payload. The sync byte ends every frame and
// may also appear on its own between frames (a sender puts one in front of
// its first frame and after any pause, so the receiver is in step); it may
// also occur inside a payload, which is why the decoder trusts `len`, not
// the sync byte, to find the end of a frame.
//
// FrameDecoder takes bytes one at a time (the device's receive path hands it
// whatever ByteLink::read returned) and yields whole frames whose length,
// sync byte and CRC are right. Resynchronisation is Klipper's rule: when a
// candidate frame fails (bad length, missing sync byte or bad CRC), drop its
// length byte and every byte up to and including the next 0x7E, scanning
// the bytes already buffered first, then read a length byte again. So every
// position that follows a sync byte is tried as a frame start, and a good
// frame sent after a sync byte is found whatever garbage or truncated frame
// came before it. The Python codec implements the same rule, so both
// decoders agree byte for byte on the shared vectors.
#pragma once

#include <cstddef>
#include <cstdint>

namespace rehap::protocol {

constexpr uint8_t kSync = 0x7E;
constexpr size_t kFrameHeaderBytes = 2;   // len, seq
constexpr size_t kFrameTrailerBytes = 3;  // crc16 (LE), sync
constexpr size_t kFrameOverheadBytes = kFrameHeaderBytes + kFrameTrailerBytes;
constexpr size_t kMinFrameBytes = kFrameOverheadBytes;
// 120 leaves room to grow past the 94-byte state report frame, keeps the
// decoder's buffer small, and stays below 0x7E so a stray sync byte can
// never be mistaken for a length.
constexpr size_t kMaxFrameBytes = 120;
constexpr size_t kMaxPayloadBytes = kMaxFrameBytes - kFrameOverheadBytes;  // 115
static_assert(kMaxFrameBytes < kSync, "a sync byte must never be a valid length");

// Writes one frame into `out`. Returns its length, or 0 if the payload is
// longer than kMaxPayloadBytes or `capacity` is too small (nothing useful is
// written then). `payload` may be null when `payload_length` is 0.
size_t encode_frame(uint8_t seq, const uint8_t* payload, size_t payload_length, uint8_t* out,
                    size_t capacity);

// A frame as the decoder hands it out. `payload` points into the decoder's
// buffer and stays valid only until the next call to FrameDecoder::push().
struct FrameView {
  uint8_t seq;
  const uint8_t* payload;
  size_t payload_length;
};

// Why a run of bytes was not a frame. Counted separately because they point
// at different faults: kBadLength/kMissingSync at lost or inserted bytes,
// kBadCrc at flipped bits.
enum class FrameError : uint8_t {
  kNone = 0,
  kBadLength = 1,    // length byte outside 5..120 (and not a sync byte)
  kMissingSync = 2,  // the byte at position len-1 was not 0x7E
  kBadCrc = 3,       // sync where expected, CRC wrong
  kTruncated = 4,    // the line fell silent inside a frame (expire())
};

struct FrameDecoderCounters {
  uint32_t frames = 0;            // good frames handed out
  uint32_t bad_length = 0;
  uint32_t missing_sync = 0;
  uint32_t bad_crc = 0;
  uint32_t truncated = 0;         // partial frames dropped after silence
  uint32_t filler_bytes = 0;      // sync bytes where a length byte was due
  uint32_t discarded_bytes = 0;   // bytes of rejected candidates and garbage
  uint32_t errors() const { return bad_length + missing_sync + bad_crc + truncated; }
};

class FrameDecoder {
 public:
  enum class Result : uint8_t {
    kNeedMore = 0,  // nothing (more) complete yet
    kFrame = 1,     // frame() holds a good frame
    kError = 2,     // a candidate frame was rejected; error() says why
  };

  // Feeds one byte and returns the first result it completes. One byte can
  // complete several (a rescan after an error may find whole frames in the
  // bytes already buffered), so drain with poll():
  //
  //   for (auto r = decoder.push(byte); r != Result::kNeedMore; r = decoder.poll()) ...
  Result push(uint8_t byte);
  // The next result from bytes already pushed.
  Result poll();

  // Valid after a kFrame result, until the next push() or poll().
  FrameView frame() const;
  // Valid after a kError result.
  FrameError error() const { return last_error_; }

  // Forgets any buffered bytes; expects a length byte next, as at boot.
  void reset();

  // The line has been silent for a while (the caller's timeout): a
  // partial frame still buffered will never complete — a corrupted length
  // byte would otherwise make the decoder wait for up to 120 bytes of the
  // sender's next frames. Drops it (kError, kTruncated; its bytes count as
  // discarded) and expects a length byte next. kNeedMore if nothing was
  // buffered.
  Result expire();

  const FrameDecoderCounters& counters() const { return counters_; }
  // Bytes pushed but not yet accounted for. Every byte pushed ends up in
  // exactly one of: a good frame, filler_bytes, discarded_bytes, buffered().
  size_t buffered() const { return filled_ - pending_pop_; }

 private:
  void pop(size_t count);
  Result fail(FrameError error);

  uint8_t buffer_[kMaxFrameBytes] = {};
  size_t filled_ = 0;
  size_t pending_pop_ = 0;  // the frame handed out last, dropped at the next call
  bool hunting_ = false;    // dropping bytes until a sync byte
  FrameError last_error_ = FrameError::kNone;
  FrameDecoderCounters counters_;
};

}  // namespace rehap::protocol
