"""Checksums used on the wire (device/PROTOCOL.md §2.2, §4.2, §6).

- :func:`crc16` guards every frame: Klipper's ``crc16_ccitt()``, catalogued
  as CRC-16/MCRF4XX (polynomial 0x1021 reflected, initial value 0xFFFF, no
  final XOR; check value for ``b"123456789"`` is 0x6F91). The frame carries
  it low byte first.
- :func:`crc32` guards a configuration's content (``configure.config_crc``):
  the zlib / IEEE CRC-32 (check value 0xCBF43926).
- :func:`fnv1a32` hashes the canonical protocol description into the
  protocol hash (``identity.py``).

These are the same functions as ``device/core/protocol/checksum.hpp``; the
shared vectors hold check values for all three.
"""

from __future__ import annotations

import binascii
import zlib

__all__ = ["crc16", "crc16_bitwise", "crc16_ok", "crc32", "fnv1a32"]

# CRC-16/MCRF4XX is the reflected twin of CRC-16/XMODEM, which the standard
# library computes in C (binascii.crc_hqx). Reflecting every input byte and
# then the result turns one into the other, which is about fifty times
# faster than the bitwise loop below at a 100 Hz report rate's frame sizes.
# So a frame's CRC field with its bytes reflected is XMODEM's CRC of the
# reflected frame, big-endian: why crc16_ok's residue test works there too.
_REFLECT_BYTE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/MCRF4XX of ``data``, as the frame's CRC field holds it."""
    if isinstance(data, memoryview):  # the one of the three without translate()
        data = data.tobytes()
    crc = binascii.crc_hqx(data.translate(_REFLECT_BYTE), 0xFFFF)
    return (_REFLECT_BYTE[crc & 0xFF] << 8) | _REFLECT_BYTE[crc >> 8]


def crc16_ok(data: bytes | bytearray | memoryview) -> bool:
    """Whether ``data`` ends in the CRC-16 of what comes before it (low
    byte first), as a frame without its sync byte does. The CRC of a
    message followed by its own CRC is 0 (no final XOR), so this is one
    pass without splitting the frame or reflecting the result."""
    if isinstance(data, memoryview):
        data = data.tobytes()
    return binascii.crc_hqx(data.translate(_REFLECT_BYTE), 0xFFFF) == 0


def crc16_bitwise(data: bytes | bytearray | memoryview) -> int:
    """The same CRC written as PROTOCOL.md §2.2 states it; kept as the
    plain definition that the fast one is tested against."""
    crc = 0xFFFF
    for byte in bytes(data):
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


def crc32(data: bytes | bytearray | memoryview) -> int:
    """zlib / IEEE CRC-32 of ``data``."""
    return zlib.crc32(data) & 0xFFFFFFFF


_FNV_OFFSET_BASIS = 2166136261
_FNV_PRIME = 16777619


def fnv1a32(data: bytes | bytearray | memoryview) -> int:
    """32-bit FNV-1a of ``data`` (offset basis 2166136261, prime 16777619)."""
    h = _FNV_OFFSET_BASIS
    for byte in bytes(data):
        h = ((h ^ byte) * _FNV_PRIME) & 0xFFFFFFFF
    return h
