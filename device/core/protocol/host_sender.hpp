// The host's half of the reliable channel (device/PROTOCOL.md §5.3), in C++
// for host-side tools, the simulator's tests and the fuzzer. The gateway's
// Python sender follows the same rules; this is their reference.
//
//   - a session starts with identify_request sent alone, at a seq chosen at
//     random per connection; until the identify_response whose frame seq
//     byte is that seq + 1 arrives, nothing else is sent and no other
//     device frame's seq byte is trusted (it may still count in an old
//     session's numbering)
//   - then at most kWindowFrames frames in flight, numbered seq, seq+1, ...
//   - a device frame's seq byte is the device's next expected seq: every
//     in-flight frame before it is acknowledged (cumulative)
//   - retransmission timeout from measured round trips (RFC 6298: srtt +
//     4 * rttvar, sampled only on frames sent once, Karn's rule), clamped
//     to 25 ms .. 5 s, doubled on every expiry; on expiry, or on a Nak
//     naming the oldest unacknowledged frame, resend every frame in flight
//     in order (go-back-N: the device drops everything after a gap)
//
// No heap: the window is a fixed ring of kWindowFrames frames.
#pragma once

#include <cstddef>
#include <cstdint>

#include "protocol/frame.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {

class FrameSink {
 public:
  virtual ~FrameSink() = default;
  virtual void write_frame(const uint8_t* frame, size_t length) = 0;
};

struct HostSenderCounters {
  uint32_t frames_sent = 0;       // first transmissions
  uint32_t retransmissions = 0;   // frames sent again
  uint32_t timeouts = 0;          // RTO expiries
  uint32_t naks = 0;              // Naks that caused a resend
  uint32_t frames_acked = 0;
};

class HostSender {
 public:
  // Starts a session at `first_seq` (pick it at random per connection),
  // forgetting anything in flight. The next send() must be the
  // identify_request; the window stays at one frame until it is answered.
  void restart(uint8_t first_seq, uint32_t now_ms);

  // Frames `payload` as the next seq and sends it. False (nothing sent) if
  // the window is full or the payload is too long.
  bool send(const uint8_t* payload, size_t length, uint32_t now_ms, FrameSink& out);

  // Feed every good device frame here (Acks, Naks, reports, events: all
  // carry the device's next expected seq as their seq byte).
  void on_device_frame(uint8_t device_seq, uint8_t payload_type, uint32_t now_ms, FrameSink& out);

  // True from restart() until the identify_response arrived.
  bool opening() const { return opening_; }

  // Call often (every few ms): resends on timeout.
  void poll(uint32_t now_ms, FrameSink& out);

  size_t in_flight() const { return count_; }
  bool window_full() const { return count_ == (opening_ ? 1u : kWindowFrames); }
  uint8_t next_seq() const { return static_cast<uint8_t>(base_seq_ + count_); }
  uint32_t rto_ms() const { return rto_ms_; }
  const HostSenderCounters& counters() const { return counters_; }

 private:
  struct Slot {
    uint8_t frame[kMaxFrameBytes];
    uint8_t length;
    bool resent;         // Karn: no RTT sample from a resent frame
    uint32_t sent_at_ms;
  };
  Slot& slot(size_t i) { return slots_[(first_ + i) % kWindowFrames]; }
  void resend_all(uint32_t now_ms, FrameSink& out);
  void sample_rtt(uint32_t rtt_ms);

  Slot slots_[kWindowFrames] = {};
  size_t first_ = 0;
  size_t count_ = 0;
  uint8_t base_seq_ = 0;
  bool opening_ = false;
  uint32_t timer_start_ms_ = 0;  // when the oldest in-flight frame was (re)sent
  uint32_t rto_ms_ = kRetransmitInitialMs;
  uint32_t base_rto_ms_ = kRetransmitInitialMs;  // from RTT, before doubling
  // RFC 6298 state in microseconds, so integer arithmetic stays exact enough.
  bool have_rtt_ = false;
  uint32_t srtt_us_ = 0;
  uint32_t rttvar_us_ = 0;
  HostSenderCounters counters_;
};

}  // namespace rehap::protocol
