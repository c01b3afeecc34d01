// Field-level encoding (device/PROTOCOL.md §3): every field is fixed-size
// and little-endian; floats are IEEE-754 binary32 copied bit for bit; text
// is a fixed char array, printable ASCII padded with NULs, last byte NUL.
//
// Each message struct lists its fields once, in wire order, in a static
// `fields(self, visitor)` function. The visitors below walk that list to
// write, read, size and describe a message, so the layout, the codec and
// the protocol hash can never disagree (message_types.hpp, messages.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace rehap::protocol {

static_assert(sizeof(float) == 4, "floats travel as IEEE-754 binary32");

// Which enum values may appear on the wire. Every enum used in a message
// gets an overload next to its definition.
template <class E>
constexpr bool wire_enum_valid(E value);

namespace wire {

// Adds up the wire size of the fields: for every field type used here the
// wire size is its sizeof (enums are one byte).
struct SizeCounter {
  size_t bytes = 0;
  template <class T>
  constexpr void operator()(const char* /*name*/, const T& /*field*/) {
    static_assert(std::is_enum<T>::value ? sizeof(T) == 1 : true, "enums are one byte");
    bytes += sizeof(T);
  }
};

class Writer {
 public:
  explicit Writer(uint8_t* out) : out_(out) {}
  size_t written() const { return at_; }

  // Each field is stored byte by byte at a position advanced once per
  // field: a state report is ~60 fields every 10 ms, and a call per byte
  // (as -Os compiles a loop of put()) costs several times the stores.
  void operator()(const char*, uint8_t v) { put(v); }
  void operator()(const char*, uint16_t v) {
    uint8_t* p = out_ + at_;
    p[0] = static_cast<uint8_t>(v & 0xFFu);
    p[1] = static_cast<uint8_t>(v >> 8);
    at_ += 2;
  }
  void operator()(const char*, uint32_t v) {
    uint8_t* p = out_ + at_;
    p[0] = static_cast<uint8_t>(v & 0xFFu);
    p[1] = static_cast<uint8_t>((v >> 8) & 0xFFu);
    p[2] = static_cast<uint8_t>((v >> 16) & 0xFFu);
    p[3] = static_cast<uint8_t>(v >> 24);
    at_ += 4;
  }
  void operator()(const char* name, float v) {
    uint32_t bits = 0;
    std::memcpy(&bits, &v, sizeof bits);
    (*this)(name, bits);
  }
  template <size_t N>
  void operator()(const char*, const char (&text)[N]) {
    std::memcpy(out_ + at_, text, N);
    at_ += N;
  }
  template <class E, class = std::enable_if_t<std::is_enum<E>::value>>
  void operator()(const char*, E v) {
    put(static_cast<uint8_t>(v));
  }

 private:
  [[gnu::always_inline]] void put(uint8_t byte) { out_[at_++] = byte; }
  uint8_t* out_;
  size_t at_ = 0;
};

// Reads fields from a buffer whose length the caller has already checked
// against the message's size. It still refuses values that are not legal
// on the wire, so whatever decodes re-encodes to the same bytes.
class Reader {
 public:
  Reader(const uint8_t* in, bool require_finite) : in_(in), require_finite_(require_finite) {}
  bool ok() const { return ok_; }

  void operator()(const char*, uint8_t& v) { v = get(); }
  void operator()(const char*, uint16_t& v) {
    const uint8_t lo = get();
    v = static_cast<uint16_t>(lo | (static_cast<uint16_t>(get()) << 8));
  }
  void operator()(const char*, uint32_t& v) {
    v = 0;
    for (int shift = 0; shift < 32; shift += 8) v |= static_cast<uint32_t>(get()) << shift;
  }
  void operator()(const char* name, float& v) {
    uint32_t bits = 0;
    (*this)(name, bits);
    // Commands must never carry NaN or infinity: a limit or an angle that
    // compares false with everything would slip past every check.
    if (require_finite_ && (bits & 0x7F800000u) == 0x7F800000u) ok_ = false;
    std::memcpy(&v, &bits, sizeof v);
  }
  template <size_t N>
  void operator()(const char*, char (&text)[N]) {
    bool ended = false;
    for (size_t i = 0; i < N; ++i) {
      const uint8_t c = get();
      if (c == 0) {
        ended = true;
      } else if (ended || c < 0x20u || c > 0x7Eu) {
        ok_ = false;  // text after the terminator, or not printable ASCII
      }
      text[i] = static_cast<char>(c);
    }
    if (!ended) ok_ = false;  // the last byte is always NUL
  }
  template <class E, class = std::enable_if_t<std::is_enum<E>::value>>
  void operator()(const char*, E& v) {
    v = static_cast<E>(get());
    if (!wire_enum_valid(v)) ok_ = false;
  }

 private:
  uint8_t get() { return in_[at_++]; }
  const uint8_t* in_;
  size_t at_ = 0;
  bool require_finite_;
  bool ok_ = true;
};

// Wire type codes used in the canonical description (PROTOCOL.md §6).
template <class T>
struct TypeCode;
template <> struct TypeCode<uint8_t> { static constexpr const char* kCode = "u8"; };
template <> struct TypeCode<uint16_t> { static constexpr const char* kCode = "u16"; };
template <> struct TypeCode<uint32_t> { static constexpr const char* kCode = "u32"; };
template <> struct TypeCode<float> { static constexpr const char* kCode = "f32"; };

}  // namespace wire
}  // namespace rehap::protocol
