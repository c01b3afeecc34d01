// The frame layer on its own: encoder limits, the streaming decoder's
// behaviour under splits, corruption, truncation and garbage.
#include <gtest/gtest.h>

#include <vector>

#include "protocol/checksum.hpp"
#include "protocol/frame.hpp"

namespace rehap::protocol {
namespace {

std::vector<uint8_t> frame_of(uint8_t seq, const std::vector<uint8_t>& payload) {
  std::vector<uint8_t> out(kMaxFrameBytes);
  out.resize(encode_frame(seq, payload.data(), payload.size(), out.data(), out.size()));
  return out;
}

struct Decoded {
  std::vector<std::vector<uint8_t>> payloads;
  std::vector<uint8_t> seqs;
  std::vector<FrameError> errors;
};

Decoded feed(FrameDecoder& decoder, const std::vector<uint8_t>& bytes) {
  Decoded out;
  for (uint8_t byte : bytes) {
    for (auto r = decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
      if (r == FrameDecoder::Result::kFrame) {
        const FrameView f = decoder.frame();
        out.payloads.emplace_back(f.payload, f.payload + f.payload_length);
        out.seqs.push_back(f.seq);
      } else {
        out.errors.push_back(decoder.error());
      }
    }
  }
  return out;
}

std::vector<uint8_t> operator+(std::vector<uint8_t> a, const std::vector<uint8_t>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

TEST(ProtocolFrame, Crc16IsKlippersCcittVariant) {
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(crc16_ccitt(check, sizeof check), 0x6F91);
  // Incremental use gives the same answer as one pass.
  EXPECT_EQ(crc16_ccitt_update(crc16_ccitt(check, 4), check + 4, 5), 0x6F91);
}

TEST(ProtocolFrame, EveryPayloadLengthRoundTrips) {
  FrameDecoder decoder;
  for (size_t length = 0; length <= kMaxPayloadBytes; ++length) {
    std::vector<uint8_t> payload(length);
    for (size_t i = 0; i < length; ++i) payload[i] = static_cast<uint8_t>(i * 31 + length);
    const auto frame = frame_of(static_cast<uint8_t>(length), payload);
    ASSERT_EQ(frame.size(), length + kFrameOverheadBytes);
    EXPECT_EQ(frame.front(), frame.size());
    EXPECT_EQ(frame.back(), kSync);
    const Decoded d = feed(decoder, frame);
    ASSERT_EQ(d.payloads.size(), 1u) << length;
    EXPECT_EQ(d.payloads[0], payload);
    EXPECT_EQ(d.seqs[0], static_cast<uint8_t>(length));
  }
  EXPECT_EQ(decoder.counters().errors(), 0u);
}

TEST(ProtocolFrame, EncoderRefusesOversizePayloadAndSmallBuffers) {
  uint8_t payload[kMaxPayloadBytes + 1] = {};
  uint8_t out[kMaxFrameBytes + 8];
  EXPECT_EQ(encode_frame(0, payload, kMaxPayloadBytes + 1, out, sizeof out), 0u);
  EXPECT_EQ(encode_frame(0, payload, kMaxPayloadBytes, out, kMaxFrameBytes - 1), 0u);
  EXPECT_EQ(encode_frame(0, payload, kMaxPayloadBytes, out, kMaxFrameBytes), kMaxFrameBytes);
  EXPECT_EQ(encode_frame(0, nullptr, 0, out, sizeof out), kMinFrameBytes);
  EXPECT_EQ(encode_frame(0, payload, 3, nullptr, 100), 0u);
}

TEST(ProtocolFrame, SyncBytesBetweenFramesAreFillerNotErrors) {
  FrameDecoder decoder;
  const std::vector<uint8_t> sync(5, kSync);
  const Decoded d = feed(decoder, sync + frame_of(1, {1, 2}) + sync + frame_of(2, {3}));
  EXPECT_EQ(d.payloads.size(), 2u);
  EXPECT_TRUE(d.errors.empty());
  EXPECT_EQ(decoder.counters().discarded_bytes, 0u);
}

TEST(ProtocolFrame, EverySingleBitFlipIsRejectedAndTheNextFrameSurvives) {
  const auto good = frame_of(7, {0x10, 0x7E, 0x00, 0xFF, 0x42, 0x7E});
  const auto next = frame_of(8, {0xAA});
  for (size_t bit = 0; bit < good.size() * 8; ++bit) {
    auto bad = good;
    bad[bit / 8] = static_cast<uint8_t>(bad[bit / 8] ^ (1u << (bit % 8)));
    FrameDecoder decoder;
    // Enough good frames after it that even a flipped length byte (up to
    // 120) runs out inside them; a sync byte in front, as a sender puts one
    // after trouble.
    std::vector<uint8_t> stream = bad + std::vector<uint8_t>{kSync};
    for (int i = 0; i < 25; ++i) stream = stream + next;
    const Decoded d = feed(decoder, stream);
    ASSERT_FALSE(d.errors.empty()) << "bit " << bit;
    for (const auto& p : d.payloads) EXPECT_EQ(p, std::vector<uint8_t>{0xAA}) << "bit " << bit;
    EXPECT_GE(d.payloads.size(), 1u) << "bit " << bit;
  }
}

TEST(ProtocolFrame, TruncatedFrameDoesNotHideTheFramesBehindIt) {
  const auto long_frame = frame_of(1, std::vector<uint8_t>(40, 0x33));
  const std::vector<uint8_t> cut(long_frame.begin(), long_frame.begin() + 12);
  FrameDecoder decoder;
  // The cut is noticed only once the claimed 45 bytes have arrived; the
  // rescan then finds the frames those bytes hold.
  auto stream = cut + std::vector<uint8_t>{kSync} + frame_of(2, {9}) + frame_of(3, {8});
  EXPECT_TRUE(feed(decoder, stream).seqs.empty());
  stream = std::vector<uint8_t>(20, kSync) + frame_of(4, {7});
  const Decoded later = feed(decoder, stream);
  EXPECT_EQ(later.seqs, (std::vector<uint8_t>{2, 3, 4}));
  // The sync filler put a 0x7E where the cut frame's sync belonged: it
  // fails on its CRC, and the rescan still recovers what followed the cut.
  EXPECT_EQ(later.errors, std::vector<FrameError>{FrameError::kBadCrc});
}

TEST(ProtocolFrame, ExpireDropsAPartialFrameSoTheNextOneIsSeenAtOnce) {
  // A corrupted length byte (claims 110) followed by silence: without
  // expire() the decoder would swallow the next frames as its body.
  FrameDecoder decoder;
  const auto good = frame_of(5, {1, 2, 3});
  std::vector<uint8_t> corrupted = good;
  corrupted[0] = 110;
  EXPECT_TRUE(feed(decoder, corrupted).seqs.empty());
  EXPECT_EQ(decoder.buffered(), good.size());
  EXPECT_EQ(decoder.expire(), FrameDecoder::Result::kError);
  EXPECT_EQ(decoder.error(), FrameError::kTruncated);
  EXPECT_EQ(decoder.buffered(), 0u);
  EXPECT_EQ(decoder.counters().truncated, 1u);
  EXPECT_EQ(decoder.counters().discarded_bytes, good.size());
  EXPECT_EQ(feed(decoder, frame_of(6, {4})).seqs, std::vector<uint8_t>{6});
  // Nothing buffered (and after a good frame): nothing to expire.
  EXPECT_EQ(decoder.expire(), FrameDecoder::Result::kNeedMore);
  EXPECT_EQ(decoder.counters().truncated, 1u);
}

TEST(ProtocolFrame, BadLengthBytesAreSkippedUpToTheNextSync) {
  FrameDecoder decoder;
  const Decoded d = feed(decoder, std::vector<uint8_t>{0x00, 0x01, 0xFF, kMaxFrameBytes + 1, kSync} + frame_of(4, {}));
  EXPECT_EQ(d.seqs, std::vector<uint8_t>{4});
  EXPECT_EQ(d.errors, std::vector<FrameError>{FrameError::kBadLength});
  EXPECT_EQ(decoder.counters().discarded_bytes, 4u);
}

TEST(ProtocolFrame, BadCrcIsCountedAndTheNextFrameDecodes) {
  auto bad = frame_of(1, {1, 2, 3});
  bad[3] ^= 0x40;
  FrameDecoder decoder;
  const Decoded d = feed(decoder, bad + frame_of(2, {4}));
  EXPECT_EQ(d.seqs, std::vector<uint8_t>{2});
  EXPECT_EQ(d.errors, std::vector<FrameError>{FrameError::kBadCrc});
  EXPECT_EQ(decoder.counters().bad_crc, 1u);
}

TEST(ProtocolFrame, ResetDropsAPartialFrame) {
  const auto frame = frame_of(1, {1, 2, 3});
  FrameDecoder decoder;
  feed(decoder, std::vector<uint8_t>(frame.begin(), frame.begin() + 4));
  decoder.reset();
  const Decoded d = feed(decoder, frame);
  EXPECT_EQ(d.payloads.size(), 1u);
  EXPECT_TRUE(d.errors.empty());
}

TEST(ProtocolFrame, FrameViewStaysValidUntilTheNextPush) {
  FrameDecoder decoder;
  const auto frame = frame_of(9, {5, 6, 7});
  FrameDecoder::Result last = FrameDecoder::Result::kNeedMore;
  for (uint8_t byte : frame) last = decoder.push(byte);
  ASSERT_EQ(last, FrameDecoder::Result::kFrame);
  EXPECT_EQ(decoder.poll(), FrameDecoder::Result::kNeedMore);
  // poll() after the frame dropped it from the buffer; the next frame is
  // decoded cleanly on top.
  const Decoded d = feed(decoder, frame_of(10, {1}));
  EXPECT_EQ(d.seqs, std::vector<uint8_t>{10});
}

TEST(ProtocolFrame, CountersAccountForEveryByteOfGarbage) {
  FrameDecoder decoder;
  std::vector<uint8_t> garbage;
  for (int i = 0; i < 200; ++i) garbage.push_back(static_cast<uint8_t>((i * 37) & 0xFF));
  const Decoded d = feed(decoder, garbage + std::vector<uint8_t>{kSync} + frame_of(1, {1}));
  EXPECT_EQ(decoder.counters().frames, d.payloads.size());
  EXPECT_EQ(decoder.counters().errors(), d.errors.size());
  ASSERT_FALSE(d.seqs.empty());
  EXPECT_EQ(d.seqs.back(), 1);
}

}  // namespace
}  // namespace rehap::protocol
