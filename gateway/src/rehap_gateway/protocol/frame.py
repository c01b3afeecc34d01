"""Frames: how one message travels as bytes (device/PROTOCOL.md §2).

::

    <len:u8> <seq:u8> <payload: len-5 bytes> <crc16: u16 LE> <sync: 0x7E>

``len`` counts the whole frame (5..120); the CRC (``checksum.crc16``) covers
``len``, ``seq`` and the payload. The sync byte ends every frame and may also
stand alone between frames as filler; it may occur inside a payload too,
which is why the decoder finds a frame's end by ``len``, never by searching
for ``0x7E``.

:func:`encode_frame` builds one frame. :class:`FrameDecoder` takes bytes as
they come (one at a time or any chunk) and hands out the frames whose length,
sync byte and CRC are right, applying §2.3's rules exactly as the C++
``FrameDecoder`` does: on a bad length, a missing sync or a bad CRC it counts
the error, drops only the length byte and hunts for the next ``0x7E``,
rescanning what it already holds, so a good frame sent after a sync byte is
found whatever came before it. Feeding a stream byte by byte or in chunks
gives the same frames, errors and counters.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum

from .checksum import crc16, crc16_ok
from .errors import EncodeError

__all__ = [
    "MAX_FRAME_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MIN_FRAME_BYTES",
    "SYNC",
    "Frame",
    "FrameDecoder",
    "FrameDecoderCounters",
    "FrameError",
    "encode_frame",
]

SYNC = 0x7E
_SYNC_BYTES = bytes([SYNC])
_OVERHEAD_BYTES = 5  # len, seq, crc16 (2), sync
MIN_FRAME_BYTES = _OVERHEAD_BYTES
# Below 0x7E, so a sync byte can never be read as a valid length.
MAX_FRAME_BYTES = 120
MAX_PAYLOAD_BYTES = MAX_FRAME_BYTES - _OVERHEAD_BYTES


@dataclass(frozen=True, slots=True)
class Frame:
    """A good frame: its seq byte and its payload (type byte first)."""

    seq: int
    payload: bytes

    @property
    def message_type(self) -> int:
        """The payload's type byte; 0 (no message) for an empty payload."""
        return self.payload[0] if self.payload else 0


class FrameError(StrEnum):
    """Why a run of bytes was not a frame. Counted apart because they point
    at different faults: a bad length or a missing sync at lost or inserted
    bytes, a bad CRC at flipped bits."""

    BAD_LENGTH = "bad_length"
    MISSING_SYNC = "missing_sync"
    BAD_CRC = "bad_crc"


@dataclass(slots=True)
class FrameDecoderCounters:
    """Every byte fed ends up in exactly one of: a good frame, ``filler_bytes``,
    ``discarded_bytes``, or the decoder's buffer (``FrameDecoder.buffered``)."""

    frames: int = 0
    bad_length: int = 0
    missing_sync: int = 0
    bad_crc: int = 0
    filler_bytes: int = 0
    discarded_bytes: int = 0

    @property
    def errors(self) -> int:
        return self.bad_length + self.missing_sync + self.bad_crc

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def encode_frame(seq: int, payload: bytes) -> bytes:
    """One frame carrying ``payload`` with sequence byte ``seq``."""
    if not 0 <= seq <= 0xFF:
        raise EncodeError(f"seq {seq} is not a byte")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise EncodeError(f"payload of {len(payload)} bytes is longer than {MAX_PAYLOAD_BYTES}")
    head = bytes((len(payload) + _OVERHEAD_BYTES, seq)) + payload
    crc = crc16(head)
    return head + bytes((crc & 0xFF, crc >> 8, SYNC))


class FrameDecoder:
    """The streaming receiver of §2.3. No I/O: feed it what the port read."""

    __slots__ = ("_buffer", "_hunting", "counters")

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._hunting = False
        self.counters = FrameDecoderCounters()

    @property
    def buffered(self) -> int:
        """Bytes fed but not yet accounted for (an incomplete frame)."""
        return len(self._buffer)

    def reset(self) -> None:
        """Forgets buffered bytes and expects a length byte next, as after
        opening the port. The counters are kept."""
        self._buffer.clear()
        self._hunting = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Good frames completed by ``data``, in order (errors only counted)."""
        return [event for event in self.events(data) if isinstance(event, Frame)]

    def feed_whole(self, data: bytes) -> bool:
        """Takes ``data`` only if it is the usual read: nothing buffered and
        exactly one whole good frame (counted, as :meth:`feed` would).
        False: nothing was taken or counted; :meth:`feed` it instead."""
        size = len(data)
        if self._buffer or self._hunting or not MIN_FRAME_BYTES <= size <= MAX_FRAME_BYTES \
                or data[0] != size or data[-1] != SYNC or not crc16_ok(data[:-1]):
            return False
        self.counters.frames += 1
        return True

    def events(self, data: bytes | bytearray | memoryview) -> list[Frame | FrameError]:
        """Every good frame and every rejected candidate completed by
        ``data``, in the order the rules of §2.3 meet them."""
        buf = self._buffer
        counters = self.counters
        if not buf and not self._hunting:
            # The usual read: exactly one whole good frame (a report). The
            # loop below would find the same; this skips its buffer copies.
            size = len(data)
            if MIN_FRAME_BYTES <= size <= MAX_FRAME_BYTES and data[0] == size and data[-1] == SYNC \
                    and crc16_ok(data[:-1]):
                counters.frames += 1
                return [Frame(data[1], bytes(data[2:-3]))]
        buf += data
        out: list[Frame | FrameError] = []
        end = len(buf)
        pos = 0  # consumed up to here; dropped from the buffer once, at the end
        while True:
            if self._hunting:
                at = buf.find(_SYNC_BYTES, pos)
                if at < 0:
                    counters.discarded_bytes += end - pos
                    pos = end
                    break
                counters.discarded_bytes += at - pos
                counters.filler_bytes += 1
                pos = at + 1
                self._hunting = False
            if pos == end:
                break
            length = buf[pos]
            if length == SYNC:  # filler between frames, not an error
                counters.filler_bytes += 1
                pos += 1
                continue
            if length < MIN_FRAME_BYTES or length > MAX_FRAME_BYTES:
                error = FrameError.BAD_LENGTH
                counters.bad_length += 1
            elif end - pos < length:
                break  # wait for the rest of the candidate
            elif buf[pos + length - 1] != SYNC:
                # The length was wrong (bytes lost or inserted): only a sync
                # byte can say where the next frame starts.
                error = FrameError.MISSING_SYNC
                counters.missing_sync += 1
            else:
                if crc16_ok(buf[pos : pos + length - 1]):
                    counters.frames += 1
                    out.append(Frame(buf[pos + 1], bytes(buf[pos + 2 : pos + length - 3])))
                    pos += length
                    continue
                # A bad CRC with the sync where expected may still be a wrong
                # length (a truncated frame followed by filler): rescan.
                error = FrameError.BAD_CRC
                counters.bad_crc += 1
            # Drop only the length byte; the hunt rescans everything after it.
            out.append(error)
            counters.discarded_bytes += 1
            pos += 1
            self._hunting = True
        del buf[:pos]
        return out
