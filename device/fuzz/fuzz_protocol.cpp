// Deterministic fuzzer for the device protocol (device/PROTOCOL.md). No
// libFuzzer: a seeded generator drives, for a fixed number of iterations,
//
//   1. random byte streams through the frame decoder,
//   2. valid frame streams mutated by bit flips, truncations, insertions,
//      deletions and repeated chunks,
//   3. every message codec with random valid fields and random bytes,
//   4. the reliable receiver with random seq sequences,
//   5. host sender + device link over a channel that drops, corrupts and
//      adds garbage,
//
// and checks invariants after each step (below, as CHECK lines). Built with
// ASan + UBSan by CMake and run as a ctest test, so "no crash, no UB" is
// checked too. Exit status 0 = all invariants held.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <vector>

#include "protocol/checksum.hpp"
#include "protocol/device_link.hpp"
#include "protocol/frame.hpp"
#include "protocol/host_sender.hpp"
#include "protocol/messages.hpp"
#include "protocol/reliable.hpp"

using namespace rehap::protocol;

namespace {

#define CHECK(cond)                                                                   \
  do {                                                                                \
    if (!(cond)) {                                                                    \
      std::fprintf(stderr, "%s:%d: invariant failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                   \
    }                                                                                 \
  } while (0)

// splitmix64: small, fast, and the same sequence everywhere.
struct Rng {
  uint64_t state;
  uint64_t next() {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint32_t below(uint32_t n) { return static_cast<uint32_t>(next() % n); }
  uint8_t byte() { return static_cast<uint8_t>(next()); }
  bool chance(uint32_t one_in) { return below(one_in) == 0; }
};

using Bytes = std::vector<uint8_t>;

Bytes frame_bytes(uint8_t seq, const uint8_t* payload, size_t length) {
  Bytes out(kMaxFrameBytes);
  out.resize(encode_frame(seq, payload, length, out.data(), out.size()));
  return out;
}

// ---------------------------------------------------------------------------
// Field generator for any message struct.
struct RandomFill {
  Rng& rng;
  bool finite_only;
  void operator()(const char*, uint8_t& v) { v = rng.byte(); }
  void operator()(const char*, uint16_t& v) { v = static_cast<uint16_t>(rng.next()); }
  void operator()(const char*, uint32_t& v) { v = static_cast<uint32_t>(rng.next()); }
  void operator()(const char*, float& v) {
    for (;;) {
      uint32_t bits = static_cast<uint32_t>(rng.next());
      if (rng.chance(4)) bits &= 0x3FFFFFFFu;  // plenty of ordinary magnitudes too
      if (finite_only && (bits & 0x7F800000u) == 0x7F800000u) continue;
      std::memcpy(&v, &bits, sizeof v);
      return;
    }
  }
  template <size_t N>
  void operator()(const char*, char (&text)[N]) {
    std::memset(text, 0, N);
    const size_t length = rng.below(N);
    for (size_t i = 0; i < length; ++i) text[i] = static_cast<char>(0x20 + rng.below(0x5F));
  }
  template <class E, class = std::enable_if_t<std::is_enum<E>::value>>
  void operator()(const char*, E& v) {
    do {
      v = static_cast<E>(rng.byte() & 0x0Fu);
    } while (!wire_enum_valid(v));
  }
};

template <class M>
M random_message(Rng& rng) {
  M m{};
  RandomFill fill{rng, !is_device_to_host(static_cast<uint8_t>(M::kType))};
  M::fields(m, fill);
  return m;
}

// Whatever decodes must re-encode to the very same bytes, and frame into
// something the decoder hands back unchanged.
struct ReencodeCheck {
  const uint8_t* payload;
  size_t length;
  template <class M>
  void operator()(const M& message) const {
    uint8_t again[kMaxPayloadBytes];
    const size_t n = encode_payload(message, again, sizeof again);
    CHECK(n == length);
    CHECK(std::memcmp(again, payload, n) == 0);
    uint8_t frame[kMaxFrameBytes];
    const size_t f = encode_frame_for(0x5A, message, frame, sizeof frame);
    CHECK(f == n + kFrameOverheadBytes);
    FrameDecoder decoder;
    int frames = 0;
    for (size_t i = 0; i < f; ++i) {
      for (auto r = decoder.push(frame[i]); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
        CHECK(r == FrameDecoder::Result::kFrame);
        const FrameView v = decoder.frame();
        CHECK(v.seq == 0x5A && v.payload_length == n && std::memcmp(v.payload, again, n) == 0);
        ++frames;
      }
    }
    CHECK(frames == 1);
  }
};

size_t messages_decoded = 0;

void check_payload(const uint8_t* payload, size_t length) {
  const DecodeStatus status = dispatch(payload, length, ReencodeCheck{payload, length});
  if (status == DecodeStatus::kOk) ++messages_decoded;
  // dispatch_command agrees with dispatch on host -> device types and
  // refuses the rest.
  const DecodeStatus command = dispatch_command(payload, length, [](const auto&) {});
  if (length > 0 && is_device_to_host(payload[0])) {
    CHECK(command == DecodeStatus::kUnknownType);
  } else {
    CHECK(command == status);
  }
}

// Feeds a stream and checks the decoder's accounting; returns the frames.
struct StreamResult {
  std::vector<Bytes> frames;  // whole re-encoded frames
  size_t errors = 0;
};

StreamResult run_decoder(const Bytes& stream) {
  FrameDecoder decoder;
  StreamResult out;
  size_t frame_byte_total = 0;
  for (uint8_t byte : stream) {
    for (auto r = decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
      if (r == FrameDecoder::Result::kError) {
        CHECK(decoder.error() != FrameError::kNone);
        ++out.errors;
        continue;
      }
      const FrameView f = decoder.frame();
      CHECK(f.payload_length <= kMaxPayloadBytes);
      frame_byte_total += f.payload_length + kFrameOverheadBytes;
      out.frames.push_back(frame_bytes(f.seq, f.payload, f.payload_length));
      check_payload(f.payload, f.payload_length);
    }
    CHECK(decoder.buffered() < kMaxFrameBytes);
  }
  const FrameDecoderCounters& c = decoder.counters();
  CHECK(c.frames == out.frames.size());
  CHECK(c.errors() == out.errors);
  // Every byte is in exactly one place.
  CHECK(frame_byte_total + c.filler_bytes + c.discarded_bytes + decoder.buffered() == stream.size());
  return out;
}

// ---------------------------------------------------------------------------
// 1. Random streams, biased towards bytes that matter to the decoder.
size_t phase_random_streams(Rng& rng, size_t iterations) {
  size_t bytes = 0;
  for (size_t i = 0; i < iterations; ++i) {
    Bytes stream(rng.below(600));
    for (auto& b : stream) {
      const uint32_t pick = rng.below(8);
      b = pick == 0 ? kSync : pick == 1 ? static_cast<uint8_t>(kMinFrameBytes + rng.below(20)) : rng.byte();
    }
    bytes += stream.size();
    run_decoder(stream);
  }
  return bytes;
}

// A valid frame holding a random message of a random type.
Bytes random_valid_frame(Rng& rng) {
  const uint32_t pick = rng.below(static_cast<uint32_t>(kMessageCount));
  uint32_t index = 0;
  Bytes out;
  for_each_message([&](auto* tag) {
    using M = std::remove_pointer_t<decltype(tag)>;
    if (index++ != pick) return;
    const M m = random_message<M>(rng);
    uint8_t frame[kMaxFrameBytes];
    out.assign(frame, frame + encode_frame_for(rng.byte(), m, frame, sizeof frame));
  });
  return out;
}

// 2. Mutated valid streams.
size_t false_accepts = 0;
size_t mutated_errors = 0;

void mutate(Rng& rng, Bytes& s) {
  const uint32_t count = 1 + rng.below(4);
  for (uint32_t k = 0; k < count && !s.empty(); ++k) {
    const size_t at = rng.below(static_cast<uint32_t>(s.size()));
    switch (rng.below(6)) {
      case 0: s[at] = static_cast<uint8_t>(s[at] ^ (1u << rng.below(8))); break;  // bit flip
      case 1: s.resize(at); break;                                                // truncation
      case 2: s.insert(s.begin() + static_cast<long>(at), rng.byte()); break;     // insertion
      case 3: s.erase(s.begin() + static_cast<long>(at)); break;                  // deletion
      case 4: {                                                                   // repeat a chunk
        const size_t len = std::min<size_t>(s.size() - at, 1 + rng.below(30));
        Bytes chunk(s.begin() + static_cast<long>(at), s.begin() + static_cast<long>(at + len));
        s.insert(s.begin() + static_cast<long>(at), chunk.begin(), chunk.end());
        break;
      }
      default: s[at] = kSync; break;  // a stray sync
    }
  }
}

size_t phase_mutated_streams(Rng& rng, size_t iterations) {
  size_t recovered = 0;
  for (size_t i = 0; i < iterations; ++i) {
    std::vector<Bytes> originals;
    Bytes stream;
    const uint32_t frames = 1 + rng.below(5);
    for (uint32_t k = 0; k < frames; ++k) {
      originals.push_back(random_valid_frame(rng));
      if (rng.chance(2)) stream.push_back(kSync);
      stream.insert(stream.end(), originals.back().begin(), originals.back().end());
    }
    mutate(rng, stream);
    // A clean frame after a sync must survive whatever came before, once
    // enough bytes follow it to finish any candidate that swallowed it
    // (a line that keeps carrying heartbeats; here, sync filler).
    const Bytes tail = random_valid_frame(rng);
    stream.push_back(kSync);
    stream.insert(stream.end(), tail.begin(), tail.end());
    stream.insert(stream.end(), kMaxFrameBytes, kSync);
    originals.push_back(tail);

    const StreamResult r = run_decoder(stream);
    mutated_errors += r.errors;
    size_t unknown = 0;
    for (const Bytes& f : r.frames) {
      bool known = false;
      for (const Bytes& o : originals) known = known || f == o;
      // A mutated candidate can pass CRC-16 by chance (about 1 in 65536
      // rejected candidates): counted and bounded below, not an error.
      if (!known) ++unknown;
      else ++recovered;
    }
    false_accepts += unknown;
    // Unless a false accept swallowed it, the tail is always found.
    const bool tail_found = !r.frames.empty() && r.frames.back() == tail;
    if (!tail_found && unknown == 0) {
      std::fprintf(stderr, "iteration %zu: tail lost; stream:", i);
      for (uint8_t b : stream) std::fprintf(stderr, " %02x", b);
      std::fprintf(stderr, "\n");
    }
    CHECK(tail_found || unknown > 0);
  }
  return recovered;
}

// 3. Message codecs.
size_t phase_messages(Rng& rng, size_t iterations) {
  size_t checked = 0;
  for (size_t i = 0; i < iterations; ++i) {
    for_each_message([&](auto* tag) {
      using M = std::remove_pointer_t<decltype(tag)>;
      const M m = random_message<M>(rng);
      uint8_t payload[kMaxPayloadBytes];
      const size_t n = encode_payload(m, payload, sizeof payload);
      CHECK(n == payload_size<M>());
      M back{};
      CHECK(decode_payload(payload, n, back));
      ReencodeCheck{payload, n}(back);
      // Random bytes of the right size and type: either refused, or exact.
      for (size_t k = 1; k < n; ++k) payload[k] = rng.byte();
      check_payload(payload, n);
      // Wrong sizes are always refused.
      if (n > 1) CHECK(!decode_payload(payload, n - 1, back));
      CHECK(!decode_payload(payload, n + 1, back));
      ++checked;
    });
    // Any type byte, any length.
    uint8_t raw[kMaxPayloadBytes];
    const size_t len = rng.below(kMaxPayloadBytes + 1);
    for (size_t k = 0; k < len; ++k) raw[k] = rng.byte();
    check_payload(len ? raw : nullptr, len);
  }
  return checked;
}

// 4. Reliable receiver against its rules.
size_t phase_receiver(Rng& rng, size_t iterations) {
  size_t steps = 0;
  for (size_t i = 0; i < iterations; ++i) {
    ReliableReceiver rx;
    bool nak_outstanding = false;
    bool have_session = false;
    uint32_t session_nonce = 0;
    for (int k = 0; k < 200; ++k, ++steps) {
      const uint8_t before = rx.next_expected_seq();
      if (rng.chance(10)) {
        const ReceiveDecision d = rx.on_bad_frame();
        CHECK(d.verdict == Verdict::kBadFrame && !d.act_on_stop);
        CHECK((d.reply == Reply::kNak) == !nak_outstanding);
        nak_outstanding = true;
        CHECK(rx.next_expected_seq() == before);
        continue;
      }
      // Mostly near the expected seq, sometimes anywhere.
      const uint8_t seq = rng.chance(4) ? rng.byte() : static_cast<uint8_t>(before + rng.below(5) - 2);
      const uint8_t type = rng.chance(10) ? 0x01 : static_cast<uint8_t>(rng.chance(2) ? 0x10 + rng.below(8) : rng.byte());
      // Identify carries a session nonce: mostly a new one, sometimes the
      // session's own again (a resend, a stale copy: must never rewind).
      const bool repeat = type == 0x01 && have_session && rng.chance(2);
      const uint32_t nonce = repeat ? session_nonce : static_cast<uint32_t>(rng.byte()) << 8 | rng.byte();
      const bool fresh = type == 0x01 && !(have_session && nonce == session_nonce);
      uint8_t payload[5] = {type, static_cast<uint8_t>(nonce), static_cast<uint8_t>(nonce >> 8), 0, 0};
      const size_t length = type == 0x01 ? 5u : 1u;
      const ReceiveDecision d = rx.on_frame(FrameView{seq, payload, length});
      const uint8_t after = rx.next_expected_seq();
      CHECK(d.repeat_identify == (type == 0x01 && !fresh && d.verdict == Verdict::kDuplicate));
      if (fresh) {
        have_session = true;
        session_nonce = nonce;
        CHECK(d.verdict == Verdict::kDeliver && after == static_cast<uint8_t>(seq + 1));
        CHECK(d.session_restart == (seq != before));
      } else if (seq == before) {
        CHECK(d.verdict == Verdict::kDeliver && after == static_cast<uint8_t>(before + 1));
      } else if (static_cast<uint8_t>(seq - before) >= 128) {
        CHECK(d.verdict == Verdict::kDuplicate && d.reply == Reply::kAck && after == before);
      } else {
        CHECK(d.verdict == Verdict::kOutOfOrder && after == before);
        CHECK(d.act_on_stop == is_stop_command(type));
        CHECK((d.reply == Reply::kNak) == !nak_outstanding);
      }
      if (d.verdict == Verdict::kDeliver) {
        CHECK(d.reply == Reply::kAck && !d.act_on_stop);
        nak_outstanding = false;
      } else if (d.verdict == Verdict::kOutOfOrder) {
        nak_outstanding = true;
      }
    }
    const ReceiverCounters& c = rx.counters();
    CHECK(c.frames_accepted + c.duplicates + c.out_of_order == c.valid_frames);
    CHECK(c.acks_sent == c.frames_accepted + c.duplicates);
    CHECK(c.naks_sent <= c.out_of_order + c.bad_frames);
  }
  return steps;
}

// 5. Both ends over a hostile channel.
class QueueLink : public rehap::hal::ByteLink {
 public:
  size_t read(uint8_t* out, size_t capacity) override {
    size_t n = 0;
    while (n < capacity && !in.empty()) {
      out[n++] = in.front();
      in.pop_front();
    }
    return n;
  }
  size_t write(const uint8_t* data, size_t length) override {
    out.insert(out.end(), data, data + length);
    return length;
  }
  std::deque<uint8_t> in;
  Bytes out;
};

struct Channel {
  Rng& rng;
  uint32_t loss_one_in;
  void carry(const uint8_t* data, size_t length, std::deque<uint8_t>& to) {
    if (rng.chance(loss_one_in)) return;
    Bytes frame(data, data + length);
    if (rng.chance(loss_one_in)) mutate(rng, frame);
    if (rng.chance(loss_one_in)) {
      for (uint32_t k = rng.below(40); k > 0; --k) to.push_back(rng.byte());
    }
    to.push_back(kSync);
    to.insert(to.end(), frame.begin(), frame.end());
  }
};

class ToDevice : public FrameSink {
 public:
  ToDevice(Channel& channel, QueueLink& link) : channel_(channel), link_(link) {}
  void write_frame(const uint8_t* frame, size_t length) override { channel_.carry(frame, length, link_.in); }

 private:
  Channel& channel_;
  QueueLink& link_;
};

// Stands in for core/device: records commands, answers identify.
class Recorder : public CommandSink {
 public:
  void on_command(const uint8_t* payload, size_t length, bool early) override {
    const bool identify = payload_type(payload, length) == 0x01;
    // A resent identify of this session comes back early (a duplicate):
    // answer it again (its response may have been lost), record it once.
    if (identify && device != nullptr) device->send(IdentifyResponse{});
    if (early) return;
    if (identify && in_order.size() == 1 && in_order[0][0] == 0x01) return;
    in_order.emplace_back(payload, payload + length);
  }
  std::vector<Bytes> in_order;
  DeviceLink* device = nullptr;
};

size_t phase_end_to_end(Rng& rng, size_t sessions) {
  size_t delivered = 0;
  for (size_t s = 0; s < sessions; ++s) {
    Channel down{rng, 4 + rng.below(20)};
    Channel up{rng, 4 + rng.below(20)};
    QueueLink link;
    DeviceLink device(link);
    Recorder recorder;
    recorder.device = &device;
    HostSender host;
    ToDevice wire(down, link);
    const uint8_t first_seq = rng.byte();
    host.restart(first_seq, 0);
    std::vector<Bytes> sent;
    const uint8_t identify[] = {0x01, rng.byte(), rng.byte(), rng.byte(), rng.byte()};
    CHECK(host.send(identify, sizeof identify, 0, wire));
    sent.emplace_back(identify, identify + sizeof identify);
    const uint32_t total = 50 + rng.below(100);
    uint32_t queued = 0;
    FrameDecoder host_decoder;
    std::deque<uint8_t> to_host;
    uint32_t now = 0;
    for (; now < 3000000; ++now) {
      while (queued < total && !host.window_full()) {
        uint8_t payload[5] = {0x02, static_cast<uint8_t>(queued), static_cast<uint8_t>(queued >> 8), 0, 0};
        CHECK(host.send(payload, sizeof payload, now, wire));
        sent.emplace_back(payload, payload + sizeof payload);
        ++queued;
      }
      device.poll(recorder, 1 + rng.below(300));
      // Device output, frame by frame, through the upstream channel.
      FrameDecoder splitter;
      for (uint8_t byte : link.out) {
        for (auto r = splitter.push(byte); r != FrameDecoder::Result::kNeedMore; r = splitter.poll()) {
          if (r != FrameDecoder::Result::kFrame) continue;
          const FrameView f = splitter.frame();
          const Bytes fb = frame_bytes(f.seq, f.payload, f.payload_length);
          up.carry(fb.data(), fb.size(), to_host);
        }
      }
      link.out.clear();
      while (!to_host.empty()) {
        const uint8_t byte = to_host.front();
        to_host.pop_front();
        for (auto r = host_decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = host_decoder.poll()) {
          if (r != FrameDecoder::Result::kFrame) continue;
          const FrameView f = host_decoder.frame();
          host.on_device_frame(f.seq, payload_type(f.payload, f.payload_length), now, wire);
        }
      }
      host.poll(now, wire);
      if (queued == total && host.in_flight() == 0) break;
    }
    CHECK(host.in_flight() == 0);
    // Exactly once, in order. (A corrupted frame passing CRC-16 by chance
    // would break this; the seeds are fixed, so it would show every run.)
    CHECK(recorder.in_order == sent);
    CHECK(host.rto_ms() >= kRetransmitMinMs && host.rto_ms() <= kRetransmitMaxMs);
    delivered += recorder.in_order.size();
  }
  return delivered;
}

}  // namespace

int main() {
  const auto start = std::chrono::steady_clock::now();
  Rng rng{0x5EED0F2EBA9ull};

  // Checksums against their published check values first.
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK(crc16_ccitt(check, sizeof check) == 0x6F91);
  CHECK(crc32(check, sizeof check) == 0xCBF43926u);

  // Sized to finish in a few seconds under ASan + UBSan (the ctest budget
  // is 20 s); raise them locally for a longer soak.
  constexpr size_t kStreams = 60000;
  constexpr size_t kMutated = 250000;
  constexpr size_t kMessageRounds = 15000;
  constexpr size_t kReceiverRuns = 5000;
  constexpr size_t kSessions = 150;
  const size_t stream_bytes = phase_random_streams(rng, kStreams);
  const size_t recovered = phase_mutated_streams(rng, kMutated);
  const size_t messages = phase_messages(rng, kMessageRounds);
  const size_t receiver_steps = phase_receiver(rng, kReceiverRuns);
  const size_t end_to_end = phase_end_to_end(rng, kSessions);

  // CRC-16 lets about 1/65536 of bad candidates through; allow 4x that
  // plus slack before calling it a decoder bug.
  CHECK(false_accepts <= mutated_errors / 16384 + 4);

  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf(
      "fuzz_protocol: ok in %.2f s\n"
      "  random streams: %zu (%zu bytes)\n"
      "  mutated streams: %zu (%zu good frames recovered, %zu candidates rejected, %zu CRC false accepts)\n"
      "  message codec rounds: %zu\n"
      "  payloads that decoded and re-encoded exactly: %zu\n"
      "  receiver steps: %zu\n"
      "  end-to-end sessions: %zu (%zu commands delivered once, in order)\n",
      seconds, kStreams, stream_bytes, kMutated, recovered, mutated_errors, false_accepts, messages,
      messages_decoded, receiver_steps, kSessions, end_to_end);
  return 0;
}
