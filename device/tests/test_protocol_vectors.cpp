// The C++ codec against device/vectors/protocol.json, the vectors the Python
// generator (device/vectors/make_protocol_vectors.py) derived from
// PROTOCOL.md on its own. One test per vector case, named after it.
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "protocol/checksum.hpp"
#include "protocol/frame.hpp"
#include "protocol/messages.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {
namespace {

using nlohmann::json;

const json& vectors() {
  static const json loaded = [] {
    std::ifstream in(std::string(REHAP_REPO_ROOT) + "/device/vectors/protocol.json");
    return json::parse(in);
  }();
  return loaded;
}

// Test parameters are the case names (short, readable in ctest output);
// each test looks its vector up again.
std::vector<std::string> case_names(const char* section) {
  std::vector<std::string> out;
  for (const auto& item : vectors().at(section)) {
    out.push_back(item.contains("case") ? item["case"].get<std::string>() : item["script"].get<std::string>());
  }
  return out;
}

const json& find_case(const char* section, const std::string& name) {
  for (const auto& item : vectors().at(section)) {
    if (item.value("case", item.value("script", std::string())) == name) return item;
  }
  static const json none;
  ADD_FAILURE() << "no vector " << name;
  return none;
}

std::vector<uint8_t> from_hex(const std::string& hex) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
  }
  return out;
}

std::string to_hex(const uint8_t* data, size_t length) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < length; ++i) {
    out += digits[data[i] >> 4];
    out += digits[data[i] & 0x0F];
  }
  return out;
}

uint32_t float_bits(float value) {
  uint32_t bits = 0;
  std::memcpy(&bits, &value, sizeof bits);
  return bits;
}

// Fills a message struct from the vector's "fields", counting what it used
// so a field the C++ layout lacks (or has extra) shows up.
struct FromJson {
  const json& fields;
  size_t used = 0;
  template <class T>
  void operator()(const char* name, T& value) {
    ++used;
    const json& j = fields.at(name);
    if constexpr (std::is_array<T>::value) {
      const std::string text = j.get<std::string>();
      std::memset(value, 0, sizeof value);
      std::memcpy(value, text.data(), std::min(text.size(), sizeof value));
    } else if constexpr (std::is_enum<T>::value) {
      value = static_cast<T>(j.get<uint8_t>());
    } else if constexpr (std::is_same<T, float>::value) {
      value = static_cast<float>(j.get<double>());
    } else {
      value = j.get<T>();
    }
  }
};

// Checks every decoded field against the vector, floats bit for bit.
struct ExpectFields {
  const json& fields;
  template <class T>
  void operator()(const char* name, const T& value) {
    SCOPED_TRACE(name);
    const json& j = fields.at(name);
    if constexpr (std::is_array<T>::value) {
      EXPECT_EQ(std::string(value), j.get<std::string>());
    } else if constexpr (std::is_enum<T>::value) {
      EXPECT_EQ(static_cast<unsigned>(value), j.get<unsigned>());
    } else if constexpr (std::is_same<T, float>::value) {
      EXPECT_EQ(float_bits(value), float_bits(static_cast<float>(j.get<double>())));
    } else {
      EXPECT_EQ(value, j.get<T>());
    }
  }
};

std::string case_name(const testing::TestParamInfo<std::string>& info) { return info.param; }

// ---------------------------------------------------------------------------

TEST(ProtocolVectors, FrameConstantsMatchTheSpec) {
  const json& p = vectors().at("protocol");
  EXPECT_EQ(p.at("max_frame_bytes").get<size_t>(), kMaxFrameBytes);
  EXPECT_EQ(p.at("max_payload_bytes").get<size_t>(), kMaxPayloadBytes);
  EXPECT_EQ(p.at("window_frames").get<size_t>(), kWindowFrames);
  EXPECT_EQ(p.at("sync").get<unsigned>(), kSync);
}

TEST(ProtocolVectors, DescriptionAndHashMatchThePythonTables) {
  const json& p = vectors().at("protocol");
  const size_t length = protocol_description(nullptr, 0);
  std::string text(length + 1, '\0');
  ASSERT_EQ(protocol_description(text.data(), text.size()), length);
  text.resize(length);
  EXPECT_EQ(text, p.at("description").get<std::string>());
  EXPECT_EQ(protocol_hash(), p.at("hash").get<uint32_t>());
}

TEST(ProtocolVectors, DescriptionIsTruncatedSafelyWhenTheBufferIsSmall) {
  char small[8];
  const size_t length = protocol_description(small, sizeof small);
  EXPECT_GT(length, sizeof small);
  EXPECT_EQ(std::strlen(small), sizeof small - 1);
}

TEST(ProtocolVectors, Checksums) {
  for (const auto& v : vectors().at("checksums").at("crc16")) {
    const auto data = from_hex(v.at("data_hex"));
    EXPECT_EQ(crc16_ccitt(data.data(), data.size()), v.at("crc").get<uint16_t>()) << v.at("data_hex");
  }
  for (const auto& v : vectors().at("checksums").at("crc32")) {
    const auto data = from_hex(v.at("data_hex"));
    EXPECT_EQ(crc32(data.data(), data.size()), v.at("crc").get<uint32_t>()) << v.at("data_hex");
  }
  for (const auto& v : vectors().at("checksums").at("fnv1a32")) {
    uint32_t hash = kFnv1a32Init;
    for (uint8_t byte : from_hex(v.at("data_hex"))) hash = fnv1a32_update(hash, byte);
    EXPECT_EQ(hash, v.at("hash").get<uint32_t>()) << v.at("data_hex");
  }
}

TEST(ProtocolVectors, EveryMessageTypeHasAVector) {
  size_t covered = 0;
  for_each_message([&](auto* tag) {
    using Message = std::remove_pointer_t<decltype(tag)>;
    bool found = false;
    for (const auto& v : vectors().at("messages")) {
      if (v.at("message") == Message::kName) {
        found = true;
        EXPECT_EQ(v.at("type_id").get<unsigned>(), static_cast<unsigned>(Message::kType)) << Message::kName;
      }
    }
    EXPECT_TRUE(found) << Message::kName;
    covered += found ? 1 : 0;
  });
  EXPECT_EQ(covered, kMessageCount);
}

// ---------------------------------------------------------------------------
class MessageVector : public testing::TestWithParam<std::string> {};

TEST_P(MessageVector, EncodesToTheExactBytesAndDecodesToTheExactFields) {
  const json& v = find_case("messages", GetParam());
  bool matched = false;
  for_each_message([&](auto* tag) {
    using Message = std::remove_pointer_t<decltype(tag)>;
    if (v.at("message") != Message::kName) return;
    matched = true;
    const json& fields = v.at("fields");

    Message message{};
    FromJson reader{fields};
    Message::fields(message, reader);
    EXPECT_EQ(reader.used, fields.size()) << "field count differs from the vector";
    if constexpr (std::is_same<Message, Configure>::value) {
      EXPECT_TRUE(configure_crc_ok(message)) << "the vector's config_crc is its content's CRC-32";
    }

    uint8_t payload[kMaxPayloadBytes];
    const size_t payload_length = encode_payload(message, payload, sizeof payload);
    EXPECT_EQ(to_hex(payload, payload_length), v.at("payload_hex").get<std::string>());

    const uint8_t seq = v.at("seq").get<uint8_t>();
    uint8_t frame[kMaxFrameBytes];
    const size_t frame_length = encode_frame_for(seq, message, frame, sizeof frame);
    EXPECT_EQ(to_hex(frame, frame_length), v.at("frame_hex").get<std::string>());

    // Decode the vector's bytes (not ours) through the streaming decoder.
    const auto wire = from_hex(v.at("frame_hex"));
    FrameDecoder decoder;
    size_t frames = 0;
    for (uint8_t byte : wire) {
      for (auto r = decoder.push(byte); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
        ASSERT_EQ(r, FrameDecoder::Result::kFrame);
        ++frames;
        const FrameView view = decoder.frame();
        EXPECT_EQ(view.seq, seq);
        Message decoded{};
        ASSERT_TRUE(decode_payload(view.payload, view.payload_length, decoded));
        ExpectFields expect{fields};
        Message::fields(static_cast<const Message&>(decoded), expect);
        int dispatched = 0;
        EXPECT_EQ(dispatch(view.payload, view.payload_length,
                           [&](const auto& m) {
                             using Got = std::decay_t<decltype(m)>;
                             dispatched += std::is_same<Got, Message>::value ? 1 : 100;
                           }),
                  DecodeStatus::kOk);
        EXPECT_EQ(dispatched, 1);
      }
    }
    EXPECT_EQ(frames, 1u);
  });
  EXPECT_TRUE(matched) << "no C++ message named " << v.at("message");
}

INSTANTIATE_TEST_SUITE_P(Protocol, MessageVector, testing::ValuesIn(case_names("messages")), case_name);

// ---------------------------------------------------------------------------
class PayloadVector : public testing::TestWithParam<std::string> {};

TEST_P(PayloadVector, DecodeStatusIsAsSpecified) {
  const json& v = find_case("payloads", GetParam());
  const auto payload = from_hex(v.at("payload_hex"));
  const std::string expect = v.at("expect");
  int calls = 0;
  const DecodeStatus status = dispatch(payload.empty() ? nullptr : payload.data(), payload.size(),
                                       [&](const auto&) { ++calls; });
  const char* names[] = {"ok", "empty", "unknown_type", "malformed"};
  EXPECT_EQ(names[static_cast<int>(status)], expect);
  EXPECT_EQ(calls, expect == "ok" ? 1 : 0);
}

INSTANTIATE_TEST_SUITE_P(Protocol, PayloadVector, testing::ValuesIn(case_names("payloads")), case_name);

// ---------------------------------------------------------------------------
class StreamVector : public testing::TestWithParam<std::string> {};

TEST_P(StreamVector, DecoderFindsTheSameFramesAndErrors) {
  const json& v = find_case("streams", GetParam());
  const auto stream = from_hex(v.at("stream_hex"));
  FrameDecoder decoder;
  json frames = json::array();
  json errors = json::array();
  const char* error_names[] = {"none", "bad_length", "missing_sync", "bad_crc"};
  for (size_t at = 0; at < stream.size(); ++at) {
    for (auto r = decoder.push(stream[at]); r != FrameDecoder::Result::kNeedMore; r = decoder.poll()) {
      if (r == FrameDecoder::Result::kFrame) {
        const FrameView f = decoder.frame();
        frames.push_back({{"at", at}, {"seq", f.seq}, {"payload_hex", to_hex(f.payload, f.payload_length)}});
      } else {
        errors.push_back({{"at", at}, {"error", error_names[static_cast<int>(decoder.error())]}});
      }
    }
  }
  EXPECT_EQ(frames, v.at("frames"));
  EXPECT_EQ(errors, v.at("errors"));
  const json& c = v.at("counters");
  const FrameDecoderCounters& got = decoder.counters();
  EXPECT_EQ(got.frames, c.at("frames").get<uint32_t>());
  EXPECT_EQ(got.bad_length, c.at("bad_length").get<uint32_t>());
  EXPECT_EQ(got.missing_sync, c.at("missing_sync").get<uint32_t>());
  EXPECT_EQ(got.bad_crc, c.at("bad_crc").get<uint32_t>());
  EXPECT_EQ(got.filler_bytes, c.at("filler_bytes").get<uint32_t>());
  EXPECT_EQ(got.discarded_bytes, c.at("discarded_bytes").get<uint32_t>());
  EXPECT_EQ(decoder.buffered(), c.at("buffered").get<size_t>());
  size_t frame_bytes = 0;
  for (const auto& f : frames) frame_bytes += f.at("payload_hex").get<std::string>().size() / 2 + kFrameOverheadBytes;
  EXPECT_EQ(frame_bytes + got.filler_bytes + got.discarded_bytes + decoder.buffered(), stream.size())
      << "every byte is accounted for exactly once";
}

INSTANTIATE_TEST_SUITE_P(Protocol, StreamVector, testing::ValuesIn(case_names("streams")), case_name);

// ---------------------------------------------------------------------------
class ReceiverScript : public testing::TestWithParam<std::string> {};

TEST_P(ReceiverScript, ReceiverDecidesAsSpecified) {
  ReliableReceiver receiver;
  size_t step_index = 0;
  for (const auto& step : find_case("receiver", GetParam()).at("steps")) {
    SCOPED_TRACE("step " + std::to_string(step_index++));
    ReceiveDecision d;
    if (step.contains("bad_frame")) {
      d = receiver.on_bad_frame();
    } else {
      const auto payload = from_hex(step.at("payload_hex"));
      d = receiver.on_frame(FrameView{step.at("seq").get<uint8_t>(), payload.data(), payload.size()});
    }
    const json& e = step.at("expect");
    const char* verdicts[] = {"deliver", "duplicate", "out_of_order", "bad_frame"};
    const char* replies[] = {"none", "ack", "nak"};
    EXPECT_EQ(verdicts[static_cast<int>(d.verdict)], e.at("verdict").get<std::string>());
    EXPECT_EQ(replies[static_cast<int>(d.reply)], e.at("reply").get<std::string>());
    if (d.reply == Reply::kNak) {
      EXPECT_EQ(d.nak_reason == NakReason::kBadFrame ? "bad_frame" : "out_of_order",
                e.at("nak_reason").get<std::string>());
    }
    EXPECT_EQ(d.act_on_stop, e.at("act_on_stop").get<bool>());
    EXPECT_EQ(d.session_restart, e.at("session_restart").get<bool>());
    EXPECT_EQ(d.repeat_identify, e.at("repeat_identify").get<bool>());
    EXPECT_EQ(receiver.next_expected_seq(), e.at("next_expected_seq").get<unsigned>());
  }
}

INSTANTIATE_TEST_SUITE_P(Protocol, ReceiverScript, testing::ValuesIn(case_names("receiver")), case_name);

}  // namespace
}  // namespace rehap::protocol
