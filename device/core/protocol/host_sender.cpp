#include "protocol/host_sender.hpp"

namespace rehap::protocol {

namespace {
uint32_t clamp_rto(uint32_t ms) {
  if (ms < kRetransmitMinMs) return kRetransmitMinMs;
  if (ms > kRetransmitMaxMs) return kRetransmitMaxMs;
  return ms;
}
}  // namespace

void HostSender::restart(uint8_t first_seq, uint32_t now_ms) {
  first_ = 0;
  count_ = 0;
  base_seq_ = first_seq;
  opening_ = true;
  timer_start_ms_ = now_ms;
  rto_ms_ = base_rto_ms_;
}

bool HostSender::send(const uint8_t* payload, size_t length, uint32_t now_ms, FrameSink& out) {
  if (window_full()) return false;
  Slot& s = slot(count_);
  const size_t n = encode_frame(next_seq(), payload, length, s.frame, sizeof s.frame);
  if (n == 0) return false;
  s.length = static_cast<uint8_t>(n);
  s.resent = false;
  s.sent_at_ms = now_ms;
  if (count_ == 0) timer_start_ms_ = now_ms;
  ++count_;
  ++counters_.frames_sent;
  out.write_frame(s.frame, s.length);
  return true;
}

void HostSender::on_device_frame(uint8_t device_seq, uint8_t payload_type, uint32_t now_ms,
                                 FrameSink& out) {
  if (opening_) {
    // Only the answer to our identify proves the device counts in our
    // numbering; an Ack now may belong to the previous session.
    if (payload_type != static_cast<uint8_t>(MessageType::kIdentifyResponse) || count_ != 1 ||
        device_seq != static_cast<uint8_t>(base_seq_ + 1u)) {
      return;
    }
    opening_ = false;
  }
  const bool is_nak = payload_type == static_cast<uint8_t>(MessageType::kNak);
  const uint8_t acked = static_cast<uint8_t>(device_seq - base_seq_);
  if (acked >= 1 && acked <= count_) {
    // The newest acked frame gives the RTT sample, if it was sent once.
    const Slot& newest = slot(acked - 1u);
    if (!newest.resent) sample_rtt(now_ms - newest.sent_at_ms);
    first_ = (first_ + acked) % kWindowFrames;
    count_ -= acked;
    base_seq_ = device_seq;
    counters_.frames_acked += acked;
    rto_ms_ = base_rto_ms_;  // progress: undo the backoff
    timer_start_ms_ = now_ms;
  }
  if (is_nak && device_seq == base_seq_ && count_ > 0) {
    ++counters_.naks;
    resend_all(now_ms, out);
  }
}

void HostSender::poll(uint32_t now_ms, FrameSink& out) {
  if (count_ == 0 || now_ms - timer_start_ms_ < rto_ms_) return;
  ++counters_.timeouts;
  rto_ms_ = rto_ms_ >= kRetransmitMaxMs / 2 ? kRetransmitMaxMs : rto_ms_ * 2;
  resend_all(now_ms, out);
}

void HostSender::resend_all(uint32_t now_ms, FrameSink& out) {
  timer_start_ms_ = now_ms;
  for (size_t i = 0; i < count_; ++i) {
    Slot& s = slot(i);
    s.resent = true;
    ++counters_.retransmissions;
    out.write_frame(s.frame, s.length);
  }
}

void HostSender::sample_rtt(uint32_t rtt_ms) {
  const uint32_t rtt_us = rtt_ms * 1000u;
  if (!have_rtt_) {
    srtt_us_ = rtt_us;
    rttvar_us_ = rtt_us / 2;
    have_rtt_ = true;
  } else {
    const uint32_t err = rtt_us > srtt_us_ ? rtt_us - srtt_us_ : srtt_us_ - rtt_us;
    rttvar_us_ = rttvar_us_ - rttvar_us_ / 4 + err / 4;  // beta = 1/4
    srtt_us_ = srtt_us_ - srtt_us_ / 8 + rtt_us / 8;     // alpha = 1/8
  }
  base_rto_ms_ = clamp_rto((srtt_us_ + 4u * rttvar_us_ + 999u) / 1000u);
}

}  // namespace rehap::protocol
