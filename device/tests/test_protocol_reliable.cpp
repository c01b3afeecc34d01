// The reliable channel: the device's receiver decisions, DeviceLink over a
// fake byte link, and the host sender and device receiver together over a
// channel that loses and corrupts frames.
#include <gtest/gtest.h>

#include <deque>
#include <random>
#include <vector>

#include "protocol/device_link.hpp"
#include "protocol/host_sender.hpp"
#include "protocol/messages.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {
namespace {

const uint8_t kIdentify[] = {0x01, 0x4a, 0x3b, 0x2c, 0x1d};  // session_nonce 0x1d2c3b4a
const uint8_t kHeartbeat[] = {0x02, 0, 0, 0, 0};
const uint8_t kEstop[] = {0x10};
const uint8_t kResume[] = {0x12};

FrameView view(uint8_t seq, const uint8_t* payload, size_t length) { return FrameView{seq, payload, length}; }

// ---------------------------------------------------------------------------
// ReliableReceiver

TEST(ProtocolReceiver, DeliversInOrderAndAcksEach) {
  ReliableReceiver rx;
  for (uint8_t seq = 0; seq < 5; ++seq) {
    const ReceiveDecision d = rx.on_frame(view(seq, kHeartbeat, sizeof kHeartbeat));
    EXPECT_EQ(d.verdict, Verdict::kDeliver);
    EXPECT_EQ(d.reply, Reply::kAck);
    EXPECT_EQ(rx.next_expected_seq(), seq + 1);
  }
  EXPECT_EQ(rx.counters().frames_accepted, 5u);
  EXPECT_EQ(rx.counters().acks_sent, 5u);
}

TEST(ProtocolReceiver, DuplicateIsAckedAgainButNotDelivered) {
  ReliableReceiver rx;
  rx.on_frame(view(0, kHeartbeat, sizeof kHeartbeat));
  rx.on_frame(view(1, kHeartbeat, sizeof kHeartbeat));
  const ReceiveDecision d = rx.on_frame(view(0, kHeartbeat, sizeof kHeartbeat));
  EXPECT_EQ(d.verdict, Verdict::kDuplicate);
  EXPECT_EQ(d.reply, Reply::kAck);
  EXPECT_EQ(rx.next_expected_seq(), 2);
  EXPECT_EQ(rx.counters().duplicates, 1u);
}

TEST(ProtocolReceiver, GapIsNakedOnceUntilTheMissingFrameArrives) {
  ReliableReceiver rx;
  rx.on_frame(view(0, kHeartbeat, sizeof kHeartbeat));
  // Frame 1 lost; 2..8 arrive.
  for (uint8_t seq = 2; seq <= 8; ++seq) {
    const ReceiveDecision d = rx.on_frame(view(seq, kHeartbeat, sizeof kHeartbeat));
    EXPECT_EQ(d.verdict, Verdict::kOutOfOrder);
    EXPECT_EQ(d.reply, seq == 2 ? Reply::kNak : Reply::kNone) << int(seq);
    if (seq == 2) {
      EXPECT_EQ(d.nak_reason, NakReason::kOutOfOrder);
    }
  }
  EXPECT_EQ(rx.counters().naks_sent, 1u);
  EXPECT_EQ(rx.on_frame(view(1, kHeartbeat, sizeof kHeartbeat)).verdict, Verdict::kDeliver);
  // A new gap gets a new Nak.
  EXPECT_EQ(rx.on_frame(view(5, kHeartbeat, sizeof kHeartbeat)).reply, Reply::kNak);
  EXPECT_EQ(rx.counters().naks_sent, 2u);
}

TEST(ProtocolReceiver, BadFramesShareTheOneNakPerGap) {
  ReliableReceiver rx;
  EXPECT_EQ(rx.on_bad_frame().reply, Reply::kNak);
  EXPECT_EQ(rx.on_bad_frame().reply, Reply::kNone);
  EXPECT_EQ(rx.on_frame(view(3, kHeartbeat, sizeof kHeartbeat)).reply, Reply::kNone);
  EXPECT_EQ(rx.on_frame(view(0, kHeartbeat, sizeof kHeartbeat)).verdict, Verdict::kDeliver);
  EXPECT_EQ(rx.on_bad_frame().nak_reason, NakReason::kBadFrame);
  EXPECT_EQ(rx.counters().bad_frames, 3u);
}

TEST(ProtocolReceiver, SeqWrapsFrom255To0) {
  ReliableReceiver rx;
  rx.on_frame(view(250, kIdentify, sizeof kIdentify));
  for (int i = 0; i < 10; ++i) {
    const uint8_t seq = static_cast<uint8_t>(251 + i);
    EXPECT_EQ(rx.on_frame(view(seq, kHeartbeat, sizeof kHeartbeat)).verdict, Verdict::kDeliver) << int(seq);
  }
  EXPECT_EQ(rx.next_expected_seq(), 5);
  // 255 is now 6 behind: a duplicate, not a frame 250 ahead.
  EXPECT_EQ(rx.on_frame(view(255, kHeartbeat, sizeof kHeartbeat)).verdict, Verdict::kDuplicate);
}

TEST(ProtocolReceiver, IdentifyStartsASessionAtAnySeq) {
  ReliableReceiver rx;
  rx.on_frame(view(0, kHeartbeat, sizeof kHeartbeat));
  const ReceiveDecision d = rx.on_frame(view(77, kIdentify, sizeof kIdentify));
  EXPECT_EQ(d.verdict, Verdict::kDeliver);
  EXPECT_TRUE(d.session_restart);
  EXPECT_EQ(rx.next_expected_seq(), 78);
  // Identify in sequence is an ordinary frame, not a restart.
  EXPECT_FALSE(rx.on_frame(view(78, kIdentify, sizeof kIdentify)).session_restart);
}

TEST(ProtocolReceiver, OutOfOrderStopActsEarlyButResumeWaits) {
  ReliableReceiver rx;
  rx.on_frame(view(0, kIdentify, sizeof kIdentify));
  const ReceiveDecision stop = rx.on_frame(view(2, kEstop, sizeof kEstop));
  EXPECT_EQ(stop.verdict, Verdict::kOutOfOrder);
  EXPECT_TRUE(stop.act_on_stop);
  EXPECT_FALSE(rx.on_frame(view(3, kResume, sizeof kResume)).act_on_stop);
}

TEST(ProtocolReceiver, DuplicateStopDoesNotActAgain) {
  ReliableReceiver rx;
  rx.on_frame(view(0, kEstop, sizeof kEstop));
  const ReceiveDecision d = rx.on_frame(view(0, kEstop, sizeof kEstop));
  EXPECT_EQ(d.verdict, Verdict::kDuplicate);
  EXPECT_FALSE(d.act_on_stop);
}

// ---------------------------------------------------------------------------
// DeviceLink over a fake ByteLink

class FakeByteLink : public hal::ByteLink {
 public:
  size_t read(uint8_t* out, size_t capacity) override {
    size_t n = 0;
    while (n < capacity && !rx.empty()) {
      out[n++] = rx.front();
      rx.pop_front();
    }
    return n;
  }
  size_t write(const uint8_t* data, size_t length) override {
    const size_t n = length < write_budget ? length : write_budget;
    tx.insert(tx.end(), data, data + n);
    write_budget -= n;
    return n;
  }
  void host_sends(uint8_t seq, const uint8_t* payload, size_t length) {
    uint8_t frame[kMaxFrameBytes];
    const size_t n = encode_frame(seq, payload, length, frame, sizeof frame);
    rx.insert(rx.end(), frame, frame + n);
  }
  // Device frames written so far, decoded.
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> device_frames() {
    FrameDecoder decoder;
    std::vector<std::pair<uint8_t, std::vector<uint8_t>>> out;
    for (uint8_t byte : tx) {
      for (auto r = decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
        if (r != FrameDecoder::Result::kFrame) continue;
        const FrameView f = decoder.frame();
        out.emplace_back(f.seq, std::vector<uint8_t>(f.payload, f.payload + f.payload_length));
      }
    }
    return out;
  }
  std::deque<uint8_t> rx;
  std::vector<uint8_t> tx;
  size_t write_budget = SIZE_MAX;
};

// Stands in for core/device: records commands, answers identify.
class RecordingSink : public CommandSink {
 public:
  void on_command(const uint8_t* payload, size_t length, bool early) override {
    commands.emplace_back(payload, payload + length);
    earlies.push_back(early);
    // In order, or this session's identify resent (early): answer it.
    if (payload_type(payload, length) == 0x01 && device != nullptr) device->send(IdentifyResponse{});
  }
  std::vector<std::vector<uint8_t>> commands;
  std::vector<bool> earlies;
  DeviceLink* device = nullptr;
};

TEST(ProtocolDeviceLink, AcksEachCommandWithTheNextExpectedSeq) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  link.host_sends(40, kIdentify, sizeof kIdentify);
  link.host_sends(41, kHeartbeat, sizeof kHeartbeat);
  EXPECT_EQ(device.poll(sink), 2u);
  ASSERT_EQ(sink.commands.size(), 2u);
  EXPECT_EQ(sink.commands[0], std::vector<uint8_t>(kIdentify, kIdentify + sizeof kIdentify));
  const auto frames = link.device_frames();
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].first, 41);
  EXPECT_EQ(frames[0].second, std::vector<uint8_t>{0x80});
  EXPECT_EQ(frames[1].first, 42);
  EXPECT_EQ(device.next_expected_seq(), 42);
}

TEST(ProtocolDeviceLink, NaksACorruptFrameWithBadFrameReason) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  link.host_sends(0, kHeartbeat, sizeof kHeartbeat);
  link.rx[3] ^= 0x01;
  device.poll(sink);
  EXPECT_TRUE(sink.commands.empty());
  const auto frames = link.device_frames();
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].second, (std::vector<uint8_t>{0x81, static_cast<uint8_t>(NakReason::kBadFrame)}));
  StickyCounters c;
  device.fill_counters(c);
  EXPECT_EQ(c.bad_frames, 1u);
  EXPECT_EQ(c.naks_sent, 1u);
}

TEST(ProtocolDeviceLink, APartialFrameIsNakedAfterTwentyMsOfSilence) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  link.host_sends(0, kHeartbeat, sizeof kHeartbeat);
  link.rx[0] = 100;  // the length byte corrupted: the decoder waits for 100 bytes
  device.poll(sink);
  device.expire_partial_frame(1000);
  device.poll(sink);  // nothing new arrives
  device.expire_partial_frame(1000 + DeviceLink::kFrameSilenceUs - 1);
  EXPECT_TRUE(link.device_frames().empty());
  device.poll(sink);
  device.expire_partial_frame(1000 + DeviceLink::kFrameSilenceUs);
  const auto frames = link.device_frames();
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].second, (std::vector<uint8_t>{0x81, static_cast<uint8_t>(NakReason::kBadFrame)}));
  // The host's resend is taken as soon as it arrives.
  link.host_sends(0, kHeartbeat, sizeof kHeartbeat);
  EXPECT_EQ(device.poll(sink), 1u);
}

TEST(ProtocolDeviceLink, OutOfOrderEstopReachesTheSinkMarkedEarly) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  link.host_sends(0, kIdentify, sizeof kIdentify);
  link.host_sends(2, kEstop, sizeof kEstop);  // seq 1 lost
  link.host_sends(3, kResume, sizeof kResume);
  device.poll(sink);
  ASSERT_EQ(sink.commands.size(), 2u);
  EXPECT_EQ(sink.commands[1], std::vector<uint8_t>{0x10});
  EXPECT_TRUE(sink.earlies[1]);
  EXPECT_FALSE(sink.earlies[0]);
}

TEST(ProtocolDeviceLink, SendFramesWithExpectedSeqAndCountsRefusedWrites) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  link.host_sends(9, kIdentify, sizeof kIdentify);
  device.poll(sink);
  link.tx.clear();
  StateReport report;
  report.device_time_us = 5;
  EXPECT_TRUE(device.send(report));
  const auto frames = link.device_frames();
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].first, 10);
  EXPECT_EQ(frames[0].second.size(), payload_size<StateReport>());
  link.write_budget = 10;
  EXPECT_FALSE(device.send(report));
  EXPECT_EQ(device.tx_dropped(), 1u);
}

TEST(ProtocolDeviceLink, PollDoesBoundedWork) {
  FakeByteLink link;
  DeviceLink device(link);
  RecordingSink sink;
  for (uint8_t seq = 0; seq < 20; ++seq) link.host_sends(seq, kHeartbeat, sizeof kHeartbeat);
  EXPECT_EQ(device.poll(sink, 30), 3u);  // 10-byte frames
  EXPECT_EQ(link.rx.size(), 170u);
  EXPECT_EQ(device.poll(sink, 1000), 17u);
}

// ---------------------------------------------------------------------------
// HostSender

class CollectingSink : public FrameSink {
 public:
  void write_frame(const uint8_t* frame, size_t length) override {
    frames.emplace_back(frame, frame + length);
  }
  std::vector<std::vector<uint8_t>> frames;
};

// restart() and the identify exchange, as every session begins.
void open_session(HostSender& host, FrameSink& out, uint8_t first_seq) {
  host.restart(first_seq, 0);
  ASSERT_TRUE(host.send(kIdentify, sizeof kIdentify, 0, out));
  EXPECT_TRUE(host.window_full());  // identify goes alone
  host.on_device_frame(static_cast<uint8_t>(first_seq + 1), 0x80, 1, out);  // an Ack is not enough
  EXPECT_TRUE(host.opening());
  host.on_device_frame(static_cast<uint8_t>(first_seq + 1), 0x82, 1, out);
  EXPECT_FALSE(host.opening());
  EXPECT_EQ(host.in_flight(), 0u);
}

TEST(ProtocolHostSender, SessionOpensOnlyOnTheIdentifyResponse) {
  HostSender host;
  CollectingSink out;
  open_session(host, out, 250);
  EXPECT_EQ(host.next_seq(), 251);
}

TEST(ProtocolHostSender, KeepsAtMostTheWindowInFlight) {
  HostSender host;
  CollectingSink out;
  open_session(host, out, 255);
  size_t accepted = 0;
  for (int i = 0; i < 20; ++i) accepted += host.send(kHeartbeat, sizeof kHeartbeat, 0, out) ? 1 : 0;
  EXPECT_EQ(accepted, kWindowFrames);
  EXPECT_TRUE(host.window_full());
  host.on_device_frame(3, 0x80, 5, out);  // frames 0..2 acked
  EXPECT_EQ(host.in_flight(), kWindowFrames - 3);
  EXPECT_EQ(host.next_seq(), kWindowFrames);
}

TEST(ProtocolHostSender, TimeoutResendsAllAndDoublesUpToFiveSeconds) {
  HostSender host;
  CollectingSink out;
  open_session(host, out, 255);
  host.send(kHeartbeat, sizeof kHeartbeat, 0, out);
  host.send(kHeartbeat, sizeof kHeartbeat, 0, out);
  out.frames.clear();
  uint32_t now = 0;
  uint32_t last_rto = host.rto_ms();
  EXPECT_EQ(last_rto, kRetransmitMinMs);  // from the identify's 1 ms round trip
  for (int i = 0; i < 12; ++i) {
    now += host.rto_ms();
    host.poll(now, out);
    EXPECT_EQ(host.rto_ms(), std::min(last_rto * 2, kRetransmitMaxMs));
    last_rto = host.rto_ms();
  }
  EXPECT_EQ(host.rto_ms(), kRetransmitMaxMs);
  EXPECT_EQ(out.frames.size(), 24u);
  EXPECT_EQ(host.counters().timeouts, 12u);
}

TEST(ProtocolHostSender, RtoFollowsMeasuredRoundTripsWithinLimits) {
  HostSender host;
  CollectingSink out;
  open_session(host, out, 0);
  uint32_t now = 0;
  for (int i = 0; i < 50; ++i) {
    host.send(kHeartbeat, sizeof kHeartbeat, now, out);
    now += 2;  // a 2 ms round trip
    host.on_device_frame(host.next_seq(), 0x84, now, out);
  }
  EXPECT_EQ(host.rto_ms(), kRetransmitMinMs);
}

TEST(ProtocolHostSender, NakForTheOldestFrameResendsTheWindow) {
  HostSender host;
  CollectingSink out;
  open_session(host, out, 9);
  for (int i = 0; i < 4; ++i) host.send(kHeartbeat, sizeof kHeartbeat, 0, out);
  out.frames.clear();
  host.on_device_frame(11, 0x81, 1, out);  // 10 arrived, then a gap
  ASSERT_EQ(out.frames.size(), 3u);
  EXPECT_EQ(out.frames[0][1], 11);
  EXPECT_EQ(out.frames[2][1], 13);
}

// ---------------------------------------------------------------------------
// Both ends over a lossy, corrupting channel

struct LossyChannel {
  std::mt19937 rng;
  double loss;
  double corrupt;
  std::vector<uint8_t> carry(const std::vector<uint8_t>& frame) {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    if (u(rng) < loss) return {};
    std::vector<uint8_t> out = frame;
    if (u(rng) < corrupt) {
      out[rng() % out.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
    }
    return out;
  }
};

class LinkToHost : public FrameSink {
 public:
  explicit LinkToHost(FakeByteLink& link, LossyChannel& channel) : link_(link), channel_(channel) {}
  void write_frame(const uint8_t* frame, size_t length) override {
    const auto carried = channel_.carry(std::vector<uint8_t>(frame, frame + length));
    link_.rx.push_back(kSync);  // a sender puts a sync before each frame after trouble
    link_.rx.insert(link_.rx.end(), carried.begin(), carried.end());
  }

 private:
  FakeByteLink& link_;
  LossyChannel& channel_;
};

TEST(ProtocolEndToEnd, EveryCommandArrivesOnceInOrderDespiteLossAndCorruption) {
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    LossyChannel to_device{std::mt19937(seed), 0.1, 0.1};
    LossyChannel to_host{std::mt19937(seed * 7919u), 0.1, 0.1};
    FakeByteLink link;
    DeviceLink device(link);
    RecordingSink sink;
    sink.device = &device;
    HostSender host;
    LinkToHost wire(link, to_device);
    host.restart(200, 0);  // near the wrap on purpose

    std::vector<std::vector<uint8_t>> sent;
    const uint8_t identify[] = {0x01, static_cast<uint8_t>(seed), 0x5e, 0x55, 0x10};  // a nonce per session
    ASSERT_TRUE(host.send(identify, sizeof identify, 0, wire));
    sent.emplace_back(identify, identify + sizeof identify);
    uint32_t next_command = 0;
    const uint32_t total = 300;
    for (uint32_t now = 0; now < 600000; ++now) {
      while (next_command < total && !host.window_full()) {
        // Heartbeats carrying their index, so order is checkable.
        uint8_t payload[5] = {0x02};
        payload[1] = static_cast<uint8_t>(next_command);
        payload[2] = static_cast<uint8_t>(next_command >> 8);
        ASSERT_TRUE(host.send(payload, sizeof payload, now, wire));
        sent.emplace_back(payload, payload + sizeof payload);
        ++next_command;
      }
      link.tx.clear();
      device.poll(sink, 4096);
      // Device frames back to the host, through the lossy channel.
      FrameDecoder host_decoder;
      for (auto& [seq, payload] : link.device_frames()) {
        uint8_t frame[kMaxFrameBytes];
        const size_t n = encode_frame(seq, payload.data(), payload.size(), frame, sizeof frame);
        const auto carried = to_host.carry(std::vector<uint8_t>(frame, frame + n));
        for (uint8_t byte : carried) {
          for (auto r = host_decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = host_decoder.poll()) {
            if (r != FrameDecoder::Result::kFrame) continue;
            const FrameView f = host_decoder.frame();
            host.on_device_frame(f.seq, payload_type(f.payload, f.payload_length), now, wire);
          }
        }
        host_decoder.reset();
      }
      host.poll(now, wire);
      if (next_command == total && host.in_flight() == 0) break;
    }
    // A resent identify comes back early (answered again, not re-delivered);
    // every command arrives exactly once, in order.
    std::vector<std::vector<uint8_t>> in_order;
    for (size_t i = 0; i < sink.commands.size(); ++i) {
      if (sink.earlies[i]) continue;
      if (!in_order.empty() && in_order.size() == 1 && sink.commands[i] == in_order[0]) continue;
      in_order.push_back(sink.commands[i]);
    }
    EXPECT_EQ(in_order, sent);
    EXPECT_EQ(host.in_flight(), 0u);
    EXPECT_GT(host.counters().retransmissions, 0u);
  }
}

}  // namespace
}  // namespace rehap::protocol
