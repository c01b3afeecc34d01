// Checksums used on the wire (device/PROTOCOL.md §2, §5, §6).
//
//   crc16_ccitt  guards every frame. It is Klipper's crc16_ccitt()
//                (poly 0x1021 reflected, init 0xFFFF, no final xor; the
//                catalogue name is CRC-16/MCRF4XX, check "123456789" =
//                0x6F91). Rehap sends it little-endian like every other
//                number; Klipper sends it high byte first.
//   crc32        guards a configuration's content (Configure.config_crc).
//                It is the zlib / IEEE 802.3 CRC-32 (check 0xCBF43926), so a
//                host can compute it with zlib.crc32 or binascii.crc32.
//   fnv1a32      hashes the canonical description of all message layouts
//                into the protocol hash reported by identify.
//
// All three are bitwise (no tables): a frame is at most 120 bytes, and the
// 1 KiB a table would cost is worth more elsewhere on the Due.
#pragma once

#include <cstddef>
#include <cstdint>

namespace rehap::protocol {

constexpr uint16_t kCrc16Init = 0xFFFFu;

// Continues a CRC-16 over `length` more bytes; start with kCrc16Init.
uint16_t crc16_ccitt_update(uint16_t crc, const uint8_t* data, size_t length);
inline uint16_t crc16_ccitt(const uint8_t* data, size_t length) {
  return crc16_ccitt_update(kCrc16Init, data, length);
}

uint32_t crc32(const uint8_t* data, size_t length);

constexpr uint32_t kFnv1a32Init = 2166136261u;
constexpr uint32_t fnv1a32_update(uint32_t hash, uint8_t byte) {
  return (hash ^ byte) * 16777619u;
}

}  // namespace rehap::protocol
