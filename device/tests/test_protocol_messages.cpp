// Message codec behaviour beyond the vectors: sizes the spec promises,
// configure's own CRC, refusal paths, and the direction rules.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "protocol/messages.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {
namespace {

TEST(ProtocolMessages, PayloadSizesAreTheOnesInProtocolMd) {
  EXPECT_EQ(payload_size<IdentifyRequest>(), 5u);
  EXPECT_EQ(payload_size<SetPosition>(), 9u);
  EXPECT_EQ(payload_size<PositionSet>(), 25u);
  EXPECT_EQ(payload_size<HostHeartbeat>(), 5u);
  EXPECT_EQ(payload_size<SetReportRate>(), 3u);
  EXPECT_EQ(payload_size<Configure>(), 42u);
  EXPECT_EQ(payload_size<QueueSegment>(), 25u);
  EXPECT_EQ(payload_size<Estop>(), 1u);
  EXPECT_EQ(payload_size<ClearFault>(), 3u);
  EXPECT_EQ(payload_size<Unlock>(), 5u);
  EXPECT_EQ(payload_size<Ack>(), 1u);
  EXPECT_EQ(payload_size<Nak>(), 2u);
  EXPECT_EQ(payload_size<IdentifyResponse>(), 49u);
  EXPECT_EQ(payload_size<DeviceHeartbeat>(), 11u);
  EXPECT_EQ(payload_size<StateReport>(), 90u);
  EXPECT_EQ(payload_size<FaultRaised>(), 19u);
  EXPECT_EQ(payload_size<ResistanceDetected>(), 18u);
  EXPECT_EQ(payload_size<SegmentCompleted>(), 13u);
  EXPECT_EQ(payload_size<HoldReached>(), 17u);
  EXPECT_EQ(payload_size<CommandRejected>(), 15u);
  for_each_message([](auto* tag) {
    using M = std::remove_pointer_t<decltype(tag)>;
    EXPECT_LE(payload_size<M>(), kMaxPayloadBytes) << M::kName;
  });
}

TEST(ProtocolMessages, DirectionFollowsTheHighBitOfTheType) {
  for_each_message([](auto* tag) {
    using M = std::remove_pointer_t<decltype(tag)>;
    const uint8_t type = static_cast<uint8_t>(M::kType);
    bool host_to_device = false;
    for_each_message(
        [&](auto* h) {
          using H = std::remove_pointer_t<decltype(h)>;
          if (H::kType == M::kType) host_to_device = true;
        },
        HostToDeviceMessages{});
    EXPECT_EQ(is_device_to_host(type), !host_to_device) << M::kName;
  });
  EXPECT_TRUE(is_stop_command(0x10));
  EXPECT_TRUE(is_stop_command(0x11));
  EXPECT_TRUE(is_stop_command(0x15));
  EXPECT_FALSE(is_stop_command(0x12));  // resume starts motion
  EXPECT_FALSE(is_stop_command(0x16));  // unlock allows it
}

Configure sample_configure() {
  Configure c;
  c.femur = {-10.0f, 95.0f, 10.0f};
  c.tibia = {0.0f, 110.0f, 8.0f};
  c.controller = Controller::kPaper;
  c.patient_height_m = 1.75f;
  c.patient_weight_kg = 75.0f;
  c.resistance_sensitivity = 0.5f;
  seal_configure(c);
  return c;
}

TEST(ProtocolMessages, ConfigureCrcCoversEveryOtherField) {
  const Configure sealed = sample_configure();
  EXPECT_TRUE(configure_crc_ok(sealed));
  EXPECT_NE(sealed.config_crc, 0u);
  Configure changed = sealed;
  changed.tibia.max_speed_deg_s = 8.5f;
  EXPECT_FALSE(configure_crc_ok(changed));
  changed = sealed;
  changed.controller = Controller::kRehap;
  EXPECT_FALSE(configure_crc_ok(changed));
  // It survives the wire.
  uint8_t payload[kMaxPayloadBytes];
  const size_t n = encode_payload(sealed, payload, sizeof payload);
  Configure decoded;
  ASSERT_TRUE(decode_payload(payload, n, decoded));
  EXPECT_TRUE(configure_crc_ok(decoded));
}

TEST(ProtocolMessages, EncodeRefusesABufferTooSmall) {
  StateReport report;
  uint8_t out[kMaxPayloadBytes];
  EXPECT_EQ(encode_payload(report, out, payload_size<StateReport>() - 1), 0u);
  EXPECT_EQ(encode_payload(report, nullptr, sizeof out), 0u);
  uint8_t frame[kMaxFrameBytes];
  EXPECT_EQ(encode_frame_for(0, report, frame, payload_size<StateReport>() + 4), 0u);
  EXPECT_EQ(encode_frame_for(0, report, frame, sizeof frame), payload_size<StateReport>() + 5);
}

TEST(ProtocolMessages, FailedDecodeLeavesTheOutputUntouched) {
  QueueSegment out;
  out.segment_id = 99;
  const uint8_t wrong_type[25] = {0x04};
  EXPECT_FALSE(decode_payload(wrong_type, sizeof wrong_type, out));
  const uint8_t short_payload[24] = {0x05};
  EXPECT_FALSE(decode_payload(short_payload, sizeof short_payload, out));
  EXPECT_FALSE(decode_payload(nullptr, 25, out));
  EXPECT_EQ(out.segment_id, 99u);
}

TEST(ProtocolMessages, CommandsRefuseNonFiniteFloatsReportsCarryThem) {
  QueueSegment segment;
  segment.segment_id = 1;
  segment.femur_end_deg = std::numeric_limits<float>::quiet_NaN();
  uint8_t payload[kMaxPayloadBytes];
  size_t n = encode_payload(segment, payload, sizeof payload);
  QueueSegment decoded_segment;
  EXPECT_FALSE(decode_payload(payload, n, decoded_segment));
  segment.femur_end_deg = -std::numeric_limits<float>::infinity();
  n = encode_payload(segment, payload, sizeof payload);
  EXPECT_FALSE(decode_payload(payload, n, decoded_segment));

  StateReport report;
  report.tibia.velocity_deg_s = std::numeric_limits<float>::infinity();
  n = encode_payload(report, payload, sizeof payload);
  StateReport decoded_report;
  ASSERT_TRUE(decode_payload(payload, n, decoded_report));
  EXPECT_TRUE(std::isinf(decoded_report.tibia.velocity_deg_s));
}

TEST(ProtocolMessages, DispatchCommandIgnoresDeviceToHostTypes) {
  uint8_t payload[kMaxPayloadBytes];
  const size_t n = encode_payload(StateReport{}, payload, sizeof payload);
  int calls = 0;
  EXPECT_EQ(dispatch_command(payload, n, [&](const auto&) { ++calls; }), DecodeStatus::kUnknownType);
  EXPECT_EQ(dispatch(payload, n, [&](const auto&) { ++calls; }), DecodeStatus::kOk);
  EXPECT_EQ(calls, 1);
  const uint8_t hold[] = {0x11};
  EXPECT_EQ(dispatch_command(hold, 1, [&](const auto& m) {
              using M = std::decay_t<decltype(m)>;
              EXPECT_TRUE((std::is_same<M, Hold>::value));
            }),
            DecodeStatus::kOk);
  EXPECT_EQ(dispatch_command(hold, 0, [&](const auto&) {}), DecodeStatus::kEmpty);
}

TEST(ProtocolMessages, FirmwareVersionMustBeTerminatedPrintableText) {
  IdentifyResponse r;
  std::strcpy(r.firmware_version, "rehap-fw 1.2.3");
  uint8_t payload[kMaxPayloadBytes];
  size_t n = encode_payload(r, payload, sizeof payload);
  IdentifyResponse back;
  ASSERT_TRUE(decode_payload(payload, n, back));
  EXPECT_STREQ(back.firmware_version, "rehap-fw 1.2.3");
  std::memset(r.firmware_version, 'a', sizeof r.firmware_version);
  n = encode_payload(r, payload, sizeof payload);
  EXPECT_FALSE(decode_payload(payload, n, back));
}

TEST(ProtocolMessages, ProtocolHashIsStableWithinABuild) {
  EXPECT_EQ(protocol_hash(), protocol_hash());
  EXPECT_NE(protocol_hash(), 0u);
}

}  // namespace
}  // namespace rehap::protocol
