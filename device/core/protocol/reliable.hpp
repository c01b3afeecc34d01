// The device's half of the reliable host -> device channel (device/PROTOCOL.md
// §5). The host numbers its frames with an 8-bit seq; the device delivers
// them strictly in order, once each, and answers so the host knows what to
// resend:
//
//   seq == expected          deliver, expected += 1, Ack
//   seq behind expected      duplicate (our Ack was lost): drop, Ack again
//   seq ahead of expected    a frame was lost: drop, Nak(out_of_order)
//   frame failed CRC etc.    Nak(bad_frame)
//   identify_request, new session_nonce
//                            deliver whatever its seq; expected = seq + 1
//   identify_request, the session's nonce again
//                            no rewind: the seq rules above; a duplicate is
//                            also answered again (repeat_identify)
//
// "Behind" and "ahead" split the 256 seq values in half around `expected`;
// with at most kWindowFrames (8) frames in flight that is never ambiguous.
// Naks are sent once per gap: after one Nak, further bad or out-of-order
// frames are dropped silently until the expected frame is delivered, so a
// burst of frames behind one lost frame costs one retransmission, not eight.
// The host's retransmission timer covers a lost Nak.
//
// Out-of-order stop commands (estop, hold, discomfort) are also handed to
// the device to act on at once (act_on_stop); see is_stop_command() in
// message_types.hpp and PROTOCOL.md §5.4.
//
// The receiver keeps no clock: host-silence supervision (hold after 300 ms,
// fault after 1 s) belongs to core/safety, which watches host_frames: only
// host -> device types (< 0x80) delivered in order or as duplicates prove
// the host alive; the device's own frames echoed back (tty echo, loopback)
// and frames we dropped as out of order do not.
#pragma once

#include <cstddef>
#include <cstdint>

#include "protocol/frame.hpp"
#include "protocol/messages.hpp"

namespace rehap::protocol {

// Host-side rules, stated here so both ends quote one source.
constexpr size_t kWindowFrames = 8;            // host frames in flight, at most
constexpr uint32_t kRetransmitInitialMs = 100;  // before any RTT sample
constexpr uint32_t kRetransmitMinMs = 25;
constexpr uint32_t kRetransmitMaxMs = 5000;
constexpr uint32_t kHeartbeatPeriodMs = 100;   // both ways
constexpr uint16_t kDefaultReportRateHz = 100;
static_assert(kWindowFrames < 128, "seq halves must stay unambiguous");

enum class Verdict : uint8_t {
  kDeliver = 0,     // process the payload now, in order
  kDuplicate = 1,   // already delivered once; drop
  kOutOfOrder = 2,  // a frame before it was lost; drop (unless act_on_stop)
  kBadFrame = 3,    // the decoder rejected the bytes
};

enum class Reply : uint8_t { kNone = 0, kAck = 1, kNak = 2 };

struct ReceiveDecision {
  Verdict verdict = Verdict::kBadFrame;
  Reply reply = Reply::kNone;
  NakReason nak_reason = NakReason::kBadFrame;  // meaningful when reply == kNak
  bool act_on_stop = false;      // out-of-order stop command: act on it now
  bool session_restart = false;  // identify_request reset the sequence
  bool repeat_identify = false;  // a duplicate identify_request of this session: answer it again
};

struct ReceiverCounters {
  uint32_t valid_frames = 0;     // every frame that passed CRC, in order or not
  uint32_t frames_accepted = 0;  // delivered in order
  uint32_t duplicates = 0;
  uint32_t out_of_order = 0;
  uint32_t bad_frames = 0;
  uint32_t acks_sent = 0;        // decisions with reply kAck
  uint32_t naks_sent = 0;        // decisions with reply kNak
  uint32_t session_restarts = 0;
  uint32_t host_frames = 0;      // host -> device types delivered or duplicate: host contact
};

class ReliableReceiver {
 public:
  // A frame the decoder accepted.
  ReceiveDecision on_frame(const FrameView& frame);
  // The decoder reported an error (FrameDecoder::Result::kError).
  ReceiveDecision on_bad_frame();

  // The seq the device waits for. Every device -> host frame carries it as
  // its seq byte, so every report also acknowledges.
  uint8_t next_expected_seq() const { return expected_; }
  const ReceiverCounters& counters() const { return counters_; }

  // As at boot: expect seq 0, no Nak outstanding, no session, counters kept.
  void reset();

 private:
  ReceiveDecision nak(Verdict verdict, NakReason reason);

  uint8_t expected_ = 0;
  bool nak_outstanding_ = false;
  bool have_session_ = false;
  uint32_t session_nonce_ = 0;
  ReceiverCounters counters_;
};

}  // namespace rehap::protocol
