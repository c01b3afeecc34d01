#include "protocol/reliable.hpp"

namespace rehap::protocol {

ReceiveDecision ReliableReceiver::on_frame(const FrameView& frame) {
  ++counters_.valid_frames;
  const uint8_t type = payload_type(frame.payload, frame.payload_length);
  ReceiveDecision decision;

  const bool identify = type == static_cast<uint8_t>(MessageType::kIdentifyRequest);
  const bool host_type = frame.payload_length > 0 && !is_device_to_host(type);
  IdentifyRequest request;
  const bool nonce_ok = identify && decode_payload(frame.payload, frame.payload_length, request);
  const bool repeat = nonce_ok && have_session_ && request.session_nonce == session_nonce_;
  if (nonce_ok && !repeat) {
    // A host that (re)connects cannot know our seq; identify with a new
    // nonce is how it starts a session, so it is taken whatever seq it
    // carries. The same nonce again is this session's identify resent (or
    // a stale copy): it must not rewind, or a replay of frames already
    // delivered would be executed a second time.
    if (frame.seq != expected_) {
      decision.session_restart = true;
      ++counters_.session_restarts;
    }
    expected_ = frame.seq;
    have_session_ = true;
    session_nonce_ = request.session_nonce;
  }

  // Distance ahead of expected, modulo 256: 0 in order, 1..127 ahead
  // (lost frames before it), 128..255 behind (a retransmitted duplicate).
  const uint8_t ahead = static_cast<uint8_t>(frame.seq - expected_);
  if (ahead == 0) {
    expected_ = static_cast<uint8_t>(expected_ + 1u);
    nak_outstanding_ = false;
    ++counters_.frames_accepted;
    ++counters_.acks_sent;
    if (host_type) ++counters_.host_frames;
    decision.verdict = Verdict::kDeliver;
    decision.reply = Reply::kAck;
    return decision;
  }
  if (ahead >= 128u) {
    // Our Ack for it was lost and the host resent it. Acking again (with
    // the current expected seq) tells the host everything up to here
    // arrived; acting on it again would replay a command.
    ++counters_.duplicates;
    ++counters_.acks_sent;
    if (host_type) ++counters_.host_frames;
    decision.verdict = Verdict::kDuplicate;
    decision.reply = Reply::kAck;
    decision.repeat_identify = repeat;
    return decision;
  }
  ++counters_.out_of_order;
  decision = nak(Verdict::kOutOfOrder, NakReason::kOutOfOrder);
  decision.act_on_stop = is_stop_command(type);
  return decision;
}

ReceiveDecision ReliableReceiver::on_bad_frame() {
  ++counters_.bad_frames;
  return nak(Verdict::kBadFrame, NakReason::kBadFrame);
}

ReceiveDecision ReliableReceiver::nak(Verdict verdict, NakReason reason) {
  ReceiveDecision decision;
  decision.verdict = verdict;
  if (!nak_outstanding_) {
    nak_outstanding_ = true;
    ++counters_.naks_sent;
    decision.reply = Reply::kNak;
    decision.nak_reason = reason;
  }
  return decision;
}

void ReliableReceiver::reset() {
  expected_ = 0;
  nak_outstanding_ = false;
  have_session_ = false;
  session_nonce_ = 0;
}

}  // namespace rehap::protocol
