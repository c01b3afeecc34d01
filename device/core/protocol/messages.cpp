#include "protocol/messages.hpp"

#include "protocol/checksum.hpp"
#include "protocol/reliable.hpp"

namespace rehap::protocol {

namespace {

// Receives the canonical description one character at a time: copies what
// fits into the caller's buffer and hashes all of it.
class DescriptionSink {
 public:
  DescriptionSink(char* out, size_t capacity) : out_(out), capacity_(capacity) {}
  void put(char c) {
    if (out_ != nullptr && length_ + 1 < capacity_) out_[length_] = c;
    hash_ = fnv1a32_update(hash_, static_cast<uint8_t>(c));
    ++length_;
  }
  void put(const char* text) {
    while (*text != '\0') put(*text++);
  }
  void put_decimal(size_t value) {
    char digits[20];
    size_t n = 0;
    do {
      digits[n++] = static_cast<char>('0' + value % 10);
      value /= 10;
    } while (value != 0);
    while (n > 0) put(digits[--n]);
  }
  void put_hex_byte(uint8_t value) {
    const char* hex = "0123456789abcdef";
    put(hex[value >> 4]);
    put(hex[value & 0x0Fu]);
  }
  void finish() {
    if (out_ != nullptr && capacity_ > 0) {
      out_[length_ < capacity_ ? length_ : capacity_ - 1] = '\0';
    }
  }
  size_t length() const { return length_; }
  uint32_t hash() const { return hash_; }

 private:
  char* out_;
  size_t capacity_;
  size_t length_ = 0;
  uint32_t hash_ = kFnv1a32Init;
};

// Field visitor: " name:type" for each field.
struct Describer {
  DescriptionSink& sink;
  template <class T>
  void operator()(const char* name, const T&) {
    sink.put(' ');
    sink.put(name);
    sink.put(':');
    if constexpr (std::is_array<T>::value) {
      sink.put('c');
      sink.put_decimal(sizeof(T));
    } else if constexpr (std::is_enum<T>::value) {
      sink.put("u8");
    } else {
      sink.put(wire::TypeCode<T>::kCode);
    }
  }
};

DescriptionSink describe(char* out, size_t capacity) {
  DescriptionSink sink(out, capacity);
  sink.put("rehap-protocol max_frame_bytes=");
  sink.put_decimal(kMaxFrameBytes);
  sink.put(" window_frames=");
  sink.put_decimal(kWindowFrames);
  sink.put(" crc16=mcrf4xx-le sync=7e\n");
  for_each_message([&sink](auto* tag) {
    using Message = std::remove_pointer_t<decltype(tag)>;
    sink.put_hex_byte(static_cast<uint8_t>(Message::kType));
    sink.put(' ');
    sink.put(Message::kName);
    const Message message{};
    Describer describer{sink};
    Message::fields(message, describer);
    sink.put('\n');
  });
  sink.finish();
  return sink;
}

// Type ids strictly increasing along AllMessages: the description's order
// is then the type-id order, with no duplicates.
template <class... M>
constexpr bool ids_increasing(MessageList<M...>) {
  const uint8_t ids[] = {static_cast<uint8_t>(M::kType)...};
  for (size_t i = 1; i < sizeof...(M); ++i) {
    if (ids[i] <= ids[i - 1]) return false;
  }
  return sizeof...(M) == kMessageCount;
}
static_assert(ids_increasing(AllMessages{}), "AllMessages must list every message once, by type id");

}  // namespace

size_t protocol_description(char* out, size_t capacity) { return describe(out, capacity).length(); }

uint32_t protocol_hash() { return describe(nullptr, 0).hash(); }

uint32_t configure_content_crc(const Configure& configure) {
  uint8_t payload[payload_size<Configure>()];
  encode_payload(configure, payload, sizeof payload);
  return crc32(payload, sizeof payload - sizeof configure.config_crc);
}

void seal_configure(Configure& configure) { configure.config_crc = configure_content_crc(configure); }

}  // namespace rehap::protocol
