// The message codec (device/PROTOCOL.md §3, §4, §6): payload encode/decode
// for every message in message_types.hpp, dispatch by type byte, the
// configure CRC and the protocol hash. One message per frame: the first
// payload byte is the message type, the rest are the fields in the order
// `fields()` lists them, with no padding.
//
// Usage, device side:
//
//   StateReport report{...};
//   uint8_t frame[kMaxFrameBytes];
//   size_t n = encode_frame_for(receiver.next_expected_seq(), report, frame, sizeof frame);
//   // (DeviceLink::send does exactly this.)
//
//   dispatch_command(payload, length, [&](const auto& command) { handle(command); });
//
// Decoding checks the type byte, the exact length, enum ranges, text
// padding and (for host -> device messages) that floats are finite. It
// does not check meaning (limits, states): that is core/device's and
// core/safety's job, and they reject with CommandRejected.
#pragma once

#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "protocol/frame.hpp"
#include "protocol/message_types.hpp"
#include "protocol/wire.hpp"

namespace rehap::protocol {

// Payload bytes of M, type byte included. A compile-time constant.
template <class M>
constexpr size_t payload_size() {
  M m{};
  wire::SizeCounter counter;
  M::fields(m, counter);
  return 1 + counter.bytes;
}

// Writes M's payload into `out`. Returns payload_size<M>(), or 0 if
// `capacity` is smaller.
template <class M>
size_t encode_payload(const M& message, uint8_t* out, size_t capacity) {
  static_assert(payload_size<M>() <= kMaxPayloadBytes, "message does not fit a frame");
  if (out == nullptr || capacity < payload_size<M>()) return 0;
  out[0] = static_cast<uint8_t>(M::kType);
  wire::Writer writer(out + 1);
  M::fields(message, writer);
  return payload_size<M>();
}

// Payload plus framing in one step. Returns the frame length or 0.
template <class M>
size_t encode_frame_for(uint8_t seq, const M& message, uint8_t* out, size_t capacity) {
  uint8_t payload[payload_size<M>()];
  encode_payload(message, payload, sizeof payload);
  return encode_frame(seq, payload, sizeof payload, out, capacity);
}

// Decodes a payload known to hold M. False, with `out` untouched, if the
// type byte, the length or any field value is wrong.
template <class M>
bool decode_payload(const uint8_t* payload, size_t length, M& out) {
  if (payload == nullptr || length != payload_size<M>()) return false;
  if (payload[0] != static_cast<uint8_t>(M::kType)) return false;
  M decoded{};
  wire::Reader reader(payload + 1, !is_device_to_host(payload[0]));
  M::fields(decoded, reader);
  if (!reader.ok()) return false;
  out = decoded;
  return true;
}

enum class DecodeStatus : uint8_t {
  kOk = 0,
  kEmpty = 1,        // no type byte at all
  kUnknownType = 2,  // no message has this type
  kMalformed = 3,    // known type, wrong length or illegal field value
};

// Decodes whichever message the type byte names and calls handler(message)
// with it (a generic lambda or an overload set). The handler is called only
// on kOk.
template <class Handler, class... M>
DecodeStatus dispatch_in(const uint8_t* payload, size_t length, Handler&& handler,
                         MessageList<M...>) {
  if (payload == nullptr || length == 0) return DecodeStatus::kEmpty;
  DecodeStatus status = DecodeStatus::kUnknownType;
  auto try_one = [&](auto* tag) {
    using Message = std::remove_pointer_t<decltype(tag)>;
    if (payload[0] != static_cast<uint8_t>(Message::kType)) return;
    Message message{};
    if (decode_payload(payload, length, message)) {
      status = DecodeStatus::kOk;
      handler(static_cast<const Message&>(message));
    } else {
      status = DecodeStatus::kMalformed;
    }
  };
  (try_one(static_cast<M*>(nullptr)), ...);
  return status;
}
template <class Handler>
DecodeStatus dispatch(const uint8_t* payload, size_t length, Handler&& handler) {
  return dispatch_in(payload, length, handler, AllMessages{});
}

// dispatch() restricted to host -> device messages: a device -> host type
// arriving at the device is kUnknownType, so the handler only needs
// overloads for the twelve commands.
template <class Handler>
DecodeStatus dispatch_command(const uint8_t* payload, size_t length, Handler&& handler) {
  return dispatch_in(payload, length, handler, HostToDeviceMessages{});
}

// The type byte of a payload, or 0 when it is empty. 0 is no message.
inline uint8_t payload_type(const uint8_t* payload, size_t length) {
  return (payload != nullptr && length > 0) ? payload[0] : 0;
}

// Configure's own CRC: CRC-32 of its payload bytes before config_crc.
uint32_t configure_content_crc(const Configure& configure);
// Sets config_crc from the content; call after filling every other field.
void seal_configure(Configure& configure);
inline bool configure_crc_ok(const Configure& configure) {
  return configure.config_crc == configure_content_crc(configure);
}

// ---------------------------------------------------------------------------
// Protocol identity (PROTOCOL.md §6)

// Writes the canonical description of the frame parameters and every
// message layout (NUL-terminated if it fits). Returns its full length, so
// a call with capacity 0 sizes the buffer.
size_t protocol_description(char* out, size_t capacity);
// FNV-1a 32 of the canonical description. Reported by identify; the host
// computes the same from its own tables and refuses to run on a mismatch.
uint32_t protocol_hash();

}  // namespace rehap::protocol
