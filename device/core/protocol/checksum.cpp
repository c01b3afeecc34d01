#include "protocol/checksum.hpp"

namespace rehap::protocol {

uint16_t crc16_ccitt_update(uint16_t crc, const uint8_t* data, size_t length) {
  // Klipper's formulation: one byte folded in with shifts only, no loop
  // over bits. Every intermediate is kept in uint16_t/uint8_t on purpose so
  // the arithmetic is the same on the Cortex-M3 and the host.
  for (size_t i = 0; i < length; ++i) {
    uint8_t x = static_cast<uint8_t>(data[i] ^ static_cast<uint8_t>(crc & 0xFFu));
    x = static_cast<uint8_t>(x ^ static_cast<uint8_t>(x << 4));
    crc = static_cast<uint16_t>((static_cast<uint16_t>(x) << 8) ^ (crc >> 8) ^ (x >> 4) ^
                                (static_cast<uint16_t>(x) << 3));
  }
  return crc;
}

uint32_t crc32(const uint8_t* data, size_t length) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < length; ++i) {
    crc ^= data[i];
    for (int bit = 0; bit < 8; ++bit) {
      // Branch-free: the mask is all ones when the low bit is set.
      const uint32_t mask = 0u - (crc & 1u);
      crc = (crc >> 1) ^ (0xEDB88320u & mask);
    }
  }
  return ~crc;
}

}  // namespace rehap::protocol
